"""gyro_analyze on a bag of triad messages: per-axis statistics and per-axis Allan curves.

The bag is written with :class:`~gyro_uq.bag.BagWriter` (no DDS) as the emulator's ``axes:=xyz`` would
publish: one Imu per sample with x, y and z, the truth vector, and ``true_parameters`` records that announce
``axes`` xyz (no UQ settings record: the analysis must find the triads from the announcement). The rates
are a per-axis bias plus white noise of a per-axis density (x, y, z: 1, 2 and 4 mrad/s/√Hz), so an axis
mixed up with another gives numbers off by a factor of 2 or more. The truth steps on x only at sample
STEP: a triad's input is settled only when no component changes, so the Allan record of every axis,
y and z included, is the constant stretch after the step (a per-component criterion would give y and z
the whole run). Expected numbers come from numpy and allantools on the synthetic arrays.
"""

from __future__ import annotations

import json
from pathlib import Path

import allantools
import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

from gyro_uq.analysis.analyze import AnalysisResult, analyze, main
from gyro_uq.analysis.bag_data import load_gyro_bag
from gyro_uq.bag import BagWriter

N = 3
RATE_HZ = 200.0
K = 2400  # samples (12 s)
STEP = 700  # the truth's x component steps here
T0_NS = 1_750_000_000_000_000_000
PERIOD_NS = 5_000_000
DENSITY = np.array([1e-3, 2e-3, 4e-3])  # (rad/s)/√Hz, x, y, z: the angle random walk the analysis must find
BIAS = np.array([[0.01, -0.02, 0.03], [0.02, -0.01, 0.0], [-0.01, 0.04, 0.02]])  # rad/s, per instance and axis
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def synthetic() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(21)
    k = np.arange(1, K + 1)
    truth = np.tile([0.3, -0.2, 1.0], (K, 1))
    truth[k >= STEP, 0] = -0.4
    noise = rng.normal(0.0, DENSITY * np.sqrt(RATE_HZ), (N, K, 3))  # white rate noise of density DENSITY
    return {"k": k, "truth": truth, "rate": BIAS[:, None, :] + truth[None] + noise}


@pytest.fixture(scope="module")
def run() -> dict[str, np.ndarray]:
    return synthetic()


