"""``gyro_analyze``: read a gyro_emu MCAP bag, write PNG plots and a Markdown (+ JSON) report.

Usage::

    gyro_analyze runs/demo-…/bag                  # writes runs/demo-…/bag_analysis/
    gyro_analyze runs/demo-…/bag -o results --instance 3 --time-response 0.05
    gyro_analyze recording_0.mcap -o results      # a bare .mcap file (also one cut short by a SIGKILL)

What it computes (every statistic with the same accumulator as the UQ node, :mod:`gyro_uq.stats.accumulator`,
fed from the bag; when the bag holds the node's own final summary, the two are compared number by number):

* ``time_response.png`` — drive and sense pick-off displacements at carrier resolution for the first
  ``--time-response`` seconds. The emulator publishes rates, not carriers, so this is the physics core
  (:class:`gyro_sim.core.GyroSimulator` with ``record_carrier``) re-run offline with the instance's true
  parameters from the bag's metadata records and the recorded true rate held over each output period
  (its own noise draw, not the emulator's);
* ``rates.png`` — raw (imu/data_raw) vs demodulated (imu/data) vs true rate of one instance;
* ``ensemble.png`` — ensemble mean ± standard deviation across instances at each sample time, and the
  rate error's with the confidence interval of its mean;
* ``convergence_time_points.png`` / ``convergence_paths.png`` — temporal mean/std of the error against the
  number of steady time points, and ensemble mean/std of the temporal means against the number of sample
  paths, with confidence intervals;
* ``bias_scale_factor.png`` — histograms of the per-instance bias and scale factor (per channel);
* ``allan.png`` — overlapping Allan deviation of the demodulated rate over the longest steady,
  constant-input stretch of each instance, with angle random walk (σ = N/√τ, read at τ = 1 s) and bias
  instability (floor σ_min/0.664) read off by :func:`gyro_uq.stats.allan.noise_terms`; the curve of the first
  instance is also computed with ``allantools.oadev`` and the largest relative difference reported.

Triads (``--axes xyz``, or found in the bag: :meth:`~gyro_uq.analysis.bag_data.GyroBag.axes`): every
statistic is per axis (channels ``data/x`` … ``raw/z``), the Allan deviation is computed per axis (the x, y
and z components' records; ``allan_axes`` in ``analysis.json``), and the per-axis plots carry the axis in
their name: ``rates_x.png``, ``ensemble_x.png``, ``convergence_time_points_x.png``,
``convergence_paths_x.png``, ``allan_x.png``, … (``bias_scale_factor.png`` has one row per channel).
The carrier re-run stays single-axis (z).

Output: ``analysis.md`` (the report), ``analysis.json`` (all numbers), the PNGs. Exit code 0, or 2 with a
one-line error for a missing/unreadable bag.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gyro_uq.analysis.bag_data import GyroBag, Series, load_gyro_bag, offline_accumulator, parameters_as_floats
from gyro_uq.bag.errors import BagError
from gyro_uq.stats.accumulator import UqAccumulator, json_safe
from gyro_uq.stats.allan import noise_terms
from gyro_uq.stats.axes import AXES_CHOICES, channel_axis, channel_stream
from gyro_uq.stats.summary import format_number, markdown_table, summary_markdown

__all__ = ["AnalysisResult", "allan_of_instances", "analyze", "compare_summaries", "main", "time_response"]

FloatArray = NDArray[np.float64]
MIN_ALLAN_SAMPLES = 64


@dataclass
class AnalysisResult:
    """What :func:`analyze` wrote and computed."""

    out: Path
    report: Path
    data_json: Path
    plots: dict[str, Path] = field(default_factory=dict)
    offline: dict[str, Any] = field(default_factory=dict)
    online: dict[str, Any] | None = None
    comparison: dict[str, Any] = field(default_factory=dict)
    allan: dict[str, Any] = field(default_factory=dict)
    time_response: dict[str, Any] = field(default_factory=dict)
    allan_axes: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Per axis (x, y, z for a triad; z alone otherwise) the Allan result of the data channel; ``allan``
    is the z axis'."""


# ---------------------------------------------------------------------------------------------- pieces


