"""The UQ node's parameters (one table: name, default, unit, meaning) and its topic naming, free of DDS.

The defaults follow the emulator (:mod:`gyro_sim.node`): per instance namespace ``gyro_000``, ``gyro_001``,
… (no prefix for a single instance) with ``imu/data`` and ``imu/data_raw`` (sensor_msgs/Imu),
``truth/angular_velocity`` (geometry_msgs/Vector3Stamped) and ``true_parameters``
(diagnostic_msgs/DiagnosticStatus, transient local), at 200 Hz.

Which instances
---------------
``namespaces`` (an explicit list) wins; else ``instances`` > 0 gives the emulator's own naming for that
many instances from ``first_instance``; else (0) instances are *discovered*: every topic
``<emulator_namespace>/<ns>/<imu_topic>`` whose ``<ns>`` fully matches ``namespace_pattern``. With a fixed
list the subscriptions exist before the emulator starts, so no early sample is missed while discovering.
An instance's index is the number at the end of its namespace (``gyro_007`` → 7), else its position in the
list plus ``first_instance``.

Axes
----
``axes`` (the emulator's parameter of the same name and meaning): ``z`` (default) for single-axis gyros,
whose rate is ``angular_velocity.z``; ``xyz`` for triads, whose every Imu message carries x, y, z and whose
truth is the full rate vector: the statistics are then per axis (:mod:`gyro_uq.stats.axes`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

from gyro_sim.naming import IMU_DATA, IMU_DATA_RAW, TRUE_PARAMETERS, TRUTH_RATE, instance_namespaces, join_topic
from gyro_uq.stats.accumulator import UqSettings
from gyro_uq.stats.axes import AXES_CHOICES

__all__ = [
    "UQ_PARAMETERS",
    "UqNodeConfig",
    "UqParameter",
    "markdown_table",
]

ParameterValue = bool | int | float | str | tuple[str, ...]


@dataclass(frozen=True)
class UqParameter:
    """One ROS parameter of the UQ node: name, default (its type is the ROS type), meaning, unit."""

    name: str
    default: ParameterValue
    description: str
    unit: str = ""


UQ_PARAMETERS: Final[Mapping[str, UqParameter]] = {
    p.name: p
    for p in (
        UqParameter("instances", 0, "number of emulator instances to subscribe to (emulator naming); 0: discover"),
        UqParameter("first_instance", 0, "global index of the first instance (with instances > 0)"),
        UqParameter("namespaces", ("",), "explicit instance namespaces, e.g. [gyro_000, gyro_001]; [''] or []: unused"),
        UqParameter("namespace_pattern", "gyro_[0-9]+", "regex an instance namespace must match when discovering"),
        UqParameter("emulator_namespace", "", "namespace the emulator node runs in (prefix of every instance)"),
        UqParameter("imu_topic", IMU_DATA, "demodulated rate (sensor_msgs/Imu), relative to the instance"),
        UqParameter("raw_topic", IMU_DATA_RAW, "raw rate (sensor_msgs/Imu); '' to leave the raw channel out"),
        UqParameter("truth_topic", TRUTH_RATE, "true input rate (geometry_msgs/Vector3Stamped)"),
        UqParameter("parameters_topic", TRUE_PARAMETERS, "true parameters (diagnostic_msgs/DiagnosticStatus)"),
        UqParameter(
            "truth_mode",
            "shared",
            "shared: one emulator feeds every instance the same input, so only the first instance's truth "
            "topic is subscribed (a third fewer messages); per_instance: every instance's own truth",
        ),
        UqParameter(
            "axes",
            "z",
            "z: single-axis gyros (rate about z); xyz: triads, one Imu with x, y, z per sample and statistics "
            "per axis (the emulator's parameter of the same name)",
        ),
        UqParameter("output_rate", 200.0, "the emulator's output rate: sample period of the time grid", "Hz"),
        UqParameter(
            "time_origin_ns",
            0,
            "time origin t0 (stamp of the emulator's sample 0); 0: first stamp minus one period",
            "ns",
        ),
        UqParameter("steady_start", 0.1, "start of the steady window after the time origin", "s"),
        UqParameter("steady_end", 0.0, "end of the steady window (exclusive); 0: to the end of the run", "s"),
        UqParameter(
            "settle_time", 0.0, "if > 0: a sample is steady only if the truth was constant this long before it", "s"
        ),
        UqParameter("convergence_step", 100, "time points per step of the temporal convergence table"),
        UqParameter("confidence", 0.95, "level of every confidence interval"),
        UqParameter("late_after", 3.0, "an ensemble row is published once samples this much newer arrived", "s"),
        UqParameter("truth_retention", 10.0, "how long a rate sample waits for its truth", "s"),
        UqParameter("convergence_tolerance", 1e-3, "absolute tolerance of the convergence points of means", "rad/s"),
        UqParameter("convergence_rtol", 0.05, "relative tolerance of the convergence points of standard deviations"),
        UqParameter(
            "ensemble_window",
            10.0,
            "per-time ensemble rows are kept this long after they were published, then released (memory, "
            "publish cost and summary size stay bounded for any run length); 0: released once published",
            "s",
        ),
        UqParameter(
            "convergence_max_points",
            6000,
            "length of the temporal convergence table (thesis: up to 6000 time points); bounds its memory",
        ),
        UqParameter(
            "stale_timeout",
            2.0,
            "an instance silent this long is reported (WARN) and its overdue samples count as lost",
            "s",
        ),
        UqParameter("dead_timeout", 10.0, "an instance silent this long is reported dead (ERROR)", "s"),
        UqParameter(
            "segment_gap",
            10.0,
            "stamps that jump this far (an emulator restarted under the node) start a new run segment",
            "s",
        ),
        UqParameter(
            "restart_hold",
            2.0,
            "samples of an instance that resume after stale_timeout of silence wait this long at most for its "
            "true_parameters (a restart: they start the new segment), then join the current one; 0: no wait",
            "s",
        ),
        UqParameter("publish_period", 1.0, "period of the statistics topics and /diagnostics", "s"),
        UqParameter("process_period", 0.25, "period at which received samples are parsed and accumulated", "s"),
        UqParameter("summary_dir", "", "folder for uq_summary.json and uq_summary.md at shutdown; '': none"),
        UqParameter(
            "record_path", "", "record a rosbag2 MCAP bag folder in this process (new or empty folder); '': none"
        ),
        UqParameter(
            "record_all", True, "with record_path: also record every other visible topic (diagnostics, rosout, ...)"
        ),
        UqParameter("record_exclude", "", "with record_path and record_all: regex of further topics not to record"),
        UqParameter("record_flush_interval", 0.5, "with record_path: crash loss window (chunk age limit)", "s"),
        UqParameter(
            "max_bag_size", 0, "with record_path: split the bag when a file reaches this size (rosbag2); 0: never", "B"
        ),
        UqParameter(
            "max_bag_duration",
            0,
            "with record_path: split the bag when a file spans this long (rosbag2); 0: never",
            "s",
        ),
        UqParameter("executor", "events", "events (rclpy.experimental.EventsExecutor, ~2x cheaper) or single"),
        UqParameter("qos_depth", 1000, "keep-last depth of the reliable subscriptions"),
        UqParameter("discovery_period", 0.2, "graph poll period for discovering instances and topics", "s"),
    )
}

_TRUTH_MODES: Final = ("shared", "per_instance")
_EXECUTORS: Final = ("events", "single")


@dataclass(frozen=True)
class UqNodeConfig:
    """Validated parameter values of the UQ node (meanings in :data:`UQ_PARAMETERS`)."""

    instances: int
    first_instance: int
    namespaces: tuple[str, ...]
    namespace_pattern: str
    emulator_namespace: str
    imu_topic: str
    raw_topic: str
    truth_topic: str
    parameters_topic: str
    truth_mode: str
    axes: str
    output_rate: float
    time_origin_ns: int
    steady_start: float
    steady_end: float
    settle_time: float
    convergence_step: int
    confidence: float
    late_after: float
    truth_retention: float
    convergence_tolerance: float
    convergence_rtol: float
    ensemble_window: float
    convergence_max_points: int
    stale_timeout: float
    dead_timeout: float
    segment_gap: float
    restart_hold: float
    publish_period: float
    process_period: float
    summary_dir: str
    record_path: str
    record_all: bool
    record_exclude: str
    record_flush_interval: float
    max_bag_size: int
    max_bag_duration: int
    executor: str
    qos_depth: int
    discovery_period: float

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> UqNodeConfig:
        """Validate a complete set of values (defaults filled in for missing names).

        Raises
        ------
        ValueError
            Naming the parameter, its value and what is allowed.
        """
        unknown = sorted(set(values) - set(UQ_PARAMETERS))
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown}; allowed: {sorted(UQ_PARAMETERS)}")
        merged = {name: values.get(name, p.default) for name, p in UQ_PARAMETERS.items()}
        merged["namespaces"] = tuple(str(n).strip("/") for n in merged["namespaces"] if str(n).strip("/"))
        for name in (
            "instances",
            "first_instance",
            "time_origin_ns",
            "convergence_step",
            "qos_depth",
            "convergence_max_points",
            "max_bag_size",
            "max_bag_duration",
        ):
            merged[name] = int(merged[name])
        for name in ("instances", "first_instance", "time_origin_ns", "max_bag_size", "max_bag_duration"):
            if merged[name] < 0:
                raise ValueError(f"{name}={merged[name]!r} must be >= 0")
        for name in ("convergence_step", "qos_depth"):
            if merged[name] < 1:
                raise ValueError(f"{name}={merged[name]!r} must be >= 1")
        for name in (
            "output_rate",
            "publish_period",
            "process_period",
            "truth_retention",
            "discovery_period",
            "record_flush_interval",
            "stale_timeout",
            "dead_timeout",
            "segment_gap",
        ):
            value = float(merged[name])
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}={merged[name]!r} must be a finite value > 0")
            merged[name] = value
        for name in (
            "steady_start",
            "steady_end",
            "settle_time",
            "late_after",
            "convergence_tolerance",
            "convergence_rtol",
            "ensemble_window",
            "restart_hold",
        ):
            value = float(merged[name])
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}={merged[name]!r} must be a finite value >= 0")
            merged[name] = value
        if merged["steady_end"] and merged["steady_end"] <= merged["steady_start"]:
            raise ValueError(
                f"steady_end={merged['steady_end']!r} s must be 0 (no end) or greater than "
                f"steady_start={merged['steady_start']!r} s"
            )
        if merged["convergence_max_points"] < merged["convergence_step"]:
            raise ValueError(
                f"convergence_max_points={merged['convergence_max_points']!r} must be >= "
                f"convergence_step={merged['convergence_step']!r}"
            )
        if merged["dead_timeout"] < merged["stale_timeout"]:
            raise ValueError(
                f"dead_timeout={merged['dead_timeout']!r} s must be >= stale_timeout={merged['stale_timeout']!r} s"
            )
        if not 0.0 < float(merged["confidence"]) < 1.0:
            raise ValueError(f"confidence={merged['confidence']!r} must lie in (0, 1)")
        if merged["truth_mode"] not in _TRUTH_MODES:
            raise ValueError(f"truth_mode={merged['truth_mode']!r} is not allowed; use one of {_TRUTH_MODES}")
        if merged["axes"] not in AXES_CHOICES:
            raise ValueError(f"axes={merged['axes']!r} is not allowed; use one of {AXES_CHOICES}")
        if merged["executor"] not in _EXECUTORS:
            raise ValueError(f"executor={merged['executor']!r} is not allowed; use one of {_EXECUTORS}")
        for name in ("namespace_pattern", "record_exclude"):
            try:
                re.compile(merged[name])
            except re.error as exc:
                raise ValueError(f"{name}={merged[name]!r} is not a regex: {exc}") from None
        for name in ("imu_topic", "truth_topic", "parameters_topic"):
            if not str(merged[name]).strip("/"):
                raise ValueError(f"{name} must not be empty")
        merged["emulator_namespace"] = str(merged["emulator_namespace"]).strip("/")
        merged["record_all"] = bool(merged["record_all"])
        return cls(**merged)

    @property
    def sample_period_ns(self) -> int:
        """Sample period [ns], rounded to the nearest nanosecond."""
        return round(1e9 / self.output_rate)

    def settings(self) -> UqSettings:
        """The accumulator settings these parameters describe."""
        return UqSettings(
            sample_period_ns=self.sample_period_ns,
            steady_start=self.steady_start,
            steady_end=self.steady_end or None,
            settle_time=self.settle_time,
            convergence_step=self.convergence_step,
            confidence=self.confidence,
            late_after=self.late_after,
            truth_retention=self.truth_retention,
            convergence_tolerance=self.convergence_tolerance,
            convergence_rtol=self.convergence_rtol,
            ensemble_window=self.ensemble_window,
            convergence_max_points=self.convergence_max_points,
            axes=self.axes,
        )

    def fixed_namespaces(self) -> list[str] | None:
        """The instance namespaces if they are given (list or count), None if they are discovered."""
        if self.namespaces:
            return list(self.namespaces)
        if self.instances > 0:
            return instance_namespaces(self.first_instance, self.instances)
        return None

    def topic(self, namespace: str, name: str) -> str:
        """Fully qualified topic of an instance."""
        return join_topic(self.emulator_namespace, namespace, name)

    def discovered_namespace(self, topic: str) -> str | None:
        """The instance namespace of a graph topic ``<emulator_ns>/<ns>/<imu_topic>``, if it is one."""
        prefix = join_topic(self.emulator_namespace, "", "")
        suffix = "/" + self.imu_topic.strip("/")
        if not (topic.startswith(prefix) and topic.endswith(suffix)):
            return None
        namespace = topic[len(prefix) : len(topic) - len(suffix)].strip("/")
        return namespace if re.fullmatch(self.namespace_pattern, namespace) else None


def markdown_table(parameters: Sequence[UqParameter] | None = None) -> str:
    """The parameters as a Markdown table (name, default, unit, meaning), for documentation."""
    rows = ["| parameter | default | unit | meaning |", "|---|---|---|---|"]
    for p in parameters if parameters is not None else UQ_PARAMETERS.values():
        default = "[" + ", ".join(repr(v) for v in p.default) + "]" if isinstance(p.default, tuple) else repr(p.default)
        text = p.description.replace("|", "\\|")
        rows.append(f"| `{p.name}` | {default} | {p.unit} | {text} |")
    return "\n".join(rows)


if __name__ == "__main__":  # pragma: no cover - documentation helper
    print(markdown_table())
