"""The device under test: N single-axis devices of one part, driven by a rate profile (offline, ROS-free).

The devices are the part the node emulates (:func:`gyro_sim.device.build.build_part`, a
:class:`~gyro_sim.core.part.GyroPart`): the resonator physics with the device's white rate noise N drawn in
the stepping kernel, the IEEE 952 terms of :class:`~gyro_sim.core.errors.ErrorModel` (bias instability,
rate random walk, Gauss–Markov and turn-on bias, g-sensitivity, temperature coefficients) added to the rate
the resonator feels, the thermal physics, and the output stage (full-scale clipping, then the LSB) on both
published channels, per output sample. A block-mean record keeps only means of the published samples.

The thesis' exponential drift σ1·(exp(a_d·t) − 1) (eq. 2.10) is switched off: it grows without bound
(e^7200 over a 2-hour record; it saturates the thesis device within ten seconds) and has no datasheet
figure, so a characterisation record cannot include it. Everything else comes from the device file.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gyro_sim.core.closed_forms import drive_time_constant
from gyro_sim.core.errors import ErrorModel
from gyro_sim.core.part import draw_part_population
from gyro_sim.core.population import Population
from gyro_sim.core.rate_profiles import RateProfile
from gyro_sim.core.resonators import GyroStateSpace, state_space
from gyro_sim.core.simulator import GyroSimulator
from gyro_sim.device import Device, load_device, preset_names
from gyro_sim.device.build import build_part
from gyro_uq.characterize.bench_device import BenchRecord
from gyro_uq.characterize.errors import CharacterizationError

__all__ = [
    "BenchRecord",
    "DeviceUnderTest",
    "load_bench_device",
    "settling_time_of",
    "specified_state_space",
]

_CHUNK_SAMPLES = 20_000  # output samples per advance: bounds the (N, chunk) work arrays


def load_bench_device(spec: str) -> Device:
    """The device of a preset name or file, with the core's error turned into a :class:`CharacterizationError`."""
    try:
        return load_device(spec)
    except ValueError as error:
        raise CharacterizationError(f"--device {spec!r}: {error} (presets: {preset_names()})") from None


def settling_time_of(population: Population, demodulator_bandwidth: float) -> float:
    """Time for the drive envelope and the demodulator to settle after a start or a rate step [s].

    Ten envelope time constants 2Q/ω (docs/models.md §6.5) of the slowest device and ten low-pass time
    constants 1/(2π·bandwidth), at least 0.1 s.
    """
    p = population.parameters
    if population.model == "mass_spring":
        envelope = drive_time_constant(
            np.minimum(p["drive_quality_factor"], p["sense_quality_factor"]), p["drive_natural_frequency"]
        )
    else:
        envelope = drive_time_constant(
            0.5 / np.maximum(p["drive_damping_ratio"], p["sense_damping_ratio"]), p["natural_frequency"]
        )
    filter_time = 1.0 / (2.0 * np.pi * demodulator_bandwidth)
    return float(max(0.1, 10.0 * float(np.max(envelope)) + 10.0 * filter_time))


def specified_state_space(device: Device) -> tuple[GyroStateSpace, Population]:
    """The device file's resonator as the bench builds it (the file's values, no spread) and its population.

    What :func:`gyro_sim.device.build.build_part` draws for one device, without building the simulator: the
    live bench's response model and settling time (the node is not looked into).
    """
    fixed = {**device.resonator, **dict(device.drift_noise, drift_coefficient=0.0)}
    population = draw_part_population(device.model, 1, 0, axes="z", fixed=fixed)
    return state_space(population.model, count=None, **population.parameters), population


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
        self.first_instance = int(first_instance)
        self.part = build_part(
            device,
            self.devices,
            self.seed,
            first_device=int(first_instance),
            turn_on_seed=int(turn_on_seed),
            exponential_drift=False,
        )
        self.population: Population = self.part.population
        self.simulator: GyroSimulator = self.part.simulator
        self._settled = False

    @property
    def errors(self) -> ErrorModel:
        """The current power-on's error model (its parameters are the device's, SI)."""
        return self.part.errors

    def power_on(self, turn_on_seed: int) -> None:
        """A new power-on of the same devices: new turn-on bias and error processes (the physics keeps running).

        The resonator's white noise (drawn in the kernel from the device's noise key) is not restarted:
        only the error model knows the turn-on seed.
        """
        self.part.power_on(turn_on_seed)

    @property
    def output_rate(self) -> float:
        return self.simulator.output_rate

    @property
    def settling_time(self) -> float:
        """Time for the drive envelope and the demodulator to settle after a start or a rate step [s].

        See :func:`settling_time_of`.
        """
        return settling_time_of(self.population, self.device.demodulator_bandwidth)

    @property
    def state_space(self) -> GyroStateSpace:
        """The devices' resonator (the simulator's state space)."""
        return self.simulator.state_space

    @property
    def step(self) -> float:
        """The simulator's integration step [s]."""
        return self.simulator.step

    @property
    def reference_temperature(self) -> float:
        """T₀ of the error model's temperature terms [K]."""
        return float(np.asarray(self.errors.parameters["reference_temperature"]).ravel()[0])

    @property
    def unavailable(self) -> Mapping[str, str]:
        """Every stimulus can be given offline: empty."""
        return {}

    def settle(self) -> None:
        """Run the devices at rest until the drive amplitude and the filters have settled (once)."""
        if not self._settled:
            samples = max(1, round(self.settling_time * self.output_rate))
            self.part.advance(samples, np.zeros(samples * self.simulator.decimation), outputs=("rate",))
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
        while done < total:
            count = min(chunk, total - done)
            out = self.part.advance(
                count,
                shifted,
                acceleration=accel,
                temperature=temperature,
                outputs=("rate", "raw_rate") if raw else ("rate",),
            )
            assert out.rate is not None  # asked for in outputs
            rates.append(_block_mean(out.rate[:, 0, :], block))
            if raw:
                assert out.raw_rate is not None
                raws.append(_block_mean(out.raw_rate[:, 0, :], block))
            truths.append(_block_mean(out.true_rate[2:3], block)[0])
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
