"""Messages the emulator publishes: Imu (REP-145), truth, true parameters, diagnostics.

Imu and Vector3Stamped samples are produced for all instances at once as serialized CDR bytes: a template
message is serialized once by rclpy, the byte offsets of the fields that change per sample (stamp, rate)
are located in it, and each sample only overwrites those bytes in a (N, L) array. ``Publisher.publish``
accepts such bytes directly (``publish_raw``), which avoids converting a Python message per instance
and sample; subscribers receive ordinary messages. :func:`imu_message` builds the same message as an
object, and the tests check that the bytes deserialize to it field by field.

Imu content (REP-145)
---------------------
- ``header.stamp``: the sample time (the end of the output period the sample covers).
- ``angular_velocity.z``: the rate about the sensing axis, the z axis of ``header.frame_id`` (REP-103,
  counter-clockwise positive). x and y are not sensed: 0, with variance Ω_max² (the full-scale range
  squared: nothing is known about them beyond the range), so a fusion filter gives them no weight.
- ``angular_velocity_covariance``: diag(Ω_max², Ω_max², var_z), var_z from the noise model.
- ``orientation_covariance[0] = −1`` and ``linear_acceleration_covariance[0] = −1``: not provided.
- Triads (``axes`` xyz): ``angular_velocity`` x, y, z are the device's three sensing axes and
  ``angular_velocity_covariance`` is diag(var_x, var_y, var_z): the three resonators' noises are
  independent, so the off-diagonal terms are 0.
- An invalid sample (an instance that was reset and has not settled yet, :mod:`gyro_sim.emulator`) has
  ``angular_velocity_covariance[0] = −1`` too: REP-145's "no estimate of this quantity", which a fusion
  filter ignores. Its rate is the (finite) output of the settling instance, or 0.0 if that was not
  finite: a NaN or infinity is never published.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from numpy.typing import ArrayLike, NDArray
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu

from gyro_sim.naming import ns_from_stamp
from gyro_sim.naming import stamp_from_ns as _sec_nanosec

__all__ = [
    "NOT_PROVIDED",
    "ImuBatchEncoder",
    "TruthEncoder",
    "header_padding",
    "imu_message",
    "key_values",
    "parameters_of",
    "stamp_from_ns",
    "triad_imu_message",
    "true_parameters_status",
]

# Sentinels that cannot occur by accident in a serialized template: their byte patterns are searched for.
_SECONDS_SENTINEL = 0x5A17C0DE
_NANOSECONDS_SENTINEL = 987_654_321
_RATE_SENTINEL = 1.234567890123e-300
_VARIANCE_SENTINEL = 9.876543210987e-299
# Triads: one sentinel per axis (x, y, z) for the rate and for its variance.
_AXIS_RATE_SENTINELS = (1.111111111111e-300, 2.222222222222e-300, _RATE_SENTINEL)
_AXIS_VARIANCE_SENTINELS = (7.777777777777e-299, 8.888888888888e-299, _VARIANCE_SENTINEL)
_UNSENSED_SENTINEL = 8.765432109876e-298
NOT_PROVIDED = -1.0  # REP-145: element 0 of a covariance set to -1 means "no estimate"


def stamp_from_ns(stamp_ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds."""
    seconds, nanoseconds = _sec_nanosec(stamp_ns)
    return Time(sec=seconds, nanosec=nanoseconds)


def imu_message(stamp_ns: int, frame_id: str, rate: float, rate_variance: float, unsensed_variance: float) -> Imu:
    """One REP-145 Imu sample of a single-axis (z) gyroscope, as a message object.

    Parameters
    ----------
    stamp_ns : int
        Sample time [ns].
    frame_id : str
        Sensor frame; the sensing axis is its z axis.
    rate : float
        Angular rate about z [rad/s].
    rate_variance : float
        Variance of ``rate`` [(rad/s)²].
    unsensed_variance : float
        Variance given to the unsensed x and y components [(rad/s)²].
    """
    msg = Imu()
    msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.orientation_covariance[0] = -1.0
    msg.linear_acceleration_covariance[0] = -1.0
    msg.angular_velocity.z = float(rate)
    msg.angular_velocity_covariance[0] = float(unsensed_variance)
    msg.angular_velocity_covariance[4] = float(unsensed_variance)
    msg.angular_velocity_covariance[8] = float(rate_variance)
    return msg


