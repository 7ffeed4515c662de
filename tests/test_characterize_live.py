"""``gyro_characterize --live``: the bench against a running gyro_sim node, checked against the offline bench.

The ROS-free lockstep arithmetic (gyro_uq.characterize.live_plan) is checked against the node's own code:
its sample clock (gyro_sim.realtime.SampleClock) and its input buffer (gyro_sim.rate_input), which are what
the live bench has to agree with. The end-to-end test starts a node configured as the device of the offline
run (``-p device:=`` the offline run's device file: the thesis device at 200 Hz with a turn-on bias and a
g-sensitivity; one integration step per sample, as offline) and compares the two datasheets.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import rclpy
from node_processes import running
from rclpy.context import Context
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions

from gyro_sim.core.rate_profiles import SinusoidalRate
from gyro_sim.messages import imu_message
from gyro_sim.rate_input import TimestampedRateBuffer
from gyro_sim.realtime import SampleClock
from gyro_uq.bag.cdr import extract_imu_rates
from gyro_uq.characterize.cli import main
from gyro_uq.characterize.device_under_test import DeviceUnderTest, load_bench_device
from gyro_uq.characterize.live import LiveDeviceUnderTest
from gyro_uq.characterize.live_plan import SampleGrid, describe_stamps, expected_truth, plan_inputs
from gyro_uq.characterize.runner import QUICK, characterize
from gyro_uq.characterize.temperature import run_temperature

NODE = [str(Path(sys.executable).parent / "gyro_sim_node")]
# s: an upper bound (the waits end as soon as the node is up). A first node start on a cold kernel cache
# compiles its map layout: 60 s was exceeded twice on a loaded machine (tests/test_node_integration).
DISCOVERY = 240.0

# The thesis device at the node's default output rate, with a turn-on bias and a g-sensitivity large against
# the noise of a 10 s dwell (0.018 °/s), so that the power-on and the acceleration visibly reach the node.
DEVICE = """device: {name: thesis-200Hz, model: mass_spring, source: "thesis device at 200 Hz"}
gyroscope:
  rate_noise_density: 0.001 rad/s/sqrt(Hz)
  turn_on_bias_stddev: 1 deg/s
  g_sensitivity: 1 deg/s/g
  bandwidth: 50 Hz
  range: 2000 deg/s
  output_rate: 200 Hz
