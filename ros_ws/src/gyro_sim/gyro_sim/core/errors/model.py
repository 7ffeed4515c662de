"""The IEEE 952 error model of a batch of instances: parameters, state, and the exact advance.

The rate error an instance adds to the rate its resonator feels (input-referred, like the white noise of
:class:`~gyro_sim.core.parameters.DriftNoiseParameters`), per output sample, is the mean over the sample
of

    e(t) = n_white(t) + b_flicker(t) + r(t) + b_GM(t) + b_turn-on + G·a(t) + β·(T(t) − T₀)

and the measured rate is (1 + s·(T − T₀))·Ω + e, clipped to the full-scale range and quantized last
(:func:`~gyro_sim.core.errors.output_stage.clip_and_quantize`). Terms, symbols and units are listed in
:data:`ERROR_MODEL_SPECS` and docs/error_model.md; every term is zero by default.

Angle random walk: ``rate_noise_density`` here is the same quantity as
:data:`~gyro_sim.core.parameters.DRIFT_NOISE_SPECS`' ``rate_noise_density`` (N in rad/s/√Hz = rad/√s;
a datasheet's °/√h is N·60·180/π). In :class:`~gyro_sim.core.simulator.GyroSimulator` the white noise is
drawn by the stepping kernel: a device's N goes there, and this model's ``rate_noise_density`` stays 0 so
that it is not counted twice. It is here so that the model alone (and its Allan proof) is complete.

Randomness: the stochastic terms (white, flicker, random walk, Gauss–Markov) are drawn together in
innovations form (:mod:`~gyro_sim.core.errors.innovations`): one normal per instance and sample, from a
counter-based stream keyed by the instance's noise key and ``turn_on_seed``
(:mod:`~gyro_sim.core.errors.streams`), the same law as the processes drawn one by one. The turn-on bias
has its own stream. The state is kept between calls, so ``advance(a + b)`` equals ``advance(a)`` followed
by ``advance(b)`` bit for bit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gyro_sim.core.errors.flicker import FlickerDesign, flicker_design
from gyro_sim.core.errors.innovations import InnovationsFilter
from gyro_sim.core.errors.output_stage import clip_and_quantize
from gyro_sim.core.errors.streams import start_keys
from gyro_sim.core.errors.thermal import REFERENCE_TEMPERATURE
from gyro_sim.core.parameters import DRIFT_NOISE_SPECS, ParameterSpec, check_count, check_range
from gyro_sim.core.population import Population
from gyro_sim.core.random_streams import standard_normals
from gyro_sim.core.resonators import validate_batch
from gyro_sim.core.simulator import DEFAULT_RATE_RANGE

__all__ = ["ERROR_MODEL_SPECS", "ErrorModel", "MeasuredRate"]

_G_AXES = ("x", "y", "z")

ERROR_MODEL_SPECS: Mapping[str, ParameterSpec] = {
    spec.name: spec
    for spec in (
        dataclasses.replace(DRIFT_NOISE_SPECS["rate_noise_density"], default=0.0),
        ParameterSpec(
            "bias_instability",
            0.0,
            "rad/s",
            "B: flicker rate noise, two-sided PSD B²/(2π|f|); Allan floor 0.664·B",
            0.0,
            None,
        ),
        ParameterSpec(
            "flicker_band_low",
            1.0,
            "s",
            "lower end of the τ band where the Allan floor is flat",
            0.0,
            None,
            min_inclusive=False,
        ),
        ParameterSpec(
            "flicker_band_high",
            1000.0,
            "s",
            "upper end of the flat Allan floor's τ band",
            0.0,
            None,
            min_inclusive=False,
        ),
        ParameterSpec(
            "rate_random_walk",
            0.0,
            "rad/s/sqrt(s)",
            "K: rate random walk, K·W(t); Allan K²τ/3 (Kalibr gyroscope_random_walk, rad/s²/√Hz)",
            0.0,
            None,
        ),
        ParameterSpec(
            "bias_stddev", 0.0, "rad/s", "σ of the first-order Gauss–Markov bias (gz-sensors/PX4 name)", 0.0, None
        ),
        ParameterSpec(
            "bias_correlation_time",
            100.0,
            "s",
            "τc of the Gauss–Markov bias (gz-sensors/PX4 name)",
            0.0,
            None,
            min_inclusive=False,
        ),
        ParameterSpec(
            "turn_on_bias_stddev", 0.0, "rad/s", "σ of the turn-on bias, redrawn per turn_on_seed", 0.0, None
        ),
        *(
            ParameterSpec(
                f"g_sensitivity_{axis}",
                0.0,
                "rad/s/(m/s^2)",
                f"rate error per m/s² of linear acceleration along {axis}",
            )
            for axis in _G_AXES
        ),
        ParameterSpec("bias_temperature_coefficient", 0.0, "rad/s/K", "β: bias change per kelvin from T₀"),
        ParameterSpec("scale_factor_temperature_coefficient", 0.0, "1/K", "s: relative scale-factor change per kelvin"),
        ParameterSpec(
            "reference_temperature",
            REFERENCE_TEMPERATURE,
            "K",
            "T₀ of the temperature coefficients",
            0.0,
            None,
            min_inclusive=False,
        ),
        ParameterSpec("quantization_step", 0.0, "rad/s", "output LSB q (0: no quantization)", 0.0, None),
    )
}
"""Every error-model parameter: name, SI unit, default (zero: no error), range, meaning."""

_BAND = ("flicker_band_low", "flicker_band_high")


def _held(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """A per-sample input (T,) that holds one value over the call as that value, shape (1,); else unchanged.

    The terms it drives are then one column per instance instead of an (N, T) array: the same numbers
    (each element is computed from the same operands), at a fraction of the memory traffic.
    """
    if values.ndim == 1 and values.size > 1 and np.all(values == values[0]):
        return values[:1]
    return values


@dataclasses.dataclass(frozen=True)
class MeasuredRate:
    """Output of :meth:`ErrorModel.measure`: the rate samples [rad/s] (N, T) and clipped samples per instance."""

    rate: NDArray[np.float64]
    saturated: NDArray[np.int64]


class ErrorModel:
    """The error terms of N instances, advanced by whole output samples with their state kept.

    Parameters
    ----------
    noise_keys : ndarray of uint64, shape (N,)
        The instances' noise keys (:attr:`Population.noise_keys`).
    parameters : mapping
        Values of :data:`ERROR_MODEL_SPECS` (scalars or shape (N,)) in SI units; missing names are 0.
        ``flicker_band_low``/``high`` must be the same for all instances (the poles are shared).
    turn_on_seed : int
        The power-on: a new value is a new turn-on bias and new realisations of the random processes of
        the same devices.
    rate_range : float
        Full-scale range [rad/s] of :meth:`measure`'s clipping.
    """

    def __init__(
        self,
        noise_keys: NDArray[np.uint64],
        parameters: Mapping[str, ArrayLike] | None = None,
        *,
        turn_on_seed: int = 0,
        rate_range: float = DEFAULT_RATE_RANGE,
    ) -> None:
        self.noise_keys = np.ascontiguousarray(noise_keys, dtype=np.uint64)
        if self.noise_keys.ndim != 1:
            raise ValueError(f"noise_keys has shape {self.noise_keys.shape}; expected (N,)")
        n = self.noise_keys.size
        self.parameters = validate_batch(ERROR_MODEL_SPECS, parameters or {}, n)
        self.rate_range = check_range("rate_range", rate_range, 0.0, None, min_inclusive=False, unit="rad/s")
        self.turn_on_seed = int(check_count("turn_on_seed", turn_on_seed, 0))
        p = self.parameters
        for name in _BAND:
            if np.any(p[name] != p[name][0]):
                raise ValueError(f"{name} differs between instances; one band per model is allowed")
        if n and p["flicker_band_high"][0] <= p["flicker_band_low"][0]:
            raise ValueError(
                f"flicker_band_high={p['flicker_band_high'][0]} s must exceed flicker_band_low="
                f"{p['flicker_band_low'][0]} s"
            )
        self.flicker: FlickerDesign | None = None
        sigmas, taus = [], []
        if n and np.any(p["bias_instability"] > 0.0):
            self.flicker = flicker_design(float(p["flicker_band_low"][0]), float(p["flicker_band_high"][0]))
            for tau_j, unit in zip(self.flicker.correlation_times, self.flicker.unit_variances, strict=True):
                if unit > 0.0:
                    sigmas.append(p["bias_instability"] * np.sqrt(unit))
                    taus.append(np.full(n, tau_j))
        self._correlated = bool(np.any(p["bias_stddev"] > 0.0))
        if self._correlated:
            sigmas.append(p["bias_stddev"])
            taus.append(p["bias_correlation_time"])
        self._gm_sigma = np.stack(sigmas, axis=1) if sigmas else np.zeros((n, 0))
        self._gm_tau = np.stack(taus, axis=1) if taus else np.ones((n, 0))
        self._filter: InnovationsFilter | None = None  # made at the first use (a part draws in its kernel)
        self._state_draws = 0
        turn_on_normal = standard_normals(start_keys(self.noise_keys, "turn_on", self.turn_on_seed), 0, 1)[:, 0]
        self.turn_on_bias = p["turn_on_bias_stddev"] * turn_on_normal
        self.sample_index = 0

    @property
    def stochastic(self) -> bool:
        """Whether any random process (bias instability, random walk, Gauss–Markov bias) is on."""
        p = self.parameters
        return bool(self._gm_sigma.shape[1] or np.any(p["rate_random_walk"] > 0.0))

    @property
    def deterministic(self) -> bool:
        """Whether the turn-on bias, g-sensitivity or the bias temperature coefficient is on."""
        p = self.parameters
        return any(
            np.any(p[name] != 0.0)
            for name in ("turn_on_bias_stddev", "bias_temperature_coefficient", *(f"g_sensitivity_{a}" for a in "xyz"))
        )

    @property
    def noise_filter(self) -> InnovationsFilter:
        """The filter :meth:`advance` draws the random processes with (the model's own N), made at first use."""
        if self._filter is None:
            self._filter = self.stochastic_filter(self.parameters["rate_noise_density"])
        return self._filter

    def stochastic_filter(self, white_noise_density: ArrayLike) -> InnovationsFilter:
        """A new innovations filter of this power-on's random processes with white noise N [rad/s/√Hz].

        The filter starts at the power-on (the processes' stationary start, the random walk at 0); its
        stream is keyed by the instances' noise keys and ``turn_on_seed``. :class:`GyroPart` gives one to
        its simulator, with the population's N.
        """
        p = self.parameters
        return InnovationsFilter(
            start_keys(self.noise_keys, "innovations", self.turn_on_seed),
            self._gm_sigma,
            self._gm_tau,
            p["rate_random_walk"],
            np.broadcast_to(np.asarray(white_noise_density, dtype=np.float64), (self.count,)),
        )

    @classmethod
    def for_population(
        cls, population: Population, parameters: Mapping[str, ArrayLike] | None = None, **kwargs: object
    ) -> ErrorModel:
        """The error model of a population's instances (keyed by their noise keys)."""
        return cls(population.noise_keys, parameters, **kwargs)  # type: ignore[arg-type]

    @property
    def count(self) -> int:
        return int(self.noise_keys.size)

    def _draw_states(self) -> NDArray[np.float64]:
        keys = start_keys(self.noise_keys, "conditional_state", self.turn_on_seed, self._state_draws)
        self._state_draws += 1
        return self.noise_filter.draw_states(standard_normals(keys, 0, self.noise_filter.states))

    def draw_gauss_markov_state(self) -> NDArray[np.float64]:
        """Draw the Gauss–Markov bias b_GM at the end of the last sample [rad/s], shape (N,).

        The processes are drawn in innovations form, which keeps only their conditional means: this draws
        every state from its conditional law given the samples so far and conditions the samples that
        follow on the draw (:meth:`InnovationsFilter.draw_states`), so the joint law of the states drawn
        and of all samples is exact. It changes the realisation of the samples that follow.
        """
        if not self._correlated:
            return np.zeros(self.count)
        return self._draw_states()[:, self._gm_sigma.shape[1] - 1]

    def draw_rate_random_walk_state(self) -> NDArray[np.float64]:
        """Draw the rate random walk r at the end of the last sample [rad/s], shape (N,) (as
        :meth:`draw_gauss_markov_state`)."""
        if not self.noise_filter.walking:
            return np.zeros(self.count)
        return self._draw_states()[:, -1]

    def _per_sample(
        self, name: str, value: ArrayLike | None, samples: int, trailing: tuple[int, ...] = ()
    ) -> NDArray[np.float64] | None:
        if value is None:
            return None
        array = np.asarray(value, dtype=np.float64)
        shapes = [(samples, *trailing), (self.count, samples, *trailing)]
        if array.shape not in shapes and not (array.ndim == len(trailing) and array.shape == trailing):
            raise ValueError(f"{name} has shape {array.shape}; expected {trailing or 'a scalar'} or one of {shapes}")
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{name} contains NaN or infinite values; every sample must be finite")
        return array

    def advance(
        self,
        n_samples: int,
        dt: float,
        *,
        acceleration: ArrayLike | None = None,
        temperature: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """The additive rate error of the next ``n_samples`` samples of length ``dt`` [s], shape (N, n) [rad/s].

        Parameters
        ----------
        acceleration : array, optional
            Mean linear acceleration over each sample [m/s²], shape (3,), (n, 3) or (N, n, 3) (x, y, z
            in the sensor frame, REP-103); drives the g-sensitivity.
        temperature : array, optional
            Mean temperature over each sample [K], scalar, (n,) or (N, n); drives the bias coefficient.
            Absent: the reference temperature (no thermal bias).
        """
        samples = check_count("n_samples", n_samples)
        h = check_range("dt", dt, 0.0, None, min_inclusive=False, unit="s")
        accel = self._per_sample("acceleration", acceleration, samples, (3,))
        temp = self._per_sample("temperature", temperature, samples)
        out = np.zeros((self.count, samples))
        self.noise_filter.advance(self.sample_index, samples, h, out)
        self.sample_index += samples
        out += self.deterministic_error(samples, acceleration=accel, temperature=temp)
        return out

    def deterministic_error(
        self, samples: int, *, acceleration: ArrayLike | None = None, temperature: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Turn-on bias, g-sensitivity and bias temperature term of the next samples [rad/s].

        Shape (N, samples), or (N, 1) when every input is held over the call (a constant acceleration
        and temperature): the same value for every sample. Arguments as for :meth:`advance`.
        """
        accel = self._per_sample("acceleration", acceleration, samples, (3,))
        temp = self._per_sample("temperature", temperature, samples)
        p = self.parameters
        accel_held = accel is None or accel.ndim == 1 or (accel.ndim == 2 and np.all(accel == accel[:1]))
        temp_held = temp is None or temp.ndim == 0 or _held(temp).shape == (1,)
        columns = 1 if accel_held and temp_held else samples
        out = np.repeat(self.turn_on_bias[:, None], columns, axis=1)
        if accel is not None:
            if accel_held:
                accel = accel.reshape(-1, 3)[0]
            g = np.stack([p[f"g_sensitivity_{axis}"] for axis in _G_AXES], axis=1)  # (N, 3)
            if accel.ndim == 1:
                out += (g @ accel)[:, None]
            elif accel.ndim == 2:
                out += g @ accel.T
            else:
                out += np.einsum("ij,itj->it", g, accel)
        if temp is not None:
            held = temp.reshape(-1)[:1] if temp_held else _held(temp)
            out += p["bias_temperature_coefficient"][:, None] * (held - p["reference_temperature"][:, None])
        return out

    def scale_factor_error(self, temperature: ArrayLike | None, samples: int) -> NDArray[np.float64]:
        """s·(T − T₀) per instance and sample (N, samples), dimensionless; 0 without a temperature.

        A temperature that is one value over the call gives a read-only broadcast of one column.
        """
        temp = self._per_sample("temperature", temperature, samples)
        if temp is None:
            return np.zeros((self.count, samples))
        p = self.parameters
        delta = _held(temp) - p["reference_temperature"][:, None]
        error = p["scale_factor_temperature_coefficient"][:, None] * delta
        return np.broadcast_to(error, (self.count, samples))

    def measure(
        self,
        true_rate: ArrayLike,
        dt: float,
        *,
        acceleration: ArrayLike | None = None,
        temperature: ArrayLike | None = None,
    ) -> MeasuredRate:
        """Measured rate of a true rate (T,) or (N, T) [rad/s]: scale factor, errors, clip, quantize last."""
        omega = np.atleast_2d(np.asarray(true_rate, dtype=np.float64))
        samples = omega.shape[1]
        if omega.shape[0] not in (1, self.count):
            raise ValueError(f"true_rate has shape {np.shape(true_rate)}; expected (T,) or ({self.count}, T)")
        if not np.all(np.isfinite(omega)):
            raise ValueError("true_rate contains NaN or infinite values; every sample must be finite")
        scale = 1.0 + self.scale_factor_error(temperature, samples)
        error = self.advance(samples, dt, acceleration=acceleration, temperature=temperature)
        rate, saturated = clip_and_quantize(
            scale * omega + error, self.parameters["quantization_step"], self.rate_range
        )
        return MeasuredRate(rate, saturated)
