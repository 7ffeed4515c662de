"""``gyro_record``: record ROS 2 topics into a rosbag2-compatible MCAP bag.

Usage::

    gyro_record -o runs/mc01 --topics /gyro/imu /gyro/truth
    gyro_record -o runs/mc02 --regex '/gyro_[0-9]+/.*' --duration 60 --metadata seed=42
    gyro_record -o runs/mc03 --all --parameters-metadata '.*/true_parameters'   # + true parameters records
    gyro_record -o runs/all --all
    gyro_record -o runs/long --all --max-bag-duration 600 --max-bag-size 1000000000   # split as rosbag2 does

Topics are subscribed serialized (``raw=True``: no decode/encode on the way to disk) as they appear
in the ROS graph, which is polled every ``--discovery-period`` seconds, so topics whose publishers
start after the recorder are recorded too. Each subscription requests reliable delivery, and
transient-local durability when every publisher offers it (so latched messages are received);
a topic with a best-effort publisher is subscribed best-effort, or that publisher would not match
(rosbag2's rule). Log time is the receive time on the node's clock, publish time the publisher's
source timestamp.

``-b/--max-bag-size`` (bytes) and ``-d/--max-bag-duration`` (seconds) split the recording into
``<bag>_0.mcap``, ``<bag>_1.mcap``, ... with rosbag2's semantics (0: no splitting; whichever limit is
reached first; see :mod:`gyro_uq.bag.split`).

SIGINT or SIGTERM (or the end of ``--duration``) closes the bag cleanly and exits 0. After a
SIGKILL ``metadata.yaml`` lists every file closed before the kill (rosbag2 readers open the folder
and read those); the open file lacks its summary, but :class:`~gyro_uq.bag.reader.BagReader` reads
every chunk written before the kill (at most ``--flush-interval`` seconds of messages are lost) and
``gyro_bag_reindex BAG`` turns it into a complete file and rewrites ``metadata.yaml``.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from gyro_sim.shutdown import shutdown, spin_until_stopped, stop_on_signals
from gyro_uq.bag.errors import BagError
from gyro_uq.bag.qos import QosProfile, request_qos
from gyro_uq.bag.schemas import message_class
from gyro_uq.bag.writer import DEFAULT_FLUSH_INTERVAL_S, BagWriter

__all__ = ["BagRecorder", "RecordOptions", "main", "topic_selected"]

USER_METADATA_RECORD = "gyro_record"
_STATUS_TYPE = "diagnostic_msgs/msg/DiagnosticStatus"
"""Name of the MCAP metadata record holding the ``--metadata`` pairs."""


@dataclass(frozen=True, slots=True)
class RecordOptions:
    """What to record and how.

    Attributes
    ----------
    topics : tuple of str
        Exact topic names to record.
    patterns : tuple of str
        Regular expressions; a topic is recorded if one matches its whole name.
    record_all : bool
        Record every topic (except hidden ones unless ``include_hidden``).
    include_hidden : bool
        Also record hidden topics (a name component starting with ``_``).
    exclude : tuple of str
        Regular expressions; a topic that one matches fully is never recorded (rosbag2's
        ``--exclude-regex``), whatever else selects it.
    parameters_metadata : tuple of str
        Regular expressions of recorded ``diagnostic_msgs/msg/DiagnosticStatus`` topics (the emulator's
        ``<ns>/true_parameters``) whose key/values also become MCAP metadata records
        (:mod:`gyro_uq.bag.metadata_records`).
    discovery_period_s : float
        How often the graph is polled for new topics.
    qos_depth : int
        Keep-last depth of the subscriptions.
    """

    topics: tuple[str, ...] = ()
    patterns: tuple[str, ...] = ()
    record_all: bool = False
    include_hidden: bool = False
    exclude: tuple[str, ...] = ()
    parameters_metadata: tuple[str, ...] = ()
    discovery_period_s: float = 0.2
    qos_depth: int = 1000
    compiled: tuple[re.Pattern[str], ...] = field(init=False, repr=False, compare=False)
    compiled_exclude: tuple[re.Pattern[str], ...] = field(init=False, repr=False, compare=False)
    compiled_parameters: tuple[re.Pattern[str], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for source, target in (
            (self.patterns, "compiled"),
            (self.exclude, "compiled_exclude"),
            (self.parameters_metadata, "compiled_parameters"),
        ):
            compiled = []
            for pattern in source:
                try:
                    compiled.append(re.compile(pattern))
                except re.error as exc:
                    raise BagError(f"invalid topic regex {pattern!r}: {exc}") from None
            object.__setattr__(self, target, tuple(compiled))
        object.__setattr__(self, "topics", tuple(_qualify(t) for t in self.topics))
        if not (self.topics or self.patterns or self.record_all):
            raise BagError("nothing to record: give topics, regex patterns or record_all")


def _qualify(topic: str) -> str:
    return topic if topic.startswith("/") else f"/{topic}"


def _hidden(topic: str) -> bool:
    return any(part.startswith("_") for part in topic.split("/"))


def topic_selected(topic: str, options: RecordOptions) -> bool:
    """Whether ``topic`` is to be recorded under ``options``."""
    if any(p.fullmatch(topic) for p in options.compiled_exclude):
        return False
    if topic in options.topics:
        return True
    if _hidden(topic) and not options.include_hidden:
        return False
    if options.record_all:
        return True
    return any(p.fullmatch(topic) for p in options.compiled)


class BagRecorder(Node):
    """A node that subscribes to the selected topics and writes every message to a bag.

    Parameters
    ----------
    writer : BagWriter
        Open writer; the recorder adds topics to it and writes, the caller closes it.
    options : RecordOptions
        Topic selection and QoS.
    node_name : str, optional
        ROS node name.
    message_info : bool, optional
        Take the publisher's source timestamp from the message info as the publish time (default).
        ``rclpy.experimental.EventsExecutor`` cannot deliver message info in this rclpy (the callback
        fails with "null argument to internal routine"): with False the publish time is the log time and
        the recorder runs under any executor.
    **node_kwargs
        Passed to :class:`rclpy.node.Node` (e.g. ``context``).
    """

    def __init__(
        self,
        writer: BagWriter,
        options: RecordOptions,
        *,
        node_name: str = "gyro_record",
        message_info: bool = True,
        **node_kwargs: Any,
    ) -> None:
        super().__init__(node_name, **node_kwargs)
        self._message_info = message_info
        self._writer = writer
        self._options = options
        self._recorded: dict[str, Any] = {}
        self._skipped: set[str] = set()
        self._discovery_timer = self.create_timer(options.discovery_period_s, self.discover)
        # Bounds the crash loss window when messages stop: write() alone checks the chunk age only
        # when a message arrives.
        self._flush_timer = self.create_timer(max(writer.flush_interval_s / 4, 0.02), writer.maybe_flush)
        self.discover()

    @property
    def recorded_topics(self) -> list[str]:
        """Topics subscribed so far."""
        return sorted(self._recorded)

    def discover(self) -> list[str]:
        """Poll the graph and subscribe to new selected topics; return the ones added."""
        added = []
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recorded or topic in self._skipped:
                continue
            if not topic_selected(topic, self._options):
                continue
            if len(types) != 1:
                self._skip(topic, f"it has {len(types)} types {types}; cannot record more than one")
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                # Only subscribers so far: wait for a publisher, whose QoS decides the request.
                continue
            if not self._writer.claim(topic):
                self._skipped.add(topic)  # another subscriber in this process records it into the same bag
                continue
            if self._subscribe(topic, types[0], publishers):
                added.append(topic)
        return added

    def _skip(self, topic: str, reason: str) -> None:
        self._skipped.add(topic)
        self.get_logger().warning(f"not recording {topic}: {reason}")

    def _subscribe(self, topic: str, type_name: str, publishers: Sequence[Any]) -> bool:
        try:
            cls = message_class(type_name)
        except BagError as exc:
            self._skip(topic, str(exc))
            return False
        offered = [QosProfile.from_rclpy(p.qos_profile) for p in publishers]
        hashes = {str(p.topic_type_hash) for p in publishers}
        announced = hashes.pop() if len(hashes) == 1 else None
        try:
            self._writer.add_topic(
                topic,
                type_name,
                offered,
                type_description_hash=announced if announced and announced.startswith("RIHS") else None,
            )
        except BagError as exc:
            self._skip(topic, str(exc))
            return False
        qos = request_qos(offered, depth=self._options.qos_depth)
        callback = self._make_callback(topic)
        if type_name == _STATUS_TYPE and any(p.fullmatch(topic) for p in self._options.compiled_parameters):
            callback = self._with_parameter_records(topic, callback)
        self._recorded[topic] = self.create_subscription(cls, topic, callback, qos, raw=True)
        self.get_logger().info(
            f"recording {topic} [{type_name}] ({qos.reliability.name.lower()}, {qos.durability.name.lower()})"
        )
        return True

    def _make_callback(self, topic: str) -> Any:
        writer = self._writer
        clock = self.get_clock()

        def on_message(data: bytes, info: Mapping[str, Any]) -> None:
            source = info.get("source_timestamp") or None
            writer.write(topic, data, clock.now().nanoseconds, source)

        def on_message_only(data: bytes) -> None:
            writer.write(topic, data, clock.now().nanoseconds)

        return on_message if self._message_info else on_message_only

    def _with_parameter_records(self, topic: str, record: Any) -> Any:
        """Also store a true-parameters status as metadata records (see :mod:`gyro_uq.bag.metadata_records`)."""
        from diagnostic_msgs.msg import DiagnosticStatus
        from rclpy.serialization import deserialize_message

        from gyro_uq.bag.metadata_records import namespace_of, parameter_records

        writer = self._writer

        def store(data: bytes) -> None:
            status = deserialize_message(data, DiagnosticStatus)
            values = {kv.key: kv.value for kv in status.values}
            for name, content in parameter_records(namespace_of(topic, status.name), values).items():
                writer.add_metadata(name, content)

        if self._message_info:

            def on_message(data: bytes, info: Mapping[str, Any]) -> None:
                record(data, info)
                store(data)

            return on_message

        def on_message_only(data: bytes) -> None:
            record(data)
            store(data)

        return on_message_only


def _parse_metadata(pairs: Iterable[str]) -> dict[str, str]:
    result = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise BagError(f"--metadata expects KEY=VALUE, got {pair!r}")
        result[key] = value
    return result


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gyro_record",
        description="Record ROS 2 topics into a rosbag2-compatible MCAP bag folder.",
    )
    parser.add_argument("-o", "--output", required=True, type=Path, help="bag folder to create (must be new or empty)")
    parser.add_argument("--topics", nargs="+", default=[], metavar="TOPIC", help="exact topic names")
    parser.add_argument(
        "--regex", nargs="+", default=[], metavar="PATTERN", help="record topics whose whole name matches"
    )
    parser.add_argument("-a", "--all", action="store_true", help="record every (non-hidden) topic")
    parser.add_argument(
        "-x", "--exclude-regex", nargs="+", default=[], metavar="PATTERN", help="never record topics matching these"
    )
    parser.add_argument(
        "--parameters-metadata",
        nargs="+",
        default=[],
        metavar="PATTERN",
        help="DiagnosticStatus topics (e.g. '.*/true_parameters') also stored as MCAP metadata records",
    )
    parser.add_argument("--include-hidden", action="store_true", help="with --all/--regex, hidden topics too")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument(
        "--metadata",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help=f"store in the MCAP metadata record {USER_METADATA_RECORD!r} and in custom_data",
    )
    parser.add_argument(
        "--flush-interval",
        type=float,
        default=DEFAULT_FLUSH_INTERVAL_S,
        metavar="S",
        help="close a chunk at least this often (crash loss window), default %(default)s",
    )
    parser.add_argument(
        "-b",
        "--max-bag-size",
        type=int,
        default=0,
        metavar="BYTES",
        help="split the bag when a file reaches this size (rosbag2's option); 0: no splitting (default)",
    )
    parser.add_argument(
        "-d",
        "--max-bag-duration",
        type=float,
        default=0.0,
        metavar="S",
        help="split the bag when a file spans this many seconds of log time (rosbag2's option); 0: no splitting",
    )
    parser.add_argument(
        "--discovery-period", type=float, default=0.2, metavar="S", help="graph poll period (%(default)s)"
    )
    parser.add_argument("--node-name", default="gyro_record", help="ROS node name")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``gyro_record``; returns the exit code."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(rclpy.utilities.remove_ros_args(["gyro_record", *args_in])[1:])
    if args.duration is not None and not args.duration > 0:
        parser.error(f"--duration must be positive, got {args.duration}")
    if not args.flush_interval > 0:
        parser.error(f"--flush-interval must be positive, got {args.flush_interval}")
    if not args.discovery_period > 0:
        parser.error(f"--discovery-period must be positive, got {args.discovery_period}")
    try:
        options = RecordOptions(
            topics=tuple(args.topics),
            patterns=tuple(args.regex),
            record_all=args.all,
            include_hidden=args.include_hidden,
            exclude=tuple(args.exclude_regex),
            parameters_metadata=tuple(args.parameters_metadata),
            discovery_period_s=args.discovery_period,
        )
        metadata = _parse_metadata(args.metadata)
        writer = BagWriter(
            args.output,
            flush_interval_s=args.flush_interval,
            custom_data=metadata or None,
            max_bag_size=args.max_bag_size,
            max_bag_duration=args.max_bag_duration,
        )
    except BagError as exc:
        parser.error(str(exc))
    if metadata:
        writer.add_metadata(USER_METADATA_RECORD, metadata)

    node: BagRecorder | None = None
    # SIGINT/SIGTERM set a flag (gyro_sim.shutdown): the bag is closed (footer, metadata.yaml) in order.
    with stop_on_signals() as stop:
        try:
            rclpy.init(args=["gyro_record", *args_in], signal_handler_options=SignalHandlerOptions.NO)
            node = BagRecorder(writer, options, node_name=args.node_name)
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            done = False

            def end_of_duration() -> None:
                nonlocal done
                done = True

            if args.duration is not None:
                node.create_timer(args.duration, end_of_duration)
            spin_until_stopped(executor, stop, until=lambda: done)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            stop.ignore_further()
            metadata_written = writer.close()
            shutdown(node)
    counts = ", ".join(f"{t.name}: {t.message_count}" for t in metadata_written.topics) or "no topics"
    print(
        f"gyro_record: wrote {metadata_written.message_count} messages to {args.output} "
        f"in {len(metadata_written.files)} file(s) ({counts})",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
