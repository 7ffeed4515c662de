"""The emulator node as a user runs it: the installed executable in a subprocess, observed over DDS.

Every test starts the real executable (``.venv/bin/gyro_sim_node``, ``python -m gyro_sim``, or the colcon-
built ``<prefix>/lib/gyro_sim/node`` found through the ament index) with an environment built from
os.environ, so the session's own ROS_DOMAIN_ID and localhost-only discovery (tests/conftest.py) apply, and
talks to it with rclpy from this process. Signals go to the child's process group.
"""

from __future__ import annotations

import math
import os
import re
import shutil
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
from node_processes import running, stop
from rcl_interfaces.srv import SetParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu

from gyro_sim.core.resonators import state_space
from gyro_sim.emulator import GyroEmulator
from gyro_sim.node_parameters import EmulatorSettings, parameter_values

pytestmark = pytest.mark.dds

VENV_BIN = Path(sys.executable).parent
NODE = [str(VENV_BIN / "gyro_sim_node")]
SOURCE = Path(__file__).resolve().parents[1] / "ros_ws" / "src"
# s: an upper bound on the first message after a start (the waits end as soon as it arrives): several sessions
# on one machine, and a first start on a cold kernel cache compiles its map layout (10 s to a few minutes
# under load; 60 s was exceeded on a loaded machine).
DISCOVERY = 240.0
NS = 1_000_000_000
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


# ---------------------------------------------------------------------------------------------- helpers


class Listener:
    """An rclpy node of this test process, in its own context, that records what it receives."""

    def __init__(self, context: Context, name: str) -> None:
        self.node = rclpy.create_node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def record(self, msg_type: type, topic: str, qos: QoSProfile = RELIABLE) -> list[tuple[float, Any]]:
        """Subscribe; the returned list fills with (receipt time [s, monotonic], message)."""
        received: list[tuple[float, Any]] = []
        self.node.create_subscription(msg_type, topic, lambda m: received.append((time.monotonic(), m)), qos)
        return received

    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return condition()

    def spin_for(self, duration: float) -> None:
        self.spin_until(lambda: False, duration)

    def set_parameters(self, **values: Any) -> list[Any]:
        """Call /gyro_sim/set_parameters; the SetParametersResult of each parameter."""
        client = self.node.create_client(SetParameters, "/gyro_sim/set_parameters")
        assert client.wait_for_service(timeout_sec=DISCOVERY), "set_parameters service not found"
        request = SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        )
        future = client.call_async(request)
        assert self.spin_until(future.done, DISCOVERY), "set_parameters did not answer"
        self.node.destroy_client(client)
        return list(future.result().results)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture(scope="module")
def context() -> Iterator[Context]:
    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture
def listener(context: Context, request: pytest.FixtureRequest) -> Iterator[Listener]:
    node = Listener(context, re.sub(r"\W", "_", f"test_{request.node.name[5:45]}_{os.getpid()}"))
    yield node
    node.close()


def stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = tuple(value) if isinstance(value, list) else value
    return out


