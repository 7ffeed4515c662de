"""Which axes a device senses, and the statistics channels that follow from it.

A single-axis gyro (``axes`` ``"z"``, the emulator's default) reports the rate about the z axis of its sensor
frame (REP-103); a triad (``"xyz"``) one rate vector per sample, all three components in one
``sensor_msgs/Imu``, with the true input rate as a 3-vector. The statistics are per axis: each rate stream
(``data``, ``raw``) is joined with the truth component of the same axis, so a triad has one channel per
stream and axis, named ``<stream>/<axis>`` (``data/x``, ``data/y``, …; the UQ node publishes them under
``~/<stream>/<axis>/…``). A single-axis run keeps the plain channel names ``data`` and ``raw``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Final

__all__ = ["AXES_CHOICES", "channel_axis", "channel_names", "channel_stream", "check_axes"]

AXES_CHOICES: Final = ("z", "xyz")
"""Allowed values of ``axes``: single-axis gyros (rate about z) or triads (x, y, z)."""

_SEPARATOR: Final = "/"


def check_axes(axes: str) -> str:
    """``axes`` if allowed.

    Raises
    ------
    ValueError
        Naming the value and the allowed ones.
    """
    if axes not in AXES_CHOICES:
        raise ValueError(f"axes={axes!r} is not allowed; use one of {AXES_CHOICES}")
    return axes


def channel_names(axes: str, streams: Sequence[str]) -> tuple[str, ...]:
    """The statistics channels of the given rate streams: the stream names for ``"z"``, else
    ``<stream>/<axis>`` for every stream and axis, stream by stream."""
    if check_axes(axes) == "z":
        return tuple(streams)
    return tuple(f"{stream}{_SEPARATOR}{axis}" for stream in streams for axis in axes)


def channel_stream(channel: str) -> str:
    """The rate stream a channel belongs to (``data/x`` → ``data``; ``data`` → ``data``)."""
    return channel.split(_SEPARATOR, 1)[0]


def channel_axis(channel: str) -> str:
    """The axis of a channel (``data/x`` → ``x``); a plain stream name is the single-axis z."""
    _, separator, axis = channel.partition(_SEPARATOR)
    return axis if separator else "z"
