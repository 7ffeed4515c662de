"""Triads (``axes`` xyz) without DDS: CDR decoding of each component, per-axis statistics, per-axis merging.

The synthetic triad run has per-axis biases, scale factors and noise levels that differ between the axes
(x, y and z noise 1, 2 and 4 mrad/s; biases of different signs and sizes), so statistics computed from
the wrong component, or a component shifted by one, fail every check. The expected numbers are computed
here with plain numpy from the synthetic arrays (means, ``std(ddof=1)``, ``np.linalg.lstsq``), not with the
engine's moments.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu

from gyro_uq.bag.cdr import extract_stamped_vector, extract_stamped_z
from gyro_uq.merge import main as merge_main
from gyro_uq.online.config import UqNodeConfig
from gyro_uq.stats.accumulator import SHARED, UqAccumulator, UqSettings

P = 5_000_000  # ns, 200 Hz
T0 = 1_750_000_000_000_000_000 + 4321
N, T = 6, 800
STEP = 400  # time index at which every truth component steps
AXES = "xyz"
NOISE = np.array([1e-3, 2e-3, 4e-3])  # rad/s per sample, x, y, z
BIAS = np.array([0.02, -0.05, 0.01])  # rad/s, mean over instances
SETTINGS = UqSettings(P, steady_start=0.1, steady_end=STEP * 0.005, convergence_step=50, axes="xyz")
Capture = pytest.CaptureFixture[str]


def make_triad_run(seed: int = 5) -> dict[str, np.ndarray]:
    """Truth vectors that step at STEP, and N triads with per-axis bias, scale factor and white noise."""
    rng = np.random.default_rng(seed)
    k = np.arange(1, T + 1)
    before, after = np.array([0.5, -0.3, 1.0]), np.array([-0.5, 0.6, 2.0])
    truth = np.where((k < STEP)[:, None], before, after)  # (T, 3)
    bias = BIAS + rng.normal(0.0, 0.005, (N, 3))  # (N, 3)
    scale = 1.0 + rng.normal(0.0, 0.01, (N, 3))
    rate = bias[:, None, :] + scale[:, None, :] * truth[None] + rng.normal(0.0, NOISE, (N, T, 3))  # (N, T, 3)
    return {"k": k, "stamps": T0 + k * P, "truth": truth, "rate": rate, "bias": bias, "scale": scale}


def feed(acc: UqAccumulator, run: dict[str, np.ndarray], instances: range = range(N), chunk: int = 97) -> None:
    """Truth and every instance's rate vectors in chunks, instances interleaved, as the node batches them."""
    for start in range(0, T, chunk):
        part = slice(start, start + chunk)
        acc.add("truth", SHARED, run["stamps"][part], run["truth"][part])
        stamps = run["stamps"][part]
        keys = np.repeat(np.asarray(list(instances)), stamps.size)
        vectors = run["rate"][list(instances), part].reshape(-1, 3)
        acc.add("data", keys, np.tile(stamps, len(instances)), vectors)
        acc.process()
    acc.process(final=True)


