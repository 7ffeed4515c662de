"""The UQ node over DDS: a live run with the emulator, its bag, its topics, playback, signals, SIGKILL.

The live run is the demo's pipeline (:func:`gyro_uq.demo.run_demo`: UQ node recording in-process, emulator on
a /clock that starts once every topic is matched), small: 3 instances, 3 s of model time.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Vector3Stamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.signals import SignalHandlerOptions
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64MultiArray

from gyro_sim.messages import true_parameters_status
from gyro_uq.bag import BagReader
from gyro_uq.demo import DemoOptions, DemoResult, run_demo
from gyro_uq.online.messages import ENSEMBLE_FIELDS, INSTANCE_FIELDS, STATUS_NAME, multiarray_to_table

pytestmark = pytest.mark.dds

N = 3
DURATION = 3.0
TIMEOUT_S = 30.0
UQ = [sys.executable, "-m", "gyro_uq"]


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> DemoResult:
    out = tmp_path_factory.mktemp("uq_live")
    return run_demo(DemoOptions(instances=N, duration=DURATION, out=out, seed=7, analysis=False, progress=False))


def wait_for(condition: Any, timeout_s: float = TIMEOUT_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return bool(condition())


def start(command: list[str], log: Path) -> subprocess.Popen[str]:
    # Its own session: signals go to the whole process group, as from a shell.
    return subprocess.Popen(command, env=dict(os.environ), stdout=log.open("w"), stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)  # fmt: skip


def stop(process: subprocess.Popen[str], sig: signal.Signals = signal.SIGINT) -> int:
    os.killpg(process.pid, sig)
    try:
        return process.wait(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        pytest.fail(f"process did not exit after {sig.name}")


def summary_of(path: Path) -> dict[str, Any]:
    return json.loads((path / "uq_summary.json").read_text())


# ---------------------------------------------------------------------------------------------- live run


def test_live_run_receives_every_published_sample_and_reports_no_loss(live: DemoResult) -> None:
    assert live.returncodes == {"emulator": 0, "uq": 0}
    assert "Traceback" not in (live.out / "logs" / "uq.log").read_text()
    per_instance = live.expected_per_instance
    assert per_instance is not None and per_instance == pytest.approx(DURATION * 200, abs=2)
    summary = summary_of(live.out)
    assert summary["lossless"] and live.complete
    for stream in ("data", "raw"):
        loss = summary["loss"][stream]
        assert loss["received"] == loss["matched"] == N * per_instance
        assert loss["missing"] == loss["duplicates"] == loss["unmatched"] == loss["missing_start"] == 0
    assert summary["loss"]["truth"]["received"] == per_instance
    data = summary["channels"]["data"]
    assert data["instances"]["instance"] == list(range(N))
    # Steady window 0.1 s to the input step at half the run; the fit sees both levels and so a scale factor.
    assert all(n == pytest.approx((DURATION / 2 - 0.1) * 200, abs=2) for n in data["instances"]["steady_count"])
    assert all(abs(s - 1.0) < 1e-3 for s in data["instances"]["scale_factor"])
    assert all(abs(e) < 0.01 for e in data["instances"]["error_mean"])
    assert (live.out / "uq_summary.md").read_text().count("No sample was lost") == 1


def test_statistics_topics_carry_the_documented_tables(live: DemoResult) -> None:
    summary = summary_of(live.out)["channels"]["data"]
    tables: dict[str, list[dict[str, np.ndarray]]] = {}
    statuses: list[DiagnosticStatus] = []
    with BagReader(live.bag) as reader:
        for msg in reader.messages():
            if msg.topic.startswith("/gyro_uq/"):
                table = multiarray_to_table(deserialize_message(msg.data, Float64MultiArray))
                tables.setdefault(msg.topic, []).append(table)
            elif msg.topic == "/diagnostics":
                statuses += [s for s in deserialize_message(msg.data, DiagnosticArray).status if s.name == STATUS_NAME]
    assert set(tables) >= {
        "/gyro_uq/data/ensemble",
        "/gyro_uq/data/instances",
        "/gyro_uq/raw/ensemble",
        "/gyro_uq/data/convergence/time_points",
        "/gyro_uq/data/convergence/paths",
    }
    # Each time index is published once, when final; the rows are the final statistics, except where a
    # sample arrived late (after its row was sent: counted, and then in the final statistics only).
    rows = tables["/gyro_uq/data/ensemble"]
    assert list(rows[0]) == list(ENSEMBLE_FIELDS)
    index = np.concatenate([r["time_index"] for r in rows])
    assert index.tolist() == summary["ensemble"]["time_index"]
    late = summary_of(live.out)["late"]
    complete = np.concatenate([r["count"] for r in rows]) == np.array(summary["ensemble"]["count"])
    assert np.count_nonzero(~complete) <= late
    for field in ("count", "rate_mean", "error_std"):
        published = np.concatenate([r[field] for r in rows])[complete]
        final = np.array([np.nan if v is None else v for v in summary["ensemble"][field]])[complete]
        np.testing.assert_allclose(published, final, rtol=1e-12)
    last = tables["/gyro_uq/data/instances"][-1]
    assert list(last) == list(INSTANCE_FIELDS)
    np.testing.assert_allclose(last["bias"], summary["instances"]["bias"], rtol=1e-12)
    # /diagnostics: the UQ node's status, OK without loss, with the loss counters as key/values.
    final_status = statuses[-1]
    values = {kv.key: kv.value for kv in final_status.values}
    if late == 0:
        assert final_status.level == DiagnosticStatus.OK, final_status.message
    else:
        assert final_status.level == DiagnosticStatus.WARN and "late" in final_status.message
    assert int(values["data.received"]) == N * live.expected_per_instance
    assert int(values["data.missing"]) == 0


def imu_fields(msg: Any) -> tuple[Any, ...]:
    return (int(msg.header.stamp.sec), int(msg.header.stamp.nanosec), str(msg.header.frame_id),
            float(msg.angular_velocity.z), tuple(float(v) for v in msg.angular_velocity_covariance))  # fmt: skip


def test_bag_is_read_alike_by_rosbags_and_mcap_ros2(live: DemoResult) -> None:
    topic = "/gyro_001/imu/data"
    with BagReader(live.bag) as reader:
        expected = [imu_fields(m.message) for m in reader.decoded_messages([topic])]
        topics = reader.topics
        records = reader.user_metadata
        assert not reader.truncated and reader.profile == "ros2"
    assert len(expected) == live.expected_per_instance
    assert {
        f"/gyro_00{i}/{name}"
        for i in range(N)
        for name in ("imu/data", "imu/data_raw", "truth/angular_velocity", "true_parameters")
    } <= set(topics)
    assert {"/diagnostics", "/gyro_uq/data/ensemble"} <= set(topics)
    assert topics[topic].type_description_hash.startswith("RIHS01_")
    assert topics["/gyro_000/true_parameters"].offered_qos_profiles[0].durability == "transient_local"

    with AnyReader([live.bag]) as reader:  # the folder, with metadata.yaml
        connection = next(c for c in reader.connections if c.topic == topic)
        got = [imu_fields(reader.deserialize(raw, connection.msgtype)) for _, _, raw in reader.messages([connection])]
    assert got == expected
    mcap_path = next(live.bag.glob("*.mcap"))
    with Rosbag2Reader(mcap_path) as reader:  # the bare .mcap file
        store = get_typestore(Stores.EMPTY)
        connection = next(c for c in reader.connections if c.topic == topic)
        store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        got = [imu_fields(store.deserialize_cdr(raw, connection.msgtype))
               for _, _, raw in reader.messages([connection])]  # fmt: skip
    assert got == expected
    with mcap_path.open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        got = [imu_fields(d) for _, c, _, d in reader.iter_decoded_messages(topics=[topic], log_time_order=False)]
        summary = reader.get_summary()
    assert got == expected
    assert summary is not None and {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert yaml.safe_load((live.bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["version"] == 9

    # The seed and every instance's true parameters are MCAP metadata records.
    assert records["gyro_sim/run"]["seed"] == "7"
    mismatch = [float(records[f"gyro_sim/true_parameters/gyro_00{i}"]["frequency_mismatch"]) for i in range(N)]
    assert len(set(mismatch)) == N, "the instances are randomised"
    assert all(records[f"gyro_sim/true_parameters/gyro_00{i}"]["seed"] == "7" for i in range(N))
    assert json.loads(records["gyro_uq/settings"]["uq_settings"])["settle_time"] == 0.1
    assert json.loads(records["gyro_uq/summary"]["json"])["lossless"] is True


# ---------------------------------------------------------------------------------------------- playback


def test_playing_the_recording_into_a_fresh_uq_node_gives_the_live_statistics(live: DemoResult, tmp_path: Path) -> None:
    with BagReader(live.bag) as reader:
        parameters = json.loads(reader.user_metadata["gyro_uq/settings"]["parameters"])
    parameters.update(record_path="", summary_dir=str(tmp_path))
    args = []
    for name, value in parameters.items():
        if isinstance(value, list):
            text = "[" + ",".join(repr(v) for v in value) + "]"
        elif isinstance(value, bool):
            text = str(value).lower()
        else:
            text = repr(value) if isinstance(value, float) else (str(value) or "''")
        args += ["-p", f"{name}:={text}"]
    uq = start([*UQ, "--ros-args", *args], tmp_path / "uq.log")
    # Exactly the topics the UQ node subscribes to (shared truth: gyro_000's), so that the player can wait
    # for every one of them to be matched before the first message.
    topics = [f"/gyro_00{i}/{n}" for i in range(N) for n in ("imu/data", "imu/data_raw", "true_parameters")]
    topics.append("/gyro_000/truth/angular_velocity")
    player = subprocess.run(
        [str(Path(sys.executable).parent / "gyro_play"), str(live.bag), "--rate", "2", "--topics", *topics,
         "--wait-for-subscribers", str(TIMEOUT_S), "--wait-for-all-acked", "5"],
        env=dict(os.environ), capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert player.returncode == 0, player.stderr
    time.sleep(1.5)  # the node's process timer takes the last batch
    assert stop(uq) == 0, (tmp_path / "uq.log").read_text()
    played, recorded = summary_of(tmp_path), summary_of(live.out)
    # Equal up to rounding: the batches (and so the order of the Chan merges) differ between the two runs;
    # 1e-12 rad/s is far below any physical effect, and the bias (a difference of two means) needs the atol.
    assert played["lossless"], played["loss"]
    assert played["origin_ns"] == recorded["origin_ns"]
    for channel in ("data", "raw"):
        a, b = played["channels"][channel], recorded["channels"][channel]
        for name in (
            "received",
            "missing",
            "steady_count",
            "error_mean",
            "error_std",
            "rate_mean",
            "bias",
            "scale_factor",
            "bias_stderr",
            "scale_factor_stderr",
        ):
            np.testing.assert_allclose(np.array(a["instances"][name], float), np.array(b["instances"][name], float),
                                       rtol=1e-10, atol=1e-12, err_msg=f"{channel} {name}")  # fmt: skip
        for name in ("time_index", "count", "rate_mean", "rate_std", "error_mean", "error_std"):
            np.testing.assert_allclose(np.array(a["ensemble"][name], float), np.array(b["ensemble"][name], float),
                                       rtol=1e-10, atol=1e-12, err_msg=f"{channel} ensemble {name}")  # fmt: skip
        np.testing.assert_allclose(np.array(a["path_convergence"]["mean"], float),
                                   np.array(b["path_convergence"]["mean"], float), rtol=1e-12)  # fmt: skip


# ---------------------------------------------------------------------------------------------- signals, crash


@pytest.fixture
def publisher_node() -> Iterator[Node]:
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("uq_node_test_source", context=context)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def publish_samples(
    node: Node, seconds: float, namespaces: list[str], during: tuple[float, Callable[[], None]] | None = None
) -> int:
    """Imu + truth at 200 Hz on the emulator's topic names; returns the samples published per instance.

    ``during`` (t, action): ``action()`` once t [s] after the first sample (e.g. announce true_parameters late).
    """
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    imu = [node.create_publisher(Imu, f"/{ns}/imu/data", qos) for ns in namespaces]
    truth = node.create_publisher(Vector3Stamped, f"/{namespaces[0]}/truth/angular_velocity", qos)
    assert wait_for(lambda: all(p.get_subscription_count() > 0 for p in [*imu, truth])), "UQ node never subscribed"
    time.sleep(0.5)
    t0 = time.time_ns()
    k = 0
    start_wall = time.monotonic()
    while time.monotonic() - start_wall < seconds:
        if during is not None and time.monotonic() - start_wall >= during[0]:
            during[1]()
            during = None
        k += 1
        stamp = t0 + k * 5_000_000
        msg = Imu()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        v = Vector3Stamped(header=msg.header)
        v.vector.z = 1.0
        truth.publish(serialize_message(v))
        for i, publisher in enumerate(imu):
            msg.angular_velocity.z = 1.0 + 0.01 * i
            publisher.publish(serialize_message(msg))
        time.sleep(max(0.0, start_wall + k * 0.005 - time.monotonic()))
    return k


def test_sigterm_finishes_the_bag_and_summary_and_exits_zero(publisher_node: Node, tmp_path: Path) -> None:
    uq = start([*UQ, "--ros-args", "-p", "instances:=2", "-p", "raw_topic:=''",
                "-p", f"record_path:={tmp_path / 'bag'}", "-p", f"summary_dir:={tmp_path}"],
               tmp_path / "uq.log")  # fmt: skip
    samples = publish_samples(publisher_node, 1.5, ["gyro_000", "gyro_001"])
    time.sleep(1.0)
    assert stop(uq, signal.SIGTERM) == 0
    log = (tmp_path / "uq.log").read_text()
    assert "Traceback" not in log
    assert (tmp_path / "bag" / "metadata.yaml").is_file()
    summary = summary_of(tmp_path)
    assert summary["loss"]["data"]["received"] == 2 * samples
    assert summary["lossless"]
    with BagReader(tmp_path / "bag") as reader:
        assert reader.topics["/gyro_000/imu/data"].message_count == samples


def test_invalid_parameters_exit_two_with_a_message(tmp_path: Path) -> None:
    result = subprocess.run([*UQ, "--ros-args", "-p", "truth_mode:=bogus"], env=dict(os.environ), capture_output=True,
                            text=True, timeout=60)  # fmt: skip
    assert result.returncode == 2
    assert "truth_mode='bogus' is not allowed" in result.stderr + result.stdout
    assert "Traceback" not in result.stderr


def test_sigkill_while_recording_leaves_every_chunk_written_before(publisher_node: Node, tmp_path: Path) -> None:
    flush = 0.25
    uq = start([*UQ, "--ros-args", "-p", "instances:=2", "-p", "raw_topic:=''",
                "-p", f"record_path:={tmp_path / 'bag'}", "-p", f"record_flush_interval:={flush}"],
               tmp_path / "uq.log")  # fmt: skip
    samples = publish_samples(publisher_node, 2.0, ["gyro_000", "gyro_001"])
    killed_at = time.time_ns()
    os.killpg(uq.pid, signal.SIGKILL)
    uq.wait(timeout=TIMEOUT_S)
    with BagReader(tmp_path / "bag") as reader:
        assert reader.truncated
        # metadata.yaml (written at the start, rewritten at each split) lists only closed files: none here.
        assert reader.metadata is not None and not reader.metadata_complete
        for ns in ("gyro_000", "gyro_001"):
            stamps = [m.message.header.stamp.sec * 10**9 + m.message.header.stamp.nanosec
                      for m in reader.decoded_messages([f"/{ns}/imu/data"])]  # fmt: skip
            # Contiguous from the first sample: nothing inside the recovered part is missing ...
            assert np.all(np.diff(stamps) == 5_000_000), ns
            # ... and at most the open chunk (flush interval, plus the flush timer's period and delivery) is lost.
            assert killed_at - stamps[-1] < (flush + 0.5) * 1e9, (ns, (killed_at - stamps[-1]) / 1e9)
            assert len(stamps) >= samples - (flush + 0.5) * 200


def test_gyro_record_stores_true_parameters_as_metadata_records(publisher_node: Node, tmp_path: Path) -> None:
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    publishers = []
    for i in range(2):
        publisher = publisher_node.create_publisher(DiagnosticStatus, f"/gyro_00{i}/true_parameters", latched)
        publisher.publish(true_parameters_status(f"gyro_00{i}", "mass_spring", 42, i, {"frequency_mismatch": 1e-4 * i}))
        publishers.append(publisher)
    record = start([str(Path(sys.executable).parent / "gyro_record"), "-o", str(tmp_path / "bag"), "--all",
                    "--parameters-metadata", ".*/true_parameters"], tmp_path / "record.log")  # fmt: skip
    assert wait_for(lambda: all(p.get_subscription_count() > 0 for p in publishers))
    time.sleep(1.0)  # the latched samples reach the new subscription
    assert stop(record) == 0, (tmp_path / "record.log").read_text()
    with BagReader(tmp_path / "bag") as reader:
        records = reader.user_metadata
    assert records["gyro_sim/run"] == {"model": "mass_spring", "seed": "42"}
    assert records["gyro_sim/true_parameters/gyro_001"]["frequency_mismatch"] == repr(1e-4)
    assert records["gyro_sim/true_parameters/gyro_000"]["instance"] == "0"


# ---------------------------------------------------------------------------------------------- liveness, restarts

EMULATOR = [str(Path(sys.executable).parent / "gyro_sim_node")]


def uq_statuses(node: Node) -> list[DiagnosticStatus]:
    """The UQ node's /diagnostics statuses, as they arrive (spin the node's executor to fill the list)."""
    received: list[DiagnosticStatus] = []

    def on_array(msg: DiagnosticArray) -> None:
        received.extend(s for s in msg.status if s.name == STATUS_NAME)

    node.create_subscription(DiagnosticArray, "/diagnostics", on_array, 50)
    return received


def spin_until(node: Node, condition: Any, timeout_s: float) -> bool:
    executor = rclpy.executors.SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if condition():
                return True
            executor.spin_once(timeout_sec=0.05)
        return bool(condition())
    finally:
        executor.remove_node(node)


def values_of(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def runs_on_its_own(s: DiagnosticStatus, segment: str) -> bool:
    """A status of ``segment`` past 400 samples with nothing lost but, at most, each stream's first sample.

    That one loss is real and not the node's: the emulator publishes from its first tick, and a writer that
    matches the node's reader a moment after the others never delivers that tick's sample (seen on a loaded
    machine, nothing held: "data: 1 missing_start, 1 unmatched; truth: 1 missing_start"). A gap, silence,
    duplicates, late samples or more at the start fail.
    """
    v = values_of(s)
    count = {k: int(n) for k, n in v.items() if k.startswith(("data.", "truth.")) and n.isdigit()}
    if v.get("segment") != segment or count.get("data.received", 0) <= 400:
        return False
    if s.level == DiagnosticStatus.OK:
        return True
    elsewhere = ("data.missing", "data.silent", "data.duplicates", "data.late", "truth.missing", "truth.silent")
    return (
        s.level == DiagnosticStatus.WARN
        and v.get("silent_streams") == "0"  # not the message: a segment's reason may say "after being silent"
        and not any(count.get(k, 0) for k in elsewhere)
        and count.get("data.missing_start", 0) <= 2  # one per instance
        and count.get("truth.missing_start", 0) <= 1
        and count.get("data.unmatched", 0) <= 2  # the data samples of the tick the truth lacks
    )


def counters_of(statuses: list[DiagnosticStatus]) -> list[Any]:
    """The last two statuses' level, message and counters, for a failure message."""
    shown = ("segment", "data.", "truth.")
    return [(s.level, s.message, {k: v for k, v in values_of(s).items() if k.startswith(shown)}) for s in statuses][-2:]


