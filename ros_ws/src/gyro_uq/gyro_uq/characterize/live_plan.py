"""Lockstep bookkeeping of the live bench (ROS-free): the node's sample grid, the input samples, the checks.

The live bench (:mod:`gyro_uq.characterize.live`) drives a running ``gyro_sim`` node through its clock: it
publishes the input samples of the next few output samples, then ``/clock``, then waits for exactly those
output samples. This module holds the arithmetic of that exchange, so it can be tested without DDS.

The node's grid (gyro_sim.realtime)
    Output sample k is stamped ``anchor + round(k·P)`` (P = 1/output_rate) and is due once the node's clock
    has reached its stamp; it covers the clock interval (stamp − P, stamp], integrated in ``decimation``
    steps whose midpoints are where the node reads its input. The bench learns the grid from the first
    stamp it receives (:class:`SampleGrid`: slot 0 is that sample) and sets the clock to half a period past
    the newest sample it wants, so that sample, and not the next one, is due whatever the rounding.
The input (gyro_sim.rate_input)
    The node interpolates the input samples linearly and reads the interpolant (and its slope) at its step
    midpoints. The bench therefore samples the rate profile at the midpoints themselves, and only as many
    as that interpolation needs (:func:`plan_inputs`): one per chunk where the profile is constant or
    linear, every midpoint where it is not. The node then sees the profile's exact value at every step.
The truth
    The node publishes, per sample, the mean of the input it read at the sample's steps
    (``truth/angular_velocity``). :func:`expected_truth` computes the same from the samples sent; a
    difference means an input sample reached the node too late or not at all, which is an error, never a
    silently wrong record.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence
from fractions import Fraction

import numpy as np
from numpy.typing import NDArray

from gyro_sim.naming import NANOSECONDS

__all__ = ["SampleGrid", "describe_stamps", "expected_truth", "plan_inputs", "truth_tolerance"]

_INTERPOLATION_TOLERANCE = 1e-9  # relative: the linear interpolant must give the profile at every step midpoint
_STAMP_UNCERTAINTY_S = 2e-9  # the grid learned from a stamp sits within ±1 ns of the node's (rounded) grid


@dataclasses.dataclass(frozen=True)
class SampleGrid:
    """The node's output-sample grid, learned from one received sample (slot 0).

    Attributes
    ----------
    first_ns : int
        Stamp of slot 0 [ns].
    output_rate : float
        [Hz].
    decimation : int
        Integration steps per output sample (the node's ``decimation`` parameter).
    """

    first_ns: int
    output_rate: float
    decimation: int

    @property
    def period_ns(self) -> Fraction:
        """Output period P [ns], exact."""
        return Fraction(NANOSECONDS) / Fraction(self.output_rate)

    def stamp(self, slot: int) -> int:
        """Stamp of ``slot`` [ns] (within 1 ns of the node's, which rounds from its own anchor)."""
        return self.first_ns + round(slot * self.period_ns)

    def stamps(self, first_slot: int, count: int) -> NDArray[np.int64]:
        """Stamps of ``count`` slots from ``first_slot`` [ns]."""
        return self._at(first_slot + np.arange(count, dtype=np.float64))

    def _at(self, slots: NDArray[np.float64]) -> NDArray[np.int64]:
        # float64 carries slot·P to far below a nanosecond for any record length the bench runs.
        return self.first_ns + np.rint(slots * float(self.period_ns)).astype(np.int64)

    def clock_for(self, slot: int) -> int:
        """The ``/clock`` value [ns] at which ``slot`` is the newest due sample: half a period past its stamp."""
        return self.stamp(slot) + round(self.period_ns / 2)

    def slots_of(self, stamps: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """Slot of each stamp and whether the stamp lies on the grid (within 2 ns of the slot's stamp)."""
        offsets = np.asarray(stamps, dtype=np.int64) - self.first_ns
        slots = np.rint(offsets / float(self.period_ns)).astype(np.int64)
        on_grid = np.abs(offsets - (self._at(slots.astype(np.float64)) - self.first_ns)) <= 2
        return slots, on_grid

    def step_midpoints(self, first_slot: int, count: int) -> NDArray[np.int64]:
        """Midpoints of the integration steps of ``count`` slots from ``first_slot`` [ns], shape (count·decimation,).

        Slot k covers (stamp(k) − P, stamp(k)]; its steps are P/decimation long.
        """
        d = self.decimation
        steps = np.arange(count * d, dtype=np.float64)
        return self._at(first_slot - 1 + (steps + 0.5) / d)


def plan_inputs(
    midpoints: NDArray[np.int64],
    rates: NDArray[np.float64],
    previous: tuple[int, float] | None,
    record_start: bool,
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """The input samples (stamps [ns], rates [rad/s]) that give ``rates`` at ``midpoints`` by linear interpolation.

    Parameters
    ----------
    midpoints : int64 array, shape (M,)
        The node's step midpoints of this chunk [ns], increasing.
    rates : float array, shape (M,)
        The profile there [rad/s].
    previous : (int, float) or None
        The last input sample sent before this chunk (None: none yet; the node holds the first one backwards).
    record_start : bool
        The chunk opens a record: its first midpoint is always sampled, so that the previous record's last
        value is not interpolated into it.

    Returns
    -------
    stamps, values
        Samples at a subset of the midpoints, always including the last one: every ``stride``-th midpoint for
        the largest stride (halving from the whole chunk down to 1) at which the interpolant gives every
        midpoint's rate to 1e-9 of the chunk's largest |rate|. A constant or linear profile needs one or two
        samples per chunk, a sine every midpoint.
    """
    count = midpoints.size
    scale = float(np.max(np.abs(rates))) if count else 0.0
    tolerance = _INTERPOLATION_TOLERANCE * scale + 1e-300
    stride = count
    while True:
        chosen = set(range(stride - 1, count, stride)) | {count - 1}
        if record_start or previous is None:
            chosen.add(0)
        index = np.array(sorted(chosen), dtype=np.int64)
        knots_t = midpoints[index]
        knots_v = rates[index]
        if previous is not None and not record_start:
            knots_t = np.concatenate([[previous[0]], knots_t])
            knots_v = np.concatenate([[previous[1]], knots_v])
        error = np.max(np.abs(np.interp(midpoints.astype(np.float64), knots_t.astype(np.float64), knots_v) - rates))
        if error <= tolerance or stride == 1:
            return midpoints[index], rates[index]
        stride = max(1, stride // 2)


def expected_truth(
    knot_stamps: NDArray[np.int64], knot_rates: NDArray[np.float64], midpoints: NDArray[np.int64], decimation: int
) -> NDArray[np.float64]:
    """The node's truth per output sample: the mean of the interpolated input over its steps [rad/s].

    ``knot_stamps``/``knot_rates`` are the input samples the node holds (the last one before the chunk and
    the chunk's), ``midpoints`` the chunk's step midpoints, ``decimation`` steps per sample. The node holds
    the rate before its first and after its last sample, as :func:`numpy.interp` does.
    """
    origin = int(knot_stamps[0])
    values = np.interp((midpoints - origin).astype(np.float64), (knot_stamps - origin).astype(np.float64), knot_rates)
    return np.asarray(values.reshape(-1, decimation).mean(axis=1), dtype=np.float64)


def truth_tolerance(knot_rates: NDArray[np.float64], knot_stamps: NDArray[np.int64]) -> float:
    """Allowed |truth − expected| [rad/s]: rounding, plus the input's slope over the grid's 2 ns uncertainty."""
    scale = float(np.max(np.abs(knot_rates)))
    slope = 0.0
    if knot_stamps.size > 1:
        slope = float(np.max(np.abs(np.diff(knot_rates) / (np.diff(knot_stamps) * 1e-9))))
    return 1e-9 * scale + _STAMP_UNCERTAINTY_S * slope + 1e-12


def describe_stamps(stamps: Sequence[int] | NDArray[np.int64], limit: int = 6) -> str:
    """Stamps as seconds with nanoseconds, runs of consecutive samples joined: ``12.005000000–12.020000000 s``."""
    values = sorted(int(s) for s in stamps)
    if not values:
        return "none"
    runs: list[tuple[int, int]] = []
    step = None if len(values) < 2 else min(b - a for a, b in itertools.pairwise(values))
    for value in values:
        if runs and step is not None and value - runs[-1][1] <= step + 2:
            runs[-1] = (runs[-1][0], value)
        else:
            runs.append((value, value))

    def seconds(ns: int) -> str:
        whole, part = divmod(ns, NANOSECONDS)
        return f"{whole}.{part:09d}"

    shown = [seconds(a) if a == b else f"{seconds(a)}–{seconds(b)}" for a, b in runs[:limit]]
    more = f" and {len(runs) - limit} more runs" if len(runs) > limit else ""
    return f"{', '.join(shown)} s{more} ({len(values)} samples)"
