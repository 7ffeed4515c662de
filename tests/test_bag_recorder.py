"""gyro_record: records topics published over DDS and finalizes the bag on SIGINT/SIGTERM."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import rclpy
import yaml
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.signals import SignalHandlerOptions
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import Imu
from std_msgs.msg import String

from gyro_uq.bag import BagReader, BagWriter, type_hash
from gyro_uq.bag.recorder import BagRecorder, RecordOptions

pytestmark = pytest.mark.dds

DISCOVERY_TIMEOUT_S = 20.0
PREFIX = f"/bagtest_{os.getpid()}"


def console_script(name: str) -> list[str]:
    """The console script that installing gyro_uq puts beside the interpreter (``.venv/bin/<name>``)."""
    path = Path(sys.executable).parent / name
    assert path.is_file(), f"{path} missing: install gyro_uq (scripts/setup) before running these tests"
    return [str(path)]


RECORD = console_script("gyro_record")


@pytest.fixture
def node() -> Iterator[Node]:
    context = Context()
    # No signal handlers: pytest keeps its own SIGINT handling.
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    test_node = rclpy.create_node("bag_recorder_test", context=context)
    yield test_node
    test_node.destroy_node()
    rclpy.try_shutdown(context=context)


def wait_for(condition: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return condition()


def start_recorder(args: list[str]) -> subprocess.Popen[str]:
    # A session of its own, so that signals go to the recorder's whole process group as from a shell.
    return subprocess.Popen(
        [*RECORD, *args],
        env=dict(os.environ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def stop(process: subprocess.Popen[str], sig: signal.Signals) -> tuple[int, str]:
    os.killpg(process.pid, sig)
    try:
        _, stderr = process.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        _, stderr = process.communicate()
        pytest.fail(f"recorder did not exit after {sig.name}: {stderr}")
    return process.returncode, stderr


def make_imu(i: int) -> Imu:
    msg = Imu()
    msg.header.frame_id = "gyro"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + i, 1000 * i
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = 0.01 * i, -0.5 * i, float(i)
    msg.angular_velocity_covariance = [float(i)] * 9
    return msg


def test_gyro_record_records_a_dds_topic_and_exits_zero_on_sigint(node: Node, tmp_path: Path) -> None:
    imu_topic, latched_topic = f"{PREFIX}/imu", f"{PREFIX}/latched"
    latched = node.create_publisher(
        String, latched_topic, QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    )
    # Published before the recorder exists: only a transient-local subscription receives it.
    latched.publish(String(data="configuration v1"))
    imu = node.create_publisher(Imu, imu_topic, 10)

    bag = tmp_path / "recorded"
    started_ns = time.time_ns()
    recorder = start_recorder(
        ["-o", str(bag), "--regex", f"{PREFIX}/.*", "--metadata", "seed=7", "instance=3", "--discovery-period", "0.1"]
    )
    try:
        assert wait_for(lambda: imu.get_subscription_count() > 0, DISCOVERY_TIMEOUT_S), "recorder never subscribed"
        for i in range(30):
            imu.publish(make_imu(i))
            time.sleep(0.01)
        # Reliable delivery; give the recorder time to take the last messages off the wire.
        time.sleep(1.0)
    finally:
        code, stderr = stop(recorder, signal.SIGINT)
    assert code == 0, stderr
    assert "Traceback" not in stderr
    assert "wrote 31 messages" in stderr

    with AnyReader([bag]) as reader:
        received = [(c.topic, reader.deserialize(raw, c.msgtype), t) for c, t, raw in reader.messages()]
        digests = {c.topic: c.digest for c in reader.connections}
    imu_received = [(m, t) for topic, m, t in received if topic == imu_topic]
    assert [
        (m.header.stamp.sec, m.header.stamp.nanosec, m.angular_velocity.z, m.angular_velocity.y)
        for m, _ in imu_received
    ] == [(100 + i, 1000 * i, float(i), -0.5 * i) for i in range(30)]
    assert [list(m.angular_velocity_covariance) for m, _ in imu_received] == [[float(i)] * 9 for i in range(30)]
    times = [t for _, t in imu_received]
    assert times == sorted(times) and started_ns < times[0] and times[-1] < time.time_ns()
    assert [m.data for topic, m, _ in received if topic == latched_topic] == ["configuration v1"]
    assert digests[imu_topic] == type_hash("sensor_msgs/msg/Imu")

    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert metadata["custom_data"] == {"seed": "7", "instance": "3"}
    topics = {t["topic_metadata"]["name"]: t["topic_metadata"] for t in metadata["topics_with_message_count"]}
    # What the publishers offered, as the graph reports it (history unknown to the graph).
    assert topics[latched_topic]["offered_qos_profiles"][0]["durability"] == "transient_local"
    assert topics[imu_topic]["offered_qos_profiles"][0]["reliability"] == "reliable"
    with BagReader(bag) as bag_reader:
        assert bag_reader.user_metadata == {"gyro_record": {"seed": "7", "instance": "3"}}


def test_gyro_record_finalizes_on_sigterm(tmp_path: Path) -> None:
    bag = tmp_path / "quiet"
    recorder = start_recorder(["-o", str(bag), "--topics", f"{PREFIX}/never_published"])
    time.sleep(1.5)
    code, stderr = stop(recorder, signal.SIGTERM)
    assert code == 0, stderr
    assert "Traceback" not in stderr
    with AnyReader([bag]) as reader:
        assert reader.message_count == 0


def test_gyro_record_stops_after_duration(tmp_path: Path) -> None:
    bag = tmp_path / "timed"
    result = subprocess.run(
        [*RECORD, "-o", str(bag), "--all", "--duration", "0.5"],
        env=dict(os.environ),
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert result.returncode == 0, result.stderr
    assert (bag / "metadata.yaml").is_file()


def test_gyro_record_reports_bad_arguments(tmp_path: Path) -> None:
    occupied = tmp_path / "occupied"
    occupied.mkdir()
    (occupied / "old_0.mcap").write_bytes(b"")
    cases = [
        (["-o", str(occupied), "--all"], f"output folder '{occupied}' exists and is not empty"),
        (["-o", str(tmp_path / "a")], "nothing to record"),
        (["-o", str(tmp_path / "b"), "--regex", "("], "invalid topic regex '('"),
        (["-o", str(tmp_path / "c"), "--all", "--metadata", "novalue"], "KEY=VALUE"),
        (["-o", str(tmp_path / "d"), "--all", "--duration", "-1"], "--duration must be positive"),
    ]
    for args, message in cases:
        result = subprocess.run([*RECORD, *args], env=dict(os.environ), capture_output=True, text=True, timeout=30)
        assert result.returncode == 2, (args, result.stderr)
        assert message in result.stderr, (args, result.stderr)
        assert "Traceback" not in result.stderr
    assert sorted(p.name for p in occupied.iterdir()) == ["old_0.mcap"]
    assert not (tmp_path / "a").exists()


def test_a_recorder_leaves_alone_a_topic_that_another_writer_of_the_bag_claimed(node: Node, tmp_path: Path) -> None:
    """Two subscribers writing one bag (the UQ node and its record_all recorder) record a topic once."""
    claimed, free = f"{PREFIX}/claimed", f"{PREFIX}/free"
    publishers = {topic: node.create_publisher(Imu, topic, 10) for topic in (claimed, free)}
    writer = BagWriter(tmp_path / "bag")
    assert writer.claim(claimed) and not writer.claim(claimed.lstrip("/"))  # the same topic, first caller only
    recorder = BagRecorder(
        writer, RecordOptions(patterns=(f"{PREFIX}/.*",), discovery_period_s=0.05), context=node.context
    )
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(recorder)
    try:
        deadline = time.monotonic() + DISCOVERY_TIMEOUT_S
        while publishers[free].get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert recorder.recorded_topics == [free]
        assert publishers[claimed].get_subscription_count() == 0
        assert not writer.claim(free)  # the recorder claimed what it records
    finally:
        executor.shutdown()
        recorder.destroy_node()
        writer.close()
