"""The true input rate at the integration steps: from a built-in profile or from timestamped messages.

Both sources answer the same question: given the times of the integration-step midpoints (seconds after
the node's time origin), what are the input rate Ω [rad/s] and its derivative Ω' [rad/s²] there? The
simulator then holds each value over its step.

A subscribed source (:class:`TimestampedRateBuffer`) keeps the accepted samples in stamp order and
interpolates them linearly; before the first and after the last sample the rate is held (Ω' = 0), and
with no sample yet the gyroscope is at rest (Ω = 0). A sample is dropped, counted and never integrated if
its rate is NaN or infinite or its stamp is not later than the last accepted one (a stamp going backwards,
or a duplicate that would make the interpolation ambiguous).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gyro_sim.core.rate_profiles import RateProfile

__all__ = ["InputDrops", "ProfileRateSource", "TimestampedRateBuffer"]


@dataclass
class InputDrops:
    """Input samples dropped, by reason."""

    non_finite: int = 0
    stamp_not_increasing: int = 0

    @property
    def total(self) -> int:
        return self.non_finite + self.stamp_not_increasing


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
        Most samples kept; the oldest are discarded first (the node also discards those it has passed).
    """

    def __init__(self, capacity: int = 100_000) -> None:
        if capacity < 2:
            raise ValueError(f"capacity={capacity!r} must be at least 2")
        self._stamps: deque[int] = deque(maxlen=capacity)
        self._rates: deque[float] = deque(maxlen=capacity)
        self.drops = InputDrops()
        self.accepted = 0

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def latest_stamp(self) -> int | None:
        """Stamp [ns] of the newest accepted sample, or None."""
        return self._stamps[-1] if self._stamps else None

    def push(self, stamp_ns: int, rate: float) -> bool:
        """Offer one sample; return True if accepted, False if dropped (and counted).

        Parameters
        ----------
        stamp_ns : int
            header.stamp in nanoseconds.
        rate : float
            Angular rate about the sensing axis [rad/s].
        """
        if not math.isfinite(rate):
            self.drops.non_finite += 1
            return False
        if self._stamps and stamp_ns <= self._stamps[-1]:
            self.drops.stamp_not_increasing += 1
            return False
        self._stamps.append(int(stamp_ns))
        self._rates.append(float(rate))
        self.accepted += 1
        return True

    def reset(self) -> None:
        """Forget every sample (the clock jumped backwards: the old stamps belong to another time base)."""
        self._stamps.clear()
        self._rates.clear()

    def discard_before(self, stamp_ns: int) -> None:
        """Drop samples older than ``stamp_ns`` except the newest of them (still needed to interpolate)."""
        while len(self._stamps) >= 2 and self._stamps[1] <= stamp_ns:
            self._stamps.popleft()
            self._rates.popleft()

    def sample(self, times: NDArray[np.float64], origin_ns: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Ω and Ω' at ``times`` [s after ``origin_ns``], interpolated linearly and held at the ends."""
        t = np.asarray(times, dtype=np.float64)
        if not self._stamps:
            return np.zeros_like(t), np.zeros_like(t)
        stamps = (np.fromiter(self._stamps, np.int64, len(self._stamps)) - np.int64(origin_ns)) * 1e-9
        rates = np.fromiter(self._rates, np.float64, len(self._rates))
        rate = np.interp(t, stamps, rates)
        if stamps.size == 1:
            return rate, np.zeros_like(t)
        slopes = np.diff(rates) / np.diff(stamps)
        index = np.clip(np.searchsorted(stamps, t, side="right") - 1, 0, slopes.size - 1)
        inside = (t >= stamps[0]) & (t < stamps[-1])
        return rate, np.where(inside, slopes[index], 0.0)
