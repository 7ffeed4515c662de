"""The main job: N randomised gyroscopes → DDS → UQ node + MCAP recording → analysis (``./scripts/demo``).

``python -m gyro_uq.demo [--instances 20] [--duration 30] [--out runs/demo-…]`` runs, with nothing started
by hand:

1. the UQ node (``python -m gyro_uq``), which also records the bag (one process, see :mod:`gyro_uq.online.node`),
   subscribed to the N instances before they exist;
2. the emulator (``python -m gyro_sim``), N mass-spring instances with the thesis' design values and a
   manufacturing spread (frequency mismatch σ = 1e-4, i.e. the thesis' 0.01 %, sense quality factor
   σ = 50), running on ``/clock`` (``use_sim_time``);
3. ``/clock`` from this process: it starts only once every instance topic has its subscribers, so no
   sample is published before the UQ node and the recorder listen, and it stops after ``--duration``
   seconds of model time, which bounds the run exactly (the count of samples per instance is known). The
   clock runs at real-time pace (``--speed`` changes it);
4. after the clock stops: the emulator is stopped, then the UQ node, which writes ``uq_summary.json``/
   ``.md`` and closes the bag; then the analysis (:mod:`gyro_uq.analysis.analyze`) writes plots and a report.

The input rate is a two-level staircase: the thesis' 2π rad/s (reached in 5 ms) for the first half, then
−2π rad/s. The temporal statistics use the first level after the transient (the thesis' window,
``steady_start`` to the half); the bias/scale-factor fit uses both levels (it needs a varying input), each
from ``settle_time`` after its change. Progress (model time, messages per second, loss) is shown on
stderr; the paths of the results are printed at the end. Exit code 0 when the run completed, 1 when a
process failed or the UQ node received nothing (:func:`exit_code`), 130 when interrupted.

The UQ node runs on ``/clock`` too (``use_sim_time``): its liveness check (``stale_timeout``) measures
silence on the model clock, so the stop of the clock at the end is not taken for a dead emulator.

Shards (``--shards K``, :mod:`gyro_uq.demo_shards`): K emulator processes and K UQ nodes, each with its own
contiguous instance range (``first_instance``, ``instances``), all on one DDS domain and one ``/clock``.
Each UQ shard writes its summary and bag to ``shard_<k>/``; the summaries are merged
(:mod:`gyro_uq.merge`) into ``uq_summary.json``/``.md`` at the top of the output folder, and the analysis
runs on each shard's bag (``shard_<k>/analysis``). The clock is held at its first value for
``CLOCK_HOLD_S`` before it advances, so that every emulator anchors its sample grid at the same stamp
(the statistics are over time indices after that anchor: shards then merge into one segment).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from fractions import Fraction
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from gyro_sim.naming import IMU_DATA, IMU_DATA_RAW, TRUE_PARAMETERS, TRUTH_RATE, instance_namespaces, join_topic

if TYPE_CHECKING:
    from gyro_sim.shutdown import StopFlag

__all__ = ["DemoOptions", "DemoResult", "exit_code", "main", "run_demo"]

THESIS_RATE = 2.0 * math.pi  # rad/s, the thesis' steady input rate
DISCOVERY_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 60.0
CLOCK_HOLD_S = 0.5  # wall seconds /clock stays at its first value: every emulator anchors there
LOCK_STEP_S = 0.5  # model seconds at the end of a run stepped in lock step with the emulators
LOCK_STEP_TIMEOUT_S = 2.0  # longest wait for the emulators' tick after one lock step
SAMPLES_PER_TICK = 4  # the emulator's max_samples_per_tick (its default; the demo does not change it)


@dataclass(frozen=True)
class DemoOptions:
    """What the demo runs.

    Attributes
    ----------
    instances : int
        Number N of randomised instances.
    duration : float
        Model time to run [s] (wall time at ``speed`` 1).
    out : Path
        Output folder (created; must not contain a bag already).
    seed : int
        Root seed of the population.
    output_rate : float
        Samples per second per instance [Hz].
    steady_start : float
        Start of the steady window and settling time after each input change [s].
    speed : float
        Clock speed factor (model seconds per wall second).
    spreads : dict of float
        Manufacturing spreads, emulator parameter name (without ``spread.``) to value.
    analysis : bool
        Run the analysis at the end.
    raw : bool
        Include the raw channel (imu/data_raw) in the statistics.
    progress : bool
        Show a progress bar.
    record_exclude : str
        Regex of topics the recorder leaves out (default none: everything is recorded).
    shards : int
        Number K of emulator processes and of UQ nodes, each over its own instance range (1: one of each).
    uq_shards : int
        Number of UQ nodes when it differs from ``shards`` (0: as many as ``shards``).
    emulator_prefix : tuple of tuple of str
        With shards: a command prefix for each emulator shard (e.g. ``ip netns exec host_a`` to run it on
        another network namespace as a "host"); empty: every process runs here.
    device : str
        A part to emulate (the node's ``device``: a preset or a device/Kalibr file); empty: the thesis design.
        The demo keeps its own output rate; a device bandwidth at or above half of it is lowered to 0.4 of
        the rate (said when it happens).
    axes : str
        ``z`` (single-axis devices) or ``xyz`` (triads), for the emulator and the UQ node.
    """

    instances: int = 20
    duration: float = 30.0
    out: Path = field(default_factory=lambda: Path("runs") / datetime.now().strftime("demo-%Y%m%d-%H%M%S"))
    seed: int = 0
    output_rate: float = 200.0
    steady_start: float = 0.1
    speed: float = 1.0
    spreads: dict[str, float] = field(
        default_factory=lambda: {"frequency_mismatch": 1e-4, "sense_quality_factor": 50.0}
    )
    analysis: bool = True
    raw: bool = True
    progress: bool = True
    record_exclude: str = ""
    shards: int = 1
    uq_shards: int = 0
    emulator_prefix: tuple[tuple[str, ...], ...] = ()
    device: str = ""
    axes: str = "z"

    def __post_init__(self) -> None:
        if self.axes not in ("z", "xyz"):
            raise ValueError(f"axes={self.axes!r}; allowed: 'z', 'xyz'")
        if self.instances < 1:
            raise ValueError(f"instances={self.instances} must be >= 1")
        if self.shards < 1 or (self.shards > 1 and self.instances < 2 * self.shards):
            raise ValueError(
                f"shards={self.shards} with instances={self.instances}: shards must be >= 1, and with more than one "
                "shard each needs >= 2 instances (a single-instance emulator publishes without a namespace)"
            )
        if self.uq_shards < 0 or (self.uq_shards > 1 and self.instances < 2 * self.uq_shards):
            raise ValueError(
                f"uq_shards={self.uq_shards} with instances={self.instances}: uq_shards must be >= 0, and with more "
                "than one each needs >= 2 instances (the naming of a single instance has no namespace)"
            )
        if self.emulator_prefix and len(self.emulator_prefix) != self.shards:
            raise ValueError(
                f"{len(self.emulator_prefix)} emulator prefixes for shards={self.shards}: give one per shard"
            )
        if not self.duration >= 4 * self.steady_start + 0.5:
            raise ValueError(
                f"duration={self.duration} s is too short: at least 4·steady_start + 0.5 s "
                f"= {4 * self.steady_start + 0.5:g} s (two input levels, each with a steady part)"
            )
        if not (self.speed > 0 and self.output_rate > 0):
            raise ValueError("speed and output_rate must be > 0")

    @property
    def step_time(self) -> float:
        """When the input changes level [s]."""
        return 0.5 * self.duration


@dataclass
class DemoResult:
    """Where the results are and whether the run was complete."""

    out: Path
    bag: Path
    summary_json: Path
    summary_md: Path
    analysis_dir: Path | None
    report: Path | None
    expected_per_instance: int | None
    received: dict[str, int]
    lossless: bool
    complete: bool
    returncodes: dict[str, int]
    emulator_status: dict[str, str] = field(default_factory=dict)
    uq_status: dict[str, str] = field(default_factory=dict)
    wall_time_s: float = 0.0
    diagnostics: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    late: int = 0
    shard_dirs: list[Path] = field(default_factory=list)  # --shards K: each UQ shard's summary, bag, analysis


# ---------------------------------------------------------------------------------------------- processes


class _Child:
    """A child process in its own session, output to a log file, stopped by a signal to its group."""

    def __init__(self, name: str, command: Sequence[str], log: Path, env: dict[str, str]) -> None:
        self.name = name
        self.log = log
        self._handle: IO[str] = log.open("w")
        self.process = subprocess.Popen(
            list(command), env=env, stdout=self._handle, stderr=subprocess.STDOUT, text=True, start_new_session=True
        )

    def alive(self) -> bool:
        return self.process.poll() is None

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> int:
        """SIGINT to the process group, then SIGKILL if it does not exit in time; return the exit code."""
        if self.alive():
            try:
                os.killpg(self.process.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            try:
                self.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait()
        self._handle.close()
        return int(self.process.returncode)

    def tail(self, lines: int = 15) -> str:
        try:
            return "\n".join(self.log.read_text().splitlines()[-lines:])
        except OSError:
            return ""


def _child_env() -> dict[str, str]:
    # Built from os.environ as a whole: the ROS wheels' bootstrapper needs LD_LIBRARY_PATH with its marker.
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("MPLBACKEND", "Agg")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _ros_args(parameters: dict[str, Any]) -> list[str]:
    args = ["--ros-args"]
    for name, value in parameters.items():
        if isinstance(value, bool):
            text = "true" if value else "false"
        elif isinstance(value, float):
            text = repr(value)
        elif isinstance(value, list | tuple):
            text = "[" + ",".join(repr(float(v)) for v in value) + "]"
        elif isinstance(value, str):
            text = value if value else "''"
        else:
            text = str(value)
        args += ["-p", f"{name}:={text}"]
    return args


def emulator_parameters(options: DemoOptions) -> dict[str, Any]:
    """The emulator's parameters for the demo (thesis design values are the emulator's defaults)."""
    t = options.step_time
    parameters: dict[str, Any] = {
        "use_sim_time": True,
        "model": "mass_spring",
        "instances": options.instances,
        "seed": options.seed,
        "output_rate": float(options.output_rate),
        "profile.kind": "sampled",
        # The thesis ramp (0 to 2π rad/s in 5 ms), held; then a second level to excite the scale factor.
        "profile.times": [0.0, 0.005, t, t + 0.005],
        "profile.rates": [0.0, THESIS_RATE, THESIS_RATE, -THESIS_RATE],
        # A reliable keep-last writer drops a sample that is not acknowledged before `depth` newer ones:
        # 1000 samples (5 s at 200 Hz) ride out a subscriber that stalls for a chunk write or a batch.
        "qos_depth": 1000,
    }
    parameters.update({f"spread.{name}": float(value) for name, value in options.spreads.items()})
    parameters["axes"] = options.axes
    if options.device:
        from gyro_sim.device import load_device

        part = load_device(options.device)
        parameters["device"] = options.device
        parameters["model"] = part.model
        if part.demodulator_bandwidth >= 0.5 * options.output_rate:
            parameters["demodulator_bandwidth"] = 0.4 * options.output_rate
        # The demo's spreads are of the thesis' mass-spring parameters; a ring part keeps its own values.
        if part.model != "mass_spring":
            parameters = {k: v for k, v in parameters.items() if not k.startswith("spread.")}
    return parameters


def grid_origin_ns(t0_ns: int, output_rate: float) -> int:
    """Stamp of sample 0 [ns] of an emulator whose first tick sees /clock = ``t0_ns``: its anchor,
    t0 − round(P/2) with its exact period P (:mod:`gyro_sim.realtime`)."""
    return t0_ns - round(Fraction(1_000_000_000) / Fraction(output_rate) / 2)


def uq_parameters(options: DemoOptions, bag: Path, out: Path, t0_ns: int) -> dict[str, Any]:
    """The UQ node's parameters for the demo; ``t0_ns`` is the first /clock value (:func:`drive_clock`).

    The time origin is given, not learnt from the first sample a node receives: every UQ node (shard) has the
    same origin, and a sample missed at the very start counts as lost instead of moving the origin.
    """
    return {
        "time_origin_ns": grid_origin_ns(t0_ns, options.output_rate),
        # The UQ node only (node-scoped override): the same-process recorder's timers stay on wall time.
        "gyro_uq:use_sim_time": True,
        "instances": options.instances,
        "output_rate": float(options.output_rate),
        "steady_start": float(options.steady_start),
        "steady_end": float(options.step_time),
        "settle_time": float(options.steady_start),
        "raw_topic": IMU_DATA_RAW if options.raw else "",
        "record_path": str(bag),
        "record_all": True,
        "record_exclude": options.record_exclude,
        "summary_dir": str(out),
        "axes": options.axes,
    }


# ---------------------------------------------------------------------------------------------- clock node


class _ClockAndMonitor:
    """This process's ROS side: publishes /clock, watches /diagnostics, counts topic subscribers."""

    def __init__(self, stop: StopFlag | None = None) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from rclpy.signals import SignalHandlerOptions
        from rosgraph_msgs.msg import Clock

        self._rclpy = rclpy
        self._stop = stop
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("gyro_uq_demo", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._clock_cls = Clock
        self.clock_publisher = self.node.create_publisher(Clock, "/clock", QoSProfile(depth=10))
        self.statuses: dict[str, dict[str, str]] = {}
        self.messages: dict[str, str] = {}
        self.history: list[tuple[str, dict[str, str]]] = []
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)
        self.watched: list[str] = []
        self.newest_stamps: dict[str, int] = {}

    def watch(self, topics: Sequence[str]) -> None:
        """Keep the newest stamp [ns] of each emulator's truth topic (its progress, for the lock-step end)."""
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        for topic in topics:

            def on_truth(msg: Any, topic: str = topic) -> None:
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                self.newest_stamps[topic] = max(stamp, self.newest_stamps.get(topic, stamp))

            self.node.create_subscription(Vector3Stamped, topic, on_truth, qos)
            self.watched.append(topic)

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            # Every UQ node's status has the same name; its hardware_id (the node) tells the shards apart.
            name = f"{status.name} [{status.hardware_id}]"
            self.statuses[name] = {kv.key: kv.value for kv in status.values}
            self.messages[name] = status.message
            self.history.append((name, self.statuses[name]))

    def status(self, contains: str) -> tuple[dict[str, str], str]:
        for name, values in self.statuses.items():
            if contains in name:
                return values, self.messages.get(name, "")
        return {}, ""

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while True:
            if self._stop is not None and self._stop.requested:
                # The stop flag of the one shutdown idiom: unwind run_demo, which stops the children.
                raise KeyboardInterrupt(self._stop.signal_name)
            self.executor.spin_once(timeout_sec=max(0.0, min(0.01, deadline - time.monotonic())))
            if time.monotonic() >= deadline:
                return

    def publish_clock(self, stamp_ns: int) -> None:
        msg = self._clock_cls()
        msg.clock.sec, msg.clock.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        self.clock_publisher.publish(msg)

    def subscriber_counts(self, topics: Sequence[str]) -> list[int]:
        return [self.node.count_subscribers(t) for t in topics]

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


