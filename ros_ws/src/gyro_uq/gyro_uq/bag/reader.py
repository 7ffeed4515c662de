"""Read rosbag2 MCAP bags, including files cut short by a killed recorder.

A bag is either a rosbag2 folder (``metadata.yaml`` plus one ``.mcap`` file, or only the ``.mcap``
file when the recorder died before writing ``metadata.yaml``) or a bare ``.mcap`` file.

Messages are read sequentially in file order with mcap's stream reader, never through the summary
section, so a file without footer or summary (the writer was killed) reads the same way as a
complete one. The file is first walked record by record (lengths only, no decompression) to find
the end of the last *complete* top-level record; reading stops there, so a half-written chunk at
the tail is dropped cleanly and everything before it is returned. :attr:`BagReader.truncated`
reports such a file; any other damage (bad magic, corrupt chunk, CRC mismatch) raises
:class:`~gyro_uq.bag.errors.BagFormatError`.

File order is log-time order for bags written by :mod:`gyro_uq.bag.recorder` (receive time is
monotonic); a writer given out-of-order times gets its messages back in the order written.
"""

from __future__ import annotations

import os
import struct
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from gyro_uq.bag.errors import BagError, BagFormatError
from gyro_uq.bag.metadata import BagMetadata, TopicInfo
from gyro_uq.bag.qos import parse_qos_profiles
from gyro_uq.bag.schemas import message_class

__all__ = ["BagMessage", "BagReader", "DecodedMessage"]

_MAGIC = b"\x89MCAP0\r\n"
_RECORD_PREFIX = struct.Struct("<BQ")
_ROSBAG2_RECORD = "rosbag2"


@dataclass(frozen=True, slots=True)
class BagMessage:
    """One serialized message as stored in the bag.

    Attributes
    ----------
    topic : str
        Topic name.
    type_name : str
        ROS type, e.g. ``"sensor_msgs/msg/Imu"`` (the channel's schema name).
    log_time_ns : int
        Receive time (ns since the epoch).
    data : bytes
        CDR bytes, ready for ``rclpy.serialization.deserialize_message`` or a raw publish.
    publish_time_ns : int
        Send time.
    sequence : int
        Publisher sequence number, 0 if unknown.
    """

    topic: str
    type_name: str
    log_time_ns: int
    data: bytes
    publish_time_ns: int = 0
    sequence: int = 0


@dataclass(frozen=True, slots=True)
class DecodedMessage:
    """A message decoded into its rclpy message class.

    Attributes
    ----------
    topic, type_name : str
        As in :class:`BagMessage`.
    log_time_ns, publish_time_ns : int
        As in :class:`BagMessage`.
    message : Any
        Instance of the rclpy message class (e.g. ``sensor_msgs.msg.Imu``).
    """

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    message: Any


@dataclass(frozen=True, slots=True)
class _Layout:
    size: int
    valid_end: int
    has_footer: bool


class _Bounded:
    """A read-only view of a file's first ``limit`` bytes (mcap's stream reader only calls read)."""

    def __init__(self, handle: IO[bytes], limit: int) -> None:
        self._handle = handle
        self._remaining = limit

    def read(self, size: int = -1) -> bytes:
        if size < 0 or size > self._remaining:
            size = self._remaining
        data = self._handle.read(size)
        self._remaining -= len(data)
        return data

    @property
    def exhausted(self) -> bool:
        return self._remaining == 0


def _scan_layout(path: Path) -> _Layout:
    # Lengths only: finds where the last complete record ends without decompressing anything.
    size = path.stat().st_size
    with path.open("rb") as handle:
        if handle.read(len(_MAGIC)) != _MAGIC:
            raise BagFormatError(f"{path} is not an MCAP file (bad or missing magic)")
        offset = len(_MAGIC)
        first = True
        while True:
            prefix = handle.read(_RECORD_PREFIX.size)
            if len(prefix) < _RECORD_PREFIX.size:
                break
            opcode, length = _RECORD_PREFIX.unpack(prefix)
            if first and opcode != Opcode.HEADER:
                raise BagFormatError(f"{path} does not start with an MCAP header record")
            first = False
            end = offset + _RECORD_PREFIX.size + length
            if end > size:
                break
            if opcode == Opcode.FOOTER:
                handle.seek(end)
                if handle.read(len(_MAGIC)) == _MAGIC:
                    return _Layout(size, size, True)
                break
            offset = end
            handle.seek(offset)
    if first:
        raise BagFormatError(f"{path} was cut off before its MCAP header record ({size} bytes)")
    return _Layout(size, offset, False)


