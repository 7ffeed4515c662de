"""A gyroscope part: D devices, single-axis or triads, resonator physics with the IEEE 952 error model on it.

:class:`GyroPart` is what a robot's stack sees of a MEMS gyro. Each device is one resonator instance
(``axes="z"``, the sensing axis z of the sensor frame) or three (``axes="xyz"``, a triad), every instance
its own draw of one model. Per output sample and instance:

1. the rate the resonator feels is ``(1 + s·ΔT)·Ω_a + e`` (input-referred): Ω_a the input angular velocity
   seen by the instance's axis through the device's misalignment matrix, s·ΔT the datasheet scale-factor
   temperature coefficient, e the error of :class:`~gyro_sim.core.errors.ErrorModel` (bias instability,
   rate random walk, Gauss–Markov and turn-on bias, g-sensitivity, bias temperature coefficient), held
   over the sample's integration steps like the white noise N. The random processes and N are drawn in
   the stepping kernel in innovations form (:mod:`~gyro_sim.core.errors.innovations`, one normal per
   instance and sample); the turn-on, g and temperature terms come from the error model;
2. the resonator and the demodulator run exactly (:class:`~gyro_sim.core.simulator.GyroSimulator`); the
   resonator is retuned to the temperature (:func:`~gyro_sim.core.errors.resonator_parameters_at`: the
   modes' frequencies and Q and the per-device differential coefficient of the mismatch) whenever the
   temperature has moved by :data:`RETUNE_STEP` since the last tuning, with the factory calibration kept,
   so the physics' scale factor, quadrature and bias drift with temperature as in a part;
3. the published rates are clipped to the full-scale range and quantized to the LSB last.

Triads (docs/error_model.md §Triads). Device d's axis a (x, y, z = 0, 1, 2) is resonator instance
3d + a of the seed. Its input is row a of M_d·ω, M_d = I + E_d the device's misalignment / cross-axis
matrix: E_d = ``misalignment`` (a fixed matrix, rows the sensor axes, columns the input axes) plus, off the
diagonal, normal draws of standard deviation ``misalignment_stddev`` [rad] keyed by the device's z instance
(fixed for the device's life). M_d must be a small rotation-like matrix: every |E_ij| <= 0.1. Profiles
enter a triad by their mean and slope over each step (the curvature and cubic shape terms, exact for a
single axis, are shared by all lanes in the kernel and are dropped for triads).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gyro_sim.core.errors.model import ERROR_MODEL_SPECS, ErrorModel
from gyro_sim.core.errors.output_stage import clip_and_quantize
from gyro_sim.core.errors.streams import device_keys
from gyro_sim.core.errors.thermal import ResonatorThermalModel, differential_coefficients, resonator_parameters_at
from gyro_sim.core.parameters import check_range
from gyro_sim.core.population import Population, Uncertainty, unit_samples
from gyro_sim.core.random_streams import standard_normals
from gyro_sim.core.rate_profiles import RateProfile
from gyro_sim.core.simulator import DEFAULT_RATE_RANGE, GyroSimulator, rate_within_steps

__all__ = [
    "AXES",
    "MAX_MISALIGNMENT",
    "RETUNE_STEP",
    "Axes",
    "GyroPart",
    "PartOutput",
    "axis_count",
    "draw_part_population",
    "misalignment_matrices",
    "part_instances",
]

Axes = Literal["z", "xyz"]
AXES: tuple[Axes, ...] = ("z", "xyz")
MAX_MISALIGNMENT = 0.1  # largest |E_ij| of a triad's cross-axis matrix: a small rotation, not a remount
RETUNE_STEP = 1e-3  # K: the temperature change that rebuilds the resonator's step maps


def axis_count(axes: str) -> int:
    """1 for ``"z"``, 3 for ``"xyz"``; a ``ValueError`` naming the value otherwise."""
    if axes not in AXES:
        raise ValueError(f"axes={axes!r}; allowed: {list(AXES)}")
    return 1 if axes == "z" else 3


def part_instances(first_device: int, devices: int, axes: str) -> NDArray[np.int64]:
    """Resonator instance indices of devices first_device … first_device + devices − 1, device-major.

    ``"z"``: instance d is device d. ``"xyz"``: device d's axes x, y, z are instances 3d, 3d + 1, 3d + 2.
    """
    k = axis_count(axes)
    first = check_range("first_device", first_device, 0, None)
    device = np.arange(int(first), int(first) + int(devices), dtype=np.int64)
    return (device[:, None] * k + np.arange(k, dtype=np.int64)[None, :]).reshape(-1)


def draw_part_population(
    model: str,
    devices: int,
    seed: int = 0,
    *,
    axes: str = "z",
    first_device: int = 0,
    uncertainties: Sequence[Uncertainty] = (),
    fixed: Mapping[str, float] | None = None,
) -> Population:
    """The resonator instances of ``devices`` devices (every axis its own draw), ordered as :func:`part_instances`."""

    instances = part_instances(first_device, devices, axes)
    u = unit_samples(seed, instances, max(1, len(uncertainties)))
    return Population.from_unit_samples(model, u[:, : len(uncertainties)], seed, uncertainties, fixed, instances)


def misalignment_matrices(
    device_noise_keys: NDArray[np.uint64], stddev: float = 0.0, fixed: ArrayLike | None = None
) -> NDArray[np.float64]:
    """M_d = I + E_d of each device, shape (D, 3, 3) (see the module docstring).

    Parameters
    ----------
    device_noise_keys : ndarray of uint64, shape (D,)
        One noise key per device (its z instance's): the draws are fixed for the device's life.
    stddev : float
        Standard deviation of each off-diagonal element of E [rad].
    fixed : array of shape (3, 3), optional
        The part's systematic cross-axis matrix E (dimensionless; rows sensor axes, columns input axes).
    """
    sigma = check_range("misalignment_stddev", stddev, 0.0, MAX_MISALIGNMENT, unit="rad")
    base = np.zeros((3, 3)) if fixed is None else np.asarray(fixed, dtype=np.float64)
    if base.shape != (3, 3) or not np.all(np.isfinite(base)):
        raise ValueError(f"misalignment={fixed!r}; allowed: a finite 3 x 3 matrix")
    if np.max(np.abs(base)) > MAX_MISALIGNMENT:
        raise ValueError(
            f"misalignment={base.tolist()} has an element of size {np.max(np.abs(base)):.3g}; allowed: a small "
            f"rotation, every |E_ij| <= {MAX_MISALIGNMENT}"
        )
    keys = np.asarray(device_noise_keys, dtype=np.uint64)
    z = standard_normals(device_keys(keys, "misalignment"), 0, 6)  # (D, 6) off-diagonal draws
    off = ~np.eye(3, dtype=bool)
    e = np.broadcast_to(base, (keys.size, 3, 3)).copy()
    e[:, off] += sigma * z[:, :6]
    # A draw in a tail beyond the small-rotation bound is a part that would fail its own acceptance test.
    e[:, off] = np.clip(e[:, off], -MAX_MISALIGNMENT, MAX_MISALIGNMENT)
    return np.eye(3)[None, :, :] + e


@dataclass(frozen=True)
class PartOutput:
    """One advance of D devices with A axes (1 or 3) over T output samples.

    Attributes
    ----------
    time : ndarray, shape (T,)
        Sample times [s] (the end of each output period).
    true_rate : ndarray, shape (3, T)
        Mean input angular velocity (x, y, z) over each output period [rad/s]; (0, 0, Ω) for ``"z"``.
    rate : ndarray, shape (D, A, T) or None
        Published calibrated rate (``imu/data``) per device and axis [rad/s].
    raw_rate : ndarray, shape (D, A, T) or None
        Published raw rate (``imu/data_raw``) [rad/s].
    felt_rate : ndarray, shape (D, A, T) or None
        Rate the resonators felt, errors included [rad/s].
    saturated : ndarray of int, shape (D, A)
        Published samples clipped to the full-scale range in this advance.
    """

    time: NDArray[np.float64]
    true_rate: NDArray[np.float64]
    rate: NDArray[np.float64] | None
    raw_rate: NDArray[np.float64] | None
    felt_rate: NDArray[np.float64] | None
    saturated: NDArray[np.int64]


class GyroPart:
    """D devices of one gyroscope part, advanced by whole output samples.

    Parameters
    ----------
    population : Population
        The resonator instances (:func:`draw_part_population`): D for ``"z"``, 3·D for ``"xyz"``.
    axes : {"z", "xyz"}
    error_parameters : mapping, optional
        :data:`~gyro_sim.core.errors.ERROR_MODEL_SPECS` values (SI; scalars or per instance) except
        ``rate_noise_density``: the white noise N is the population's (drawn by the stepping kernel).
    turn_on_seed : int
        The power-on (:class:`~gyro_sim.core.errors.ErrorModel`).
    thermal : ResonatorThermalModel, optional
        Temperature coefficients of the resonator (default: none).
    misalignment_stddev : float
        [rad], triads only.
    misalignment : array of shape (3, 3), optional
        Systematic cross-axis matrix E, triads only.
    output_rate, decimation, rate_range, demodulator_bandwidth, nominal
        As for :class:`~gyro_sim.core.simulator.GyroSimulator`; ``rate_range`` is also the full scale of the
        published rates.
    """

    def __init__(
        self,
        population: Population,
        *,
        axes: str = "z",
        error_parameters: Mapping[str, ArrayLike] | None = None,
        turn_on_seed: int = 0,
        thermal: ResonatorThermalModel | None = None,
        misalignment_stddev: float = 0.0,
        misalignment: ArrayLike | None = None,
        output_rate: float = 1000.0,
        decimation: int = 1,
        rate_range: float = DEFAULT_RATE_RANGE,
        demodulator_bandwidth: float = 50.0,
        nominal: dict[str, float] | None = None,
    ) -> None:
        self.axes = axes
        self.axis_count = axis_count(axes)
        if population.count % self.axis_count:
            raise ValueError(f"{population.count} instances do not make whole {axes} devices")
        self.devices = population.count // self.axis_count
        self.population = population
        parameters = dict(error_parameters or {})
        if np.any(np.asarray(parameters.get("rate_noise_density", 0.0)) != 0.0):
            raise ValueError(
                "error_parameters['rate_noise_density'] must be 0: the white noise N is the population's "
                "(DRIFT_NOISE_SPECS rate_noise_density), drawn by the stepping kernel"
            )
        unknown = sorted(set(parameters) - set(ERROR_MODEL_SPECS))
        if unknown:
            raise ValueError(f"unknown error parameter(s) {unknown}; allowed: {sorted(ERROR_MODEL_SPECS)}")
        self.simulator = GyroSimulator(
            population,
            output_rate=output_rate,
            decimation=decimation,
            rate_range=rate_range,
            demodulator_bandwidth=demodulator_bandwidth,
            nominal=nominal,
        )
        self.error_parameters = parameters
        self.rate_range = self.simulator.rate_range
        self.errors = ErrorModel(population.noise_keys, parameters, turn_on_seed=turn_on_seed, rate_range=rate_range)
        p = self.errors.parameters
        # Which inputs the error model needs at all: a part without terms skips it (a node ticks at 200 Hz).
        self._turn_on = bool(np.any(p["turn_on_bias_stddev"] != 0.0))
        self._g_sensitive = any(np.any(p[f"g_sensitivity_{axis}"] != 0.0) for axis in "xyz")
        self._bias_thermal = bool(np.any(p["bias_temperature_coefficient"] != 0.0))
        self._scale_thermal = bool(np.any(p["scale_factor_temperature_coefficient"] != 0.0))
        self.thermal = thermal or ResonatorThermalModel()
        self._thermal_physics = any(
            getattr(self.thermal, name) != 0.0
            for name in (
                "frequency_coefficient",
                "quality_factor_coefficient",
                "differential_frequency_coefficient",
                "differential_frequency_coefficient_spread",
            )
        )
        self.differential = differential_coefficients(population, self.thermal)
        self.tuned_temperature = self.thermal.reference_temperature
        if self.axis_count == 3:
            z_keys = population.noise_keys[2::3]
            self.misalignment = misalignment_matrices(z_keys, misalignment_stddev, misalignment)
        else:
            if misalignment_stddev or misalignment is not None:
                raise ValueError("misalignment applies to triads only (axes='xyz'); a single-axis device has none")
            self.misalignment = np.ones((self.devices, 1, 1))
        self._connect_noise_filter()

    def _connect_noise_filter(self) -> None:
        # The random processes run inside the stepping kernel with the white noise (one normal per sample).
        errors = self.errors
        sim = self.simulator
        sim.set_rate_noise_filter(
            errors.stochastic_filter(sim.drift_noise["rate_noise_density"]) if errors.stochastic else None
        )

    @property
    def output_rate(self) -> float:
        return self.simulator.output_rate

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.simulator.time

    def power_on(self, turn_on_seed: int) -> None:
        """A new power-on of the same devices: new turn-on bias and error processes (the physics runs on)."""
        self.errors = ErrorModel(
            self.population.noise_keys, self.error_parameters, turn_on_seed=turn_on_seed, rate_range=self.rate_range
        )
        self._connect_noise_filter()

    def _retune(self, temperature: float) -> None:
        if self._thermal_physics and abs(temperature - self.tuned_temperature) >= RETUNE_STEP:
            self.simulator.retune(
                resonator_parameters_at(self.population, temperature, self.thermal, self.differential)
            )
            self.tuned_temperature = temperature

    def _axis_inputs(
        self,
        rate: RateProfile | Sequence[RateProfile] | ArrayLike,
        rate_dot: ArrayLike | None,
        steps: int,
    ) -> tuple[object, NDArray[np.float64] | None, NDArray[np.float64]]:
        """(rate argument of the simulator, its rate_dot, the input's step means (3, K))."""
        sim = self.simulator
        t_mid = np.asarray((sim.step_index + np.arange(steps) + 0.5) * sim.step, np.float64)
        if self.axis_count == 1:
            if hasattr(rate, "rate") and hasattr(rate, "rate_dot"):
                profile = cast(RateProfile, rate)
                mean = rate_within_steps(profile, t_mid, sim.step)[0][0]
                return profile, None, np.stack([np.zeros(steps), np.zeros(steps), mean])
            omega = np.asarray(rate, dtype=np.float64).reshape(-1)
            if omega.shape != (steps,):
                raise ValueError(f"rate has shape {omega.shape}; expected ({steps},) for a single-axis part")
            dot = None if rate_dot is None else np.asarray(rate_dot, dtype=np.float64)
            return omega, dot, np.stack([np.zeros(steps), np.zeros(steps), omega])
        if isinstance(rate, Sequence) and len(rate) == 3 and all(hasattr(r, "rate_dot") for r in rate):
            # Each axis' mean and slope over the step (the least-squares fit the single-axis path uses).
            fits = [rate_within_steps(p, t_mid, sim.step) for p in cast(Sequence[RateProfile], rate)]
            omega = np.concatenate([mean for mean, _, _ in fits])
            dot = np.concatenate([slope for _, slope, _ in fits])
        else:
            omega = np.asarray(rate, dtype=np.float64)
            if omega.shape != (3, steps):
                raise ValueError(
                    f"rate has shape {omega.shape}; expected (3, {steps}) (x, y, z per step) or three profiles"
                )
            dot = np.zeros_like(omega) if rate_dot is None else np.asarray(rate_dot, dtype=np.float64)
            if dot.shape != omega.shape:
                raise ValueError(f"rate_dot has shape {dot.shape}; expected {omega.shape}")
        # Instance (d, a) feels row a of M_d·ω: (D, 3, 3) @ (3, K) → (D, 3, K) → (3D, K), device-major.
        felt = np.einsum("dab,bk->dak", self.misalignment, omega).reshape(-1, steps)
        felt_dot = np.einsum("dab,bk->dak", self.misalignment, dot).reshape(-1, steps)
        return felt, felt_dot, omega

    def advance(
        self,
        samples: int,
        rate: RateProfile | Sequence[RateProfile] | ArrayLike,
        rate_dot: ArrayLike | None = None,
        *,
        acceleration: ArrayLike | None = None,
        temperature: ArrayLike | None = None,
        outputs: Collection[str] = ("rate", "raw_rate"),
    ) -> PartOutput:
        """Advance every device by ``samples`` output samples.

        Parameters
        ----------
        rate : RateProfile, array, or three profiles
            Single axis: a profile or the rate at the middle of each integration step, shape (K,) [rad/s],
            K = samples·decimation. Triad: shape (3, K) (x, y, z in the sensor frame, REP-103) or three
            profiles.
        rate_dot : array, optional
            Ω' at the step middles, (K,) or (3, K) [rad/s²], for array inputs.
        acceleration : array, optional
            Linear acceleration in the sensor frame [m/s²], (3,) or (samples, 3): the g-sensitivity.
        temperature : float or array of shape (samples,), optional
            [K]; absent: the reference temperature.
        outputs : collection of str
            Which of ``rate``, ``raw_rate``, ``felt_rate`` to return.
        """
        sim = self.simulator
        steps = int(samples) * sim.decimation
        temp = None
        if temperature is not None:
            temp = np.broadcast_to(np.asarray(temperature, dtype=np.float64), (int(samples),))
            if not (np.all(np.isfinite(temp)) and np.all(temp > 0.0)):
                raise ValueError(f"temperature={temperature!r} K; allowed: finite values > 0 K")
            self._retune(float(np.mean(temp)))
        sim_rate, sim_dot, omega = self._axis_inputs(rate, rate_dot, steps)
        error = None
        accel = acceleration if self._g_sensitive else None
        bias_temp = temp if self._bias_thermal else None
        if self._turn_on or accel is not None or bias_temp is not None:
            error = self.errors.deterministic_error(int(samples), acceleration=accel, temperature=bias_temp)
        scale = None
        if temp is not None and self._scale_thermal:
            held = np.all(temp == temp[0])  # then one column, held over the call
            scale = 1.0 + self.errors.scale_factor_error(temp[:1] if held else temp, 1 if held else int(samples))
        wanted = tuple(name for name in ("rate", "raw_rate", "felt_rate") if name in outputs)
        out = sim.advance(
            samples,
            sim_rate,  # type: ignore[arg-type]  # a profile or an array, as checked in _axis_inputs
            sim_dot,
            outputs=wanted,
            rate_error=error,
            rate_scale=scale,
        )
        lsb = self.errors.parameters["quantization_step"]
        shape = (self.devices, self.axis_count, int(samples))
        saturated = np.zeros(self.population.count, dtype=np.int64)
        published: dict[str, NDArray[np.float64] | None] = {}
        for name in ("rate", "raw_rate"):
            values = getattr(out, name)
            if values is None:
                published[name] = None
                continue
            staged, clipped = clip_and_quantize(values, lsb, self.rate_range)
            if name == "rate":
                saturated = clipped
            published[name] = staged.reshape(shape)
        truth = omega.reshape(3, int(samples), sim.decimation).mean(axis=2)
        return PartOutput(
            time=out.time,
            true_rate=truth,
            rate=published["rate"],
            raw_rate=published["raw_rate"],
            felt_rate=None if out.felt_rate is None else out.felt_rate.reshape(shape),
            saturated=saturated.reshape(self.devices, self.axis_count),
        )