def test_a_killed_emulator_is_reported_silent_then_dead_and_a_restart_starts_a_new_segment(
    publisher_node: Node, tmp_path: Path
) -> None:
    """Defects 5 and 6 (restart) of issue 9. On the old code the status stayed OK, "no loss", after the
    SIGKILL (no WARN, no ERROR, no lost count), and the restarted emulator was merged into one run."""
    statuses = uq_statuses(publisher_node)
    uq = start([*UQ, "--ros-args", "-p", "instances:=2", "-p", "raw_topic:=''", "-p", "publish_period:=0.25",
                "-p", "stale_timeout:=1.0", "-p", "dead_timeout:=3.0", "-p", f"summary_dir:={tmp_path}"],
               tmp_path / "uq.log")  # fmt: skip
    emulator = start([*EMULATOR, "--ros-args", "-p", "instances:=2"], tmp_path / "emulator.log")
    try:
        ok = spin_until(publisher_node, lambda: any(runs_on_its_own(s, "0") for s in statuses), 60.0)
        assert ok, [(tmp_path / "uq.log").read_text(), (tmp_path / "emulator.log").read_text(), *counters_of(statuses)]
        os.killpg(emulator.pid, signal.SIGKILL)
        emulator.wait(timeout=TIMEOUT_S)
        killed = len(statuses)
        assert spin_until(publisher_node, lambda: any(s.level == DiagnosticStatus.ERROR for s in statuses[killed:]),
                          15.0), [s.message for s in statuses[killed:]]  # fmt: skip
        after = statuses[killed:]
        # The first silence report (a start loss may have made the status WARN before the kill).
        first_warn = next(i for i, s in enumerate(after) if s.level == DiagnosticStatus.WARN and "silent" in s.message)
        first_error = next(i for i, s in enumerate(after) if s.level == DiagnosticStatus.ERROR)
        assert first_warn < first_error and "silent" in after[first_warn].message
        assert "dead" in after[first_error].message
        lost = [int(values_of(s)["data.lost"]) for s in after[first_warn : first_error + 1]]
        # 2 instances at 200 Hz: about 400 overdue samples per second of silence, growing from report to report.
        assert lost[0] >= 2 * 200 * 1.0 * 0.9 and lost[-1] > lost[0] + 2 * 200 * 1.0, lost

        restarted = start([*EMULATOR, "--ros-args", "-p", "instances:=2"], tmp_path / "emulator2.log")
        emulator = restarted
        mark = len(statuses)

        # Segment 1 must run on its own (its own counts, no silence carried over) with every sample the node
        # received of the new run. Those may arrive before its true_parameters (on a loaded machine they did,
        # and the run was merged into segment 0, 2820 missing); the node holds them for the new segment
        # (restart_hold; the race forced in the next test, with no tolerance). The one loss allowed is the
        # emulator's own at its start (runs_on_its_own).
        assert spin_until(publisher_node, lambda: any(runs_on_its_own(s, "1") for s in statuses[mark:]), 60.0), (
            counters_of(statuses[mark:])
        )
    except BaseException:
        os.killpg(uq.pid, signal.SIGKILL)
        raise
    finally:
        if emulator.poll() is None:
            stop(emulator)
    assert stop(uq) == 0
    summary = summary_of(tmp_path)
    assert [s["index"] for s in summary["segments"]] == [0, 1]
    assert "true_parameters again" in summary["segment"]["reason"]
    ended = summary["earlier_segments"][0]
    assert ended["loss"]["data"]["silent"] > 2 * 200 * 3.0 * 0.9 and not ended["lossless"]
    assert summary["loss"]["data"]["received"] > 400


LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
PAIR = ["gyro_000", "gyro_001"]


def announce(node: Node, namespaces: list[str]) -> list[Any]:
    """An emulator process's true_parameters: new transient-local writers, one per instance (as at its start)."""
    publishers = []
    for i, ns in enumerate(namespaces):
        publisher = node.create_publisher(DiagnosticStatus, f"/{ns}/true_parameters", LATCHED)
        publisher.publish(true_parameters_status(ns, "mass_spring", 42, i, {"frequency_mismatch": 1e-4 * i}))
        publishers.append(publisher)
    return publishers


def silent_pause_uq(tmp_path: Path, restart_hold: float) -> subprocess.Popen[str]:
    return start([*UQ, "--ros-args", "-p", "instances:=2", "-p", "raw_topic:=''", "-p", "publish_period:=0.25",
                  "-p", "stale_timeout:=0.5", "-p", "dead_timeout:=1.0", "-p", f"restart_hold:={restart_hold}",
                  "-p", f"summary_dir:={tmp_path}"], tmp_path / "uq.log")  # fmt: skip


def test_a_restart_whose_samples_arrive_before_its_true_parameters_starts_a_segment_with_all_of_them(
    publisher_node: Node, tmp_path: Path
) -> None:
    """The race of the test above, forced: the restarted "emulator" publishes samples for 0.75 s (three process
    periods) before its true_parameters. Without the hold (``restart_hold:=0``, the code before it) those samples
    went to segment 0 at once, the instances were no longer silent when the announcement came, and the new run
    was merged into the old one, its gap counted missing (the failure of the test above on a loaded machine);
    had one instance's announcement come in time, the segment would have started without the other's first
    samples (missing_start, unmatched)."""
    uq = silent_pause_uq(tmp_path, restart_hold=3.0)
    try:
        old = announce(publisher_node, PAIR)
        first = publish_samples(publisher_node, 1.0, PAIR)
        for publisher in old:
            publisher_node.destroy_publisher(publisher)
        time.sleep(1.5)  # silent: stale (0.5 s), then dead (1 s)
        restarted: list[Any] = []  # the new writers, kept alive to the end
        second = publish_samples(
            publisher_node, 2.0, PAIR, during=(0.75, lambda: restarted.extend(announce(publisher_node, PAIR)))
        )
        time.sleep(0.5)
    except BaseException:
        os.killpg(uq.pid, signal.SIGKILL)
        raise
    assert stop(uq) == 0
    log = (tmp_path / "uq.log").read_text()
    summary = summary_of(tmp_path)
    assert [s["index"] for s in summary["segments"]] == [0, 1], (summary["segments"], log)
    assert "true_parameters again" in summary["segment"]["reason"] and "samples received up to" in log, log
    # Segment 1 holds every sample of the new run, none lost, and segment 0 none of them.
    data, truth = summary["loss"]["data"], summary["loss"]["truth"]
    assert data["received"] == data["matched"] == 2 * second and truth["received"] == second, (data, truth)
    assert data["missing"] == data["missing_start"] == data["unmatched"] == 0 and summary["lossless"], data
    assert summary["earlier_segments"][0]["loss"]["data"]["received"] == 2 * first


