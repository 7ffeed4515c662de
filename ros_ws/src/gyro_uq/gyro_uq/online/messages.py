"""The UQ node's statistics as standard ROS messages, and back.

Tables go out as ``std_msgs/Float64MultiArray`` with a self-describing layout: row-major,
``layout.dim[0]`` is the rows (``label`` names what a row is, ``size`` the number of rows), ``layout.dim[1]``
the columns, whose ``label`` is the comma-separated list of field names, in order; ``data_offset`` is 0.
Integers (indices, counts) are stored as doubles (exact below 2⁵³); NaN means "undefined" (e.g. a
standard deviation of fewer than two samples, a scale factor under a constant input).

Topics (relative to the UQ node, ``~`` = ``/gyro_uq`` by default; ``<channel>`` is ``data`` for
``imu/data`` and ``raw`` for ``imu/data_raw``):

Triads (``axes`` xyz, :mod:`gyro_uq.stats.axes`): every table is per axis, ``<channel>`` is then
``data/x``, ``data/y``, ``data/z``, ``raw/x``, … (e.g. ``~/data/y/instances``) with the same layout; the
rows of ``~/data/x/…`` are the statistics of the x component's error ω̂_x − Ω_x.

``~/<channel>/ensemble`` — rows = time indices newly final since the previous message (each time index
    is sent once), columns :data:`ENSEMBLE_FIELDS`: statistics across instances at each sample time.
``~/<channel>/instances`` — rows = instances (all, current values), columns :data:`INSTANCE_FIELDS`: loss
    counters, steady-window temporal statistics of the rate error, bias and scale factor against truth.
``~/<channel>/convergence/time_points`` — rows = n = step, 2·step, … time points, columns
    :data:`TIME_POINTS_FIELDS`: the temporal mean and standard deviation of the error from the first n
    steady points, averaged over instances, with Student-t half-widths across instances.
``~/<channel>/convergence/paths`` — rows = n = 2 … N sample paths, columns :data:`PATHS_FIELDS`: ensemble
    mean and standard deviation of the per-instance temporal means over the first n instances, with
    confidence intervals (Student t for means, chi-square for standard deviations).
``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``) — one status named ``gyro_uq: Monte Carlo
    statistics``: level OK; WARN when nothing was received, as soon as any sample is missing, duplicated,
    late or unmatched, or a stream has been silent for ``stale_timeout`` (:mod:`gyro_uq.stats.liveness`); ERROR
    when a stream has been silent for ``dead_timeout``. Key/values :func:`status_values`.

``segment`` (ensemble and instances tables, and the status): index of the run segment the row belongs to
(:mod:`gyro_uq.stats.segments`; 0 until an emulator restart). ``time`` is relative to that segment's origin.

Units: rates and errors in rad/s, times in s after the run's time origin, scale factors dimensionless.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Final

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from numpy.typing import NDArray
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from gyro_uq.stats.accumulator import PATH_CONVERGENCE_COLUMNS, UqAccumulator
from gyro_uq.stats.liveness import DEAD, NEVER, STALE, LivenessReport

__all__ = [
    "ENSEMBLE_FIELDS",
    "INSTANCE_FIELDS",
    "PATHS_FIELDS",
    "STATUS_NAME",
    "TIME_POINTS_FIELDS",
    "key_values_to_dict",
    "multiarray_to_table",
    "status_values",
    "table_to_multiarray",
    "uq_status",
]

STATUS_NAME: Final = "gyro_uq: Monte Carlo statistics"

ENSEMBLE_FIELDS: Final = (
    "time_index",
    "time",
    "count",
    "rate_mean",
    "rate_std",
    "error_mean",
    "error_std",
    "error_mean_ci_low",
    "error_mean_ci_high",
    "error_std_ci_low",
    "error_std_ci_high",
    "segment",
)
INSTANCE_FIELDS: Final = (
    "instance",
    "received",
    "missing",
    "missing_start",
    "missing_end",
    "gaps",
    "duplicates",
    "out_of_order",
    "late",
    "truth_missing",
    "matched",
    "unmatched",
    "steady_count",
    "error_mean",
    "error_std",
    "error_mean_ci_low",
    "error_mean_ci_high",
    "rate_mean",
    "rate_std",
    "bias",
    "bias_stderr",
    "scale_factor",
    "scale_factor_stderr",
    "residual_std",
    "excited",
    "silent",
    "invalid",
    "ensemble_expired",
    "segment",
)
TIME_POINTS_FIELDS: Final = (
    "n_points",
    "mean_of_means",
    "mean_of_means_half_width",
    "mean_of_stds",
    "mean_of_stds_half_width",
)
PATHS_FIELDS: Final = ("n_paths", *PATH_CONVERGENCE_COLUMNS)


def table_to_multiarray(table: Mapping[str, NDArray[Any]], fields: Sequence[str], rows: str) -> Float64MultiArray:
    """Columns of ``table`` as a row-major Float64MultiArray (layout in the module docstring).

    Parameters
    ----------
    table : mapping of str to 1-D arrays of equal length
    fields : sequence of str
        Columns to send, in order.
    rows : str
        What a row is (``dim[0].label``), e.g. ``"time"``.
    """
    columns = [np.asarray(table[name], dtype=np.float64).reshape(-1) for name in fields]
    n = columns[0].size if columns else 0
    matrix = np.stack(columns, axis=1) if columns else np.zeros((0, 0))
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=rows, size=n, stride=n * len(fields)),
        MultiArrayDimension(label=",".join(fields), size=len(fields), stride=len(fields)),
    ]
    msg.layout.data_offset = 0
    msg.data = matrix.reshape(-1).tolist()
    return msg


def multiarray_to_table(msg: Float64MultiArray) -> dict[str, NDArray[np.float64]]:
    """Inverse of :func:`table_to_multiarray`: field name -> column (float64).

    Raises
    ------
    ValueError
        If the layout is not the two-dimensional one described above.
    """
    dims = msg.layout.dim
    if len(dims) != 2:
        raise ValueError(f"layout has {len(dims)} dimensions; the statistics tables have 2 (rows, fields)")
    fields = dims[1].label.split(",") if dims[1].label else []
    if len(fields) != dims[1].size:
        raise ValueError(f"layout names {len(fields)} fields in dim[1].label but dim[1].size is {dims[1].size}")
    data = np.asarray(msg.data, dtype=np.float64)
    expected = dims[0].size * dims[1].size
    if data.size != expected + msg.layout.data_offset:
        raise ValueError(f"data has {data.size} values; the layout needs {expected}")
    matrix = data[msg.layout.data_offset :].reshape(dims[0].size, dims[1].size)
    return {name: matrix[:, i] for i, name in enumerate(fields)}


def key_values_to_dict(values: Sequence[KeyValue]) -> dict[str, str]:
    """diagnostic_msgs/KeyValue list to a dict."""
    return {kv.key: kv.value for kv in values}


def _text(value: Any) -> str:
    if isinstance(value, float | np.floating):
        return repr(float(value))
    return str(value)


def status_values(accumulator: UqAccumulator, rates: Mapping[str, float] | None = None) -> dict[str, str]:
    """Key/values of the UQ status: instances, per-stream loss counters, per-channel steady statistics.

    Keys: ``instances``; ``<stream>.<counter>`` for stream truth/data/raw and counter received, missing,
    missing_start, missing_end, gaps, duplicates, out_of_order, late, silent (samples overdue from silent
    instances) (and matched, unmatched, ensemble_expired for data/raw); ``<stream>.lost`` (missing +
    missing_start + missing_end + silent); ``<stream>.rate`` [msg/s]
    if ``rates`` is given; ``<channel>.<quantity>.mean`` / ``.std`` across instances of the per-instance
    error_mean, error_std, bias, scale_factor [rad/s, 1] (a triad's channel ``data/x`` as ``data.x``, e.g.
    ``data.x.bias.mean``); ``axes`` (z or xyz); ``time_origin_ns``; ``pending``.
    """
    values: dict[str, Any] = {"instances": len(accumulator.instances), "axes": accumulator.settings.axes}
    for stream, counters in accumulator.loss_totals().items():
        for key, count in counters.items():
            values[f"{stream}.{key}"] = count
        values[f"{stream}.lost"] = sum(
            counters.get(k, 0) for k in ("missing", "missing_start", "missing_end", "silent")
        )
    for stream, rate in (rates or {}).items():
        values[f"{stream}.rate"] = float(rate)
    for channel in accumulator.channels_with_data():
        key = channel.replace("/", ".")
        for name, entry in accumulator.across_instances(channel).items():
            values[f"{key}.{name}.mean"] = entry["mean"] if entry["mean"] is not None else float("nan")
            values[f"{key}.{name}.std"] = entry["std"] if entry["std"] is not None else float("nan")
    values["time_origin_ns"] = accumulator.origin_ns if accumulator.origin_ns is not None else "unknown"
    values["pending"] = accumulator.pending_count()
    return {k: _text(v) for k, v in values.items()}


def _names(keys: Sequence[Any], limit: int = 5) -> str:
    names = [f"{s}/{'shared' if k == -1 else k}" for s, k in keys[:limit]]
    return ", ".join(names) + (f" and {len(keys) - limit} more" if len(keys) > limit else "")


def uq_status(
    accumulator: UqAccumulator,
    hardware_id: str,
    rates: Mapping[str, float] | None = None,
    final: bool = False,
    liveness: LivenessReport | None = None,
    segment: tuple[int, str] | None = None,
    notes: Sequence[str] = (),
) -> DiagnosticStatus:
    """The UQ node's DiagnosticStatus: WARN as soon as any sample is lost, duplicated, unmatched, late or
    invalid, when nothing was received, or a stream is silent (stale); ERROR when a stream is dead.

    ``notes``: further problems (e.g. instances announcing other axes than the node's); each makes it WARN.

    Late samples are not lost (they are in the final statistics), but the ensemble rows already published
    for their times lack them, hence the warning.

    ``missing_end`` (instances a few samples apart at the newest end) counts only when ``final``.
    """
    totals = accumulator.loss_totals()
    lossless = accumulator.lossless(include_end=final) and accumulator.late_count() == 0
    level = DiagnosticStatus.OK
    problems: list[str] = []
    if not accumulator.received_total():
        level = DiagnosticStatus.WARN
        expected = len(accumulator.instances)
        problems.append(
            f"nothing received from {expected} expected instances" if expected else "no samples received yet"
        )
    elif not lossless:
        level = DiagnosticStatus.WARN
        for stream, t in totals.items():
            keys = (
                "missing",
                "missing_start",
                *(("missing_end",) if final else ()),
                "silent",
                "duplicates",
                "late",
                "unmatched",
            )
            parts = [f"{t[k]} {k}" for k in keys if t.get(k)]
            if parts:
                problems.append(f"{stream}: {', '.join(parts)}")
    for stream, t in totals.items():
        if t.get("invalid"):
            level = max(level, DiagnosticStatus.WARN)
            problems.append(f"{stream}: {t['invalid']} invalid (no estimate, or not finite; not used)")
    if liveness is not None:
        dead, stale, never = liveness.keys(DEAD), liveness.keys(STALE), liveness.keys(NEVER)
        if dead:
            level = DiagnosticStatus.ERROR
            problems.insert(0, f"dead (silent >= dead_timeout): {_names(dead)}")
        if stale:
            level = max(level, DiagnosticStatus.WARN)
            problems.insert(0, f"silent (>= stale_timeout): {_names(stale)}")
        if never and accumulator.received_total():
            level = max(level, DiagnosticStatus.WARN)
            problems.append(f"never received: {_names(never)}")
    if notes:
        level = max(level, DiagnosticStatus.WARN)
        problems.extend(notes)
    message = "; ".join(problems) if problems else f"{len(accumulator.instances)} instances, no loss"
    if segment is not None and segment[0] > 0:
        message += f" (run segment {segment[0]}: {segment[1]})"
    values = status_values(accumulator, rates)
    if segment is not None:
        values["segment"] = str(segment[0])
        values["segment_reason"] = segment[1]
    if liveness is not None:
        values["silent_streams"] = str(len(liveness.keys(STALE)) + len(liveness.keys(DEAD)))
        values["dead_streams"] = str(len(liveness.keys(DEAD)))
    return DiagnosticStatus(
        level=level,
        name=STATUS_NAME,
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=k, value=v) for k, v in values.items()],
    )