# ---------------------------------------------------------------------------------------------- the run


def _instance_topics(options: DemoOptions) -> list[str]:
    """The emulator topics that will have a subscriber: the UQ node's, and those the recorder records."""
    import re

    namespaces = instance_namespaces(0, options.instances)
    uq = {join_topic(ns, name) for ns in namespaces for name in (IMU_DATA, TRUE_PARAMETERS)}
    uq.add(join_topic(namespaces[0], TRUTH_RATE))
    if options.raw:
        uq |= {join_topic(ns, IMU_DATA_RAW) for ns in namespaces}
    names = (IMU_DATA, IMU_DATA_RAW, TRUTH_RATE, TRUE_PARAMETERS)
    topics = [join_topic(ns, name) for ns in namespaces for name in names]
    excluded = re.compile(options.record_exclude) if options.record_exclude else None
    return [t for t in topics if t in uq or excluded is None or not excluded.fullmatch(t)]


def _say(text: str) -> None:
    print(f"demo: {text}", file=sys.stderr, flush=True)


def run_demo(options: DemoOptions, stop: StopFlag | None = None) -> DemoResult:
    """Run the whole job; see the module docstring.

    Raises
    ------
    RuntimeError
        If a process fails to start or the topics are not matched within the discovery timeout.
    KeyboardInterrupt
        If interrupted: SIGINT before ``stop`` is installed, or a stop signal that set ``stop`` (the children
        are stopped first).
    """
    if options.shards > 1 or options.uq_shards > 1:
        from gyro_uq.demo_shards import run_sharded_demo

        return run_sharded_demo(options)
    out = options.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"
    if bag.exists() and any(bag.iterdir()):
        raise RuntimeError(f"{bag} exists and is not empty: choose a new --out folder")
    logs = out / "logs"
    logs.mkdir(exist_ok=True)
    env = _child_env()
    (out / "demo_options.json").write_text(
        json.dumps({k: (str(v) if isinstance(v, Path) else v) for k, v in options.__dict__.items()}, indent=1)
    )
    _say(f"{options.instances} instances, {options.duration:g} s, output in {out}")
    children: dict[str, _Child] = {}
    codes: dict[str, int] = {}
    monitor = _ClockAndMonitor(stop)
    expected: int | None = None
    emulator_status: dict[str, str] = {}
    uq_status: dict[str, str] = {}
    wall_time = 0.0
    try:
        # /clock starts at t0 (chosen now: the model clock is ours, it need not be the wall time of its start).
        t0_ns = time.time_ns()
        uq_command = [sys.executable, "-m", "gyro_uq", *_ros_args(uq_parameters(options, bag, out, t0_ns))]
        children["uq"] = _Child("gyro_uq", uq_command, logs / "uq.log", env)
        children["emulator"] = _Child(
            "gyro_sim",
            [sys.executable, "-m", "gyro_sim", *_ros_args(emulator_parameters(options))],
            logs / "emulator.log",
            env,
        )
        from gyro_sim.naming import instance_namespaces, join_topic

        monitor.watch([join_topic(instance_namespaces(0, options.instances)[0], "truth/angular_velocity")])
        _say("waiting for the emulator's topics to be matched by the UQ node and the recorder")
        wait_for_matching(monitor, children, _instance_topics(options), clock_subscribers=1)
        wait_for_reports(monitor, children, ["/gyro_sim:"], options.raw)
        wall_time = drive_clock(monitor, options, children, t0_ns)
        # The clock stands at t0 + duration: no further samples are due. An emulator that fell behind is
        # still publishing its backlog; its own count of published samples (in its /diagnostics, each second
        # on the steady clock) is final when two reports in a row agree.
        _say("model time reached; waiting for the emulator's last samples, then stopping it")
        expected = _settled_count(monitor, options)
        emulator_status, _ = monitor.status("MEMS gyroscope emulator")
        codes["emulator"] = children["emulator"].stop()
        # Wait until the UQ node has taken everything the emulator published (its status says so).
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and expected is not None:
            monitor.spin(0.5)
            uq, _ = monitor.status("gyro_uq")
            uq_status = dict(uq)
            if int(uq.get("data.received", "0")) >= expected * options.instances:
                break
        _say("stopping the UQ node (final statistics, summary, bag)")
        codes["uq"] = children["uq"].stop()
    except BaseException:
        for child in children.values():
            child.stop(timeout_s=20.0)
        raise
    finally:
        monitor.close()
    for name, code in codes.items():
        if code != 0:
            _say(f"{name} exited with code {code}; its log: {children[name].log}\n{children[name].tail()}")
    summary_json, summary_md = out / "uq_summary.json", out / "uq_summary.md"
    received: dict[str, int] = {}
    lossless = False
    late = 0
    if summary_json.is_file():
        summary = json.loads(summary_json.read_text())
        received = {s: int(t["received"]) for s, t in summary["loss"].items()}
        lossless = bool(summary["lossless"])
        late = int(summary.get("late", 0))
    complete = (
        expected is not None
        and received.get("data") == expected * options.instances
        and (not options.raw or received.get("raw") == expected * options.instances)
    )
    analysis_dir = report = None
    if options.analysis and bag.is_dir():
        from gyro_uq.analysis.analyze import analyze

        _say("analysing the bag")
        analysis_dir = out / "analysis"
        report = analyze(bag, analysis_dir).report
    return DemoResult(
        out,
        bag,
        summary_json,
        summary_md,
        analysis_dir,
        report,
        expected,
        received,
        lossless,
        complete,
        codes,
        emulator_status,
        uq_status,
        wall_time,
        list(monitor.history),
        late,
    )


