"""The bench over instance ranges of a population: one task per range, in process or on Dask, merged in order.

Device i of a seed is the same device, with the same noise keys, whatever range it is measured in
(``DeviceUnderTest(first_instance=...)``, :meth:`gyro_sim.core.population.Population.draw`), and every
procedure's result is per device, computed from that device's own record (the fits row by row:
:mod:`gyro_uq.characterize.row_fits`). So a task runs every procedure on its range and returns its
:class:`Measurements` (per-device arrays and the procedures' shared axes; never a time series), the
executor hands them back in range order (:class:`gyro_uq.parallel.RangeExecutor`), and
:func:`merge_measurements` concatenates them: the same arrays, to the last bit, as one range of the whole
population, whatever the chunk size and the workers.

The one population-wide decision inside a procedure, the sine sweep's refinement bracket (the devices'
median gain: :func:`~gyro_uq.characterize.bandwidth.refinement_bracket`), is taken here over all devices
after the tasks; a range that chose another bracket on its own devices (a median on the other side of
1/√2 at one sweep point, or no crossing in its own devices) is measured again with the population's.
Everything across devices that is not a decision (population means, medians, spreads) is left to the
datasheet rows, built from the merged arrays.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from gyro_sim.device import Device
from gyro_uq.characterize.acceleration import AccelerationResult, run_acceleration
from gyro_uq.characterize.allan_deviation import AllanResult, run_allan
from gyro_uq.characterize.bandwidth import BandwidthResult, refinement_bracket, run_bandwidth
from gyro_uq.characterize.bias import BiasResult, run_bias
from gyro_uq.characterize.cross_axis import CrossAxisResult, run_cross_axis
from gyro_uq.characterize.device_under_test import DeviceUnderTest
from gyro_uq.characterize.scale_factor import ScaleFactorResult, run_scale_factor
from gyro_uq.characterize.settings import Settings
from gyro_uq.characterize.temperature import TemperatureResult, run_temperature
from gyro_uq.parallel import InstanceRange, RangeExecutor, Task

__all__ = ["Measurements", "measure_population", "measure_range", "merge_measurements"]

_SETTLE = 0.2  # s per step in the progress estimate (Settings.samples)

# Fields that are the same for every device of a run (axes of the procedures, record facts); every other
# array field has the devices along its first axis.
_SHARED: dict[type, frozenset[str]] = {
    AllanResult: frozenset({"taus", "fit_tau_min", "duration", "sample_rate"}),
    ScaleFactorResult: frozenset({"input_rate", "full_scale"}),
    BandwidthResult: frozenset({"frequency", "sweep_frequency", "bracket"}),
    TemperatureResult: frozenset({"temperature"}),
    CrossAxisResult: frozenset({"input_rate"}),
}


@dataclasses.dataclass(frozen=True)
class Measurements:
    """Every procedure's result for a range of devices (in the order the bench runs them)."""

    allan: AllanResult
    scale_factor: ScaleFactorResult
    bandwidth: BandwidthResult
    bias: BiasResult
    acceleration: AccelerationResult
    temperature: TemperatureResult
    cross_axis: CrossAxisResult


def measure_range(
    device: Device,
    devices: InstanceRange,
    seed: int,
    settings: Settings,
    bracket: int | None = None,
    *,
    progress: Callable[[int], object] | None = None,
) -> Measurements:
    """Every procedure on devices ``devices.start … devices.stop − 1`` of ``seed`` (one task).

    Parameters
    ----------
    device : Device
        The part.
    devices : InstanceRange
        The devices of the population measured here.
    seed : int
        Population seed, >= 0.
    settings : Settings
        Record lengths and table sizes.
    bracket : int, optional
        The sine sweep's refinement bracket the population decided; None: these devices' own choice.
    progress : callable, optional
        Called with device-samples (output samples × devices here) after each chunk of a record.

    BLAS runs on one thread here, so that a task computes the same numbers in the driver's process and
    on a single-threaded Dask worker.
    """

    def device_samples(samples: int) -> None:
        if progress is not None:
            progress(samples * devices.count)

    tick = None if progress is None else device_samples
    with threadpool_limits(1, user_api="blas"):
        dut = DeviceUnderTest(device, devices.count, seed, first_instance=devices.start)
        allan = run_allan(dut, settings.allan_duration, settings.tau_max, progress=tick)
        table = run_scale_factor(dut, settings.table_points, settings.table_dwell, progress=tick)
        sweep = run_bandwidth(dut, settings.sweep_points, bracket=bracket, provisional=True, progress=tick)
        bias = run_bias(dut, settings.bias_duration, settings.turn_on_starts, settings.turn_on_duration, progress=tick)
        tumble = run_acceleration(dut, settings.tumble_dwell, progress=tick)
        thermal = run_temperature(dut, settings.temperature_steps, settings.temperature_dwell, progress=tick)
        cross = run_cross_axis(dut, settings.cross_axis_dwell, progress=tick)
    return Measurements(allan, table, sweep, bias, tumble, thermal, cross)


