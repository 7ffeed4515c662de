#!/usr/bin/env python3
"""Benchmark of the emulator node: real-time capacity and DDS delivery, measured in one run.

1. Capacity: the largest number N of instances one node sustains at the output rate (200 Hz) with zero
   overruns (no tick whose work took longer than one output period) and no skipped samples, and the
   largest N it sustains in real time at all (late ticks caught up, nothing skipped, real-time factor 1),
   both read from the node's own /diagnostics over a steady window. N grows geometrically until the node
   falls behind, then the gaps are bisected; a failing run is repeated once (shared machines) and the better
   window counts. The CPU time of the node's thread per simulated second, fitted linearly in N, gives the
   N at which one dedicated core would saturate. No data subscriber is attached: the node's own cost.
2. Delivery: for N = 1, 20, 100, a reliable subscriber in this process (raw CDR, EventsExecutor) receives
   ``imu/data`` of every instance; it reports messages per second received and the samples lost, counted
   from the stamps (every instance's stamps are a gap-free 1/output_rate grid), together with the node's
   overruns during the same window. A second row per N subscribes to both Imu topics (2·N·rate messages/s).

With ``--axes xyz`` every N counts triads (three resonators and one three-axis Imu per device; issue
target: 100 triads at 200 Hz, both Imu channels, zero loss); ``--device`` emulates a preset with its
IEEE 952 terms on (the demodulator bandwidth is lowered below the output Nyquist frequency if needed).

Usage: ``.venv/bin/python scripts/bench_node.py [--duration 8] [--rate 200] [--axes xyz] [--device crh03]``.
It sets its own ROS_DOMAIN_ID (unless given) and localhost-only discovery. The machine's load matters: the numbers are
those of the run, printed with the load average.
"""

from __future__ import annotations