def _check_alive(children: Mapping[str, _Child]) -> None:
    for name, child in children.items():
        if not child.alive():
            raise RuntimeError(f"{name} exited with {child.process.returncode}:\n{child.tail()}")


def wait_for_matching(
    monitor: _ClockAndMonitor, children: Mapping[str, _Child], topics: Sequence[str], clock_subscribers: int
) -> None:
    """Until every topic has a subscriber and /clock ``clock_subscribers`` (the emulators), then 1 s more.

    Raises
    ------
    RuntimeError
        If a child exits, or not everything is matched within ``DISCOVERY_TIMEOUT_S``.
    """
    deadline = time.monotonic() + DISCOVERY_TIMEOUT_S
    while True:
        monitor.spin(0.1)
        _check_alive(children)
        counts = monitor.subscriber_counts(topics)
        clocks = monitor.clock_publisher.get_subscription_count()
        if min(counts) >= 1 and clocks >= clock_subscribers:
            break
        if time.monotonic() > deadline:
            missing = [t for t, c in zip(topics, counts, strict=True) if c < 1][:5]
            raise RuntimeError(
                f"topics not matched after {DISCOVERY_TIMEOUT_S:g} s, e.g. {missing} "
                f"(/clock: {clocks} of {clock_subscribers} subscribers)"
            )
    # Graph discovery precedes endpoint matching by a few ms: a margin before the first sample.
    monitor.spin(1.0)


