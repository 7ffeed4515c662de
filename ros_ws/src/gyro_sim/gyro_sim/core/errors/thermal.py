"""Temperature: the datasheet's linear coefficients, and the resonator parameters at a temperature.

Two layers, both referred to a reference temperature T₀ (default 298.15 K = 25 °C), ΔT = T − T₀ [K]:

1. Datasheet (output) coefficients, applied by :class:`~gyro_sim.core.errors.model.ErrorModel`:
   bias b(T) = β·ΔT [rad/s] with β = ``bias_temperature_coefficient`` [rad/s/K], and scale factor
   (1 + s·ΔT) with s = ``scale_factor_temperature_coefficient`` [1/K].
2. Physics (:func:`resonator_parameters_at`): the modes' natural frequencies and quality factors follow
   linear temperature coefficients, and the sense mode's frequency relative to the drive mode moves by a
   per-instance differential coefficient drawn once per device (:func:`differential_coefficients`), so the
   mismatch — and with it the scale factor, quadrature and bias of the demodulated rate — drifts with
   temperature as in a real part. The result is the resonator parameter arrays of a
   :class:`~gyro_sim.core.population.Population` at a temperature; the simulator consumes them by
   rebuilding its step maps (:meth:`~gyro_sim.core.simulator.GyroSimulator.retune`), which
   :class:`~gyro_sim.core.part.GyroPart` does whenever the temperature has moved by its ``RETUNE_STEP``.

   mass-spring: ωx(T) = ωx₀·(1 + α_f ΔT); ϑ(T) = ϑ₀ + d_i·ΔT; Qx,y(T) = Qx,y₀·(1 + α_Q ΔT)
   ring:        ω01(T) = ω01₀·(1 + α_f ΔT); ω02/ω01 = 1/√(1 + δm) = (1 + ε), ε(T) = ε₀ + d_i·ΔT, so
                δm(T) = 1/(1 + ε(T))² − 1; ξ1,2(T) = ξ1,2₀/(1 + α_Q ΔT)

   with α_f [1/K] the frequency coefficient (silicon: about −30 ppm/K, half the −60 ppm/K coefficient of
   Young's modulus), α_Q [1/K] the relative Q coefficient and d_i [1/K] instance i's differential
   coefficient, normal with mean ``differential_frequency_coefficient`` and standard deviation
   ``differential_frequency_coefficient_spread``. Linear coefficients are first-order models valid over a
   datasheet's operating range; a result outside a parameter's allowed range is a ``ValueError``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gyro_sim.core.errors.streams import device_keys
from gyro_sim.core.parameters import check_range
from gyro_sim.core.population import Population
from gyro_sim.core.random_streams import standard_normals
from gyro_sim.core.resonators import MODEL_SPECS, validate_batch

__all__ = ["REFERENCE_TEMPERATURE", "ResonatorThermalModel", "differential_coefficients", "resonator_parameters_at"]

REFERENCE_TEMPERATURE = 298.15  # K (25 °C), the usual datasheet reference


@dataclass(frozen=True)
class ResonatorThermalModel:
    """Temperature coefficients of the resonator (see the module docstring for the equations).

    Attributes
    ----------
    frequency_coefficient : float
        α_f, relative change of the natural frequency per kelvin [1/K].
    quality_factor_coefficient : float
        α_Q, relative change of Q per kelvin [1/K] (damping ratio ξ ∝ 1/Q).
    differential_frequency_coefficient : float
        Mean of d_i, the change of the sense/drive frequency split (ϑ or ε) per kelvin [1/K].
    differential_frequency_coefficient_spread : float
        Standard deviation of d_i over instances [1/K].
    reference_temperature : float
        T₀ [K].
    """

    frequency_coefficient: float = 0.0
    quality_factor_coefficient: float = 0.0
    differential_frequency_coefficient: float = 0.0
    differential_frequency_coefficient_spread: float = 0.0
    reference_temperature: float = REFERENCE_TEMPERATURE

    def __post_init__(self) -> None:
        for name in ("frequency_coefficient", "quality_factor_coefficient", "differential_frequency_coefficient"):
            check_range(name, getattr(self, name), unit="1/K")
        check_range(
            "differential_frequency_coefficient_spread",
            self.differential_frequency_coefficient_spread,
            0.0,
            None,
            unit="1/K",
        )
        check_range("reference_temperature", self.reference_temperature, 0.0, None, min_inclusive=False, unit="K")


def differential_coefficients(population: Population, thermal: ResonatorThermalModel) -> NDArray[np.float64]:
    """d_i [1/K] of each instance: fixed per device (its noise key), not redrawn at power-on."""
    z = standard_normals(device_keys(population.noise_keys, "thermal"), 0, 1)[:, 0]
    return thermal.differential_frequency_coefficient + thermal.differential_frequency_coefficient_spread * z


def resonator_parameters_at(
    population: Population,
    temperature: ArrayLike,
    thermal: ResonatorThermalModel,
    differential: NDArray[np.float64] | None = None,
) -> dict[str, NDArray[np.float64]]:
    """The population's resonator parameters at ``temperature`` [K] (scalar or shape (N,)).

    ``differential`` defaults to :func:`differential_coefficients`. Returns new arrays (N,) keyed like
    ``population.parameters``; the population is not changed.
    """
    n = population.count
    t = np.broadcast_to(np.asarray(temperature, dtype=np.float64), (n,))
    if not (np.all(np.isfinite(t)) and np.all(t > 0.0)):
        raise ValueError(f"temperature={temperature!r} K; allowed: finite values > 0 K")
    d = differential_coefficients(population, thermal) if differential is None else np.asarray(differential)
    delta = t - thermal.reference_temperature
    p = {k: v.copy() for k, v in population.parameters.items()}
    frequency_scale = 1.0 + thermal.frequency_coefficient * delta
    q_scale = 1.0 + thermal.quality_factor_coefficient * delta
    if np.any(frequency_scale <= 0.0) or np.any(q_scale <= 0.0):
        raise ValueError(
            f"temperature={temperature!r} K is beyond the linear thermal model (frequency or Q scale <= 0); "
            "allowed: temperatures where 1 + α·ΔT > 0"
        )
    if population.model == "mass_spring":
        p["drive_natural_frequency"] = p["drive_natural_frequency"] * frequency_scale
        p["frequency_mismatch"] = p["frequency_mismatch"] + d * delta
        p["drive_quality_factor"] = p["drive_quality_factor"] * q_scale
        p["sense_quality_factor"] = p["sense_quality_factor"] * q_scale
    elif population.model == "ring":
        p["natural_frequency"] = p["natural_frequency"] * frequency_scale
        split = 1.0 / np.sqrt(1.0 + p["mass_mismatch"]) - 1.0 + d * delta
        p["mass_mismatch"] = 1.0 / (1.0 + split) ** 2 - 1.0
        p["drive_damping_ratio"] = p["drive_damping_ratio"] / q_scale
        p["sense_damping_ratio"] = p["sense_damping_ratio"] / q_scale
    else:
        raise ValueError(f"model={population.model!r} has no thermal model; allowed: {sorted(MODEL_SPECS)}")
    return validate_batch(MODEL_SPECS[population.model], p, n)
