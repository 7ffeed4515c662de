"""The true input rate at the integration steps: from a built-in profile or from timestamped messages.

Both sources answer the same question: given the times of the integration-step midpoints (seconds after
the node's time origin), what are the input rate Ω [rad/s] and its derivative Ω' [rad/s²] there? The
simulator then holds each value over its step.

A subscribed source (:class:`TimestampedRateBuffer`) keeps the accepted samples in stamp order and
interpolates them linearly; before the first and after the last sample the rate is held (Ω' = 0), and
with no sample yet the gyroscope is at rest (Ω = 0). A sample is one rate (a single-axis device) or the
three components of the angular velocity (a triad, ``width`` 3), optionally with the linear acceleration
(x, y, z) [m/s²] of a wrapped Imu, which drives the g-sensitivity; the guards below apply to every
component (a sample is dropped if any component fails).

Input guards (:class:`InputGuards`; every sample offered is either accepted or dropped and counted by
reason in :class:`InputDrops`, so ``received = accepted + rejected``):

- **non-finite**: a NaN or infinite rate is dropped.
- **rate beyond the limit**: |Ω| > ``rate_limit`` (the node sets it to ``input_limit_factor`` times the
  full-scale range) is dropped, not clipped. A rate several times the full scale is not a rotation the
  gyroscope could be meant to feel but a fault upstream (an exploding physics step, a unit error); clipping
  it would invent a value, whereas dropping holds the last good one, as for a NaN. Rates between the full
  scale and the limit are accepted: the gyroscope saturates on them (counted as saturation).
- **stamp not increasing**: a stamp not later than the last accepted one is dropped (a stamp going
  backwards, or a duplicate that would make the interpolation ambiguous).
- **stamp in the future**: a stamp more than ``future_tolerance`` ahead of the node's clock is dropped
  *without* becoming the "last stamp", so one bogus stamp cannot block the samples after it. Not applied
  while the clock has not started (``now_ns`` ≤ 0, ``use_sim_time`` before the first ``/clock``).
- **queue overflow**: a sample that was accepted but pushed out of the buffer (``capacity``) before the
  physics reached it is counted as ``queue_overflow`` (a subset of ``accepted``).

The angular acceleration Ω' between two accepted samples is *clipped* to ±``angular_acceleration_limit``
(counted per input interval, ``clipped_angular_acceleration``), not dropped: a slope beyond it is a step
the input's sampling does not resolve, and the rate samples on both sides of it are good. Ω' enters only
the Euler (Ω'·r) term of the dynamics; limiting it keeps that term physical while the rate itself still
follows the samples.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gyro_sim.core.rate_profiles import RateProfile
from gyro_sim.naming import NANOSECONDS

__all__ = ["InputDrops", "InputGuards", "ProfileRateSource", "TimestampedRateBuffer"]


@dataclass
class InputDrops:
    """Input samples dropped, by reason.

    ``non_finite``, ``beyond_rate_limit``, ``stamp_not_increasing`` and ``stamp_in_future`` are rejected
    when offered; ``queue_overflow`` were accepted and later pushed out of the buffer unused, and
    ``clock_jump_back`` were accepted but forgotten unused when the clock jumped backwards.
    """

    non_finite: int = 0
    beyond_rate_limit: int = 0
    stamp_not_increasing: int = 0
    stamp_in_future: int = 0
    queue_overflow: int = 0
    clock_jump_back: int = 0

    @property
    def rejected(self) -> int:
        """Samples refused when offered."""
        return self.non_finite + self.beyond_rate_limit + self.stamp_not_increasing + self.stamp_in_future

    @property
    def total(self) -> int:
        """Every sample that never reached the physics."""
        return self.rejected + self.queue_overflow + self.clock_jump_back


@dataclass(frozen=True)
class InputGuards:
    """Bounds on the subscribed input (see the module docstring).

    Attributes
    ----------
    rate_limit : float
        Largest accepted |Ω| [rad/s]; beyond it a sample is dropped.
    angular_acceleration_limit : float
        Largest |Ω'| [rad/s²] used between samples; steeper slopes are clipped to it.
    future_tolerance : float
        How far a stamp may be ahead of the node's clock [s]; further ahead it is dropped.
    """

    rate_limit: float = math.inf
    angular_acceleration_limit: float = math.inf
    future_tolerance: float = math.inf

    def __post_init__(self) -> None:
        for name in ("rate_limit", "angular_acceleration_limit"):
            value = getattr(self, name)
            if not value > 0.0:  # also refuses NaN
                raise ValueError(f"{name}={value!r} must be positive")
        if not self.future_tolerance >= 0.0:
            raise ValueError(f"future_tolerance={self.future_tolerance!r} s must be zero or positive")


class ProfileRateSource:
    """A built-in profile, with its time origin at ``origin`` seconds after the node's time origin."""

    def __init__(self, profile: RateProfile, origin: float = 0.0) -> None:
        self.profile = profile
        self.origin = float(origin)

    def sample(self, times: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Ω and Ω' at ``times`` [s after the node's time origin]."""
        t = np.asarray(times, dtype=np.float64) - self.origin
        return np.asarray(self.profile.rate(t), dtype=np.float64), np.asarray(self.profile.rate_dot(t), np.float64)


class TimestampedRateBuffer:
    """Accepted input samples (stamp [ns], rate [rad/s]), turned into per-step rates by interpolation.

    Parameters
    ----------
    capacity : int
        Most samples kept; past it the oldest are discarded and counted as ``queue_overflow`` (the node
        also discards, uncounted, those the physics has passed).
    guards : InputGuards, optional
        Bounds on rate, angular acceleration and stamps (default: only NaN/inf and order are checked).
    """

    def __init__(self, capacity: int = 100_000, guards: InputGuards | None = None, width: int = 1) -> None:
        if capacity < 2:
            raise ValueError(f"capacity={capacity!r} must be at least 2")
        if width not in (1, 3):
            raise ValueError(f"width={width!r}; allowed: 1 (one rate) or 3 (x, y, z)")
        self.capacity = int(capacity)
        self.width = int(width)
        self.guards = guards or InputGuards()
        self._stamps: deque[int] = deque()
        self._rates: deque[tuple[float, ...]] = deque()
        self._accelerations: deque[tuple[float, float, float] | None] = deque()
        self.drops = InputDrops()
        self.received = 0
        self.accepted = 0
        self.clipped_angular_acceleration = 0
        self._reached_ns: int | None = None  # the physics has integrated up to this stamp

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def latest_stamp(self) -> int | None:
        """Stamp [ns] of the newest accepted sample, or None."""
        return self._stamps[-1] if self._stamps else None

    def push(
        self,
        stamp_ns: int,
        rate: float | tuple[float, ...],
        now_ns: int = 0,
        acceleration: tuple[float, float, float] | None = None,
    ) -> bool:
        """Offer one sample; return True if accepted, False if dropped (and counted).

        Parameters
        ----------
        stamp_ns : int
            header.stamp in nanoseconds.
        rate : float or tuple of three floats
            Angular rate about the sensing axis, or (x, y, z) for a buffer of width 3 [rad/s].
        now_ns : int
            The node's clock [ns] when the sample arrived; 0 (clock not started) skips the future check.
        acceleration : tuple of three floats, optional
            Linear acceleration (x, y, z) [m/s²] at the stamp.
        """
        self.received += 1
        guards = self.guards
        values = (float(rate),) if isinstance(rate, int | float) else tuple(float(v) for v in rate)
        if len(values) != self.width:
            raise ValueError(f"rate has {len(values)} components; this buffer takes {self.width}")
        finite = all(math.isfinite(v) for v in values)
        if acceleration is not None:
            finite = finite and all(math.isfinite(a) for a in acceleration)
        if not finite:
            self.drops.non_finite += 1
            return False
        if max(abs(v) for v in values) > guards.rate_limit:
            self.drops.beyond_rate_limit += 1
            return False
        if now_ns > 0 and stamp_ns - now_ns > guards.future_tolerance * NANOSECONDS:
            self.drops.stamp_in_future += 1
            return False
        if self._stamps and stamp_ns <= self._stamps[-1]:
            self.drops.stamp_not_increasing += 1
            return False
        if self._stamps:
            change = max(abs(v - w) for v, w in zip(values, self._rates[-1], strict=True))
            if change * NANOSECONDS / (stamp_ns - self._stamps[-1]) > guards.angular_acceleration_limit:
                self.clipped_angular_acceleration += 1
        if len(self._stamps) >= self.capacity:
            self._stamps.popleft()
            self._rates.popleft()
            self._accelerations.popleft()
            self.drops.queue_overflow += 1
        self._stamps.append(int(stamp_ns))
        self._rates.append(values)
        self._accelerations.append(
            None if acceleration is None else (float(acceleration[0]), float(acceleration[1]), float(acceleration[2]))
        )
        self.accepted += 1
        return True

    def reset(self) -> None:
        """Forget every sample (the clock jumped backwards: the old stamps belong to another time base).

        The samples the physics had not reached yet are counted as ``clock_jump_back`` drops.
        """
        reached = self._reached_ns
        self.drops.clock_jump_back += sum(1 for s in self._stamps if reached is None or s > reached)
        self._reached_ns = None
        self._stamps.clear()
        self._rates.clear()
        self._accelerations.clear()

    def discard_before(self, stamp_ns: int) -> None:
        """Drop samples older than ``stamp_ns`` except the newest of them (still needed to interpolate)."""
        self._reached_ns = stamp_ns if self._reached_ns is None else max(self._reached_ns, stamp_ns)
        while len(self._stamps) >= 2 and self._stamps[1] <= stamp_ns:
            self._stamps.popleft()
            self._rates.popleft()
            self._accelerations.popleft()

    def _seconds(self, origin_ns: int) -> NDArray[np.float64]:
        offsets = np.fromiter(self._stamps, np.int64, len(self._stamps)) - np.int64(origin_ns)
        return offsets.astype(np.float64) * 1e-9

    def sample(self, times: NDArray[np.float64], origin_ns: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Ω and Ω' at ``times`` [s after ``origin_ns``], interpolated linearly and held at the ends.

        Shapes (K,) for a buffer of width 1, (3, K) for width 3.
        """
        t = np.asarray(times, dtype=np.float64)
        if not self._stamps:
            shape = t.shape if self.width == 1 else (3, *t.shape)
            return np.zeros(shape), np.zeros(shape)
        stamps = self._seconds(origin_ns)
        table = np.array(self._rates, dtype=np.float64).reshape(len(self._rates), self.width)
        rate = np.stack([np.interp(t, stamps, table[:, c]) for c in range(self.width)])
        if stamps.size == 1:
            dot = np.zeros_like(rate)
        else:
            limit = self.guards.angular_acceleration_limit
            slopes = np.clip(np.diff(table, axis=0) / np.diff(stamps)[:, None], -limit, limit)
            index = np.clip(np.searchsorted(stamps, t, side="right") - 1, 0, slopes.shape[0] - 1)
            inside = (t >= stamps[0]) & (t < stamps[-1])
            dot = np.where(inside[None, :], slopes[index].T, 0.0)
        return (rate[0], dot[0]) if self.width == 1 else (rate, dot)

    def acceleration(self, times: NDArray[np.float64], origin_ns: int) -> NDArray[np.float64] | None:
        """Linear acceleration (len(times), 3) [m/s²] interpolated at ``times``, or None if no sample carried one.

        Samples without an acceleration are left out of the interpolation.
        """
        known = [i for i, a in enumerate(self._accelerations) if a is not None]
        if not known:
            return None
        stamps = self._seconds(origin_ns)[known]
        table = np.array([self._accelerations[i] for i in known], dtype=np.float64)
        t = np.asarray(times, dtype=np.float64)
        return np.asarray(np.stack([np.interp(t, stamps, table[:, c]) for c in range(3)], axis=1), dtype=np.float64)