def wait_for_reports(
    monitor: _ClockAndMonitor, children: Mapping[str, _Child], markers: Sequence[str], raw: bool = True
) -> None:
    """Until every emulator has reported on /diagnostics (on the steady clock, so also while /clock stands)
    that each of its imu/data and truth writers (and imu/data_raw with ``raw``) has a matched reader.

    An emulator subscribes to /clock (use_sim_time) before it has loaded its compiled kernel and created its
    publishers and timers, and the UQ node's subscriptions are in the graph before any emulator exists: the
    matching checks can pass early. Its first timer tick, which anchors its sample grid, comes after its
    set-up; starting the clock only once every emulator reports makes that tick see the held t0.

    Raises
    ------
    RuntimeError
        If a child exits or an emulator does not report within ``DISCOVERY_TIMEOUT_S``.
    """
    deadline = time.monotonic() + DISCOVERY_TIMEOUT_S

    def waiting() -> list[str]:
        """Markers without a report, or whose writers are not all matched by a reader yet."""
        left = []
        for marker in markers:
            values = next((v for name, v in monitor.statuses.items() if name.startswith(marker)), None)
            streams = ("imu_data", "imu_data_raw") if raw else ("imu_data",)
            if values is None or any(values.get(f"unmatched_{s}_publishers", "0") != "0" for s in streams):
                left.append(marker)
        return left

    while waiting():
        monitor.spin(0.1)
        _check_alive(children)
        if time.monotonic() > deadline:
            raise RuntimeError(
                f"no /diagnostics, or writers without a matched reader, from {waiting()} after "
                f"{DISCOVERY_TIMEOUT_S:g} s"
            )


