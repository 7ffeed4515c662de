"""Run segments: an emulator restarted under a running UQ node starts new statistics, not one merged run.

A *segment* is a stretch of one emulator run as the UQ node sees it: its own
:class:`~gyro_uq.stats.accumulator.UqAccumulator` with its own time origin, loss counters and statistics.
Segment 0 starts with the node. A new segment starts (for every instance the node follows) when

* samples arrive whose stamps are more than ``segment_gap`` [s] after the newest stamp of the current
  segment, or more than ``segment_gap`` before its first one (a restarted emulator stamps on a new clock,
  a reset simulation on an earlier one) — :meth:`SegmentedRun.add` splits such a batch at the jump; or
* an instance publishes ``true_parameters`` again while it has been silent for at least ``stale_timeout``
  (a new emulator process announcing itself; the node calls :meth:`SegmentedRun.new_segment`). A
  ``true_parameters`` message while samples keep flowing is a run-time parameter change, not a restart.
  The new process's first samples may arrive before its ``true_parameters``: the node holds the samples
  of a resumed stream for a while (:mod:`gyro_uq.stats.resume`), so that they start the new segment.

When a segment ends, its remaining samples are processed (``final``), the node publishes its last
ensemble rows, and only its summary (with its mergeable state) is kept. The node's summary is that of the
current (last) segment at the top level, plus ``segment`` (index, reason), ``segments`` (one line per
segment) and ``earlier_segments`` (the full summaries of the ended ones). ``python -m gyro_uq.merge``
merges the segments of several parts that have the same time origin (the same emulator run seen by
several UQ nodes) and keeps segments of different origins apart (:func:`merge_segment_states`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike

from gyro_uq.stats.accumulator import UqAccumulator, UqSettings
from gyro_uq.stats.intervals import time_index_from_stamp

__all__ = ["FIRST_REASON", "SegmentedRun", "merge_segment_states", "segmented_summary"]

FIRST_REASON: Final = "start of the UQ node"


class SegmentedRun:
    """The UQ node's statistics as consecutive segments (see the module docstring).

    Parameters
    ----------
    settings : UqSettings
    origin_ns : int, optional
        Time origin of segment 0 [ns] (later segments learn theirs from their first stamp).
    segment_gap : float
        A jump of the stamps larger than this starts a new segment [s].
    on_close : callable, optional
        Called with the ending segment's accumulator (already processed with ``final``) before the next
        one starts: the node publishes its last rows there.
    """

    def __init__(
        self,
        settings: UqSettings,
        origin_ns: int | None = None,
        segment_gap: float = 10.0,
        on_close: Callable[[UqAccumulator], None] | None = None,
    ) -> None:
        if not segment_gap > 0:
            raise ValueError(f"segment_gap={segment_gap!r} s must be > 0")
        self.settings = settings
        self._gap = settings.samples(segment_gap)
        self._on_close = on_close
        self.current = UqAccumulator(settings, origin_ns)
        self.reason = FIRST_REASON
        self.ended: list[dict[str, Any]] = []  # summaries (with state) of the ended segments
        self._expected: set[tuple[str, int]] = set()

    @property
    def index(self) -> int:
        """Index of the current segment (0 for the first)."""
        return len(self.ended)

    def expect(self, stream: str, instance: int) -> None:
        """A stream every segment should receive (see :meth:`UqAccumulator.expect`)."""
        self._expected.add((stream, int(instance)))
        self.current.expect(stream, instance)

    def new_segment(self, reason: str) -> UqAccumulator:
        """End the current segment and start the next; return the new accumulator."""
        ended = self.current
        ended.process(final=True)
        if self._on_close is not None:
            self._on_close(ended)
        if ended.newest_index is not None:
            ended.mark_published(ended.newest_index)
        summary = ended.summary()
        summary["segment"] = {"index": self.index, "reason": self.reason}
        self.ended.append(summary)
        self.current = UqAccumulator(self.settings)
        self.reason = reason
        for stream, instance in sorted(self._expected):
            self.current.expect(stream, instance)
        return self.current

    def add(
        self,
        stream: str,
        instance: int | ArrayLike,
        stamps_ns: ArrayLike,
        values: ArrayLike,
        valid: ArrayLike | None = None,
    ) -> int:
        """:meth:`UqAccumulator.add`, starting a new segment at a jump of the stamps beyond ``segment_gap``."""
        stamps = np.asarray(stamps_ns).reshape(-1)
        acc = self.current
        span = acc.run_span()
        if span is None or stamps.size == 0 or not np.issubdtype(stamps.dtype, np.integer):
            return acc.add(stream, instance, stamps, values, valid)
        index = time_index_from_stamp(stamps.astype(np.int64), self.settings.sample_period_ns)
        jumped = (index > span[1] + self._gap) | (index < span[0] - self._gap)
        if not jumped.any():
            return acc.add(stream, instance, stamps, values, valid)
        keys = np.broadcast_to(np.asarray(instance, np.int64), stamps.shape)
        vals = np.asarray(values, np.float64)
        # One value per sample (axes z), or one (x, y, z) row per sample (a triad): split by rows.
        vals = vals.reshape(-1) if self.settings.axes == "z" else vals.reshape(stamps.size, -1)
        marks = np.ones(stamps.size, bool) if valid is None else np.asarray(valid, bool).reshape(-1)
        before = ~jumped
        accepted = acc.add(stream, keys[before], stamps[before], vals[before], marks[before]) if before.any() else 0
        first = int(np.flatnonzero(jumped)[0])
        seconds = (int(index[first]) - span[1]) * self.settings.sample_period
        self.new_segment(f"{stream} stamps jumped {seconds:+.3f} s from the newest stamp of segment {self.index}")
        return accepted + self.add(stream, keys[jumped], stamps[jumped], vals[jumped], marks[jumped])

    def summary(self) -> dict[str, Any]:
        """The current segment's summary with the segment list and the ended segments (module docstring)."""
        current = self.current.summary()
        current["segment"] = {"index": self.index, "reason": self.reason}
        return segmented_summary([*self.ended, current])