def test_samples_that_resume_without_new_true_parameters_join_the_segment_after_the_hold_and_the_gap_is_lost(
    publisher_node: Node, tmp_path: Path
) -> None:
    """The hold is bounded and loses nothing: samples that resume after a silence with no restart announced join
    the current segment once ``restart_hold`` has passed (while the node runs, not only at its stop), every one
    of them, and the samples not sent during the pause count as missing (real loss stays loss)."""
    statuses = uq_statuses(publisher_node)
    uq = silent_pause_uq(tmp_path, restart_hold=1.0)
    try:
        announce(publisher_node, PAIR)
        first = publish_samples(publisher_node, 1.0, PAIR)
        time.sleep(1.5)
        second = publish_samples(publisher_node, 2.0, PAIR)
        total = 2 * (first + second)

        def all_in_segment_zero(s: DiagnosticStatus) -> bool:
            v = values_of(s)
            return v.get("segment") == "0" and int(v.get("data.matched", 0)) == total

        assert spin_until(publisher_node, lambda: any(all_in_segment_zero(s) for s in statuses), 5.0), [
            {k: v for k, v in values_of(s).items() if k.startswith(("segment", "data."))} for s in statuses[-2:]
        ]
    except BaseException:
        os.killpg(uq.pid, signal.SIGKILL)
        raise
    assert stop(uq) == 0
    log = (tmp_path / "uq.log").read_text()
    assert "resumed after a silence without new true_parameters" in log, log
    summary = summary_of(tmp_path)
    assert [s["index"] for s in summary["segments"]] == [0]
    data = summary["loss"]["data"]
    assert data["received"] == data["matched"] == total and data["unmatched"] == 0, data
    # The pause: 1.5 s of sleep and publish_samples' 0.5 s before its first sample, 2 instances at 200 Hz.
    assert data["missing"] >= 2 * (2.0 * 200 - 1) and not summary["lossless"], data