def final_clock_steps(t0_ns: int, duration: float, output_rate: float, from_ns: int) -> list[int]:
    """The /clock values of the lock-step end of a run: one output period P apart, after ``from_ns``, the last
    1 ns before sample ``floor(duration·rate + ½) + 1`` is due (≈ t0 + duration + P/2).

    An emulator anchored at t0 − P/2 (its first tick saw the held t0) has sample k due from t0 + (k − ½)·P,
    so that last value makes every sample up to ``floor(duration·rate + ½)`` due and none after. Steps of
    exactly P each pass one of the emulator's timer call times (its timer has period P on the same clock),
    i.e. each gives it one tick, whatever the timer's phase.
    """
    exact = Fraction(1_000_000_000) / Fraction(output_rate)  # the emulator's own grid period (realtime.py)
    anchor = grid_origin_ns(t0_ns, output_rate)
    last_sample = math.floor(Fraction(duration) * Fraction(output_rate) + Fraction(1, 2))
    last = anchor + math.ceil((last_sample + 1) * exact) - 1  # sample last_sample + 1 is due 1 ns later
    period = round(exact)
    count = max(0, (last - from_ns - 1) // period)
    return [last - j * period for j in range(count, -1, -1)]


def _lock_step_end(monitor: _ClockAndMonitor, t0_ns: int, options: DemoOptions, from_ns: int) -> None:
    """Step /clock by one period to the end, each step once every watched emulator has ticked or is caught up.

    An emulator behind the clock works its backlog off only at its timer ticks (a few samples each), and its
    ticks stop when the clock stops: a clock that simply ends leaves a loaded emulator's last samples
    unpublished, and the count per instance would depend on the load.
    """
    period = round(1e9 / options.output_rate)
    anchor = t0_ns - period // 2

    def newest_slots() -> dict[str, int]:
        return {topic: (stamp - anchor + period // 2) // period for topic, stamp in monitor.newest_stamps.items()}

    for value in final_clock_steps(t0_ns, options.duration, options.output_rate, from_ns):
        before = newest_slots()
        due = (value - anchor) // period
        monitor.publish_clock(value)
        deadline = time.monotonic() + LOCK_STEP_TIMEOUT_S
        while time.monotonic() < deadline:
            monitor.spin(0.0005)
            now = newest_slots()
            # Done when caught up, or when this step's tick did a full tick's work: a bare "some progress"
            # would also count the tail of the previous tick's burst, and two steps per tick lose a tick.
            if len(now) == len(monitor.watched) and all(
                slot >= due or slot - before.get(topic, slot) >= min(due - before.get(topic, slot), SAMPLES_PER_TICK)
                for topic, slot in now.items()
            ):
                break


def drive_clock(monitor: _ClockAndMonitor, options: DemoOptions, children: Mapping[str, _Child], t0_ns: int) -> float:
    """Publish /clock from t0 (held first, :func:`hold_clock`) to t0 + duration at ``speed``, the last
    ``LOCK_STEP_S`` in lock step with the emulators (:func:`_lock_step_end`, on the truth topics the monitor
    watches); return the wall time [s].

    Raises
    ------
    RuntimeError
        If a child exits meanwhile.
    """
    hold_clock(monitor, t0_ns)
    clock_step_s = 0.001
    progress = _progress(options)
    wall0 = time.monotonic()
    model = 0.0
    shown = 0.0
    real_time_end = max(0.0, options.duration - LOCK_STEP_S)
    while model < real_time_end:
        model = min(real_time_end, (time.monotonic() - wall0) * options.speed)
        monitor.publish_clock(t0_ns + int(model * 1e9))
        monitor.spin(clock_step_s)
        if progress is not None and model - shown >= 0.2:
            progress.update(model - shown)
            shown = model
            values, message = monitor.status("gyro_uq")
            if values:
                progress.set_postfix_str(
                    f"{float(values.get('data.rate', 'nan')):.0f} imu/data msg/s, {message}", refresh=False
                )
        _check_alive(children)
    _lock_step_end(monitor, t0_ns, options, t0_ns + int(model * 1e9))
    _check_alive(children)
    wall_time = time.monotonic() - wall0
    if progress is not None:
        progress.update(options.duration - shown)
        progress.close()
    return wall_time


def hold_clock(monitor: _ClockAndMonitor, t0_ns: int) -> None:
    """Publish /clock = ``t0_ns`` for ``CLOCK_HOLD_S``: each emulator's first tick (which anchors its sample
    grid, :mod:`gyro_sim.realtime`) then sees exactly t0, whichever /clock message it receives first."""
    deadline = time.monotonic() + CLOCK_HOLD_S
    while time.monotonic() < deadline:
        monitor.publish_clock(t0_ns)
        monitor.spin(0.01)


def _settled_count(monitor: _ClockAndMonitor, options: DemoOptions, timeout_s: float = 60.0) -> int | None:
    """The emulator's published_samples once it no longer changes (None if it never reports)."""
    deadline = time.monotonic() + timeout_s
    seen = len(monitor.history)
    previous: int | None = None
    while time.monotonic() < deadline:
        monitor.spin(0.1)
        reports = [v for name, v in monitor.history[seen:] if "emulator" in name and v.get("published_samples")]
        seen = len(monitor.history)
        for values in reports:
            count = int(values["published_samples"])
            if count == previous:
                return count
            previous = count
    return previous


def _progress(options: DemoOptions) -> Any:
    if not options.progress:
        return None
    from tqdm import tqdm

    return tqdm(
        total=options.duration,
        unit="s",
        desc="model time",
        file=sys.stderr,
        bar_format=("{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}{postfix}]"),
    )


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="demo",
        description="Run N randomised gyroscopes, the UQ node and the MCAP recording over DDS, then the analysis.",
    )
    defaults = DemoOptions(out=Path("."))
    parser.add_argument("-n", "--instances", type=int, default=defaults.instances, help="instances (%(default)s)")
    parser.add_argument("-d", "--duration", type=float, default=defaults.duration, help="model seconds (%(default)s)")
    parser.add_argument("-o", "--out", type=Path, help="output folder (default runs/demo-<date>-<time>)")
    parser.add_argument("--seed", type=int, default=defaults.seed, help="population seed (%(default)s)")
    parser.add_argument("--rate", type=float, default=defaults.output_rate, help="output rate in Hz (%(default)s)")
    parser.add_argument("--speed", type=float, default=1.0, help="model seconds per wall second (%(default)s)")
    parser.add_argument("--device", default="", help="a part to emulate: preset name or device/Kalibr YAML file")
    parser.add_argument("--axes", choices=("z", "xyz"), default="z", help="single-axis devices or triads (%(default)s)")
    parser.add_argument("--no-raw", action="store_true", help="statistics of imu/data only")
    parser.add_argument("--no-analysis", action="store_true", help="skip the plots and the report")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--shards",
        type=int,
        default=1,
        help="K emulator processes and K UQ nodes over instance ranges, merged (%(default)s)",
    )
    parser.add_argument("--uq-shards", type=int, default=0, help="UQ nodes, if not as many as --shards (0: as many)")
    parser.add_argument(
        "--emulator-prefix",
        action="append",
        default=[],
        metavar="COMMAND",
        help="with --shards: run an emulator shard under this command prefix, once per shard in "
        "order (e.g. 'ip netns exec host_a')",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m gyro_uq.demo`` (and ``./scripts/demo``)."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        options = DemoOptions(
            instances=args.instances,
            duration=args.duration,
            out=args.out if args.out is not None else DemoOptions().out,
            seed=args.seed,
            output_rate=args.rate,
            speed=args.speed,
            raw=not args.no_raw,
            analysis=not args.no_analysis,
            progress=not args.no_progress,
            shards=args.shards,
            uq_shards=args.uq_shards,
            emulator_prefix=tuple(tuple(shlex.split(p)) for p in args.emulator_prefix),
            device=args.device,
            axes=args.axes,
        )
        if options.device:
            from gyro_sim.device import load_device

            part = load_device(options.device)
            if part.demodulator_bandwidth >= 0.5 * options.output_rate:
                _say(
                    f"{options.device}: demodulator bandwidth {part.demodulator_bandwidth:g} Hz lowered to "
                    f"{0.4 * options.output_rate:g} Hz for the demo's {options.output_rate:g} Hz (use --rate)"
                )
    except ValueError as error:
        parser.error(str(error))
    from gyro_sim.shutdown import stop_on_signals  # imports rclpy: not before the options are checked

    try:
        with stop_on_signals() as stop:
            result = run_demo(options, stop)
    except KeyboardInterrupt:
        _say("interrupted; the processes were stopped")
        return 130
    except RuntimeError as error:
        _say(f"failed: {error}")
        return 1
    per_instance = "unknown" if result.expected_per_instance is None else str(result.expected_per_instance)
    print(f"\nDemo finished: {options.instances} instances, {per_instance} samples each were published.")
    print(f"  received by the UQ node: {', '.join(f'{k} {v}' for k, v in result.received.items())}")
    if not any(result.received.values()):
        print("  NOTHING WAS RECEIVED by the UQ node: no statistics (see the summary and logs)")
    print(f"  complete, nothing lost: {'yes' if result.complete and result.lossless else 'NO (see the summary)'}")
    if result.late:
        print(f"  late samples:          {result.late} (after their live ensemble row; in the final statistics)")
    print(f"  bag (rosbag2 MCAP):    {result.bag}")
    print(f"  UQ summary:            {result.summary_md}  (+ {result.summary_json.name})")
    if result.report is not None:
        print(f"  analysis report:       {result.report}")
        print(f"  plots:                 {result.analysis_dir}/*.png")
    for shard in result.shard_dirs:
        print(f"  shard:                 {shard}  (its bag, summary and analysis)")
    print(f"  logs:                  {result.out / 'logs'}")
    return exit_code(result)


def exit_code(result: DemoResult) -> int:
    """1 if a process failed or the UQ node received no sample at all (a run without data is a failure),
    else 0 (loss is reported, not an error: the run completed)."""
    failed = any(code != 0 for code in result.returncodes.values())
    return 1 if failed or not any(result.received.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
