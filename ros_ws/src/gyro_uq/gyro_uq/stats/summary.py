"""Markdown text of a UQ summary (the dict of :meth:`gyro_uq.stats.accumulator.UqAccumulator.summary`).

Used by the UQ node for ``uq_summary.md`` and by the analysis for its report, so both read the same.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["format_number", "markdown_table", "summary_markdown"]

_MAX_INSTANCE_ROWS = 50


def format_number(value: Any, digits: int = 4) -> str:
    """A number for a table: ``n/a`` for None/NaN, integers as such, floats with ``digits`` significant."""
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    number = float(value)
    if not math.isfinite(number):
        return "n/a"
    return f"{number:.{digits}g}"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub Markdown table; cells are formatted with :func:`format_number` unless already text."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        cells = [c if isinstance(c, str) else format_number(c) for c in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _interval(entry: Mapping[str, Any], key: str) -> str:
    low, high = entry.get(key) or (None, None)
    return f"[{format_number(low)}, {format_number(high)}]"


def summary_markdown(summary: Mapping[str, Any], title: str = "Monte Carlo statistics (gyro_uq)") -> str:
    """The summary as Markdown: settings, loss, statistics across instances, convergence, per instance."""
    settings = summary["settings"]
    confidence = settings["confidence"]
    start, end = summary["steady_window_s"]
    lines = [f"# {title}", ""]
    lines.append(
        f"{len(summary['instances'])} instances, sample period {settings['sample_period_ns'] / 1e6:g} ms, "
        f"time origin {summary['origin_ns']} ns. Steady window: {start:g} s to "
        f"{'the end of the run' if end is None else f'{end:g} s'} after the origin"
        + (
            f", and only where the truth has been constant for {settings['settle_time']:g} s"
            if settings["settle_time"]
            else ""
        )
        + f". Intervals at {confidence:.0%} (Student t for means, chi-square for standard deviations)."
        + (
            " Triads (axes x, y, z): every statistic is per axis, one channel per rate stream and axis; the "
            "loss counters are per message (one message carries all three axes)."
            if settings.get("axes") == "xyz"
            else ""
        )
    )
    segments = summary.get("segments") or []
    if len(segments) > 1:
        lines += [
            "",
            "## Run segments",
            "",
            f"The emulator was restarted under the UQ node: {len(segments)} segments, each with its own "
            "statistics (these tables are of the last one; the others are under `earlier_segments` in the "
            "JSON summary).",
            "",
        ]
        rows = [
            [
                str(g.get("index")),
                str(g.get("reason", "")),
                g.get("origin_ns"),
                g.get("instances"),
                ", ".join(f"{k} {v}" for k, v in (g.get("received") or {}).items()),
                g.get("lossless"),
            ]
            for g in segments
        ]
        lines.append(
            markdown_table(["segment", "started by", "origin [ns]", "instances", "received", "lossless"], rows)
        )
    lines += ["", "## Loss", ""]
    verdict = "**Samples were lost:**"
    if summary.get("received_nothing"):
        verdict = (
            "**Nothing was received: no sample of any expected instance arrived** (are the instances "
            "running, and do `instances`/`first_instance`/`namespaces` name them?)."
        )
    elif summary["lossless"]:
        verdict = "**No sample was lost, duplicated or unmatched.**"
    late = summary.get("late", 0)
    if late:
        verdict += (
            f" {late} samples arrived late (after the live ensemble row of their time had been published): "
            "they are in these final statistics."
        )
    lines += [verdict, ""]
    liveness = summary.get("liveness") or {}
    for state in ("dead", "stale", "never received"):
        if liveness.get(state):
            lines += [
                f"Streams {state} at the end: {', '.join(liveness[state][:10])}"
                + (" …" if len(liveness[state]) > 10 else "")
                + ".",
                "",
            ]
    counters = (
        "received",
        "missing",
        "missing_start",
        "missing_end",
        "silent",
        "invalid",
        "gaps",
        "duplicates",
        "out_of_order",
        "late",
        "matched",
        "unmatched",
    )
    rows = [[stream, *(entry.get(k, "") for k in counters)] for stream, entry in summary["loss"].items()]
    lines += [markdown_table(["stream", *counters], rows), ""]
    lines.append(
        "missing: time indices between an instance's first and newest sample that never arrived; missing_start / "
        "missing_end: samples before an instance's first / after its newest that other instances have; late: "
        "arrived after its ensemble row was published (still in these final statistics); unmatched: no truth; "
        "silent: samples not delivered by an instance silent for at least stale_timeout; invalid: arrived without "
        "a usable rate (REP-145 'no estimate', the emulator's mark on a settling instance, or not finite) and not "
        "used. Which samples are missing "
        "(sample numbers k, stamp = origin + k·P) is listed per stream and instance under `loss_per_instance` in "
        "the JSON summary."
    )
    for channel, data in summary["channels"].items():
        name = _channel_title(channel)
        lines += ["", f"## Channel {channel}: {name}", ""]
        across = data["across_instances"]
        rows = []
        for quantity, label in (
            ("error_mean", "temporal mean of the rate error [rad/s]"),
            ("error_std", "temporal std of the rate error [rad/s]"),
            ("bias", "bias [rad/s]"),
            ("scale_factor", "scale factor [1]"),
        ):
            entry = across[quantity]
            rows.append(
                [
                    label,
                    entry["count"],
                    entry["mean"],
                    _interval(entry, "mean_ci"),
                    entry["std"],
                    _interval(entry, "std_ci"),
                ]
            )
        lines += [
            "Across instances (each instance's steady-window result is one sample path):",
            "",
            markdown_table(["quantity", "instances", "mean", "mean CI", "std", "std CI"], rows),
            "",
        ]
        points = data["convergence_points"]
        tol = settings["convergence_tolerance"]
        rtol = settings["convergence_rtol"]
        lines += [
            f"Convergence points (first n from which the estimate stays within the tolerance and its interval "
            f"half-width is below it; means ±{tol:g} rad/s, standard deviations ±{rtol:.0%}):",
            "",
            markdown_table(
                ["estimate", "converged from n ="],
                [
                    ["instance-averaged temporal mean vs time points", _n(points["time_points_mean"])],
                    ["instance-averaged temporal std vs time points", _n(points["time_points_std"])],
                    ["ensemble mean of temporal means vs sample paths", _n(points["paths_mean"])],
                    ["ensemble std of temporal means vs sample paths", _n(points["paths_std"])],
                ],
            ),
            "",
        ]
        table = data["instances"]
        count = len(table["instance"])
        shown = min(count, _MAX_INSTANCE_ROWS)
        rows = []
        for i in range(shown):
            rows.append(
                [
                    table["instance"][i],
                    table["steady_count"][i],
                    table["error_mean"][i],
                    table["error_std"][i],
                    table["bias"][i],
                    table["bias_stderr"][i],
                    table["scale_factor"][i],
                    table["scale_factor_stderr"][i],
                    table["missing"][i],
                    table["late"][i],
                ]
            )
        lines += [
            "Per instance (steady window; bias and scale factor from the least-squares fit rate = b + s·truth; "
            "n/a scale factor: the truth was constant over the window):",
            "",
            markdown_table(
                [
                    "instance",
                    "steady n",
                    "mean error",
                    "std error",
                    "bias",
                    "bias se",
                    "scale factor",
                    "sf se",
                    "missing",
                    "late",
                ],
                rows,
            ),
        ]
        if count > shown:
            lines.append(f"\n({count - shown} more instances in the JSON summary.)")
        ensemble = data["ensemble"]
        if ensemble["time"]:
            lines += [
                "",
                f"Ensemble (rows still in the ensemble window; the earlier ones were published on the ensemble "
                f"topic and recorded): {len(ensemble['time'])} sample times from "
                f"{format_number(ensemble['time'][0])} s to "
                f"{format_number(ensemble['time'][-1])} s, with {format_number(min(ensemble['count']))} to "
                f"{format_number(max(ensemble['count']))} instances each.",
            ]
    metadata = summary.get("metadata") or {}
    if metadata:
        lines += ["", "## Metadata", "", f"{len(metadata)} records (true parameters per instance) in the JSON summary."]
    return "\n".join(lines) + "\n"


def _channel_title(channel: str) -> str:
    """``data`` → imu/data …; a triad's ``data/x`` → the x axis of imu/data."""
    stream, _, axis = channel.partition("/")
    title = {"data": "imu/data (demodulated, calibrated)", "raw": "imu/data_raw (raw)"}.get(stream, stream)
    return f"{axis} axis of {title}" if axis else title


def _n(value: Any) -> str:
    return "not converged" if value is None else str(value)
