"""The bench (gyro_characterize) on dask.distributed: the same datasheet, to the last bit, however it is split.

One LocalCluster of two single-threaded worker processes (127.0.0.1) serves the module; the bench reaches
it through ``--scheduler``/``ClusterSettings(scheduler=...)`` (the existing-cluster path), and the fixture
itself is the LocalCluster path of ``--workers 2``. The reference of every comparison is one range of the
whole population in this process, the bench as it ran before it was split. Equality is of the bytes of
datasheet.json/.md and imu.yaml, or of every array's bytes; each test says what defect it catches.

Settings: ``--quick --allan-duration 30`` (the shortest static record the Allan check accepts with the
default τ range: 13 octave points from 0.1 s to 10 s), 3 devices, so ranges of 1 and 2 are uneven; the
cross-axis dwell 2 s, and the device adis16495 with a triad misalignment of 2 mrad.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gyro_uq.characterize import ranges as ranges_module
from gyro_uq.characterize.bandwidth import refinement_bracket
from gyro_uq.characterize.cli import main
from gyro_uq.characterize.device_under_test import load_bench_device
from gyro_uq.characterize.errors import CharacterizationError
from gyro_uq.characterize.ranges import measure_population, measure_range, merge_measurements
from gyro_uq.characterize.runner import QUICK, characterize, write_outputs
from gyro_uq.parallel import ClusterSettings, InstanceRange, RangeExecutor

# With a triad misalignment, so that the cross-axis test's per-device matrices are draws that a range
# drawing the wrong devices would change (the preset has none).
DEVICE = dataclasses.replace(load_bench_device("adis16495"), misalignment_stddev=0.002)
SETTINGS = dataclasses.replace(QUICK, allan_duration=30.0, cross_axis_dwell=2.0)
SEED = 4
# The procedures' smallest tables and records, for the tests that measure ranges one by one.
TINY = dataclasses.replace(
    SETTINGS,
    table_points=5,
    table_dwell=1.0,
    sweep_points=5,
    bias_duration=20.0,
    turn_on_starts=3,
    turn_on_duration=2.0,
    tumble_dwell=2.0,
    temperature_dwell=1.0,
    cross_axis_dwell=1.0,
)
FILES = ("datasheet.json", "datasheet.md", "imu.yaml")


@pytest.fixture(scope="module")
def cluster() -> Iterator[RangeExecutor]:
    messages: list[str] = []
    with RangeExecutor(ClusterSettings(workers=2), say=messages.append) as executor:
        assert executor.threads == 2
        assert "127.0.0.1" in messages[0] and "dashboard" in messages[0]
        yield executor


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    """One process, one range of all devices: the bench's outputs before any split."""
    folder = tmp_path_factory.mktemp("one")
    write_outputs(characterize(DEVICE, 3, SEED, SETTINGS), folder, plots=False)
    return {name: (folder / name).read_bytes() for name in FILES}


def _arrays(obj: Any, prefix: str = "") -> dict[str, bytes]:
    found: dict[str, bytes] = {}
    for field in dataclasses.fields(obj):
        value = getattr(obj, field.name)
        if dataclasses.is_dataclass(value):
            found.update(_arrays(value, f"{prefix}{field.name}."))
        else:
            found[prefix + field.name] = np.asarray(value).tobytes()
    return found


def test_datasheet_identical_in_one_process_in_chunks_and_on_the_cluster(
    cluster: RangeExecutor, reference: dict[str, bytes], tmp_path: Path
) -> None:
    """datasheet.json, .md and imu.yaml: same bytes in one range, in ranges of 2 + 1 here, ranges of 1 on Dask.

    Power: with the earlier multi-device least squares (np.linalg.lstsq of all devices at once, whose
    OpenBLAS kernels round with the number of columns) the scale factor, nonlinearity and bandwidth of a
    device changed in the 15th digit with the devices beside it, which fails here; so do rows merged in
    completion order (the three devices have different values) and a range drawing devices 0.. again.
    """
    address = cluster.client.scheduler.address
    runs = {
        "chunks": ClusterSettings(task_instances=2),
        "cluster": ClusterSettings(scheduler=address, task_instances=1),
    }
    for name, settings in runs.items():
        write_outputs(characterize(DEVICE, 3, SEED, SETTINGS, cluster=settings, say=lambda _: None), tmp_path / name)
        for file in FILES:
            assert (tmp_path / name / file).read_bytes() == reference[file], f"{name}: {file} differs"
    assert b'"devices": 3' in reference["datasheet.json"]


