"""Samples of a stream that resumes after a silence, held until it is known which run segment they start.

A restarted emulator announces itself with ``true_parameters``, but that message and its first samples
travel on different topics (the announcement only once the transient-local reader has matched its new
writer), so the samples may arrive first. Fed at once, they would land in the old run segment: the
instance would then no longer be silent when the announcement came, the restart would go unseen and the
new run be merged into the old one (its gap counted as missing), or, when another instance's announcement
still started the segment, the new segment would begin without those first samples (``missing_start``,
``unmatched``). So the samples of a stream that resumes after a silence are held, for at most ``hold_s``
[s] of wall time: if a restart is recognised meanwhile they are the new segment's first samples; if not
(the same emulator resumed, e.g. after a stall) they join the current segment, only later. No sample is
dropped or reordered within its stream.

Free of ROS: the node asks, per stream and instance, whether the stream resumed (its liveness: heard
before and silent for ``stale_timeout``) and passes every batch of received messages through
:meth:`ResumeHold.admit`.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

__all__ = ["ResumeHold"]

T = TypeVar("T")


@dataclass
class _Held(Generic[T]):
    since_s: float
    items: list[T] = field(default_factory=list)


class ResumeHold(Generic[T]):
    """Per stream key, the items held since the stream resumed (see the module docstring).

    Parameters
    ----------
    hold_s : float
        Longest hold [s] (monotonic time); 0 holds nothing.

    Raises
    ------
    ValueError
        If ``hold_s`` is negative or not finite.
    """

    def __init__(self, hold_s: float) -> None:
        if not (math.isfinite(hold_s) and hold_s >= 0):
            raise ValueError(f"hold_s={hold_s!r} s must be a finite value >= 0")
        self.hold_s = float(hold_s)
        self._held: dict[Hashable, _Held[T]] = {}
        self.expired = 0  # holds that ran out without a restart (the same run resumed)

    def holds(self, key: Hashable) -> bool:
        """True if items of ``key`` are held."""
        return key in self._held

    def held_count(self) -> int:
        """Items held over every key."""
        return sum(len(h.items) for h in self._held.values())

    def held_for(self, now_s: float) -> float:
        """The longest hold so far at ``now_s`` [s] (0 if nothing is held)."""
        return max((now_s - h.since_s for h in self._held.values()), default=0.0)

    def admit(self, key: Hashable, items: list[T], resumed: bool, now_s: float) -> list[T]:
        """The items of ``key`` to process now, oldest first; the others are held.

        Parameters
        ----------
        key : hashable
            The stream (e.g. ``("data", 3)``).
        items : list
            Received since the last call, in arrival order.
        resumed : bool
            The stream has been silent long enough that its new items may start a new run (and it has
            delivered nothing since: held items are not arrivals). False once a restart was recognised
            (the liveness starts afresh) or for a stream that keeps delivering.
        now_s : float
            Monotonic time [s].

        Returns
        -------
        list
            Empty while held; else the held items followed by ``items``: when ``resumed`` turned False,
            when the hold has lasted ``hold_s``, or at once if nothing is held and ``resumed`` is False.
        """
        held = self._held.get(key)
        if held is None:
            if not resumed or not items or self.hold_s == 0:
                return items
            self._held[key] = _Held(now_s, list(items))
            return []
        held.items.extend(items)
        if resumed and now_s - held.since_s < self.hold_s:
            return []
        if resumed:
            self.expired += 1
        del self._held[key]
        return held.items
