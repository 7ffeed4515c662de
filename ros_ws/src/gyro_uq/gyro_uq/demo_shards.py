"""``./scripts/demo --shards K``: K emulator processes and K UQ nodes by instance range, merged exactly.

The N instances are split into K contiguous ranges (:func:`shard_ranges`, sizes differing by at most one).
Shard k is an emulator process (node ``gyro_sim_s<k>``, ``first_instance``/``instances`` of its range) and
a UQ node (node ``gyro_uq_s<k>``, the same range, its summary and bag in ``shard_<k>/``), all on one DDS
domain. This process publishes the one ``/clock`` (held at t0 first, so every emulator's sample grid has
the same anchor and the shards are one run segment), watches ``/diagnostics``, and at the end merges the
shard summaries (:func:`gyro_uq.merge.write_merged`) into ``uq_summary.json``/``.md`` of the output folder.
With ``uq_shards`` (``--uq-shards``) the number of UQ nodes differs from that of the emulators: the UQ
ranges are split on their own (the instance naming is global, so any range of one reads any emulator's).

The instance draws are keyed by (seed, instance) and the sample values by the sample index after the anchor,
so the merged statistics equal a single-process run of the same seed to rounding (Chan's merge of moments
is exact up to the order of floating-point additions). What differs between two runs — sharded or not — is
what depends on the wall clock and on arrival: ``origin_ns`` and stamps (t0 is the wall time of the run),
``late`` and out-of-order counts, the per-time ensemble rows still held at the end (``ensemble_window``).

With ``emulator_prefix`` each emulator shard is started under a command prefix (``ip netns exec host_a``:
the cross-host test, tests/test_live_shards.py); the UQ shards and the clock run where this process runs.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gyro_sim.naming import instance_namespaces, join_topic
from gyro_uq.demo import (
    DemoOptions,
    DemoResult,
    _Child,
    _child_env,
    _ClockAndMonitor,
    _ros_args,
    _say,
    drive_clock,
    emulator_parameters,
    uq_parameters,
    wait_for_matching,
    wait_for_reports,
)

__all__ = ["run_sharded_demo", "shard_ranges", "shard_topics"]

SETTLE_TIMEOUT_S = 60.0
DRAIN_TIMEOUT_S = 20.0


def shard_ranges(instances: int, shards: int) -> list[tuple[int, int]]:
    """(first_instance, instances) of each shard: K contiguous ranges covering 0 … N−1, sizes differing by ≤ 1.

    Raises
    ------
    ValueError
        If ``shards`` < 1 or a shard would get no instance.
    """
    if shards < 1 or instances < shards:
        raise ValueError(f"shards={shards} must be >= 1 and <= instances={instances}")
    base, extra = divmod(instances, shards)
    ranges, first = [], 0
    for k in range(shards):
        count = base + (1 if k < extra else 0)
        ranges.append((first, count))
        first += count
    return ranges


def shard_topics(first_instance: int, count: int, raw: bool) -> list[str]:
    """The emulator topics a UQ shard subscribes to (imu/data, true_parameters, raw; the first truth)."""
    namespaces = instance_namespaces(first_instance, count)
    names = ("imu/data", "true_parameters", *(("imu/data_raw",) if raw else ()))
    topics = [join_topic(ns, n) for ns in namespaces for n in names]
    return [*topics, join_topic(namespaces[0], "truth/angular_velocity")]


def _emulator_command(options: DemoOptions, k: int, first: int, count: int) -> list[str]:
    parameters = {**emulator_parameters(options), "first_instance": first, "instances": count}
    prefix = list(options.emulator_prefix[k]) if options.emulator_prefix else []
    return [*prefix, sys.executable, "-m", "gyro_sim", *_ros_args(parameters), "-r", f"gyro_sim:__node:=gyro_sim_s{k}"]


def _uq_command(options: DemoOptions, k: int, first: int, count: int, shard_dir: Path, t0_ns: int) -> list[str]:
    parameters = uq_parameters(options, shard_dir / "bag", shard_dir, t0_ns)
    # The node is renamed, so its node-scoped use_sim_time must name the new node.
    del parameters["gyro_uq:use_sim_time"]
    parameters = {f"gyro_uq_s{k}:use_sim_time": True, **parameters, "first_instance": first, "instances": count,
                  # Each shard records its own instances' topics (and its summary), not everything visible.
                  "record_all": False}  # fmt: skip
    return [sys.executable, "-m", "gyro_uq", *_ros_args(parameters), "-r", f"gyro_uq:__node:=gyro_uq_s{k}"]


def _status_of(monitor: _ClockAndMonitor, marker: str) -> dict[str, str]:
    for name, values in monitor.statuses.items():
        if marker in name:
            return values
    return {}


def _settled_counts(monitor: _ClockAndMonitor, markers: Sequence[str]) -> dict[str, int | None]:
    """Each emulator's published_samples once two of its reports in a row agree (None if it never settles)."""
    deadline = time.monotonic() + SETTLE_TIMEOUT_S
    seen = len(monitor.history)
    previous: dict[str, int] = {}
    settled: dict[str, int | None] = {}
    while time.monotonic() < deadline and len(settled) < len(markers):
        monitor.spin(0.1)
        for name, values in monitor.history[seen:]:
            marker = next((m for m in markers if name.startswith(m)), None)
            if marker is None or marker in settled or not values.get("published_samples"):
                continue
            count = int(values["published_samples"])
            if previous.get(marker) == count:
                settled[marker] = count
            previous[marker] = count
        seen = len(monitor.history)
    return {m: settled.get(m, previous.get(m)) for m in markers}


