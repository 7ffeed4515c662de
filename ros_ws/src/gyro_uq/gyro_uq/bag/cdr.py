"""Fast extraction of the stamp and the rate vector (any of x, y, z) from serialized Imu and Vector3Stamped messages.

A UQ node with 100 instances at 200 Hz receives tens of thousands of messages a second. Deserializing each
into an rclpy message object costs more than the statistics; the two fields the statistics need sit at
fixed positions of the CDR bytes, so they are read straight from raw subscriptions, vectorised over a
batch of messages with numpy.

Layout (XCDR1 little endian, what rclpy writes on x86/ARM): a 4-byte encapsulation header
``00 01 00 00``, then the message with each field aligned to its size relative to the end of that header.
``std_msgs/Header`` is ``stamp.sec`` (int32) at 4, ``stamp.nanosec`` (uint32) at 8, the ``frame_id``
length L (uint32, including the terminating NUL) at 12 and its characters from 16. Everything after the
header is float64, aligned to 8, and of fixed size, so each vector component is at a fixed distance from
the end of the message whatever the frame id (x, y, z are consecutive doubles):

* ``sensor_msgs/msg/Imu``: 296 bytes follow the header (orientation 4, its covariance 9,
  angular_velocity 3, covariance 9, linear_acceleration 3, covariance 9 doubles); angular_velocity.x, .y,
  .z start 192, 184 and 176 bytes before the end.
* ``geometry_msgs/msg/Vector3Stamped``: 24 bytes follow; vector.x, .y, .z are the last 24, 16 and 8.

A single-axis gyro (the emulator's ``axes:=z``) needs only z (:func:`extract_stamped_z`); a triad
(``axes:=xyz``) all three (:func:`extract_stamped_vector`), read in the same vectorised pass;
:func:`extract_imu_rates` also reads ``angular_velocity_covariance[0]``, REP-145's mark of a sample without
an estimate.

Each message's length is checked against the header's L; a message that does not fit the layout (big
endian, or a different type) is decoded with ``rclpy.serialization`` instead, so the fast path is never
silently wrong.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Final, Literal

import numpy as np
from numpy.typing import NDArray

from gyro_sim.naming import NANOSECONDS, ns_from_stamp

__all__ = [
    "AXES",
    "LAYOUTS",
    "NO_ESTIMATE",
    "Kind",
    "StampedLayout",
    "extract_imu_rates",
    "extract_stamped_vector",
    "extract_stamped_z",
    "stamp_ns_of",
]

AXES: Final = "xyz"
"""The vector components, in message order (REP-103 sensor frame)."""


class StampedLayout:
    """Where stamp and z sit in one message type with a leading Header and a fixed-size float64 tail.

    Parameters
    ----------
    type_name : str
        ROS type, e.g. ``"sensor_msgs/msg/Imu"``.
    tail_size : int
        Bytes after the header (aligned to 8) [bytes].
    z_from_end : int
        Distance of the z component's first byte from the end of the message [bytes].
    """

    def __init__(self, type_name: str, tail_size: int, z_from_end: int) -> None:
        self.type_name = type_name
        self.tail_size = tail_size
        self.z_from_end = z_from_end

    def component_from_end(self, axis: str) -> int:
        """Distance of one component's first byte from the end of the message [bytes].

        Raises
        ------
        ValueError
            If ``axis`` is not one of x, y, z.
        """
        if len(axis) != 1 or axis not in AXES:
            raise ValueError(f"axis={axis!r} is not a vector component; use one of {tuple(AXES)}")
        return self.z_from_end + 8 * (AXES.index("z") - AXES.index(axis))

    def expected_length(self, frame_id_length: NDArray[np.int64]) -> NDArray[np.int64]:
        """Total message length for a frame id of L bytes (NUL included) [bytes]."""
        header = 12 + frame_id_length
        return 4 + ((header + 7) // 8) * 8 + self.tail_size


LAYOUTS: Final[dict[str, StampedLayout]] = {
    "imu": StampedLayout("sensor_msgs/msg/Imu", 296, 176),
    "vector3_stamped": StampedLayout("geometry_msgs/msg/Vector3Stamped", 24, 8),
}

Kind = Literal["imu", "vector3_stamped"]


def stamp_ns_of(sec: NDArray[np.int64], nanosec: NDArray[np.int64]) -> NDArray[np.int64]:
    """``sec·10⁹ + nanosec`` in int64 [ns]."""
    return sec.astype(np.int64) * NANOSECONDS + nanosec.astype(np.int64)


def _check_components(components: str) -> str:
    if not components or any(c not in AXES for c in components) or len(set(components)) != len(components):
        raise ValueError(
            f"components={components!r} must name distinct vector components among {AXES!r}, e.g. 'z' or 'xyz'"
        )
    return components


_IMU_RATE_COVARIANCE_FROM_END: Final = 168  # angular_velocity_covariance[0]: 24 bytes before angular_velocity.x
NO_ESTIMATE: Final = -1.0
"""REP-145: element 0 of a covariance set to this means the message carries no estimate of that quantity."""


def _decode_slow(
    messages: Sequence[bytes], kind: Kind, components: str
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    # Only for messages outside the fast layout; imported lazily so that the module needs no ROS otherwise.
    from rclpy.serialization import deserialize_message

    if kind == "imu":
        from sensor_msgs.msg import Imu as cls
    else:
        from geometry_msgs.msg import Vector3Stamped as cls
    stamps = np.empty(len(messages), np.int64)
    values = np.empty((len(messages), len(components)), np.float64)
    covariance = np.zeros(len(messages), np.float64)
    for i, data in enumerate(messages):
        msg = deserialize_message(bytes(data), cls)
        stamps[i] = ns_from_stamp(msg.header.stamp.sec, msg.header.stamp.nanosec)
        vector = msg.angular_velocity if kind == "imu" else msg.vector
        values[i] = [getattr(vector, c) for c in components]
        if kind == "imu":
            covariance[i] = msg.angular_velocity_covariance[0]
    return stamps, values, covariance


def _extract(
    messages: Sequence[bytes], kind: Kind, components: str, rate_covariance: bool
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Stamps, the components, and (Imu, if asked) ``angular_velocity_covariance[0]`` of each message."""
    columns = _check_components(components)
    layout = LAYOUTS[kind]
    count = len(messages)
    stamps = np.empty(count, np.int64)
    values = np.empty((count, len(columns)), np.float64)
    covariance = np.zeros(count, np.float64)
    if count == 0:
        return stamps, values, covariance
    offsets = [layout.component_from_end(c) for c in columns]
    lengths = np.fromiter((len(m) for m in messages), np.int64, count)
    slow: list[int] = []
    # Messages of one length share one layout (only the frame id varies, and the length fixes its padded
    # size), so each length is one vectorised read. A stream has one frame id: usually one group.
    for length in np.unique(lengths).tolist():
        rows = np.flatnonzero(lengths == length)
        if length < 4 + 16 + layout.tail_size:
            slow.extend(rows.tolist())
            continue
        block = np.frombuffer(b"".join(messages[i] for i in rows.tolist()), np.uint8).reshape(rows.size, length)
        frame_len = block[:, 12:16].view("<u4")[:, 0].astype(np.int64)
        fits = (block[:, 0] == 0) & (block[:, 1] == 1) & (layout.expected_length(frame_len) == length)
        good = rows[fits]
        stamps[good] = stamp_ns_of(block[fits, 4:8].view("<i4")[:, 0], block[fits, 8:12].view("<u4")[:, 0])
        for column, from_end in enumerate(offsets):
            start = length - from_end
            values[good, column] = block[fits, start : start + 8].view("<f8")[:, 0]
        if rate_covariance:
            start = length - _IMU_RATE_COVARIANCE_FROM_END
            covariance[good] = block[fits, start : start + 8].view("<f8")[:, 0]
        slow.extend(rows[~fits].tolist())
    if slow:
        slow_stamps, slow_values, slow_covariance = _decode_slow([messages[i] for i in slow], kind, columns)
        stamps[slow] = slow_stamps
        values[slow] = slow_values
        covariance[slow] = slow_covariance
    return stamps, values, covariance


