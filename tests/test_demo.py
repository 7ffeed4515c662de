"""The main job end to end: ``./scripts/demo`` with 3 instances for 3 s, as a user runs it (short)."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

pytestmark = pytest.mark.dds

ROOT = Path(__file__).resolve().parents[1]
PLOTS = ("time_response", "rates", "ensemble", "convergence_time_points", "convergence_paths", "bias_scale_factor",
         "allan")  # fmt: skip


def test_scripts_demo_runs_the_whole_pipeline_and_says_where_the_results_are(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    env = dict(os.environ)
    # This session's DDS domain (tests/conftest.py) instead of the demo's default; the venv is the tests' own.
    env["GYRO_DEMO_DOMAIN_ID"] = os.environ["ROS_DOMAIN_ID"]
    env["GYRO_DEMO_SKIP_SETUP"] = "1"
    run = subprocess.run([str(ROOT / "scripts" / "demo"), "--instances", "3", "--duration", "3", "--out", str(out)],
                         env=env, capture_output=True, text=True, timeout=170)  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    assert "Traceback" not in run.stderr
    assert "model time" in run.stderr  # the progress bar
    assert "complete, nothing lost: yes" in run.stdout, run.stdout
    for line in ("bag (rosbag2 MCAP):", "UQ summary:", "analysis report:", "plots:"):
        assert line in run.stdout
    assert str(out / "analysis" / "analysis.md") in run.stdout

    summary = json.loads((out / "uq_summary.json").read_text())
    assert summary["lossless"] and summary["instances"] == [0, 1, 2]
    assert summary["loss"]["data"]["received"] == 3 * summary["loss"]["truth"]["received"]
    for name in PLOTS:
        assert (out / "analysis" / f"{name}.png").stat().st_size > 10_000, name
    report = (out / "analysis" / "analysis.md").read_text()
    assert "| data | 3 |" in report  # online vs offline compared for all 3 instances
    with AnyReader([out / "bag"]) as reader:
        topics = {c.topic for c in reader.connections}
    assert {"/gyro_000/imu/data", "/gyro_002/truth/angular_velocity", "/diagnostics", "/gyro_uq/data/ensemble"} <= (
        topics
    )
    analysis = json.loads((out / "analysis" / "analysis.json").read_text())
    # The node's live statistics equal those recomputed from the bag (up to rounding).
    for channel in ("data", "raw"):
        differences = analysis["online_vs_offline"][channel]
        assert differences["instances.compared"] == 3 and differences["instances.only_one_side"] == 0
        assert max(v for k, v in differences.items() if not k.endswith(("compared", "only_one_side"))) < 1e-9


def test_demo_of_a_preset_triad_is_complete_per_axis(tmp_path: Path) -> None:
    """The emulator, the UQ node, the recorder and the analysis end to end with ``--device crh03 --axes xyz``.

    Three triads of the ring preset: every message arrives (per message, three axes each), the statistics
    come per axis, the recorded Imu carries the diagonal covariance, and gyro_analyze draws per-axis Allan
    curves from the bag.
    """
    out = tmp_path / "demo"
    env = dict(os.environ)
    env["GYRO_DEMO_DOMAIN_ID"] = os.environ["ROS_DOMAIN_ID"]
    env["GYRO_DEMO_SKIP_SETUP"] = "1"
    # imu/data only: the raw channel's triads are covered by test_uq_triad_node.py, and on a loaded 2-core
    # machine the emulator may shed imu/data_raw by design (overload_policy), which would fail "nothing lost".
    command = [str(ROOT / "scripts" / "demo"), "--instances", "3", "--duration", "3", "--out", str(out),
               "--device", "crh03", "--axes", "xyz", "--no-raw"]  # fmt: skip
    run = subprocess.run(command, env=env, capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "complete, nothing lost: yes" in run.stdout, run.stdout
    summary = json.loads((out / "uq_summary.json").read_text())
    assert summary["lossless"] and summary["settings"]["axes"] == "xyz"
    assert sorted(summary["channels"]) == [f"data/{a}" for a in "xyz"]
    assert summary["loss"]["data"]["received"] == 3 * summary["loss"]["truth"]["received"]
    with AnyReader([out / "bag"]) as reader:
        imu = next(c for c in reader.connections if c.topic == "/gyro_001/imu/data")
        for connection, _, data in reader.messages(connections=[imu]):
            message = reader.deserialize(data, connection.msgtype)
            covariance = message.angular_velocity_covariance
            assert covariance[0] > 0 and covariance[4] > 0 and covariance[8] > 0 and covariance[1] == 0.0
            break
    analysis = json.loads((out / "analysis" / "analysis.json").read_text())
    assert sorted(analysis["allan_axes"]) == ["x", "y", "z"]
    for axis in "xyz":
        assert (out / "analysis" / f"allan_{axis}.png").stat().st_size > 10_000


def _children(pid: int) -> list[int]:
    """PIDs whose parent is ``pid`` (read from /proc; nothing is matched by name)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry.name))
    return found


def test_sigterm_stops_the_demo_and_every_process_it_started(tmp_path: Path) -> None:
    # Before the one shutdown idiom, SIGTERM ended the demo at once and left the emulator and the UQ node
    # (each in its own session) running: this test then found them alive.
    import signal
    import time

    env = dict(os.environ)
    env["GYRO_DEMO_DOMAIN_ID"] = os.environ["ROS_DOMAIN_ID"]
    demo = subprocess.Popen(
        [str(ROOT / ".venv" / "bin" / "python"), "-m", "gyro_uq.demo", "--instances", "2", "--duration", "120",
         "--no-analysis", "--out", str(tmp_path / "demo")],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    children: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while len(children) < 2 and time.monotonic() < deadline and demo.poll() is None:
            time.sleep(0.2)
            children = _children(demo.pid)
        assert len(children) == 2, "the demo did not start its emulator and UQ node"
        time.sleep(3.0)
        demo.send_signal(signal.SIGTERM)
        _, err = demo.communicate(timeout=60)
        assert demo.returncode == 130, err
        assert "Traceback" not in err
        assert "interrupted" in err
        for pid in children:
            assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text(), pid
    finally:
        # The demo starts each child in a session of its own: end whatever this test started and is left.
        for pid in [demo.pid, *children]:
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        demo.wait()