def masks(run: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The temporal window [0.1 s, STEP·P) and the fit's samples (from 0.1 s to the end), origin T0."""
    t = run["k"] * 0.005
    return (t >= 0.1 - 1e-12) & (run["k"] < STEP), t >= 0.1 - 1e-12


# ---------------------------------------------------------------------------------------------- CDR


def test_cdr_reads_any_component_and_all_three_as_rclpy_deserializes() -> None:
    """Every neighbour of angular_velocity (orientation.w before x, the covariance after z) and of
    vector.x..z holds a different value, so an offset off by one field reads a wrong number."""
    imu, vector = [], []
    for i, frame in enumerate(["imu_link", "", "a", "abcdefg", "x" * 8, "gyro_000_link_with_a_long_name"] * 2):
        msg = Imu()
        msg.header.frame_id = frame
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1_750_000_000 + i, 11 * i
        msg.orientation.w = 7.0 + i
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = 0.1 * i + 0.01, -0.2 * i, 3.0 + i
        msg.angular_velocity_covariance = [float(100 + j) for j in range(9)]
        imu.append(serialize_message(msg))
        v = Vector3Stamped(header=msg.header)
        v.vector.x, v.vector.y, v.vector.z = -1.0 - i, 0.5 * i, 9.0 - i
        vector.append(serialize_message(v))
    for kind, messages, cls, field in (("imu", imu, Imu, "angular_velocity"),
                                       ("vector3_stamped", vector, Vector3Stamped, "vector")):  # fmt: skip
        decoded = [deserialize_message(m, cls) for m in messages]
        stamps_ref = [d.header.stamp.sec * 10**9 + d.header.stamp.nanosec for d in decoded]
        reference = np.array([[getattr(getattr(d, field), c) for c in "xyz"] for d in decoded])
        for components in ("x", "y", "z", "xyz", "zx"):
            stamps, values = extract_stamped_vector(messages, kind, components)
            assert stamps.tolist() == stamps_ref
            columns = ["xyz".index(c) for c in components]
            assert values.shape == (len(messages), len(components))
            assert values.tolist() == reference[:, columns].tolist(), (kind, components)
        assert extract_stamped_z(messages, kind)[1].tolist() == reference[:, 2].tolist()
    assert extract_stamped_vector([], "imu")[1].shape == (0, 3)
    for bad in ("", "w", "xx", "xyzw"):
        with pytest.raises(ValueError, match="components="):
            extract_stamped_vector(imu, "imu", bad)


# ---------------------------------------------------------------------------------------------- statistics


def test_per_axis_statistics_equal_numpy_and_recover_the_biases_and_noise_put_in() -> None:
    run = make_triad_run()
    acc = UqAccumulator(SETTINGS, origin_ns=T0)
    feed(acc, run)
    assert acc.channels_with_data() == ["data/x", "data/y", "data/z"]
    window, fit = masks(run)
    rate, truth = run["rate"], run["truth"]
    for a, axis in enumerate(AXES):
        table = acc.instance_table(f"data/{axis}")
        error = rate[:, :, a] - truth[None, :, a]  # (N, T)
        np.testing.assert_allclose(table["error_mean"], error[:, window].mean(axis=1), rtol=0, atol=1e-13)
        np.testing.assert_allclose(table["error_std"], error[:, window].std(axis=1, ddof=1), rtol=1e-9)
        np.testing.assert_allclose(table["rate_mean"], rate[:, window, a].mean(axis=1), rtol=0, atol=1e-13)
        assert table["steady_count"].tolist() == [int(window.sum())] * N
        # Bias and scale factor: numpy's least squares of rate on [1, Ω_axis] over the fit samples.
        design = np.column_stack((np.ones(int(fit.sum())), truth[fit, a]))
        coefficients, *_ = np.linalg.lstsq(design, rate[:, fit, a].T, rcond=None)
        np.testing.assert_allclose(table["bias"], coefficients[0], rtol=0, atol=1e-11)
        np.testing.assert_allclose(table["scale_factor"], coefficients[1], rtol=1e-10)
        # ... and they recover what was put in, within 5 standard errors of the fit.
        assert np.all(np.abs(table["bias"] - run["bias"][:, a]) < 5 * table["bias_stderr"]), axis
        assert np.all(np.abs(table["scale_factor"] - run["scale"][:, a]) < 5 * table["scale_factor_stderr"]), axis
        # The error's temporal std is the noise put in on this axis (380 samples: within 15 %).
        np.testing.assert_allclose(table["error_std"], NOISE[a], rtol=0.15)
        # Ensemble across instances at each time: numpy over the instance axis.
        ensemble = acc.ensemble_table(f"data/{axis}")
        assert (ensemble["time_index"] - acc.origin_index).tolist() == run["k"].tolist()
        np.testing.assert_allclose(ensemble["error_mean"], error.mean(axis=0), rtol=0, atol=1e-13)
        np.testing.assert_allclose(ensemble["error_std"], error.std(axis=0, ddof=1), rtol=1e-9)
        across = acc.across_instances(f"data/{axis}")
        assert across["bias"]["mean"] == pytest.approx(coefficients[0].mean(), abs=1e-12)
        # Convergence over time points, per axis: the prefix means of the first n = 50, 100, ... points.
        temporal = acc.temporal_convergence_table(f"data/{axis}")
        start = int(np.flatnonzero(window)[0])
        for row, n in enumerate(temporal["n_points"].tolist()):
            prefix = error[:, start : min(start + n, int(np.flatnonzero(window)[-1]) + 1)]
            np.testing.assert_allclose(temporal["error_mean"][row], prefix.mean(axis=1), rtol=0, atol=1e-13)
        paths = acc.path_convergence_table(f"data/{axis}")
        np.testing.assert_allclose(paths["mean"], [error[:n, window].mean() for n in range(2, N + 1)], atol=1e-13)
    # One message carries three axes: the loss counters are per message, not per component.
    loss = acc.loss_totals()["data"]
    assert loss["received"] == loss["matched"] == N * T and loss["missing"] == 0


def test_the_z_axis_of_a_triad_is_the_single_axis_result_of_its_z_component() -> None:
    """One engine: the triad's z channel equals a z-only accumulator fed the z components (a shifted or
    mixed-up component would give the x or y numbers)."""
    run = make_triad_run()
    triad = UqAccumulator(SETTINGS, origin_ns=T0)
    feed(triad, run)
    single = UqAccumulator(UqSettings(P, steady_start=0.1, steady_end=STEP * 0.005, convergence_step=50), T0)
    single.add("truth", SHARED, run["stamps"], run["truth"][:, 2])
    for i in range(N):
        single.add("data", i, run["stamps"], run["rate"][i, :, 2])
    single.process(final=True)
    a, b = triad.instance_table("data/z"), single.instance_table("data")
    for name in ("error_mean", "error_std", "bias", "scale_factor", "steady_count", "matched"):
        # Equal to rounding (the two are fed in different batches, so Chan's merges round differently).
        np.testing.assert_allclose(a[name], b[name], rtol=1e-9, atol=1e-13, err_msg=name)
    assert not np.allclose(triad.instance_table("data/x")["error_std"], b["error_std"], rtol=0.2)


def test_a_lost_message_is_one_missing_sample_on_every_axis_and_a_non_finite_component_drops_it_whole() -> None:
    run = make_triad_run()
    acc = UqAccumulator(SETTINGS, origin_ns=T0)
    acc.add("truth", SHARED, run["stamps"], run["truth"])
    vectors = run["rate"][1].copy()
    vectors[300, 1] = np.nan  # only y of sample 301 is bad: the whole message is dropped
    keep = np.ones(T, bool)
    keep[100] = False  # sample 101 of instance 1 never arrives
    acc.add("data", 0, run["stamps"], run["rate"][0])
    acc.add("data", 1, run["stamps"][keep], vectors[keep])
    acc.process(final=True)
    # Per message, as for a single axis: 101 is missing (one message, not three values); 301 was received
    # but is in no statistic, on no axis (a rejected non-finite value, as with axes z).
    loss = acc.loss_totals()["data"]
    assert loss["missing"] == 1 and loss["received"] == 2 * T - 1 and loss["matched"] == 2 * T - 2
    for axis in AXES:
        table = acc.instance_table(f"data/{axis}")
        assert table["missing"].tolist() == [0, 1] and table["matched"].tolist() == [T, T - 2], axis
        assert acc.ensemble_table(f"data/{axis}")["count"][[99, 100, 299, 300]].tolist() == [2, 1, 2, 1], axis


def test_a_step_of_one_component_unsettles_every_axis() -> None:
    """settle_time with a step on x only: y and z lose the same 20 samples after it as x (a per-component
    criterion would keep them on y and z)."""
    run = make_triad_run()
    truth = run["truth"].copy()
    truth[:, 1:] = truth[0, 1:]  # y and z constant, x steps at STEP
    acc = UqAccumulator(UqSettings(P, steady_start=0.1, settle_time=0.1, axes="xyz"), origin_ns=T0)
    acc.add("truth", SHARED, run["stamps"], truth)
    acc.add("data", 0, run["stamps"], run["rate"][0])
    acc.process(final=True)
    # 20 samples (0.1 s) after the first truth sample (k = 1 starts a constant stretch) and after the step.
    k = run["k"]
    settled = (k >= 20) & (k - 1 >= 20) & ((k < STEP) | (k >= STEP + 20))
    for axis in AXES:
        assert acc.instance_table(f"data/{axis}")["steady_count"].tolist() == [int(settled.sum())], axis


def test_bad_axes_input_is_refused_naming_the_value() -> None:
    with pytest.raises(ValueError, match=r"axes='xy' is not allowed; use one of \('z', 'xyz'\)"):
        UqSettings(P, axes="xy")
    with pytest.raises(ValueError, match=r"axes='yz' is not allowed"):
        UqNodeConfig.from_values({"axes": "yz"})
    assert UqNodeConfig.from_values({"axes": "xyz"}).settings().axes == "xyz"
    assert UqNodeConfig.from_values({}).settings().axes == "z"
    acc = UqAccumulator(SETTINGS, origin_ns=T0)
    with pytest.raises(ValueError, match=r"values has shape \(3,\) for 3 stamps; with axes='xyz' one row"):
        acc.add("data", 0, T0 + P * np.arange(1, 4), [0.1, 0.2, 0.3])


# ---------------------------------------------------------------------------------------------- merging


def _summary(path: Path, run: dict[str, np.ndarray], instances: range, settings: UqSettings = SETTINGS) -> str:
    acc = UqAccumulator(settings, origin_ns=T0)
    if settings.axes == "xyz":
        feed(acc, run, instances)
    else:
        acc.add("truth", SHARED, run["stamps"], run["truth"][:, 2])
        for i in instances:
            acc.add("data", i, run["stamps"], run["rate"][i, :, 2])
        acc.process(final=True)
    path.write_text(json.dumps(acc.summary()))
    return str(path)


def test_two_triad_shards_merge_axis_by_axis_into_the_single_node_result(tmp_path: Path) -> None:
    run = make_triad_run()
    files = [_summary(tmp_path / "a.json", run, range(0, 2)), _summary(tmp_path / "b.json", run, range(2, N))]
    assert merge_main([*files, "-o", str(tmp_path / "merged")]) == 0
    merged = json.loads((tmp_path / "merged" / "uq_summary.json").read_text())
    assert merged["settings"]["axes"] == "xyz" and merged["instances"] == list(range(N))
    assert sorted(merged["channels"]) == ["data/x", "data/y", "data/z"]
    window, _ = masks(run)
    for a, axis in enumerate(AXES):
        error = run["rate"][:, :, a] - run["truth"][None, :, a]
        table = merged["channels"][f"data/{axis}"]["instances"]
        np.testing.assert_allclose(table["error_mean"], error[:, window].mean(axis=1), rtol=0, atol=1e-13)
        np.testing.assert_allclose(table["error_std"], error[:, window].std(axis=1, ddof=1), rtol=1e-9)
        ensemble = merged["channels"][f"data/{axis}"]["ensemble"]
        np.testing.assert_allclose(ensemble["error_std"], error.std(axis=0, ddof=1), rtol=1e-9)
        across = merged["channels"][f"data/{axis}"]["across_instances"]["error_mean"]
        assert across["mean"] == pytest.approx(error[:, window].mean(), abs=1e-13)


def test_a_single_axis_summary_and_a_triad_summary_are_refused_with_both_named(tmp_path: Path, capsys: Capture) -> None:
    run = make_triad_run()
    z_settings = UqSettings(P, steady_start=0.1, steady_end=STEP * 0.005, convergence_step=50)
    files = [
        _summary(tmp_path / "z.json", run, range(0, 2), z_settings),
        _summary(tmp_path / "xyz.json", run, range(2, N)),
    ]
    out = tmp_path / "merged"
    with pytest.raises(SystemExit) as exit_info:
        merge_main([*files, "-o", str(out)])
    assert exit_info.value.code == 2 and not (out / "uq_summary.json").exists()
    err = capsys.readouterr().err
    assert "z.json holds single-axis statistics (axes z)" in err and "xyz.json triad statistics (axes xyz)" in err
    # The engine refuses the mix too, whoever calls it.
    with pytest.raises(ValueError, match="different axes"):
        UqAccumulator(z_settings).merge(UqAccumulator(SETTINGS))