def extract_stamped_vector(
    messages: Sequence[bytes], kind: Kind = "imu", components: str = AXES
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Header stamps and the chosen vector components of a batch of serialized messages, in the order given.

    Parameters
    ----------
    messages : sequence of bytes
        CDR bytes from ``raw=True`` subscriptions or a bag, all of the type ``kind``.
    kind : {"imu", "vector3_stamped"}
        ``sensor_msgs/msg/Imu`` (angular_velocity) or ``geometry_msgs/msg/Vector3Stamped`` (vector).
    components : str
        Which components, in the order wanted: ``"xyz"`` (default), ``"z"``, ``"x"``, ``"zx"``, ...

    Returns
    -------
    stamps : ndarray of int64, shape (M,)
        header.stamp [ns].
    values : ndarray of float64, shape (M, len(components))
        The components [rad/s for gyro rates], one column each in the order of ``components``.

    Raises
    ------
    ValueError
        If ``components`` names anything but distinct x, y, z.
    """
    stamps, values, _ = _extract(messages, kind, components, rate_covariance=False)
    return stamps, values


def extract_stamped_z(messages: Sequence[bytes], kind: Kind = "imu") -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Header stamps and z components of a batch of serialized messages, in the order given.

    The single-axis case of :func:`extract_stamped_vector`.

    Parameters
    ----------
    messages : sequence of bytes
        CDR bytes from ``raw=True`` subscriptions or a bag, all of the type ``kind``.
    kind : {"imu", "vector3_stamped"}
        ``sensor_msgs/msg/Imu`` (angular_velocity.z) or ``geometry_msgs/msg/Vector3Stamped`` (vector.z).

    Returns
    -------
    stamps : ndarray of int64, shape (M,)
        header.stamp [ns].
    values : ndarray of float64, shape (M,)
        The z component [rad/s for gyro rates].
    """
    stamps, values = extract_stamped_vector(messages, kind, "z")
    return stamps, values[:, 0]


def extract_imu_rates(
    messages: Sequence[bytes], components: str = AXES
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.bool_]]:
    """Stamps, rate components and REP-145 validity of a batch of serialized Imu messages, in one pass.

    A sample is valid unless ``angular_velocity_covariance[0]`` is :data:`NO_ESTIMATE` (−1): REP-145's "no
    estimate of this quantity", which the emulator sets on the samples of an instance settling after a
    reset (its rate is then a placeholder, 0.0 where the state was not finite).

    Parameters
    ----------
    messages : sequence of bytes
        CDR bytes of ``sensor_msgs/msg/Imu`` messages.
    components : str
        As in :func:`extract_stamped_vector`.

    Returns
    -------
    stamps : ndarray of int64, shape (M,)
        header.stamp [ns].
    values : ndarray of float64, shape (M, len(components))
        angular_velocity components [rad/s].
    valid : ndarray of bool, shape (M,)
        False for the samples marked "no estimate".
    """
    stamps, values, covariance = _extract(messages, "imu", components, rate_covariance=True)
    return stamps, values, covariance != NO_ESTIMATE