"""
NODE_ARGS = (
    # The bench's clock; the Imu input (it carries the tumble's acceleration); the temperature read from a
    # topic, which the bench does not drive (so one procedure is "not measured live").
    *("-p", "use_sim_time:=true", "-p", "input_source:=imu", "-p", "temperature_source:=topic"),
    # One step per sample as the offline bench; one tick may catch up 100 samples: 100-sample lockstep steps.
    *("-p", "decimation:=1", "-p", "max_samples_per_tick:=100", "-p", "qos_depth:=1000"),
)


# ---------------------------------------------------------------------------------------------- ROS-free


@pytest.mark.parametrize("rate", [200.0, 300.0])
def test_sample_grid_is_the_nodes_sample_clock(rate: float) -> None:
    """Stamps, step midpoints and the due rule of SampleGrid equal the node's SampleClock (300 Hz: P not whole ns).

    Power: a grid off by one slot, midpoints at the step starts (h/2 early), or a clock value that makes the
    next sample due too would each differ from the node's clock by >= half a step.
    """
    decimation = 4
    clock = SampleClock(rate, max_catch_up=10.0, max_samples_per_tick=1000)
    start = 1_234_567_891
    clock.plan(start)  # anchors the grid
    plan = clock.plan(start + 3_000_000_000)
    node_stamps = np.array(clock.stamps_ns(plan))
    assert clock.anchor_ns is not None
    node_midpoints = clock.anchor_ns + clock.step_times(plan, decimation) * 1e9
    grid = SampleGrid(int(node_stamps[0]), rate, decimation)
    assert np.max(np.abs(grid.stamps(0, plan.samples) - node_stamps)) <= 1
    assert np.max(np.abs(grid.step_midpoints(0, plan.samples) - node_midpoints)) <= 2
    slots, on_grid = grid.slots_of(node_stamps)
    np.testing.assert_array_equal(slots, np.arange(plan.samples))
    assert on_grid.all() and not grid.slots_of(node_stamps[:1] + 7)[1][0]
    # clock_for(slot) makes exactly that slot the newest one due on the node's clock.
    target = plan.samples - 1 + 5
    more = clock.plan(grid.clock_for(target))
    assert more.samples == 5 and abs(clock.stamps_ns(more)[-1] - grid.stamp(target)) <= 1


def _buffer_rates(stamps, rates, midpoints: np.ndarray) -> np.ndarray:
    """The rate the node reads at its step midpoints from these input samples (gyro_sim.rate_input)."""
    buffer = TimestampedRateBuffer()
    for stamp, value in zip(stamps, rates, strict=True):
        assert buffer.push(int(stamp), float(value))
    origin = int(midpoints[0]) - 1000
    return buffer.sample((midpoints - origin) * 1e-9, origin)[0]


def test_planned_inputs_give_the_profile_at_every_step_through_the_nodes_buffer() -> None:
    """A sine is sampled at every midpoint, a constant once per chunk; the node's buffer reads the profile exactly.

    Power: a stride too coarse for the sine (every 2nd midpoint) misreads it by 1e-3 of its amplitude at this
    step; dropping a record's first midpoint would carry the previous record's 5 rad/s into its first steps.
    """
    grid = SampleGrid(1_000_000_000, 200.0, 5)
    midpoints = grid.step_midpoints(1, 40)
    t = (midpoints - (grid.stamp(1) - 5_000_000)) * 1e-9
    sine = SinusoidalRate(3.0, 7.0).rate(t)
    stamps, values = plan_inputs(midpoints, sine, (int(midpoints[0]) - 1_000_000, 5.0), record_start=True)
    assert stamps.size == midpoints.size
    seen = _buffer_rates(np.r_[midpoints[0] - 1_000_000, stamps], np.r_[5.0, values], midpoints)
    np.testing.assert_allclose(seen, sine, rtol=0, atol=1e-12)
    coarse = np.interp(midpoints, midpoints[1::2], sine[1::2])
    assert np.max(np.abs(coarse - sine)) > 1e-3 * 3.0

    constant = np.full(midpoints.size, 1.0)
    stamps, values = plan_inputs(midpoints, constant, (int(midpoints[0]) - 1_000_000, 5.0), record_start=True)
    assert stamps.size == 2  # the record's first and the chunk's last midpoint
    seen = _buffer_rates(np.r_[midpoints[0] - 1_000_000, stamps], np.r_[5.0, values], midpoints)
    np.testing.assert_array_equal(seen, constant)
    within = plan_inputs(midpoints, constant, (int(midpoints[0]) - 1_000_000, 1.0), record_start=False)
    assert within[0].size == 1  # a constant continued: the chunk's last midpoint alone


def test_expected_truth_is_the_nodes_mean_input_per_sample() -> None:
    """expected_truth equals the mean over each sample's steps of the node's buffer reading (5 steps a sample)."""
    grid = SampleGrid(5_000_000_000, 200.0, 5)
    midpoints = grid.step_midpoints(1, 12)
    knots = np.array([midpoints[0] - 3_000_000, midpoints[7], midpoints[33], midpoints[-1]])
    rates = np.array([0.5, -2.0, 4.0, 4.0])
    node = _buffer_rates(knots, rates, midpoints).reshape(12, 5).mean(axis=1)
    np.testing.assert_allclose(expected_truth(knots, rates, midpoints, 5), node, rtol=1e-12, atol=1e-12)


def test_describe_stamps_joins_runs() -> None:
    text = describe_stamps([3_005_000_000, 3_000_000_000, 3_010_000_000, 7_000_000_001])
    assert text == "3.000000000–3.010000000, 7.000000001 s (4 samples)"
    assert describe_stamps([]) == "none"


def test_imu_rate_validity_from_cdr_bytes_matches_the_message() -> None:
    """extract_imu_rates reads angular_velocity_covariance[0] ≠ −1 from rclpy's own serialization."""
    messages, expected = [], []
    for frame, invalid in (("imu_link", False), ("x", True), ("a_longer_frame_id", False), ("", True)):
        msg = imu_message(10**9 + len(frame), frame, 0.25, 1e-6, 100.0)
        if invalid:
            msg.angular_velocity_covariance[0] = -1.0
        messages.append(serialize_message(msg))
        expected.append(not invalid)
    np.testing.assert_array_equal(extract_imu_rates(messages)[2], expected)


def test_procedures_and_offline_command_import_no_ros() -> None:
    """The procedures shared by both benches, and the offline command, load no rclpy (the DDS part is live.py)."""
    code = (
        "import sys, gyro_uq.characterize.runner, gyro_uq.characterize.cli, gyro_uq.characterize.live_plan;"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'sensor_msgs', 'rosidl_runtime_py')))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]"


