"""Write rosbag2-compatible MCAP bags: a folder with ``<name>_0.mcap`` and ``metadata.yaml``.

The MCAP file is what rosbag2 Jazzy's MCAP storage plugin writes: profile ``ros2``, one schema per
message type (``ros2msg`` complete definitions, see :mod:`gyro_uq.bag.schemas`), one channel per
topic (message encoding ``cdr``, metadata ``offered_qos_profiles`` and ``topic_type_hash``),
zstd-compressed chunks with message indexes, and at close a metadata record ``rosbag2`` holding the
BagMetadata YAML followed by the summary section. ``metadata.yaml`` is written at close.

Crash safety
------------
Messages are buffered in the open chunk until it holds ``chunk_size`` bytes or its first message
is ``flush_interval_s`` old; the chunk is then compressed, written and the file flushed to the
operating system. After a SIGKILL every chunk written so far is in the file (the kernel keeps it;
only a power loss can drop it, see ``fsync``) and :class:`~gyro_uq.bag.reader.BagReader` recovers
it. The loss window is the open chunk: at most ``flush_interval_s`` of messages (plus the period
at which :meth:`BagWriter.maybe_flush` is called when no messages arrive) or ``chunk_size`` bytes,
whichever is less. The summary, the ``rosbag2`` record and ``metadata.yaml`` exist only after a
clean :meth:`BagWriter.close`.
"""

from __future__ import annotations

import io
import os
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Final, TypeAlias

from mcap.writer import CompressionType, Writer

from gyro_uq import __version__
from gyro_uq.bag.errors import BagError, SchemaError, UnknownTopicError
from gyro_uq.bag.metadata import BagMetadata, FileInfo, TopicInfo
from gyro_uq.bag.qos import QosProfile, dump_qos_profiles
from gyro_uq.bag.schemas import message_definition, split_type_name, type_hash

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile

__all__ = ["LIBRARY", "BagWriter", "QosLike"]

ROSBAG2_RECORD: Final = "rosbag2"
"""Name of the MCAP metadata record holding the BagMetadata (reserved, as in rosbag2)."""

DEFAULT_CHUNK_SIZE: Final = 256 * 1024
DEFAULT_FLUSH_INTERVAL_S: Final = 0.5
# Message record framing inside a chunk (opcode, length, channel, sequence, two times) plus its
# message-index entry: counted so that chunk_size bounds the real chunk size.
_MESSAGE_OVERHEAD: Final = 1 + 8 + 2 + 4 + 8 + 8 + 16
# The chunk boundaries are decided here (size and age), never by mcap's own size threshold, so
# that every closed chunk is followed by a flush of the file.
_MCAP_CHUNK_LIMIT: Final = 2**62
_COMPRESSIONS: Final = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


def _library() -> str:
    try:
        mcap = version("mcap")
    except PackageNotFoundError:
        mcap = "unknown"
    return f"gyro_uq.bag {__version__}; mcap-python {mcap}"


LIBRARY: Final = _library()
"""The MCAP header ``library`` string."""

QosLike: TypeAlias = "QosProfile | QoSProfile | Sequence[QosProfile | QoSProfile] | None"


def _to_profiles(qos: QosLike) -> list[QosProfile]:
    if qos is None:
        return [QosProfile()]
    items = list(qos) if isinstance(qos, Sequence) else [qos]
    profiles = []
    for item in items:
        if isinstance(item, QosProfile):
            profiles.append(item)
        elif hasattr(item, "reliability") and hasattr(item, "durability"):
            profiles.append(QosProfile.from_rclpy(item))
        else:
            raise BagError(f"qos must be a QosProfile or rclpy QoSProfile, got {type(item).__name__}")
    return profiles


@dataclass(slots=True)
class _Topic:
    info: TopicInfo
    channel_id: int


