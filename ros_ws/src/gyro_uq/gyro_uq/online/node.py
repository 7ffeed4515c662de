"""`gyro_uq_node` / `python -m gyro_uq` / `ros2 run gyro_uq node`: Monte Carlo statistics across emulator instances.

A thin shell: the statistics are :class:`~gyro_uq.stats.accumulator.UqAccumulator` (ROS-free, mergeable),
the parameters :mod:`gyro_uq.online.config`, the messages :mod:`gyro_uq.online.messages`. This node only
subscribes, batches and publishes.

Subscribed (reliable, keep-last ``qos_depth``; ``raw=True``, the two needed fields are read straight from
the CDR bytes by :mod:`gyro_uq.bag.cdr`), per instance namespace ``<ns>`` (see :mod:`gyro_uq.online.config`):

- ``<ns>/imu/data`` and ``<ns>/imu/data_raw`` (sensor_msgs/Imu): the channels ``data`` and ``raw``;
- ``<ns>/truth/angular_velocity`` (geometry_msgs/Vector3Stamped): the truth (only the first instance's
  with ``truth_mode`` shared, the default: one emulator feeds all its instances the same input);
- ``<ns>/true_parameters`` (diagnostic_msgs/DiagnosticStatus, transient local): kept as metadata.

With ``axes:=xyz`` (triads, as the emulator's parameter of that name) each Imu message carries x, y and z
and the truth the full rate vector; all three components are read and every statistic is per axis: the
tables go out on ``~/<stream>/<axis>/…`` (``~/data/x/instances``, …) and the summary's channels are
``data/x`` … ``raw/z`` (:mod:`gyro_uq.stats.axes`). An instance whose ``true_parameters`` announce other
``axes`` than the node's is reported (log and WARN status): its statistics would be of the wrong components.

Published (documented in :mod:`gyro_uq.online.messages`): ``~/<channel>/ensemble``,
``~/<channel>/instances``, ``~/<channel>/convergence/time_points``, ``~/<channel>/convergence/paths``
(std_msgs/Float64MultiArray, every ``publish_period``) and a status on ``/diagnostics``. At shutdown
(SIGINT/SIGTERM) the remaining samples are processed, the statistics are published once more and
``uq_summary.json`` + ``uq_summary.md`` are written to ``summary_dir``.

With ``record_path`` the node is also the recorder (one process, one subscription per topic: the
cheapest way to record and process 100 instances at 200 Hz): every message it receives or publishes is
written to a rosbag2-compatible MCAP bag (:class:`~gyro_uq.bag.BagWriter`), ``record_all`` adds every
other visible topic through a :class:`~gyro_uq.bag.recorder.BagRecorder` in the same executor, and the
instances' true parameters and seed are stored as MCAP metadata records ``gyro_sim/true_parameters/<ns>``
and ``gyro_sim/run``, the UQ settings as ``gyro_uq/settings`` and the final summary as ``gyro_uq/summary``.
The log time of a message is its wall-clock receive time.

Which instances (:mod:`gyro_uq.online.config`): ``namespaces`` (an explicit list) wins; else ``instances`` > 0
subscribes to that many instances in the emulator's naming from ``first_instance`` (``gyro_005`` … for
``first_instance:=5``; no namespace for a single instance), before they exist, so no early sample is
missed; else (``instances`` 0, the default) instances are *discovered*: every topic
``<emulator_namespace>/<ns>/<imu_topic>`` whose ``<ns>`` fully matches ``namespace_pattern``. A node
aimed at instances that do not exist says so: WARN "nothing received from N expected instances", and a
summary that states that nothing was received (``received_nothing``; ``lossless`` false).

Bounded memory: the per-time ensemble rows are published once final (``late_after``), recorded with
everything the node publishes, kept ``ensemble_window`` [s] longer (for late samples and the summary's
tail) and then released; the run-level state (per instance temporal moments, fits, the convergence table
up to ``convergence_max_points``, loss counters) is all that grows, and it grows with the number of
instances and of loss events, not with run time. ``python -m gyro_uq.merge`` combines the run-level state
of parts that cover different instances exactly.

Liveness (:mod:`gyro_uq.stats.liveness`): a stream silent for ``stale_timeout`` [s] (node clock; with
``use_sim_time`` the ``/clock``) makes the status WARN and its overdue samples count as ``silent`` loss;
after ``dead_timeout`` the status is ERROR. Restarts (:mod:`gyro_uq.stats.segments`): stamps that jump by more
than ``segment_gap`` [s], or ``true_parameters`` published again by an instance that was silent, start a
new run segment with its own statistics; the summary lists the segments. The samples of a stream that
resumes after a silence wait up to ``restart_hold`` [s] for that announcement (:mod:`gyro_uq.stats.resume`):
a restarted emulator's first samples can arrive before its ``true_parameters``, and they are the new
segment's, not the old one's.
"""

