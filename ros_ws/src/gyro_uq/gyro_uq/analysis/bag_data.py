"""A gyro_emu bag as arrays: per instance and stream the stamps and rates, plus the metadata records.

ROS-free apart from the message classes the reader may need for the truth fallback path; used by the
analysis (:mod:`gyro_uq.analysis.analyze`) and the tests. Topics are recognised by name, as the emulator writes them:
``<ns>/imu/data``, ``<ns>/imu/data_raw``, ``<ns>/truth/angular_velocity`` with the instance namespace
``<ns>`` (empty for a single instance); the UQ node's statistics topics and metadata records
(``gyro_uq/settings``, ``gyro_uq/summary``, ``gyro_sim/run``, ``gyro_sim/true_parameters/<ns>``) are read
when present.

Every message's full vector (x, y, z) is decoded; ``Series.values`` is the z component (a single-axis
gyro's rate), ``Series.vectors`` all three (a triad's). Whether the bag holds triads
(:meth:`GyroBag.axes`) is read from the UQ node's settings record, else from the emulator's
``true_parameters`` value ``axes``, else it is single-axis z.
"""

from __future__ import annotations

import json
import os
import re
from collections import defaultdict
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from gyro_sim.naming import IMU_DATA, IMU_DATA_RAW, TRUTH_RATE, instance_index
from gyro_uq.bag.cdr import AXES, extract_imu_rates, extract_stamped_vector
from gyro_uq.bag.reader import BagReader
from gyro_uq.stats.accumulator import SHARED, UqAccumulator, UqSettings
from gyro_uq.stats.axes import check_axes

__all__ = ["GyroBag", "Series", "load_gyro_bag", "offline_accumulator"]

STREAM_SUFFIXES: Final = {"data": IMU_DATA, "raw": IMU_DATA_RAW, "truth": TRUTH_RATE}
_TOPIC = re.compile(r"^(?P<ns>(?:/[^/]+)*?)/(?P<suffix>" + "|".join(map(re.escape, STREAM_SUFFIXES.values())) + ")$")


@dataclass
class Series:
    """One stream of one instance, in bag (arrival) order.

    Attributes
    ----------
    stamps_ns : ndarray of int64
        header.stamp [ns].
    values : ndarray of float64
        Rate about z [rad/s].
    log_time_ns : ndarray of int64
        Receive time recorded in the bag [ns].
    vectors : ndarray of float64, shape (M, 3), or None
        The whole vector (x, y, z) [rad/s] (a triad's rates; for a single-axis gyro x and y are 0).
    valid : ndarray of bool, shape (M,), or None
        False for an Imu sample marked "no estimate" (REP-145, the emulator's settling instances); None:
        all valid (truth).
    """

    stamps_ns: NDArray[np.int64]
    values: NDArray[np.float64]
    log_time_ns: NDArray[np.int64]
    vectors: NDArray[np.float64] | None = None
    valid: NDArray[np.bool_] | None = None

    def sorted(self) -> Series:
        """The valid samples by stamp, duplicates removed (what an analysis of the signal uses)."""
        usable = np.ones(self.stamps_ns.size, bool) if self.valid is None else self.valid
        rows = np.flatnonzero(usable)
        stamps, first = np.unique(self.stamps_ns[rows], return_index=True)
        keep = rows[first]
        vectors = None if self.vectors is None else self.vectors[keep]
        return Series(stamps, self.values[keep], self.log_time_ns[keep], vectors)

    def component(self, axis: str) -> NDArray[np.float64]:
        """One component [rad/s]: ``"z"`` is :attr:`values`, ``"x"``/``"y"`` a column of :attr:`vectors`.

        Raises
        ------
        ValueError
            If ``axis`` is not x, y or z, or x/y is asked of a series without vectors.
        """
        if axis == "z":
            return self.values
        if axis not in AXES:
            raise ValueError(f"axis={axis!r} is not a vector component; use one of {tuple(AXES)}")
        if self.vectors is None:
            raise ValueError(f"this series holds only the z component; axis={axis!r} is not available")
        return self.vectors[:, AXES.index(axis)]

    def rows(self, axes: str) -> NDArray[np.float64]:
        """The samples as the accumulator takes them: (M,) z values for axes z, (M, 3) rows for xyz."""
        if check_axes(axes) == "z":
            return self.values
        return np.stack([self.component(a) for a in axes], axis=1)