def _locate(path: Path) -> tuple[Path, Path | None]:
    """Return ``(mcap file, metadata.yaml or None)`` for a bag folder or a bare file."""
    if path.is_file():
        return path, None
    if not path.is_dir():
        raise BagError(f"bag {str(path)!r} does not exist")
    metadata_path = path / "metadata.yaml"
    if metadata_path.is_file():
        metadata = BagMetadata.from_yaml(metadata_path.read_text(encoding="utf-8"))
        if metadata.storage_identifier != "mcap":
            raise BagFormatError(
                f"bag {str(path)!r} uses storage {metadata.storage_identifier!r}; only 'mcap' is supported"
            )
        if len(metadata.relative_file_paths) != 1:
            raise BagFormatError(
                f"bag {str(path)!r} has {len(metadata.relative_file_paths)} storage files; "
                "only single-file bags are supported"
            )
        mcap_path = path / Path(metadata.relative_file_paths[0]).name
        if not mcap_path.is_file():
            raise BagFormatError(f"storage file {str(mcap_path)!r} named in {metadata_path} is missing")
        return mcap_path, metadata_path
    candidates = sorted(path.glob("*.mcap"))
    if len(candidates) != 1:
        found = ", ".join(c.name for c in candidates) or "none"
        raise BagFormatError(
            f"bag folder {str(path)!r} has no metadata.yaml and not exactly one .mcap file (found: {found})"
        )
    return candidates[0], None


