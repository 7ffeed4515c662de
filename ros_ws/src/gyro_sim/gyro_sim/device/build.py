"""A :class:`~gyro_sim.core.part.GyroPart` from a device file: the one place a device becomes a running part.

The node, the study, the demo and the test bench all build their devices here, so a preset means the same
part everywhere.
"""

from __future__ import annotations

from collections.abc import Sequence

from gyro_sim.core.part import GyroPart, draw_part_population
from gyro_sim.core.population import Uncertainty
from gyro_sim.device.device_file import Device

__all__ = ["build_part"]


def build_part(
    device: Device,
    devices: int = 1,
    seed: int = 0,
    *,
    axes: str = "z",
    first_device: int = 0,
    turn_on_seed: int = 0,
    output_rate: float | None = None,
    decimation: int = 1,
    exponential_drift: bool = True,
    uncertainties: Sequence[Uncertainty] = (),
) -> GyroPart:
    """``devices`` devices (first_device …) of ``device`` drawn with ``seed``.

    Parameters
    ----------
    device : Device
        The part (:func:`gyro_sim.device.load_device`).
    axes : {"z", "xyz"}
        Single-axis devices or triads.
    output_rate : float, optional
        [Hz]; default the device file's.
    exponential_drift : bool
        Keep the thesis' drift σ1·(exp(a_d·t) − 1) (eq. 2.10) if the device has one; a characterisation
        switches it off (it grows without bound and has no datasheet figure).
    uncertainties : sequence of Uncertainty
        Manufacturing spread of resonator or drift/noise parameters around the device's values.
    """
    drift = dict(device.drift_noise)
    if not exponential_drift:
        drift["drift_coefficient"] = 0.0
    spread = {u.name for u in uncertainties}
    fixed = {name: value for name, value in {**device.resonator, **drift}.items() if name not in spread}
    population = draw_part_population(
        device.model, devices, seed, axes=axes, first_device=first_device, uncertainties=uncertainties, fixed=fixed
    )
    triad = axes == "xyz"
    return GyroPart(
        population,
        axes=axes,
        error_parameters=device.error_parameters,
        turn_on_seed=turn_on_seed,
        thermal=device.thermal,
        misalignment_stddev=device.misalignment_stddev if triad else 0.0,
        misalignment=device.misalignment if triad else None,
        output_rate=device.output_rate if output_rate is None else output_rate,
        decimation=decimation,
        rate_range=device.rate_range,
        demodulator_bandwidth=device.demodulator_bandwidth,
        nominal=dict(device.resonator),
    )
