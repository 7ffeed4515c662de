"""Online Monte Carlo statistics over many gyro instances, with loss accounting: the UQ node's engine.

Free of ROS: the node (:mod:`gyro_uq.online.node`) feeds it arrays of (instance, stamp, value) per stream; the
offline analysis and the tests feed it the same arrays read from a bag or computed by the physics core.
Every update is vectorised across instances (grouped moments with ``bincount``), so the cost per sample
is a few hundred nanoseconds whatever the number of instances.

Streams and channels
--------------------
Each instance has up to three input streams: ``truth`` (the true input rate Ω), ``data`` (the demodulated,
calibrated rate of ``imu/data``) and ``raw`` (the uncalibrated rate of ``imu/data_raw``). A *channel* is a
rate stream joined with the truth at equal time index: the rate error e = ω̂ − Ω exists only where both
arrived. Truth may be per instance or shared by all (key :data:`SHARED`); an instance without truth of its
own uses the shared one.

Axes
----
``settings.axes`` (:mod:`gyro_uq.stats.axes`) is ``"z"`` for single-axis gyros: one value per sample, the
channels ``data`` and ``raw``. With ``"xyz"`` (triads) every sample of every stream is the vector
(x, y, z), values of shape (M, 3), and each rate stream gives three channels ``<stream>/x``, ``/y``,
``/z``: the error of axis a is ω̂_a − Ω_a, and every statistic below is computed per channel, i.e. per
axis. A sample (one message) is accepted or dropped whole (a non-finite component drops it), so the loss
counters stay per stream and message; the per-channel ``matched``/``unmatched`` are then equal across the
axes of a stream. The truth is settled when no component changed (:class:`~gyro_uq.stats.stores.TruthStore`).

Time
----
Stamps [ns] are quantised to integer time indices k = round(stamp/P) with the sample period P
(:func:`~gyro_uq.stats.intervals.time_index_from_stamp`), so instances meet at equal k whatever the arrival
order. Times are reported relative to a *time origin* t0, the emulator's sample-clock anchor (the stamp of
its sample 0). :meth:`UqAccumulator.set_origin` gives it explicitly; otherwise the first stamp seen minus
one period is taken, which is right when the run's first sample was received.

The steady criterion (explicit and configurable)
------------------------------------------------
A sample at time t = (k − k0)·P is *steady* when

* ``steady_start <= t < steady_end`` — the thesis' statistics after the transient (``steady_end`` None:
  to the end of the run), and
* if ``settle_time`` > 0: the truth did not change during the ``settle_time`` before it — the same
  criterion after every change of the input (each level of a staircase). A truth sample is a change when
  it differs from the previous truth sample by more than ``truth_tolerance``.

Statistics (all mergeable, Welford/Chan)
----------------------------------------
Per channel:

* ensemble: across instances at each time index, of (ω̂, e), every matched sample (transient included);
* temporal: per instance, of (ω̂, e) over its steady samples;
* temporal convergence: per instance, moments of e over consecutive blocks of ``convergence_step`` time
  indices from the window start; the prefix of b blocks is the estimate from the first b·step time points
  (thesis §2.5.3: 100, 200, ... up to 6000);
* bias and scale factor: per instance, least squares ω̂ = b + s·Ω over the settled samples from
  ``steady_start`` to the end of the run (``steady_end`` bounds only the temporal statistics, so a run can
  hold the input constant over the thesis window and change it afterwards to excite the fit), from
  bivariate moments (the estimates of :func:`~gyro_uq.stats.fits.fit_bias_scale_factor`).

Convergence over sample paths (the first n instances) is computed from the per-instance temporal results
(:func:`~gyro_uq.stats.convergence.ensemble_convergence`). Accumulators over disjoint (instance, time) samples,
from several UQ nodes or hosts, combine exactly with :meth:`UqAccumulator.merge` (also after
:meth:`UqAccumulator.to_dict`/:meth:`UqAccumulator.from_dict`); a sample counted by both parts is refused.

Loss is never silent
--------------------
Per stream and instance (:class:`StreamCounters`): ``received``; ``duplicates`` (a time index seen before,
dropped); ``out_of_order`` (older than the newest seen); ``gaps`` (forward jumps over indices not received,
as events); ``missing`` (indices between the first and the newest received that never arrived: the loss);
``late`` (arrived at or below the *publish horizon*: after the ensemble row of its time had been
published; it still counts in the final statistics); ``invalid`` (arrived without a usable rate: marked
"no estimate" by REP-145, as the emulator marks a settling instance, or with a non-finite component; not
used, and not lost). Relative to the other instances of the stream:
``missing_start`` (its first sample is later than the earliest first sample of any instance: it joined
late, or its first samples were lost) and ``missing_end`` (its newest is older than the newest of any
instance). Per channel and instance: ``matched`` and ``unmatched`` (no truth arrived within
``truth_retention``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from typing import Any, Final, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gyro_uq.stats._checks import check_at_least, check_confidence
from gyro_uq.stats.axes import channel_names, channel_stream, check_axes
from gyro_uq.stats.convergence import convergence_point, ensemble_convergence
from gyro_uq.stats.counters import LOSS_COUNTERS, StreamCounters
from gyro_uq.stats.intervals import time_index_from_stamp
from gyro_uq.stats.moments import RunningMoments, chan_combine
from gyro_uq.stats.stores import ChannelStatistics, TruthStore

__all__ = [
    "CHANNELS",
    "SHARED",
    "STREAMS",
    "UqAccumulator",
    "UqSettings",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

SHARED: Final = -1
"""Instance key of a truth stream shared by every instance."""
CHANNELS: Final = ("data", "raw")
"""Rate streams: ``data`` = imu/data (demodulated, calibrated), ``raw`` = imu/data_raw."""
STREAMS: Final = ("truth", *CHANNELS)

_FORMAT: Final = 1
PATH_CONVERGENCE_COLUMNS: Final = (
    "mean",
    "mean_ci_low",
    "mean_ci_high",
    "std",
    "std_ci_low",
    "std_ci_high",
    "std_mean",
    "std_mean_ci_low",
    "std_mean_ci_high",
)
"""Columns of :meth:`UqAccumulator.path_convergence_table` after ``n_paths`` (the node publishes them as is)."""
_RATE, _ERROR = 0, 1  # components of the (rate, error) pairs


# ---------------------------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class UqSettings:
    """What the accumulator computes and how it treats time.

    Attributes
    ----------
    sample_period_ns : int
        Output sample period P [ns], e.g. 5_000_000 at 200 Hz.
    steady_start : float
        Start of the steady window after the time origin [s]; the transient before it is left out.
    steady_end : float or None
        End of the steady window [s] (exclusive); None for no end.
    settle_time : float
        If > 0, a sample is steady only if the truth was constant during the preceding settle_time [s].
        An accumulator that starts mid-run (a part of a time split) needs the truth from settle_time
        before its first rate sample to judge its first samples as the whole-run accumulator does.
    truth_tolerance : float
        A truth sample differing from the previous one by more than this is a change [rad/s].
    convergence_step : int
        Time indices per step of the temporal convergence table (thesis: 100).
    confidence : float
        Level of every confidence interval, in (0, 1).
    late_after : float
        An ensemble row is final (publishable) once a sample this much later [s] has been seen; samples
        that arrive at or below the published horizon count as late. 3 s rides out the stalls of a
        subscriber process on a loaded machine (and Fast DDS's 3 s heartbeat, after which a reliable
        writer repairs a dropped sample).
    truth_retention : float
        How long truth is kept for rate samples that arrive after it, and how long a rate sample waits
        for its truth before it counts as unmatched [s].
    min_excitation : float
        Smallest truth standard deviation over the steady samples for fitting a scale factor [rad/s].
    convergence_tolerance : float
        Absolute tolerance of the convergence points of means [rad/s].
    convergence_rtol : float
        Relative tolerance of the convergence points of standard deviations.
    ensemble_window : float or None
        How long the per-time ensemble rows are kept after they were published [s] (None: all of them, as
        the offline analysis does). Only rows at or below the published horizon
        (:meth:`UqAccumulator.mark_published`) and more than this behind it are released, so every released
        row has been published first; a sample that arrives for a released row still counts in the
        run-level statistics and is counted as ``ensemble_expired``. Memory then stays bounded whatever
        the run length: (``ensemble_window`` + ``late_after``) of rows per channel.
    convergence_max_points : int or None
        Length of the temporal convergence table [time points] (None: the whole steady window). The
        table's blocks of ``convergence_step`` points are stored per instance, so an unbounded window
        grows with run time; the temporal statistics themselves always cover the whole window.
    axes : {"z", "xyz"}
        Single-axis gyros (one rate about z per sample) or triads (x, y, z per sample; statistics per
        axis), see the module docstring. Parts of different axes never merge.
    """

    sample_period_ns: int
    steady_start: float = 0.1
    steady_end: float | None = None
    settle_time: float = 0.0
    truth_tolerance: float = 1e-9
    convergence_step: int = 100
    confidence: float = 0.95
    late_after: float = 3.0
    truth_retention: float = 10.0
    min_excitation: float = 1e-6
    convergence_tolerance: float = 1e-3
    convergence_rtol: float = 0.05
    ensemble_window: float | None = None
    convergence_max_points: int | None = None
    axes: str = "z"

    def __post_init__(self) -> None:
        check_axes(self.axes)
        if isinstance(self.sample_period_ns, bool) or int(self.sample_period_ns) <= 0:
            raise ValueError(f"sample_period_ns={self.sample_period_ns!r} must be a positive number of ns")
        object.__setattr__(self, "sample_period_ns", int(self.sample_period_ns))
        check_at_least("steady_start", self.steady_start, 0.0)
        if self.steady_end is not None and not float(self.steady_end) > float(self.steady_start):
            raise ValueError(
                f"steady_end={self.steady_end!r} s must be greater than steady_start={self.steady_start!r} s"
            )
        for name in (
            "settle_time",
            "truth_tolerance",
            "late_after",
            "min_excitation",
            "convergence_tolerance",
            "convergence_rtol",
        ):
            check_at_least(name, getattr(self, name), 0.0)
        check_at_least("truth_retention", self.truth_retention, 0.0, strict=True)
        if int(self.convergence_step) < 1:
            raise ValueError(f"convergence_step={self.convergence_step!r} must be >= 1")
        check_confidence(self.confidence)
        if self.ensemble_window is not None:
            check_at_least("ensemble_window", self.ensemble_window, 0.0)
        if self.convergence_max_points is not None and int(self.convergence_max_points) < int(self.convergence_step):
            raise ValueError(
                f"convergence_max_points={self.convergence_max_points!r} must be None or >= "
                f"convergence_step={self.convergence_step!r}"
            )

    @property
    def sample_period(self) -> float:
        """P [s]."""
        return self.sample_period_ns * 1e-9

    def samples(self, seconds: float) -> int:
        """A duration [s] in whole sample periods (rounded to the nearest)."""
        return round(seconds / self.sample_period)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


_BLOCK_KEY: Final = 1 << 32


# ---------------------------------------------------------------------------------------------- accumulator


class UqAccumulator:
    """Online statistics of N gyro instances' rate outputs against truth, with loss counting.

    Parameters
    ----------
    settings : UqSettings
    origin_ns : int, optional
        Time origin t0 [ns] (stamp of the emulator's sample 0); default: learnt from the first stamp.

    Examples
    --------
    >>> acc = UqAccumulator(UqSettings(sample_period_ns=5_000_000))  # doctest: +SKIP
    >>> acc.add("truth", SHARED, stamps, truth)                      # doctest: +SKIP
    >>> acc.add("data", instances, stamps, rates)                    # doctest: +SKIP
    >>> acc.process(final=True); acc.instance_table("data")          # doctest: +SKIP
    """

    def __init__(self, settings: UqSettings, origin_ns: int | None = None) -> None:
        self.settings = settings
        self._period_ns = settings.sample_period_ns
        self.origin_ns: int | None = None
        self._origin_index = 0
        self._width = len(settings.axes)  # components per sample: 1 (z) or 3 (x, y, z)
        self._channels: dict[str, ChannelStatistics] = {
            c: ChannelStatistics() for c in channel_names(settings.axes, CHANNELS)
        }
        self._truth: dict[int, TruthStore] = {}
        self._pending: dict[str, list[tuple[IntArray, IntArray, FloatArray]]] = {c: [] for c in CHANNELS}
        self.counters: dict[tuple[str, int], StreamCounters] = {}
        self.published_through: int | None = None
        self.newest_index: int | None = None
        self.metadata: dict[str, dict[str, str]] = {}
        self.origin_explicit = False
        limit = settings.convergence_max_points
        self._convergence_blocks = None if limit is None else int(limit) // int(settings.convergence_step)
        if origin_ns is not None:
            self.set_origin(origin_ns)
            self.origin_explicit = True

    # -- time

    def set_origin(self, origin_ns: int) -> None:
        """Fix the time origin t0 [ns]. Once set it cannot move (a run has one origin)."""
        origin = int(origin_ns)
        index = int(time_index_from_stamp(np.array([origin], np.int64), self._period_ns)[0])
        if self.origin_ns is not None:
            if index != self._origin_index:
                raise ValueError(f"time origin {origin} ns differs from the one in use, {self.origin_ns} ns")
            return
        self.origin_ns = origin
        self._origin_index = index

    @property
    def origin_index(self) -> int:
        """Time index of the origin."""
        return self._origin_index

    @property
    def window(self) -> tuple[int, int | None]:
        """Steady window [start, end) in time indices."""
        s = self.settings
        end = None if s.steady_end is None else self._origin_index + s.samples(s.steady_end)
        return self._origin_index + s.samples(s.steady_start), end

    def time_of(self, index: ArrayLike) -> FloatArray:
        """Time after the origin of time indices [s]."""
        return np.asarray((np.asarray(index, np.int64) - self._origin_index) * self.settings.sample_period, np.float64)

    # -- input

    def add(
        self,
        stream: str,
        instance: int | ArrayLike,
        stamps_ns: ArrayLike,
        values: ArrayLike,
        valid: ArrayLike | None = None,
    ) -> int:
        """Add samples of one stream, in arrival order (any mix of instances).

        Parameters
        ----------
        stream : {"truth", "data", "raw"}
        instance : int or array_like of int, shape (M,)
            Instance of each sample (``SHARED`` for a truth shared by all instances).
        stamps_ns : array_like of int, shape (M,)
            header.stamp [ns].
        values : array_like of float, shape (M,), or (M, 3) with ``axes`` "xyz"
            Rate [rad/s]; for a triad one row (x, y, z) per sample. A sample with a non-finite component
            is dropped whole and counted as ``invalid``.
        valid : array_like of bool, shape (M,), optional
            False for a sample that carries no estimate (REP-145: ``angular_velocity_covariance[0]`` = −1,
            the emulator's mark on a settling instance): counted as ``invalid`` and dropped. Default: all
            valid.

        Returns
        -------
        int
            Samples accepted (M minus duplicates and invalid samples).
        """
        if stream not in STREAMS:
            raise ValueError(f"stream={stream!r} is not known; use one of {STREAMS}")
        stamps = np.asarray(stamps_ns).reshape(-1)
        if stamps.size and not np.issubdtype(stamps.dtype, np.integer):
            raise ValueError(f"stamps_ns has dtype {stamps.dtype}; integer nanoseconds are required")
        stamps = stamps.astype(np.int64, copy=False)
        vals = self._sample_rows(values, stamps.size)
        keys = np.broadcast_to(np.asarray(instance, np.int64), stamps.shape)
        if stamps.size == 0:
            return 0
        if stream != "truth" and np.any(keys < 0):
            raise ValueError("instance indices of a rate stream must be >= 0")
        if self.origin_ns is None:
            self.set_origin(int(stamps.min()) - self._period_ns)
        index = time_index_from_stamp(stamps, self._period_ns)
        usable = np.asarray(np.isfinite(vals).all(axis=1), bool)  # a sample is kept or dropped whole
        if valid is not None:
            marks = np.asarray(valid, bool).reshape(-1)
            if marks.shape != usable.shape:
                raise ValueError(f"valid has {marks.size} entries for {usable.size} samples")
            usable &= marks
        keep = np.empty_like(usable)
        order = np.argsort(keys, kind="stable")
        sorted_keys = keys[order]
        bounds = np.flatnonzero(np.diff(sorted_keys)) + 1
        for rows in np.split(order, bounds):
            key = int(keys[rows[0]])
            counters = self.counters.get((stream, key))
            if counters is None:
                counters = self.counters[(stream, key)] = StreamCounters()
            # An invalid sample arrived (its index is not missing) but is not used.
            arrived = counters.observe(index[rows], self.published_through)
            counters.invalid += int(np.count_nonzero(arrived & ~usable[rows]))
            keep[rows] = arrived & usable[rows]
        keys, index, vals = keys[keep], index[keep], vals[keep]
        if index.size:
            top = int(index.max())
            self.newest_index = top if self.newest_index is None else max(self.newest_index, top)
        if stream == "truth":
            order = np.argsort(keys, kind="stable")
            for rows in np.split(order, np.flatnonzero(np.diff(keys[order])) + 1):
                if rows.size:
                    store = self._truth.setdefault(int(keys[rows[0]]), TruthStore(self._width))
                    store.add(index[rows], vals[rows], self.settings.truth_tolerance)
        elif index.size:
            self._pending[stream].append((keys.copy(), index, vals))
        return int(index.size)

    def _sample_rows(self, values: ArrayLike, count: int) -> FloatArray:
        """``values`` as (M, width) rows: one component per sample (axes z), three for a triad."""
        vals = np.asarray(values, np.float64)
        if self._width == 1:
            vals = vals.reshape(-1)
            if vals.size != count:
                raise ValueError(f"stamps_ns has {count} entries and values {vals.size}; they must be equal")
            return vals[:, None]
        if vals.shape != (count, self._width):
            raise ValueError(
                f"values has shape {vals.shape} for {count} stamps; with axes={self.settings.axes!r} one row "
                f"(x, y, z) per sample is required: shape ({count}, {self._width})"
            )
        return vals

    def add_metadata(self, name: str, values: Mapping[str, Any]) -> None:
        """Keep key/value metadata (e.g. an instance's true parameters) for the summary."""
        self.metadata.setdefault(name, {}).update({str(k): str(v) for k, v in values.items()})

    # -- processing

    def process(self, final: bool = False) -> int:
        """Join pending rate samples with truth and accumulate them; return the number accumulated.

        A rate sample whose truth has not arrived waits until the newest sample seen is
        ``truth_retention`` later; with ``final`` every sample still waiting is counted unmatched.
        """
        if self.origin_ns is None:
            return 0
        retention = self.settings.samples(self.settings.truth_retention)
        total = 0
        for stream, pending in self._pending.items():
            if not pending:
                continue
            keys = np.concatenate([p[0] for p in pending])
            index = np.concatenate([p[1] for p in pending])
            rate = np.concatenate([p[2] for p in pending])
            pending.clear()
            found, truth, changed = self._lookup_truth(keys, index)
            if not found.all():
                expired = np.full(index.size, final) | (index < (self.newest_index or 0) - retention)
                waiting = ~found & ~expired
                if waiting.any():
                    pending.append((keys[waiting], index[waiting], rate[waiting]))
                lost = ~found & expired
                if lost.any():
                    lost_keys, lost_counts = np.unique(keys[lost], return_counts=True)
                    for name in self._stream_channels(stream):
                        unmatched = self._channels[name].unmatched
                        for k, c in zip(lost_keys.tolist(), lost_counts.tolist(), strict=True):
                            unmatched[k] = unmatched.get(k, 0) + c
                keys, index, rate, truth, changed = keys[found], index[found], rate[found], truth[found], changed[found]
            total += self._accumulate(stream, keys, index, rate, truth, changed)
        if self.newest_index is not None:
            for store in self._truth.values():
                store.prune_before(self.newest_index - 2 * retention)
        return total

    def _lookup_truth(self, keys: IntArray, index: IntArray) -> tuple[BoolArray, FloatArray, IntArray]:
        found = np.zeros(index.size, bool)
        truth = np.zeros((index.size, self._width))
        changed = np.zeros(index.size, np.int64)
        own = [k for k in self._truth if k != SHARED]
        if own:
            has_own = np.isin(keys, own)
            for k in np.unique(keys[has_own]).tolist():
                rows = np.flatnonzero(keys == k)
                found[rows], truth[rows], changed[rows] = self._truth[k].lookup(index[rows])
            rest = np.flatnonzero(~has_own)
        else:
            rest = np.arange(index.size)
        shared = self._truth.get(SHARED)
        if shared is not None and rest.size:
            found[rest], truth[rest], changed[rest] = shared.lookup(index[rest])
        return found, truth, changed

    def _stream_channels(self, stream: str) -> tuple[str, ...]:
        """The channels of one rate stream: itself (axes z), or one per axis in the order x, y, z."""
        return channel_names(self.settings.axes, (stream,))

    def _accumulate(
        self, stream: str, keys: IntArray, index: IntArray, rate: FloatArray, truth: FloatArray, changed: IntArray
    ) -> int:
        """Matched samples of one rate stream, ``rate`` and ``truth`` (M, width): into each axis' channel."""
        if index.size == 0:
            return 0
        steady = self.steady_mask(index, changed)
        # The fit uses every settled sample after the transient: steady_end bounds only the temporal
        # statistics, so that a run can keep the thesis' constant-input window and still excite the fit.
        fit = self.steady_mask(index, changed, use_end=False)
        for column, name in enumerate(self._stream_channels(stream)):
            self._accumulate_channel(self._channels[name], keys, index, rate[:, column], truth[:, column], steady, fit)
        return int(index.size)

    def _accumulate_channel(
        self,
        channel: ChannelStatistics,
        keys: IntArray,
        index: IntArray,
        rate: FloatArray,
        truth: FloatArray,
        steady: BoolArray,
        fit: BoolArray,
    ) -> None:
        error = rate - truth
        pair = np.stack((rate, error), axis=1)
        retained = channel.ensemble.retained(index)
        channel.ensemble.add(index[retained], pair[retained])
        if not retained.all():
            for k, c in zip(*(v.tolist() for v in np.unique(keys[~retained], return_counts=True)), strict=True):
                channel.expired[k] = channel.expired.get(k, 0) + c
        matched_keys, matched_counts = np.unique(keys, return_counts=True)
        for k, c in zip(matched_keys.tolist(), matched_counts.tolist(), strict=True):
            channel.matched[k] = channel.matched.get(k, 0) + c
        if steady.any():
            k_s, i_s = keys[steady], index[steady]
            channel.temporal.add(k_s, pair[steady])
            block = (i_s - self.window[0]) // self.settings.convergence_step
            # The convergence table ends at convergence_max_points: its blocks do not grow with run time.
            inside = block < self._convergence_blocks if self._convergence_blocks is not None else slice(None)
            channel.blocks.add((k_s * _BLOCK_KEY + block)[inside], error[steady][inside][:, None])
        if fit.any():
            channel.fits.add(keys[fit], truth[fit], rate[fit])

    def steady_mask(self, index: IntArray, truth_changed_at: IntArray | None = None, use_end: bool = True) -> BoolArray:
        """Which time indices are steady (inside the window, and settled truth if ``settle_time`` > 0).

        With ``use_end`` False the window has no end: the samples of the bias/scale-factor fit.
        """
        start, end = self.window
        mask = index >= start
        if end is not None and use_end:
            mask &= index < end
        settle = self.settings.samples(self.settings.settle_time)
        if settle > 0 and truth_changed_at is not None:
            mask &= index - truth_changed_at >= settle
        return mask

    # -- publication horizon

    def publishable_through(self) -> int | None:
        """Newest time index whose ensemble row is final (``late_after`` behind the newest sample seen)."""
        if self.newest_index is None:
            return None
        return self.newest_index - self.settings.samples(self.settings.late_after)

    def mark_published(self, through: int) -> None:
        """Record that ensemble rows up to ``through`` were published; later arrivals there are late.

        With ``ensemble_window`` set, the rows more than the window behind ``through`` are then released.
        """
        self.published_through = through if self.published_through is None else max(self.published_through, through)
        window = self.settings.ensemble_window
        if window is not None:
            horizon = self.published_through - self.settings.samples(window)
            for channel in self._channels.values():
                channel.ensemble.release_through(horizon)
            for counters in self.counters.values():
                counters.seal_before(horizon + 1)  # coverage of released rows: counts only, past the bound

    def retained_size(self) -> dict[str, int]:
        """What the accumulator holds in memory, in rows: bounded for any run length with
        ``ensemble_window`` and ``convergence_max_points`` set (and a bounded number of loss events)."""
        channels = self._channels.values()
        return {
            "ensemble_rows": sum(c.ensemble.stored_rows for c in channels),
            "convergence_rows": sum(len(c.blocks.keys) for c in channels),
            "temporal_rows": sum(len(c.temporal.keys) for c in channels),
            "truth_samples": sum(int(t.index.size) for t in self._truth.values()),
            "pending_samples": self.pending_count(),
            "coverage_intervals": sum(int(c.coverage.starts.size) for c in self.counters.values()),
        }

    # -- results

    @property
    def instances(self) -> list[int]:
        """Instances with any rate sample."""
        return sorted({i for (s, i) in self.counters if s != "truth"})

    @property
    def channels(self) -> tuple[str, ...]:
        """Every statistics channel: ``data``, ``raw`` (axes z) or ``data/x`` … ``raw/z`` (axes xyz)."""
        return tuple(self._channels)

    def channels_with_data(self) -> list[str]:
        """Channels with matched samples."""
        return [c for c in self._channels if self._channels[c].matched]

    def _channel(self, channel: str) -> ChannelStatistics:
        if channel not in self._channels:
            raise ValueError(f"channel={channel!r} is not known; use one of {tuple(self._channels)}")
        return self._channels[channel]

    def ensemble_table(
        self, channel: str = "data", after: int | None = None, through: int | None = None
    ) -> dict[str, NDArray[Any]]:
        """Ensemble statistics across instances at each time index in (after, through].

        Returns
        -------
        dict of ndarray, shape (K,) each
            ``time_index``, ``time`` [s after the origin], ``count`` (instances), ``rate_mean``,
            ``rate_std``, ``error_mean``, ``error_std`` [rad/s], ``error_mean_ci_low``/``_high`` (Student t),
            ``error_std_ci_low``/``_high`` (chi-square), at ``settings.confidence``.
        """
        index, count, mean, m2 = self._channel(channel).ensemble.table()
        keep = np.ones(index.size, bool)
        if after is not None:
            keep &= index > after
        if through is not None:
            keep &= index <= through
        counts = np.repeat(count[keep][:, None], 2, axis=1)
        moments = RunningMoments(counts, mean[keep], m2[keep])
        level = self.settings.confidence
        mean_low, mean_high = moments.mean_confidence_interval(level)
        std_low, std_high = moments.std_confidence_interval(level)
        return {
            "time_index": index[keep],
            "time": self.time_of(index[keep]),
            "count": count[keep],
            "rate_mean": moments.mean[:, _RATE],
            "rate_std": moments.std[:, _RATE],
            "error_mean": moments.mean[:, _ERROR],
            "error_std": moments.std[:, _ERROR],
            "error_mean_ci_low": mean_low[:, _ERROR],
            "error_mean_ci_high": mean_high[:, _ERROR],
            "error_std_ci_low": std_low[:, _ERROR],
            "error_std_ci_high": std_high[:, _ERROR],
        }

    def instance_table(self, channel: str = "data") -> dict[str, NDArray[Any]]:
        """Per instance: loss counters, steady-window temporal statistics and the bias/scale-factor fit.

        Returns
        -------
        dict of ndarray, shape (N,) each, sorted by instance
            ``instance``; the channel stream's ``received``, ``duplicates``, ``out_of_order``, ``late``,
            ``gaps``, ``missing``, ``silent``, ``invalid``, ``missing_start``, ``missing_end``, and
            ``truth_missing``; ``matched``,
            ``unmatched``; ``steady_count``,
            ``error_mean``, ``error_std``, ``error_mean_ci_low``/``_high`` (Student t; correlated samples make
            it optimistic), ``rate_mean``, ``rate_std`` [rad/s]; ``bias`` [rad/s], ``bias_stderr``,
            ``scale_factor`` [1], ``scale_factor_stderr``, ``residual_std``, ``excited``.
        """
        data = self._channel(channel)
        stream = channel_stream(channel)  # the loss counters are per message stream, shared by its axes
        instances = self.instances
        table: dict[str, NDArray[Any]] = {"instance": np.asarray(instances, np.int64)}
        for name in LOSS_COUNTERS:
            table[name] = np.array(
                [getattr(self.counters.get((stream, i), StreamCounters()), name) for i in instances], np.int64
            )
        edges = self.edge_missing(stream)
        table["missing_start"] = np.array([edges.get(i, (0, 0))[0] for i in instances], np.int64)
        table["missing_end"] = np.array([edges.get(i, (0, 0))[1] for i in instances], np.int64)
        table["truth_missing"] = np.array([self._truth_counters(i).missing for i in instances], np.int64)
        table["matched"] = np.array([data.matched.get(i, 0) for i in instances], np.int64)
        table["unmatched"] = np.array([data.unmatched.get(i, 0) for i in instances], np.int64)
        table["ensemble_expired"] = np.array([data.expired.get(i, 0) for i in instances], np.int64)
        count, mean, m2 = data.temporal.get(instances)
        moments = RunningMoments(np.repeat(count[:, None], 2, axis=1), mean, m2)
        low, high = moments.mean_confidence_interval(self.settings.confidence)
        table["steady_count"] = count
        table["error_mean"] = moments.mean[:, _ERROR]
        table["error_std"] = moments.std[:, _ERROR]
        table["error_mean_ci_low"] = low[:, _ERROR]
        table["error_mean_ci_high"] = high[:, _ERROR]
        table["rate_mean"] = moments.mean[:, _RATE]
        table["rate_std"] = moments.std[:, _RATE]
        table.update(data.fits.moments(instances).fit(self.settings.min_excitation).as_dict())
        return table

    def _truth_counters(self, instance: int) -> StreamCounters:
        return self.counters.get(("truth", instance)) or self.counters.get(("truth", SHARED)) or StreamCounters()

    def temporal_convergence_table(self, channel: str = "data") -> dict[str, NDArray[Any]]:
        """Temporal mean and std of the error from the first n steady time points, n = step, 2·step, ...

        Returns
        -------
        dict
            ``n_points`` (K,) time indices spanned from the window start; ``instance`` (N,); (K, N) arrays
            ``count``, ``error_mean``, ``error_std``, ``error_mean_half_width`` (Student t; consecutive
            samples are correlated, so read it as a lower bound); and (K,) summaries across instances,
            ``mean_of_means``, ``mean_of_means_half_width``, ``mean_of_stds``, ``mean_of_stds_half_width``
            (Student t over instances).
        """
        blocks = self._channel(channel).blocks
        keys = np.asarray(blocks.keys, np.int64)
        filled = blocks.count > 0
        instances = sorted(set((keys[filled] // _BLOCK_KEY).tolist()))
        k = int((keys[filled] % _BLOCK_KEY).max()) + 1 if filled.any() else 0
        step = self.settings.convergence_step
        counts = np.zeros((k, len(instances)), np.int64)
        means = np.full((k, len(instances)), np.nan)
        m2 = np.zeros((k, len(instances)))
        if k and instances:
            c, mu, sq = blocks.get(i * _BLOCK_KEY + b for b in range(k) for i in instances)
            c, mu, sq = c.reshape(k, -1), mu[:, 0].reshape(k, -1), sq[:, 0].reshape(k, -1)
            # Prefix estimates by Chan merges block after block, vectorised over instances.
            n = len(instances)
            run_n, run_mean, run_m2 = np.zeros(n, np.int64), np.zeros(n), np.zeros(n)
            for b in range(k):
                run_n, run_mean, run_m2 = chan_combine(run_n, run_mean, run_m2, c[b], mu[b], sq[b], empty_mean=0.0)
                counts[b], means[b], m2[b] = run_n, run_mean, run_m2
        moments = RunningMoments(counts, np.where(counts > 0, means, np.nan), m2)
        level = self.settings.confidence
        table: dict[str, NDArray[Any]] = {
            "n_points": (np.arange(k, dtype=np.int64) + 1) * step,
            "instance": np.asarray(instances, np.int64),
            "count": counts,
            "error_mean": moments.mean,
            "error_std": moments.std,
            "error_mean_half_width": moments.mean_half_width(level),
        }
        for name, values in (("mean_of_means", moments.mean), ("mean_of_stds", moments.std)):
            table[name], table[f"{name}_half_width"] = _across_instances(values, level)
        return table

    def path_convergence_table(self, channel: str = "data") -> dict[str, NDArray[Any]]:
        """Ensemble statistics of the per-instance steady results over the first n instances, n = 2..N.

        Returns
        -------
        dict of ndarray, shape (K,) each
            ``n_paths``; of the temporal means of the error: ``mean``, ``mean_ci_low``/``_high`` (Student t),
            ``std``, ``std_ci_low``/``_high`` (chi-square); of the temporal standard deviations of the error:
            ``std_mean``, ``std_mean_ci_low``/``_high``.
        """
        table = self.instance_table(channel)
        ok = np.isfinite(table["error_mean"]) & np.isfinite(table["error_std"])
        means, stds = table["error_mean"][ok], table["error_std"][ok]
        names = PATH_CONVERGENCE_COLUMNS
        if means.size < 2:
            return {"n_paths": np.zeros(0, np.int64), **{n: np.zeros(0) for n in names}}
        counts = np.arange(2, means.size + 1)
        level = self.settings.confidence
        of_means = ensemble_convergence(means, counts, level)
        of_stds = ensemble_convergence(stds, counts, level)
        values = (
            *_pair(of_means.mean, of_means.mean_interval),
            *_pair(of_means.std, of_means.std_interval),
            *_pair(of_stds.mean, of_stds.mean_interval),
        )
        return {"n_paths": counts.astype(np.int64), **dict(zip(names, values, strict=True))}

    def convergence_points(self, channel: str = "data") -> dict[str, int | None]:
        """Sample counts from which the estimates settle, by :func:`~gyro_uq.stats.convergence.convergence_point`.

        ``time_points_mean`` / ``time_points_std``: the instance-averaged temporal mean (absolute tolerance
        ``convergence_tolerance``) and std (relative ``convergence_rtol``) against the number of time points;
        ``paths_mean`` / ``paths_std``: the ensemble mean and std of the temporal means against the number
        of sample paths (same tolerances).
        """
        s = self.settings
        out: dict[str, int | None] = dict.fromkeys(("time_points_mean", "time_points_std", "paths_mean", "paths_std"))
        temporal = self.temporal_convergence_table(channel)
        n = temporal["n_points"]
        if n.size and np.all(np.isfinite(temporal["mean_of_means"])):
            out["time_points_mean"] = convergence_point(
                temporal["mean_of_means"],
                temporal["mean_of_means_half_width"],
                0.0,
                counts=n,
                absolute_tolerance=s.convergence_tolerance,
            )
        if n.size and np.all(np.isfinite(temporal["mean_of_stds"])):
            out["time_points_std"] = convergence_point(
                temporal["mean_of_stds"], temporal["mean_of_stds_half_width"], s.convergence_rtol, counts=n
            )
        paths = self.path_convergence_table(channel)
        p = paths["n_paths"]
        if p.size:
            out["paths_mean"] = convergence_point(
                paths["mean"],
                0.5 * (paths["mean_ci_high"] - paths["mean_ci_low"]),
                0.0,
                counts=p,
                absolute_tolerance=s.convergence_tolerance,
            )
            out["paths_std"] = convergence_point(
                paths["std"], 0.5 * (paths["std_ci_high"] - paths["std_ci_low"]), s.convergence_rtol, counts=p
            )
        return out

    def run_span(self) -> tuple[int, int] | None:
        """(first, newest) time index of the run: over every stream and instance, and from the origin's next
        sample when the origin was given (so that ticks lost at the very start count), None before any sample."""
        spans = [
            (c.first_index, c.newest_index)
            for c in self.counters.values()
            if c.first_index is not None and c.newest_index is not None
        ]
        if not spans:
            return None
        first = min(a for a, _ in spans)
        if self.origin_explicit:
            first = min(first, self._origin_index + 1)
        return first, max(b for _, b in spans)

    def edge_missing(self, stream: str) -> dict[int, tuple[int, int]]:
        """Per instance of a stream, (missing_start, missing_end) against the run's span (:meth:`run_span`).

        Whole ticks lost in the middle are ``missing`` of every instance; at the start they are counted
        against the origin when it is known, at the end against any stream that has them (the truth, the
        other channel). An instance expected (:meth:`expect`) but never received misses the whole span.
        """
        span = self.run_span()
        if span is None:
            return {}
        first, newest = span
        result = {}
        for (s, i), c in self.counters.items():
            if s != stream:
                continue
            if c.first_index is None or c.newest_index is None:
                result[i] = (newest - first + 1, 0)
            else:
                result[i] = (c.first_index - first, newest - c.newest_index)
        return result

    def expect(self, stream: str, instance: int) -> None:
        """Declare a stream of an instance that should arrive: it is listed (and its loss counted) even if
        nothing of it is ever received."""
        if stream not in STREAMS:
            raise ValueError(f"stream={stream!r} is not known; use one of {STREAMS}")
        self.counters.setdefault((stream, int(instance)), StreamCounters())

    def set_silent(self, stream: str, instance: int, samples: int) -> None:
        """Set the samples an instance has not delivered while it is silent (from :mod:`gyro_uq.stats.liveness`)."""
        self.counters.setdefault((stream, int(instance)), StreamCounters()).silent = int(samples)

    def received_total(self) -> int:
        """Samples received over every stream."""
        return sum(c.received for c in self.counters.values())

    def loss_totals(self) -> dict[str, dict[str, int]]:
        """Per stream, the counters summed over instances (``missing_start``/``_end`` and, per channel,
        ``matched``/``unmatched`` included)."""
        totals: dict[str, dict[str, int]] = {}
        for (stream, _), counters in sorted(self.counters.items()):
            entry = totals.setdefault(stream, dict.fromkeys(LOSS_COUNTERS, 0))
            for key in LOSS_COUNTERS:
                entry[key] += getattr(counters, key)
        for stream, entry in totals.items():
            edges = self.edge_missing(stream).values()
            entry["missing_start"] = sum(a for a, _ in edges)
            entry["missing_end"] = sum(b for _, b in edges)
        for name in CHANNELS:
            if name in totals:
                # Per message: every axis channel of a stream has the same counts; the first stands for all.
                first = self._channels[self._stream_channels(name)[0]]
                totals[name]["matched"] = sum(first.matched.values())
                totals[name]["unmatched"] = sum(first.unmatched.values())
                totals[name]["ensemble_expired"] = sum(first.expired.values())
        return totals

    def loss_details(self) -> dict[str, Any]:
        """Per ``<stream>/<instance>``: the counters, and which samples are missing: ``missing_ranges`` (the
        first :data:`~gyro_uq.stats.counters.MAX_MISSING_RANGES` runs, as inclusive [first, last] sample numbers
        k of stamp origin + k·P), ``missing_ranges_total``, and the missing stretches at the start and the end."""
        details: dict[str, Any] = {}
        edges = {stream: self.edge_missing(stream) for stream in STREAMS}
        for (stream, instance), counters in sorted(self.counters.items()):
            entry: dict[str, Any] = counters.as_dict()
            start, end = edges[stream].get(instance, (0, 0))
            entry["missing_start"], entry["missing_end"] = start, end
            k0 = self._origin_index
            entry["missing_ranges"] = [[a - k0, b - k0] for a, b in counters.missing_ranges()]
            entry["missing_ranges_total"] = counters.holes
            if start and counters.first_index is not None:
                entry["missing_at_start"] = [counters.first_index - start - k0, counters.first_index - 1 - k0]
            if end and counters.newest_index is not None:
                entry["missing_at_end"] = [counters.newest_index + 1 - k0, counters.newest_index + end - k0]
            details[f"{stream}/{instance}"] = entry
        return details

    def lossless(self, include_end: bool = True) -> bool:
        """True if something was received and no sample of any stream is missing, duplicated, unmatched or
        overdue from a silent instance (late ones are not lost).

        ``include_end`` False leaves ``missing_end`` out: while a run goes on, instances are a few samples
        apart at the newest end only because they arrive one after the other.
        """
        if self.received_total() == 0:
            return False  # nothing received is not a complete run
        keys = ["missing", "duplicates", "unmatched", "missing_start", "silent"]
        if include_end:
            keys.append("missing_end")
        return not any(sum(e.get(k, 0) for k in keys) for e in self.loss_totals().values())

    def late_count(self) -> int:
        """Samples that arrived after the live ensemble row of their time was published (all streams)."""
        return sum(c.late for c in self.counters.values())

    def pending_count(self) -> int:
        """Rate samples waiting for their truth."""
        return sum(int(p[1].size) for parts in self._pending.values() for p in parts)

    # -- summary

    def summary(self, include_state: bool = True) -> dict[str, Any]:
        """Everything as a JSON-safe dict: settings, loss, tables, convergence, metadata (and state).

        NaN becomes None (JSON has no NaN). With ``include_state`` the mergeable :meth:`to_dict` is under
        ``state``, so that summaries written by several nodes can be merged later.
        """
        channels = {}
        for channel in self.channels_with_data():
            channels[channel] = {
                "across_instances": self.across_instances(channel),
                "convergence_points": self.convergence_points(channel),
                "instances": json_safe(self.instance_table(channel)),
                "ensemble": json_safe(self.ensemble_table(channel)),
                "temporal_convergence": json_safe(self.temporal_convergence_table(channel)),
                "path_convergence": json_safe(self.path_convergence_table(channel)),
            }
        start, end = self.window
        result: dict[str, Any] = {
            "format": _FORMAT,
            "settings": self.settings.to_dict(),
            "origin_ns": self.origin_ns,
            "steady_window_s": [self.settings.steady_start, self.settings.steady_end],
            "steady_window_index": [start, end],
            "instances": self.instances,
            "lossless": self.lossless(),
            "received_nothing": self.received_total() == 0,
            "late": self.late_count(),
            "loss": self.loss_totals(),
            "loss_per_instance": self.loss_details(),
            "ensemble_window": {
                "seconds": self.settings.ensemble_window,
                "released_through_index": {c: s.ensemble.released_through for c, s in self._channels.items()},
                "note": "the ensemble tables hold the rows still in the window; every earlier row was published",
            },
            "channels": channels,
            "metadata": self.metadata,
        }
        if include_state:
            result["state"] = self.to_dict()
        return json_safe(result)

    def across_instances(self, channel: str = "data") -> dict[str, dict[str, Any]]:
        """Mean and spread across instances of the per-instance steady results, with intervals."""
        table = self.instance_table(channel)
        level = self.settings.confidence
        out: dict[str, Any] = {}
        for name in ("error_mean", "error_std", "bias", "scale_factor"):
            values = table[name][np.isfinite(table[name])]
            moments = RunningMoments.from_samples(values) if values.size else RunningMoments.empty(())
            low, high = moments.mean_confidence_interval(level)
            std_low, std_high = moments.std_confidence_interval(level)
            out[name] = {
                "count": int(values.size),
                "mean": float(moments.mean),
                "mean_ci": [float(low), float(high)],
                "std": float(moments.std),
                "std_ci": [float(std_low), float(std_high)],
            }
        return json_safe(out)

    # -- merging and serialisation

    def to_dict(self) -> dict[str, Any]:
        """The mergeable state (samples still waiting for truth are not included: process first)."""
        return {
            "format": _FORMAT,
            "kind": "UqAccumulator",
            "settings": self.settings.to_dict(),
            "origin_ns": self.origin_ns,
            "channels": {name: channel.to_dict() for name, channel in self._channels.items()},
            "counters": [[s, i, c.to_dict()] for (s, i), c in sorted(self.counters.items())],
            "metadata": self.metadata,
            "origin_explicit": self.origin_explicit,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> UqAccumulator:
        """Inverse of :meth:`to_dict`."""
        if data.get("kind") != "UqAccumulator" or data.get("format") != _FORMAT:
            raise ValueError(
                f"data has kind={data.get('kind')!r}, format={data.get('format')!r}; "
                f"UqAccumulator.to_dict() output of format {_FORMAT} is required"
            )
        result = cls(UqSettings(**data["settings"]), data["origin_ns"])
        if set(data["channels"]) != set(result._channels):
            raise ValueError(
                f"state has channels {sorted(data['channels'])} but its settings have axes="
                f"{result.settings.axes!r}, whose channels are {sorted(result._channels)}"
            )
        result._channels = {name: ChannelStatistics.from_dict(channel) for name, channel in data["channels"].items()}
        result.counters = {(str(s), int(i)): StreamCounters.from_dict(c) for s, i, c in data["counters"]}
        result.metadata = {k: dict(v) for k, v in data["metadata"].items()}
        result.origin_explicit = bool(data.get("origin_explicit", False))
        newest = [c.newest_index for c in result.counters.values() if c.newest_index is not None]
        result.newest_index = max(newest) if newest else None
        return result

    def merge(self, other: UqAccumulator) -> Self:
        """Combine a partial result over disjoint (instance, time) samples (another node or host).

        Both need equal settings and time origin, and should have been processed with ``final``.

        Raises
        ------
        ValueError
            If settings (axes first) or origins differ, or both parts hold a sample of the same stream and time.
        """
        if other.settings.axes != self.settings.axes:
            raise ValueError(
                f"the accumulators have different axes ({self.settings.axes!r}, {other.settings.axes!r}): "
                "single-axis and triad statistics do not merge"
            )
        if other.settings != self.settings:
            raise ValueError("the accumulators have different settings; only equal settings merge")
        if other.origin_ns is None:
            return self
        if self.origin_ns is None:
            self.set_origin(other.origin_ns)
        elif other._origin_index != self._origin_index:
            raise ValueError(f"the accumulators have different time origins ({self.origin_ns}, {other.origin_ns} ns)")
        for key, counters in other.counters.items():
            if key[0] != "truth" and key in self.counters and self.counters[key].overlaps(counters):
                raise ValueError(f"both parts hold samples of {key[0]} instance {key[1]} at the same times")
        for key, counters in other.counters.items():
            mine = self.counters.setdefault(key, StreamCounters())
            if key[0] == "truth" and mine.overlaps(counters):
                # Several parts saw the same truth (every host subscribes to it): its counts are those of
                # the most complete part, not the sum.
                if counters.distinct > mine.distinct:
                    self.counters[key] = StreamCounters.from_dict(counters.to_dict())
                continue
            mine.merge(counters)
        for name, channel in other._channels.items():
            self._channels[name].merge(channel)
        for name, values in other.metadata.items():
            self.add_metadata(name, values)
        self.origin_explicit = self.origin_explicit or other.origin_explicit
        if other.newest_index is not None:
            newest = other.newest_index
            self.newest_index = newest if self.newest_index is None else max(self.newest_index, newest)
        return self

    @classmethod
    def combined(cls, parts: Iterable[UqAccumulator]) -> UqAccumulator:
        """A new accumulator holding the merge of ``parts`` (which are left unchanged)."""
        items = list(parts)
        if not items:
            raise ValueError("parts is empty; at least one accumulator is required")
        result = cls.from_dict(items[0].to_dict())
        for part in items[1:]:
            result.merge(part)
        return result


# ---------------------------------------------------------------------------------------------- helpers


def _pair(centre: FloatArray, interval: tuple[FloatArray, FloatArray]) -> tuple[FloatArray, FloatArray, FloatArray]:
    return centre, interval[0], interval[1]


def _across_instances(values: FloatArray, confidence: float) -> tuple[FloatArray, FloatArray]:
    """Row-wise mean over the finite entries of (K, N) values and its Student-t half-width."""
    finite = np.isfinite(values)
    counts = finite.sum(axis=1)
    filled = np.where(finite, values, 0.0)
    mean = np.divide(filled.sum(axis=1), counts, out=np.full(values.shape[0], np.nan), where=counts > 0)
    deviation = np.where(finite, values - mean[:, None], 0.0)
    moments = RunningMoments(counts, mean, np.einsum("kn,kn->k", deviation, deviation))
    return moments.mean, moments.mean_half_width(confidence)


def json_safe(value: Any) -> Any:
    """Arrays to lists, numpy scalars to Python, NaN/inf to None, recursively (strict JSON)."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return json_safe(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