class BagWriter:
    """Write a rosbag2 bag folder in the MCAP storage format.

    Parameters
    ----------
    path : str or os.PathLike
        Bag folder to create. It may exist only if empty; its last component names the MCAP
        file (``<path>/<name>_0.mcap``), as rosbag2 does.
    chunk_size : int, optional
        Close the open chunk when it holds this many (uncompressed) bytes.
    flush_interval_s : float, optional
        Close the open chunk when its first message is this old (bounds the crash loss window).
    compression : {"zstd", "lz4", "none"}, optional
        Chunk compression.
    custom_data : mapping of str to str, optional
        rosbag2 ``custom_data`` of ``metadata.yaml`` (and of the ``rosbag2`` record).
    fsync : bool, optional
        Also ``fsync`` the file after each chunk, so that chunks survive a power loss, not only a
        killed process. Costs a disk round trip per chunk.

    Raises
    ------
    BagError
        If the folder exists and is not empty, or cannot be created.

    Examples
    --------
    >>> with BagWriter("/tmp/run1") as bag:  # doctest: +SKIP
    ...     bag.add_topic("/imu", "sensor_msgs/msg/Imu")
    ...     bag.write("/imu", serialize_message(msg), time.time_ns())
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        compression: str = "zstd",
        custom_data: Mapping[str, str] | None = None,
        fsync: bool = False,
    ) -> None:
        if chunk_size <= 0:
            raise BagError(f"chunk_size must be positive, got {chunk_size}")
        if not flush_interval_s > 0:
            raise BagError(f"flush_interval_s must be positive, got {flush_interval_s}")
        if compression not in _COMPRESSIONS:
            raise BagError(f"compression must be one of {sorted(_COMPRESSIONS)}, got {compression!r}")
        self._path = Path(path)
        _check_custom_data(custom_data, "custom_data")
        self._custom_data = dict(custom_data) if custom_data else None
        self._prepare_folder()
        self._mcap_path = self._path / f"{self._path.resolve().name}_0.mcap"
        self._chunk_size = chunk_size
        self._flush_interval_s = flush_interval_s
        self._fsync = fsync
        self._lock = threading.RLock()
        self._stream: io.BufferedWriter = self._mcap_path.open("xb")
        self._mcap = Writer(
            self._stream,
            chunk_size=_MCAP_CHUNK_LIMIT,
            compression=_COMPRESSIONS[compression],
        )
        self._mcap.start(profile="ros2", library=LIBRARY)
        self._stream.flush()
        self._topics: dict[str, _Topic] = {}
        self._schema_ids: dict[str, int] = {}
        self._user_metadata: dict[str, dict[str, str]] = {}
        self._message_count = 0
        self._flushed_count = 0
        self._start_ns: int | None = None
        self._end_ns = 0
        self._pending_bytes = 0
        self._pending_since: float | None = None
        self._chunk_count = 0
        self._closed = False

    # -- properties ---------------------------------------------------------------------------------

    @property
    def path(self) -> Path:
        """The bag folder."""
        return self._path

    @property
    def mcap_path(self) -> Path:
        """The MCAP storage file inside the bag folder."""
        return self._mcap_path

    @property
    def flush_interval_s(self) -> float:
        """Maximum age of the open chunk's first message before the chunk is written."""
        return self._flush_interval_s

    @property
    def message_count(self) -> int:
        """Messages written so far (including those in the open chunk)."""
        return self._message_count

    @property
    def flushed_message_count(self) -> int:
        """Messages in closed chunks, i.e. in the file and recoverable after a crash."""
        return self._flushed_count

    @property
    def chunk_count(self) -> int:
        """Chunks written to the file so far."""
        return self._chunk_count

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Topics added so far, by name, with their message counts."""
        return {name: topic.info for name, topic in self._topics.items()}

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    # -- writing ------------------------------------------------------------------------------------

    def add_topic(
        self,
        name: str,
        type_name: str,
        qos: QosLike = None,
        *,
        type_description_hash: str | None = None,
    ) -> TopicInfo:
        """Declare a topic (an MCAP channel, and its schema if the type is new).

        Parameters
        ----------
        name : str
            Fully qualified topic name (``/`` is prepended if missing).
        type_name : str
            ROS type, e.g. ``"sensor_msgs/msg/Imu"``; its definition must be installed.
        qos : QosProfile or rclpy QoSProfile or sequence of them, optional
            The QoS offered by the topic's publishers (one entry per publisher, as rosbag2 records
            them). Default: one reliable, volatile, keep-last-10 profile.
        type_description_hash : str, optional
            ``RIHS01_...`` hash; default: the installed type description's. A recorder passes the
            hash the publishers announced in the graph.

        Returns
        -------
        TopicInfo
            The topic's entry (its ``message_count`` grows as messages are written).

        Raises
        ------
        BagError
            If the topic exists with another type, or the writer is closed.
        SchemaError
            If the type's definition is not installed.
        """
        topic_name = name if name.startswith("/") else f"/{name}"
        package, namespace, short = split_type_name(type_name)
        type_name = f"{package}/{namespace}/{short}"
        profiles = _to_profiles(qos)
        with self._lock:
            self._check_open()
            existing = self._topics.get(topic_name)
            if existing is not None:
                if existing.info.type != type_name:
                    raise BagError(
                        f"topic {topic_name!r} already added with type {existing.info.type!r}, "
                        f"not {type_name!r}"
                    )
                return existing.info
            if type_description_hash is None:
                try:
                    type_description_hash = type_hash(type_name)
                except SchemaError:
                    # rosbag2 writes an empty hash when it has none; the definition is what matters.
                    type_description_hash = ""
            schema_id = self._schema_ids.get(type_name)
            if schema_id is None:
                definition = message_definition(type_name)
                schema_id = self._mcap.register_schema(
                    name=type_name, encoding=definition.encoding, data=definition.text.encode("utf-8")
                )
                self._schema_ids[type_name] = schema_id
            channel_id = self._mcap.register_channel(
                topic=topic_name,
                message_encoding="cdr",
                schema_id=schema_id,
                metadata={
                    "offered_qos_profiles": dump_qos_profiles(profiles),
                    "topic_type_hash": type_description_hash,
                },
            )
            info = TopicInfo(
                name=topic_name,
                type=type_name,
                offered_qos_profiles=profiles,
                type_description_hash=type_description_hash,
            )
            self._topics[topic_name] = _Topic(info, channel_id)
            return info

    def write(
        self,
        topic: str,
        data: bytes | bytearray | memoryview,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        *,
        sequence: int = 0,
    ) -> None:
        """Append one serialized message.

        Parameters
        ----------
        topic : str
            A topic added with :meth:`add_topic`.
        data : bytes-like
            CDR bytes, from ``rclpy.serialization.serialize_message`` or a ``raw=True``
            subscription.
        log_time_ns : int
            Receive time, ns since the epoch (rosbag2's ``recv_timestamp``; the time readers order
            and replay by).
        publish_time_ns : int, optional
            Send time (rosbag2's ``send_timestamp``); defaults to ``log_time_ns``.
        sequence : int, optional
            Publisher sequence number, 0 if unknown.

        Raises
        ------
        UnknownTopicError
            If the topic was not added.
        BagError
            If a time is negative or the writer is closed.
        """
        if not isinstance(log_time_ns, int) or log_time_ns < 0:
            raise BagError(f"log_time_ns must be a non-negative integer, got {log_time_ns!r}")
        if publish_time_ns is None:
            publish_time_ns = log_time_ns
        elif not isinstance(publish_time_ns, int) or publish_time_ns < 0:
            raise BagError(f"publish_time_ns must be a non-negative integer, got {publish_time_ns!r}")
        payload = data if isinstance(data, bytes) else bytes(data)
        with self._lock:
            self._check_open()
            entry = self._topics.get(topic)
            if entry is None:
                raise UnknownTopicError(topic)
            self._mcap.add_message(
                channel_id=entry.channel_id,
                log_time=log_time_ns,
                data=payload,
                publish_time=publish_time_ns,
                sequence=sequence,
            )
            entry.info.message_count += 1
            self._message_count += 1
            if self._start_ns is None or log_time_ns < self._start_ns:
                self._start_ns = log_time_ns
            self._end_ns = max(self._end_ns, log_time_ns)
            self._pending_bytes += len(payload) + _MESSAGE_OVERHEAD
            now = time.monotonic()
            if self._pending_since is None:
                self._pending_since = now
            if (
                self._pending_bytes >= self._chunk_size
                or now - self._pending_since >= self._flush_interval_s
            ):
                self._flush_locked()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write an MCAP metadata record (e.g. the seed and the true parameters of a run).

        Written at once, outside chunks, so it survives a crash of the writer.

        Parameters
        ----------
        name : str
            Record name; ``"rosbag2"`` is reserved for the BagMetadata.
        data : mapping of str to str
            Key/value pairs. Use JSON/YAML text for structured values.

        Raises
        ------
        BagError
            If the name is reserved or empty, a key or value is not a string, or the writer is
            closed.
        """
        if not isinstance(name, str) or not name:
            raise BagError(f"metadata record name must be a non-empty string, got {name!r}")
        if name == ROSBAG2_RECORD:
            raise BagError(f"metadata record name {ROSBAG2_RECORD!r} is reserved for rosbag2's BagMetadata")
        _check_custom_data(data, f"metadata record {name!r}")
        with self._lock:
            self._check_open()
            self._mcap.add_metadata(name, dict(data))
            self._stream.flush()
            self._user_metadata.setdefault(name, {}).update(data)

    def maybe_flush(self) -> bool:
        """Close the open chunk if its first message is ``flush_interval_s`` old.

        A recorder calls this from a timer so that the loss window stays bounded when messages
        stop arriving (``write`` only checks the age when a message comes in).

        Returns
        -------
        bool
            Whether a chunk was written.
        """
        with self._lock:
            if self._closed or self._pending_since is None:
                return False
            if time.monotonic() - self._pending_since < self._flush_interval_s:
                return False
            self._flush_locked()
            return True

    def flush(self) -> None:
        """Close the open chunk (if it has messages) and flush the file now."""
        with self._lock:
            self._check_open()
            self._flush_locked()

    def close(self) -> BagMetadata:
        """Finish the bag: last chunk, ``rosbag2`` record, summary, then ``metadata.yaml``.

        Idempotent: later calls return the same metadata without writing.

        Returns
        -------
        BagMetadata
            What was written to ``metadata.yaml``.
        """
        with self._lock:
            if self._closed:
                return self._metadata()
            self._flush_locked()
            metadata = self._metadata()
            self._mcap.add_metadata(ROSBAG2_RECORD, {"serialized_metadata": metadata.to_yaml()})
            self._mcap.finish()
            self._stream.flush()
            os.fsync(self._stream.fileno())
            self._stream.close()
            self._closed = True
            _write_atomically(self._path / "metadata.yaml", metadata.to_metadata_yaml())
            return metadata

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        # Finish the bag even when the body raised: what was recorded up to then stays readable.
        self.close()

    # -- internals ----------------------------------------------------------------------------------

    def _prepare_folder(self) -> None:
        if self._path.exists():
            if not self._path.is_dir():
                raise BagError(f"output path {str(self._path)!r} exists and is not a folder")
            if any(self._path.iterdir()):
                raise BagError(
                    f"output folder {str(self._path)!r} exists and is not empty; "
                    "choose a new folder or remove it"
                )
        try:
            self._path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagError(f"cannot create output folder {str(self._path)!r}: {exc.strerror}") from None

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"bag {str(self._path)!r} is closed")

    def _flush_locked(self) -> None:
        if self._pending_since is not None:
            self._chunk_count += 1
        self._mcap.flush()
        if self._fsync:
            os.fsync(self._stream.fileno())
        self._flushed_count = self._message_count
        self._pending_bytes = 0
        self._pending_since = None

    def _metadata(self) -> BagMetadata:
        start = self._start_ns or 0
        duration = self._end_ns - start if self._message_count else 0
        relative = self._mcap_path.name
        return BagMetadata(
            duration_ns=duration,
            starting_time_ns=start,
            message_count=self._message_count,
            topics=[
                TopicInfo(
                    name=t.info.name,
                    type=t.info.type,
                    serialization_format=t.info.serialization_format,
                    offered_qos_profiles=list(t.info.offered_qos_profiles),
                    type_description_hash=t.info.type_description_hash,
                    message_count=t.info.message_count,
                )
                for t in self._topics.values()
            ],
            relative_file_paths=[relative],
            files=[FileInfo(relative, start, duration, self._message_count)],
            custom_data=self._custom_data,
            ros_distro=os.environ.get("ROS_DISTRO", "jazzy"),
        )


def _check_custom_data(data: Mapping[str, str] | None, what: str) -> None:
    if data is None:
        return
    if not isinstance(data, Mapping):
        raise BagError(f"{what} must be a mapping of str to str, got {type(data).__name__}")
    for key, value in data.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise BagError(f"{what} must map str to str; got {key!r}: {value!r}")


def _write_atomically(path: Path, text: str) -> None:
    # A reader must see either no metadata.yaml or a complete one, even if we die mid-write.
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", encoding="utf-8") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
