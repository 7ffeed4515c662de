"""Arrival bookkeeping of one stream of one instance: received, duplicates, out of order, late, gaps, missing,
invalid.

The meanings of the counters are stated in :mod:`gyro_uq.stats.accumulator`; the coverage of the time indices
received is an :class:`~gyro_uq.stats.intervals.IntervalSet`, from which duplicates, gaps and the loss are read.

Bounded for any run length: the coverage holds one interval per run of received indices, so a stream that
keeps losing samples (an overloaded machine) would grow by one interval per loss event. With the
accumulator's ``ensemble_window`` set, past :data:`MAX_COVERAGE_INTERVALS` the intervals behind the released
ensemble rows are *sealed* (:meth:`StreamCounters.seal_before`): only their count of distinct indices and
of holes is kept (and the first :data:`MAX_MISSING_RANGES` holes ever seen, for the report). A sample that
arrives later for an index below the sealed boundary cannot be told from a duplicate any more: it is
counted as ``expired`` and dropped. Every loss count stays exact.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from gyro_uq.stats.intervals import IntervalSet

__all__ = ["LOSS_COUNTERS", "MAX_COVERAGE_INTERVALS", "MAX_MISSING_RANGES", "StreamCounters"]

IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

LOSS_COUNTERS: Final = ("received", "duplicates", "out_of_order", "late", "gaps", "missing", "silent", "invalid")
_SUMMED: Final = (
    "received",
    "invalid",
    "duplicates",
    "out_of_order",
    "late",
    "gaps",
    "silent",
    "expired",
    "sealed_distinct",
    "sealed_holes",
)
MAX_COVERAGE_INTERVALS: Final = 1024
"""Coverage intervals kept per stream and instance before the oldest half is sealed (module docstring)."""
MAX_MISSING_RANGES: Final = 20
"""Missing ranges listed per stream and instance in the summary (the count of all of them is exact)."""


@dataclass
class StreamCounters:
    """Arrival bookkeeping of one stream of one instance (meanings in the module docstring)."""

    received: int = 0
    invalid: int = 0
    duplicates: int = 0
    out_of_order: int = 0
    late: int = 0
    gaps: int = 0
    silent: int = 0
    expired: int = 0
    sealed_distinct: int = 0
    sealed_holes: int = 0
    first_index: int | None = None
    newest_index: int | None = None
    coverage: IntervalSet = field(default_factory=IntervalSet.empty, repr=False)
    sealed_ranges: list[tuple[int, int]] = field(default_factory=list, repr=False)

    @property
    def distinct(self) -> int:
        """Distinct time indices received."""
        return self.sealed_distinct + self.coverage.size

    @property
    def sealed_through(self) -> int | None:
        """Indices below this are sealed (counted, no longer listed), or None if nothing is sealed."""
        if not self.sealed_holes or not self.coverage.starts.size:
            return None
        return int(self.coverage.starts[0])

    @property
    def holes(self) -> int:
        """Runs of indices never received between the first and the newest received."""
        return self.sealed_holes + max(int(self.coverage.starts.size) - 1, 0)

    def seal_before(self, horizon: int) -> None:
        """Seal the coverage intervals that end at or before ``horizon``, if more than the bound are held.

        The accumulator calls this with the horizon of the rows its ensemble window has released, so a
        sample can only expire here if it arrives after its ensemble row was published and released.
        """
        starts, ends = self.coverage.starts, self.coverage.ends
        if starts.size <= MAX_COVERAGE_INTERVALS:
            return
        # Intervals 0..sealed-1 go, each followed by a hole; at least one interval stays (the boundary).
        sealed = min(int(np.searchsorted(ends, horizon, side="right")), int(starts.size) - 1)
        if sealed <= 0:
            return
        room = MAX_MISSING_RANGES - len(self.sealed_ranges)
        if room > 0:
            holes = zip(ends[:sealed][:room].tolist(), starts[1 : sealed + 1][:room].tolist(), strict=True)
            self.sealed_ranges += [(int(a), int(b) - 1) for a, b in holes]
        self.sealed_distinct += int(np.sum(ends[:sealed] - starts[:sealed]))
        self.sealed_holes += sealed
        self.coverage = IntervalSet(starts[sealed:].copy(), ends[sealed:].copy())

    @property
    def missing(self) -> int:
        """Indices between the first and the newest received that never arrived (lost or skipped)."""
        if self.first_index is None or self.newest_index is None:
            return 0
        return self.newest_index - self.first_index + 1 - self.distinct

    def observe(self, index: IntArray, horizon: int | None) -> BoolArray:
        """Count a batch given in arrival order; return the mask of the samples that are not duplicates."""
        n = int(index.size)
        if n == 0:
            return np.ones(0, bool)
        self.received += n
        first, last = int(index[0]), int(index[-1])
        step = np.diff(index)
        if (self.newest_index is None or first > self.newest_index) and bool(np.all(step > 0)):
            # The ordinary case, in order and new: no duplicates, no out-of-order, no set arithmetic.
            jumped = self.newest_index is not None and first > self.newest_index + 1
            self.gaps += int(np.count_nonzero(step > 1)) + int(jumped)
            if horizon is not None and first <= horizon:
                self.late += int(np.count_nonzero(index <= horizon))
            if last - first + 1 == n and self.coverage.ends.size and int(self.coverage.ends[-1]) == first:
                ends = self.coverage.ends.copy()
                ends[-1] = last + 1
                self.coverage = IntervalSet(self.coverage.starts, ends)
            else:
                self.coverage = self.coverage.union(IntervalSet.from_sorted_unique(index))
            self.first_index = first if self.first_index is None else self.first_index
            self.newest_index = last
            return np.ones(n, bool)
        _, first_seen = np.unique(index, return_index=True)
        repeated = np.ones(n, bool)
        repeated[first_seen] = False
        boundary = self.sealed_through
        expired = np.zeros(n, bool) if boundary is None else index < boundary
        keep = ~(repeated | expired | self.coverage.contains(index))
        self.expired += int(np.count_nonzero(expired))
        self.duplicates += n - int(keep.sum()) - int(np.count_nonzero(expired))
        # The newest index seen before each sample, in arrival order: older is out of order, newer by more
        # than one is a gap (a forward jump over indices not received yet).
        start = first - 1 if self.newest_index is None else self.newest_index
        before = np.maximum.accumulate(np.concatenate(([start], index[:-1])))
        self.out_of_order += int(np.count_nonzero(keep & (index < before)))
        self.gaps += int(np.count_nonzero(keep & (index > before + 1)))
        if horizon is not None:
            self.late += int(np.count_nonzero(keep & (index <= horizon)))
        accepted = np.unique(index[keep])
        if accepted.size:
            self.coverage = self.coverage.union(IntervalSet.from_sorted_unique(accepted))
            low, high = int(accepted[0]), int(accepted[-1])
            self.first_index = low if self.first_index is None else min(self.first_index, low)
            self.newest_index = high if self.newest_index is None else max(self.newest_index, high)
        return keep

    def overlaps(self, other: StreamCounters) -> bool:
        """Whether the two parts may hold a sample of the same index (conservative over sealed stretches)."""
        if self.coverage.overlaps(other.coverage):
            return True
        for a, b in ((self, other), (other, self)):
            boundary = a.sealed_through
            if boundary is None or a.first_index is None or b.first_index is None or b.newest_index is None:
                continue
            # a's sealed stretch [first_index, boundary) is no longer listed: any overlap of spans counts.
            if b.first_index < boundary and b.newest_index >= a.first_index:
                return True
        return False

    def merge(self, other: StreamCounters) -> None:
        """Add another part's counts (disjoint samples of the same stream, e.g. from another host).

        With sealed stretches the hole count may be off by one at the parts' boundary; every sample count
        stays exact.
        """
        if self.overlaps(other):
            raise ValueError("the parts share time indices of one stream; merged parts must hold disjoint samples")
        for name in _SUMMED:
            setattr(self, name, getattr(self, name) + getattr(other, name))
        firsts = [v for v in (self.first_index, other.first_index) if v is not None]
        newests = [v for v in (self.newest_index, other.newest_index) if v is not None]
        self.first_index = min(firsts) if firsts else None
        self.newest_index = max(newests) if newests else None
        self.coverage = self.coverage.union(other.coverage)
        self.sealed_ranges = sorted(self.sealed_ranges + other.sealed_ranges)[:MAX_MISSING_RANGES]

    def as_dict(self) -> dict[str, int | None]:
        """The counts, JSON-safe."""
        names = (*LOSS_COUNTERS, "expired", "distinct", "first_index", "newest_index")
        return {name: getattr(self, name) for name in names}

    def missing_ranges(self, limit: int = MAX_MISSING_RANGES) -> list[tuple[int, int]]:
        """The first ``limit`` runs of indices never received between the first and the newest, as
        inclusive (first, last) time indices."""
        starts, ends = self.coverage.starts, self.coverage.ends
        recent = [(int(a), int(b) - 1) for a, b in zip(ends[:-1].tolist(), starts[1:].tolist(), strict=True)]
        return (self.sealed_ranges + recent)[:limit]

    def to_dict(self) -> dict[str, Any]:
        names = (*_SUMMED, "first_index", "newest_index")
        data: dict[str, Any] = {name: getattr(self, name) for name in names}
        data["coverage"] = [self.coverage.starts.tolist(), self.coverage.ends.tolist()]
        data["sealed_ranges"] = [list(r) for r in self.sealed_ranges]
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> StreamCounters:
        starts, ends = data["coverage"]
        counts = {k: int(data.get(k, 0)) for k in _SUMMED}
        counters = cls(
            first_index=None if data["first_index"] is None else int(data["first_index"]),
            newest_index=None if data["newest_index"] is None else int(data["newest_index"]),
            coverage=IntervalSet(np.asarray(starts, np.int64), np.asarray(ends, np.int64)),
            sealed_ranges=[(int(a), int(b)) for a, b in data.get("sealed_ranges", [])],
        )
        for name, value in counts.items():
            setattr(counters, name, value)
        return counters
