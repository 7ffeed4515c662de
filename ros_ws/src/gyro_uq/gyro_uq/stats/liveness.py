"""Liveness of the UQ node's input streams: which instance stopped publishing, and how much it has not sent.

Free of ROS: the node calls :meth:`Liveness.arrived` for every (stream, instance) that delivered samples in a
batch and :meth:`Liveness.report` at each publication, with the time of its own clock [ns] (ROS time: with
``use_sim_time`` the ``/clock``, so a paused simulation is not a dead emulator).

Rule (per stream and instance): *silent* for s = now − last arrival (for an instance never heard from:
now − the time it was expected). ``s >= stale_timeout``: WARN, and the samples it has not delivered since
its last one, ⌊s/P⌋, are counted as ``silent`` loss; ``s >= dead_timeout``: ERROR. An instance that never
delivered anything is reported (WARN) but no sample count is made up for it. When the instance resumes,
its exact gap is counted by the accumulator (``missing``) and the estimate is dropped.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable
from dataclasses import dataclass, field
from typing import Final

__all__ = ["DEAD", "NEVER", "OK", "STALE", "Liveness", "LivenessReport", "StreamLiveness"]

OK: Final = "ok"
STALE: Final = "stale"
DEAD: Final = "dead"
NEVER: Final = "never received"


@dataclass(frozen=True)
class StreamLiveness:
    """One stream of one instance at the time of a report."""

    key: Hashable
    state: str
    silent_s: float
    overdue_samples: int


@dataclass
class LivenessReport:
    """Every stream's state; ``stale``/``dead``/``never`` list the keys in each state."""

    streams: list[StreamLiveness] = field(default_factory=list)

    def keys(self, state: str) -> list[Hashable]:
        return [s.key for s in self.streams if s.state == state]

    @property
    def worst(self) -> str:
        states = {s.state for s in self.streams}
        for state in (DEAD, STALE, NEVER):
            if state in states:
                return state
        return OK


class Liveness:
    """Arrival clock per stream key (e.g. ``("data", 3)``).

    Parameters
    ----------
    stale_timeout : float
        Silence after which a stream is stale (WARN, its overdue samples counted) [s].
    dead_timeout : float
        Silence after which a stream is dead (ERROR) [s]; >= ``stale_timeout``.
    sample_period_ns : int
        Sample period P [ns].

    Raises
    ------
    ValueError
        If a timeout is not positive or ``dead_timeout`` < ``stale_timeout``.
    """

    def __init__(self, stale_timeout: float, dead_timeout: float, sample_period_ns: int) -> None:
        if not (stale_timeout > 0 and dead_timeout >= stale_timeout):
            raise ValueError(f"stale_timeout={stale_timeout!r} s must be > 0 and dead_timeout={dead_timeout!r} s >= it")
        if sample_period_ns <= 0:
            raise ValueError(f"sample_period_ns={sample_period_ns!r} must be > 0")
        self._stale_ns = round(stale_timeout * 1e9)
        self._dead_ns = round(dead_timeout * 1e9)
        self._period_ns = int(sample_period_ns)
        self._last: dict[Hashable, int] = {}
        self._expected_since: dict[Hashable, int] = {}

    def expect(self, keys: Iterable[Hashable], now_ns: int) -> None:
        """Streams that should arrive from now on (reported as never received if they do not)."""
        for key in keys:
            if key not in self._last:
                self._expected_since.setdefault(key, int(now_ns))

    def arrived(self, key: Hashable, now_ns: int) -> None:
        """Samples of ``key`` arrived at ``now_ns``."""
        self._last[key] = int(now_ns)
        self._expected_since.pop(key, None)

    def restart(self, now_ns: int) -> None:
        """A new run segment: every known stream is expected afresh from ``now_ns``."""
        keys = [*self._last, *self._expected_since]
        self._last.clear()
        self._expected_since.clear()
        self.expect(keys, now_ns)

    def resumed_after_silence(self, key: Hashable, now_ns: int) -> bool:
        """True if ``key`` delivered before (in this run segment) and has been silent for ``stale_timeout``:
        samples arriving now resume it, possibly from a restarted emulator (:mod:`gyro_uq.stats.resume`)."""
        last = self._last.get(key)
        return last is not None and int(now_ns) - last >= self._stale_ns

    def silent_for(self, key: Hashable, now_ns: int) -> float:
        """Seconds since ``key`` last delivered (or was expected), 0 if unknown."""
        since = self._last.get(key, self._expected_since.get(key))
        return 0.0 if since is None else max(0, int(now_ns) - since) * 1e-9

    def report(self, now_ns: int) -> LivenessReport:
        """The state of every stream at ``now_ns``."""
        report = LivenessReport()
        now = int(now_ns)
        for key, last in self._last.items():
            silent = max(0, now - last)
            state = DEAD if silent >= self._dead_ns else STALE if silent >= self._stale_ns else OK
            overdue = silent // self._period_ns if state != OK else 0
            report.streams.append(StreamLiveness(key, state, silent * 1e-9, int(overdue)))
        for key, since in self._expected_since.items():
            silent = max(0, now - since)
            state = NEVER if silent >= self._stale_ns else OK
            report.streams.append(StreamLiveness(key, state, silent * 1e-9, 0))
        return report
