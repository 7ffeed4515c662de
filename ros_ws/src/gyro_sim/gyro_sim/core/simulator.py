"""A batch of gyroscope instances advancing in time: the object the node and the studies drive.

:class:`GyroSimulator` owns the state of N instances (resonator, drive oscillator, low-pass filters) and
advances them by whole output samples, each made of ``decimation`` exact integration steps. Everything
it returns is per output sample and per instance: the true input rate, the raw and calibrated rates, the
quadrature channel and the demodulated phasors; carrier-resolution pick-offs only when asked for.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray
from threadpoolctl import threadpool_limits

from gyro_sim.core.demodulation import lowpass_section
from gyro_sim.core.discretization import MIN_SAMPLES_PER_PERIOD, DiscreteGyro, discretize
from gyro_sim.core.kernel_source import UNROLLED_FILTER_STATES
from gyro_sim.core.parameters import DRIFT_NOISE_SPECS, check_count, check_range
from gyro_sim.core.population import Population
from gyro_sim.core.rate_profiles import RateProfile
from gyro_sim.core.resonators import GyroStateSpace, state_space, validate_batch
from gyro_sim.core.stepping import (
    FILTER_CAPACITY,
    FILTER_CHUNK,
    ROWS,
    LaneBlocks,
    MapLayout,
    load_kernel,
    rate_parity_holds,
    skipped_coefficient_size,
)

if TYPE_CHECKING:  # errors.model imports this module: the filter's type only
    from gyro_sim.core.errors.innovations import InnovationsFilter

__all__ = ["DEFAULT_RATE_RANGE", "OUTPUTS", "RATE_OUTPUTS", "GyroOutput", "GyroSimulator", "rate_within_steps"]

_PHASOR_OUTPUTS = ("sense_phasor", "drive_phasor", "sense_filtered", "drive_filtered")
RATE_OUTPUTS = ("rate", "raw_rate", "quadrature", "felt_rate")
OUTPUTS = RATE_OUTPUTS + _PHASOR_OUTPUTS

DEFAULT_RATE_RANGE = float(np.deg2rad(2000.0))  # rad/s: a common MEMS full-scale range, ±2000 °/s


# The kernel's arguments when no noise filter is set (zero states, zero samples: the filter is off).
_NO_FILTER_ROWS = np.zeros((1, 0))
_NO_FILTER_GAIN = np.zeros((1, 0, 0))
_NO_FILTER_GROUP = np.zeros(0, dtype=np.int64)


@dataclass(frozen=True)
class GyroOutput:
    """One advance of N instances over T output samples.

    The eight per-sample arrays from ``felt_rate`` to ``drive_filtered`` are None unless asked for
    (:meth:`GyroSimulator.advance`'s ``outputs``; all by default).

    Attributes
    ----------
    time : ndarray, shape (T,)
        Sample times [s]: the end of each output period (the estimate is causal).
    true_rate : ndarray, shape (T,) or (N, T)
        Mean input rate over each output period, without sensor errors [rad/s].
    felt_rate : ndarray, shape (N, T)
        Mean rate the resonator felt: input plus bias, drift and noise [rad/s].
    raw_rate : ndarray, shape (N, T)
        Pick-off amplitude over the nominal scale factor, unfiltered and uncalibrated [rad/s].
    rate : ndarray, shape (N, T)
        Demodulated, low-passed, calibrated rate with quadrature rejected [rad/s].
    quadrature : ndarray, shape (N, T)
        Quadrature channel [rad/s equivalent].
    sense_phasor, drive_phasor : ndarray, shape (N, T), complex
        Mean demodulated pick-off phasors over each output period [m].
    sense_filtered, drive_filtered : ndarray, shape (N, T), complex
        Low-passed demodulated phasors at the sample times [m]; ``rate`` and ``quadrature`` are made
        from these by :func:`~gyro_sim.core.demodulation.calibrated_rate` and ``quadrature_rate``, and
        ``raw_rate`` from ``sense_phasor`` by :func:`~gyro_sim.core.demodulation.raw_rate`.
    carrier : ndarray, shape (N, 2, T·decimation) or None
        Drive and sense pick-offs [m] at every integration step start, if recorded.
    carrier_time : ndarray, shape (T·decimation,) or None
        Times of the carrier samples [s].
    """

    time: NDArray[np.float64]
    true_rate: NDArray[np.float64]
    felt_rate: NDArray[np.float64] | None
    raw_rate: NDArray[np.float64] | None
    rate: NDArray[np.float64] | None
    quadrature: NDArray[np.float64] | None
    sense_phasor: NDArray[np.complex128] | None
    drive_phasor: NDArray[np.complex128] | None
    sense_filtered: NDArray[np.complex128] | None
    drive_filtered: NDArray[np.complex128] | None
    carrier: NDArray[np.float64] | None = None
    carrier_time: NDArray[np.float64] | None = None


_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(5)  # exact to degree 9 over a step


def rate_within_steps(
    profile: RateProfile, t_mid: NDArray[np.float64], step: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Mean, slope and (curvature, cubic) Legendre coefficients of a profile over each step.

    Shapes (1, K), (1, K), (2, K): Ω ≈ Ω_m + c1·σ + c2·(σ² − h²/12) + c3·(σ³ − 0.15·h²·σ) with σ = t − t_m,
    the least-squares fit over the step (:mod:`gyro_sim.core.discretization`, where the step is exact to
    first order in c1..c3).
    """
    sigma = 0.5 * step * _GAUSS_NODES
    values = np.asarray(profile.rate(t_mid[None, :] + sigma[:, None]), dtype=np.float64).reshape(sigma.size, -1)
    weights = 0.5 * _GAUSS_WEIGHTS[:, None]  # the mean over the step

    def project(shape: NDArray[np.float64], norm: float) -> NDArray[np.float64]:
        return (weights * shape[:, None] * values).sum(axis=0) * step / norm

    # A rate constant over the step must give exact zeros (the kernel then skips the shape terms), not the
    # rounding of a quadrature of a constant.
    constant = values.max(axis=0) == values.min(axis=0)
    mean = np.where(constant, values[0], (weights * values).sum(axis=0))
    shape = [
        np.where(constant, 0.0, project(sigma, step**3 / 12.0)),
        np.where(constant, 0.0, project(sigma**2 - step**2 / 12.0, step**5 / 180.0)),
        np.where(constant, 0.0, project(sigma**3 - 0.15 * step**2 * sigma, step**7 / 2800.0)),
    ]
    return mean[None, :], shape[0][None, :], np.stack(shape[1:])


class GyroSimulator:
    """N instances of one gyroscope model, advanced exactly, demodulated online.

    Parameters
    ----------
    population : Population
        Parameter values, drift/noise coefficients and noise keys of the instances.
    output_rate : float
        Output samples per second [Hz].
    decimation : int
        Integration steps per output sample; the step is 1/(output_rate·decimation). Use
        :meth:`carrier_decimation` for carrier resolution.
    rate_range : float
        Full-scale range Ω_max [rad/s]: felt rates beyond it are clipped and counted.
    demodulator_bandwidth : float
        Low-pass bandwidth of the I/Q demodulator [Hz], below the output Nyquist frequency.
    nominal : dict, optional
        Design parameter values for the nominal scale factor of the raw rate; default: the model's
        specification defaults updated with the population's nominal values given here.
    tolerance : float
        Allowed scaled error of the rate expansion per step.
    parameter_drift : dict, optional
        Thesis eq. 2.10 applied to resonator parameters (the thesis drifts the mismatch and Q, or the
        mass mismatch and damping ratio): parameter p drifts as p + σ1_p·(exp(a_d·t) − 1) with σ1_p
        given here in p's units (scalar or per instance) and a_d the instance's ``drift_exponent``. The
        random part σ2·ζ of the thesis model is the instance's own draw (its spread in the population).
        The matrices are rebuilt every ``parameter_update_interval`` seconds (piecewise constant, at the
        interval's midpoint); the calibration stays the factory one, so the drift shows as rate error.
    parameter_update_interval : float
        [s], rounded to whole output samples.
    exploit_parity : bool
        Skip the step-map entries that the Ω → −Ω symmetry of an aligned gyroscope makes zero (half of
        them; :mod:`gyro_sim.core.stepping`). Used only where the symmetry holds; False is for checks.
    """

    def __init__(
        self,
        population: Population,
        *,
        output_rate: float = 1000.0,
        decimation: int = 1,
        rate_range: float = DEFAULT_RATE_RANGE,
        demodulator_bandwidth: float = 50.0,
        nominal: dict[str, float] | None = None,
        tolerance: float = 1e-10,
        parameter_drift: Mapping[str, ArrayLike] | None = None,
        parameter_update_interval: float = 0.01,
        exploit_parity: bool = True,
    ) -> None:
        self.output_rate = check_range("output_rate", output_rate, 0.0, None, min_inclusive=False, unit="Hz")
        self.decimation = check_count("decimation", decimation)
        self.rate_range = check_range("rate_range", rate_range, 0.0, None, min_inclusive=False, unit="rad/s")
        self.step = 1.0 / (self.output_rate * self.decimation)
        self.population = population
        self.state_space: GyroStateSpace = state_space(population.model, count=None, **population.parameters)
        self.tuned_parameters: dict[str, NDArray[np.float64]] = dict(population.parameters)
        self.drift_noise = validate_batch(DRIFT_NOISE_SPECS, population.drift_noise, population.count)
        self.demodulator_bandwidth = float(demodulator_bandwidth)
        self._section = lowpass_section(demodulator_bandwidth, self.step, 1.0 / self.output_rate)
        self.tolerance = tolerance
        self.exploit_parity = bool(exploit_parity)
        self._blocks: LaneBlocks | None = None
        self._discretize(self.state_space)
        self.parameter_drift = self._check_drift(parameter_drift or {})
        interval = check_range(
            "parameter_update_interval", parameter_update_interval, 0.0, None, min_inclusive=False, unit="s"
        )
        self._update_samples = max(1, round(interval * self.output_rate))
        nominal_ss = state_space(population.model, count=1, **(nominal or {}))
        with threadpool_limits(1, user_api="blas"):  # batched 4 x 4 solves: threads only add wake-ups
            self.nominal_scale_factor = complex(nominal_ss.sense_scale_factor()[0])
            self.ratio_scale_factor = self.state_space.ratio_scale_factor()
            self.ratio_at_rest = self.state_space.sense_drive_ratio(0.0)
        blocks = self._blocks
        assert blocks is not None
        blocks.set("x5", 1.0)  # (sin, cos) of the drive phase at t = 0 are (0, 1)
        blocks.set("scale", 1.0)
        # Whether the kernel's error / scale rows hold the last advance's values.
        self._error_held: bool = False
        self._scale_held: bool = False
        self._noise_filter: InnovationsFilter | None = None
        self._write_drift_noise()
        blocks.set("sf_re", self.ratio_scale_factor.real)
        blocks.set("sf_im", self.ratio_scale_factor.imag)
        blocks.set("inv_sf_sq", 1.0 / np.abs(self.ratio_scale_factor) ** 2)
        blocks.set("rest_re", self.ratio_at_rest.real)
        blocks.set("rest_im", self.ratio_at_rest.imag)
        blocks.set_keys(population.noise_keys)
        self.step_index: int = 0

    def update_drift_noise(self, values: Mapping[str, ArrayLike]) -> None:
        """Change drift/noise parameters (names of ``DRIFT_NOISE_SPECS``) from the next step on.

        Values are scalars or per-instance arrays in the specs' units; they are validated like the
        population's (a bad value raises ``ValueError`` and changes nothing).
        """
        unknown = sorted(set(values) - set(self.drift_noise))
        if unknown:
            raise ValueError(f"unknown drift/noise parameter(s) {unknown}; allowed: {sorted(self.drift_noise)}")
        merged = dict(self.drift_noise)
        for name, value in values.items():
            merged[name] = np.broadcast_to(np.asarray(value, dtype=np.float64), (self.count,)).copy()
        self.drift_noise = validate_batch(DRIFT_NOISE_SPECS, merged, self.count)
        self._write_drift_noise()

    # Rows that hold the evolving state of an instance (resonator, filter delays and outputs, the period
    # sums and means, the last outputs): what a reset returns to rest. The oscillator (x4, x5) is a pure
    # rotation that no input touches; it is re-derived from the time only if it is itself non-finite.
    _RESONATOR_ROWS = ("x0", "x1", "x2", "x3")
    _FILTER_ROWS = tuple(
        f"{part}_{channel}_{component}"
        for part in ("w1", "w2", "y", "sum", "mean")
        for channel in ("zs", "zd")
        for component in ("re", "im")
    )
    _OUTPUT_ROWS = ("sum_rate", "mean_rate", "out_raw", "out_rate", "out_quad", "base", "base_dot")

    def non_finite_instances(self) -> NDArray[np.bool_]:
        """Instances whose state (resonator, oscillator, demodulator filter) holds a NaN or infinity, shape (N,)."""
        blocks = self._blocks
        assert blocks is not None
        return ~blocks.all_finite((*self._RESONATOR_ROWS, "x4", "x5", *self._FILTER_ROWS, *self._OUTPUT_ROWS))

    def reset_instances(self, instances: ArrayLike) -> None:
        """Return the selected instances to rest at the current time, the others untouched.

        The resonator starts from rest (zero displacement and velocity, as at construction) and the
        demodulator filters from zero, so the instance rings up again like after start-up: its outputs are
        finite from the next step on but need the settling time of :meth:`settling_time` to be right. The
        drive phase stays on the common clock (recomputed from the time if it was itself non-finite), and
        the noise streams, being counter-based, stay those of the instance. Parameters and saturation
        counts are kept.

        Parameters
        ----------
        instances : array of bool, shape (N,), or of int
            Mask or indices of the instances to reset.
        """
        blocks = self._blocks
        assert blocks is not None
        mask = np.zeros(self.count, dtype=bool)
        mask[np.asarray(instances)] = True
        if not mask.any():
            return
        for name in (*self._RESONATOR_ROWS, *self._FILTER_ROWS, *self._OUTPUT_ROWS):
            blocks.set(name, np.where(mask, 0.0, blocks.get(name)))
        sin, cos = blocks.get("x4"), blocks.get("x5")
        broken = mask & ~(np.isfinite(sin) & np.isfinite(cos))
        if broken.any():
            phase = self.state_space.drive_frequency * self.time
            blocks.set("x4", np.where(broken, np.sin(phase), sin))
            blocks.set("x5", np.where(broken, np.cos(phase), cos))

    def settling_time(self) -> NDArray[np.float64]:
        """The slowest time constant of each instance's output after a reset [s], shape (N,).

        The larger of the resonator's slowest envelope time constant, 1/min|Re λ(A0)|, and the
        demodulator low-pass's, √2/(2π f_c) (second-order Butterworth: poles at 2π f_c·e^(±3iπ/4)).
        """
        with threadpool_limits(1, user_api="blas"):
            decay = np.min(np.abs(np.linalg.eigvals(self.state_space.a0).real), axis=-1)
        lowpass = np.sqrt(2.0) / (2.0 * np.pi * self.demodulator_bandwidth)
        return np.maximum(1.0 / decay, lowpass)

    def _write_drift_noise(self) -> None:
        blocks = self._blocks
        assert blocks is not None
        noise = self.drift_noise
        blocks.set("bias", noise["rate_bias"])
        # One normal per output period, of variance 1/T (DriftNoiseParameters); with a noise filter set the
        # white noise is one of the filter's terms, and the normal drives the filter.
        if self._noise_filter is None:
            blocks.set("noise_scale", noise["rate_noise_density"] * np.sqrt(self.output_rate))
            blocks.set("white_extra", 0.0)
        else:
            blocks.set("noise_scale", 0.0)
            self._noise_filter.set_white_noise(noise["rate_noise_density"])
            blocks.set("white_extra", self._noise_filter.extra_white(1.0 / self.output_rate))
        blocks.set("drift_c", noise["drift_coefficient"])
        blocks.set("drift_a", noise["drift_exponent"])

    def set_rate_noise_filter(self, noise_filter: InnovationsFilter | None) -> None:
        """Draw the white noise with further stochastic rate errors, in innovations form, from the next sample.

        ``noise_filter`` (:class:`~gyro_sim.core.errors.innovations.InnovationsFilter`, of this simulator's
        instances) holds the other terms (flicker, Gauss–Markov bias, rate random walk); the simulator
        gives it the population's white noise density N, and the kernel drives it with the sample's normal
        from the filter's stream keys (one normal per instance and sample, as for the white noise alone).
        The white noise keeps its law; its realisation is then the filter's. None: the white noise alone
        again, from the population's noise keys.
        """
        blocks = self._blocks
        assert blocks is not None
        if noise_filter is not None and noise_filter.count != self.count:
            raise ValueError(f"the noise filter has {noise_filter.count} instances; the simulator has {self.count}")
        if noise_filter is not None and noise_filter.states > FILTER_CAPACITY:
            raise ValueError(
                f"the noise filter has {noise_filter.states} states; the kernel carries at most {FILTER_CAPACITY} "
                "(a flicker band of about eight decades at most, with the Gauss–Markov bias and the random walk)"
            )
        previous = self._noise_filter
        rows = blocks.block_rows("f0", FILTER_CAPACITY)
        if previous is not None:  # the kernel held its states: hand them back
            previous.state[:] = rows[:, : previous.states, :]
        rows[:] = 0.0
        if noise_filter is not None:
            rows[:, : noise_filter.states, :] = noise_filter.state
        self._noise_filter = noise_filter
        blocks.set_keys(self.population.noise_keys if noise_filter is None else noise_filter.keys)
        self._write_drift_noise()

    @property
    def rate_noise_filter(self) -> InnovationsFilter | None:
        """The innovations filter of the stochastic rate errors, if one is set."""
        return self._noise_filter

    def _discretize(self, ss: GyroStateSpace) -> None:
        # Under parameter drift the maps are rebuilt: start from the current degree, so that the kernel
        # (compiled per degree) is normally kept.
        start = self.discrete.degree if self._blocks is not None else None
        self.discrete: DiscreteGyro = discretize(ss, self.step, self.rate_range, tolerance=self.tolerance, degree=start)
        d = self.discrete
        layout = MapLayout(d.degree, self.exploit_parity and rate_parity_holds(ss))
        if layout.parity and skipped_coefficient_size(layout, d, ss) > 1e-3 * self.tolerance:
            # The skipped entries are zero by symmetry: anything but rounding noise means it does not hold.
            layout = MapLayout(d.degree, False)
        if self._blocks is None or self._blocks.layout != layout:
            blocks = LaneBlocks(self.count, layout)
            if self._blocks is not None:
                for name in ROWS:
                    blocks.set(name, self._blocks.get(name))
            self._blocks = blocks
            self._kernel = load_kernel(layout)
        self._blocks.set_map(d)

    @property
    def kernel_layout(self) -> MapLayout:
        """The map layout the stepping kernel was generated for (``kernel_layout.source()`` is what runs)."""
        return self._lanes.layout

    @property
    def _lanes(self) -> LaneBlocks:
        # None only while the constructor runs, until its first _discretize.
        blocks = self._blocks
        assert blocks is not None
        return blocks

    @property
    def state(self) -> NDArray[np.float64]:
        """Resonator state (drive x, sense y, their velocities), shape (N, 4) [m, m/s] (a copy)."""
        return np.stack([self._lanes.get(f"x{j}") for j in range(4)], axis=1)

    @property
    def oscillator(self) -> NDArray[np.float64]:
        """(sin, cos) of the drive phase, shape (N, 2) (a copy)."""
        return np.stack([self._lanes.get("x4"), self._lanes.get("x5")], axis=1)

    @property
    def filter_state(self) -> NDArray[np.complex128]:
        """The low-pass delays of the sense and drive phasors, shape (N, 4) complex (a copy)."""
        get = self._lanes.get
        return np.stack(
            [get(f"{w}_{c}_re") + 1j * get(f"{w}_{c}_im") for c in ("zs", "zd") for w in ("w1", "w2")], axis=1
        )

    @property
    def saturation_count(self) -> NDArray[np.int64]:
        """Steps at which each instance's felt rate was clipped to the full-scale range, shape (N,)."""
        return self._lanes.get("saturated").astype(np.int64)

    @property
    def state_bytes(self) -> int:
        """Bytes of per-instance working memory (maps, state, constants), padding blocks included."""
        return int(self._lanes.buffer.nbytes)

    def _check_drift(self, drift: Mapping[str, ArrayLike]) -> dict[str, NDArray[np.float64]]:
        allowed = set(self.population.parameters)
        unknown = sorted(set(drift) - allowed)
        if unknown:
            raise ValueError(f"parameter_drift names unknown parameter(s) {unknown}; allowed: {sorted(allowed)}")
        out = {}
        for name, value in drift.items():
            array = np.broadcast_to(np.asarray(value, dtype=np.float64), (self.count,)).copy()
            if not np.all(np.isfinite(array)):
                raise ValueError(f"parameter_drift[{name!r}] contains NaN or infinite values; finite values required")
            if np.any(array != 0.0):
                out[name] = array
        return out

    def retune(self, parameters: Mapping[str, ArrayLike]) -> None:
        """Rebuild the step maps for new resonator parameter values (e.g. at another temperature).

        ``parameters`` maps names of the population's resonator parameters to scalars or (N,) arrays; names
        not given keep their current values. The calibration (scale factor and rest ratio of the
        demodulated rate) stays the factory one, so what the change does to scale factor, quadrature and
        bias shows in the output as it would in a part. The state is kept: the resonator responds to the
        change from its current motion.
        """
        unknown = sorted(set(parameters) - set(self.population.parameters))
        if unknown:
            allowed = sorted(self.population.parameters)
            raise ValueError(f"retune names unknown parameter(s) {unknown}; allowed: {allowed}")
        values = dict(self.tuned_parameters)
        for name, value in parameters.items():
            values[name] = np.broadcast_to(np.asarray(value, dtype=np.float64), (self.count,)).copy()
        tuned = state_space(self.population.model, count=None, **values)  # validates every value
        self.tuned_parameters = {name: tuned.parameters[name] for name in values}
        if not self.parameter_drift:
            self._discretize(tuned)
        # Under parameter drift the next advance rebuilds the maps from the tuned values.

    def _drifted_state_space(self, time: float) -> GyroStateSpace:
        growth = np.expm1(self.drift_noise["drift_exponent"] * time)
        values = dict(self.tuned_parameters)
        for name, coefficient in self.parameter_drift.items():
            values[name] = values[name] + coefficient * growth
        return state_space(self.population.model, count=None, **values)

    @staticmethod
    def carrier_decimation(drive_frequency: float, output_rate: float, samples_per_period: int = 32) -> int:
        """The decimation that gives at least ``samples_per_period`` integration steps per drive period."""
        check_range("samples_per_period", samples_per_period, MIN_SAMPLES_PER_PERIOD, None)
        period = 2.0 * np.pi / drive_frequency
        return int(np.ceil(samples_per_period / (period * output_rate)))

    @property
    def count(self) -> int:
        return self.population.count

    @property
    def time(self) -> float:
        """Simulated time [s] at the current state."""
        return self.step_index * self.step

    def _check_carrier_resolution(self) -> None:
        periods = 2.0 * np.pi / self.state_space.drive_frequency
        samples = float(np.min(periods)) / self.step
        if samples < MIN_SAMPLES_PER_PERIOD:
            raise ValueError(
                f"carrier step {self.step:.3g} s gives {samples:.1f} samples per drive period; carrier "
                f"records need at least {MIN_SAMPLES_PER_PERIOD}: raise decimation to "
                f"{self.carrier_decimation(float(np.max(self.state_space.drive_frequency)), self.output_rate)}"
            )

    def advance(
        self,
        samples: int,
        rate: RateProfile | Callable[[NDArray[np.float64]], NDArray[np.float64]] | ArrayLike,
        rate_dot: ArrayLike | None = None,
        *,
        record_carrier: bool = False,
        outputs: Collection[str] | None = None,
        rate_error: ArrayLike | None = None,
        rate_scale: ArrayLike | None = None,
    ) -> GyroOutput:
        """Advance all instances by ``samples`` output samples.

        Parameters
        ----------
        rate : RateProfile, or array of shape (K,) or (N, K)
            The true input rate: a profile (its mean, slope, curvature and cubic over each step are used), or
            the rate at the middle of each of the K = samples·decimation integration steps, shared by all
            instances or per instance [rad/s].
        rate_dot : array, optional
            Ω' over the steps [rad/s²] when ``rate`` is an array (default: zero, the rate held over each
            step): with it, the step is exact for the rate varying linearly through the step.
        record_carrier : bool
            Also return the drive and sense pick-offs at every integration step (needs >= 16 steps per
            drive period).
        outputs : collection of str, optional
            The per-sample fields of :class:`GyroOutput` to fill, from :data:`OUTPUTS` (default: all);
            the others are None. With thousands of instances at 1 kHz, writing all eight arrays
            (96 bytes per instance and sample) costs several times the physics; ``RATE_OUTPUTS`` or just
            ``("rate",)`` keep a Monte Carlo run compute-bound.
        rate_error : array of shape (N, samples) or (N, 1), optional
            Input-referred sensor error per instance and output sample [rad/s] (the IEEE 952 terms of
            :class:`~gyro_sim.core.errors.ErrorModel`): added to the rate the resonator feels, held over the
            sample's integration steps like the white noise; one column is held over the call.
            ``felt_rate`` includes it (and the noise filter's terms, :meth:`set_rate_noise_filter`).
        rate_scale : array of shape (N, samples) or (N, 1), optional
            Input-referred scale factor per instance and output sample (dimensionless, 1 = none): the input
            rate and its within-step slope and shape terms are multiplied by it before the errors are added.
        """
        samples = check_count("samples", samples)
        wanted = frozenset(OUTPUTS if outputs is None else outputs)
        unknown = sorted(wanted - set(OUTPUTS))
        if unknown:
            raise ValueError(f"outputs names unknown field(s) {unknown}; allowed: {list(OUTPUTS)}")
        steps = samples * self.decimation
        t_mid = np.asarray((self.step_index + np.arange(steps) + 0.5) * self.step, np.float64)
        if hasattr(rate, "rate") and hasattr(rate, "rate_dot"):
            # RateProfile is a structural protocol (duck-typed, not checkable at run time).
            base, base_dot, base_shape = rate_within_steps(cast(RateProfile, rate), t_mid, self.step)
        else:
            base_shape = np.zeros((2, 0))
            base = np.atleast_2d(np.asarray(rate, dtype=np.float64))
            if base.shape[1] != steps or base.shape[0] not in (1, self.count):
                raise ValueError(
                    f"rate has shape {np.asarray(rate).shape}; expected ({steps},) or ({self.count}, {steps}) "
                    f"for {samples} samples of {self.decimation} steps"
                )
            base_dot = (
                np.zeros_like(base) if rate_dot is None else np.broadcast_to(np.atleast_2d(rate_dot), base.shape)
            ).astype(np.float64)
        if not (np.all(np.isfinite(base)) and np.all(np.isfinite(base_dot))):
            raise ValueError("input rate contains NaN or infinite values; every sample must be finite")
        if record_carrier:
            self._check_carrier_resolution()
        error = self._per_sample("rate_error", rate_error, samples)
        scale = self._per_sample("rate_scale", rate_scale, samples)
        # An advance without them must not reuse the previous advance's last values.
        if self._error_held and error.shape[1] == 0:
            self._lanes.set("error", 0.0)
        if self._scale_held and scale.shape[1] == 0:
            self._lanes.set("scale", 1.0)
        self._error_held = error.shape[1] > 0 or self._noise_filter is not None
        self._scale_held = scale.shape[1] > 0
        if self.parameter_drift:
            parts = []
            done = 0
            while done < samples:
                sample_index = self.step_index // self.decimation
                if sample_index % self._update_samples == 0 or done == 0:
                    interval_start = (sample_index // self._update_samples) * self._update_samples
                    midpoint = (interval_start + 0.5 * self._update_samples) / self.output_rate
                    self._discretize(self._drifted_state_space(midpoint))
                count = min(samples - done, self._update_samples - sample_index % self._update_samples)
                columns = slice(done * self.decimation, (done + count) * self.decimation)
                shape = base_shape[:, columns] if base_shape.shape[1] else base_shape
                held = slice(done, done + count)
                parts.append(
                    self._run(
                        count,
                        base[:, columns],
                        base_dot[:, columns],
                        shape,
                        record_carrier,
                        wanted,
                        error[:, held] if error.shape[1] > 1 else error,
                        scale[:, held] if scale.shape[1] > 1 else scale,
                    )
                )
                done += count
            # Every field joined by name (None stays None: the same outputs were asked of each part).
            joined: dict[str, Any] = {
                f.name: None
                if getattr(parts[0], f.name) is None
                else np.concatenate([getattr(p, f.name) for p in parts], axis=-1)
                for f in fields(GyroOutput)
            }
            return GyroOutput(**joined)
        return self._run(samples, base, base_dot, base_shape, record_carrier, wanted, error, scale)

    def _per_sample(self, name: str, values: ArrayLike | None, samples: int) -> NDArray[np.float64]:
        """An (N, samples) or held (N, 1) input as a C-contiguous array; (N, 0) when absent."""
        if values is None:
            return np.empty((self.count, 0))
        array = np.ascontiguousarray(values, dtype=np.float64)
        if array.shape not in ((self.count, samples), (self.count, 1)):
            raise ValueError(
                f"{name} has shape {array.shape}; expected ({self.count}, {samples}) (instances, samples) "
                f"or ({self.count}, 1) (held over the call)"
            )
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{name} contains NaN or infinite values; every sample must be finite")
        return array

    def _run(
        self,
        samples: int,
        base: NDArray[np.float64],
        base_dot: NDArray[np.float64],
        base_shape: NDArray[np.float64],
        record_carrier: bool,
        outputs: frozenset[str],
        rate_error: NDArray[np.float64],
        rate_scale: NDArray[np.float64],
    ) -> GyroOutput:
        steps = samples * self.decimation
        n = self.count

        def array(name: str, dtype: type) -> NDArray:
            return np.empty((n, samples if name in outputs else 0), dtype=dtype)

        arrays = {name: array(name, np.float64) for name in ("raw_rate", "rate", "quadrature", "felt_rate")}
        arrays |= {name: array(name, np.complex128) for name in _PHASOR_OUTPUTS}
        carrier = np.empty((n, 2, steps if record_carrier else 0))
        nominal = self.nominal_scale_factor
        noise_filter = self._noise_filter
        if noise_filter is None or n == 0:
            filter_a, filter_gain, filter_sd = _NO_FILTER_ROWS, _NO_FILTER_GAIN, _NO_FILTER_ROWS
            filter_group = _NO_FILTER_GROUP
        else:
            # Padded with states that stay 0: to the kernel's unrolled size, or to whole chunks of its loop.
            decay, gain, filter_sd = noise_filter.coefficients(samples, 1.0 / self.output_rate)
            size = noise_filter.states
            padded = (
                UNROLLED_FILTER_STATES if size <= UNROLLED_FILTER_STATES else -(-size // FILTER_CHUNK) * FILTER_CHUNK
            ) - size
            filter_a = np.pad(decay, ((0, 0), (0, padded)))
            filter_gain = np.pad(gain, ((0, 0), (0, 0), (0, padded)))
            filter_group = noise_filter.group
        self._kernel(
            self._lanes.buffer,
            n,
            np.ascontiguousarray(base),
            np.ascontiguousarray(base_dot),
            np.ascontiguousarray(base_shape),
            self.step_index,
            self.step,
            self.rate_range,
            self.decimation,
            self._section,
            nominal.real,
            nominal.imag,
            1.0 / abs(nominal),
            arrays["raw_rate"],
            arrays["rate"],
            arrays["quadrature"],
            arrays["sense_phasor"],
            arrays["drive_phasor"],
            arrays["sense_filtered"],
            arrays["drive_filtered"],
            arrays["felt_rate"],
            carrier,
            np.ascontiguousarray(rate_error),
            np.ascontiguousarray(rate_scale),
            filter_a,
            filter_gain,
            filter_sd,
            filter_group,
        )
        first = self.step_index
        self.step_index += steps
        sample_time = (first + (np.arange(samples, dtype=np.float64) + 1.0) * self.decimation) * self.step
        truth = base.reshape(base.shape[0], samples, self.decimation).mean(axis=2)
        return GyroOutput(
            time=sample_time,
            true_rate=truth[0] if truth.shape[0] == 1 else truth,
            **{name: (values if name in outputs else None) for name, values in arrays.items()},
            carrier=carrier if record_carrier else None,
            carrier_time=(first + np.arange(steps, dtype=np.float64)) * self.step if record_carrier else None,
        )
