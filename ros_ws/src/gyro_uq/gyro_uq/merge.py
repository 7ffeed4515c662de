"""``python -m gyro_uq.merge``: combine the summaries of several UQ nodes (or hosts) into one, exactly.

Usage::

    python -m gyro_uq.merge hostA/uq_summary.json hostB/uq_summary.json -o merged/

Each ``uq_summary.json`` carries the node's mergeable state (``state``, :meth:`UqAccumulator.to_dict`).
Parts over disjoint (instance, time) samples — e.g. UQ nodes each given a ``namespaces`` subset of the
instances, or one instance's run split in time — combine with Chan's formulae into the statistics a single
node would have computed over all the samples (to rounding); a sample held by two parts is refused. The
rule: *parts cover different instances* (or different times of one instance); the same samples in two
parts are an error, not an average.

What merges exactly is the run-level state: per-instance temporal statistics, fits, convergence tables,
loss counters. The per-time ensemble rows are kept by a node only for its ``ensemble_window`` (earlier rows
were published and recorded as they went); in the merge a row survives only where no part had released it
already, so every merged row is complete.

Triads (``axes`` xyz): every statistic is per axis (channels ``data/x`` … ``raw/z``) and merges axis by
axis; a single-axis (``axes`` z) part and a triad part are refused with an error naming both files.

Segments (:mod:`gyro_uq.stats.segments`): each part's segments are matched by time origin. Segments of equal
origin (one emulator run seen by several nodes) merge; different origins (an emulator restart) stay
separate segments, ordered by origin. The merged ``uq_summary.json`` (the last segment at the top level,
the others in ``earlier_segments``) and ``uq_summary.md`` are written to the output folder. Exit code 0,
2 on bad input.

Before merging, :func:`gyro_uq.merge_checks.check_parts` refuses parts that are not pieces of one run,
naming the two files and what conflicts: different axes (z vs xyz), different UQ settings, emulator model
or seed, true parameters of one instance, or instances held by both parts at the same times (overlapping
shard instance ranges).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gyro_uq.merge_checks import MergePart, check_parts
from gyro_uq.stats.accumulator import UqAccumulator
from gyro_uq.stats.segments import merge_segment_states, segment_states, segmented_summary
from gyro_uq.stats.summary import summary_markdown

__all__ = ["main", "merge_segmented", "merge_summaries", "write_merged"]


def merge_summaries(paths: Sequence[Path]) -> UqAccumulator:
    """The accumulator holding the merge of the states in the given ``uq_summary.json`` files.

    Raises
    ------
    ValueError
        If a file has no state, or the parts have different settings/origins or overlap.
    """
    parts = []
    for path in paths:
        data = json.loads(Path(path).read_text())
        if "state" not in data:
            raise ValueError(f"{path} has no mergeable state (written without it)")
        parts.append(UqAccumulator.from_dict(data["state"]))
    check_parts([MergePart(str(path), (part,)) for path, part in zip(paths, parts, strict=True)])
    return UqAccumulator.combined(parts)


def merge_segmented(paths: Sequence[Path]) -> dict[str, Any]:
    """The merged summary of the given ``uq_summary.json`` files, segment by segment (module docstring).

    Raises
    ------
    ValueError
        If a segment has no state, or parts of one segment have different settings or overlap
        (:class:`gyro_uq.merge_checks.MergeConflict` names the conflict and the two files).
    """
    pairs = []
    checked = []
    for path in paths:
        data = json.loads(Path(path).read_text())
        try:
            pairs += segment_states(data)
            checked.append(MergePart.from_summary(str(path), data))
        except KeyError:
            raise ValueError(f"{path} has no mergeable state (written without it)") from None
    check_parts(checked)
    return segmented_summary(merge_segment_states(pairs))


def write_merged(paths: Sequence[Path], out: Path) -> dict[str, Any]:
    """:func:`merge_segmented` of ``paths``, written as ``uq_summary.json``/``.md`` into ``out``; returns it.

    Raises
    ------
    OSError, ValueError, KeyError
        As :func:`merge_segmented` (nothing is written then).
    """
    summary = merge_segmented(paths)
    out.mkdir(parents=True, exist_ok=True)
    summary["merged_from"] = [str(p) for p in paths]
    (out / "uq_summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n")
    (out / "uq_summary.md").write_text(summary_markdown(summary, title="Monte Carlo statistics (merged)"))
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gyro_uq.merge", description="Merge UQ summaries exactly.")
    parser.add_argument("summaries", nargs="+", type=Path, help="uq_summary.json files")
    parser.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    args = parser.parse_args(argv)
    try:
        summary = write_merged(args.summaries, args.out)
    except (OSError, ValueError, KeyError) as error:
        parser.error(str(error))
    print(
        f"merged {len(args.summaries)} summaries into {len(summary['segments'])} segment(s) of "
        f"{len(summary['instances'])} instances (last segment) into {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