def run_sharded_demo(options: DemoOptions) -> DemoResult:
    """:func:`gyro_uq.demo.run_demo` with ``options.shards`` > 1 (module docstring).

    Raises
    ------
    RuntimeError
        If a process fails to start, the topics are not matched in time, or the merge refuses the summaries.
    """
    out = options.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    logs = out / "logs"
    logs.mkdir(exist_ok=True)
    ranges = shard_ranges(options.instances, options.shards)
    uq_ranges = shard_ranges(options.instances, options.uq_shards or options.shards)
    shard_dirs = [out / f"shard_{k}" for k in range(len(uq_ranges))]
    for shard in shard_dirs:
        if (shard / "bag").exists() and any((shard / "bag").iterdir()):
            raise RuntimeError(f"{shard / 'bag'} exists and is not empty: choose a new --out folder")
        shard.mkdir(exist_ok=True)
    (out / "demo_options.json").write_text(json.dumps(
        {k: (str(v) if isinstance(v, Path) else v) for k, v in options.__dict__.items()}, indent=1))  # fmt: skip
    _say(f"{options.instances} instances in {options.shards} shards {ranges} (first_instance, instances), "
         f"UQ shards {uq_ranges}, {options.duration:g} s, output in {out}")  # fmt: skip
    env = _child_env()
    children: dict[str, _Child] = {}
    codes: dict[str, int] = {}
    monitor = _ClockAndMonitor()
    counts: dict[str, int | None] = {}
    emulator_markers = [f"/gyro_sim_s{k}:" for k in range(options.shards)]
    wall_time = 0.0
    t0_ns = time.time_ns()  # the first /clock value, given to the UQ nodes as their time origin
    try:
        for k, (first, count) in enumerate(uq_ranges):
            children[f"uq_s{k}"] = _Child(f"gyro_uq_s{k}", _uq_command(options, k, first, count, shard_dirs[k], t0_ns),
                                          logs / f"uq_s{k}.log", env)  # fmt: skip
        for k, (first, count) in enumerate(ranges):
            children[f"emulator_s{k}"] = _Child(f"gyro_sim_s{k}", _emulator_command(options, k, first, count),
                                                logs / f"emulator_s{k}.log", env)  # fmt: skip
        monitor.watch([join_topic(instance_namespaces(first, count)[0], "truth/angular_velocity")
                       for first, count in ranges])  # fmt: skip
        _say("waiting for every shard's topics to be matched by its UQ node")
        topics = [t for first, count in uq_ranges for t in shard_topics(first, count, options.raw)]
        wait_for_matching(monitor, children, topics, clock_subscribers=len(ranges) + len(uq_ranges))
        wait_for_reports(monitor, children, emulator_markers, options.raw)
        wall_time = drive_clock(monitor, options, children, t0_ns)
        _say("model time reached; waiting for the emulators' last samples, then stopping them")
        counts = _settled_counts(monitor, emulator_markers)
        for k in range(options.shards):
            codes[f"emulator_s{k}"] = children[f"emulator_s{k}"].stop()
        # Each UQ shard's due count: the published count of the emulator of each of its instances.
        per_instance = [counts[emulator_markers[k]] for k, (_, n) in enumerate(ranges) for _ in range(n)]
        due: list[int | None] = []
        for a, n in uq_ranges:
            known = [c for c in per_instance[a : a + n] if c is not None]
            due.append(sum(known) if len(known) == n else None)
        deadline = time.monotonic() + DRAIN_TIMEOUT_S
        while time.monotonic() < deadline:
            monitor.spin(0.5)
            if all(
                d is not None and int(_status_of(monitor, f"[/gyro_uq_s{k}]").get("data.received", "0")) >= d
                for k, d in enumerate(due)
            ):
                break
        _say("stopping the UQ shards (final statistics, summaries, bags)")
        for k in range(len(uq_ranges)):
            codes[f"uq_s{k}"] = children[f"uq_s{k}"].stop()
    except BaseException:
        for child in children.values():
            child.stop(timeout_s=20.0)
        raise
    finally:
        monitor.close()
    for name, code in codes.items():
        if code != 0:
            _say(f"{name} exited with code {code}; its log: {children[name].log}\n{children[name].tail()}")
    return _finish(options, out, shard_dirs, ranges, [counts.get(m) for m in emulator_markers], codes, monitor,
                   wall_time)  # fmt: skip


