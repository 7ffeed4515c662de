"""The emulator without DDS: input rate → N gyroscope instances on the node's clock → serialized messages.

:class:`GyroEmulator` is everything the node does except talking to DDS: it draws the population, owns
the :class:`~gyro_sim.core.simulator.GyroSimulator`, decides at each timer tick which samples are due
(:class:`~gyro_sim.realtime.SampleClock`), builds the input rate at every integration step from the
profile or the subscribed samples, advances the physics and returns the messages to publish. The node
(:mod:`gyro_sim.node`) only wires it to parameters, timers, publishers and subscriptions.

Robustness (docs/robustness.md)
-------------------------------
- **Input guards** (:mod:`gyro_sim.rate_input`): NaN/inf, |Ω| beyond ``input_limit_factor``·``rate_range``,
  stamps not increasing or more than ``input_future_tolerance`` ahead of the clock are dropped and counted;
  Ω' is clipped to ``input_angular_acceleration_limit``. Nothing the input can send poisons the state.
- **Reset with recovery**: if an instance's state or output is nevertheless non-finite after an advance,
  that instance alone is reset to rest (:meth:`GyroSimulator.reset_instances`), counted (``resets``) and
  reported at level ERROR; its Imu samples are marked invalid (``angular_velocity_covariance[0] = −1``,
  REP-145 "no estimate") until it has settled, i.e. for ``settle_time_constants`` of its slowest time
  constant (:meth:`GyroSimulator.settling_time`: resonator envelope or demodulator low-pass), rounded up to
  whole samples. A non-finite value is never published: it goes out as 0.0, marked invalid.
- **Overload** (``overload_policy``): the node is *overloaded* when its ticks have left at least one tick's
  catch-up (``max_samples_per_tick``) of due samples behind for ``overload_after`` (1 s) of clock time, and
  stays so until the backlog is zero; a shorter hiccup is caught up in full.
  ``shed_raw`` (default) then stops encoding and publishing ``imu/data_raw`` for those samples (the
  demodulated ``imu/data`` and the truth go on; counted in ``shed_raw_samples``, the stamps of the last
  shed run in ``last_shed_stamps``); ``keep_all`` publishes everything. In both, a backlog beyond
  ``max_catch_up`` is not simulated: whole ticks are skipped, their count in ``skipped_samples`` and the
  stamps of the last skipped run in ``last_skipped_stamps``. The sample grid is regular (stamp = anchor +
  k/output_rate), so a subscriber can account for every stamp: published + shed (raw only) + skipped.
  /diagnostics says WARN "overloaded …" while it lasts.
- **Duplicate emulator**: the node tells :meth:`GyroEmulator.note_publishers` how many publishers its own
  first ``imu/data`` topic has; more than one is reported at level ERROR (two emulators on one namespace).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from gyro_sim.core.part import GyroPart, draw_part_population
from gyro_sim.core.population import Population
from gyro_sim.core.simulator import GyroSimulator
from gyro_sim.messages import ImuBatchEncoder, TruthEncoder
from gyro_sim.naming import NANOSECONDS, instance_namespaces
from gyro_sim.node_parameters import EmulatorSettings
from gyro_sim.noise_model import RateNoiseModel
from gyro_sim.rate_input import InputGuards, ProfileRateSource, TimestampedRateBuffer
from gyro_sim.realtime import RealTimeStats, SampleClock, TickPlan

__all__ = ["ERROR", "OK", "WARN", "GyroEmulator", "SampleMessages"]

OK, WARN, ERROR = 0, 1, 2  # diagnostic_msgs/DiagnosticStatus levels
_PUBLISHED = ("raw_rate", "rate")  # what the Imu topics carry; the truth is the input itself


def _stamp_range(stamps: tuple[int, int] | None) -> str:
    """``"first..last"`` stamps [ns] of a run of samples, or ``"none"``."""
    return "none" if stamps is None else f"{stamps[0]}..{stamps[1]}"


@dataclass(frozen=True)
class SampleMessages:
    """One output sample of every instance, serialized.

    Attributes
    ----------
    stamp_ns : int
        Sample time [ns].
    raw : list of bytes or None
        sensor_msgs/Imu for ``imu/data_raw`` of each device; None when shed under overload.
    demodulated : list of bytes
        sensor_msgs/Imu for ``imu/data`` of each device.
    truth : bytes
        geometry_msgs/Vector3Stamped true input angular velocity, the same for every device.
    """

    stamp_ns: int
    raw: list[bytes] | None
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
        # numba.config publishes its NUMBA_* settings through globals() at import, invisible to a type checker.
        available: int = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]
        if settings.physics_threads > available:
            raise ValueError(f"physics_threads={settings.physics_threads} exceeds the {available} cores available")
        numba.set_num_threads(settings.physics_threads)
        self.population: Population = settings.draw_population()
        self.part = self._build_part(settings, self.population)
        self.simulator: GyroSimulator = self.part.simulator
        self.devices = settings.instances
        self.axis_count = self.part.axis_count
        self.temperature = settings.temperature  # [K]; from the parameter or the temperature_in topic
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
        guards = InputGuards(
            rate_limit=settings.input_limit_factor * settings.rate_range,
            angular_acceleration_limit=settings.input_angular_acceleration_limit,
            future_tolerance=settings.input_future_tolerance,
        )
        self.input_buffer = (
            TimestampedRateBuffer(guards=guards, width=self.axis_count) if settings.input_source != "profile" else None
        )
        self.input_messages_lost = 0  # reported by the middleware (QoS event message_lost)
        self.dropped_temperatures = 0  # temperature_in messages that were not a temperature
        count = self.population.count  # resonator instances: devices × axes
        self.settle_samples = np.ceil(
            settings.settle_time_constants * self.simulator.settling_time() * settings.output_rate
        ).astype(np.int64)
        self.resets = np.zeros(count, dtype=np.int64)
        self._invalid_through_slot = np.zeros(count, dtype=np.int64)  # samples up to this slot are invalid
        self.invalid_samples = 0  # instance-samples published marked invalid
        self.non_finite_values = 0  # instance-samples whose value was not finite (published as 0.0, invalid)
        self.overloaded = False
        self._behind_since_ns: int | None = None
        self.overload_episodes = 0
        self.shed_raw_samples = 0
        self.last_shed_ns: tuple[int, int] | None = None
        self.own_topic_publishers = 1
        self._previous_resets = 0
        self._last_stamp: int | None = None
        self.profile_source = ProfileRateSource(settings.profile)
        self._clock_jumps_seen = 0
        self._previous_health: dict[str, float | int | str] = {}
        self._build_encoders()
        self._warm_up()

    @staticmethod
    def _build_part(settings: EmulatorSettings, population: Population) -> GyroPart:
        return GyroPart(
            population,
            axes=settings.axes,
            error_parameters=settings.error_parameters,
            turn_on_seed=settings.turn_on_seed,
            thermal=settings.thermal,
            misalignment_stddev=settings.misalignment_stddev if settings.axes == "xyz" else 0.0,
            misalignment=settings.misalignment if settings.axes == "xyz" else None,
            output_rate=settings.output_rate,
            decimation=settings.decimation,
            rate_range=settings.rate_range,
            demodulator_bandwidth=settings.demodulator_bandwidth,
            nominal=settings.design,
        )

    def _warm_up(self) -> None:
        """Load the compiled kernels now (stepping, error processes), on a throw-away device, not at the first tick."""
        settings = self.settings
        spare = self._build_part(
            settings, draw_part_population(settings.model, 1, axes=settings.axes, fixed=settings.design)
        )
        steps = settings.decimation
        rate = np.zeros(steps) if self.axis_count == 1 else np.zeros((3, steps))
        spare.advance(1, rate, np.zeros_like(rate), temperature=settings.temperature)

    @property
    def count(self) -> int:
        """Resonator instances (devices × axes)."""
        return self.population.count

    def _build_encoders(self) -> None:
        demodulated, raw = self.noise.variances(self.simulator.drift_noise["rate_noise_density"])
        shape = (self.devices,) if self.axis_count == 1 else (self.devices, 3)
        self.rate_variance = demodulated.reshape(shape)
        self.raw_rate_variance = raw.reshape(shape)
        unsensed = self.settings.rate_range**2
        axes = self.settings.axes
        self.demodulated_encoder = ImuBatchEncoder(self.settings.frame_id, self.rate_variance, unsensed, axes)
        self.raw_encoder = ImuBatchEncoder(self.settings.frame_id, self.raw_rate_variance, unsensed, axes)
        self.truth_encoder = TruthEncoder(self.settings.frame_id)

    # ------------------------------------------------------------------------------------------ input

    def push_input(
        self,
        stamp_ns: int,
        rate: float | tuple[float, ...],
        now_ns: int = 0,
        acceleration: tuple[float, float, float] | None = None,
    ) -> bool:
        """Offer one subscribed input sample received at clock time ``now_ns``; False if dropped (counted).

        ``rate``: the rate about the sensing axis (single-axis devices) or (x, y, z) (triads) [rad/s];
        ``acceleration``: the wrapped Imu's linear acceleration (x, y, z) [m/s²], for the g-sensitivity.
        See :mod:`gyro_sim.rate_input` for the guards; ``now_ns`` = 0 skips the future-stamp check.
        """
        if self.input_buffer is None:
            return False
        return self.input_buffer.push(stamp_ns, rate, now_ns, acceleration)

    def set_temperature(self, kelvin: float) -> bool:
        """Take a temperature [K] from the temperature_in topic; False (and counted) if not finite and > 0."""
        if not (math.isfinite(kelvin) and kelvin > 0.0):
            self.dropped_temperatures += 1
            return False
        if self.settings.temperature_source == "topic":
            self.temperature = float(kelvin)
        return True

    def note_input_lost(self, count: int) -> None:
        """Count input messages the middleware reports lost before they reached the node."""
        self.input_messages_lost += int(count)

    def note_publishers(self, count: int) -> None:
        """Record how many publishers the node's own first ``imu/data`` topic has (1: only this node)."""
        self.own_topic_publishers = int(count)

    # ------------------------------------------------------------------------------------------ time

    def tick(self, now_ns: int) -> list[SampleMessages]:
        """Simulate every sample due at clock time ``now_ns`` [ns] and return their messages."""
        plan = self.clock.plan(now_ns)
        if self.clock.clock_jumps_back != self._clock_jumps_seen:
            self._clock_jumps_seen = self.clock.clock_jumps_back
            if self.input_buffer is not None:
                self.input_buffer.reset()
        if plan.backlog >= self.clock.max_samples_per_tick:
            # Behind by more than one tick can catch up: overloaded only if it lasts (not a hiccup).
            if self._behind_since_ns is None:
                self._behind_since_ns = now_ns
            if not self.overloaded and now_ns - self._behind_since_ns >= self.settings.overload_after * NANOSECONDS:
                self.overload_episodes += 1
                self.overloaded = True
        elif plan.backlog == 0:
            self._behind_since_ns = None
            self.overloaded = False
        if plan.samples == 0:
            return []
        return self._simulate(plan)

    def _simulate(self, plan: TickPlan) -> list[SampleMessages]:
        times = self.clock.step_times(plan, self.settings.decimation)
        acceleration = None
        if self.input_buffer is not None:
            anchor = self.clock.anchor_ns or 0
            rate, rate_dot = self.input_buffer.sample(times, anchor)
            middles = times.reshape(plan.samples, self.settings.decimation).mean(axis=1)
            acceleration = self.input_buffer.acceleration(middles, anchor)
            self.input_buffer.discard_before(anchor + int(times[-1] * NANOSECONDS))
        else:
            rate, rate_dot = self.profile_source.sample(times)
            if self.axis_count == 3:
                # A triad's built-in profile turns it about input_axis; the other components are 0.
                axis = "xyz".index(self.settings.input_axis)
                rate, rate_dot = (np.zeros((3, times.size)) for _ in range(2))
                rate[axis], rate_dot[axis] = self.profile_source.sample(times)
        part_output = self.part.advance(
            plan.samples,
            rate,
            rate_dot,
            acceleration=acceleration,
            temperature=self.temperature,
            outputs=_PUBLISHED,
        )
        assert part_output.raw_rate is not None and part_output.rate is not None
        # Per resonator instance (devices × axes, device-major), as the simulator holds them.
        raw_rate = part_output.raw_rate.reshape(self.count, plan.samples)
        demodulated_rate = part_output.rate.reshape(self.count, plan.samples)
        last_slot = plan.first_slot + plan.samples - 1
        finite = np.isfinite(raw_rate) & np.isfinite(demodulated_rate)
        broken = self.simulator.non_finite_instances() | ~finite.all(axis=1)
        if broken.any():
            self.simulator.reset_instances(broken)
            self.resets += broken
            self._invalid_through_slot[broken] = last_slot + self.settle_samples[broken]
        self.non_finite_values += int(np.count_nonzero(~np.isfinite(raw_rate)))
        self.non_finite_values += int(np.count_nonzero(~np.isfinite(demodulated_rate)))
        shed = self.overloaded and self.settings.overload_policy == "shed_raw"
        stamps = self.clock.stamps_ns(plan)
        if shed:
            self.shed_raw_samples += plan.samples
            first = (
                stamps[0]
                if self.last_shed_ns is None or self.last_shed_ns[1] != self._last_stamp
                else (self.last_shed_ns[0])
            )
            self.last_shed_ns = (first, stamps[-1])
        self._last_stamp = stamps[-1]
        messages = []
        single = self.axis_count == 1
        for j, stamp in enumerate(stamps):
            # A device's sample is invalid if any of its axes is settling or not finite.
            invalid = (self._invalid_through_slot >= plan.first_slot + j) | ~finite[:, j]
            invalid_devices = invalid.reshape(self.devices, self.axis_count).any(axis=1)
            self.invalid_samples += int(np.count_nonzero(invalid_devices))
            raw = part_output.raw_rate[:, 0, j] if single else part_output.raw_rate[:, :, j]
            demodulated = part_output.rate[:, 0, j] if single else part_output.rate[:, :, j]
            truth = float(part_output.true_rate[2, j]) if single else part_output.true_rate[:, j]
            messages.append(
                SampleMessages(
                    stamp_ns=stamp,
                    raw=None if shed else self.raw_encoder.encode(stamp, raw, invalid_devices),
                    demodulated=self.demodulated_encoder.encode(stamp, demodulated, invalid_devices),
                    truth=self.truth_encoder.encode(stamp, truth),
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
        if settings.turn_on_seed != old.turn_on_seed:
            self.part.power_on(settings.turn_on_seed)
        if settings.temperature_source == "parameter":
            self.temperature = settings.temperature
        drift_changed = settings.drift_noise != old.drift_noise
        if drift_changed:
            drawn = settings.draw_population()
            self.simulator.update_drift_noise(drawn.drift_noise)
            self.population = drawn
        if drift_changed or settings.frame_id != old.frame_id:
            self._build_encoders()
        return drift_changed

    def instance_parameters(self, index: int) -> dict[str, float | str]:
        """True parameters of the device at position ``index``: ``axes``, resonator, then drift/noise.

        A triad's values carry the axis as a suffix (``frequency_mismatch_x`` …), followed by its drawn
        misalignment matrix (``misalignment_<row><column>``, rows sensor axes, columns input axes).
        """
        p = self.population
        values: dict[str, float | str] = {"axes": self.settings.axes}
        suffixes = ("",) if self.axis_count == 1 else ("_x", "_y", "_z")
        for axis, suffix in enumerate(suffixes):
            i = index * self.axis_count + axis
            values.update({f"{name}{suffix}": float(v[i]) for name, v in p.parameters.items()})
            values.update({f"{name}{suffix}": float(v[i]) for name, v in p.drift_noise.items()})
        if self.axis_count == 3:
            matrix = self.part.misalignment[index]
            values.update(
                {f"misalignment_{r}{c}": float(matrix[i, j]) for i, r in enumerate("xyz") for j, c in enumerate("xyz")}
            )
        return values

    # ------------------------------------------------------------------------------------------ health

    def health(self, now_ns: int, window_clock: float) -> tuple[int, str, dict[str, float | int | str]]:
        """(level, summary, values) for /diagnostics over a window of ``window_clock`` clock seconds.

        ``level`` is :data:`OK`, :data:`WARN` (new overruns, skipped or shed samples, dropped inputs,
        saturation, no input, overloaded) or :data:`ERROR` (an instance was reset or is still settling,
        or another publisher shares this node's topics).
        """
        samples, busy, cpu, longest = self.stats.take_window()
        clock = self.clock
        simulated = samples / self.settings.output_rate
        settling = int(np.count_nonzero(self._invalid_through_slot > clock.produced))
        values: dict[str, float | int | str] = {
            "model": self.settings.model,
            "instances": self.devices,
            "axes": self.settings.axes,
            "temperature": self.temperature,
            "turn_on_seed": self.settings.turn_on_seed,
            "output_rate": self.settings.output_rate,
            "real_time_factor": simulated / window_clock if window_clock > 0 else "n/a",
            "compute_load": busy * self.settings.output_rate / samples if samples else 0.0,
            "cpu_load": cpu * self.settings.output_rate / samples if samples else 0.0,
            "longest_tick_ms": 1e3 * longest,
            "overruns": self.stats.overruns,
            "late_samples": clock.late_samples,
            "skipped_samples": clock.skipped_samples,
            "last_skipped_stamps": _stamp_range(clock.last_skipped_ns),
            "overloaded": str(self.overloaded).lower(),
            "overload_policy": self.settings.overload_policy,
            "overload_episodes": self.overload_episodes,
            "shed_raw_samples": self.shed_raw_samples,
            "last_shed_stamps": _stamp_range(self.last_shed_ns),
            "clock_jumps_back": clock.clock_jumps_back,
            "simulated_time": self.simulator.time,
            "published_samples": self.stats.samples,
            "saturated_steps": int(self.simulator.saturation_count.sum()),
            "resets": int(self.resets.sum()),
            "settling_instances": settling,
            "invalid_samples": self.invalid_samples,
            "non_finite_values": self.non_finite_values,
            "own_topic_publishers": self.own_topic_publishers,
        }
        errors = []
        resets = int(self.resets.sum())
        if resets != self._previous_resets:
            reset_now = np.flatnonzero(self.resets)
            errors.append(
                f"{resets - self._previous_resets} instance reset(s): state became non-finite (instances "
                f"{[int(self.population.instances[i]) for i in reset_now[:10]]})"
            )
        self._previous_resets = resets
        if settling:
            errors.append(f"{settling} instance(s) settling after a reset: their Imu samples are marked invalid")
        if self.own_topic_publishers > 1:
            errors.append(
                f"{self.own_topic_publishers} publishers on this node's imu/data: another emulator on the same "
                "namespace?"
            )
        problems = []
        if self.overloaded:
            shed = ", shedding imu/data_raw" if self.settings.overload_policy == "shed_raw" else ""
            problems.append(f"overloaded: cannot keep up with the clock{shed}")
        if self.input_buffer is not None:
            buffer = self.input_buffer
            drops = buffer.drops
            latest = buffer.latest_stamp
            # The future guard bounds a stamp's lead to input_future_tolerance; the age is clamped at 0 so
            # that a sample stamped slightly ahead reads as "fresh", never as a negative age.
            age = max(0.0, (now_ns - latest) / NANOSECONDS) if latest is not None else math.inf
            values.update(
                {
                    "received_inputs": buffer.received,
                    "accepted_inputs": buffer.accepted,
                    "dropped_inputs": drops.total,
                    "dropped_non_finite": drops.non_finite,
                    "dropped_beyond_rate_limit": drops.beyond_rate_limit,
                    "dropped_stamp_not_increasing": drops.stamp_not_increasing,
                    "dropped_stamp_in_future": drops.stamp_in_future,
                    "dropped_queue_overflow": drops.queue_overflow,
                    "dropped_at_clock_jump_back": drops.clock_jump_back,
                    "clipped_angular_acceleration": buffer.clipped_angular_acceleration,
                    "input_messages_lost": self.input_messages_lost,
                    "last_input_age": age if math.isfinite(age) else "no input yet",
                }
            )
            if not age <= 1.0:
                problems.append("no input for more than 1 s (rate held)")
        previous = self._previous_health
        watched = (
            ("overruns", "overruns"),
            ("skipped_samples", "skipped samples"),
            ("shed_raw_samples", "shed imu/data_raw samples"),
            ("dropped_inputs", "dropped inputs"),
            ("clipped_angular_acceleration", "clipped input angular acceleration"),
            ("input_messages_lost", "input messages lost"),
            ("saturated_steps", "saturation"),
        )
        for key, text in watched:
            if key in values and values[key] != previous.get(key, 0):
                problems.append(f"new {text}")
        self._previous_health = {key: values[key] for key, _ in watched if key in values}
        level = ERROR if errors else WARN if problems else OK
        summary = "; ".join(errors + problems) if errors or problems else "running in real time"
        return level, summary, values