def test_population_bracket_replaces_a_range_choice(monkeypatch: pytest.MonkeyPatch) -> None:
    """A range whose own sweep bracket differs from the population's is measured again with the population's.

    The population's decision is forced to another bracket than the ranges take; the merge must then equal
    one range of all devices measured with that bracket, every array to the last bit. Power: without the
    rerun the merged bracket and refined frequencies are the ranges' own, and a rerun put back at the wrong
    index swaps the devices. Shared axes that differ between parts are refused by name, and a part holds
    no time series (the Allan record alone is 3000 block means, 24 kB, per device).
    """
    halves = [InstanceRange(0, 1), InstanceRange(1, 2)]
    parts = [measure_range(DEVICE, r, SEED, TINY) for r in halves]
    own = parts[0].bandwidth.bracket
    assert parts[1].bandwidth.bracket == own
    assert len(pickle.dumps(parts[0])) < 24_000
    other = dataclasses.replace(parts[1], bandwidth=dataclasses.replace(parts[1].bandwidth, bracket=own + 1))
    with pytest.raises(RuntimeError, match=r"measurements\.bandwidth\.bracket differs"):
        merge_measurements([parts[0], other], halves)
    forced = own + 1 if own + 1 < TINY.sweep_points else own - 1
    monkeypatch.setattr(ranges_module, "refinement_bracket", lambda *args, **kwargs: forced)
    merged = measure_population(RangeExecutor(ClusterSettings(task_instances=1)), DEVICE, 2, SEED, TINY)
    whole = measure_range(DEVICE, InstanceRange(0, 2), SEED, TINY, bracket=forced)
    assert merged.bandwidth.bracket == forced
    assert _arrays(merged) == _arrays(whole)


def test_worker_killed_mid_run_costs_only_its_tasks(
    cluster: RangeExecutor, reference: dict[str, bytes], tmp_path: Path
) -> None:
    """A worker killed (SIGKILL, by the PID the cluster reports) after the first task: still the same bytes.

    Three ranges of one device, the kill after the first finished, of a worker running one of the other
    two: that task reruns on the other worker and finishes out of order, which a merge in completion order
    would put in the wrong row.
    """
    settings = ClusterSettings(scheduler=cluster.client.scheduler.address, task_instances=1)
    pids = cluster.worker_pids()
    finished: list[int] = []
    victims: list[int] = []

    def on_done(amount: int) -> None:
        finished.append(amount)
        if len(finished) == 1:
            # A worker that holds a running task (two tasks are left for two workers), so the kill costs one.
            busy = sorted(address for address, keys in cluster.client.processing().items() if keys)
            victims.append(pids[busy[0]])
            os.kill(victims[0], signal.SIGKILL)  # by the PID the cluster reported, never by name

    result = characterize(DEVICE, 3, SEED, SETTINGS, progress=on_done, cluster=settings, say=lambda _: None)
    write_outputs(result, tmp_path, plots=False)
    assert len(finished) == 3  # every task counted once
    for file in FILES:
        assert (tmp_path / file).read_bytes() == reference[file], file
    cluster.client.wait_for_workers(2, timeout=60)
    assert victims[0] not in cluster.worker_pids().values(), "the killed worker is still listed"


def test_task_error_is_the_one_process_error_and_bad_cluster_options_exit_2(
    cluster: RangeExecutor, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A bad value found in a task (--seed -1, checked by DeviceUnderTest) and bad cluster options: exit 2.

    The task's error on Dask must print the same line as in one process; an unreachable scheduler
    (the discard port of 127.0.0.1: nothing listens, nothing leaves the machine) and --workers with
    --scheduler are refused with exit 2, naming the address or both options.
    """
    common = ["--device", "adis16495", "--quick", "--allan-duration", "30", "--no-progress", "--out", str(tmp_path)]
    address = cluster.client.scheduler.address
    assert main([*common, "--seed", "-1", "--scheduler", address, "--task-instances", "1"]) == 2
    remote = capsys.readouterr().err
    assert main([*common, "--seed", "-1"]) == 2
    local = capsys.readouterr().err
    message = "gyro_characterize: error: seed=-1; allowed: a whole number >= 0"
    assert message in remote and message in local
    with pytest.raises(CharacterizationError, match="seed=-1"):
        characterize(DEVICE, 2, -1, SETTINGS, cluster=ClusterSettings(scheduler=address, task_instances=1))
    unreachable = "tcp://127.0.0.1:9"
    assert main([*common, "--scheduler", unreachable]) == 2
    assert f"Dask scheduler {unreachable!r} is unreachable" in capsys.readouterr().err
    assert main([*common, "--scheduler", address, "--workers", "2"]) == 2
    assert "exclude each other" in capsys.readouterr().err
    assert not (tmp_path / "datasheet.json").exists()


def test_refinement_bracket_is_the_median_crossing_and_a_range_may_choose_otherwise() -> None:
    """The bracket from the devices' median |G| (equations by hand), one device's own, and the edges.

    Medians per point: 1, 0.9, 0.75, 0.6, 0.4, so the first below 1/√2 is point 3; device 1 alone crosses
    at point 2 (what a range of it would choose before the population's decision). No crossing inside the
    sweep: the one-process error, or, provisionally, the nearest bracket.
    """
    frequency = np.geomspace(1.0, 100.0, 5)
    magnitude = np.array([[1.0, 0.9, 0.8, 0.6, 0.4], [1.0, 0.9, 0.6, 0.5, 0.4], [1.0, 0.95, 0.75, 0.65, 0.3]])
    assert refinement_bracket(frequency, magnitude) == 3
    assert refinement_bracket(frequency, magnitude[1:2]) == 2
    flat = np.full((2, 5), 0.9)
    with pytest.raises(CharacterizationError, match="1–100 Hz does not bracket the −3 dB point"):
        refinement_bracket(frequency, flat)
    assert refinement_bracket(frequency, flat, provisional=True) == 4
    assert refinement_bracket(frequency, flat - 0.5, provisional=True) == 1
