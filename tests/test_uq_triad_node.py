"""The UQ node with ``axes:=xyz`` over DDS, fed by a synthetic triad publisher (not the emulator).

A test node publishes, for two instances, one sensor_msgs/Imu per sample on ``imu/data`` and
``imu/data_raw`` with all three components (per-axis biases, scale factors and noise levels that differ
between the axes and between the channels), the shared truth vector on ``truth/angular_velocity`` and each
instance's ``true_parameters`` (gyro_001 announces ``axes`` z: the node must say that it disagrees).
The UQ node records the run; its summary, its per-axis topics and the statistics recomputed from its bag
are checked against the numbers computed here with numpy from the published arrays.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from node_processes import running, stop
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64MultiArray

from gyro_uq.analysis.analyze import compare_summaries
from gyro_uq.analysis.bag_data import load_gyro_bag, offline_accumulator
from gyro_uq.bag.reader import BagReader
from gyro_uq.online.messages import INSTANCE_FIELDS, STATUS_NAME, multiarray_to_table

pytestmark = pytest.mark.dds

UQ = [sys.executable, "-m", "gyro_uq"]
P = 5_000_000  # ns, 200 Hz
K = 360  # samples per instance (1.8 s)
STEP = 200  # sample at which the truth vector steps; the steady window is [0.1 s, STEP·P)
NAMESPACES = ("gyro_000", "gyro_001")
INVALID = range(50, 60)  # samples of gyro_001's imu/data marked "no estimate" (REP-145), carrying 0.0
NOISE = {"data": np.array([1e-3, 2e-3, 4e-3]), "raw": np.array([3e-3, 1.5e-3, 0.5e-3])}  # rad/s, x, y, z
BIAS = {"data": np.array([0.02, -0.04, 0.01]), "raw": np.array([-0.1, 0.05, 0.2])}  # rad/s


def synthetic_run(seed: int = 9) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    k = np.arange(1, K + 1)
    truth = np.where((k < STEP)[:, None], [0.5, -0.3, 1.0], [-0.5, 0.6, 2.0])  # (K, 3) rad/s
    rates = {}
    for channel in ("data", "raw"):
        bias = BIAS[channel] + rng.normal(0.0, 0.01, (len(NAMESPACES), 3))
        scale = 1.0 + rng.normal(0.0, 0.02, (len(NAMESPACES), 3))
        noise = rng.normal(0.0, NOISE[channel], (len(NAMESPACES), K, 3))
        rates[channel] = bias[:, None] + scale[:, None] * truth[None] + noise  # (N, K, 3)
    invalid = {channel: np.zeros((len(NAMESPACES), K), bool) for channel in rates}
    invalid["data"][1, list(INVALID)] = True
    return {"k": k, "truth": truth, "rates": rates, "invalid": invalid}


@pytest.fixture
def source() -> Iterator[Node]:
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("triad_test_source", context=context)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def spin_until(executor: SingleThreadedExecutor, condition: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        executor.spin_once(timeout_sec=0.02)
    return bool(condition())


def imu_message(stamp_ns: int, vector: np.ndarray, variance: np.ndarray, valid: bool = True) -> bytes:
    msg = Imu()
    msg.header.frame_id = "imu_link"
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = (float(v) for v in vector)
    msg.angular_velocity_covariance = [float(variance[i // 3]) if i % 4 == 0 else 0.0 for i in range(9)]
    if not valid:  # as the emulator publishes a settling instance: a placeholder rate, no estimate
        msg.angular_velocity.x = msg.angular_velocity.y = msg.angular_velocity.z = 0.0
        msg.angular_velocity_covariance[0] = -1.0
    msg.orientation_covariance[0] = msg.linear_acceleration_covariance[0] = -1.0
    return serialize_message(msg)


def test_uq_node_with_axes_xyz_publishes_and_summarises_per_axis_statistics(source: Node, tmp_path: Path) -> None:
    run = synthetic_run()
    t0 = time.time_ns() // P * P  # the run's time origin: sample k is stamped t0 + k·P
    reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    imu = {
        (channel, i): source.create_publisher(Imu, f"/{ns}/{topic}", reliable)
        for channel, topic in (("data", "imu/data"), ("raw", "imu/data_raw"))
        for i, ns in enumerate(NAMESPACES)
    }
    truth_publisher = source.create_publisher(Vector3Stamped, f"/{NAMESPACES[0]}/truth/angular_velocity", reliable)
    announcements = []
    for i, (ns, axes) in enumerate(zip(NAMESPACES, ("xyz", "z"), strict=True)):
        publisher = source.create_publisher(DiagnosticStatus, f"/{ns}/true_parameters", latched)
        values = {"model": "mass_spring", "seed": "3", "instance": str(i), "axes": axes}
        publisher.publish(DiagnosticStatus(name=ns, values=[KeyValue(key=k, value=v) for k, v in values.items()]))
        announcements.append(publisher)
    statuses: list[DiagnosticStatus] = []
    tables: dict[str, list[dict[str, np.ndarray]]] = {}

    def on_diagnostics(msg: DiagnosticArray) -> None:
        statuses.extend(s for s in msg.status if s.name == STATUS_NAME)

    def on_table(topic: str) -> Any:
        return lambda msg: tables.setdefault(topic, []).append(multiarray_to_table(msg))

    source.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 50)
    for topic in ("/gyro_uq/data/y/instances", "/gyro_uq/raw/z/instances"):
        source.create_subscription(Float64MultiArray, topic, on_table(topic), 50)
    executor = SingleThreadedExecutor(context=source.context)
    executor.add_node(source)
    bag = tmp_path / "bag"
    # discovery_period 60 s: the same-process recorder (record_all) polls the graph once, at start, before
    # this test's publishers are visible, so it can select the shared truth topic only after the run. The
    # node subscribes to its fixed namespaces at start and must record that truth itself from the first
    # message. A bag whose truth waits for the recorder's discovery (as before: a CI run lost its first
    # 12 truth samples that way) holds no truth here and the offline comparison below has 0 rows.
    with running(UQ, "-p", "axes:=xyz", "-p", "instances:=2", "-p", f"time_origin_ns:={t0}", "-p", "steady_end:=1.0",
                 "-p", "publish_period:=0.25", "-p", f"summary_dir:={tmp_path}", "-p", "discovery_period:=60.0",
                 "-p", f"record_path:={bag}") as uq:  # fmt: skip
        everything = [*imu.values(), truth_publisher, *announcements]
        assert spin_until(executor, lambda: all(p.get_subscription_count() > 0 for p in everything), 30.0), (
            "the UQ node never subscribed"
        )
        time.sleep(0.3)
        start = time.monotonic()
        for n, k in enumerate(run["k"].tolist()):
            stamp = t0 + k * P
            truth = Vector3Stamped()
            truth.header.stamp.sec, truth.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            truth.vector.x, truth.vector.y, truth.vector.z = (float(v) for v in run["truth"][n])
            truth_publisher.publish(serialize_message(truth))
            for (channel, i), publisher in imu.items():
                valid = not run["invalid"][channel][i, n]
                publisher.publish(imu_message(stamp, run["rates"][channel][i, n], NOISE[channel] ** 2, valid))
            executor.spin_once(timeout_sec=max(0.0, start + (n + 1) * 0.005 - time.monotonic()))

        def all_received() -> bool:
            return any(int(dict((v.key, v.value) for v in s.values).get("data.received", 0)) == 2 * K for s in statuses)

        assert spin_until(executor, all_received, 20.0), [s.message for s in statuses[-3:]]
        time.sleep(0.5)
        spin_until(executor, lambda: False, 0.6)  # the tables of the last publish period
        code, log = stop(uq)
    assert code == 0, log
    assert "Traceback" not in log
    assert "gyro_001 announces axes='z'" in log  # the announced-axes check

    summary = json.loads((tmp_path / "uq_summary.json").read_text())
    assert summary["settings"]["axes"] == "xyz" and summary["lossless"], summary["loss"]
    assert sorted(summary["channels"]) == [f"{c}/{a}" for c in ("data", "raw") for a in "xyz"]
    # Invalid samples arrived (not lost) and are not used: the references below leave them out. Were the
    # 0.0 placeholders used, gyro_001's data error_mean would move by about 10/180 of its true rate
    # (~0.03 to 0.1 rad/s), 10^10 times the tolerance.
    loss = summary["loss"]["data"]
    assert loss["received"] == 2 * K and loss["invalid"] == len(INVALID) and loss["matched"] == 2 * K - len(INVALID)
    assert summary["loss"]["raw"]["invalid"] == 0
    k, truth = run["k"], run["truth"]
    window, fit = (k >= 20) & (k < STEP), k >= 20
    for channel in ("data", "raw"):
        for a, axis in enumerate("xyz"):
            rate = np.where(run["invalid"][channel], np.nan, run["rates"][channel][:, :, a])
            error = rate - truth[None, :, a]
            table = summary["channels"][f"{channel}/{axis}"]["instances"]
            assert table["invalid"] == run["invalid"][channel].sum(axis=1).tolist()
            np.testing.assert_allclose(table["error_mean"], np.nanmean(error[:, window], axis=1), rtol=0, atol=1e-12)
            np.testing.assert_allclose(table["error_std"], np.nanstd(error[:, window], axis=1, ddof=1), rtol=1e-9)
            for i in range(len(NAMESPACES)):
                used = fit & ~run["invalid"][channel][i]
                design = np.column_stack((np.ones(int(used.sum())), truth[used, a]))
                coefficients, *_ = np.linalg.lstsq(design, rate[i, used], rcond=None)
                assert table["bias"][i] == pytest.approx(coefficients[0], rel=0, abs=1e-10)
                assert table["scale_factor"][i] == pytest.approx(coefficients[1], rel=1e-9)
            # The noise put in on this channel and axis (180 samples: within 25 %).
            np.testing.assert_allclose(table["error_std"], NOISE[channel][a], rtol=0.25)
            ensemble = summary["channels"][f"{channel}/{axis}"]["ensemble"]
            assert ensemble["time"][0] == pytest.approx(0.005) and len(ensemble["time"]) == K
            np.testing.assert_allclose(ensemble["error_mean"], np.nanmean(error, axis=0), rtol=0, atol=1e-12)

    # The per-axis topics carry the same tables (the last message is the final statistics).
    for topic, channel, a in (("/gyro_uq/data/y/instances", "data", 1), ("/gyro_uq/raw/z/instances", "raw", 2)):
        assert tables.get(topic), f"nothing received on {topic}"
        last = tables[topic][-1]
        assert list(last) == list(INSTANCE_FIELDS)
        expected = summary["channels"][f"{channel}/{'xyz'[a]}"]["instances"]["error_mean"]
        np.testing.assert_allclose(last["error_mean"], expected, rtol=1e-12)
    # /diagnostics: the axes, per-axis key/values, and the warning about gyro_001's announced axes.
    final = dict((v.key, v.value) for v in statuses[-1].values)
    assert final["axes"] == "xyz" and "data.x.bias.mean" in final and "raw.z.error_std.mean" in final
    assert float(final["data.y.error_mean.mean"]) == pytest.approx(
        np.mean(summary["channels"]["data/y"]["instances"]["error_mean"]), rel=1e-12
    )
    assert statuses[-1].level == DiagnosticStatus.WARN and "axes mismatch" in statuses[-1].message
    assert "gyro_001 (z)" in statuses[-1].message
    assert f"data: {len(INVALID)} invalid" in statuses[-1].message and final["data.invalid"] == str(len(INVALID))

    # The recorded bag recomputed offline: per-axis statistics equal the node's.
    with BagReader(bag) as reader:
        counts = {name: t.message_count for name, t in reader.topics.items()}
    assert counts[f"/{NAMESPACES[0]}/truth/angular_velocity"] == K, counts  # every truth sample, once
    recorded = load_gyro_bag(bag)
    assert recorded.axes() == "xyz"  # from the node's settings record
    offline = offline_accumulator(recorded).summary(include_state=False)
    assert offline["loss"]["data"]["invalid"] == len(INVALID)  # the bag keeps the marks
    comparison = compare_summaries(summary, offline)
    assert sorted(comparison) == sorted(summary["channels"])
    for channel, entry in comparison.items():
        assert entry["instances.compared"] == 2 and entry["ensemble.compared"] == K, channel
        worst = max(v for key, v in entry.items() if not key.endswith(("compared", "only_one_side")))
        assert worst < 1e-12, (channel, entry)