def values_of(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def expected_raw(settings: EmulatorSettings, parameters: dict[str, float], rate: float) -> float:
    """Steady raw rate of an instance at a constant rate: |sense phasor| over the design's scale factor."""
    instance = state_space(settings.model, count=1, **parameters)
    design = state_space(settings.model, count=1, **settings.design)
    sense = (instance.steady_state_phasor(rate) @ instance.sense_pickoff)[0]
    nominal = design.sense_scale_factor()[0]
    return float(np.sign(np.real(sense * np.conj(nominal))) * abs(sense) / abs(nominal))


def true_parameters(statuses: list[tuple[float, DiagnosticStatus]], settings: EmulatorSettings) -> dict[str, float]:
    values = values_of(statuses[-1][1])
    return {name: float(values[name]) for name in settings.design}


# ---------------------------------------------------------------------------------------------- default run


PARAMS_FILE_OVERRIDES = {"instances": 1, "seed": 5}


@pytest.fixture(scope="module")
def default_run(context: Context) -> dict[str, Any]:
    """The example params file (installed share/ copy, found through the ament index) with N = 1.

    Records 3.5 s of every topic, then stops the node with SIGINT.
    """
    from ament_index_python.packages import get_package_share_directory

    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("AMENT_PREFIX_PATH", sys.prefix)  # the venv is the install prefix of the pip path
        params_file = Path(get_package_share_directory("gyro_sim")) / "config" / "gyro_sim.yaml"
    file_values = flatten(yaml.safe_load(params_file.read_text())["/**"]["ros__parameters"])
    settings = EmulatorSettings.from_values(parameter_values({**file_values, **PARAMS_FILE_OVERRIDES}))
    node = Listener(context, f"default_run_{os.getpid()}")
    topics = {
        "raw": node.record(Imu, "imu/data_raw"),
        "data": node.record(Imu, "imu/data"),
        "truth": node.record(Vector3Stamped, "truth/angular_velocity"),
        "parameters": node.record(DiagnosticStatus, "true_parameters", LATCHED),
        "diagnostics": node.record(DiagnosticArray, "/diagnostics", QoSProfile(depth=100)),
    }
    overrides = [arg for k, v in PARAMS_FILE_OVERRIDES.items() for arg in ("-p", f"{k}:={v}")]
    with running(NODE, "--params-file", str(params_file), *overrides) as process:
        assert node.spin_until(lambda: len(topics["data"]) > 0, DISCOVERY), "no imu/data message"
        node.spin_for(3.5)
        stopped = time.monotonic()
        code, output = stop(process, signal.SIGINT)
    node.spin_for(0.2)
    node.close()
    return {"settings": settings, "topics": topics, "code": code, "output": output, "stopped": stopped}


def test_message_rate_is_the_output_rate_and_stamps_are_the_sample_grid(default_run: dict) -> None:
    for name in ("raw", "data", "truth"):
        received = default_run["topics"][name]
        times = np.array([t for t, _ in received])
        # From half a second after the first message (discovery, first ticks) to the stop: messages the
        # listener handles after the stop carry late receipt times.
        window = times[(times >= times[0] + 0.5) & (times < default_run["stopped"])]
        rate = (window.size - 1) / (window[-1] - window[0])
        assert abs(rate / 200.0 - 1.0) < 0.05, f"{name}: {rate:.1f} messages/s"
        stamps = np.array([stamp_ns(m) for _, m in received])
        assert np.all(np.diff(stamps) == 5_000_000), f"{name}: stamps are not the 5 ms grid without gaps"


def test_imu_messages_follow_rep145_with_the_noise_model_covariance(default_run: dict) -> None:
    settings = default_run["settings"]
    emulator = GyroEmulator(settings)  # the same configuration, built here: the covariance it predicts
    for name, variance in (("raw", emulator.raw_rate_variance[0]), ("data", emulator.rate_variance[0])):
        for _, msg in default_run["topics"][name]:
            assert msg.header.frame_id == "imu_link"
            assert msg.orientation_covariance[0] == -1.0
            assert msg.linear_acceleration_covariance[0] == -1.0
            assert msg.angular_velocity.x == 0.0 and msg.angular_velocity.y == 0.0
            covariance = np.asarray(msg.angular_velocity_covariance).reshape(3, 3)
            assert covariance[2, 2] == pytest.approx(variance, rel=1e-12) and variance > 0
            assert covariance[0, 0] == covariance[1, 1] == settings.rate_range**2
            assert np.count_nonzero(covariance - np.diag(np.diag(covariance))) == 0


def test_demodulated_rate_matches_the_truth_after_settling(default_run: dict) -> None:
    """Documented tolerance (README): after 0.5 s, |rate − truth| ≤ 6σ per sample, σ = √covariance, and the
    mean error over the record ≤ 0.05 % of the rate; the noise density is the thesis' 0.001 (rad/s)/√Hz."""
    topics = default_run["topics"]
    truth = {stamp_ns(m): m.vector.z for _, m in topics["truth"]}
    first = min(truth)
    pairs = [(truth[stamp_ns(m)], m) for _, m in topics["data"] if stamp_ns(m) in truth]
    settled = [(t, m) for t, m in pairs if stamp_ns(m) >= first + NS // 2]
    assert len(settled) > 400
    reference = 2 * math.pi
    assert all(t == reference for t, _ in settled)  # the thesis ramp's steady rate, exactly
    error = np.array([m.angular_velocity.z - t for t, m in settled])
    sigma = math.sqrt(settled[0][1].angular_velocity_covariance[8])
    assert np.max(np.abs(error)) <= 6 * sigma, (np.max(np.abs(error)), sigma)
    assert abs(error.mean()) <= 5e-4 * reference, error.mean()


def test_raw_rate_shows_the_uncalibrated_scale_factor_error_of_this_instance(default_run: dict) -> None:
    settings = default_run["settings"]
    parameters = true_parameters(default_run["topics"]["parameters"], settings)
    assert parameters["frequency_mismatch"] != 0.0  # spread 1e-4 in the params file: a mismatched device
    expected = expected_raw(settings, parameters, 2 * math.pi)
    truth = {stamp_ns(m) for _, m in default_run["topics"]["truth"]}
    first = min(truth)
    raw = np.array([m.angular_velocity.z for _, m in default_run["topics"]["raw"] if stamp_ns(m) >= first + NS // 2])
    assert abs(raw.mean() / expected - 1.0) < 1e-3, (raw.mean(), expected)
    assert abs(expected / (2 * math.pi) - 1.0) > 5e-3  # the uncalibrated error is visible (back-action + mismatch)


def test_true_parameters_are_published_once_transient_local(default_run: dict) -> None:
    settings = default_run["settings"]
    received = default_run["topics"]["parameters"]
    assert len(received) == 1
    status = received[0][1]
    values = values_of(status)
    population = settings.draw_population()
    for name, array in {**population.parameters, **population.drift_noise}.items():
        assert float(values[name]) == array[0], name
    assert values["model"] == "mass_spring" and values["seed"] == "5" and values["instance"] == "0"


def test_diagnostics_report_real_time_behaviour_at_1_hz(default_run: dict) -> None:
    received = default_run["topics"]["diagnostics"]
    assert len(received) >= 3
    periods = np.diff([t for t, _ in received])
    assert abs(np.median(periods) - 1.0) < 0.05 and np.all(np.abs(periods - 1.0) < 0.3)
    status = received[-1][1].status[0]
    values = values_of(status)
    for key in ("real_time_factor", "overruns", "late_samples", "skipped_samples", "instances", "cpu_load"):
        assert key in values
    assert values["instances"] == "1" and int(values["skipped_samples"]) == 0
    factors = [float(values_of(m.status[0])["real_time_factor"]) for _, m in received[1:]]
    assert abs(np.median(factors) - 1.0) < 0.02, factors
    assert int(values["overruns"]) >= 0 and status.name.startswith("/gyro_sim")


def test_sigint_ends_the_node_with_exit_code_0_and_no_traceback(default_run: dict) -> None:
    assert default_run["code"] == 0, default_run["output"]
    assert "Traceback" not in default_run["output"]


# ---------------------------------------------------------------------------------------------- N = 20


def test_twenty_instances_publish_on_their_namespaces_with_distinct_reproducible_parameters(
    listener: Listener,
) -> None:
    overrides = {"instances": 20, "seed": 3, "output_rate": 50.0, "demodulator_bandwidth": 20.0}
    spread = {"spread.frequency_mismatch": 3e-4}
    settings = EmulatorSettings.from_values(parameter_values({**overrides, **spread}))
    names = [f"gyro_{i:03d}" for i in range(20)]
    parameters = {n: listener.record(DiagnosticStatus, f"{n}/true_parameters", LATCHED) for n in names}
    raw = {n: listener.record(Imu, f"{n}/imu/data_raw") for n in names}
    data = {n: listener.record(Imu, f"{n}/imu/data") for n in names}
    truth = listener.record(Vector3Stamped, "gyro_000/truth/angular_velocity")
    args = [a for k, v in {**overrides, **spread}.items() for a in ("-p", f"{k}:={v}")]
    with running(NODE, *args) as process:
        assert listener.spin_until(lambda: all(raw.values()) and all(data.values()), DISCOVERY)
        listener.spin_for(2.5)
        assert listener.spin_until(lambda: all(parameters.values()), DISCOVERY)
        code, output = stop(process)
    assert code == 0, output
    population = settings.draw_population()
    mismatches = []
    for i, name in enumerate(names):
        values = values_of(parameters[name][-1][1])
        assert values["instance"] == str(i)
        for key, array in population.parameters.items():
            assert float(values[key]) == array[i], (name, key)  # the seed's draw, bit for bit
        mismatches.append(float(values["frequency_mismatch"]))
        # The raw rate carries this instance's uncalibrated scale-factor error, the demodulated rate not.
        settled = [m for _, m in raw[name] if stamp_ns(m) >= stamp_ns(truth[0][1]) + NS // 2]
        measured = np.mean([m.angular_velocity.z for m in settled])
        instance = {k: float(values[k]) for k in settings.design}
        assert abs(measured / expected_raw(settings, instance, 2 * math.pi) - 1.0) < 2e-3, name
        demodulated = np.mean([m.angular_velocity.z for _, m in data[name][-len(settled) :]])
        assert abs(demodulated / (2 * math.pi) - 1.0) < 2e-3, name
    assert len(set(mismatches)) == 20
    gains = [expected_raw(settings, {**settings.design, "frequency_mismatch": v}, 1.0) for v in mismatches]
    assert max(abs(g - 1.0) for g in gains) > 0.05  # some devices are off by more than 5 % uncalibrated


# ---------------------------------------------------------------------------------------------- input topics


def test_nan_input_and_backwards_stamp_are_dropped_counted_and_never_integrated(listener: Listener) -> None:
    publisher = listener.node.create_publisher(Vector3Stamped, "angular_velocity_in", RELIABLE)
    truth = listener.record(Vector3Stamped, "truth/angular_velocity")
    data = listener.record(Imu, "imu/data")
    diagnostics = listener.record(DiagnosticArray, "/diagnostics", QoSProfile(depth=100))
    clock = listener.node.get_clock()

    def send(rate: float, stamp: int | None = None) -> int:
        msg = Vector3Stamped()
        now = clock.now().nanoseconds if stamp is None else stamp
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, NS)
        msg.vector.z = rate
        publisher.publish(msg)
        return now

    def dropped() -> dict[str, str]:
        return values_of(diagnostics[-1][1].status[0]) if diagnostics else {}

    with running(NODE, "-p", "input_source:=vector3_stamped", "-p", "rate_noise_density:=0.0") as process:
        assert listener.spin_until(lambda: publisher.get_subscription_count() > 0 and len(truth) > 0, DISCOVERY)
        last = 0
        for _ in range(50):  # 0.5 s of a steady 1 rad/s
            last = send(1.0)
            listener.spin_for(0.01)
        send(math.nan)
        send(math.inf)
        send(-3.0, stamp=last - 100_000_000)  # 0.1 s in the past
        for _ in range(100):
            send(1.0)
            listener.spin_for(0.01)
        assert listener.spin_until(lambda: dropped().get("dropped_inputs") == "3", 5.0), dropped()
        code, output = stop(process)
    assert code == 0, output
    counts = dropped()
    assert counts["dropped_non_finite"] == "2" and counts["dropped_stamp_not_increasing"] == "1"
    values = [m.vector.z for _, m in truth]
    assert all(math.isfinite(v) for v in values) and min(values) >= 0.0  # neither NaN nor −3 reached the model
    assert abs(values[-1] - 1.0) < 1e-12
    assert abs(data[-1][1].angular_velocity.z - 1.0) < 1e-3  # still publishing, still tracking
    assert "Traceback" not in output


@pytest.fixture(scope="class")
def imu_input_node() -> Iterator[subprocess.Popen]:
    """A node wrapping a perfect IMU (sensor_msgs/Imu input), running for the tests of one class."""
    with running(NODE, "-p", "input_source:=imu", "-p", "rate_noise_density:=0.0") as process:
        yield process
        if process.poll() is None:
            code, output = stop(process, signal.SIGINT)
            assert code == 0, output


class TestPerfectImuInput:
    """The node that wraps a perfect IMU: input, then run-time parameters (it is stopped after the class)."""

    def test_perfect_imu_input_is_wrapped(self, listener: Listener, imu_input_node: subprocess.Popen) -> None:
        publisher = listener.node.create_publisher(Imu, "angular_velocity_in", RELIABLE)
        truth = listener.record(Vector3Stamped, "truth/angular_velocity")
        data = listener.record(Imu, "imu/data")
        assert listener.spin_until(lambda: publisher.get_subscription_count() > 0 and len(data) > 0, DISCOVERY)
        for _ in range(80):
            msg = Imu()
            msg.header.stamp = listener.node.get_clock().now().to_msg()
            msg.angular_velocity.z = -0.5
            msg.angular_velocity.x = 3.0  # not the sensing axis
            publisher.publish(msg)
            listener.spin_for(0.01)
        listener.spin_for(0.4)
        assert abs(truth[-1][1].vector.z + 0.5) < 1e-12
        assert abs(data[-1][1].angular_velocity.z + 0.5) < 1e-3

    def test_bad_parameter_update_is_rejected_and_publishing_continues(
        self, listener: Listener, imu_input_node: subprocess.Popen
    ) -> None:
        data = listener.record(Imu, "imu/data")
        assert listener.spin_until(lambda: len(data) > 0, DISCOVERY)
        (negative,) = listener.set_parameters(rate_noise_density=-1.0)
        assert not negative.successful and "rate_noise_density" in negative.reason and "range" in negative.reason
        (read_only,) = listener.set_parameters(output_rate=100.0)
        assert not read_only.successful and "read-only" in read_only.reason
        (wrong_type,) = listener.set_parameters(drift_exponent="fast")
        assert not wrong_type.successful
        count = len(data)
        listener.spin_for(1.0)
        assert len(data) - count > 150  # still about 200 messages per second
        stamps = [stamp_ns(m) for _, m in data]
        assert np.all(np.diff(stamps) == 5_000_000)  # no sample lost, output rate unchanged
        (accepted,) = listener.set_parameters(frame_id="gyro_link")
        assert accepted.successful, accepted.reason
        assert listener.spin_until(lambda: data[-1][1].header.frame_id == "gyro_link", 5.0)
        assert imu_input_node.poll() is None


# ---------------------------------------------------------------------------------------------- time, errors


def test_python_m_gyro_sim_follows_clock_with_use_sim_time(listener: Listener) -> None:
    clock_publisher = listener.node.create_publisher(Clock, "/clock", 10)
    data = listener.record(Imu, "imu/data")
    start = 1_000 * NS
    with running([sys.executable, "-m", "gyro_sim"], "-p", "use_sim_time:=true") as process:
        assert listener.spin_until(lambda: clock_publisher.get_subscription_count() > 0, DISCOVERY)
        now = start
        deadline = time.monotonic() + DISCOVERY
        while len(data) < 100 and time.monotonic() < deadline:
            now += 2_000_000  # /clock runs at 2 ms per 1 ms of wall time: twice real time
            clock_publisher.publish(Clock(clock=Time(nanoseconds=now).to_msg()))
            listener.spin_for(0.001)
        code, output = stop(process)
    assert code == 0, output
    stamps = np.array([stamp_ns(m) for _, m in data])
    assert len(stamps) >= 100, output
    assert np.all((stamps > start) & (stamps <= now))  # on the /clock time base, not the wall clock
    assert np.all(np.diff(stamps) == 5_000_000)


def test_invalid_startup_parameter_exits_2_with_a_reason() -> None:
    with running(NODE, "-p", "demodulator_bandwidth:=150.0") as process:
        out, err = process.communicate(timeout=60)
    assert process.returncode == 2
    assert "demodulator_bandwidth" in err and "Traceback" not in out + err


def test_console_scripts_and_no_node_on_path() -> None:
    assert (VENV_BIN / "gyro_sim_node").exists() and (VENV_BIN / "gyro_uq_node").exists()
    assert not (VENV_BIN / "node").exists()  # would shadow Node.js
    assert (Path(sys.prefix) / "lib" / "gyro_sim" / "node").exists()  # the ros2 run path, in the venv too


# ---------------------------------------------------------------------------------------------- colcon


def test_colcon_build_and_ament_index_start_the_node(listener: Listener, tmp_path: Path) -> None:
    """`colcon build` of ros_ws/src, then `ros2 run gyro_sim node`'s lookup with a sourced install."""
    shutil.copytree(SOURCE, tmp_path / "src", ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    env = dict(os.environ)
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"
    build = subprocess.run(
        [
            str(VENV_BIN / "colcon"),
            "--log-base",
            str(tmp_path / "log"),
            "build",
            "--base-paths",
            str(tmp_path / "src"),
            "--build-base",
            str(tmp_path / "build"),
            "--install-base",
            str(tmp_path / "install"),
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    sourced = subprocess.run(
        ["bash", "-c", f"source {tmp_path / 'install' / 'setup.bash'} && env -0"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    env = dict(line.split("=", 1) for line in sourced.stdout.split("\0") if "=" in line)
    lookup = (
        "from ament_index_python.packages import get_package_prefix; import gyro_sim; "
        "print(get_package_prefix('gyro_sim')); print(gyro_sim.__file__)"
    )
    prefix, module = subprocess.run(
        [sys.executable, "-c", lookup], env=env, capture_output=True, text=True, timeout=60, check=True
    ).stdout.split()
    assert Path(prefix) == tmp_path / "install" / "gyro_sim"
    assert Path(module).is_relative_to(tmp_path / "install")  # the built package, not the venv's copy
    executable = Path(prefix) / "lib" / "gyro_sim" / "node"
    assert os.access(executable, os.X_OK)
    data = listener.record(Imu, "imu/data")
    with running([str(executable)], env=env) as process:
        assert listener.spin_until(lambda: len(data) > 0, DISCOVERY), "no Imu from the colcon-built node"
        code, output = stop(process, signal.SIGTERM)
    assert code == 0 and "Traceback" not in output, output