import argparse
import os
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("ROS_DOMAIN_ID", str(1 + (os.getpid() + 37) % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

NODE = Path(sys.executable).parent / "gyro_sim_node"
NS = 1_000_000_000


@dataclass
class Window:
    """What the node's diagnostics said over the measured window."""

    overruns: int
    skipped: int
    real_time_factor: float
    compute_load: float
    cpu_load: float
    longest_tick_ms: float


def zero_overruns(w: Window) -> bool:
    """No tick longer than a period, no skipped sample, simulated time at the clock's pace."""
    return w.overruns == 0 and real_time(w)


def real_time(w: Window) -> bool:
    """Simulated time kept the clock's pace (late ticks caught up), nothing skipped."""
    return w.skipped == 0 and abs(w.real_time_factor - 1.0) < 0.01


class Bench:
    def __init__(self) -> None:
        rclpy.init()
        self.node = rclpy.create_node("gyro_sim_bench")
        self.executor = EventsExecutor()
        self.executor.add_node(self.node)
        self.diagnostics: list[dict[str, str]] = []
        self.extra: list[str] = []  # -p arguments of every node started (axes, device)
        self.device = ""
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 100)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if "gyroscope emulator" in status.name:
                self.diagnostics.append({kv.key: kv.value for kv in status.values})

    def spin_for(self, duration: float) -> None:
        end = time.monotonic() + duration
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)

    def start(self, instances: int, rate: float) -> subprocess.Popen:
        self.diagnostics.clear()
        args = ["--ros-args", "-p", f"instances:={instances}", "-p", f"output_rate:={rate}", *self.extra]
        bandwidth = 50.0
        if self.device:
            from gyro_sim.device import load_device

            bandwidth = load_device(self.device).demodulator_bandwidth
        if 0.5 * rate <= bandwidth:
            args += ["-p", f"demodulator_bandwidth:={0.2 * rate}"]
        process = subprocess.Popen(
            [str(NODE), *args], env=dict(os.environ), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
        )
        deadline = time.monotonic() + 120
        while not self.diagnostics and time.monotonic() < deadline:
            if process.poll() is not None:
                raise RuntimeError(f"node exited: {process.stderr.read() if process.stderr else ''}")
            self.spin_for(0.2)
        return process

    @staticmethod
    def stop(process: subprocess.Popen) -> None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()

    def window(self, start_index: int) -> Window:
        first, last = self.diagnostics[start_index], self.diagnostics[-1]
        steady = self.diagnostics[start_index + 1 :]
        factors = [float(d["real_time_factor"]) for d in steady if d["real_time_factor"] != "n/a"]
        return Window(
            overruns=int(last["overruns"]) - int(first["overruns"]),
            skipped=int(last["skipped_samples"]) - int(first["skipped_samples"]),
            real_time_factor=min(factors) if factors else float("nan"),
            compute_load=max(float(d["compute_load"]) for d in steady) if steady else float("nan"),
            cpu_load=max(float(d["cpu_load"]) for d in steady) if steady else float("nan"),
            longest_tick_ms=max(float(d["longest_tick_ms"]) for d in steady) if steady else float("nan"),
        )

    def capacity_run(self, instances: int, rate: float, duration: float) -> Window:
        process = self.start(instances, rate)
        try:
            self.spin_for(2.0)  # let the first seconds (discovery, caches) pass
            start_index = len(self.diagnostics) - 1
            self.spin_for(duration)
            return self.window(start_index)
        finally:
            self.stop(process)

    def delivery_run(
        self, instances: int, rate: float, duration: float, topics: tuple[str, ...]
    ) -> tuple[float, int, int, Window]:
        """(messages/s received, messages received, samples lost, node window)."""
        process = self.start(instances, rate)
        period = round(NS / rate)
        first: dict[str, int] = {}
        last: dict[str, int] = {}
        counts: dict[str, int] = {}
        subscriptions = []

        def counter(key: str) -> Callable[[bytes], None]:
            def on_message(data: bytes) -> None:
                seconds, nanoseconds = struct.unpack_from("<iI", data, 4)  # header.stamp after the CDR header
                stamp = seconds * NS + nanoseconds
                first.setdefault(key, stamp)
                last[key] = stamp
                counts[key] = counts.get(key, 0) + 1

            return on_message

        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        try:
            for i in range(instances):
                prefix = f"gyro_{i:03d}/" if instances > 1 else ""
                for topic in topics:
                    key = prefix + topic
                    subscriptions.append(self.node.create_subscription(Imu, key, counter(key), qos, raw=True))
            self.spin_for(2.0)  # matching
            counts.clear()
            first.clear()
            start_index = len(self.diagnostics) - 1
            began = time.monotonic()
            self.spin_for(duration)
            elapsed = time.monotonic() - began
            received = sum(counts.values())
            expected = sum((last[k] - first[k]) // period + 1 for k in counts)
            missing_topics = instances * len(topics) - len(counts)
            lost = expected - received + missing_topics * int(duration * rate)
            return received / elapsed, received, lost, self.window(start_index)
        finally:
            for s in subscriptions:
                self.node.destroy_subscription(s)
            self.stop(process)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=8.0, help="measured window per run [s]")
    parser.add_argument("--rate", type=float, default=200.0, help="output rate [Hz]")
    parser.add_argument("--max-instances", type=int, default=1000)
    parser.add_argument("--axes", choices=("z", "xyz"), default="z", help="single-axis devices or triads")
    parser.add_argument("--device", default="", help="preset or device file for every node (default: none)")
    options = parser.parse_args()
    bench = Bench()
    bench.extra = ["-p", f"axes:={options.axes}"] + (["-p", f"device:={options.device}"] if options.device else [])
    bench.device = options.device
    try:
        print(
            f"gyro_sim node benchmark: axes {options.axes}, device {options.device or 'none'}, "
            f"{options.rate:g} Hz, {options.duration:g} s windows, {os.cpu_count()} cores, "
            f"load average {os.getloadavg()[0]:.2f}, ROS_DOMAIN_ID {os.environ['ROS_DOMAIN_ID']}"
        )
        print("\n1. real-time capacity (no data subscriber)")
        print("   (wall/cpu load: tick work per simulated second, on the wall clock / in CPU time of the thread)")
        header = ("N", "overruns", "skipped", "RTF min", "wall load", "cpu load", "longest tick")
        print(" ".join(f"{h:>{w}}" for h, w in zip(header, (6, 9, 8, 8, 9, 9, 13), strict=True)))
        measured: dict[int, Window] = {}

        def run(n: int) -> Window:
            # This may be a shared machine: a run that fails is repeated once, and the better window counts.
            for attempt in range(2):
                w = bench.capacity_run(n, options.rate, options.duration)
                verdict = (
                    "zero overruns" if zero_overruns(w) else ("real time, overruns" if real_time(w) else "FALLS BEHIND")
                )
                print(f"{n:>6} {w.overruns:>9} {w.skipped:>8} {w.real_time_factor:>8.4f} {w.compute_load:>9.3f} "
                      f"{w.cpu_load:>9.3f} {w.longest_tick_ms:>10.2f} ms  {verdict}"
                      + (" (repeat)" if attempt else ""), flush=True)  # fmt: skip
                best = measured.get(n)
                if best is None or (w.overruns, w.skipped) < (best.overruns, best.skipped):
                    measured[n] = w
                if zero_overruns(w):
                    break
            return measured[n]

        def largest(accept: Callable[[Window], bool]) -> tuple[int, int | None]:
            """Bisect between the largest accepted and the smallest refused N measured so far."""
            while True:
                good = max((n for n, w in measured.items() if accept(w)), default=0)
                bad = min((n for n, w in measured.items() if not accept(w) and n > good), default=None)
                if bad is None or bad - good <= max(1, good // 10):
                    return good, bad
                run((good + bad) // 2)

        for n in (1, 10, 50, 100, 200, 400, 700, 1000):
            if n > options.max_instances:
                break
            if not real_time(run(n)):
                break
        for label, accept in (("with zero overruns", zero_overruns), ("in real time (catching up)", real_time)):
            good, bad = largest(accept)
            limit = "" if bad is not None else f" (the largest tried, limit {options.max_instances})"
            print(f"largest N sustained {label}: {good}{limit}")
        sizes = np.array(sorted(measured), dtype=float)
        loads = np.array([measured[int(n)].cpu_load for n in sizes])
        slope, intercept = np.polyfit(sizes, loads, 1)
        print(f"CPU time of the node's thread per simulated second ≈ {intercept:.3f} + {slope * 100:.3f}·N/100: "
              f"one dedicated core would be saturated at N ≈ {(1 - intercept) / slope:.0f}")  # fmt: skip

        print("\n2. DDS delivery to one reliable subscriber (raw CDR, EventsExecutor), losses from the stamps")
        header = ("N", "topics", "offered/s", "received/s", "received", "lost", "overruns")
        print(" ".join(f"{h:>{w}}" for h, w in zip(header, (6, 16, 10, 11, 9, 6, 9), strict=True)))
        for n in (1, 20, 100):
            for topics in (("imu/data",), ("imu/data", "imu/data_raw")):
                rate_received, received, lost, w = bench.delivery_run(n, options.rate, options.duration, topics)
                offered = n * len(topics) * options.rate
                label = "+".join(t.split("/")[-1] for t in topics)
                print(f"{n:>6} {label:>16} {offered:>10.0f} {rate_received:>11.0f} {received:>9} {lost:>6} "
                      f"{w.overruns:>9}", flush=True)  # fmt: skip
    finally:
        bench.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
