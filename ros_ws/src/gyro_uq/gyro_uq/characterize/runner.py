"""The whole characterisation of one part: every procedure, the datasheet figures, the files and plots.

The procedures run on instance ranges of the population (:mod:`gyro_uq.characterize.ranges`), in process
or on Dask (:class:`gyro_uq.parallel.ClusterSettings`); the datasheet rows are built here from the merged
per-device results, so a seed gives the same rows, to the last bit, however the devices were split.
:func:`characterize_device` runs the procedures on one :class:`~gyro_uq.characterize.bench_device.BenchDevice`
instead (the live bench's node), skipping those whose stimulus the device cannot take.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from gyro_sim.device import Device
from gyro_sim.device.units import G0
from gyro_uq.characterize.acceleration import AXES, AccelerationResult, plot_acceleration, run_acceleration
from gyro_uq.characterize.allan_deviation import AllanResult, check_record, plot_allan, run_allan
from gyro_uq.characterize.bandwidth import BandwidthResult, plot_bandwidth, run_bandwidth
from gyro_uq.characterize.bench_device import BenchDevice
from gyro_uq.characterize.bias import BiasResult, plot_bias, run_bias
from gyro_uq.characterize.cross_axis import (
    CrossAxisResult,
    cross_axis_bound,
    plot_cross_axis,
    random_misalignment,
    run_cross_axis,
)
from gyro_uq.characterize.datasheet import write_datasheet_json, write_datasheet_markdown, write_kalibr
from gyro_uq.characterize.device_under_test import DeviceUnderTest
from gyro_uq.characterize.errors import CharacterizationError
from gyro_uq.characterize.figures import Figure, FigureSummary, not_measured, summarize
from gyro_uq.characterize.ranges import measure_population
from gyro_uq.characterize.scale_factor import ScaleFactorResult, plot_scale_factor, run_scale_factor
from gyro_uq.characterize.settings import FULL, QUICK, Settings
from gyro_uq.characterize.temperature import TemperatureResult, plot_temperature, run_temperature
from gyro_uq.parallel import ClusterSettings, RangeExecutor

__all__ = [
    "COMPOSITION",
    "FULL",
    "QUICK",
    "STIMULUS_FIGURES",
    "Characterization",
    "Settings",
    "characterize",
    "characterize_device",
    "cross_axis_figures",
    "cross_axis_matrices",
    "write_outputs",
]

COMPOSITION = (
    "The part as the node emulates it (gyro_sim.core.part.GyroPart): resonator physics with white noise N, "
    "the IEEE 952 terms, temperature and g terms added to the rate the resonator feels, demodulation, "
    "then clipping and the LSB; the thesis' exponential drift is off. The cross-axis test builds the same "
    "part as triads (axes xyz: M·ω into the three axes, M = I + E the drawn misalignment matrix)."
)
_DEG = 180.0 / math.pi
STIMULUS_FIGURES: Mapping[str, tuple[str, ...]] = {
    "turn_on_seed": ("turn_on_repeatability",),
    "acceleration": tuple(f"g_sensitivity_{axis}" for axis in AXES),
    "temperature": ("bias_temperature_coefficient", "scale_factor_temperature_coefficient"),
    "triad": ("cross_axis_sensitivity", "cross_axis_rms"),
}
"""The datasheet figures that need each stimulus of :data:`~gyro_uq.characterize.bench_device.STIMULI`."""


@dataclasses.dataclass(frozen=True)
class Characterization:
    """Every procedure's result and the datasheet rows.

    ``acceleration`` and ``temperature`` are None, and ``bias`` has no starts, where the device could not be
    given that stimulus; ``unmeasured`` maps each such stimulus to the reason (the rows say "not measured").
    ``mode`` is ``offline`` or ``live``; ``composition`` says what was measured; ``context`` holds what
    identifies a live run (node, namespace, its parameters) for the datasheet header.
    """

    device: Device
    devices: int
    seed: int
    settings: Settings
    allan: AllanResult
    scale_factor: ScaleFactorResult
    bias: BiasResult
    bandwidth: BandwidthResult
    acceleration: AccelerationResult | None
    temperature: TemperatureResult | None
    cross_axis: CrossAxisResult | None
    rows: list[FigureSummary]
    mode: str = "offline"
    composition: str = COMPOSITION
    unmeasured: Mapping[str, str] = dataclasses.field(default_factory=dict)
    context: Mapping[str, Any] = dataclasses.field(default_factory=dict)


def characterize(
    device: Device,
    devices: int = 1,
    seed: int = 0,
    settings: Settings = FULL,
    progress: Callable[[int], object] | None = None,
    *,
    cluster: ClusterSettings | None = None,
    say: Callable[[str], object] | None = None,
) -> Characterization:
    """Run every procedure on N devices of ``device`` and build the datasheet rows.

    Parameters
    ----------
    device : Device
        The part.
    devices : int
        Number of devices N (instances 0 … N − 1 of ``seed``), >= 1.
    seed : int
        Population seed, >= 0.
    settings : Settings
        Record lengths and table sizes (:data:`FULL`, :data:`QUICK`).
    progress : callable, optional
        Called with device-samples done (output samples × devices), about
        ``settings.samples(output_rate, 0.2) · N`` in all.
    cluster : ClusterSettings, optional
        Where the instance ranges run: in process (default, one range), a LocalCluster or an existing
        Dask scheduler. It never changes a result.
    say : callable, optional
        Where a cluster's address and dashboard are reported (default: stderr).
    """
    if int(devices) != devices or devices < 1:
        raise CharacterizationError(f"devices={devices!r}; allowed: a whole number >= 1")
    check_record(settings.allan_duration, settings.tau_max or settings.allan_duration / 3.0)
    with RangeExecutor(cluster, say=say) as executor:
        m = measure_population(executor, device, int(devices), seed, settings, progress)
    allan, table, sweep, bias = m.allan, m.scale_factor, m.bandwidth, m.bias
    tumble, thermal, cross = m.acceleration, m.temperature, m.cross_axis
    figures = _figures(device, allan, table, bias, sweep, tumble, thermal, settings.turn_on_starts)
    rows = [summarize(f) for f in figures + cross_axis_figures(device, cross)]
    return Characterization(device, devices, seed, settings, allan, table, bias, sweep, tumble, thermal, cross, rows)


def characterize_device(
    dut: BenchDevice,
    settings: Settings = FULL,
    *,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
    mode: str = "offline",
    composition: str = COMPOSITION,
    context: Mapping[str, Any] | None = None,
) -> Characterization:
    """Run every procedure the device can be given on ``dut`` (one range, in process) and build the rows.

    A stimulus in ``dut.unavailable`` skips its procedure (the turn-on starts, the tumble, the temperature
    steps, the cross-axis test on triads); its figures are rows with status "not measured" and the reason,
    never values. The cross-axis test builds the offline part as triads, so only a :class:`DeviceUnderTest`
    takes it. The sweep's refinement bracket is these devices' own (no population to decide it).
    """
    check_record(settings.allan_duration, settings.tau_max or settings.allan_duration / 3.0)
    unmeasured = dict(dut.unavailable)
    if "triad" not in unmeasured and not isinstance(dut, DeviceUnderTest):
        unmeasured["triad"] = "not measured: the cross-axis test builds the part as triads (the offline bench)"
    allan = run_allan(dut, settings.allan_duration, settings.tau_max, progress=progress)
    table = run_scale_factor(dut, settings.table_points, settings.table_dwell, progress=progress)
    sweep = run_bandwidth(dut, settings.sweep_points, progress=progress)
    starts = 0 if "turn_on_seed" in unmeasured else settings.turn_on_starts
    bias = run_bias(dut, settings.bias_duration, starts, settings.turn_on_duration, progress=progress)
    tumble = None if "acceleration" in unmeasured else run_acceleration(dut, settings.tumble_dwell, progress=progress)
    thermal = (
        None
        if "temperature" in unmeasured
        else run_temperature(dut, settings.temperature_steps, settings.temperature_dwell, progress=progress)
    )
    cross = (
        run_cross_axis(dut, settings.cross_axis_dwell, progress=progress)
        if isinstance(dut, DeviceUnderTest) and "triad" not in unmeasured
        else None
    )
    reasons = {
        key: unmeasured[stimulus]
        for stimulus, keys in STIMULUS_FIGURES.items()
        if stimulus in unmeasured
        for key in keys
    }
    figures = _figures(dut.device, allan, table, bias, sweep, tumble, thermal, settings.turn_on_starts)
    figures += cross_axis_figures(dut.device, cross)
    rows = [not_measured(f, reasons[f.key]) if f.key in reasons else summarize(f) for f in figures]
    return Characterization(
        dut.device,
        int(allan.adev.shape[0]),
        seed,
        settings,
        allan,
        table,
        bias,
        sweep,
        tumble,
        thermal,
        cross,
        rows,
        mode,
        composition,
        unmeasured,
        dict(context or {}),
    )


def _figures(
    device: Device,
    allan: AllanResult,
    table: ScaleFactorResult,
    bias: BiasResult,
    sweep: BandwidthResult,
    tumble: AccelerationResult | None,
    thermal: TemperatureResult | None,
    starts: int,
) -> list[Figure]:
    # A procedure not run (its stimulus unavailable) leaves NaN values: their rows become "not measured".
    p = device.error_parameters
    nan = np.full(allan.adev.shape[0], np.nan)
    arw_scale, deg_h = _DEG * 60.0, _DEG * 3600.0
    n, b, k = allan.angle_random_walk, allan.bias_instability, allan.rate_random_walk
    figures = [
        Figure(
            "angle_random_walk",
            "angle random walk N (τ = 1 s)",
            "°/√h",
            arw_scale,
            device.drift_noise["rate_noise_density"],
            n.value,
            n.half_width,
            0.03,
        ),
        Figure(
            "bias_instability",
            "bias instability B (floor/0.664)",
            "°/h",
            deg_h,
            p["bias_instability"],
            b.value,
            b.half_width,
            0.10,
            note=f"floor at τ ≈ {np.median(allan.floor_tau):.3g} s",
        ),
        Figure(
            "rate_random_walk",
            "rate random walk K (τ = 3 s)",
            "°/h/√h",
            deg_h * 60.0,
            p["rate_random_walk"],
            k.value,
            k.half_width,
            0.10,
        ),
    ]
    for key, channel, spec in (("", table.calibrated, 0.0), ("raw_", table.raw, None)):
        name = "raw channel" if key else "calibrated"
        figures += [
            Figure(
                f"{key}scale_factor_error",
                f"scale-factor error ({name})",
                "ppm",
                1e6,
                spec,
                channel.scale_factor - 1.0,
                channel.scale_factor_half_width,
                None,
                10e-6 if spec == 0.0 else 0.0,
                note="no scale-factor error in the model at T₀" if spec == 0.0 else "",
            ),
            Figure(
                f"{key}nonlinearity",
                f"nonlinearity ({name}, best-fit line)",
                "ppm FS",
                1.0,
                None,
                channel.nonlinearity_ppm,
                np.zeros_like(channel.nonlinearity_ppm),
            ),
            Figure(
                f"{key}asymmetry",
                f"scale-factor asymmetry ({name})",
                "ppm",
                1.0,
                None,
                channel.asymmetry_ppm,
                np.zeros_like(channel.asymmetry_ppm),
            ),
        ]
    figures += [
        Figure("in_run_bias", "in-run bias", "°/h", deg_h, None, bias.in_run_bias, bias.in_run_half_width),
        Figure(
            "turn_on_repeatability",
            f"turn-on repeatability ({bias.start_means.shape[1] or starts} starts)",
            "°/s",
            _DEG,
            p["turn_on_bias_stddev"],
            bias.repeatability,
            np.maximum(bias.repeatability_high - bias.repeatability, bias.repeatability - bias.repeatability_low),
            0.20,
        ),
        Figure(
            "bandwidth",
            "−3 dB bandwidth",
            "Hz",
            1.0,
            float(np.mean(sweep.model_bandwidth)),
            sweep.bandwidth,
            np.zeros_like(sweep.bandwidth),
            0.02,
            note="specified: the model's rate_response",
        ),
        Figure(
            "group_delay",
            "group delay (low frequency)",
            "ms",
            1e3,
            float(np.mean(sweep.model_group_delay)),
            sweep.group_delay,
            np.zeros_like(sweep.group_delay),
            0.02,
            note="specified: rate_response",
        ),
    ]
    per_g = _DEG * G0
    for axis, name in enumerate(AXES):
        figures.append(
            Figure(
                f"g_sensitivity_{name}",
                f"g-sensitivity {name}",
                "°/s/g",
                per_g,
                p[f"g_sensitivity_{name}"],
                nan if tumble is None else tumble.sensitivity[:, axis],
                nan if tumble is None else tumble.half_width[:, axis],
                0.10,
            )
        )
    figures += [
        Figure(
            "bias_temperature_coefficient",
            "bias temperature coefficient",
            "°/s/K",
            _DEG,
            p["bias_temperature_coefficient"],
            nan if thermal is None else thermal.bias_coefficient,
            nan if thermal is None else thermal.bias_coefficient_half_width,
            0.10,
        ),
        Figure(
            "scale_factor_temperature_coefficient",
            "scale-factor temperature coefficient",
            "ppm/K",
            1e6,
            p["scale_factor_temperature_coefficient"],
            nan if thermal is None else thermal.scale_factor_coefficient,
            nan if thermal is None else thermal.scale_factor_coefficient_half_width,
            0.10,
            1e-6,
        ),
    ]
    return figures


def cross_axis_figures(device: Device, cross: CrossAxisResult | None) -> list[Figure]:
    """The triads' datasheet rows: the largest cross-axis sensitivity against the part's envelope, and the RMS.

    ``cross`` None (the test not run): the same rows with NaN values, which the runner reports "not measured".

    - largest |C[b, a]| over the six pairs per device [%], "at most" the part's 3σ envelope
      (:func:`~gyro_uq.characterize.cross_axis.cross_axis_bound`; "report" for a part without misalignment);
    - RMS over the six pairs of the drawn misalignment (C with the device file's systematic matrix taken
      out: :func:`~gyro_uq.characterize.cross_axis.random_misalignment`) per device [mrad: small angles],
      beside ``misalignment_stddev`` (report: the RMS of six draws scatters by 29 % per device and its
      mean is 0.96 σ; the note gives √(mean square) over all devices).
    """
    bound = cross_axis_bound(device)
    if cross is None:
        nan = np.full(1, np.nan)
        largest, largest_half, rms, pooled = nan, nan, nan, math.nan
    else:
        largest, largest_half = cross.largest
        random = random_misalignment(cross, device)
        rms = np.sqrt(np.mean(random**2, axis=1))
        pooled = math.sqrt(float(np.mean(random**2)))
    return [
        Figure(
            "cross_axis_sensitivity",
            "cross-axis sensitivity (max over axis pairs)",
            "%",
            100.0,
            bound,
            largest,
            largest_half,
            note="bound: the misalignment's 3σ envelope" if bound else "no misalignment in the device file",
            comparison="at_most",
        ),
        Figure(
            "cross_axis_rms",
            "misalignment RMS (off-diagonal, drawn part)",
            "mrad",
            1e3,
            device.misalignment_stddev,
            rms,
            np.zeros_like(rms),
            note=f"specified: misalignment_stddev; √(mean square) over devices {pooled * 1e3:.4g} mrad",
        ),
    ]


def cross_axis_matrices(cross: CrossAxisResult) -> dict[str, object]:
    """The cross-axis test's per-device matrices for datasheet.json (index [device][b][a], SI)."""
    return {
        "index": "[device][b][a]: output axis b (x, y, z), rotation axis a",
        "input_rate": cross.input_rate,
        "input_rate_unit": "rad/s",
        "response": cross.response.tolist(),
        "response_half_width": cross.response_half_width.tolist(),
        "sensitivity": cross.sensitivity.tolist(),
        "sensitivity_half_width": cross.sensitivity_half_width.tolist(),
        "even_response": cross.even_response.tolist(),
        "even_response_unit": "rad/s",
        "rest": cross.rest.tolist(),
        "rest_unit": "rad/s",
    }


