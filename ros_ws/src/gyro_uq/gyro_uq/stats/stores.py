"""The UQ accumulator's storage: truth per key, keyed moment rows, per-instance fit moments, ensemble rows.

Used by :class:`~gyro_uq.stats.accumulator.UqAccumulator` only. Every combine goes through the one Chan rule
of :mod:`gyro_uq.stats.moments` (the fit moments through :class:`~gyro_uq.stats.fits.BivariateMoments`). Each
store serialises to plain lists (``to_dict``/``from_dict``) for the mergeable state of a summary.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from gyro_uq.stats.fits import BivariateMoments
from gyro_uq.stats.moments import chan_combine, grouped_moments

__all__ = ["ENSEMBLE_BLOCK", "ChannelStatistics", "EnsembleRows", "KeyedFits", "KeyedMoments", "TruthStore"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

ENSEMBLE_BLOCK: Final = 4096
"""Time indices per ensemble storage block."""


class TruthStore:
    """Truth of one key sorted by time index, with the index of the latest change at each sample.

    Parameters
    ----------
    width : int
        Components per sample: 1 (the rate about z of a single-axis gyro) or 3 (the x, y, z of a triad).
        A sample is a change when any component moved by more than the tolerance: a triad's input is one
        rotation rate vector, and with cross-axis coupling a step about x disturbs y and z too.
    """

    def __init__(self, width: int = 1) -> None:
        self.index = np.zeros(0, np.int64)
        self.value = np.zeros((0, width), np.float64)
        self.changed_at = np.zeros(0, np.int64)
        # State just before the oldest retained sample, so that pruning never forgets a change.
        self._base: tuple[FloatArray, int] | None = None

    def add(self, index: IntArray, value: FloatArray, tolerance: float) -> None:
        """Add samples: ``index`` (M,) time indices, ``value`` (M, width) components [rad/s]."""
        if index.size == 0:
            return
        value = value.reshape(index.size, self.value.shape[1])
        if self.index.size == 0 or (index[0] > self.index[-1] and bool(np.all(np.diff(index) > 0))):
            self.index = np.concatenate((self.index, index))
            self.value = np.concatenate((self.value, value))
        else:
            merged_index = np.concatenate((self.index, index))
            merged_value = np.concatenate((self.value, value))
            order = np.argsort(merged_index, kind="stable")
            merged_index, merged_value = merged_index[order], merged_value[order]
            keep = np.concatenate(([True], np.diff(merged_index) != 0))
            self.index, self.value = merged_index[keep], merged_value[keep]
        self._recompute(tolerance)

    def _recompute(self, tolerance: float) -> None:
        previous_value = self.value[0] if self._base is None else self._base[0]
        previous = np.concatenate((previous_value[None, :], self.value[:-1]))
        moved = np.abs(self.value - previous).max(axis=1) > tolerance
        marks = np.where(moved, self.index, np.iinfo(np.int64).min)
        # Nothing is known before the first truth sample ever seen: it starts a constant stretch.
        marks[0] = max(int(marks[0]), int(self.index[0]) if self._base is None else self._base[1])
        self.changed_at = np.maximum.accumulate(marks)

    def lookup(self, index: IntArray) -> tuple[BoolArray, FloatArray, IntArray]:
        """(found, truth (M, width), index of the latest truth change at or before it) for each time index."""
        width = self.value.shape[1]
        if self.index.size == 0:
            return np.zeros(index.size, bool), np.zeros((index.size, width)), np.zeros(index.size, np.int64)
        slot = np.minimum(np.searchsorted(self.index, index), self.index.size - 1)
        found = self.index[slot] == index
        return found, self.value[slot], self.changed_at[slot]

    @property
    def newest(self) -> int | None:
        return int(self.index[-1]) if self.index.size else None

    def prune_before(self, index: int) -> None:
        cut = int(np.searchsorted(self.index, index))
        if cut > 0:
            self._base = (self.value[cut - 1].copy(), int(self.changed_at[cut - 1]))
            self.index, self.value, self.changed_at = self.index[cut:], self.value[cut:], self.changed_at[cut:]


class KeyedMoments:
    """count/mean/M2 rows addressed by an integer key (instance, or (instance, block)), growable."""

    def __init__(self, columns: int) -> None:
        self.columns = columns
        self.row: dict[int, int] = {}
        self.keys: list[int] = []
        self.count = np.zeros(0, np.int64)
        self.mean = np.zeros((0, columns))
        self.m2 = np.zeros((0, columns))

    def rows_for(self, keys: IntArray) -> IntArray:
        new = [int(k) for k in keys.tolist() if int(k) not in self.row]
        if new:
            for k in new:
                self.row[k] = len(self.keys)
                self.keys.append(k)
            grow = len(new)
            self.count = np.concatenate((self.count, np.zeros(grow, np.int64)))
            self.mean = np.concatenate((self.mean, np.zeros((grow, self.columns))))
            self.m2 = np.concatenate((self.m2, np.zeros((grow, self.columns))))
        return np.fromiter((self.row[int(k)] for k in keys.tolist()), np.int64, keys.size)

    def combine(self, keys: IntArray, count: IntArray, mean: FloatArray, m2: FloatArray) -> None:
        rows = self.rows_for(keys)
        n, mu, s = chan_combine(self.count[rows], self.mean[rows], self.m2[rows], count, mean, m2, empty_mean=0.0)
        self.count[rows], self.mean[rows], self.m2[rows] = n, mu, s

    def add(self, keys: IntArray, values: FloatArray) -> None:
        if keys.size:
            self.combine(*grouped_moments(keys, values))

    def merge(self, other: KeyedMoments) -> None:
        if other.keys:
            self.combine(np.asarray(other.keys, np.int64), other.count, other.mean, other.m2)

    def get(self, keys: Iterable[int]) -> tuple[IntArray, FloatArray, FloatArray]:
        """Rows of the given keys (zeros for keys never seen)."""
        wanted = list(keys)
        count = np.zeros(len(wanted), np.int64)
        mean = np.full((len(wanted), self.columns), np.nan)
        m2 = np.zeros((len(wanted), self.columns))
        for i, k in enumerate(wanted):
            row = self.row.get(int(k))
            if row is not None and self.count[row] > 0:
                count[i], mean[i], m2[i] = self.count[row], self.mean[row], self.m2[row]
        return count, mean, m2

    def to_dict(self) -> dict[str, Any]:
        return {
            "keys": list(self.keys),
            "count": self.count.tolist(),
            "mean": self.mean.tolist(),
            "m2": self.m2.tolist(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], columns: int) -> KeyedMoments:
        result = cls(columns)
        keys = np.asarray(data["keys"], np.int64)
        if keys.size:
            result.combine(
                keys,
                np.asarray(data["count"], np.int64),
                np.asarray(data["mean"], np.float64).reshape(-1, columns),
                np.asarray(data["m2"], np.float64).reshape(-1, columns),
            )
        return result


class KeyedFits:
    """Bivariate moments (truth x, rate y) per instance, vectorised: rows of :class:`BivariateMoments`."""

    FIELDS: Final = ("count", "mean_x", "mean_y", "cxx", "cyy", "cxy", "max_abs_x")

    def __init__(self) -> None:
        self.row: dict[int, int] = {}
        self.keys: list[int] = []
        self.data = np.zeros((0, 7))  # columns as FIELDS; count kept as float (exact below 2**53)

    def _rows(self, keys: IntArray) -> IntArray:
        new = [int(k) for k in keys.tolist() if int(k) not in self.row]
        for k in new:
            self.row[k] = len(self.keys)
            self.keys.append(k)
        if new:
            self.data = np.concatenate((self.data, np.zeros((len(new), 7))))
        return np.fromiter((self.row[int(k)] for k in keys.tolist()), np.int64, keys.size)

    def add(self, instance: IntArray, x: FloatArray, y: FloatArray) -> None:
        if instance.size == 0:
            return
        self._combine(*BivariateMoments.grouped(instance, x, y))

    def _combine(self, keys: IntArray, part: BivariateMoments) -> None:
        rows = self._rows(keys)
        merged = _as_moments(self.data[rows]).merge(part)
        self.data[rows] = np.stack([getattr(merged, name) for name in self.FIELDS], axis=1)

    def merge(self, other: KeyedFits) -> None:
        if other.keys:
            self._combine(np.asarray(other.keys, np.int64), _as_moments(other.data))

    def moments(self, instances: Iterable[int]) -> BivariateMoments:
        """The moments of these instances, shape (len(instances),) (empty where none)."""
        wanted = list(instances)
        out = np.zeros((len(wanted), 7))
        for i, k in enumerate(wanted):
            row = self.row.get(int(k))
            if row is not None:
                out[i] = self.data[row]
        return _as_moments(out)

    def to_dict(self) -> dict[str, Any]:
        return {"keys": list(self.keys), "data": self.data.tolist()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> KeyedFits:
        result = cls()
        if data["keys"]:
            keys = np.asarray(data["keys"], np.int64)
            result._combine(keys, _as_moments(np.asarray(data["data"], np.float64).reshape(-1, 7)))
        return result


class EnsembleRows:
    """(rate, error) moments across instances per time index, in blocks of :data:`ENSEMBLE_BLOCK` indices.

    Rows at or below ``released_through`` have been released (published, then left the window): they are
    neither stored nor accepted again.
    """

    def __init__(self) -> None:
        self.blocks: dict[int, tuple[IntArray, FloatArray, FloatArray]] = {}
        self.released_through: int | None = None

    def retained(self, index: IntArray) -> BoolArray:
        """Which time indices still have a row (not released)."""
        if self.released_through is None:
            return np.ones(index.size, bool)
        return index > self.released_through

    def release_through(self, index: int) -> None:
        """Forget every row at or below ``index`` (whole blocks are freed; the rest is hidden)."""
        self.released_through = index if self.released_through is None else max(self.released_through, index)
        for key in [k for k in self.blocks if (k + 1) * ENSEMBLE_BLOCK - 1 <= self.released_through]:
            del self.blocks[key]

    @property
    def stored_rows(self) -> int:
        """Time rows held in memory (allocated blocks)."""
        return len(self.blocks) * ENSEMBLE_BLOCK

    def add(self, index: IntArray, values: FloatArray) -> None:
        if index.size:
            self.combine(*grouped_moments(index, values))

    def combine(self, index: IntArray, count: IntArray, mean: FloatArray, m2: FloatArray) -> None:
        block_of = index // ENSEMBLE_BLOCK
        for key in np.unique(block_of).tolist():
            rows = block_of == key
            stored = self.blocks.get(key)
            if stored is None:
                size = ENSEMBLE_BLOCK
                stored = (np.zeros(size, np.int64), np.zeros((size, 2)), np.zeros((size, 2)))
                self.blocks[key] = stored
            offset = index[rows] - key * ENSEMBLE_BLOCK
            n, mu, s = chan_combine(
                stored[0][offset],
                stored[1][offset],
                stored[2][offset],
                count[rows],
                mean[rows],
                m2[rows],
                empty_mean=0.0,
            )
            stored[0][offset], stored[1][offset], stored[2][offset] = n, mu, s

    def merge(self, other: EnsembleRows) -> None:
        """Add another part's rows; a row released by either part is incomplete in the merge: released."""
        if other.released_through is not None:
            self.release_through(other.released_through)
        index, count, mean, m2 = other.table()
        keep = self.retained(index)
        if keep.any():
            self.combine(index[keep], count[keep], mean[keep], m2[keep])

    def table(self) -> tuple[IntArray, IntArray, FloatArray, FloatArray]:
        """(time index, count, mean, M2) of every index with samples, sorted."""
        if not self.blocks:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2))
        keys = sorted(self.blocks)
        count = np.concatenate([self.blocks[k][0] for k in keys])
        mean = np.concatenate([self.blocks[k][1] for k in keys])
        m2 = np.concatenate([self.blocks[k][2] for k in keys])
        index = (np.asarray(keys, np.int64)[:, None] * ENSEMBLE_BLOCK + np.arange(ENSEMBLE_BLOCK)).ravel()
        filled = (count > 0) & self.retained(index)
        return index[filled], count[filled], mean[filled], m2[filled]

    def to_dict(self) -> dict[str, Any]:
        index, count, mean, m2 = self.table()
        return {
            "index": index.tolist(),
            "count": count.tolist(),
            "mean": mean.tolist(),
            "m2": m2.tolist(),
            "released_through": self.released_through,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EnsembleRows:
        result = cls()
        released = data.get("released_through")
        result.released_through = None if released is None else int(released)
        index = np.asarray(data["index"], np.int64)
        if index.size:
            result.combine(
                index,
                np.asarray(data["count"], np.int64),
                np.asarray(data["mean"], np.float64).reshape(-1, 2),
                np.asarray(data["m2"], np.float64).reshape(-1, 2),
            )
        return result


class ChannelStatistics:
    """All statistics of one rate channel."""

    def __init__(self) -> None:
        self.ensemble = EnsembleRows()
        self.temporal = KeyedMoments(2)  # key: instance; values (rate, error) over the steady samples
        self.blocks = KeyedMoments(1)  # key: instance·2³² + block; error over the steady samples
        self.fits = KeyedFits()
        self.matched: dict[int, int] = {}
        self.unmatched: dict[int, int] = {}
        # Matched samples whose ensemble row had been released before they arrived (per instance).
        self.expired: dict[int, int] = {}

    def merge(self, other: ChannelStatistics) -> None:
        self.ensemble.merge(other.ensemble)
        self.temporal.merge(other.temporal)
        self.blocks.merge(other.blocks)
        self.fits.merge(other.fits)
        for mine, theirs in (
            (self.matched, other.matched),
            (self.unmatched, other.unmatched),
            (self.expired, other.expired),
        ):
            for k, v in theirs.items():
                mine[k] = mine.get(k, 0) + v

    def to_dict(self) -> dict[str, Any]:
        return {
            "ensemble": self.ensemble.to_dict(),
            "temporal": self.temporal.to_dict(),
            "blocks": self.blocks.to_dict(),
            "fits": self.fits.to_dict(),
            "matched": [[k, v] for k, v in sorted(self.matched.items())],
            "unmatched": [[k, v] for k, v in sorted(self.unmatched.items())],
            "expired": [[k, v] for k, v in sorted(self.expired.items())],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ChannelStatistics:
        result = cls()
        result.ensemble = EnsembleRows.from_dict(data["ensemble"])
        result.temporal = KeyedMoments.from_dict(data["temporal"], 2)
        result.blocks = KeyedMoments.from_dict(data["blocks"], 1)
        result.fits = KeyedFits.from_dict(data["fits"])
        result.matched = {int(k): int(v) for k, v in data["matched"]}
        result.unmatched = {int(k): int(v) for k, v in data["unmatched"]}
        result.expired = {int(k): int(v) for k, v in data.get("expired", [])}
        return result


def _as_moments(columns: FloatArray) -> BivariateMoments:
    """Rows of the (count, mean_x, mean_y, cxx, cyy, cxy, max_abs_x) table as moments of shape (G,)."""
    return BivariateMoments(columns[:, 0].astype(np.int64), *(columns[:, c] for c in range(1, 7)))