def compare_summaries(online: Mapping[str, Any], offline: Mapping[str, Any]) -> dict[str, Any]:
    """Largest absolute differences between two UQ summaries, per channel and quantity.

    Per-instance quantities are aligned by instance, ensemble ones by time index; None (NaN) on both sides
    counts as equal, on one side only as a mismatch (reported as ``inf``).
    """
    result: dict[str, Any] = {}
    for channel in sorted(set(online.get("channels", {})) & set(offline.get("channels", {}))):
        a, b = online["channels"][channel], offline["channels"][channel]
        entry: dict[str, float] = {}
        ia = {i: k for k, i in enumerate(a["instances"]["instance"])}
        ib = {i: k for k, i in enumerate(b["instances"]["instance"])}
        common = sorted(set(ia) & set(ib))
        for key in (
            "error_mean",
            "error_std",
            "rate_mean",
            "rate_std",
            "bias",
            "scale_factor",
            "steady_count",
            "matched",
        ):
            entry[f"instances.{key}"] = _max_diff(
                [a["instances"][key][ia[i]] for i in common], [b["instances"][key][ib[i]] for i in common]
            )
        ta = {t: k for k, t in enumerate(a["ensemble"]["time_index"])}
        tb = {t: k for k, t in enumerate(b["ensemble"]["time_index"])}
        times = sorted(set(ta) & set(tb))
        for key in ("count", "rate_mean", "rate_std", "error_mean", "error_std"):
            entry[f"ensemble.{key}"] = _max_diff(
                [a["ensemble"][key][ta[t]] for t in times], [b["ensemble"][key][tb[t]] for t in times]
            )
        entry["instances.compared"] = len(common)
        entry["instances.only_one_side"] = len(set(ia) ^ set(ib))
        entry["ensemble.compared"] = len(times)
        entry["ensemble.only_one_side"] = len(set(ta) ^ set(tb))
        result[channel] = entry
    return result


def _max_diff(a: Sequence[Any], b: Sequence[Any]) -> float:
    worst = 0.0
    for x, y in zip(a, b, strict=True):
        if x is None and y is None:
            continue
        if x is None or y is None:
            return math.inf
        worst = max(worst, abs(float(x) - float(y)))
    return worst