def test_a_uq_node_aimed_at_instances_that_do_not_exist_says_it_received_nothing(
    publisher_node: Node, tmp_path: Path
) -> None:
    """Defect 6 (last part): emulator gyro_005... and a UQ node on gyro_000...: the old node wrote
    "0 instances ... No sample was lost"."""
    statuses = uq_statuses(publisher_node)
    emulator = start([*EMULATOR, "--ros-args", "-p", "instances:=5", "-p", "first_instance:=5"],
                     tmp_path / "emulator.log")  # fmt: skip
    uq = start([*UQ, "--ros-args", "-p", "instances:=5", "-p", "publish_period:=0.25", "-p", "stale_timeout:=1.0",
                "-p", f"summary_dir:={tmp_path}"], tmp_path / "uq.log")  # fmt: skip
    try:
        assert spin_until(publisher_node, lambda: any(
            s.level == DiagnosticStatus.WARN and "nothing received from 5 expected instances" in s.message
            for s in statuses
        ), 30.0), [s.message for s in statuses][-3:]  # fmt: skip
        time.sleep(2.0)
    except BaseException:
        os.killpg(uq.pid, signal.SIGKILL)
        raise
    finally:
        stop(emulator)
    assert stop(uq) == 0
    summary = summary_of(tmp_path)
    assert summary["received_nothing"] is True and summary["lossless"] is False
    assert summary["instances"] == [0, 1, 2, 3, 4]
    text = (tmp_path / "uq_summary.md").read_text()
    assert "Nothing was received" in text and "No sample was lost" not in text