@pytest.fixture(scope="module")
def bag(run: dict[str, np.ndarray], tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("triad") / "bag"
    with BagWriter(path) as writer:
        writer.add_metadata("gyro_sim/run", {"model": "mass_spring", "seed": "5", "instances": str(N)})
        for i in range(N):
            ns = f"gyro_{i:03d}"
            writer.add_metadata(f"gyro_sim/true_parameters/{ns}",
                                {"model": "mass_spring", "seed": "5", "instance": str(i), "axes": "xyz"})  # fmt: skip
            writer.add_topic(f"/{ns}/imu/data", "sensor_msgs/msg/Imu")
        writer.add_topic("/gyro_000/truth/angular_velocity", "geometry_msgs/msg/Vector3Stamped")
        for n, k in enumerate(run["k"].tolist()):
            stamp = T0_NS + k * PERIOD_NS
            truth = Vector3Stamped()
            truth.header.stamp.sec, truth.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            truth.vector.x, truth.vector.y, truth.vector.z = (float(v) for v in run["truth"][n])
            writer.write("/gyro_000/truth/angular_velocity", serialize_message(truth), stamp + 1000)
            for i in range(N):
                msg = Imu(header=truth.header)
                msg.header.frame_id = "imu_link"
                msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = (
                    float(v) for v in run["rate"][i, n]
                )
                msg.angular_velocity_covariance = [float(DENSITY[j // 3] ** 2 * RATE_HZ) if j % 4 == 0 else 0.0
                                                   for j in range(9)]  # fmt: skip
                writer.write(f"/gyro_{i:03d}/imu/data", serialize_message(msg), stamp + 1000)
    return path


@pytest.fixture(scope="module")
def result(bag: Path, tmp_path_factory: pytest.TempPathFactory) -> AnalysisResult:
    return analyze(bag, tmp_path_factory.mktemp("triad_out"), time_response_s=0.005)


def test_the_bag_is_read_as_triads_from_the_announced_axes(bag: Path, run: dict[str, np.ndarray]) -> None:
    gyro = load_gyro_bag(bag)
    assert gyro.axes() == "xyz"
    series = gyro.series[("data", 1)]
    assert series.vectors is not None and series.vectors.shape == (K, 3)
    np.testing.assert_array_equal(series.vectors, run["rate"][1])
    np.testing.assert_array_equal(series.component("y"), run["rate"][1, :, 1])
    np.testing.assert_array_equal(gyro.series[("truth", 0)].rows("xyz"), run["truth"])


def test_per_axis_statistics_of_the_bag_equal_numpy(result: AnalysisResult, run: dict[str, np.ndarray]) -> None:
    channels = result.offline["channels"]
    assert sorted(channels) == ["data/x", "data/y", "data/z"]
    assert result.offline["settings"]["axes"] == "xyz"
    window = run["k"] >= 20  # steady window from 0.1 s after the origin (first stamp minus one period)
    for a, axis in enumerate("xyz"):
        error = run["rate"][:, :, a] - run["truth"][None, :, a]
        table = channels[f"data/{axis}"]["instances"]
        np.testing.assert_allclose(table["error_mean"], error[:, window].mean(axis=1), rtol=0, atol=1e-12)
        np.testing.assert_allclose(table["error_std"], error[:, window].std(axis=1, ddof=1), rtol=1e-9)
        # The biases and the per-sample noise put in on this axis (2381 samples: bias within 4 standard errors).
        stderr = DENSITY[a] * np.sqrt(RATE_HZ) / np.sqrt(window.sum())
        np.testing.assert_allclose(table["error_mean"], BIAS[:, a], rtol=0, atol=4 * stderr)
        np.testing.assert_allclose(table["error_std"], DENSITY[a] * np.sqrt(RATE_HZ), rtol=0.05)
        ensemble = channels[f"data/{axis}"]["ensemble"]
        np.testing.assert_allclose(ensemble["error_mean"], error.mean(axis=0), rtol=0, atol=1e-12)


def test_per_axis_allan_curves_match_allantools_and_find_each_axis_noise(
    result: AnalysisResult, run: dict[str, np.ndarray]
) -> None:
    # The longest stretch with a settled truth vector: from 0.05 s after the step on x to the end.
    record = run["k"] >= STEP + round(0.05 * RATE_HZ)
    assert sorted(result.allan_axes) == ["x", "y", "z"] and result.allan is result.allan_axes["z"]
    for a, axis in enumerate("xyz"):
        allan = result.allan_axes[axis]
        assert allan["channel"] == f"data/{axis}"
        taus = np.asarray(allan["taus"])
        for i in range(N):
            assert allan["instances"][i]["samples"] == int(record.sum()), (axis, i)
            _, adev, _, _ = allantools.oadev(run["rate"][i, record, a], rate=RATE_HZ, data_type="freq", taus=taus)
            np.testing.assert_allclose(np.asarray(allan["curves"])[i], adev, rtol=1e-10, err_msg=f"{axis} {i}")
        # White rate noise of density σ is an angle random walk N = σ (1700-sample records: ±25 %).
        assert allan["angle_random_walk.mean"] == pytest.approx(DENSITY[a], rel=0.25), axis
    data = json.loads(result.data_json.read_text())
    assert sorted(data["allan_axes"]) == ["x", "y", "z"]
    assert len(data["allan_axes"]["y"]["curves"]) == N
    report = result.report.read_text()
    assert all(f"### {axis} axis" in report for axis in "xyz")
    assert "the y component of the demodulated rate" in report


def test_every_per_axis_plot_is_written(result: AnalysisResult) -> None:
    per_axis = ("rates", "ensemble", "convergence_time_points", "convergence_paths", "allan")
    expected = {f"{name}_{axis}" for name in per_axis for axis in "xyz"} | {"bias_scale_factor", "time_response"}
    assert set(result.plots) == expected
    for path in result.plots.values():
        assert path.read_bytes().startswith(PNG_MAGIC), path
    assert "(y axis)" in result.report.read_text()


def test_axes_option_overrides_the_bag_and_bad_values_exit_two(
    bag: Path, run: dict[str, np.ndarray], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([str(bag), "-o", str(tmp_path / "z"), "--no-plots", "--axes", "z", "--time-response", "0.005"]) == 0
    summary = json.loads((tmp_path / "z" / "analysis.json").read_text())["offline_summary"]
    assert sorted(summary["channels"]) == ["data"]
    error = run["rate"][:, :, 2] - run["truth"][None, :, 2]  # the z component, as a single-axis gyro
    np.testing.assert_allclose(summary["channels"]["data"]["instances"]["error_mean"],
                               error[:, run["k"] >= 20].mean(axis=1), rtol=0, atol=1e-12)  # fmt: skip
    with pytest.raises(SystemExit) as exit_info:
        main([str(bag), "--axes", "xy"])
    assert exit_info.value.code == 2 and "invalid choice: 'xy'" in capsys.readouterr().err
