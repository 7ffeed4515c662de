"""The bench's two error types: bad input (to a procedure or ``gyro_characterize``), and a live run that failed."""

from __future__ import annotations

__all__ = ["CharacterizationError", "LiveRunError"]


class CharacterizationError(ValueError):
    """A device, setting or record the bench cannot characterise; the message names what is wrong and what works.

    A subclass of ``ValueError`` so that callers catching the core's validation errors also catch it;
    ``gyro_characterize`` turns it into exit code 2.
    """


class LiveRunError(RuntimeError):
    """A live run that cannot go on: a sample missing or off the grid, an input that reached the node late.

    The message names the stamps; ``gyro_characterize`` turns it into exit code 1 (the input was good, the
    run was not).
    """