def measure_population(
    executor: RangeExecutor,
    device: Device,
    devices: int,
    seed: int,
    settings: Settings,
    progress: Callable[[int], object] | None = None,
) -> Measurements:
    """Every procedure on devices 0 … ``devices`` − 1, in the executor's instance ranges, merged.

    ``progress`` gets device-samples; its total is about ``settings.samples(output_rate, 0.2) · devices``
    (in process it moves within each task, on a cluster when a task finishes).
    """
    ranges = executor.ranges(devices)
    per_device = settings.samples(device.output_rate, _SETTLE)
    tasks = [
        Task(measure_range, (device, r, seed, settings, None), weight=per_device * r.count, fine_progress=True)
        for r in ranges
    ]
    parts = executor.run(tasks, progress)
    sweeps = [p.bandwidth for p in parts]
    # The population's bracket, from every device's gain, as one range of all devices would take it (and
    # with its error where the median does not cross −3 dB inside the sweep).
    bracket = refinement_bracket(sweeps[0].sweep_frequency, np.concatenate([s.sweep_magnitude for s in sweeps]))
    again = [i for i, s in enumerate(sweeps) if s.bracket != bracket]
    if again:
        redo = [Task(measure_range, (device, ranges[i], seed, settings, bracket), weight=0) for i in again]
        for i, part in zip(again, executor.run(redo), strict=True):
            parts[i] = part
    return merge_measurements(parts, ranges)


def merge_measurements(parts: Sequence[Measurements], ranges: Sequence[InstanceRange]) -> Measurements:
    """The measurements of consecutive ranges, in range order, as those of all their devices.

    Per-device arrays are concatenated along the device axis; the shared fields (sweep and τ axes, record
    facts) must agree to the last bit between the parts, or RuntimeError names the field.
    """
    if not parts or len(parts) != len(ranges):
        raise ValueError(f"{len(parts)} parts for {len(ranges)} ranges; need one part per range, at least one")
    for before, after in itertools.pairwise(ranges):
        if after.start != before.stop:
            raise ValueError(f"ranges [{before.start}, {before.stop}) and [{after.start}, {after.stop}) do not follow")
    merged: Measurements = _merge(list(parts), [r.count for r in ranges], "measurements")
    return merged


def _merge(parts: list[Any], counts: list[int], where: str) -> Any:
    first = parts[0]
    shared = _SHARED.get(type(first), frozenset())
    values: dict[str, Any] = {}
    for field in dataclasses.fields(first):
        items = [getattr(p, field.name) for p in parts]
        name = f"{where}.{field.name}"
        if field.name in shared:
            reference = np.asarray(items[0])
            for item in items[1:]:
                other = np.asarray(item)
                if other.shape != reference.shape or other.tobytes() != reference.tobytes():
                    raise RuntimeError(f"{name} differs between instance ranges; a shared axis must be one")
            values[field.name] = items[0]
        elif dataclasses.is_dataclass(items[0]) and not isinstance(items[0], type):
            values[field.name] = _merge(items, counts, name)
        else:
            for item, count in zip(items, counts, strict=True):
                if np.ndim(item) == 0 or np.shape(item)[0] != count:
                    raise RuntimeError(f"{name} has shape {np.shape(item)} for {count} devices; not per device")
            values[field.name] = np.concatenate(items, axis=0)
    return type(first)(**values)