def _steady_stretch(
    acc: UqAccumulator, data: Series, truth: Series | None, axis: str = "z"
) -> tuple[NDArray[np.int64], FloatArray]:
    """The longest run of consecutive steady time indices of one instance (constant truth), and its rates
    about ``axis``. A triad's truth is constant when none of its components changes (as in the accumulator)."""
    s = data.sorted()
    index = (s.stamps_ns + acc.settings.sample_period_ns // 2) // acc.settings.sample_period_ns
    changed = None
    if truth is not None:
        t = truth.sorted()
        t_index = (t.stamps_ns + acc.settings.sample_period_ns // 2) // acc.settings.sample_period_ns
        rows = t.rows(acc.settings.axes).reshape(t_index.size, -1)
        moved = np.abs(np.diff(rows, axis=0)).max(axis=1, initial=0.0) > acc.settings.truth_tolerance
        change = np.concatenate(([True], moved))
        last = np.maximum.accumulate(np.where(change, t_index, np.iinfo(np.int64).min))
        slot = np.clip(np.searchsorted(t_index, index, side="right") - 1, 0, t_index.size - 1)
        changed = last[slot]
    mask = acc.steady_mask(index, changed)
    if acc.settings.settle_time == 0 and changed is not None:
        # Allan deviation needs a constant input even when the statistics do not demand it.
        mask &= index - changed >= acc.settings.samples(0.05)
    if not mask.any():
        return np.zeros(0, np.int64), np.zeros(0)
    # Runs of consecutive steady indices; the longest one is the Allan record.
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    starts, ends = edges[::2], edges[1::2]
    pieces = []
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        gaps = np.flatnonzero(np.diff(index[a:b]) != 1) + 1
        bounds = [a, *(a + g for g in gaps.tolist()), b]
        pieces += list(itertools.pairwise(bounds))
    a, b = max(pieces, key=lambda p: p[1] - p[0])
    return index[a:b], s.component(axis)[a:b]


def allan_of_instances(acc: UqAccumulator, bag: GyroBag, channel: str = "data") -> dict[str, Any]:
    """Allan deviation and IEEE 952 noise terms of each instance's steady, constant-input rate record.

    ``channel`` is a rate stream (``data``, ``raw``) or, for a triad, one axis of it (``data/x``): the
    record is then that component of the rate vector.
    """
    stream, axis = channel_stream(channel), channel_axis(channel)
    fs = 1e9 / acc.settings.sample_period_ns
    truth = next((s for (stream, _), s in sorted(bag.series.items()) if stream == "truth"), None)
    per_instance: dict[int, Any] = {}
    taus = None
    curves = []
    records: dict[int, FloatArray] = {}
    for (name, instance), series in sorted(bag.series.items()):
        if name != stream:
            continue
        own_truth = bag.series.get(("truth", instance), truth)
        _, rate = _steady_stretch(acc, series, own_truth, axis)
        if rate.size < MIN_ALLAN_SAMPLES:
            continue
        terms = noise_terms(rate, fs)
        if taus is None:
            taus = terms.allan.taus
        if terms.allan.taus.size == taus.size and np.allclose(terms.allan.taus, taus):
            curves.append(terms.allan.adev)
        records[instance] = rate
        per_instance[instance] = {
            "samples": int(rate.size),
            "duration_s": rate.size / fs,
            "angle_random_walk": terms.angle_random_walk,
            "angle_random_walk_deg_per_sqrt_hour": terms.angle_random_walk_deg_per_sqrt_hour,
            "bias_instability": terms.bias_instability,
            "bias_instability_deg_per_hour": terms.bias_instability_deg_per_hour,
            "bias_instability_tau": terms.bias_fit.tau,
            "bias_instability_at_boundary": terms.bias_fit.at_boundary,
            "rate_random_walk": terms.rate_random_walk,
        }
    result: dict[str, Any] = {"channel": channel, "axis": axis, "sample_rate": fs, "instances": per_instance}
    if taus is not None and curves:
        result["taus"] = taus
        result["curves"] = np.asarray(curves)
        for key in ("angle_random_walk", "bias_instability"):
            values = np.array([v[key] for v in per_instance.values()], np.float64)
            values = values[np.isfinite(values)]
            result[f"{key}.mean"] = float(values.mean()) if values.size else math.nan
            result[f"{key}.std"] = float(values.std(ddof=1)) if values.size > 1 else math.nan
        first = min(records)
        result["reference_instance"] = first
        result["allantools_max_relative_difference"] = _allantools_check(records[first], fs, taus)
    return result


def _allantools_check(rate: FloatArray, fs: float, taus: FloatArray) -> float | None:
    try:
        import allantools
    except ImportError:  # pragma: no cover - allantools is a pinned dependency
        return None
    from gyro_uq.stats.allan import overlapping_allan_deviation

    ours = overlapping_allan_deviation(rate, fs, taus)
    theirs_taus, theirs, _, _ = allantools.oadev(rate, rate=fs, data_type="freq", taus=ours.taus)
    common = np.isin(np.round(ours.taus * fs), np.round(np.asarray(theirs_taus) * fs))
    return float(np.max(np.abs(ours.adev[common] / np.asarray(theirs) - 1.0)))


def time_response(bag: GyroBag, instance: int, duration: float, samples_per_period: int = 32) -> dict[str, Any] | None:
    """Re-run one instance with the physics core at carrier resolution (see the module docstring).

    Returns
    -------
    dict or None
        ``time`` [s], ``drive``/``sense`` pick-offs [m], ``decimation``, ``model``, ``parameters``; None if
        the bag has no true parameters for the instance.
    """
    from gyro_sim.core.parameters import DRIFT_NOISE_SPECS
    from gyro_sim.core.population import Population, instance_keys
    from gyro_sim.core.resonators import MODEL_SPECS
    from gyro_sim.core.simulator import GyroSimulator

    records = bag.true_parameters()
    if instance not in records:
        return None
    values = records[instance]
    run = bag.records.get("gyro_sim/run", {})
    model = values.get("model") or run.get("model", "mass_spring")
    seed = int(values.get("seed") or run.get("seed", "0"))
    numbers = parameters_as_floats(values)
    specs = MODEL_SPECS[model]
    population = Population(
        model=model,
        seed=seed,
        instances=np.array([instance], np.int64),
        parameters={k: np.array([numbers.get(k, spec.default)]) for k, spec in specs.items()},
        drift_noise={k: np.array([numbers.get(k, spec.default)]) for k, spec in DRIFT_NOISE_SPECS.items()},
        noise_keys=instance_keys(seed, [instance], "noise"),
    )
    period_ns = bag.sample_period_ns()
    output_rate = 1e9 / period_ns
    probe = GyroSimulator(population, output_rate=output_rate)
    omega = float(np.max(probe.state_space.drive_frequency))
    decimation = GyroSimulator.carrier_decimation(omega, output_rate, samples_per_period)
    simulator = GyroSimulator(population, output_rate=output_rate, decimation=decimation)
    truth = bag.series.get(("truth", instance)) or next(
        (s for (stream, _), s in sorted(bag.series.items()) if stream == "truth"), None
    )
    samples = max(1, round(duration * output_rate))
    if truth is not None and truth.values.size:
        held = truth.sorted().values[:samples]
        held = np.concatenate((held, np.full(samples - held.size, held[-1]))) if held.size < samples else held
    else:
        held = np.zeros(samples)
    # Sample k of the truth is the mean input over output period k: hold it over that period's steps.
    rate = np.repeat(held, decimation)
    output = simulator.advance(samples, rate, np.zeros_like(rate), record_carrier=True)
    assert output.carrier is not None and output.carrier_time is not None
    return {
        "time": output.carrier_time,
        "drive": output.carrier[0, 0],
        "sense": output.carrier[0, 1],
        "decimation": decimation,
        "step_s": simulator.step,
        "model": model,
        "instance": instance,
        "parameters": numbers,
    }


# ---------------------------------------------------------------------------------------------- analyze


def analyze(
    bag_path: str | Path,
    out_dir: str | Path,
    *,
    instance: int | None = None,
    time_response_s: float = 0.1,
    plots: bool = True,
    axes: str | None = None,
) -> AnalysisResult:
    """Read a bag, recompute the statistics, write the plots, ``analysis.md`` and ``analysis.json``.

    Parameters
    ----------
    bag_path : str or Path
        Bag folder or .mcap file.
    out_dir : str or Path
        Output folder (created).
    instance : int, optional
        Instance for the single-instance plots (default: the first).
    time_response_s : float
        Length of the carrier-resolution re-run [s].
    plots : bool
        Write the PNGs (False: numbers only, faster).
    axes : {"z", "xyz"}, optional
        Single-axis or triad statistics; default: what the bag says (:meth:`GyroBag.axes`).

    Raises
    ------
    gyro_uq.bag.BagError, ValueError
        If the bag is unreadable or has no gyro data.
    """
    from gyro_uq.analysis import plots as figures

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    bag = load_gyro_bag(bag_path)
    acc = offline_accumulator(bag, axes=axes)
    offline = acc.summary(include_state=False)
    online = bag.online_summary()
    comparison = compare_summaries(online, offline) if online is not None else {}
    reference = instance if instance is not None else (bag.instances[0] if bag.instances else 0)
    triad = acc.settings.axes == "xyz"
    allan_axes = {a: allan_of_instances(acc, bag, f"data/{a}" if triad else "data") for a in acc.settings.axes}
    allan = allan_axes["z"]
    response = time_response(bag, reference, time_response_s)
    result = AnalysisResult(
        out,
        out / "analysis.md",
        out / "analysis.json",
        offline=offline,
        online=online,
        comparison=comparison,
        allan=allan,
        allan_axes=allan_axes,
    )
    if plots:
        result.plots = _write_plots(figures, bag, acc, offline, allan_axes, response, reference, out)
    if response is not None:
        result.time_response = {k: response[k] for k in ("decimation", "step_s", "model", "instance", "parameters")}
    data = {
        "bag": str(bag_path),
        "truncated": bag.truncated,
        "topics": {k: {"type": t, "messages": n} for k, (t, n) in sorted(bag.topics.items())},
        "records": sorted(bag.records),
        "offline_summary": offline,
        "online_vs_offline": comparison,
        "allan": {k: v for k, v in allan.items() if k not in ("taus", "curves")},
        **(
            {"allan_axes": allan_axes}  # every axis with its curves (taus, one row per instance)
            if triad
            else {}
        ),
        "time_response": result.time_response,
        "plots": {k: str(v) for k, v in result.plots.items()},
    }
    result.data_json.write_text(json.dumps(json_safe(data), indent=1, allow_nan=False) + "\n")
    result.report.write_text(_report(bag, offline, online, comparison, allan_axes, result, reference, time_response_s))
    return result


def _write_plots(
    figures: Any,
    bag: GyroBag,
    acc: UqAccumulator,
    offline: Mapping[str, Any],
    allan_axes: Mapping[str, Mapping[str, Any]],
    response: Mapping[str, Any] | None,
    reference: int,
    out: Path,
) -> dict[str, Path]:
    plots: dict[str, Path] = {}
    if response is not None:
        plots["time_response"] = figures.plot_time_response(
            np.asarray(response["time"]),
            np.asarray(response["drive"]),
            np.asarray(response["sense"]),
            out / "time_response.png",
            f"{response['model']} instance {reference}: drive and sense pick-offs (carrier resolution)",
            f"physics core re-run offline: true parameters from the bag, recorded true rate held per sample, "
            f"step {response['step_s'] * 1e6:.2f} µs",
        )
    triad = acc.settings.axes == "xyz"
    for axis in acc.settings.axes:
        # A single-axis run keeps the plain names (rates.png, …); a triad's plots carry the axis.
        suffix = f"_{axis}" if triad else ""
        plots.update(
            _axis_plots(figures, bag, acc, offline, allan_axes[axis], reference, out, axis if triad else None, suffix)
        )
    # The Allan plots last, after the histograms (the report lists the plots in this order).
    allan_plots = {name: plots.pop(name) for name in [n for n in plots if n.startswith("allan")]}
    channels = offline["channels"]
    if channels:
        plots["bias_scale_factor"] = figures.plot_bias_scale_factor(
            {c: channels[c]["instances"] for c in channels},
            out / "bias_scale_factor.png",
            "per-instance bias and scale factor against truth",
        )
    plots.update(allan_plots)
    return plots


def _axis_plots(
    figures: Any,
    bag: GyroBag,
    acc: UqAccumulator,
    offline: Mapping[str, Any],
    allan: Mapping[str, Any],
    reference: int,
    out: Path,
    axis: str | None,
    suffix: str,
) -> dict[str, Path]:
    """The plots of one axis (``axis`` None: a single-axis run, z, with the plain channel names)."""
    plots: dict[str, Path] = {}
    component = axis or "z"
    about = f", {axis} axis" if axis else ""
    channel = f"data/{axis}" if axis else "data"
    data = bag.series.get(("data", reference))
    truth = bag.series.get(("truth", reference)) or next(
        (s for (stream, _), s in sorted(bag.series.items()) if stream == "truth"), None
    )
    truth_curve = None
    if data is not None and truth is not None:
        d = data.sorted()
        t = truth.sorted()
        raw = bag.series.get(("raw", reference))
        period = acc.settings.sample_period_ns
        stamps_d = d.stamps_ns.astype(np.float64)
        time_d = acc.time_of((d.stamps_ns + period // 2) // period)
        true_on_d = np.interp(stamps_d, t.stamps_ns.astype(np.float64), t.component(component))
        raw_on_d = None
        if raw is not None:
            r = raw.sorted()
            raw_on_d = np.interp(stamps_d, r.stamps_ns.astype(np.float64), r.component(component))
        plots[f"rates{suffix}"] = figures.plot_rates(
            time_d,
            raw_on_d,
            d.component(component),
            true_on_d,
            out / f"rates{suffix}.png",
            f"instance {reference}: raw vs demodulated vs true rate{about}",
        )
        truth_curve = (acc.time_of((t.stamps_ns + period // 2) // period), t.component(component))
    channels = offline["channels"]
    if channel in channels:
        plots[f"ensemble{suffix}"] = figures.plot_ensemble(
            channels[channel]["ensemble"],
            truth_curve,
            out / f"ensemble{suffix}.png",
            f"ensemble over {len(bag.instances)} instances (imu/data{about})",
        )
        plots[f"convergence_time_points{suffix}"] = figures.plot_convergence_time_points(
            channels[channel]["temporal_convergence"],
            out / f"convergence_time_points{suffix}.png",
            f"convergence with the number of time points (steady window, imu/data{about})",
        )
        if channels[channel]["path_convergence"]["n_paths"]:
            plots[f"convergence_paths{suffix}"] = figures.plot_convergence_paths(
                channels[channel]["path_convergence"],
                out / f"convergence_paths{suffix}.png",
                f"convergence with the number of sample paths (temporal means, imu/data{about})",
            )
    if "taus" in allan:
        ref = allan["instances"].get(allan.get("reference_instance"), {})
        plots[f"allan{suffix}"] = figures.plot_allan(
            np.asarray(allan["taus"]),
            np.asarray(allan["curves"]),
            out / f"allan{suffix}.png",
            f"overlapping Allan deviation of the demodulated rate{about}, {len(allan['instances'])} instances",
            arw=allan.get("angle_random_walk.mean"),
            bias_instability=(allan.get("bias_instability.mean", math.nan), ref.get("bias_instability_tau", math.nan)),
        )
    return plots


_CAPTIONS = {
    "time_response": "drive and sense pick-off displacement at carrier resolution (offline re-run, see below)",
    "rates": "raw vs demodulated vs true rate of one instance",
    "ensemble": "ensemble mean ± standard deviation across instances at each sample time; error with CI of mean",
    "convergence_time_points": "temporal mean and std of the error against the number of steady time points",
    "convergence_paths": "ensemble mean and std of the temporal means against the number of sample paths",
    "bias_scale_factor": "histograms of the per-instance bias and scale factor",
    "allan": "overlapping Allan deviation with angle random walk and bias instability",
}


def _caption(name: str) -> str:
    """The caption of a plot; a triad's ``rates_x`` is that of ``rates``, for the x axis."""
    if name in _CAPTIONS:
        return _CAPTIONS[name]
    base, _, axis = name.rpartition("_")
    return f"{_CAPTIONS[base]} ({axis} axis)" if base in _CAPTIONS and axis in "xyz" else name


def _allan_section(allan: Mapping[str, Any], component: str) -> list[str]:
    """Report lines on one channel's Allan deviation (``component``: "" or "the x component of ")."""
    if not allan.get("instances"):
        return ["No steady, constant-input record long enough for an Allan deviation."]
    rows = []
    for index, v in sorted(allan["instances"].items())[:50]:
        rows.append(
            [
                index,
                v["samples"],
                v["angle_random_walk"],
                v["angle_random_walk_deg_per_sqrt_hour"],
                v["bias_instability"],
                v["bias_instability_deg_per_hour"],
                v["bias_instability_tau"],
                "upper bound" if v["bias_instability_at_boundary"] else "floor",
            ]
        )
    check = allan.get("allantools_max_relative_difference")
    return [
        f"Overlapping Allan deviation (IEEE 952) of {component}the demodulated rate over each instance's longest "
        f"steady, constant-input record at {allan['sample_rate']:g} Hz. Angle random walk N: the −1/2 slope line "
        f"read at τ = 1 s. Bias instability B: floor σ_min/0.664 among the τ with enough degrees of freedom; "
        f"'upper bound' means the curve was still falling at the longest usable τ (the record is too short, "
        f"or the noise has no flicker floor), so B is at most that value. Mean over instances: "
        f"N = {format_number(allan.get('angle_random_walk.mean'))} rad/√s, "
        f"B ≤ {format_number(allan.get('bias_instability.mean'))} rad/s."
        + (
            f" The curve of instance {allan['reference_instance']} matches `allantools.oadev` to a relative "
            f"{format_number(check, 2)}."
            if check is not None
            else ""
        ),
        "",
        markdown_table(
            ["instance", "samples", "ARW [rad/√s]", "ARW [°/√h]", "B [rad/s]", "B [°/h]", "τ of B [s]", "B is"],
            rows,
        ),
    ]


def _report(
    bag: GyroBag,
    offline: Mapping[str, Any],
    online: Mapping[str, Any] | None,
    comparison: Mapping[str, Any],
    allan_axes: Mapping[str, Mapping[str, Any]],
    result: AnalysisResult,
    reference: int,
    time_response_s: float,
) -> str:
    closed = " (not closed cleanly: read to its last complete chunk)" if bag.truncated else ""
    lines = ["# gyro_emu analysis", "", f"Bag: `{bag.path}`{closed}", ""]
    run = bag.records.get("gyro_sim/run", {})
    lines.append(
        f"{len(bag.instances)} instances"
        + (f" of model {run['model']}, seed {run['seed']}" if "model" in run and "seed" in run else "")
        + f"; {sum(n for _, n in bag.topics.values())} messages on {len(bag.topics)} topics; "
        f"{len(bag.records)} metadata records ({', '.join(sorted(bag.records)[:4])}"
        f"{', …' if len(bag.records) > 4 else ''})."
    )
    lines += ["", "## Plots", ""]
    for name, path in result.plots.items():
        lines.append(f"- [`{path.name}`]({path.name}): {_caption(name)}")
    lines += ["", "## Online (UQ node) vs recomputed from the bag", ""]
    if online is None:
        lines.append("The bag holds no final summary of the UQ node (record `gyro_uq/summary`): nothing to compare.")
    else:
        rows = []
        for channel, entry in comparison.items():
            worst = max(v for k, v in entry.items() if not k.endswith(("compared", "only_one_side")))
            rows.append(
                [
                    channel,
                    entry["instances.compared"],
                    entry["ensemble.compared"],
                    entry["instances.only_one_side"] + entry["ensemble.only_one_side"],
                    worst,
                ]
            )
        lines += [
            "The UQ node's final statistics (stored in the bag) against the same statistics recomputed here from the "
            "recorded messages: largest absolute difference over every per-instance and per-time number.",
            "",
            markdown_table(["channel", "instances", "sample times", "only on one side", "largest difference"], rows),
        ]
    lines += ["", "## Allan deviation", ""]
    triad = len(allan_axes) > 1
    for axis, allan in allan_axes.items():
        if triad:
            lines += [f"### {axis} axis", ""] if axis == "x" else ["", f"### {axis} axis", ""]
        lines += _allan_section(allan, f"the {axis} component of " if triad else "")
    lines += ["", "## Drive and sense time response", ""]
    if result.time_response:
        tr = result.time_response
        lines.append(
            f"The emulator publishes rates, not carriers. `time_response.png` is the physics core re-run offline "
            f"for instance {tr['instance']} ({tr['model']}) with its true parameters from the bag's metadata records, "
            f"for the first {time_response_s:g} s at carrier resolution (step {tr['step_s'] * 1e9:.0f} ns, "
            f"{tr['decimation']} steps per output sample), with the recorded true rate held over each output "
            f"period as input. Its white noise is its own draw, not the emulator's."
        )
    else:
        lines.append(f"No true parameters of instance {reference} in the bag: no carrier re-run.")
    recomputed = summary_markdown(offline, title="Statistics recomputed from the bag")
    # One level down: the recomputed summary is a section of this report.
    lines += ["", "\n".join("#" + line if line.startswith("#") else line for line in recomputed.splitlines())]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------- CLI


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gyro_analyze", description="Plots and a report from a gyro_emu MCAP bag.")
    parser.add_argument("bag", type=Path, help="bag folder or .mcap file")
    parser.add_argument("-o", "--out", type=Path, help="output folder (default: <bag>_analysis next to the bag)")
    parser.add_argument("--instance", type=int, help="instance of the single-instance plots (default: the first)")
    parser.add_argument(
        "--time-response",
        type=float,
        default=0.1,
        metavar="S",
        help="length of the carrier-resolution re-run in s (%(default)s)",
    )
    parser.add_argument("--no-plots", action="store_true", help="numbers and report only")
    parser.add_argument(
        "--axes",
        choices=AXES_CHOICES,
        help="z: single-axis gyros; xyz: triads, statistics and Allan deviation per axis (default: from the bag)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``gyro_analyze``."""
    parser = _parser()
    args = parser.parse_args(argv)
    if not args.bag.exists():
        parser.error(f"bag {str(args.bag)!r} does not exist")
    if not args.time_response > 0:
        parser.error(f"--time-response must be > 0, got {args.time_response}")
    out = args.out if args.out is not None else args.bag.with_name(args.bag.stem + "_analysis")
    try:
        result = analyze(
            args.bag,
            out,
            instance=args.instance,
            time_response_s=args.time_response,
            plots=not args.no_plots,
            axes=args.axes,
        )
    except (BagError, ValueError) as error:
        parser.error(str(error))
    print(f"gyro_analyze: report {result.report}")
    for path in result.plots.values():
        print(f"gyro_analyze: plot   {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