# ---------------------------------------------------------------------------------------------- live


def _wait_until_published(topic: str, timeout: float) -> bool:
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node(f"live_test_probe_{os.getpid()}", context=context)
        deadline = time.monotonic() + timeout
        while node.count_publishers(topic) == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        return node.count_publishers(topic) > 0
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture(scope="module")
def device_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("live") / "thesis200.yaml"
    path.write_text(DEVICE)
    return path


@pytest.fixture(scope="module")
def live_node(device_file: Path) -> Iterator[None]:
    """The node running the device file, up (its imu/data in the graph) before the bench's discovery timeout."""
    with running(NODE, "-p", f"device:={device_file}", *NODE_ARGS) as process:
        assert _wait_until_published("/imu/data", DISCOVERY), "the node did not come up"
        yield
        assert process.poll() is None, "the node died during the test"


def _figures(path: Path) -> dict:
    return json.loads(path.read_text())


@pytest.mark.dds
def test_live_datasheet_agrees_with_the_offline_one(live_node: None, device_file: Path, tmp_path: Path) -> None:
    """Live quick run against the node, offline run of the same device and seed: the figures agree.

    Agreement: N, both scale factors and the g-sensitivity within the combined 95 % uncertainties of the two
    runs; −3 dB bandwidth and group delay within 2 % (their datasheet tolerance) of each other and of the
    specification; the turn-on repeatability within 10 % of the offline one (the node draws the same turn-on
    biases, 1 °/s; the start means differ by their noise alone, 0.026 °/s, 3 % of the spread). The node holds
    its input at each step's midpoint (with the slope) where the offline core integrates the profile exactly
    within the step; at one step per sample that raises the thesis device's −3 dB point by 1.3 % (0.06 % at
    the node's default 5 steps).

    Power: a rate-table input that reached the node a step late or was held from the previous point shifts
    the scale factor by far more than the 16 ppm uncertainty; a one-sample misalignment of input and output
    stamps moves the group delay by 5 ms, 28 % of it; an acceleration that did not reach the node reads a
    g-sensitivity of 0 against 1 °/s/g (± 0.03), a power-on that did not reach it a repeatability of about
    0.02 °/s against 1; a sample lost or an input that arrived late stops the run (exit 1) before any
    figure is written. The temperature steps cannot be given to this node (temperature_source topic), nor
    the cross-axis test (a single-axis node): their rows must say so, with no value.
    """
    out = tmp_path / "live"
    quick = ["--quick", "--allan-duration", "30", "--timeout", str(DISCOVERY)]
    assert main(["--live", "--device", str(device_file), *quick, "--out", str(out), "--no-progress"]) == 0
    live = _figures(out / "datasheet.json")
    assert live["mode"] == "live" and live["context"]["node"] == "/gyro_sim"
    assert "rostopic: /imu/data" in (out / "imu.yaml").read_text()

    settings = dataclasses.replace(QUICK, allan_duration=30.0)
    offline = {row.key: vars(row) for row in characterize(load_bench_device(str(device_file)), 1, 0, settings).rows}
    rows = live["figures"]
    within_uncertainty = ("angle_random_walk", "scale_factor_error", "raw_scale_factor_error")
    for key in (*within_uncertainty, "g_sensitivity_x", "g_sensitivity_y", "g_sensitivity_z"):
        a, b = rows[key], offline[key]
        assert abs(a["mean"] - b["mean"]) <= math.hypot(a["uncertainty"], b["uncertainty"]), (key, a, b)
        assert a["uncertainty"] <= 1.5 * b["uncertainty"], (key, a, b)  # the live record is as long as offline
    for key in ("g_sensitivity_x", "g_sensitivity_y", "g_sensitivity_z", "bandwidth", "group_delay"):
        assert rows[key]["status"] == "pass", rows[key]
    for key in ("bandwidth", "group_delay"):
        assert abs(rows[key]["mean"] / offline[key]["mean"] - 1.0) <= 0.02, (key, rows[key], offline[key])
    turn_on = rows["turn_on_repeatability"]["mean"]
    assert abs(turn_on / offline["turn_on_repeatability"]["mean"] - 1.0) <= 0.10, (turn_on, offline)
    assert rows["angle_random_walk"]["status"] in ("pass", "inconclusive")
    reasons = {
        "bias_temperature_coefficient": "the node's temperature_source is topic",
        "scale_factor_temperature_coefficient": "the node's temperature_source is topic",
        "cross_axis_sensitivity": "single-axis node",
        "cross_axis_rms": "single-axis node",
    }
    for key, reason in reasons.items():
        row = rows[key]
        assert row["status"] == "not measured" and math.isnan(row["mean"]) and row["devices"] == [], row
        assert row["note"].startswith("not measured live: ") and reason in row["note"], row
    assert "matrices" not in live  # no cross-axis matrices without the test


