"""The emulator without DDS: input rate → N gyroscope instances on the node's clock → serialized messages.

:class:`GyroEmulator` is everything the node does except talking to DDS: it draws the population, owns
the :class:`~gyro_sim.core.simulator.GyroSimulator`, decides at each timer tick which samples are due
(:class:`~gyro_sim.realtime.SampleClock`), builds the input rate at every integration step from the
profile or the subscribed samples, advances the physics and returns the messages to publish. The node
(:mod:`gyro_sim.node`) only wires it to parameters, timers, publishers and subscriptions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from gyro_sim.core.population import Population
from gyro_sim.core.simulator import GyroSimulator
from gyro_sim.messages import ImuBatchEncoder, TruthEncoder
from gyro_sim.node_parameters import EmulatorSettings, instance_namespaces
from gyro_sim.noise_model import RateNoiseModel
from gyro_sim.rate_input import ProfileRateSource, TimestampedRateBuffer
from gyro_sim.realtime import RealTimeStats, SampleClock, TickPlan

__all__ = ["GyroEmulator", "SampleMessages"]

NANOSECONDS = 10**9
_PUBLISHED = ("raw_rate", "rate")  # what the Imu topics carry; the truth is the input itself


@dataclass(frozen=True)
class SampleMessages:
    """One output sample of every instance, serialized.

    Attributes
    ----------
    stamp_ns : int
        Sample time [ns].
    raw : list of bytes
        sensor_msgs/Imu for ``imu/data_raw`` of each instance.
    demodulated : list of bytes
        sensor_msgs/Imu for ``imu/data`` of each instance.
    truth : bytes
        geometry_msgs/Vector3Stamped true input rate, the same for every instance.
    """

    stamp_ns: int
    raw: list[bytes]
    demodulated: list[bytes]
    truth: bytes


class GyroEmulator:
    """N randomised gyroscope instances driven on the node's clock.

    Parameters
    ----------
    settings : EmulatorSettings
        The validated configuration.
    """

    def __init__(self, settings: EmulatorSettings) -> None:
        self.settings = settings
        available = numba.config.NUMBA_NUM_THREADS
        if settings.physics_threads > available:
            raise ValueError(f"physics_threads={settings.physics_threads} exceeds the {available} cores available")
        numba.set_num_threads(settings.physics_threads)
        self.population: Population = settings.draw_population()
        self.simulator = GyroSimulator(
            self.population,
            output_rate=settings.output_rate,
            decimation=settings.decimation,
            rate_range=settings.rate_range,
            demodulator_bandwidth=settings.demodulator_bandwidth,
            nominal=settings.design,
        )
        self.noise = RateNoiseModel(
            self.simulator.state_space,
            self.simulator.step,
            settings.decimation,
            settings.demodulator_bandwidth,
            self.simulator.nominal_scale_factor,
        )
        self.namespaces = instance_namespaces(settings.first_instance, settings.instances)
        self.clock = SampleClock(settings.output_rate, settings.max_catch_up, settings.max_samples_per_tick)
        self.stats = RealTimeStats(output_period=1.0 / settings.output_rate)
        self.input_buffer = TimestampedRateBuffer() if settings.input_source != "profile" else None
        self.profile_source = ProfileRateSource(settings.profile)
        self._clock_jumps_seen = 0
        self._previous_health: dict[str, float | int | str] = {}
        self._build_encoders()
        self._warm_up()

    def _warm_up(self) -> None:
        """Load the compiled stepping kernel now, on a throw-away instance, not at the first timer tick."""
        spare = GyroSimulator(
            Population.draw(self.settings.model, 1, fixed=self.settings.design),
            output_rate=self.settings.output_rate,
            decimation=self.settings.decimation,
            rate_range=self.settings.rate_range,
            demodulator_bandwidth=self.settings.demodulator_bandwidth,
        )
        spare.advance(1, np.zeros(self.settings.decimation), np.zeros(self.settings.decimation))

    @property
    def count(self) -> int:
        return self.population.count

    def _build_encoders(self) -> None:
        demodulated, raw = self.noise.variances(self.simulator.drift_noise["rate_noise_density"])
        self.rate_variance = demodulated
        self.raw_rate_variance = raw
        unsensed = self.settings.rate_range**2
        self.demodulated_encoder = ImuBatchEncoder(self.settings.frame_id, demodulated, unsensed)
        self.raw_encoder = ImuBatchEncoder(self.settings.frame_id, raw, unsensed)
        self.truth_encoder = TruthEncoder(self.settings.frame_id)

    # ------------------------------------------------------------------------------------------ input

    def push_input(self, stamp_ns: int, rate: float) -> bool:
        """Offer one subscribed input sample; False if dropped (NaN/inf, stamp not increasing)."""
        if self.input_buffer is None:
            return False
        return self.input_buffer.push(stamp_ns, rate)

    # ------------------------------------------------------------------------------------------ time

    def tick(self, now_ns: int) -> list[SampleMessages]:
        """Simulate every sample due at clock time ``now_ns`` [ns] and return their messages."""
        plan = self.clock.plan(now_ns)
        if self.clock.clock_jumps_back != self._clock_jumps_seen:
            self._clock_jumps_seen = self.clock.clock_jumps_back
            if self.input_buffer is not None:
                self.input_buffer.reset()
        if plan.samples == 0:
            return []
        return self._simulate(plan)

    def _simulate(self, plan: TickPlan) -> list[SampleMessages]:
        times = self.clock.step_times(plan, self.settings.decimation)
        if self.input_buffer is not None:
            anchor = self.clock.anchor_ns or 0
            rate, rate_dot = self.input_buffer.sample(times, anchor)
            self.input_buffer.discard_before(anchor + int(times[-1] * NANOSECONDS))
        else:
            rate, rate_dot = self.profile_source.sample(times)
        output = self.simulator.advance(plan.samples, rate, rate_dot, outputs=_PUBLISHED)
        messages = []
        for j, stamp in enumerate(self.clock.stamps_ns(plan)):
            messages.append(
                SampleMessages(
                    stamp_ns=stamp,
                    raw=self.raw_encoder.encode(stamp, output.raw_rate[:, j]),
                    demodulated=self.demodulated_encoder.encode(stamp, output.rate[:, j]),
                    truth=self.truth_encoder.encode(stamp, float(output.true_rate[j])),
                )
            )
        return messages

    # ------------------------------------------------------------------------------------------ parameters

    def apply(self, settings: EmulatorSettings) -> bool:
        """Take over run-time changes (profile, drift/noise, frame_id); True if the true parameters changed.

        Read-only parameters are rejected by ROS before this is called; they must be equal here.
        """
        old = self.settings
        self.settings = settings
        if (settings.profile_kind, settings.profile) != (old.profile_kind, old.profile):
            self.profile_source = ProfileRateSource(settings.profile, origin=self.clock.elapsed)
        drift_changed = settings.drift_noise != old.drift_noise
        if drift_changed:
            drawn = settings.draw_population()
            self.simulator.update_drift_noise(drawn.drift_noise)
            self.population = drawn
        if drift_changed or settings.frame_id != old.frame_id:
            self._build_encoders()
        return drift_changed

    def instance_parameters(self, index: int) -> dict[str, float]:
        """True parameters of the instance at position ``index``: resonator, then drift/noise."""
        p = self.population
        return {
            **{name: float(v[index]) for name, v in p.parameters.items()},
            **{name: float(v[index]) for name, v in p.drift_noise.items()},
        }

    # ------------------------------------------------------------------------------------------ health

    def health(self, now_ns: int, window_clock: float) -> tuple[bool, str, dict[str, float | int | str]]:
        """(ok, summary, values) for /diagnostics over a window of ``window_clock`` clock seconds."""
        samples, busy, cpu, longest = self.stats.take_window()
        clock = self.clock
        simulated = samples / self.settings.output_rate
        values: dict[str, float | int | str] = {
            "model": self.settings.model,
            "instances": self.count,
            "output_rate": self.settings.output_rate,
            "real_time_factor": simulated / window_clock if window_clock > 0 else "n/a",
            "compute_load": busy * self.settings.output_rate / samples if samples else 0.0,
            "cpu_load": cpu * self.settings.output_rate / samples if samples else 0.0,
            "longest_tick_ms": 1e3 * longest,
            "overruns": self.stats.overruns,
            "late_samples": clock.late_samples,
            "skipped_samples": clock.skipped_samples,
            "clock_jumps_back": clock.clock_jumps_back,
            "simulated_time": self.simulator.time,
            "published_samples": self.stats.samples,
            "saturated_steps": int(self.simulator.saturation_count.sum()),
        }
        problems = []
        if self.input_buffer is not None:
            drops = self.input_buffer.drops
            latest = self.input_buffer.latest_stamp
            age = (now_ns - latest) / NANOSECONDS if latest is not None else math.inf
            values.update(
                {
                    "accepted_inputs": self.input_buffer.accepted,
                    "dropped_inputs": drops.total,
                    "dropped_non_finite": drops.non_finite,
                    "dropped_stamp_not_increasing": drops.stamp_not_increasing,
                    "last_input_age": age if math.isfinite(age) else "no input yet",
                }
            )
            if not age <= 1.0:
                problems.append("no input for more than 1 s (rate held)")
        previous = self._previous_health
        for key, text in (
            ("overruns", "overruns"),
            ("skipped_samples", "skipped samples"),
            ("dropped_inputs", "dropped inputs"),
            ("saturated_steps", "saturation"),
        ):
            if key in values and values[key] != previous.get(key, 0):
                problems.append(f"new {text}")
        self._previous_health = {k: values[k] for k in ("overruns", "skipped_samples", "saturated_steps")}
        if "dropped_inputs" in values:
            self._previous_health["dropped_inputs"] = values["dropped_inputs"]
        summary = "; ".join(problems) if problems else "running in real time"
        return not problems, summary, values
