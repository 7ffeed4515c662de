"""Names, namespaces and stamps shared by the emulator and the UQ tools: the one place that states them.

ROS-free (plain Python), so :mod:`gyro_sim` and :mod:`gyro_uq` (node, bag analysis, demo) both import it and
the conventions cannot drift apart.

Instances
    One emulator instance publishes under no namespace; N > 1 instances under ``gyro_000``, ``gyro_001``, …
    (the instance's global index, ``first_instance`` + position, zero-padded to at least three digits).
Topics, relative to an instance's namespace
    :data:`IMU_DATA` (demodulated, calibrated rate), :data:`IMU_DATA_RAW` (raw rate), :data:`TRUTH_RATE`
    (true input rate), :data:`TRUE_PARAMETERS` (each instance's drawn parameters, latched) and the node's
    input :data:`RATE_INPUT`.
Stamps
    Integer nanoseconds since the clock's epoch; ``builtin_interfaces/Time`` is (sec, nanosec) with
    0 <= nanosec < :data:`NANOSECONDS`.
"""

from __future__ import annotations

import re
from typing import Final

__all__ = [
    "IMU_DATA",
    "IMU_DATA_RAW",
    "INSTANCE_PREFIX",
    "NANOSECONDS",
    "RATE_INPUT",
    "TEMPERATURE_INPUT",
    "TRUE_PARAMETERS",
    "TRUTH_RATE",
    "instance_index",
    "instance_name",
    "instance_namespaces",
    "join_topic",
    "ns_from_stamp",
    "relative_topic",
    "stamp_from_ns",
]

NANOSECONDS: Final = 1_000_000_000
"""Nanoseconds per second."""

IMU_DATA: Final = "imu/data"
"""sensor_msgs/Imu: the demodulated, low-passed, calibrated rate."""
IMU_DATA_RAW: Final = "imu/data_raw"
"""sensor_msgs/Imu: the raw rate (pick-off amplitude over the nominal scale factor)."""
TRUTH_RATE: Final = "truth/angular_velocity"
"""geometry_msgs/Vector3Stamped: the true input rate Ω [rad/s]."""
TRUE_PARAMETERS: Final = "true_parameters"
"""diagnostic_msgs/DiagnosticStatus: an instance's drawn parameters (transient local)."""
RATE_INPUT: Final = "angular_velocity_in"
TEMPERATURE_INPUT: Final = "temperature_in"  # sensor_msgs/Temperature, degrees Celsius (temperature_source topic)
"""geometry_msgs/Vector3Stamped: the emulator's external rate input."""

INSTANCE_PREFIX: Final = "gyro_"
_MIN_DIGITS: Final = 3


def instance_name(index: int, digits: int = _MIN_DIGITS) -> str:
    """Namespace of the instance with global index ``index``: ``gyro_007`` (at least three digits)."""
    if index < 0:
        raise ValueError(f"instance index {index} is not allowed; it must be >= 0")
    return f"{INSTANCE_PREFIX}{index:0{max(digits, _MIN_DIGITS)}d}"


def instance_namespaces(first_instance: int, count: int) -> list[str]:
    """Topic prefixes of the instances: ``""`` for a single instance, else ``gyro_000``, ``gyro_001``, …

    All are padded to the width of the last index (at least three digits), so they sort in index order.
    """
    if count == 1:
        return [""]
    last = first_instance + count - 1
    width = len(str(last))
    return [instance_name(index, width) for index in range(first_instance, first_instance + count)]


def instance_index(namespace: str, position: int, first_instance: int = 0) -> int:
    """Instance index of a namespace: its trailing number, else ``first_instance + position``."""
    match = re.search(r"([0-9]+)$", namespace)
    return int(match.group(1)) if match else first_instance + position


def relative_topic(*parts: str) -> str:
    """``/``-joined topic name from possibly empty parts, relative (resolved in the node's namespace)."""
    return "/".join(p.strip("/") for p in parts if p.strip("/"))


def join_topic(*parts: str) -> str:
    """``/``-joined, fully qualified topic name from possibly empty parts."""
    return "/" + relative_topic(*parts)


def stamp_from_ns(stamp_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a stamp [ns], with 0 <= nanosec < 10⁹ (floor division, also before the epoch)."""
    seconds, nanoseconds = divmod(int(stamp_ns), NANOSECONDS)
    return seconds, nanoseconds


def ns_from_stamp(sec: int, nanosec: int) -> int:
    """Integer nanoseconds of a (sec, nanosec) stamp."""
    return int(sec) * NANOSECONDS + int(nanosec)