def write_outputs(
    result: Characterization,
    out: Path,
    *,
    rostopic: str = "/imu/data",
    mode: str | None = None,
    plots: bool = True,
) -> None:
    """datasheet.md, datasheet.json, imu.yaml and (unless ``plots`` is False) the PNG plots into ``out``.

    ``mode`` overrides the result's (``offline`` or ``live``) in the header. A procedure that was not run has
    no plot. The plots take most of the time of a short run (about 9 s for the six on a loaded 2-core machine;
    cross_axis.png is the seventh).
    """
    out.mkdir(parents=True, exist_ok=True)
    device = result.device
    header = {
        "device": device.name,
        "model": device.model,
        "devices": result.devices,
        "seed": result.seed,
        "mode": result.mode if mode is None else mode,
        "output_rate": device.output_rate,
        "settings": dataclasses.asdict(result.settings),
        "composition": result.composition,
    }
    if result.unmeasured:
        header["not_measured"] = dict(result.unmeasured)
    if result.context:
        header["context"] = dict(result.context)
    write_datasheet_markdown(out / "datasheet.md", header, result.rows)
    matrices = None if result.cross_axis is None else {"cross_axis": cross_axis_matrices(result.cross_axis)}
    write_datasheet_json(out / "datasheet.json", header, result.rows, matrices)
    write_kalibr(
        out / "imu.yaml",
        float(np.mean(result.allan.angle_random_walk.value)),
        float(np.mean(result.allan.rate_random_walk.value)),
        device.output_rate,
        rostopic,
    )
    if not plots:
        return
    plot_allan(result.allan, device, out / "allan_deviation.png")
    plot_scale_factor(result.scale_factor, device.name, out / "scale_factor.png")
    if result.bias.start_means.shape[1]:
        plot_bias(result.bias, device.name, out / "bias.png")
    plot_bandwidth(result.bandwidth, device.name, out / "bandwidth.png")
    if result.acceleration is not None:
        plot_acceleration(result.acceleration, device.name, out / "acceleration.png")
    if result.temperature is not None:
        plot_temperature(result.temperature, device.name, out / "temperature.png")
    if result.cross_axis is not None:
        plot_cross_axis(result.cross_axis, device, out / "cross_axis.png")
