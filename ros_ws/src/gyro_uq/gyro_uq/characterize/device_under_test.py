"""The device under test: N single-axis devices of one part, driven by a rate profile (offline, ROS-free).

How the device is composed today (until :class:`~gyro_sim.core.simulator.GyroSimulator` integrates the
error model; docs/characterize.md): the simulator steps the resonator physics with the device's white
rate noise N (its ``DriftNoiseParameters.rate_noise_density``, drawn in the kernel) and returns the
calibrated and raw rates; :class:`~gyro_sim.core.errors.ErrorModel` (with its own ``rate_noise_density``
left 0, so N is not counted twice) then adds, per output sample, the IEEE 952 terms (bias instability,
rate random walk, Gauss–Markov and turn-on bias, g-sensitivity, bias temperature coefficient), scales by
the scale-factor temperature coefficient, clips to the full-scale range and quantizes. The same error
realisation is added to both channels. The error terms are therefore output-referred here (not filtered by
the resonator and the demodulator); at the averaging times and frequencies the procedures read them
(τ >= 0.1 s, well inside the bandwidth) that makes no difference.

The thesis' exponential drift σ1·(exp(a_d·t) − 1) (eq. 2.10) is switched off: it grows without bound
(e^7200 over a 2-hour record; it saturates the thesis device within ten seconds) and has no datasheet
figure, so a characterisation record cannot include it. Everything else comes from the device file.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gyro_sim.core.closed_forms import drive_time_constant
from gyro_sim.core.errors import ErrorModel, clip_and_quantize
from gyro_sim.core.population import Population
from gyro_sim.core.rate_profiles import RateProfile
from gyro_sim.core.simulator import GyroSimulator
from gyro_sim.device import Device, load_device, preset_names
from gyro_uq.characterize.errors import CharacterizationError

__all__ = ["BenchRecord", "DeviceUnderTest", "load_bench_device"]

_CHUNK_SAMPLES = 20_000  # output samples per advance: bounds the (N, chunk) work arrays


def load_bench_device(spec: str) -> Device:
    """The device of a preset name or file, with the core's error turned into a :class:`CharacterizationError`."""
    try:
        return load_device(spec)
    except ValueError as error:
        raise CharacterizationError(f"--device {spec!r}: {error} (presets: {preset_names()})") from None


@dataclasses.dataclass(frozen=True)
class BenchRecord:
    """One record of N devices at the output rate (or block means of it).

    Attributes
    ----------
    time : ndarray, shape (T,)
        End of each sample [s], from the start of the record.
    true_rate : ndarray, shape (T,)
        Mean input rate over each sample [rad/s].
    rate : ndarray, shape (N, T)
        Calibrated rate output [rad/s] (the device's ``imu/data``).
    raw_rate : ndarray, shape (N, T) or None
        Raw (uncalibrated) channel [rad/s], if asked for.
    sample_rate : float
        Samples per second of this record [Hz].
    """

    time: NDArray[np.float64]
    true_rate: NDArray[np.float64]
    rate: NDArray[np.float64]
    raw_rate: NDArray[np.float64] | None
    sample_rate: float


