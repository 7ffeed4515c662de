"""Issue 9, emulator side, as a user runs it: the installed gyro_sim_node over DDS.

Start-up refusals (exit code 2, one message, no traceback), a fuzz of the input topic and of run-time
parameter updates over the node's parameter service, and two emulators on one namespace. The in-process
counterparts (and the proofs of the numbers) are in tests/test_sim_robustness.py.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from node_processes import running as running_command
from node_processes import stop
from rcl_interfaces.srv import SetParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time
from sensor_msgs.msg import Imu

pytestmark = pytest.mark.dds

NODE = [str(Path(sys.executable).parent / "gyro_sim_node")]
DISCOVERY = 20.0  # s
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def running(*ros_args: str) -> AbstractContextManager[subprocess.Popen]:
    """The emulator node with these overrides (tests/node_processes.py)."""
    return running_command(NODE, *ros_args)


@pytest.fixture
def node() -> Iterator[Any]:
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    test_node = rclpy.create_node(f"robustness_test_{os.getpid()}", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(test_node)
    test_node.spin_until = lambda condition, timeout: _spin_until(executor, condition, timeout)  # type: ignore[attr-defined]
    yield test_node
    executor.shutdown()
    test_node.destroy_node()
    rclpy.try_shutdown(context=context)


def _spin_until(executor: SingleThreadedExecutor, condition: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        executor.spin_once(timeout_sec=0.01)
    return condition()


def values_of(array: DiagnosticArray) -> dict[str, str]:
    return {kv.key: kv.value for kv in array.status[0].values}


# ---------------------------------------------------------------------------------------------- start-up


@pytest.mark.parametrize(
    ("arguments", "expected"),
    [
        (["--params-file", "/nonexistent/gyro_sim.yaml"], "cannot read --params-file"),
        (["--params-file", "{broken}"], "is not valid YAML"),
        (["-p", "output_rat:=400.0"], "closest known: output_rate"),
        (["-p", "profile.times:=[0.0, 1.0, 0.5]", "-p", "profile.rates:=[1.0, 2.0, 3.0]"], "times[2]=0.5 s"),
        (["-p", "device:=no_such_part"], "is not a preset or an existing file; allowed presets"),
        (["-p", "axes:=xy"], "axes='xy' is not allowed"),
        (["-p", "bias_correlation_time:=0.0"], "bias_correlation_time"),
        (["-p", "axes:=xyz", "-p", "misalignment:=[0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]"], "small rotation"),
    ],
)
def test_bad_startup_input_exits_2_with_one_message(arguments: list[str], expected: str, tmp_path: Path) -> None:
    """Old code: exit 1 and a traceback for the params files, the typo ignored, the bad profile accepted."""
    broken = tmp_path / "broken.yaml"
    broken.write_text("gyro_sim:\n  ros__parameters:\n    output_rate: [1, 2\n")
    arguments = [a.replace("{broken}", str(broken)) for a in arguments]
    with running(*arguments) as process:
        out, err = process.communicate(timeout=60)
    text = out + err
    assert process.returncode == 2, text
    assert expected in text and "Traceback" not in text and "np.float64" not in text
    assert len([line for line in text.splitlines() if "[ERROR]" in line]) == 1, text


# ---------------------------------------------------------------------------------------------- fuzz


def test_fuzz_over_dds_never_stops_never_publishes_an_unmarked_non_finite_value_and_counts_every_input(
    node: Any,
) -> None:
    """Seeded: 1000 input samples over ~4 s (finite, NaN/inf, 1e300, stamps back and 10 s ahead, bursts of
    50 within the subscription depth of 100) and 12 parameter updates (half invalid) over the service.

    The node must publish imu/data throughout (no gap over 0.5 s between receptions after the first), never
    a non-finite value without covariance[0] = −1, refuse exactly the invalid updates, and count every input
    it received as accepted or dropped by reason: received_inputs = sent (reliable, local, within depth).
    """
    rng = np.random.default_rng(99)
    data: list[tuple[float, Imu]] = []
    diagnostics: list[DiagnosticArray] = []
    node.create_subscription(Imu, "imu/data", lambda m: data.append((time.monotonic(), m)), RELIABLE)
    node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    publisher = node.create_publisher(Vector3Stamped, "angular_velocity_in", RELIABLE)
    client = node.create_client(SetParameters, "/gyro_sim/set_parameters")
    # The input subscription keeps the last qos_depth samples: overwrites there are invisible to the node
    # (docs/robustness.md), so the depth must hold every input this test sends for received == sent to be
    # a claim about the node and not about the machine's load (at the default 100, a loaded machine's
    # executor fell behind a burst: 645 of 1000 received).
    with running(
        "-p", "input_source:=vector3_stamped", "-p", "rate_noise_density:=0.0", "-p", "qos_depth:=4000"
    ) as process:  # fmt: skip
        assert node.spin_until(lambda: publisher.get_subscription_count() > 0 and len(data) > 0, DISCOVERY)
        assert client.wait_for_service(timeout_sec=DISCOVERY)
        sent = 0
        outcomes: list[tuple[bool, bool]] = []  # (expected success, answer)
        bursts = 0
        while sent < 1000:
            now = node.get_clock().now().nanoseconds
            count = 50 if rng.random() < 0.05 else 1
            bursts += count == 50
            for j in range(min(count, 1000 - sent)):
                roll = rng.random()
                value = (
                    float(rng.normal(0.0, 3.0))
                    if roll < 0.8
                    else float(rng.choice([math.nan, math.inf, -math.inf, 1e300, -1e300, 1e10]))
                )
                jump = rng.random()
                stamp = now + j * 1000  # stamps back by up to 1 s, or 10 s ahead of the clock:
                if jump >= 0.95:
                    stamp = now + 10**10
                elif jump >= 0.9:
                    stamp = now - int(rng.integers(1, 10**9))
                msg = Vector3Stamped()
                msg.header.stamp = Time(nanoseconds=stamp).to_msg()
                msg.vector.z = value
                publisher.publish(msg)
                sent += 1
            if sent % 80 < count and len(outcomes) < 12:
                good = len(outcomes) % 2 == 0
                parameter = (
                    Parameter("rate_noise_density", value=float(rng.uniform(0.0, 1e-3)))
                    if good
                    else Parameter("profile.times", value=[1.0, 0.5])
                )
                future = client.call_async(SetParameters.Request(parameters=[parameter.to_parameter_msg()]))
                assert node.spin_until(future.done, DISCOVERY)
                outcomes.append((good, future.result().results[0].successful))
            node.spin_until(lambda: False, 0.004)
        node.spin_until(lambda: False, 2.5)  # two diagnostics reports after the last input
        code, output = stop(process)
    assert code == 0, output
    assert bursts > 0 and len(outcomes) == 12 and all(expected == answer for expected, answer in outcomes)
    receipts = np.array([t for t, _ in data])
    assert len(data) > 800 and np.max(np.diff(receipts)) < 0.5, "imu/data stopped"
    for _, msg in data:
        assert math.isfinite(msg.angular_velocity.z) or msg.angular_velocity_covariance[0] == -1.0
    values = values_of(diagnostics[-1])
    received = int(values["received_inputs"])
    rejected = sum(
        int(values[k])
        for k in (
            "dropped_non_finite",
            "dropped_beyond_rate_limit",
            "dropped_stamp_not_increasing",
            "dropped_stamp_in_future",
        )
    )
    assert received == sent, values
    assert int(values["accepted_inputs"]) + rejected == received, values
    assert int(values["dropped_stamp_in_future"]) > 0 and int(values["dropped_beyond_rate_limit"]) > 0
    assert float(values["last_input_age"]) >= 0.0


# ---------------------------------------------------------------------------------------------- duplicate


def test_two_emulators_on_one_namespace_are_reported(node: Any) -> None:
    """Old code: both ran side by side, /diagnostics OK."""
    diagnostics: list[DiagnosticArray] = []
    node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)

    def reporters() -> set[str]:
        return {
            a.status[0].hardware_id
            for a in diagnostics
            if a.status[0].level == b"\x02" and "another emulator" in a.status[0].message
        }

    with running("-p", "seed:=1") as first, running("-p", "seed:=2") as second:
        # Each emulator counts the publishers of its own imu/data at its 1 Hz report: wait for both, so that
        # both have also logged it (stopping at the first report raced the second's log line).
        assert node.spin_until(lambda: len(reporters()) == 2, DISCOVERY + 5.0), [
            a.status[0].message for a in diagnostics
        ]
        outputs = [stop(process) for process in (first, second)]
    for code, output in outputs:
        assert code == 0 and "another emulator" in output, output
