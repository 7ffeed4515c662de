"""The UQ node's engine without DDS: statistics equal numpy's, parts merge exactly, loss is counted exactly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

from gyro_uq.bag.cdr import extract_stamped_z
from gyro_uq.stats.accumulator import SHARED, UqAccumulator, UqSettings
from gyro_uq.stats.convergence import ensemble_convergence
from gyro_uq.stats.fits import BivariateMoments

P = 5_000_000  # ns, 200 Hz
T0 = 1_750_000_000_000_000_000 + 1234  # a stamp off the global grid, as the emulator's anchor is
N, T = 12, 1600
LEVEL_CHANGE = 800  # time index at which the truth steps


def make_run(seed: int = 3) -> dict[str, np.ndarray]:
    """A staircase truth and N instances with bias, scale-factor error and white noise."""
    rng = np.random.default_rng(seed)
    k = np.arange(1, T + 1)
    truth = np.where(k < LEVEL_CHANGE, 2 * np.pi, -np.pi)
    bias = rng.normal(0.0, 0.01, N)
    scale = 1.0 + rng.normal(0.0, 0.02, N)
    rate = bias[:, None] + scale[:, None] * truth[None, :] + rng.normal(0.0, 0.01, (N, T))
    return {"k": k, "stamps": T0 + k * P, "truth": truth, "rate": rate, "bias": bias, "scale": scale}


SETTINGS = UqSettings(P, steady_start=0.1, steady_end=3.0, settle_time=0.1, convergence_step=100)


def feed(acc: UqAccumulator, run: dict[str, np.ndarray], instances: range = range(N), times: slice = slice(None),
         chunk: int = 137, rng: np.random.Generator | None = None) -> None:  # fmt: skip
    """Truth and rates in chunks, instances interleaved, optionally shuffled within each chunk.

    A part that starts mid-run is given the truth from the start (the settle criterion looks back).
    """
    if times.start:
        acc.add("truth", SHARED, run["stamps"][: times.start], run["truth"][: times.start])
    stamps, truth, rate = run["stamps"][times], run["truth"][times], run["rate"][:, times]
    for start in range(0, stamps.size, chunk):
        part = slice(start, start + chunk)
        acc.add("truth", SHARED, stamps[part], truth[part])
        keys = np.repeat(np.asarray(list(instances)), stamps[part].size)
        s = np.tile(stamps[part], len(instances))
        v = rate[list(instances), part].ravel()
        if rng is not None:
            order = rng.permutation(s.size)
            keys, s, v = keys[order], s[order], v[order]
        acc.add("data", keys, s, v)
        acc.process()
    acc.process(final=True)


def steady_reference(run: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Masks of the temporal window and of the fit, from the definitions in the module docstring."""
    k = run["k"]
    origin = 0  # index of the origin relative to k (T0 is the origin, sample k at T0 + k·P)
    t = (k - origin) * 0.005
    changed_at = np.where(k >= LEVEL_CHANGE, LEVEL_CHANGE, 1)
    settled = k - changed_at >= 20
    return (t >= 0.1 - 1e-12) & (t < 3.0 - 1e-12) & settled, (t >= 0.1 - 1e-12) & settled


def lstsq_fit(truth: np.ndarray, rate: np.ndarray) -> dict[str, np.ndarray]:
    """Independent reference of the bias/scale-factor fit: numpy's least squares on [1, Ω] per instance, with
    the standard errors from s²·(AᵀA)⁻¹ (s² = residual sum of squares / (T − 2))."""
    design = np.column_stack((np.ones_like(truth), truth))
    coefficients, *_ = np.linalg.lstsq(design, rate.T, rcond=None)
    residual = rate.T - design @ coefficients
    s2 = np.einsum("ti,ti->i", residual, residual) / (truth.size - 2)
    covariance = np.linalg.inv(design.T @ design)
    return {"bias": coefficients[0], "scale_factor": coefficients[1], "bias_stderr": np.sqrt(s2 * covariance[0, 0]),
            "scale_factor_stderr": np.sqrt(s2 * covariance[1, 1])}  # fmt: skip