from __future__ import annotations

import json
import re
import sys
import time
from collections.abc import Callable, Hashable, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64MultiArray

from gyro_sim.naming import instance_index, join_topic
from gyro_sim.shutdown import shutdown, spin_until_stopped, stop_on_signals
from gyro_uq.bag.cdr import extract_imu_rates, extract_stamped_vector
from gyro_uq.bag.errors import BagError
from gyro_uq.bag.metadata_records import RUN_RECORD, parameter_records
from gyro_uq.bag.qos import QosProfile
from gyro_uq.bag.writer import BagWriter
from gyro_uq.online.config import UQ_PARAMETERS, UqNodeConfig
from gyro_uq.online.messages import (
    ENSEMBLE_FIELDS,
    INSTANCE_FIELDS,
    PATHS_FIELDS,
    TIME_POINTS_FIELDS,
    key_values_to_dict,
    table_to_multiarray,
    uq_status,
)
from gyro_uq.stats.accumulator import CHANNELS, SHARED, UqAccumulator
from gyro_uq.stats.axes import channel_names
from gyro_uq.stats.liveness import DEAD, NEVER, STALE, Liveness, LivenessReport
from gyro_uq.stats.resume import ResumeHold
from gyro_uq.stats.segments import SegmentedRun
from gyro_uq.stats.summary import summary_markdown

__all__ = ["NODE_NAME", "UqNode", "main"]

NODE_NAME = "gyro_uq"
SUMMARY_JSON = "uq_summary.json"
SUMMARY_MD = "uq_summary.md"
_DRAIN_S = 0.3  # after the stop: let in-flight messages (and the final /diagnostics) reach the recorder


def _descriptor(name: str) -> ParameterDescriptor:
    p = UQ_PARAMETERS[name]
    unit = f" [{p.unit}]" if p.unit else ""
    descriptor = ParameterDescriptor(name=name, description=f"{p.description}{unit}", read_only=True)
    if isinstance(p.default, tuple):
        descriptor.type = ParameterType.PARAMETER_STRING_ARRAY
    return descriptor


