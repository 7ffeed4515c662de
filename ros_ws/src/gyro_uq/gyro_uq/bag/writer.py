"""Write rosbag2-compatible MCAP bags: a folder of ``<name>_<i>.mcap`` files and ``metadata.yaml``.

Each MCAP file is what rosbag2 Jazzy's MCAP storage plugin writes: profile ``ros2``, one schema per
message type (``ros2msg`` complete definitions, see :mod:`gyro_uq.bag.schemas`), one channel per
topic (message encoding ``cdr``, metadata ``offered_qos_profiles`` and ``topic_type_hash``),
zstd-compressed chunks with message indexes, and at close a metadata record ``rosbag2`` holding the
BagMetadata YAML followed by the summary section (:mod:`gyro_uq.bag.storage_file`).

Splitting
---------
With ``max_bag_size`` or ``max_bag_duration`` (rosbag2's names and semantics, see
:mod:`gyro_uq.bag.split`) the recording moves on to ``<name>_1.mcap``, ``<name>_2.mcap``, ... Every
file is self-contained: it repeats the schemas and channels of the topics written to it and the
metadata records (seed, true parameters) added so far.

Crash safety
------------
``metadata.yaml`` is written (atomically: temporary file, fsync, rename) when the bag is opened and
again after every split and at close. It always lists exactly the *closed* files, each with its
``files`` entry (start, duration, message count), and the topic counts of those files, so after a
SIGKILL ``rosbags`` opens the folder and reads every closed file; the file that was open joins the
list when :mod:`gyro_uq.bag.reindex` (``gyro_bag_reindex``) repairs it. Inside the open file every
closed chunk is on disk (see :mod:`gyro_uq.bag.storage_file`): the loss window is the open chunk, at
most ``flush_interval_s`` of messages (plus the period at which :meth:`BagWriter.maybe_flush` is
called when no messages arrive) or ``chunk_size`` bytes, whichever is less.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Mapping, Sequence
from dataclasses import replace
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Final, TypeAlias

from gyro_uq import __version__
from gyro_uq.bag.errors import BagError, SchemaError, UnknownTopicError
from gyro_uq.bag.layout import storage_file_name
from gyro_uq.bag.metadata import ROSBAG2_RECORD, BagMetadata, FileInfo, TopicInfo, write_metadata_file
from gyro_uq.bag.qos import QosProfile
from gyro_uq.bag.schemas import message_definition, split_type_name, type_hash
from gyro_uq.bag.split import SplitPolicy, chunk_size_for
from gyro_uq.bag.storage_file import COMPRESSIONS, StorageFile

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile

__all__ = ["LIBRARY", "BagWriter", "QosLike"]

DEFAULT_CHUNK_SIZE: Final = 256 * 1024
DEFAULT_FLUSH_INTERVAL_S: Final = 0.5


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


class BagWriter:
    """Write a rosbag2 bag folder in the MCAP storage format, split as rosbag2 splits.

    Parameters
    ----------
    path : str or os.PathLike
        Bag folder to create. It may exist only if empty; its last component names the MCAP
        files (``<path>/<name>_0.mcap``, ``<name>_1.mcap``, ...), as rosbag2 does.
    chunk_size : int, optional
        Close the open chunk when it holds this many (uncompressed) bytes [B]; with
        ``max_bag_size`` at most a quarter of it.
    flush_interval_s : float, optional
        Close the open chunk when its first message is this old [s] (bounds the crash loss window).
    compression : {"zstd", "lz4", "none"}, optional
        Chunk compression.
    custom_data : mapping of str to str, optional
        rosbag2 ``custom_data`` of ``metadata.yaml`` (and of the ``rosbag2`` records).
    fsync : bool, optional
        Also ``fsync`` the file after each chunk, so that chunks survive a power loss, not only a
        killed process. Costs a disk round trip per chunk.
    max_bag_size : int, optional
        rosbag2's ``max_bag_size`` [B]: start a new file once the open one holds this much; 0 (default):
        never by size.
    max_bag_duration : float, optional
        rosbag2's ``max_bag_duration`` [s]: start a new file for a message this long after the open
        file's first message; 0 (default): never by duration.

    Raises
    ------
    BagError
        If the folder exists and is not empty, or cannot be created, or an option is invalid.

    Examples
    --------
    >>> with BagWriter("/tmp/run1", max_bag_duration=600) as bag:  # doctest: +SKIP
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
        max_bag_size: int = 0,
        max_bag_duration: float = 0.0,
    ) -> None:
        if chunk_size <= 0:
            raise BagError(f"chunk_size must be positive, got {chunk_size}")
        if not flush_interval_s > 0:
            raise BagError(f"flush_interval_s must be positive, got {flush_interval_s}")
        if compression not in COMPRESSIONS:
            raise BagError(f"compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}")
        self._split = SplitPolicy(max_bag_size=max_bag_size, max_bag_duration=max_bag_duration)
        self._path = Path(path)
        _check_custom_data(custom_data, "custom_data")
        self._custom_data = dict(custom_data) if custom_data else None
        self._chunk_size = chunk_size_for(self._split, chunk_size)
        self._flush_interval_s = flush_interval_s
        self._compression = compression
        self._fsync = fsync
        self._lock = threading.RLock()
        self._topics: dict[str, TopicInfo] = {}
        self._claims: set[str] = set()
        self._user_metadata: dict[str, dict[str, str]] = {}
        self._closed_files: list[FileInfo] = []
        self._closed_counts: dict[str, int] = {}
        self._closed_chunks = 0
        self._closed_messages = 0
        self._closed = False
        self._prepare_folder()
        # The (empty) bag is listed before the first file exists: a crash at any time leaves a folder
        # that rosbag2 readers open.
        write_metadata_file(self._path, self._metadata(self._closed_files))
        self._file = self._open_file(0)

    # -- properties ---------------------------------------------------------------------------------

    @property
    def path(self) -> Path:
        """The bag folder."""
        return self._path

    @property
    def mcap_path(self) -> Path:
        """The MCAP storage file being written (the last one after :meth:`close`)."""
        return self._file.path

    @property
    def mcap_paths(self) -> list[Path]:
        """Every storage file so far, in order (the closed ones, then the open one)."""
        return [self._path / f.path for f in self._closed_files] + ([] if self._closed else [self._file.path])

    @property
    def split_policy(self) -> SplitPolicy:
        """The ``max_bag_size`` / ``max_bag_duration`` in force."""
        return self._split

    @property
    def flush_interval_s(self) -> float:
        """Maximum age of the open chunk's first message before the chunk is written."""
        return self._flush_interval_s

    @property
    def message_count(self) -> int:
        """Messages written so far (including those in the open chunk)."""
        return self._closed_messages + (0 if self._closed else self._file.message_count)

    @property
    def flushed_message_count(self) -> int:
        """Messages in closed chunks, i.e. in the files and recoverable after a crash."""
        return self._closed_messages + (0 if self._closed else self._file.flushed_count)

    @property
    def closed_file_message_count(self) -> int:
        """Messages in closed files, i.e. what ``metadata.yaml`` lists (readable without a reindex)."""
        return self._closed_messages

    @property
    def chunk_count(self) -> int:
        """Chunks written to the files so far."""
        return self._closed_chunks + (0 if self._closed else self._file.chunk_count)

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Topics added so far, by name, with their message counts."""
        return dict(self._topics)

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    # -- writing ------------------------------------------------------------------------------------

    def claim(self, name: str) -> bool:
        """Reserve a topic for one of several subscribers that write this bag (True for the first caller).

        Two recorders in one process that may both select a topic (the UQ node and its ``record_all``
        recorder) call this before subscribing: the first records the topic from its own subscription's
        first message, the other leaves it alone, so nothing is written twice and nothing waits for the
        later one's graph discovery.
        """
        topic_name = name if name.startswith("/") else f"/{name}"
        with self._lock:
            if topic_name in self._claims:
                return False
            self._claims.add(topic_name)
            return True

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
                if existing.type != type_name:
                    raise BagError(f"topic {topic_name!r} already added with type {existing.type!r}, not {type_name!r}")
                return existing
            if type_description_hash is None:
                try:
                    type_description_hash = type_hash(type_name)
                except SchemaError:
                    # rosbag2 writes an empty hash when it has none; the definition is what matters.
                    type_description_hash = ""
            message_definition(type_name)  # fail here, not at the first message, if it is not installed
            info = TopicInfo(
                name=topic_name,
                type=type_name,
                offered_qos_profiles=profiles,
                type_description_hash=type_description_hash,
            )
            self._file.channel_id(info)
            self._topics[topic_name] = info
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
        """Append one serialized message (to a new file first if the split policy says so).

        Parameters
        ----------
        topic : str
            A topic added with :meth:`add_topic`.
        data : bytes-like
            CDR bytes, from ``rclpy.serialization.serialize_message`` or a ``raw=True``
            subscription.
        log_time_ns : int
            Receive time, ns since the epoch (rosbag2's ``recv_timestamp``; the time readers order
            and replay by, and the one ``max_bag_duration`` is measured in).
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
            if self._split.should_split(self._file.size, self._file.start_ns, log_time_ns):
                self._split_locked()
            self._file.write(entry, payload, log_time_ns, publish_time_ns, sequence)
            entry.message_count += 1

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write an MCAP metadata record (e.g. the seed and the true parameters of a run).

        Written at once, outside chunks, so it survives a crash of the writer; repeated in every
        later file of a split bag.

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
            self._file.add_metadata(name, data)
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
            if self._closed or not self._file.chunk_is_old():
                return False
            self._file.flush()
            return True

    def flush(self) -> None:
        """Close the open chunk (if it has messages) and flush the file now."""
        with self._lock:
            self._check_open()
            self._file.flush()

    def close(self) -> BagMetadata:
        """Finish the bag: close the open file (``rosbag2`` record, summary), then ``metadata.yaml``.

        Idempotent: later calls return the same metadata without writing.

        Returns
        -------
        BagMetadata
            What was written to ``metadata.yaml``.
        """
        with self._lock:
            if self._closed:
                return self._metadata(self._closed_files)
            self._close_file_locked()
            self._closed = True
            return self._metadata(self._closed_files)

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
                    f"output folder {str(self._path)!r} exists and is not empty; choose a new folder or remove it"
                )
        try:
            self._path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagError(f"cannot create output folder {str(self._path)!r}: {exc.strerror}") from None

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"bag {str(self._path)!r} is closed")

    def _open_file(self, index: int) -> StorageFile:
        storage = StorageFile(
            self._path / storage_file_name(self._path, index),
            library=LIBRARY,
            chunk_size=self._chunk_size,
            flush_interval_s=self._flush_interval_s,
            compression=self._compression,
            fsync=self._fsync,
        )
        # Each file stands alone: a reader given one file still finds every topic and the run records.
        for topic in self._topics.values():
            storage.channel_id(topic)
        for name, data in self._user_metadata.items():
            storage.add_metadata(name, data)
        return storage

    def _close_file_locked(self) -> None:
        closing = self._file
        files = [*self._closed_files, closing.file_info()]
        metadata = self._metadata(files, include_open=True)
        closing.finish(metadata.to_yaml())
        self._closed_files = files
        self._closed_counts = {name: t.message_count for name, t in self._topics.items()}
        self._closed_messages += closing.message_count
        self._closed_chunks += closing.chunk_count
        write_metadata_file(self._path, metadata)

    def _split_locked(self) -> None:
        self._close_file_locked()
        self._file = self._open_file(len(self._closed_files))

    def _metadata(self, files: list[FileInfo], *, include_open: bool = False) -> BagMetadata:
        """BagMetadata of ``files``; topic counts of the closed files, plus the open one's if asked."""
        counts = {name: t.message_count for name, t in self._topics.items()} if include_open else self._closed_counts
        listed = [n for n in self._topics if n in counts]
        message_count = sum(f.message_count for f in files)
        spans = [f for f in files if f.message_count]
        start = min((f.starting_time_ns for f in spans), default=0)
        end = max((f.starting_time_ns + f.duration_ns for f in spans), default=0)
        return BagMetadata(
            duration_ns=end - start,
            starting_time_ns=start,
            message_count=message_count,
            topics=[
                replace(
                    self._topics[name],
                    offered_qos_profiles=list(self._topics[name].offered_qos_profiles),
                    message_count=counts[name],
                )
                for name in listed
            ],
            relative_file_paths=[f.path for f in files],
            files=list(files),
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