def test_statistics_equal_numpy_whatever_the_arrival_order() -> None:
    run = make_run()
    acc = UqAccumulator(SETTINGS, origin_ns=T0)
    feed(acc, run, rng=np.random.default_rng(0))
    error = run["rate"] - run["truth"]

    ensemble = acc.ensemble_table()
    assert ensemble["time_index"].size == T and np.all(ensemble["count"] == N)
    np.testing.assert_allclose(ensemble["time"], run["k"] * 0.005, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ensemble["rate_mean"], run["rate"].mean(axis=0), rtol=1e-13)
    np.testing.assert_allclose(ensemble["error_std"], error.std(axis=0, ddof=1), rtol=1e-10)

    window, fit_mask = steady_reference(run)
    table = acc.instance_table()
    assert np.all(table["steady_count"] == window.sum())
    np.testing.assert_allclose(table["error_mean"], error[:, window].mean(axis=1), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(table["error_std"], error[:, window].std(axis=1, ddof=1), rtol=1e-11)
    reference = lstsq_fit(run["truth"][fit_mask], run["rate"][:, fit_mask])
    np.testing.assert_allclose(table["bias"], reference["bias"], rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(table["scale_factor"], reference["scale_factor"], rtol=1e-12)
    np.testing.assert_allclose(table["scale_factor_stderr"], reference["scale_factor_stderr"], rtol=1e-9)
    np.testing.assert_allclose(table["bias_stderr"], reference["bias_stderr"], rtol=1e-9)
    # The fit recovers the simulated errors within a few standard errors.
    assert np.all(np.abs(table["scale_factor"] - run["scale"]) < 5 * table["scale_factor_stderr"])
    assert acc.lossless()


def test_convergence_tables_are_prefix_statistics() -> None:
    run = make_run()
    acc = UqAccumulator(SETTINGS, origin_ns=T0)
    feed(acc, run)
    error = run["rate"] - run["truth"]
    window, _ = steady_reference(run)
    start = 20  # first index of the window: t = 0.1 s
    temporal = acc.temporal_convergence_table()
    for row, n in enumerate(temporal["n_points"].tolist()):
        inside = window & (run["k"] < start + n)
        np.testing.assert_allclose(temporal["error_mean"][row], error[:, inside].mean(axis=1), rtol=1e-11, atol=1e-15)
        np.testing.assert_allclose(temporal["error_std"][row], error[:, inside].std(axis=1, ddof=1), rtol=1e-10)
    np.testing.assert_allclose(temporal["mean_of_means"], np.nanmean(temporal["error_mean"], axis=1), rtol=1e-12)

    paths = acc.path_convergence_table()
    means = error[:, window].mean(axis=1)
    expected = ensemble_convergence(means, range(2, N + 1))
    np.testing.assert_array_equal(paths["n_paths"], np.arange(2, N + 1))
    np.testing.assert_allclose(paths["mean"], expected.mean, rtol=1e-10)
    np.testing.assert_allclose(paths["std"], expected.std, rtol=1e-9)
    np.testing.assert_allclose(paths["mean_ci_low"], expected.mean_interval[0], rtol=1e-9)


def test_partial_results_over_instances_and_time_merge_exactly_also_through_json() -> None:
    run = make_run()
    single = UqAccumulator(SETTINGS, origin_ns=T0)
    feed(single, run)
    # Host A: instances 0-5 for the whole run; host B: instances 6-11, first half; host C: same, second half.
    parts = [UqAccumulator(SETTINGS, origin_ns=T0) for _ in range(3)]
    feed(parts[0], run, instances=range(0, 6))
    feed(parts[1], run, instances=range(6, N), times=slice(0, 700))
    feed(parts[2], run, instances=range(6, N), times=slice(700, None))
    shipped = [UqAccumulator.from_dict(json.loads(json.dumps(p.to_dict()))) for p in parts]
    merged = UqAccumulator.combined(shipped)
    for name in ("error_mean", "error_std", "bias", "scale_factor", "steady_count", "received", "missing"):
        np.testing.assert_allclose(merged.instance_table()[name], single.instance_table()[name], rtol=1e-12)
    for name in ("count", "rate_mean", "error_std"):
        np.testing.assert_allclose(merged.ensemble_table()[name], single.ensemble_table()[name], rtol=1e-12)
    np.testing.assert_allclose(
        merged.temporal_convergence_table()["error_std"], single.temporal_convergence_table()["error_std"], rtol=1e-11
    )
    assert merged.lossless()
    with pytest.raises(ValueError, match="same times"):
        UqAccumulator.combined([parts[0], shipped[0]])
    other = UqAccumulator(UqSettings(P, steady_start=0.2), origin_ns=T0)
    with pytest.raises(ValueError, match="different settings"):
        merged.merge(other)


def test_loss_is_counted_exactly() -> None:
    run = make_run()
    acc = UqAccumulator(UqSettings(P, late_after=0.5), origin_ns=T0)
    stamps, truth, rate = run["stamps"], run["truth"], run["rate"]
    acc.add("truth", SHARED, stamps[:1000], truth[:1000])  # truth stops at index 1000
    # Instance 0: perfect. Instance 1: samples 100-109 lost, 300 twice, 500/501 swapped.
    # Instance 2: starts at sample 50 (joined late) and ends at 1400.
    acc.add("data", 0, stamps, rate[0])
    order = [i for i in range(T) if not 100 <= i < 110]
    order.insert(order.index(300), 300)
    a, b = order.index(500), order.index(501)
    order[a], order[b] = order[b], order[a]
    acc.add("data", 1, stamps[order], rate[1, order])
    acc.add("data", 2, stamps[50:1400], rate[2, 50:1400])
    acc.process()
    acc.mark_published(acc.publishable_through())
    horizon = acc.published_through
    acc.add("data", 2, stamps[1400:1410], rate[2, 1400:1410])  # behind the published horizon: late
    acc.process(final=True)
    table = acc.instance_table()
    assert table["missing"].tolist() == [0, 10, 0]
    # Two forward jumps: over the lost block, and over 500 when 501 came first (500 then arrived late).
    assert table["gaps"].tolist() == [0, 2, 0]
    assert table["duplicates"].tolist() == [0, 1, 0]
    assert table["out_of_order"].tolist() == [0, 1, 0]
    assert table["missing_start"].tolist() == [0, 0, 50]
    assert table["missing_end"].tolist() == [0, 0, T - 1410]
    assert horizon is not None and table["late"].tolist() == [0, 0, 10]
    # Rate samples after the truth stopped never find their truth.
    assert table["unmatched"].tolist() == [T - 1000, T - 1000, 1410 - 1000]
    totals = acc.loss_totals()["data"]
    assert totals["received"] == T + (T - 10 + 1) + 1360 and totals["missing"] == 10
    assert not acc.lossless()


def test_late_rate_samples_wait_for_their_truth() -> None:
    run = make_run()
    acc = UqAccumulator(UqSettings(P, truth_retention=2.0), origin_ns=T0)
    acc.add("data", 0, run["stamps"][:400], run["rate"][0, :400])
    acc.process()  # nothing matched yet, nothing expired (newest seen is these same samples)
    assert acc.pending_count() == 400
    acc.add("truth", SHARED, run["stamps"][:400], run["truth"][:400])
    acc.process(final=True)
    assert acc.instance_table()["matched"].tolist() == [400] and acc.pending_count() == 0


def test_origin_is_learnt_from_the_first_stamp_and_steady_window_follows() -> None:
    run = make_run()
    acc = UqAccumulator(UqSettings(P, steady_start=0.5))
    acc.add("truth", SHARED, run["stamps"], run["truth"])
    acc.add("data", 0, run["stamps"], run["rate"][0])
    acc.process(final=True)
    assert acc.origin_ns == T0  # first stamp is sample 1, one period after the origin
    assert acc.instance_table()["steady_count"].tolist() == [T - 100 + 1]
    with pytest.raises(ValueError, match="differs"):
        acc.set_origin(T0 + 3 * P)


def test_bivariate_moments_merge_equals_one_batch_and_numpy() -> None:
    """Merging 7 chunks (one empty) equals the one batch to 1e-12 and numpy's co-moments and least squares.

    Power: a co-moment update that dropped the cross term δx·δy·n_a·n_b/n would be off by about
    Σ n_k(x̄_k − x̄)(ȳ_k − ȳ), of order 1e-2 of C_xy for these chunk means, against 1e-12."""
    rng = np.random.default_rng(5)
    x = rng.normal(3.0, 1.0, 1000)
    y = 0.2 + 1.3 * x + rng.normal(0.0, 0.5, 1000)
    parts = BivariateMoments()
    for chunk in [*np.array_split(np.arange(1000), 6), np.arange(0)]:
        parts.merge(BivariateMoments.from_samples(x[chunk], y[chunk]))
    whole = BivariateMoments.from_samples(x, y)
    dx, dy = x - x.mean(), y - y.mean()
    expected = {"count": 1000, "mean_x": x.mean(), "mean_y": y.mean(), "cxx": dx @ dx, "cyy": dy @ dy,
                "cxy": dx @ dy, "max_abs_x": np.abs(x).max()}  # fmt: skip
    for name, value in expected.items():
        assert float(getattr(parts, name)) == pytest.approx(value, rel=1e-12), name
        assert float(getattr(whole, name)) == pytest.approx(value, rel=1e-12), name
    fit = parts.fit()
    reference = lstsq_fit(x, y[None, :])
    for name in ("bias", "scale_factor", "bias_stderr", "scale_factor_stderr"):
        assert float(getattr(fit, name)) == pytest.approx(float(reference[name][0]), rel=1e-10), name
    assert bool(fit.excited)
    with pytest.raises(ValueError, match=r"other has shape \(3,\); it must equal this one's \(\)"):
        parts.merge(BivariateMoments.from_samples(np.ones((3, 4)), np.ones((3, 4))))


def test_settings_are_validated_with_clear_messages() -> None:
    with pytest.raises(ValueError, match="sample_period_ns"):
        UqSettings(0)
    with pytest.raises(ValueError, match="steady_end"):
        UqSettings(P, steady_start=1.0, steady_end=0.5)
    with pytest.raises(ValueError, match="confidence"):
        UqSettings(P, confidence=1.0)
    acc = UqAccumulator(UqSettings(P))
    with pytest.raises(ValueError, match="stream"):
        acc.add("gyro", 0, [T0], [0.0])
    with pytest.raises(ValueError, match="integer nanoseconds"):
        acc.add("data", 0, [1.5], [0.0])


def test_cdr_fast_path_equals_deserialisation_for_any_frame_id() -> None:
    imu, vector, expected = [], [], []
    for i, frame in enumerate(["imu_link", "", "a", "abcdefg", "x" * 8, "gyro_000_link_with_a_long_name"] * 3):
        msg = Imu()
        msg.header.frame_id = frame
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1_750_000_000 + i, 7 * i
        msg.angular_velocity.z = 0.25 * i - 1.0
        msg.angular_velocity_covariance[8] = 1e-6
        imu.append(serialize_message(msg))
        v = Vector3Stamped()
        v.header = msg.header
        v.vector.z = -0.5 * i
        vector.append(serialize_message(v))
        expected.append(((1_750_000_000 + i) * 10**9 + 7 * i, 0.25 * i - 1.0, -0.5 * i))
    stamps, rates = extract_stamped_z(imu, "imu")
    assert stamps.tolist() == [e[0] for e in expected] and rates.tolist() == [e[1] for e in expected]
    stamps, values = extract_stamped_z(vector, "vector3_stamped")
    assert stamps.tolist() == [e[0] for e in expected] and values.tolist() == [e[2] for e in expected]
    assert extract_stamped_z([], "imu")[0].size == 0


def test_merge_cli_combines_node_summaries_into_the_single_node_result(tmp_path: Path) -> None:
    from gyro_uq.merge import main as merge_main

    run = make_run()
    single = UqAccumulator(SETTINGS, origin_ns=T0)
    feed(single, run)
    files = []
    for k, instances in enumerate((range(0, 5), range(5, N))):
        part = UqAccumulator(SETTINGS, origin_ns=T0)
        feed(part, run, instances=instances)
        path = tmp_path / f"part{k}.json"
        path.write_text(json.dumps(part.summary()))
        files.append(str(path))
    assert merge_main([*files, "-o", str(tmp_path / "merged")]) == 0
    merged = json.loads((tmp_path / "merged" / "uq_summary.json").read_text())
    expected = single.summary()
    for name in ("error_mean", "error_std", "bias", "scale_factor"):
        np.testing.assert_allclose(merged["channels"]["data"]["instances"][name],
                                   expected["channels"]["data"]["instances"][name], rtol=1e-12)  # fmt: skip
    np.testing.assert_allclose(merged["channels"]["data"]["path_convergence"]["std"],
                               expected["channels"]["data"]["path_convergence"]["std"], rtol=1e-10)  # fmt: skip
    assert "(merged)" in (tmp_path / "merged" / "uq_summary.md").read_text()


def test_late_samples_are_reported_but_are_not_loss() -> None:
    run = make_run()
    acc = UqAccumulator(UqSettings(P, late_after=0.5), origin_ns=T0)
    acc.add("truth", SHARED, run["stamps"][:1000], run["truth"][:1000])
    acc.add("data", 0, run["stamps"][:1000], run["rate"][0, :1000])
    acc.add("data", 1, run["stamps"][:600], run["rate"][1, :600])
    acc.process()
    acc.mark_published(acc.publishable_through())  # rows up to index 900 are out
    acc.add("data", 1, run["stamps"][600:1000], run["rate"][1, 600:1000])  # 300 of them behind the horizon
    acc.process(final=True)
    assert acc.instance_table()["late"].tolist() == [0, 300]
    assert acc.late_count() == 300 and acc.lossless()
    summary = acc.summary(include_state=False)
    assert summary["late"] == 300 and summary["lossless"] is True


# ---------------------------------------------------------------------------------------------- long runs, loss


def test_long_run_keeps_bounded_state_and_publishes_every_row_once() -> None:
    """Defect 3 (issue 9): 300 s at 200 Hz (73 blocks of ensemble storage) with ensemble_window 2 s.

    The retained rows must stay below what one window needs, the mergeable state (to_dict, i.e. the summary's
    size) must not grow between 100 s and 300 s, every ensemble row must be published once (the concatenated
    published rows equal numpy's per-time statistics over all 60 000 times) and the run-level statistics must
    equal numpy's over the whole run. On the old code the ensemble held all 60 000 rows (and the state grew
    threefold), so the bounds fail by a factor of about 7 and 3.
    """
    rng = np.random.default_rng(11)
    n, total, chunk = 4, 60_000, 1000
    settings = UqSettings(P, steady_start=0.1, late_after=0.5, ensemble_window=2.0, convergence_max_points=600)
    acc = UqAccumulator(settings, origin_ns=T0)
    k = np.arange(1, total + 1)
    truth = np.where((k // 4000) % 2 == 0, 1.0, -1.0)  # a square wave excites the scale-factor fit
    bias, scale = rng.normal(0, 0.01, n), 1 + rng.normal(0, 0.02, n)
    rate = bias[:, None] + scale[:, None] * truth[None, :] + rng.normal(0, 0.01, (n, total))
    published: list[dict[str, np.ndarray]] = []
    sizes, rows = {}, []

    def publish(through: int | None) -> None:
        table = acc.ensemble_table("data", after=acc.published_through, through=through)
        published.append(table)
        if through is not None:
            acc.mark_published(through)

    for start in range(0, total, chunk):
        part = slice(start, start + chunk)
        stamps = T0 + k[part] * P
        acc.add("truth", SHARED, stamps, truth[part])
        acc.add("data", np.repeat(np.arange(n), stamps.size), np.tile(stamps, n), rate[:, part].ravel())
        acc.process()
        publish(acc.publishable_through())
        rows.append(acc.retained_size()["ensemble_rows"])
        if start + chunk in (20_000, total):
            sizes[start + chunk] = len(json.dumps(acc.to_dict()))
    acc.process(final=True)
    publish(acc.newest_index)
    # One window + the unpublished late_after + the partly released block: at most 3 blocks of 4096 rows.
    assert max(rows) <= 3 * 4096, max(rows)
    assert sizes[total] <= 1.02 * sizes[20_000], sizes
    assert len(json.dumps(acc.summary())) < 400_000
    assert acc.retained_size()["convergence_rows"] == n * 6

    index = np.concatenate([t["time_index"] for t in published])
    np.testing.assert_array_equal(index, acc.origin_index + k)  # every row once, in order
    np.testing.assert_allclose(np.concatenate([t["rate_mean"] for t in published]), rate.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(np.concatenate([t["error_std"] for t in published]),
                               (rate - truth).std(axis=0, ddof=1), rtol=1e-9)  # fmt: skip
    steady = k * 0.005 >= 0.1 - 1e-12
    table = acc.instance_table()
    error = rate - truth
    np.testing.assert_allclose(table["error_mean"], error[:, steady].mean(axis=1), rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(table["error_std"], error[:, steady].std(axis=1, ddof=1), rtol=1e-9)
    reference = lstsq_fit(truth[steady], rate[:, steady])
    np.testing.assert_allclose(table["scale_factor"], reference["scale_factor"], rtol=1e-10)
    np.testing.assert_allclose(table["bias"], reference["bias"], rtol=1e-8, atol=1e-13)
    assert acc.lossless()


def test_released_rows_stay_released_through_merge_and_late_samples_are_counted() -> None:
    """A sample for a released row is counted (ensemble_expired) and stays in the run-level statistics."""
    run = make_run()
    settings = UqSettings(P, late_after=0.5, ensemble_window=1.0)
    acc = UqAccumulator(settings, origin_ns=T0)
    acc.add("truth", SHARED, run["stamps"], run["truth"])
    acc.add("data", 0, run["stamps"], run["rate"][0])
    acc.add("data", 1, run["stamps"][400:], run["rate"][1, 400:])
    acc.process()
    acc.mark_published(acc.publishable_through())  # through 1500; released through 1300
    acc.add("data", 1, run["stamps"][:400], run["rate"][1, :400])
    acc.process(final=True)
    table = acc.instance_table()
    assert table["ensemble_expired"].tolist() == [0, 400] and table["late"].tolist() == [0, 400]
    assert table["matched"].tolist() == [T, T]
    assert acc.ensemble_table()["time_index"].min() > acc.origin_index + 1300
    merged = UqAccumulator.combined([UqAccumulator.from_dict(json.loads(json.dumps(acc.to_dict())))])
    np.testing.assert_array_equal(merged.ensemble_table()["time_index"], acc.ensemble_table()["time_index"])


def test_whole_ticks_lost_at_the_start_middle_and_end_are_counted_with_their_sample_numbers() -> None:
    """Defect 7 (UQ side): an emulator that drops whole ticks loses the same samples in every instance.

    Ticks 1-5 (start), 500-509 (middle) of every stream, and the last 20 of imu/data (the truth has them).
    The old code counted only the middle: the start and end were measured against the other instances,
    which lost the same ticks, so missing_start and missing_end were 0.
    """
    run = make_run()
    acc = UqAccumulator(UqSettings(P), origin_ns=T0)
    keep = np.ones(T, bool)
    keep[:5] = False
    keep[499:509] = False  # k = 500 ... 509 (k = position + 1)
    data_keep = keep.copy()
    data_keep[-20:] = False
    acc.add("truth", SHARED, run["stamps"][keep], run["truth"][keep])
    for i in range(3):
        acc.add("data", i, run["stamps"][data_keep], run["rate"][i, data_keep])
    acc.process(final=True)
    table = acc.instance_table()
    assert table["missing"].tolist() == [10] * 3
    assert table["missing_start"].tolist() == [5] * 3
    assert table["missing_end"].tolist() == [20] * 3
    details = acc.summary()["loss_per_instance"]
    for i in range(3):
        entry = details[f"data/{i}"]
        assert entry["missing_ranges"] == [[500, 509]] and entry["missing_ranges_total"] == 1
        assert entry["missing_at_start"] == [1, 5] and entry["missing_at_end"] == [T - 19, T]
    assert details["truth/-1"]["missing_at_start"] == [1, 5]
    assert acc.loss_totals()["data"]["missing"] + acc.loss_totals()["data"]["missing_start"] == 45
    assert not acc.lossless()


def test_nothing_received_is_not_lossless() -> None:
    """Defect 6 (last part): an accumulator that received nothing said "no sample was lost"."""
    from gyro_uq.stats.summary import summary_markdown

    acc = UqAccumulator(UqSettings(P))
    for i in range(5, 10):
        acc.expect("data", i)
    acc.process(final=True)
    summary = acc.summary()
    assert summary["received_nothing"] is True and summary["lossless"] is False
    text = summary_markdown(summary)
    assert "Nothing was received" in text and "No sample was lost" not in text


# ---------------------------------------------------------------------------------------------- one engine
# The behaviours once proved on the test-only EnsembleAccumulator/TemporalAccumulator (issue 10), now on the
# engine the node, the bag analysis, the merge tool and the study use. Expected values come from numpy.


def _scattered_run(seed: int) -> dict[str, object]:
    """9 instances, 300 times across a 4096-index storage block boundary, 20 % of samples never sent.

    Each instance's samples go out in 1-30 messages of a random permutation of its times, the messages of all
    instances shuffled together and the shared truth in three chunks among them (rates wait for it).
    """
    rng = np.random.default_rng(seed)
    n, times = 9, 300
    base = (350_000_000_000 // 4096) * 4096 - 150  # the origin's index: the run crosses a block at k = 150
    origin = base * P + 1234
    k = np.arange(1, times + 1)
    stamps = origin + k * P
    truth = 0.3 * np.sin(2 * np.pi * k / 120.0)
    rate = rng.normal(0.0, 1.0, (n, times)) + np.linspace(0.0, 5.0, times)
    present = rng.random((n, times)) > 0.2
    messages: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]] = []
    for instance in range(n):
        for chunk in np.array_split(rng.permutation(np.flatnonzero(present[instance])), rng.integers(1, 30)):
            messages.append(("data", np.full(chunk.size, instance), stamps[chunk], rate[instance, chunk]))
    messages = [messages[i] for i in rng.permutation(len(messages))]
    for position, chunk in zip(sorted(rng.choice(len(messages), 3, replace=False)), np.array_split(
            rng.permutation(times), 3), strict=True):  # fmt: skip
        messages.insert(int(position), ("truth", np.full(chunk.size, SHARED), stamps[chunk], truth[chunk]))
    return {"origin": origin, "base": base, "stamps": stamps, "truth": truth, "rate": rate, "present": present,
            "messages": messages}  # fmt: skip


def _feed_messages(acc: UqAccumulator, messages: list, snapshot_at: int | None = None) -> None:
    for position, (stream, keys, stamps, values) in enumerate(messages):
        if position == snapshot_at:
            acc.ensemble_table()  # a snapshot mid-stream must not disturb the late samples that follow
            acc.instance_table()
        assert acc.add(stream, keys, stamps, values) == stamps.size
        acc.process()
    acc.process(final=True)


def test_ensemble_rows_from_scattered_late_out_of_order_samples_equal_numpy() -> None:
    """Power: a sample dropped, counted twice or put at the wrong time index moves a row's mean by about
    σ/count ≈ 0.1 against a tolerance of 1e-12; the loss counters are compared with the mask that was sent."""
    run = _scattered_run(21)
    acc = UqAccumulator(UqSettings(P, steady_start=0.0), origin_ns=run["origin"])
    _feed_messages(acc, run["messages"], snapshot_at=len(run["messages"]) // 2)
    present, rate = run["present"], run["rate"]
    error = rate - run["truth"]
    count = present.sum(axis=0)
    rows = count >= 1
    table = acc.ensemble_table()
    np.testing.assert_array_equal(table["time_index"], run["base"] + 1 + np.flatnonzero(rows))
    np.testing.assert_array_equal(table["count"], count[rows])
    for name, values in (("rate", rate), ("error", error)):
        masked = np.where(present, values, np.nan)
        np.testing.assert_allclose(table[f"{name}_mean"], np.nanmean(masked, axis=0)[rows], rtol=1e-12, atol=1e-14)
        two = count[rows] >= 2
        expected_std = np.nanstd(masked[:, rows][:, two], axis=0, ddof=1)
        np.testing.assert_allclose(table[f"{name}_std"][two], expected_std, rtol=1e-12)
        assert np.all(np.isnan(table[f"{name}_std"][~two]))
    instances = acc.instance_table()
    np.testing.assert_array_equal(instances["instance"], np.arange(present.shape[0]))
    np.testing.assert_array_equal(instances["received"], present.sum(axis=1))
    first = present.argmax(axis=1)
    last = present.shape[1] - 1 - present[:, ::-1].argmax(axis=1)
    np.testing.assert_array_equal(instances["missing"], last - first + 1 - present.sum(axis=1))
    assert np.all(instances["out_of_order"] > 0) and np.all(instances["duplicates"] == 0)
    np.testing.assert_array_equal(instances["matched"], present.sum(axis=1))
    np.testing.assert_allclose(instances["error_mean"], np.nanmean(np.where(present, error, np.nan), axis=1),
                               rtol=1e-12)  # fmt: skip


def _all_tables(acc: UqAccumulator) -> dict[str, np.ndarray]:
    tables = {f"ensemble/{k}": v for k, v in acc.ensemble_table().items()}
    tables.update({f"instance/{k}": v for k, v in acc.instance_table().items()})
    tables.update({f"convergence/{k}": v for k, v in acc.temporal_convergence_table().items()})
    return tables


def test_parts_over_hosts_merge_into_the_single_pass_and_an_empty_part_changes_no_bit() -> None:
    """Hosts split by instance (one host received nothing), shipped as JSON and merged in either order, give
    the single accumulator's statistics to 1e-12; merging an empty part is the identity bit for bit (the one
    Chan combine gives the non-empty part exactly weight 1 and cross term 0)."""
    run = _scattered_run(22)
    settings = UqSettings(P, steady_start=0.0, convergence_step=50)
    single = UqAccumulator(settings, origin_ns=run["origin"])
    _feed_messages(single, run["messages"])
    hosts = [UqAccumulator(settings, origin_ns=run["origin"]) for _ in range(3)]  # host 2 gets nothing
    for stream, keys, stamps, values in run["messages"]:
        if stream == "truth":
            for host in hosts[:2]:
                host.add(stream, keys, stamps, values)
        else:
            hosts[int(keys[0]) % 2].add(stream, keys, stamps, values)
    for host in hosts:
        host.process(final=True)
    shipped = [UqAccumulator.from_dict(json.loads(json.dumps(h.to_dict()))) for h in hosts]
    expected = _all_tables(single)
    for order in ((2, 0, 1), (1, 0, 2)):
        merged = _all_tables(UqAccumulator.combined([shipped[i] for i in order]))
        assert merged.keys() == expected.keys()
        for name, values in expected.items():
            np.testing.assert_allclose(merged[name], values, rtol=1e-12, atol=1e-15, err_msg=name)
    identity = _all_tables(UqAccumulator.combined([shipped[2], single]))
    for name, values in expected.items():
        np.testing.assert_array_equal(identity[name], values, err_msg=name)


def test_a_sample_received_twice_is_counted_once_and_its_repeat_enters_no_statistic() -> None:
    """A replayed sample (here with a wildly different value, 1e3 rad/s) is counted as a duplicate and dropped;
    merging parts that share a sample is refused and changes nothing. Power: one repeat of 1e3 in 1600
    samples would move an instance's mean by 0.6 rad/s against 1e-12."""
    run = make_run()
    acc = UqAccumulator(SETTINGS, origin_ns=T0)
    acc.add("truth", SHARED, run["stamps"], run["truth"])
    acc.add("truth", SHARED, run["stamps"][[5, 900]], np.array([1e3, 1e3]))
    acc.add("data", 0, run["stamps"], run["rate"][0])
    repeats = np.r_[100:110, 1500, 1500]
    assert acc.add("data", 0, run["stamps"][repeats], np.full(repeats.size, 1e3)) == 0
    acc.add("data", 1, run["stamps"][:-1], run["rate"][1, :-1])
    # A new time index twice in one message: the first arrival counts, the repeat is dropped.
    assert acc.add("data", 1, run["stamps"][[T - 1, T - 1]], np.array([run["rate"][1, -1], 1e3])) == 1
    acc.process(final=True)
    table = acc.instance_table()
    assert table["duplicates"].tolist() == [12, 1] and table["received"].tolist() == [T + 12, T + 1]
    assert acc.loss_totals()["truth"]["duplicates"] == 2
    error = run["rate"][:2] - run["truth"]
    window, fit_mask = steady_reference(run)
    np.testing.assert_allclose(table["error_mean"], error[:, window].mean(axis=1), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(table["error_std"], error[:, window].std(axis=1, ddof=1), rtol=1e-11)
    slope, intercept = np.polyfit(run["truth"][fit_mask], run["rate"][:2, fit_mask].T, 1)
    np.testing.assert_allclose(table["scale_factor"], slope, rtol=1e-10)
    np.testing.assert_allclose(table["bias"], intercept, rtol=1e-8, atol=1e-13)
    np.testing.assert_allclose(acc.ensemble_table()["rate_mean"], run["rate"][:2].mean(axis=0), rtol=1e-13)

    other = UqAccumulator(SETTINGS, origin_ns=T0)
    other.add("truth", SHARED, run["stamps"][:10], run["truth"][:10])
    other.add("data", 0, run["stamps"][[5]], np.array([0.5]))
    other.process(final=True)
    before = json.dumps(acc.to_dict())
    with pytest.raises(ValueError, match="both parts hold samples of data instance 0 at the same times"):
        acc.merge(other)
    assert json.dumps(acc.to_dict()) == before  # the refused merge changed nothing


def test_steady_window_statistics_and_their_merge_over_a_time_split() -> None:
    """The steady window [5 s, 9 s) at 1 kHz holds exactly the 4000 samples k = 5000 ... 8999 of each instance,
    fed in shuffled chunks; a split of the run at k = 7000 on two hosts, one shipped as JSON, merges into the
    same statistics, and merging the second half twice is refused. Power: a window one sample off changes the
    count (asserted exactly); the transient 5·exp(−t/0.5) left in would move the mean by far more than 1e-12."""
    rng = np.random.default_rng(31)
    n, times, period_ns = 4, 10_000, 1_000_000
    origin = T0
    k = np.arange(times)
    series = 5.0 * np.exp(-k * 1e-3 / 0.5) + rng.normal(0.02, 0.01, (n, times))
    settings = UqSettings(period_ns, steady_start=5.0, steady_end=9.0)
    stamps = origin + k * period_ns

    def part(times_of_part: np.ndarray, shuffle: bool) -> UqAccumulator:
        acc = UqAccumulator(settings, origin_ns=origin)
        acc.add("truth", SHARED, stamps, np.zeros(times))
        for instance in range(n):
            chosen = rng.permutation(times_of_part) if shuffle else times_of_part
            for chunk in np.array_split(chosen, 7):
                acc.add("data", instance, stamps[chunk], series[instance, chunk])
            acc.process()
        acc.process(final=True)
        return acc

    whole = part(k, shuffle=True)
    assert whole.window == (whole.origin_index + 5000, whole.origin_index + 9000)
    steady = series[:, 5000:9000]
    table = whole.instance_table()
    np.testing.assert_array_equal(table["steady_count"], np.full(n, 4000))
    for name in ("error", "rate"):
        np.testing.assert_allclose(table[f"{name}_mean"], steady.mean(axis=1), rtol=1e-12)
        np.testing.assert_allclose(table[f"{name}_std"], steady.std(axis=1, ddof=1), rtol=1e-12)
    first_half, second_half = part(k[:7000], shuffle=False), part(k[7000:], shuffle=False)
    restored = UqAccumulator.from_dict(json.loads(json.dumps(second_half.to_dict())))
    merged = first_half.merge(restored).instance_table()
    for name in ("steady_count", "error_mean", "error_std", "rate_mean", "rate_std"):
        np.testing.assert_allclose(merged[name], table[name], rtol=1e-12, err_msg=name)
    with pytest.raises(ValueError, match="same times"):
        first_half.merge(second_half)
    with pytest.raises(ValueError, match=r"steady_end=9\.0 s must be greater than steady_start=9\.0 s"):
        UqSettings(period_ns, steady_start=9.0, steady_end=9.0)


def test_sustained_loss_keeps_coverage_bounded_and_every_count_exact() -> None:
    """Issue 9 soak finding: one coverage interval per loss event made an overloaded run's state grow.

    A stream that loses one sample in three for 30,000 indices (10,000 loss events, ten times the coverage
    bound) must keep at most MAX_COVERAGE_INTERVALS intervals, give exact counts (missing, holes, received)
    computed here from the mask with numpy, list the first holes in the report, keep the state (JSON) from
    growing over the run, survive a JSON round trip, and count a sample that arrives for a
    sealed index as expired (not as new, not as a duplicate). On the code before sealing the interval count
    is 10,000 and the state grows threefold.
    """
    from gyro_uq.stats.counters import MAX_COVERAGE_INTERVALS

    total = 30_000
    k = np.arange(1, total + 1)
    sent = k % 3 != 0  # k = 3, 6, 9, ... never arrive
    settings = UqSettings(P, late_after=0.5, ensemble_window=2.0, convergence_max_points=600)
    acc = UqAccumulator(settings, origin_ns=T0)
    sizes = {}
    for start in range(0, total, 1000):
        part = slice(start, start + 1000)
        keep = sent[part]
        acc.add("truth", SHARED, (T0 + k[part] * P)[keep], np.ones(int(keep.sum())))
        acc.add("data", 0, (T0 + k[part] * P)[keep], np.ones(int(keep.sum())))
        acc.process()
        through = acc.publishable_through()
        if through is not None:
            acc.mark_published(through)  # as the node does after each publish: the window releases rows
        sizes[start + 1000] = len(json.dumps(acc.to_dict()))
    counters = acc.counters[("data", 0)]
    newest = int(k[sent][-1])
    expected_missing = int(np.count_nonzero(~sent[:newest]))
    assert counters.coverage.starts.size <= MAX_COVERAGE_INTERVALS
    assert counters.received == counters.distinct == int(sent.sum())
    assert counters.missing == expected_missing and counters.holes == expected_missing  # each hole is one index
    entry = acc.summary()["loss_per_instance"]["data/0"]
    assert entry["missing_ranges_total"] == expected_missing
    assert entry["missing_ranges"][:3] == [[3, 3], [6, 6], [9, 9]]
    # Bounded, not growing: the state oscillates below the interval bound (sealing runs when it is passed), so
    # the largest state of the second half is no larger than that of the first (linear growth: twice as large).
    first_half = max(v for at, v in sizes.items() if at <= total // 2)
    second_half = max(v for at, v in sizes.items() if at > total // 2)
    assert second_half <= 1.1 * first_half, sizes
    again = UqAccumulator.from_dict(json.loads(json.dumps(acc.to_dict())))
    assert again.counters[("data", 0)].as_dict() == counters.as_dict()
    acc.add("data", 0, np.array([T0 + 3 * P]), np.array([1.0]))  # index 3: long sealed, never received
    assert counters.expired == 1 and counters.duplicates == 0 and counters.distinct == int(sent.sum())


def test_invalid_samples_are_counted_and_enter_no_statistic_and_the_count_survives_a_merge() -> None:
    """Samples marked "no estimate" (REP-145) or non-finite arrive (they are not missing) but are not used.

    Instance 0 has 40 marked samples carrying 1e3 rad/s and 3 NaN samples; the statistics must equal numpy's
    over the other samples. Power: the marked values, if used, would move instance 0's error mean by
    40·1e3/1600 = 25 rad/s against a tolerance of 1e-12. The count survives to_dict/from_dict and a merge.
    """
    run = make_run()
    marked = np.zeros((N, T), bool)
    marked[0, 300:340] = True
    nan_rows = np.array([500, 501, 1200])
    published = np.where(marked, 1e3, run["rate"])
    published[0, nan_rows] = np.nan
    unused = marked.copy()
    unused[0, nan_rows] = True

    def part(instances: range) -> UqAccumulator:
        acc = UqAccumulator(SETTINGS, origin_ns=T0)
        acc.add("truth", SHARED, run["stamps"], run["truth"])
        for i in instances:
            acc.add("data", i, run["stamps"], published[i], ~marked[i])
        acc.process(final=True)
        return acc

    acc = part(range(N))
    table = acc.instance_table()
    assert table["invalid"].tolist() == unused.sum(axis=1).tolist() and table["received"].tolist() == [T] * N
    assert table["missing"].tolist() == [0] * N and acc.lossless()  # invalid is not lost
    assert acc.loss_totals()["data"]["invalid"] == 43
    error = np.where(unused, np.nan, run["rate"]) - run["truth"]
    window, fit_mask = steady_reference(run)
    np.testing.assert_allclose(table["error_mean"], np.nanmean(error[:, window], axis=1), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(table["error_std"], np.nanstd(error[:, window], axis=1, ddof=1), rtol=1e-11)
    used = fit_mask & ~unused[0]
    slope, intercept = np.polyfit(run["truth"][used], run["rate"][0, used], 1)
    assert table["scale_factor"][0] == pytest.approx(slope, rel=1e-10)
    assert table["bias"][0] == pytest.approx(intercept, rel=1e-8, abs=1e-13)
    ensemble = acc.ensemble_table()
    assert ensemble["count"].tolist() == (N - unused.sum(axis=0)).tolist()
    np.testing.assert_allclose(ensemble["error_mean"], np.nanmean(error, axis=0), rtol=0, atol=1e-12)

    merged = UqAccumulator.from_dict(json.loads(json.dumps(part(range(0, 5)).to_dict())))
    merged.merge(part(range(5, N)))
    assert merged.instance_table()["invalid"].tolist() == table["invalid"].tolist()
    with pytest.raises(ValueError, match="valid has 2 entries for 3 samples"):
        acc.add("data", 0, run["stamps"][:3], run["rate"][0, :3], [True, False])