class UqNode(Node):
    """Subscribes to N emulator instances and publishes their Monte Carlo statistics.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``cli_args``, ``parameter_overrides``).

    Raises
    ------
    ValueError
        If a parameter value is invalid (the message names it).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for name, p in UQ_PARAMETERS.items():
            default = list(p.default) if isinstance(p.default, tuple) else p.default
            self.declare_parameter(name, default, _descriptor(name))
        values = {name: self.get_parameter(name).value for name in UQ_PARAMETERS}
        self.config = config = UqNodeConfig.from_values(values)
        self.run = SegmentedRun(
            config.settings(), config.time_origin_ns or None, config.segment_gap, on_close=self._publish_final_rows
        )
        self.liveness = Liveness(config.stale_timeout, config.dead_timeout, config.sample_period_ns)
        # Messages of streams that resume after a silence, until it is known whether they start a new segment.
        self._hold: ResumeHold[bytes] = ResumeHold(config.restart_hold)
        # Timers on the steady clock: with use_sim_time the liveness follows /clock (a paused simulation is
        # not a dead emulator), but processing, publication and shutdown must not stop with it.
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._streams = {"data": config.imu_topic, "truth": config.truth_topic}
        if config.raw_topic.strip("/"):
            self._streams["raw"] = config.raw_topic
        # Received serialized messages per (stream, instance), taken in batches by the process timer.
        self._buffers: dict[tuple[str, int], list[bytes]] = {}
        self._received: dict[str, int] = dict.fromkeys(self._streams, 0)
        self._rate_window: tuple[float, dict[str, int]] = (time.monotonic(), dict(self._received))
        self._rates: dict[str, float] = {}
        self._namespaces: dict[str, int] = {}
        self._instance_subscriptions: dict[str, Any] = {}
        self._truth_subscribed = False
        self._axes_mismatch: dict[str, str] = {}  # instance namespace -> the axes it announced
        self.writer: BagWriter | None = None
        if config.record_path:
            self.writer = BagWriter(
                config.record_path,
                flush_interval_s=config.record_flush_interval,
                max_bag_size=config.max_bag_size,
                max_bag_duration=config.max_bag_duration,
            )
            self.writer.add_metadata(
                "gyro_uq/settings",
                {
                    "parameters": json.dumps(
                        {k: list(v) if isinstance(v, tuple | list) else v for k, v in values.items()}
                    ),
                    "uq_settings": json.dumps(config.settings().to_dict()),
                    "truth_mode": config.truth_mode,
                },
            )
            self._flush_timer = self.create_timer(
                max(config.record_flush_interval / 4, 0.02), self.writer.maybe_flush, clock=self._steady
            )
        self._recorded_topics: set[str] = set()
        self._run_recorded = False

        self._stream_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=config.qos_depth, reliability=ReliabilityPolicy.RELIABLE
        )
        self._latched_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        publish_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self._stat_publishers: dict[str, Any] = {}
        for channel in channel_names(config.axes, [c for c in CHANNELS if c in self._streams]):
            for table in ("ensemble", "instances", "convergence/time_points", "convergence/paths"):
                name = f"~/{channel}/{table}"
                publisher = self.create_publisher(Float64MultiArray, name, publish_qos)
                self._stat_publishers[f"{channel}/{table}"] = publisher
        self._diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._publish_qos = publish_qos

        fixed = config.fixed_namespaces()
        if fixed is not None:
            for position, namespace in enumerate(fixed):
                self._add_instance(namespace, instance_index(namespace, position, config.first_instance))
        else:
            self._discovery_timer = self.create_timer(config.discovery_period, self.discover, clock=self._steady)
        self._process_timer = self.create_timer(config.process_period, self.process, clock=self._steady)
        self._publish_timer = self.create_timer(config.publish_period, self.publish_statistics, clock=self._steady)
        mode = "discovering instances" if fixed is None else f"{len(fixed)} instances"
        self.get_logger().info(
            f"Monte Carlo statistics of {mode} at {config.output_rate:g} Hz, channels "
            f"{', '.join(c for c in ('data', 'raw') if c in self._streams)}, truth {config.truth_mode}, "
            f"axes {config.axes}" + (f", recording to {config.record_path}" if config.record_path else "")
        )

    # ------------------------------------------------------------------------------------------ topics

    def recorder_exclude_patterns(self) -> tuple[str, ...]:
        """Regexes of the topics this node writes to the bag itself (a same-process recorder leaves them out).

        Its statistics topics, and every instance topic it may subscribe to: the rate channels and the
        true parameters, and the truth topics with ``truth_mode`` per_instance. With shared truth the
        recorder may select every truth topic, the one the node subscribes to included: the bag's topic
        claim (:meth:`~gyro_uq.bag.writer.BagWriter.claim`) gives that one to whichever subscribes first,
        so it is recorded once and from the first message either receives (not only after the
        recorder's graph discovery found it). ``record_exclude`` is added.
        """
        config = self.config
        fixed = config.fixed_namespaces()
        instance = "|".join(re.escape(n) for n in fixed) if fixed is not None else config.namespace_pattern
        names = [config.imu_topic, config.parameters_topic]
        if "raw" in self._streams:
            names.append(config.raw_topic)
        if config.truth_mode == "per_instance":
            names.append(config.truth_topic)
        prefix = re.escape(join_topic(config.emulator_namespace, "", "").rstrip("/"))
        alternatives = "|".join(re.escape(n.strip("/")) for n in names)
        patterns = [f"{prefix}/(?:{instance})/(?:{alternatives})" if instance else f"{prefix}/(?:{alternatives})"]
        if fixed is not None and "" in fixed:
            patterns.append(f"{prefix}/(?:{alternatives})")
        patterns += [re.escape(p.topic_name) for p in self._stat_publishers.values()]
        if config.record_exclude:
            patterns.append(config.record_exclude)
        return tuple(patterns)

    def discover(self) -> None:
        """Subscribe to instances that appeared in the graph (when no fixed list is given)."""
        for topic, _ in self.get_topic_names_and_types():
            namespace = self.config.discovered_namespace(topic)
            if namespace is not None and namespace not in self._namespaces:
                index = instance_index(namespace, len(self._namespaces), self.config.first_instance)
                self._add_instance(namespace, index)

    @property
    def accumulator(self) -> UqAccumulator:
        """The statistics of the current run segment."""
        return self.run.current

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _add_instance(self, namespace: str, instance: int) -> None:
        config = self.config
        self._namespaces[namespace] = instance
        for stream, name in self._streams.items():
            if stream == "truth":
                if config.truth_mode == "shared" and self._truth_subscribed:
                    continue
                self._truth_subscribed = True
                key = SHARED if config.truth_mode == "shared" else instance
                self._subscribe_samples(config.topic(namespace, name), Vector3Stamped, "truth", key)
            else:
                self._subscribe_samples(config.topic(namespace, name), Imu, stream, instance)
                self.run.expect(stream, instance)
                self.liveness.expect([(stream, instance)], self._now_ns())
        topic = config.topic(namespace, config.parameters_topic)
        self._instance_subscriptions[topic] = self.create_subscription(
            DiagnosticStatus, topic, self._parameters_callback(topic, namespace, instance), self._latched_qos, raw=True
        )

    def _subscribe_samples(self, topic: str, cls: type, stream: str, key: int) -> None:
        buffer: list[bytes] = []
        self._buffers[(stream, key)] = buffer
        # A shared truth topic may also be selected by the same-process recorder: the first to claim it
        # records it (see recorder_exclude_patterns).
        record = self.writer is not None and self.writer.claim(topic)
        self._instance_subscriptions[topic] = self.create_subscription(
            cls, topic, self._sample_callback(topic, cls, buffer, record), self._stream_qos, raw=True
        )

    def _sample_callback(self, topic: str, cls: type, buffer: list[bytes], record: bool) -> Callable[[bytes], None]:
        if self.writer is None or not record:
            # The whole callback is a C-level list append: the cheapest possible per-message work.
            return buffer.append
        append, write, now = buffer.append, self.writer.write, time.time_ns
        type_name = f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"

        def append_and_write(data: bytes) -> None:
            if topic not in self._recorded_topics:
                self._register(topic, type_name)
            append(data)
            write(topic, data, now())

        return append_and_write

    def _parameters_callback(self, topic: str, namespace: str, instance: int) -> Callable[[bytes], None]:
        def on_parameters(data: bytes) -> None:
            status = deserialize_message(data, DiagnosticStatus)
            values = key_values_to_dict(status.values)
            name = namespace or status.name or f"instance_{instance}"
            self._check_axes(name, values.get("axes"))
            record = f"true_parameters/{name}"
            if record in self.accumulator.metadata and self._silent(instance):
                # Announced again after its samples had stopped: a new emulator process (a restart). The
                # samples still buffered, and those held since its streams resumed (they may arrive before
                # this announcement), are the new process's: they go to the new segment.
                self.run.new_segment(f"{name} published true_parameters again after being silent")
                self.liveness.restart(self._now_ns())
                held, waited = self._hold.held_count(), self._hold.held_for(time.monotonic())
                self.get_logger().warning(
                    f"run segment {self.run.index} started: {self.run.reason}"
                    + (f" ({held} samples received up to {waited:.3f} s before it are its first)" if held else "")
                )
            self.accumulator.add_metadata(record, values)
            origin = values.get("time_origin_ns")
            if origin and self.accumulator.origin_ns is None:
                self.accumulator.set_origin(int(origin))
            if self.writer is not None:
                self._register(topic, "diagnostic_msgs/msg/DiagnosticStatus")
                self.writer.write(topic, data, time.time_ns())
                for record, content in parameter_records(name, values).items():
                    if record == RUN_RECORD:
                        if self._run_recorded:
                            continue
                        self._run_recorded = True
                        content = {**content, "instances": str(len(self._namespaces))}
                    self.writer.add_metadata(record, content)

        return on_parameters

    def _check_axes(self, name: str, announced: str | None) -> None:
        """Report an instance whose emulator announces other axes than this node reads (once per instance)."""
        if announced is None or announced == self.config.axes:
            self._axes_mismatch.pop(name, None)
            return
        if name not in self._axes_mismatch:
            self.get_logger().warning(
                f"{name} announces axes={announced!r} in its true_parameters but this node has "
                f"axes={self.config.axes!r}: its statistics are of the wrong components; set axes:={announced}"
            )
        self._axes_mismatch[name] = announced

    def axes_problems(self) -> list[str]:
        """Status text for instances whose announced axes differ from the node's (empty if none)."""
        if not self._axes_mismatch:
            return []
        names = sorted(self._axes_mismatch)
        shown = ", ".join(f"{n} ({self._axes_mismatch[n]})" for n in names[:5])
        more = f" and {len(names) - 5} more" if len(names) > 5 else ""
        return [f"axes mismatch: node has axes={self.config.axes}, instances announce other axes: {shown}{more}"]

    def _silent(self, instance: int) -> bool:
        """True if every rate stream of ``instance`` has been silent for at least ``stale_timeout``."""
        now = self._now_ns()
        silences = [self.liveness.silent_for((c, instance), now) for c in CHANNELS if c in self._streams]
        return bool(silences) and min(silences) >= self.config.stale_timeout

    def _register(self, topic: str, type_name: str, qos: Sequence[QosProfile] | None = None) -> None:
        """Declare a topic in the bag with the QoS its publishers offer (as rosbag2 records them)."""
        assert self.writer is not None
        if qos is None:
            infos = self.get_publishers_info_by_topic(topic)
            qos = [QosProfile.from_rclpy(i.qos_profile) for i in infos]
            hashes = {str(i.topic_type_hash) for i in infos}
            announced = hashes.pop() if len(hashes) == 1 else None
        else:
            announced = None
        self.writer.add_topic(
            topic,
            type_name,
            list(qos) or None,
            type_description_hash=announced if announced and announced.startswith("RIHS") else None,
        )
        self._recorded_topics.add(topic)

    # ------------------------------------------------------------------------------------------ processing

    def process(self, release: bool = False) -> None:
        """Parse every buffered message and feed the accumulator (vectorised per stream).

        The messages of a stream that resumes after ``stale_timeout`` of silence are held first, up to
        ``restart_hold`` (:mod:`gyro_uq.stats.resume`): a restarted emulator's first samples may arrive
        before its ``true_parameters``, and they belong to the new segment those start. ``release`` (at
        shutdown) feeds everything held.
        """
        now = self._now_ns()
        wall = time.monotonic()
        expired = self._hold.expired
        for stream in self._streams:
            parts: list[bytes] = []
            keys: list[int] = []
            counts: list[int] = []
            for (s, key), buffer in self._buffers.items():
                if s != stream or not (buffer or self._hold.holds((s, key))):
                    continue
                # Swap rather than copy: the callbacks keep appending to the same list object.
                taken = buffer[:]
                del buffer[: len(taken)]
                # Held messages are not arrivals yet: the stream stays silent, as a restart requires.
                resumed = not release and self.liveness.resumed_after_silence((s, key), now)
                taken = self._hold.admit((s, key), taken, resumed, wall)
                if not taken:
                    continue
                parts.extend(taken)
                keys.append(key)
                counts.append(len(taken))
                self.liveness.arrived((s, key), now)
            if not parts:
                continue
            self._received[stream] += len(parts)
            # A triad's message carries (x, y, z); a single-axis gyro's only z is read.
            components = "z" if self.config.axes == "z" else "xyz"
            valid = None
            if stream == "truth":
                stamps, values = extract_stamped_vector(parts, "vector3_stamped", components)
            else:
                stamps, values, valid = extract_imu_rates(parts, components)
            segment = self.run.index
            instances = np.repeat(np.asarray(keys, np.int64), counts)
            self.run.add(stream, instances, stamps, values if components == "xyz" else values[:, 0], valid)
            if self.run.index != segment:
                self.liveness.restart(now)
                for s, key in zip([stream] * len(keys), keys, strict=True):
                    self.liveness.arrived((s, key), now)
                self.get_logger().warning(f"run segment {self.run.index} started: {self.run.reason}")
        if self._hold.expired != expired:
            self.get_logger().info(
                f"{self._hold.expired - expired} streams resumed after a silence without new true_parameters "
                f"within restart_hold={self.config.restart_hold:g} s: the same run goes on"
            )
        self.accumulator.process()

    # ------------------------------------------------------------------------------------------ publication

    def publish_statistics(self, final: bool = False) -> None:
        """Publish the tables and the /diagnostics status (each ensemble row once, when final)."""
        acc = self.accumulator
        now = time.monotonic()
        start, previous = self._rate_window
        if now > start:
            self._rates = {s: (self._received[s] - previous[s]) / (now - start) for s in self._received}
        self._rate_window = (now, dict(self._received))
        report = self.liveness.report(self._now_ns())
        self._apply_liveness(report, final)
        through = acc.newest_index if final else acc.publishable_through()
        self._publish_tables(acc, through)
        if through is not None:
            acc.mark_published(through)
        status = uq_status(
            acc,
            self.get_fully_qualified_name(),
            self._rates,
            final,
            liveness=report,
            segment=(self.run.index, self.run.reason),
            notes=self.axes_problems(),
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)

    def _apply_liveness(self, report: LivenessReport, final: bool) -> None:
        """Overdue samples of silent streams into the loss counters. At shutdown, when every stream has
        stopped (the run ended before the node was stopped), the silence is not loss: it is not counted."""
        ended = final and report.streams and all(e.state != "ok" for e in report.streams)
        for entry in report.streams:
            stream, instance = _stream_instance(entry.key)
            self.accumulator.set_silent(stream, instance, 0 if ended else entry.overdue_samples)

    def _publish_final_rows(self, acc: UqAccumulator) -> None:
        """The last tables of a segment that ends (before the next one starts)."""
        if acc.newest_index is not None:
            self._publish_tables(acc, acc.newest_index)

    def _publish_tables(self, acc: UqAccumulator, through: int | None) -> None:
        """Ensemble rows in (published horizon, through], and the current run-level tables."""
        segment = self.run.index
        for channel in acc.channels_with_data():
            if f"{channel}/ensemble" not in self._stat_publishers:
                continue
            ensemble = acc.ensemble_table(channel, after=acc.published_through, through=through)
            if ensemble["time_index"].size:
                ensemble["segment"] = np.full(ensemble["time_index"].size, segment)
                self._publish(f"{channel}/ensemble", table_to_multiarray(ensemble, ENSEMBLE_FIELDS, "time"))
            instances = acc.instance_table(channel)
            instances["segment"] = np.full(instances["instance"].size, segment)
            self._publish(f"{channel}/instances", table_to_multiarray(instances, INSTANCE_FIELDS, "instance"))
            self._publish(
                f"{channel}/convergence/time_points",
                table_to_multiarray(acc.temporal_convergence_table(channel), TIME_POINTS_FIELDS, "n_points"),
            )
            self._publish(
                f"{channel}/convergence/paths",
                table_to_multiarray(acc.path_convergence_table(channel), PATHS_FIELDS, "n_paths"),
            )

    def _publish(self, key: str, msg: Float64MultiArray) -> None:
        publisher = self._stat_publishers[key]
        publisher.publish(msg)
        if self.writer is not None:
            topic = publisher.topic_name
            if topic not in self._recorded_topics:
                self._register(topic, "std_msgs/msg/Float64MultiArray", [QosProfile.from_rclpy(self._publish_qos)])
            self.writer.write(topic, serialize_message(msg), time.time_ns())

    # ------------------------------------------------------------------------------------------ shutdown

    def finish(self, publish: bool = True) -> dict[str, Any]:
        """Process everything left, publish the final statistics, write the summary; return it."""
        self.process(release=True)
        self.accumulator.process(final=True)
        if publish:
            self.publish_statistics(final=True)
        else:
            self._apply_liveness(self.liveness.report(self._now_ns()), final=True)
        summary = self.run.summary()
        summary["liveness"] = self._liveness_summary()
        summary["node"] = {
            "received": dict(self._received),
            "namespaces": dict(self._namespaces),
            "record_path": self.config.record_path,
        }
        if self.config.summary_dir:
            folder = Path(self.config.summary_dir)
            folder.mkdir(parents=True, exist_ok=True)
            (folder / SUMMARY_JSON).write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n")
            (folder / SUMMARY_MD).write_text(summary_markdown(summary))
        if self.writer is not None and not self.writer.closed:
            # The summary without the (large) mergeable state, which is in the JSON file.
            compact = {k: v for k, v in summary.items() if k != "state"}
            compact["earlier_segments"] = [
                {k: v for k, v in e.items() if k != "state"} for e in summary.get("earlier_segments", [])
            ]
            self.writer.add_metadata("gyro_uq/summary", {"json": json.dumps(compact, allow_nan=False)})
        return summary

    def _liveness_summary(self) -> dict[str, Any]:
        report = self.liveness.report(self._now_ns())
        return {
            "stale_timeout_s": self.config.stale_timeout,
            "dead_timeout_s": self.config.dead_timeout,
            "worst": report.worst,
            **{
                state: [f"{stream}/{instance}" for stream, instance in map(_stream_instance, report.keys(state))]
                for state in (STALE, DEAD, NEVER)
            },
        }


def _stream_instance(key: Hashable) -> tuple[str, int]:
    """A liveness key of this node: its (stream, instance) pair."""
    return cast("tuple[str, int]", key)


def main(args: Sequence[str] | None = None) -> int:
    """Run the UQ node until SIGINT or SIGTERM; 0 on a clean stop, 2 on invalid parameters or record_path.

    The signals only set a flag (:mod:`gyro_sim.shutdown`, the idiom of every node and tool; rclpy's own
    handlers are not installed, so the context stays valid): the node then processes what is left,
    publishes the final statistics, writes the summary and closes the bag before it is destroyed.
    """
    node: UqNode | None = None
    recorder: Node | None = None
    executor: Any = None
    code = 0
    with stop_on_signals() as stop:
        try:
            rclpy.init(args=list(args) if args is not None else None, signal_handler_options=SignalHandlerOptions.NO)
            node = UqNode()
            if node.config.executor == "events":
                from rclpy.experimental import EventsExecutor

                executor = EventsExecutor()
            else:
                executor = SingleThreadedExecutor()
            executor.add_node(node)
            if node.writer is not None and node.config.record_all:
                from gyro_uq.bag.recorder import BagRecorder, RecordOptions

                options = RecordOptions(
                    record_all=True,
                    exclude=node.recorder_exclude_patterns(),
                    discovery_period_s=node.config.discovery_period,
                )
                recorder = BagRecorder(node.writer, options, node_name=f"{NODE_NAME}_recorder", message_info=False)
                executor.add_node(recorder)
            spin_until_stopped(executor, stop)
            if rclpy.ok():
                deadline = time.monotonic() + _DRAIN_S
                while time.monotonic() < deadline:
                    executor.spin_once(timeout_sec=0.02)
                node.finish(publish=True)
                deadline = time.monotonic() + _DRAIN_S
                while time.monotonic() < deadline:
                    executor.spin_once(timeout_sec=0.02)
            else:
                node.finish(publish=False)
        except (KeyboardInterrupt, ExternalShutdownException):
            if node is not None:
                node.finish(publish=False)
        except (ValueError, BagError) as error:
            # A bad parameter value, or a record_path that exists and is not empty: one line, no traceback.
            rclpy.logging.get_logger(NODE_NAME).error(f"invalid parameters: {error}")
            code = 2
        finally:
            stop.ignore_further()
            if node is not None and node.writer is not None:
                metadata = node.writer.close()
                print(f"gyro_uq: wrote {metadata.message_count} messages to {node.config.record_path}", file=sys.stderr)
            shutdown(recorder, node)
    return code


if __name__ == "__main__":
    sys.exit(main())
