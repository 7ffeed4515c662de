"""Exceptions raised by the bag library.

Every exception derives from :class:`BagError`, so a caller that only wants to report a bag problem
catches that one class. Messages name the file, topic or type concerned, because they end up in a
CLI's error line where there is no traceback to give context.
"""

from __future__ import annotations

__all__ = ["BagError", "BagFormatError", "SchemaError", "UnknownTopicError"]


class BagError(Exception):
    """Base class of every error raised by :mod:`gyro_uq.bag`."""


class BagFormatError(BagError):
    """A file or folder is not a readable rosbag2/MCAP bag (bad magic, corrupt record, ...)."""


class SchemaError(BagError):
    """A message definition or type hash could not be found for a ROS type name."""


class UnknownTopicError(BagError):
    """A message was written to a topic that was never added with ``add_topic``."""

    def __init__(self, topic: str) -> None:
        super().__init__(f"topic {topic!r} was not added to the bag: call add_topic({topic!r}, ...) first")
        self.topic = topic