@pytest.mark.dds
def test_live_with_a_namespace_nobody_publishes_exits_2_naming_it_and_those_that_do(
    live_node: None, device_file: Path, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """--namespace without an imu/data publisher: exit 2 within the timeout, naming it and the namespaces found.

    The bench's own participant is new, so the namespaces it can name are those discovered within the
    timeout: 7 s spans two of Fast DDS's 3 s participant announcements, so a node whose first replies were
    missed (a 2 s timeout missed it once, in a cold CI run under load) is still found.
    """
    started = time.monotonic()
    probe = ["--live", "--device", str(device_file), "--namespace", "gyro_404", "--timeout", "7"]
    code = main([*probe, "--out", str(tmp_path / "x"), "--no-progress"])
    elapsed = time.monotonic() - started
    err = capsys.readouterr().err
    assert code == 2, err
    assert "/gyro_404/imu/data" in err and "namespaces that publish imu/data: ['/']" in err, err
    assert elapsed < 15.0


THERMAL_DEVICE = """device: {name: thesis-200Hz-thermal, model: mass_spring, source: "thesis device at 200 Hz"}
gyroscope:
  rate_noise_density: 0.001 rad/s/sqrt(Hz)
  bias_temperature_coefficient: 0.01 deg/s/K
  scale_factor_temperature_coefficient: 100 ppm/K
  bandwidth: 50 Hz
  range: 2000 deg/s
  output_rate: 200 Hz
"""


@pytest.mark.dds
def test_live_temperature_steps_reach_a_node_in_a_namespace_and_agree_with_offline(tmp_path: Path) -> None:
    """A second node in /thermal (vector3_stamped, temperature_source parameter): the steps are measured live.

    The bench sets the node's temperature [K] for each step; the coefficients agree with the offline run's
    within their combined 95 % half-widths. The tumble cannot be given (vector3_stamped) and is reported so.
    Power: a temperature that did not reach the node reads coefficients of 0 against 0.01 °/s/K (7 of its
    half-widths) and 100 ppm/K (over 50); a temperature in another unit would put the middle step hundreds of
    kelvin from T₀, which the slopes alone might not show but its bias does (2.7 °/s per 273 K against the
    bound of 5 noise σ of a 2 s dwell mean, 0.2 °/s): the bias at T₀ is checked against the offline one.
    """
    device_file = tmp_path / "thermal.yaml"
    device_file.write_text(THERMAL_DEVICE)
    node_args = (
        *("-p", f"device:={device_file}", "-r", "__ns:=/thermal", "-p", "use_sim_time:=true"),
        *("-p", "input_source:=vector3_stamped", "-p", "temperature_source:=parameter", "-p", "decimation:=1"),
        *("-p", "max_samples_per_tick:=100", "-p", "qos_depth:=1000"),
    )
    steps = (-20.0, 0.0, 20.0)
    with running(NODE, *node_args):
        assert _wait_until_published("/thermal/imu/data", DISCOVERY), "the node did not come up"
        device = load_bench_device(str(device_file))
        with LiveDeviceUnderTest(device, "thermal", timeout=DISCOVERY) as dut:
            assert dut.target.node == "/thermal/gyro_sim"
            assert set(dut.unavailable) == {"acceleration", "triad"}, dut.unavailable
            assert "input_source is vector3_stamped" in dut.unavailable["acceleration"]
            live = run_temperature(dut, steps, 2.0)
    offline = run_temperature(DeviceUnderTest(device, 1, 0), steps, 2.0)
    for value, half in (
        ("bias_coefficient", "bias_coefficient_half_width"),
        ("scale_factor_coefficient", "scale_factor_coefficient_half_width"),
    ):
        a, b = getattr(live, value)[0], getattr(offline, value)[0]
        assert abs(a - b) <= math.hypot(getattr(live, half)[0], getattr(offline, half)[0]), (value, a, b)
    assert live.bias_coefficient[0] > 0.5 * math.radians(0.01)
    assert live.scale_factor_coefficient[0] > 0.5 * 100e-6
    # The bias at T₀ (the middle step): the node's reference temperature is the device's, in kelvin.
    assert abs(live.bias[0, 1] - offline.bias[0, 1]) < 5 * 0.001 / math.sqrt(2.0)