def triad_imu_message(stamp_ns: int, frame_id: str, rates: ArrayLike, rate_variances: ArrayLike) -> Imu:
    """One REP-145 Imu sample of a triad: rates (x, y, z) [rad/s] and their variances [(rad/s)²] (diagonal)."""
    rate = np.asarray(rates, dtype=np.float64).reshape(3)
    variance = np.asarray(rate_variances, dtype=np.float64).reshape(3)
    msg = Imu()
    msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.orientation_covariance[0] = -1.0
    msg.linear_acceleration_covariance[0] = -1.0
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = (float(v) for v in rate)
    for axis in range(3):
        msg.angular_velocity_covariance[4 * axis] = float(variance[axis])
    return msg


def _offset(data: bytes, pattern: bytes, what: str) -> int:
    first = data.find(pattern)
    if first < 0 or data.find(pattern, first + 1) >= 0:
        raise RuntimeError(f"cannot locate {what} in the serialized template")  # pragma: no cover
    return first


def header_padding(data: bytes) -> slice:
    """Where the alignment padding after ``header.frame_id`` lies in a serialized stamped message (CDR, little
    endian): from the frame id's terminating NUL to the next 8-byte boundary of the payload."""
    frame = int.from_bytes(data[12:16], "little")
    return slice(16 + frame, 4 + -(-(12 + frame) // 8) * 8)


def _zero_padding(data: bytes) -> bytes:
    # rclpy's serializer leaves the padding bytes as it finds them in memory (0x0b seen), so two emulators
    # of one configuration published different bytes for the same message.
    padding = header_padding(data)
    return data[: padding.start] + bytes(padding.stop - padding.start) + data[padding.stop :]


class _StampedBatch:
    """Rows of serialized messages with the stamp and one or three float64 fields rewritten per sample."""

    def __init__(self, template: bytes, rows: int, value_sentinels: tuple[float, ...] = (_RATE_SENTINEL,)) -> None:
        template = _zero_padding(template)
        self.length = len(template)
        self.rows = rows
        self._buffer = np.tile(np.frombuffer(template, dtype=np.uint8), (rows, 1))
        self._seconds = self._field(_offset(template, struct.pack("<i", _SECONDS_SENTINEL), "stamp.sec"), "<i4")
        self._nanoseconds = self._field(
            _offset(template, struct.pack("<I", _NANOSECONDS_SENTINEL), "stamp.nanosec"), "<u4"
        )
        self._values = [
            self._field(_offset(template, struct.pack("<d", sentinel), "the rate"), "<f8")
            for sentinel in value_sentinels
        ]

    def _field(self, offset: int, dtype: str) -> NDArray:
        size = np.dtype(dtype).itemsize
        return self._buffer[:, offset : offset + size].view(dtype)[:, 0]

    def _encode(self, stamp_ns: int, values: ArrayLike) -> list[bytes]:
        seconds, nanoseconds = _sec_nanosec(stamp_ns)
        self._seconds[:] = seconds
        self._nanoseconds[:] = nanoseconds
        columns = np.asarray(values, dtype=np.float64).reshape(self.rows, -1) if len(self._values) > 1 else None
        for axis, field in enumerate(self._values):
            field[:] = values if columns is None else columns[:, axis]
        data = self._buffer.tobytes()
        n = self.length
        return [data[i * n : (i + 1) * n] for i in range(self.rows)]


class ImuBatchEncoder(_StampedBatch):
    """Serialized Imu samples of N devices: one stamp, N rates (or N × 3 for triads), per-device variances.

    Parameters
    ----------
    frame_id : str
        header.frame_id of every device.
    rate_variance : array, shape (N,) or, for triads, (N, 3)
        Variance of each device's rate, per axis for triads [(rad/s)²].
    unsensed_variance : float
        Variance of the unsensed x and y components of a single-axis device [(rad/s)²].
    axes : {"z", "xyz"}
        Single-axis devices or triads.
    """

    def __init__(self, frame_id: str, rate_variance: ArrayLike, unsensed_variance: float, axes: str = "z") -> None:
        stamp = ns_from_stamp(_SECONDS_SENTINEL, _NANOSECONDS_SENTINEL)
        if axes == "xyz":
            variance = np.asarray(rate_variance, dtype=np.float64).reshape(-1, 3)
            template = triad_imu_message(stamp, frame_id, _AXIS_RATE_SENTINELS, _AXIS_VARIANCE_SENTINELS)
            data = serialize_message(template)
            super().__init__(data, variance.shape[0], _AXIS_RATE_SENTINELS)
            for axis, sentinel in enumerate(_AXIS_VARIANCE_SENTINELS):
                field = self._field(_offset(data, struct.pack("<d", sentinel), "a rate variance"), "<f8")
                field[:] = variance[:, axis]
            self._first_covariance = self._field(
                _offset(data, struct.pack("<d", _AXIS_VARIANCE_SENTINELS[0]), "angular_velocity_covariance[0]"), "<f8"
            )
            self._valid_first = variance[:, 0].copy()
        elif axes == "z":
            variance = np.atleast_1d(np.asarray(rate_variance, dtype=np.float64))
            template = imu_message(stamp, frame_id, _RATE_SENTINEL, _VARIANCE_SENTINEL, unsensed_variance)
            template.angular_velocity_covariance[0] = _UNSENSED_SENTINEL
            data = serialize_message(template)
            super().__init__(data, variance.size)
            self._variance = self._field(
                _offset(data, struct.pack("<d", _VARIANCE_SENTINEL), "the rate variance"), "<f8"
            )
            self._variance[:] = variance
            self._first_covariance = self._field(
                _offset(data, struct.pack("<d", _UNSENSED_SENTINEL), "angular_velocity_covariance[0]"), "<f8"
            )
            self._valid_first = np.full(variance.size, float(unsensed_variance))
        else:
            raise ValueError(f"axes={axes!r}; allowed: 'z', 'xyz'")
        self.axes = axes
        self._first_covariance[:] = self._valid_first

    def encode(self, stamp_ns: int, rates: ArrayLike, invalid: ArrayLike | None = None) -> list[bytes]:
        """The serialized sample of each device at ``stamp_ns`` [ns] with ``rates`` (N,) or (N, 3) [rad/s].

        Devices flagged in ``invalid`` (bool, shape (N,)) and devices with a non-finite rate are marked "no
        estimate" (``angular_velocity_covariance[0] = −1``); a non-finite rate is published as 0.0.
        """
        values = np.asarray(rates, dtype=np.float64)
        finite = np.isfinite(values)
        device_finite = finite if values.ndim == 1 else finite.all(axis=1)
        bad = ~device_finite if invalid is None else (~device_finite | np.asarray(invalid, dtype=bool))
        self._first_covariance[:] = np.where(bad, NOT_PROVIDED, self._valid_first)
        return self._encode(stamp_ns, np.where(finite, values, 0.0))


class TruthEncoder(_StampedBatch):
    """Serialized geometry_msgs/Vector3Stamped truth samples: the true input angular velocity."""

    def __init__(self, frame_id: str) -> None:
        template = Vector3Stamped()
        template.header.stamp = Time(sec=_SECONDS_SENTINEL, nanosec=_NANOSECONDS_SENTINEL)
        template.header.frame_id = frame_id
        template.vector.x, template.vector.y, template.vector.z = _AXIS_RATE_SENTINELS
        super().__init__(serialize_message(template), 1, _AXIS_RATE_SENTINELS)

    def encode(self, stamp_ns: int, rate: float | ArrayLike) -> bytes:
        """The serialized truth sample at ``stamp_ns`` [ns]: a rate about z (x = y = 0) or (x, y, z) [rad/s]."""
        vector = np.asarray(rate, dtype=np.float64)
        if vector.ndim == 0:
            vector = np.array([0.0, 0.0, float(vector)])
        return self._encode(stamp_ns, vector.reshape(1, 3))[0]


def key_values(values: Mapping[str, float | int | str]) -> list[KeyValue]:
    """diagnostic_msgs/KeyValue pairs; floats as ``repr`` (shortest text that round-trips exactly)."""
    return [KeyValue(key=str(k), value=repr(float(v)) if isinstance(v, float) else str(v)) for k, v in values.items()]


def true_parameters_status(
    name: str, model: str, seed: int, instance: int, parameters: Mapping[str, float | int | str]
) -> DiagnosticStatus:
    """The true parameters of one instance as a diagnostic_msgs/DiagnosticStatus.

    ``values`` holds one KeyValue per parameter (units as in the parameter tables), plus ``model``,
    ``seed`` and ``instance``; ``hardware_id`` names the device as ``gyro_sim/<model>/seed_<s>/instance_<i>``.
    """
    status = DiagnosticStatus()
    status.level = DiagnosticStatus.OK
    status.name = name
    status.message = f"true parameters of {model} instance {instance} (seed {seed})"
    status.hardware_id = f"gyro_sim/{model}/seed_{seed}/instance_{instance}"
    status.values = key_values({"model": model, "seed": seed, "instance": instance, **parameters})
    return status


def parameters_of(values: Sequence[KeyValue]) -> dict[str, str]:
    """KeyValue list back to a dict (for consumers and tests)."""
    return {kv.key: kv.value for kv in values}