@dataclass
class GyroBag:
    """The content of a gyro_emu bag that the analysis needs.

    Attributes
    ----------
    path : str
        The bag folder or file.
    namespaces : dict of str to int
        Instance namespace (without leading slash) to instance index.
    series : dict of (str, int) to Series
        (stream, instance) to samples; stream is "data", "raw" or "truth".
    records : dict of str to dict
        MCAP metadata records (rosbag2's own excluded).
    topics : dict of str to (type, message count)
    truncated : bool
        The bag was not closed (its writer was killed): read up to the last complete chunk.
    stats_messages : dict of str to list of bytes
        Serialized messages of the UQ node's topics (``/gyro_uq/...``), in order.
    """

    path: str
    namespaces: dict[str, int]
    series: dict[tuple[str, int], Series]
    records: dict[str, dict[str, str]]
    topics: dict[str, tuple[str, int]]
    truncated: bool
    stats_messages: dict[str, list[bytes]] = field(default_factory=dict)

    @property
    def instances(self) -> list[int]:
        return sorted(self.namespaces.values())

    def online_summary(self) -> dict[str, Any] | None:
        """The UQ node's final summary stored in the bag (record ``gyro_uq/summary``), if any."""
        record = self.records.get("gyro_uq/summary")
        return json.loads(record["json"]) if record and "json" in record else None

    def axes(self) -> str:
        """``"z"`` or ``"xyz"``: the UQ node's recorded settings, else the instances' announced ``axes``
        (true_parameters records), else ``"z"``.

        Raises
        ------
        ValueError
            If the instances announce different axes, or an unknown value.
        """
        settings = self.uq_settings()
        if settings is not None:
            return settings.axes
        announced = {v["axes"] for v in self.true_parameters().values() if "axes" in v}
        if len(announced) > 1:
            raise ValueError(f"{self.path}: the instances announce different axes {sorted(announced)}")
        return check_axes(announced.pop()) if announced else "z"

    def uq_settings(self) -> UqSettings | None:
        """The UQ node's accumulator settings (record ``gyro_uq/settings``), if any."""
        record = self.records.get("gyro_uq/settings")
        if not record or "uq_settings" not in record:
            return None
        return UqSettings(**json.loads(record["uq_settings"]))

    def true_parameters(self) -> dict[int, dict[str, str]]:
        """Instance index to its true parameters (records ``gyro_sim/true_parameters/<ns>``)."""
        result = {}
        for name, values in self.records.items():
            if name.startswith("gyro_sim/true_parameters/"):
                namespace = name.split("/", 2)[2]
                index = self.namespaces.get(namespace)
                if index is None and "instance" in values:
                    index = int(values["instance"])
                if index is not None:
                    result[index] = dict(values)
        return result

    def sample_period_ns(self) -> int:
        """Sample period [ns]: from the UQ settings, else the median stamp step of the data."""
        settings = self.uq_settings()
        if settings is not None:
            return settings.sample_period_ns
        for (stream, _), series in self.series.items():
            if stream == "data" and series.stamps_ns.size > 2:
                return int(np.median(np.diff(np.unique(series.stamps_ns))))
        raise ValueError(f"{self.path}: cannot tell the sample period (no UQ settings record, no data)")


