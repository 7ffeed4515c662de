"""The IEEE 952 error terms of a gyroscope, per instance, exactly discretised (ROS-free).

- :mod:`~gyro_sim.core.errors.model` — :data:`ERROR_MODEL_SPECS` and :class:`ErrorModel` (the advance).
- :mod:`~gyro_sim.core.errors.processes` — the exact per-sample law of Gauss–Markov, random walk, white.
- :mod:`~gyro_sim.core.errors.innovations` — that law drawn in innovations form, one normal per sample.
- :mod:`~gyro_sim.core.errors.flicker` — bias instability as a fitted sum of Gauss–Markov processes.
- :mod:`~gyro_sim.core.errors.thermal` — temperature coefficients and resonator parameters at T.
- :mod:`~gyro_sim.core.errors.output_stage` — full-scale clipping and quantization.
- :mod:`~gyro_sim.core.errors.streams` — per-term random-stream keys and the turn-on seed.

The closed-form Allan variances are in :mod:`gyro_sim.core.allan_model`; docs/error_model.md has the table.
"""

from gyro_sim.core.errors.flicker import FlickerDesign, flicker_design
from gyro_sim.core.errors.model import ERROR_MODEL_SPECS, ErrorModel, MeasuredRate
from gyro_sim.core.errors.output_stage import clip_and_quantize
from gyro_sim.core.errors.thermal import (
    REFERENCE_TEMPERATURE,
    ResonatorThermalModel,
    differential_coefficients,
    resonator_parameters_at,
)

__all__ = [
    "ERROR_MODEL_SPECS",
    "REFERENCE_TEMPERATURE",
    "ErrorModel",
    "FlickerDesign",
    "MeasuredRate",
    "ResonatorThermalModel",
    "clip_and_quantize",
    "differential_coefficients",
    "flicker_design",
    "resonator_parameters_at",
]
