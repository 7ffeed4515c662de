"""What ``python -m gyro_uq.merge`` refuses before it merges: parts that are not pieces of one run.

The merge is exact only for parts that hold *disjoint samples of one run* — the same emulator
configuration and seed, the same UQ settings, and every (instance, time) sample in at most one part
(UQ shards by instance range, or one instance's run split in time). :func:`check_parts` looks at the
summaries as files (so that an error can name them) and raises :class:`MergeConflict` naming what
conflicts and the two parts:

* **axes**: one part holds single-axis statistics (``axes`` z: channels ``data``, ``raw``) and the other
  triad statistics (``axes`` xyz: channels ``data/x`` … ``raw/z``); triad parts merge axis by axis, but a
  z part cannot be merged into a triad (its z channel is not the triad's z axis run, and its x and y are
  missing), so the mix is refused before anything else;
* **settings**: the UQ settings of the parts (sample period, steady window, confidence, …) differ; the
  error lists every differing setting with both values;
* **run**: the emulator ``model`` or ``seed`` (from each instance's ``true_parameters``) differ;
* **true parameters**: one instance's true parameters differ between two parts (its draws are keyed by
  seed and instance, so this means another emulator configuration, e.g. other spreads);
* **overlap**: two parts of one segment (same time origin) hold samples of the same instances at the same
  times — typically UQ shards given overlapping instance ranges; the error lists the instances (as
  ranges) and the two parts.

The spreads themselves are not in a summary: parts over disjoint instances of runs with different spreads
but equal seed, model and settings cannot be told apart here (their true parameters are, per instance).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from itertools import combinations
from typing import Any, Final

from gyro_uq.stats.accumulator import CHANNELS, UqAccumulator
from gyro_uq.stats.segments import segment_states

__all__ = ["MergeConflict", "MergePart", "check_parts", "instance_ranges"]

PARAMETERS_RECORD: Final = "true_parameters/"
RUN_KEYS: Final = ("model", "seed")


class MergeConflict(ValueError):
    """Parts given to the merge are not disjoint pieces of one run (the message names what and where)."""


@dataclass(frozen=True)
class MergePart:
    """One summary given to the merge: its name (the file) and its segments' accumulators, oldest first."""

    name: str
    segments: tuple[UqAccumulator, ...]

    @classmethod
    def from_summary(cls, name: str, summary: Mapping[str, Any]) -> MergePart:
        """The part of a node summary (``uq_summary.json`` content).

        Raises
        ------
        KeyError
            If a segment has no ``state``.
        """
        return cls(name, tuple(UqAccumulator.from_dict(state) for _, state in segment_states(summary)))


def instance_ranges(instances: Iterable[int]) -> str:
    """Instances as compact inclusive ranges: ``[0, 1, 2, 5]`` → ``"0-2, 5"``."""
    values = sorted(set(int(i) for i in instances))
    runs: list[tuple[int, int]] = []
    for value in values:
        if runs and value == runs[-1][1] + 1:
            runs[-1] = (runs[-1][0], value)
        else:
            runs.append((value, value))
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


def _axes_conflict(a: MergePart, b: MergePart) -> str | None:
    mine, theirs = a.segments[0].settings.axes, b.segments[0].settings.axes
    if mine == theirs:
        return None
    kinds = {"z": "single-axis", "xyz": "triad"}
    return (
        f"{a.name} holds {kinds.get(mine, mine)} statistics (axes {mine}) and {b.name} {kinds.get(theirs, theirs)} "
        f"statistics (axes {theirs}): parts of different axes configurations do not merge; merge the z parts "
        "and the xyz parts separately"
    )


def _settings_conflict(a: MergePart, b: MergePart) -> str | None:
    mine, theirs = a.segments[0].settings.to_dict(), b.segments[0].settings.to_dict()
    differing = [f"{name} {mine[name]!r} vs {theirs.get(name)!r}" for name in mine if mine[name] != theirs.get(name)]
    if not differing:
        return None
    return f"{a.name} and {b.name} were computed with different UQ settings: {'; '.join(differing)}"


def _run_identity(part: MergePart) -> dict[str, set[str]]:
    """model and seed values over every instance's true parameters, every segment."""
    values: dict[str, set[str]] = {key: set() for key in RUN_KEYS}
    for acc in part.segments:
        for name, record in acc.metadata.items():
            if name.startswith(PARAMETERS_RECORD):
                for key in RUN_KEYS:
                    if key in record:
                        values[key].add(record[key])
    return values


def _run_conflict(a: MergePart, b: MergePart) -> str | None:
    mine, theirs = _run_identity(a), _run_identity(b)
    differing = [
        f"{key} {sorted(mine[key])} vs {sorted(theirs[key])}"
        for key in RUN_KEYS
        if mine[key] and theirs[key] and mine[key] != theirs[key]
    ]
    if not differing:
        return None
    return f"{a.name} and {b.name} are of different emulator runs: {'; '.join(differing)}"


def _parameters_conflict(a: MergePart, b: MergePart) -> str | None:
    records_a = {k: v for acc in a.segments for k, v in acc.metadata.items() if k.startswith(PARAMETERS_RECORD)}
    records_b = {k: v for acc in b.segments for k, v in acc.metadata.items() if k.startswith(PARAMETERS_RECORD)}
    for name in sorted(set(records_a) & set(records_b)):
        mine, theirs = records_a[name], records_b[name]
        differing = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
        if differing:
            shown = "; ".join(f"{k} {mine.get(k)} vs {theirs.get(k)}" for k in differing[:5])
            more = f" (and {len(differing) - 5} more)" if len(differing) > 5 else ""
            return (
                f"{a.name} and {b.name} hold {name.removeprefix(PARAMETERS_RECORD)} with different true "
                f"parameters (another emulator configuration): {shown}{more}"
            )
    return None


def _overlap_conflict(a: MergePart, b: MergePart) -> str | None:
    for i, seg_a in enumerate(a.segments):
        for j, seg_b in enumerate(b.segments):
            if seg_a.origin_ns is None or seg_b.origin_ns is None or seg_a.origin_index != seg_b.origin_index:
                continue
            shared = sorted(
                {
                    instance
                    for (stream, instance), counters in seg_a.counters.items()
                    if stream in CHANNELS
                    and (stream, instance) in seg_b.counters
                    and counters.overlaps(seg_b.counters[(stream, instance)])
                }
            )
            if shared:
                return (
                    f"instance ranges overlap: instances {instance_ranges(shared)} are in both {a.name} "
                    f"(segment {i}) and {b.name} (segment {j}) at the same times; give each UQ shard its own "
                    "instance range (first_instance, instances)"
                )
    return None


def check_parts(parts: Sequence[MergePart]) -> None:
    """Refuse parts that are not disjoint pieces of one run (module docstring), naming the conflict.

    Raises
    ------
    MergeConflict
        At the first conflicting pair: axes, settings, run (model, seed), true parameters, or instance overlap.
    """
    for check in (_axes_conflict, _settings_conflict, _run_conflict, _parameters_conflict, _overlap_conflict):
        for a, b in combinations(parts, 2):
            problem = check(a, b)
            if problem:
                raise MergeConflict(problem)