def load_gyro_bag(path: str | os.PathLike[str]) -> GyroBag:
    """Read a bag folder or .mcap file written by the UQ node, gyro_record or any rosbag2-like recorder.

    Raises
    ------
    gyro_uq.bag.BagError
        If the file is not a readable bag.
    ValueError
        If the bag has no ``imu/data`` topic.
    """
    with BagReader(path) as reader:
        topics = {name: (info.type, info.message_count) for name, info in reader.topics.items()}
        streams: dict[str, tuple[str, str]] = {}
        for name in topics:
            match = _TOPIC.match(name)
            if match:
                suffix = match.group("suffix")
                stream = next(s for s, t in STREAM_SUFFIXES.items() if t == suffix)
                streams[name] = (match.group("ns").strip("/"), stream)
        if not any(stream == "data" for _, stream in streams.values()):
            raise ValueError(f"{path}: no <namespace>/imu/data topic; topics: {sorted(topics)}")
        namespaces_seen = sorted({ns for ns, stream in streams.values() if stream != "truth"})
        namespaces = {ns: instance_index(ns, i) for i, ns in enumerate(namespaces_seen)}
        raw: dict[str, list[bytes]] = defaultdict(list)
        log: dict[str, list[int]] = defaultdict(list)
        stats: dict[str, list[bytes]] = defaultdict(list)
        for msg in reader.messages():
            if msg.topic in streams:
                raw[msg.topic].append(msg.data)
                log[msg.topic].append(msg.log_time_ns)
            elif msg.topic.startswith("/gyro_uq/"):
                stats[msg.topic].append(msg.data)
        records = reader.user_metadata
        truncated = reader.truncated
    series: dict[tuple[str, int], Series] = {}
    for topic, messages in raw.items():
        namespace, stream = streams[topic]
        if stream == "truth" and namespace not in namespaces:
            continue
        valid = None
        if stream == "truth":
            stamps, vectors = extract_stamped_vector(messages, "vector3_stamped")
        else:
            stamps, vectors, valid = extract_imu_rates(messages)
        log_times = np.asarray(log[topic], np.int64)
        series[(stream, namespaces[namespace])] = Series(stamps, vectors[:, 2].copy(), log_times, vectors, valid)
    return GyroBag(str(path), namespaces, series, records, topics, truncated, dict(stats))


def offline_accumulator(
    bag: GyroBag,
    settings: UqSettings | None = None,
    origin_ns: int | None = None,
    truth: str = "auto",
    axes: str | None = None,
) -> UqAccumulator:
    """Recompute the UQ statistics from the bag with the same accumulator the node runs.

    Parameters
    ----------
    bag : GyroBag
    settings : UqSettings, optional
        Default: the UQ node's recorded settings, else :class:`UqSettings` defaults at the bag's period.
    origin_ns : int, optional
        Time origin; default the online summary's, else learnt from the first stamp as the node does.
    truth : {"auto", "shared", "per_instance"}
        "shared" uses the first instance's truth for all (what the node does by default); "auto" follows
        the node's recorded truth mode.
    axes : {"z", "xyz"}, optional
        Single-axis or triad statistics (overrides the settings' axes); default: those of ``settings``
        when given, else :meth:`GyroBag.axes`.

    Returns
    -------
    UqAccumulator
        Processed with ``final``; samples are fed in the order they were recorded (log time), per stream.
    """
    explicit = settings is not None
    settings = settings or bag.uq_settings() or UqSettings(sample_period_ns=bag.sample_period_ns())
    if axes is not None:
        wanted = check_axes(axes)
    else:
        wanted = settings.axes if explicit else bag.axes()
    if settings.axes != wanted:
        settings = replace(settings, axes=wanted)
    online = bag.online_summary()
    if origin_ns is None and online is not None:
        origin_ns = online.get("origin_ns")
    record = bag.records.get("gyro_uq/settings", {})
    if truth == "auto":
        truth = record.get("truth_mode", "shared")
    acc = UqAccumulator(settings, origin_ns)
    truths = {i: s for (stream, i), s in bag.series.items() if stream == "truth"}
    if truths:
        if truth == "shared":
            first = min(truths)
            acc.add("truth", SHARED, truths[first].stamps_ns, truths[first].rows(settings.axes))
        else:
            for instance, s in sorted(truths.items()):
                acc.add("truth", instance, s.stamps_ns, s.rows(settings.axes))
    for stream in ("data", "raw"):
        for (name, instance), s in sorted(bag.series.items()):
            if name == stream:
                acc.add(stream, instance, s.stamps_ns, s.rows(settings.axes), s.valid)
    acc.process(final=True)
    for name, values in bag.records.items():
        if name.startswith("gyro_sim/true_parameters/"):
            acc.add_metadata("true_parameters/" + name.split("/", 2)[2], values)
    return acc


def parameters_as_floats(values: Mapping[str, str]) -> dict[str, float]:
    """The numeric entries of a true-parameters record."""
    out = {}
    for key, value in values.items():
        try:
            out[key] = float(value)
        except ValueError:
            continue
    return out