class BagReader:
    """Read messages and metadata of a rosbag2 MCAP bag.

    Parameters
    ----------
    path : str or os.PathLike
        Bag folder or ``.mcap`` file.

    Raises
    ------
    BagError
        If the path does not exist.
    BagFormatError
        If it is not a readable MCAP bag.

    Examples
    --------
    >>> with BagReader("/tmp/run1") as bag:  # doctest: +SKIP
    ...     for msg in bag.messages(topics=["/imu"]):
    ...         print(msg.log_time_ns, len(msg.data))
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self._path = Path(path)
        self._mcap_path, self._metadata_path = _locate(self._path)
        self._layout = _scan_layout(self._mcap_path)
        self._closed = False
        self._header: Header | None = None
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._counts: Counter[int] | None = None
        self._records: list[Metadata] | None = None
        self._metadata: BagMetadata | None = None
        if self._metadata_path is not None:
            self._metadata = BagMetadata.from_yaml(self._metadata_path.read_text(encoding="utf-8"))
        self._read_header()

    # -- properties ---------------------------------------------------------------------------------

    @property
    def path(self) -> Path:
        """The path given (folder or file)."""
        return self._path

    @property
    def mcap_path(self) -> Path:
        """The MCAP storage file."""
        return self._mcap_path

    @property
    def profile(self) -> str:
        """MCAP header profile (``"ros2"`` for rosbag2 bags)."""
        return self._header.profile if self._header else ""

    @property
    def library(self) -> str:
        """MCAP header library string of the writer."""
        return self._header.library if self._header else ""

    @property
    def truncated(self) -> bool:
        """Whether the file ends without a footer (the writer did not close it, e.g. was killed)."""
        return not self._layout.has_footer

    @property
    def discarded_bytes(self) -> int:
        """Bytes after the last complete record, ignored (a partly written chunk); 0 if complete."""
        return self._layout.size - self._layout.valid_end

    @property
    def metadata(self) -> BagMetadata | None:
        """rosbag2 BagMetadata from ``metadata.yaml``, else from the ``rosbag2`` record, else None.

        None means the writer never closed the bag; :attr:`topics` still has the counts.
        """
        if self._metadata is None:
            record = self.metadata_records.get(_ROSBAG2_RECORD)
            if record and "serialized_metadata" in record:
                self._metadata = BagMetadata.from_yaml(record["serialized_metadata"])
        return self._metadata

    @property
    def metadata_records(self) -> dict[str, dict[str, str]]:
        """All MCAP metadata records by name, including ``rosbag2`` (later records of a name win)."""
        self._index()
        assert self._records is not None
        merged: dict[str, dict[str, str]] = {}
        for record in self._records:
            merged.setdefault(record.name, {}).update(record.metadata)
        return merged

    @property
    def user_metadata(self) -> dict[str, dict[str, str]]:
        """The metadata records other than rosbag2's own."""
        return {k: v for k, v in self.metadata_records.items() if k != _ROSBAG2_RECORD}

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Topics (channels) of the bag by name, with type, QoS, type hash and message count."""
        self._index()
        assert self._counts is not None
        topics: dict[str, TopicInfo] = {}
        for channel in self._channels.values():
            schema = self._schemas.get(channel.schema_id)
            info = topics.get(channel.topic)
            if info is None:
                info = TopicInfo(
                    name=channel.topic,
                    type=schema.name if schema else "",
                    serialization_format=channel.message_encoding,
                    offered_qos_profiles=parse_qos_profiles(channel.metadata.get("offered_qos_profiles")),
                    type_description_hash=channel.metadata.get("topic_type_hash", ""),
                )
                topics[channel.topic] = info
            info.message_count += self._counts.get(channel.id, 0)
        return topics

    @property
    def message_count(self) -> int:
        """Messages readable from the file."""
        self._index()
        assert self._counts is not None
        return sum(self._counts.values())

    # -- reading ------------------------------------------------------------------------------------

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Iterate serialized messages in file order.

        Parameters
        ----------
        topics : iterable of str, optional
            Only these topics (default: all).

        Yields
        ------
        BagMessage
            Topic, type name, log time, CDR bytes, publish time, sequence.

        Raises
        ------
        BagFormatError
            If the file is damaged other than by truncation.
        """
        wanted = None if topics is None else set(topics)
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for record in self._iter_records():
            if isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise BagFormatError(
                        f"{self._mcap_path}: message on channel {record.channel_id} before its channel record"
                    )
                if wanted is not None and channel.topic not in wanted:
                    continue
                schema = schemas.get(channel.schema_id)
                yield BagMessage(
                    topic=channel.topic,
                    type_name=schema.name if schema else "",
                    log_time_ns=record.log_time,
                    data=bytes(record.data),
                    publish_time_ns=record.publish_time,
                    sequence=record.sequence,
                )
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record

    def decoded_messages(self, topics: Iterable[str] | None = None) -> Iterator[DecodedMessage]:
        """Iterate messages decoded with rclpy (``deserialize_message`` into the installed class).

        Raises
        ------
        SchemaError
            If a message type's Python package is not installed.
        """
        from rclpy.serialization import deserialize_message

        for msg in self.messages(topics):
            cls = message_class(msg.type_name)
            yield DecodedMessage(
                topic=msg.topic,
                type_name=msg.type_name,
                log_time_ns=msg.log_time_ns,
                publish_time_ns=msg.publish_time_ns,
                message=deserialize_message(msg.data, cls),
            )

    def __iter__(self) -> Iterator[BagMessage]:
        return self.messages()

    def close(self) -> None:
        """Mark the reader closed (each iteration opens and closes the file itself)."""
        self._closed = True

    def __enter__(self) -> BagReader:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------------------

    def _open_file(self) -> IO[bytes]:
        # A handle per pass: iterating messages while asking for topics must not share a position.
        if self._closed:
            raise BagError(f"bag {str(self._path)!r} is closed")
        try:
            return self._mcap_path.open("rb")
        except OSError as exc:
            raise BagError(f"cannot open {str(self._mcap_path)!r}: {exc.strerror}") from None

    def _read_header(self) -> None:
        records = self._iter_records()
        try:
            first = next(records, None)
        finally:
            records.close()
        if isinstance(first, Header):
            self._header = first

    def _iter_records(self) -> Iterator[Any]:
        with self._open_file() as handle:
            yield from self._records_of(handle)

    def _records_of(self, handle: IO[bytes]) -> Iterator[Any]:
        bounded = _Bounded(handle, self._layout.valid_end)
        reader = StreamReader(bounded, validate_crcs=True)  # type: ignore[arg-type]
        try:
            yield from reader.records
        except EndOfFile:
            # Expected only where the last complete record ends; anywhere else the file lies
            # about its own record lengths.
            if self._layout.has_footer or not bounded.exhausted:
                raise BagFormatError(f"{self._mcap_path}: unexpected end of data inside a record") from None
        except (McapError, struct.error, ValueError, UnicodeDecodeError) as exc:
            raise BagFormatError(f"{self._mcap_path}: corrupt MCAP data: {exc}") from None
        except (zstandard.ZstdError, RuntimeError) as exc:
            # Decompressors' own errors for a corrupt chunk (lz4 raises plain RuntimeError).
            raise BagFormatError(f"{self._mcap_path}: corrupt chunk: {exc}") from None

    def _index(self) -> None:
        if self._counts is not None:
            return
        if self._layout.has_footer and self._index_from_summary():
            return
        counts: Counter[int] = Counter()
        records: list[Metadata] = []
        for record in self._iter_records():
            if isinstance(record, Message):
                counts[record.channel_id] += 1
            elif isinstance(record, Schema):
                self._schemas[record.id] = record
            elif isinstance(record, Channel):
                self._channels[record.id] = record
            elif isinstance(record, Metadata):
                records.append(record)
        self._counts, self._records = counts, records

    def _index_from_summary(self) -> bool:
        try:
            with self._open_file() as handle:
                reader = SeekingReader(handle)
                summary = reader.get_summary()
                if summary is None or summary.statistics is None:
                    return False
                records = list(reader.iter_metadata())
        except (McapError, struct.error, ValueError) as exc:
            raise BagFormatError(f"{self._mcap_path}: corrupt MCAP summary: {exc}") from None
        self._schemas.update(summary.schemas)
        self._channels.update(summary.channels)
        self._counts = Counter(summary.statistics.channel_message_counts)
        self._records = records
        return True