def _brief(summary: Mapping[str, Any]) -> dict[str, Any]:
    loss = summary.get("loss", {})
    return {
        **summary.get("segment", {}),
        "origin_ns": summary.get("origin_ns"),
        "instances": len(summary.get("instances", [])),
        "received": {s: t.get("received", 0) for s, t in loss.items()},
        "lossless": summary.get("lossless"),
    }


def segmented_summary(segments: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One summary from per-segment summaries in order: the last at the top level, with ``segments`` and
    ``earlier_segments``."""
    if not segments:
        raise ValueError("segments is empty; at least one segment summary is required")
    result = dict(segments[-1])
    result["segments"] = [_brief(s) for s in segments]
    result["earlier_segments"] = [
        {k: v for k, v in s.items() if k not in ("segments", "earlier_segments")} for s in segments[:-1]
    ]
    return result


def segment_states(summary: Mapping[str, Any]) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """(segment info, mergeable state) of every segment of a node summary, oldest first.

    Raises
    ------
    KeyError
        If a segment has no ``state``.
    """
    parts = [*summary.get("earlier_segments", []), summary]
    return [(dict(p.get("segment", {"index": 0, "reason": FIRST_REASON})), p["state"]) for p in parts]


def merge_segment_states(parts: Iterable[tuple[Mapping[str, Any], Mapping[str, Any]]]) -> list[dict[str, Any]]:
    """Merge (segment info, state) pairs of several summaries: the states of equal time origin are one segment
    (parts over different instances of the same emulator run) and merge exactly; different origins stay
    separate segments, ordered by origin. Returns the per-segment summaries (with state)."""
    groups: dict[int, list[tuple[Mapping[str, Any], UqAccumulator]]] = {}
    for info, state in parts:
        acc = UqAccumulator.from_dict(state)
        origin = acc.origin_index if acc.origin_ns is not None else -(2**62)
        groups.setdefault(origin, []).append((info, acc))
    summaries = []
    previous: tuple[int, int] | None = None
    for position, origin in enumerate(sorted(groups)):
        members = groups[origin]
        merged = UqAccumulator.combined(acc for _, acc in members)
        span = merged.run_span()
        if previous is not None and span is not None and span[0] <= previous[1]:
            raise ValueError(
                f"segments with different time origins overlap in time (indices {previous} and {span}): parts of "
                "one run must have the same time origin (give the UQ nodes time_origin_ns)"
            )
        previous = span if span is not None else previous
        summary = merged.summary()
        reasons = sorted({str(info.get("reason", FIRST_REASON)) for info, _ in members})
        summary["segment"] = {"index": position, "reason": "; ".join(reasons), "parts": len(members)}
        summaries.append(summary)
    return summaries