def _finish(options: DemoOptions, out: Path, shard_dirs: list[Path], ranges: list[tuple[int, int]],
            counts: list[int | None], codes: dict[str, int], monitor: _ClockAndMonitor,
            wall_time: float) -> DemoResult:  # fmt: skip
    """Merge the shard summaries, run the analysis of each shard's bag, and say what was complete."""
    from gyro_uq.merge import write_merged

    summaries = [shard / "uq_summary.json" for shard in shard_dirs]
    missing = [str(p) for p in summaries if not p.is_file()]
    received: dict[str, int] = {}
    lossless = False
    late = 0
    if not missing:
        try:
            merged: dict[str, Any] = write_merged(summaries, out)
        except ValueError as error:
            raise RuntimeError(f"the shard summaries do not merge: {error}") from error
        received = {s: int(t["received"]) for s, t in merged["loss"].items()}
        lossless = bool(merged["lossless"])
        late = int(merged.get("late", 0))
    else:
        _say(f"no summary from {missing}: nothing merged")
    known = all(c is not None for c in counts)
    due = sum(int(c or 0) * n for c, (_, n) in zip(counts, ranges, strict=True))
    complete = known and not missing and received.get("data") == due and (not options.raw or received.get("raw") == due)
    per_instance = counts[0] if known and len(set(counts)) == 1 else None
    report = analysis_dir = None
    if options.analysis:
        from gyro_uq.analysis.analyze import analyze

        for shard in shard_dirs:
            if (shard / "bag").is_dir():
                _say(f"analysing {shard / 'bag'}")
                result = analyze(shard / "bag", shard / "analysis")
                report = report or result.report
                analysis_dir = analysis_dir or shard / "analysis"
    return DemoResult(out, shard_dirs[0] / "bag", out / "uq_summary.json", out / "uq_summary.md", analysis_dir, report,
                      per_instance, received, lossless, complete, codes,
                      _status_of(monitor, "/gyro_sim_s0:"), _status_of(monitor, "[/gyro_uq_s0]"),
                      wall_time, list(monitor.history), late, shard_dirs)  # fmt: skip