class DeviceUnderTest:
    """N devices of one part (instances first_instance … + N − 1 of ``seed``), powered on with ``turn_on_seed``.

    Parameters
    ----------
    device : Device
        The part (:func:`gyro_sim.device.load_device`).
    devices : int
        Number of devices N, >= 1.
    seed : int
        Population seed: device i of a seed is the same device in every run and batch size.
    turn_on_seed : int
        The power-on (a new value is a new turn-on bias and new error-process realisations).
    block_errors : bool
        In block-mean records (:meth:`run` with ``block`` > 1) advance the error model once per block
        where the output stage is linear (see :func:`_output_stage_is_linear`); False advances it per
        output sample always (the same law, another realisation; kept for the benchmark and the test).
    first_instance : int
        Index of the first device in the seed's population, >= 0 (a range of a population run in pieces).
    """

    def __init__(
        self,
        device: Device,
        devices: int = 1,
        seed: int = 0,
        turn_on_seed: int = 0,
        *,
        block_errors: bool = True,
        first_instance: int = 0,
    ) -> None:
        if int(devices) != devices or devices < 1:
            raise CharacterizationError(f"devices={devices!r}; allowed: a whole number >= 1")
        if int(seed) != seed or seed < 0:
            raise CharacterizationError(f"seed={seed!r}; allowed: a whole number >= 0")
        if int(first_instance) != first_instance or first_instance < 0:
            raise CharacterizationError(f"first_instance={first_instance!r}; allowed: a whole number >= 0")
        self.device = device
        self.devices = int(devices)
        self.seed = int(seed)
        drift = dict(device.drift_noise, drift_coefficient=0.0)
        self.population = Population.draw(
            device.model,
            self.devices,
            self.seed,
            fixed={**device.resonator, **drift},
            first_instance=int(first_instance),
        )
        self.simulator = GyroSimulator(
            self.population,
            output_rate=device.output_rate,
            rate_range=device.rate_range,
            demodulator_bandwidth=device.demodulator_bandwidth,
            nominal=dict(device.resonator),
        )
        self.errors = self._error_model(turn_on_seed)
        self.block_errors = bool(block_errors)
        self._settled = False

    def _error_model(self, turn_on_seed: int) -> ErrorModel:
        return ErrorModel.for_population(
            self.population,
            {**self.device.error_parameters, "rate_noise_density": 0.0},
            turn_on_seed=turn_on_seed,
            rate_range=self.device.rate_range,
        )

    def power_on(self, turn_on_seed: int) -> None:
        """A new power-on of the same devices: new turn-on bias and error processes (the physics keeps running).

        The resonator's white noise (drawn in the kernel from the device's noise key) is not restarted:
        only the error model knows the turn-on seed today.
        """
        self.errors = self._error_model(turn_on_seed)

    @property
    def output_rate(self) -> float:
        return self.simulator.output_rate

    @property
    def settling_time(self) -> float:
        """Time for the drive envelope and the demodulator to settle after a start or a rate step [s].

        Ten envelope time constants 2Q/ω (docs/models.md §6.5) and ten low-pass time constants, at least 0.1 s.
        """
        p = self.population.parameters
        if self.population.model == "mass_spring":
            envelope = drive_time_constant(
                np.minimum(p["drive_quality_factor"], p["sense_quality_factor"]), p["drive_natural_frequency"]
            )
        else:
            envelope = drive_time_constant(
                0.5 / np.maximum(p["drive_damping_ratio"], p["sense_damping_ratio"]), p["natural_frequency"]
            )
        filter_time = 1.0 / (2.0 * np.pi * self.device.demodulator_bandwidth)
        return float(max(0.1, 10.0 * float(np.max(envelope)) + 10.0 * filter_time))

    def settle(self) -> None:
        """Run the devices at rest until the drive amplitude and the filters have settled (once)."""
        if not self._settled:
            samples = max(1, round(self.settling_time * self.output_rate))
            self.simulator.advance(samples, np.zeros(samples * self.simulator.decimation), outputs=("rate",))
            self._settled = True

    def run(
        self,
        rate: RateProfile,
        duration: float,
        *,
        raw: bool = False,
        block: int = 1,
        acceleration: ArrayLike | None = None,
        temperature: float | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> BenchRecord:
        """Drive the devices with ``rate`` for ``duration`` seconds and return their outputs.

        Parameters
        ----------
        rate : RateProfile
            Input rate Ω(t) [rad/s], t from the start of this record.
        duration : float
            [s], rounded to whole blocks of output samples.
        raw : bool
            Also return the raw channel.
        block : int
            Return means of ``block`` consecutive output samples (sample rate output_rate/block); long
            static records are kept this way without holding every sample.
        acceleration : array, optional
            Constant linear acceleration (x, y, z) [m/s²] in the sensor frame, drives the g-sensitivity.
        temperature : float, optional
            Constant temperature [K] (default: the device's reference temperature).
        progress : callable, optional
            Called with the number of output samples done after each chunk.
        """
        if not (np.isfinite(duration) and duration > 0.0):
            raise CharacterizationError(f"record duration={duration!r} s; allowed: a finite duration > 0 s")
        self.settle()
        block = int(block)
        blocks = max(1, round(duration * self.output_rate / block))
        total = blocks * block
        start = self.simulator.time
        shifted = _Shifted(rate, start)
        chunk = max(block, (_CHUNK_SAMPLES // block) * block)
        accel = None if acceleration is None else np.asarray(acceleration, dtype=np.float64)
        rates, raws, truths = [], [], []
        done = 0
        dt = 1.0 / self.output_rate
        while done < total:
            count = min(chunk, total - done)
            out = self.simulator.advance(count, shifted, outputs=("rate", "raw_rate") if raw else ("rate",))
            temp = None if temperature is None else np.full(count, float(temperature))
            scale = 1.0 + self.errors.scale_factor_error(temp, count)
            lsb = self.errors.parameters["quantization_step"]
            full_scale = self.device.rate_range
            assert out.rate is not None  # asked for in outputs
            if block > 1 and self.block_errors and _output_stage_is_linear(out.rate, lsb, full_scale):
                # Only the block means are kept, and the output stage acts linearly on these samples, so the
                # error's block mean is all that counts: one exact advance over each block (the same law as
                # the mean of its per-sample means) instead of block-many, which cost 20x the physics.
                per_block = self.errors.advance(
                    count // block, dt * block, acceleration=accel, temperature=None if temp is None else temp[::block]
                )
                error = np.repeat(per_block, block, axis=1)
            else:
                error = self.errors.advance(count, dt, acceleration=accel, temperature=temp)
            rates.append(_block_mean(clip_and_quantize(scale * out.rate + error, lsb, full_scale)[0], block))
            if raw:
                assert out.raw_rate is not None
                raws.append(_block_mean(clip_and_quantize(scale * out.raw_rate + error, lsb, full_scale)[0], block))
            truths.append(_block_mean(np.atleast_2d(out.true_rate)[:1], block)[0])
            done += count
            if progress is not None:
                progress(count)
        fs = self.output_rate / block
        return BenchRecord(
            time=(np.arange(blocks, dtype=np.float64) + 1.0) / fs,
            true_rate=np.concatenate(truths),
            rate=np.concatenate(rates, axis=1),
            raw_rate=np.concatenate(raws, axis=1) if raw else None,
            sample_rate=fs,
        )


def _output_stage_is_linear(rate: NDArray[np.float64], lsb: ArrayLike, full_scale: float) -> bool:
    """Whether clipping and rounding leave block means of rate + error depending on the error's block mean alone.

    No clipping: every sample within half the full-scale range (the error processes move by orders of
    magnitude less than the other half within a block). Rounding dithered: the sample-to-sample noise of
    every device, std(diff)/√2, at least one LSB, so the rounding error is uniform, white and independent
    of the signal (its characteristic function at 2π/q is below e^{−2π²}); a low-passed noise below one LSB
    (icm42688p: 0.3 LSB) fails this and keeps the per-sample error.
    """
    if np.max(np.abs(rate)) >= 0.5 * full_scale:
        return False
    step = np.asarray(lsb, dtype=np.float64)
    if np.all(step == 0.0):
        return True
    return bool(np.all(np.std(np.diff(rate, axis=1), axis=1) / np.sqrt(2.0) >= step))


def _block_mean(values: NDArray[np.float64], block: int) -> NDArray[np.float64]:
    if block == 1:
        return values
    n, t = values.shape
    return values.reshape(n, t // block, block).mean(axis=2)


@dataclasses.dataclass(frozen=True)
class _Shifted:
    """A profile started at simulator time ``start``: Ω(t − start)."""

    profile: RateProfile
    start: float

    def rate(self, t: ArrayLike) -> NDArray[np.float64]:
        return self.profile.rate(np.asarray(t) - self.start)

    def rate_dot(self, t: ArrayLike) -> NDArray[np.float64]:
        return self.profile.rate_dot(np.asarray(t) - self.start)
