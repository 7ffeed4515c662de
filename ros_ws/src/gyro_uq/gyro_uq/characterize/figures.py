"""Datasheet figures: a measured quantity of D devices beside its specified value, and the pass/fail rule.

Comparison (the conformance rule of a lab's test report, with the 95 % uncertainty U of the measured
value: for one device its procedure's interval, for a population the t-interval of the mean):

- **pass**: |measured − specified| <= tolerance and U <= tolerance;
- **fail**: |measured − specified| > tolerance + U (the difference is beyond doubt);
- **inconclusive**: otherwise (the record cannot test the figure to its tolerance);
- **report**: nothing specified (or a zero specification with only a relative tolerance);
- **not measured**: the bench could not apply the procedure's stimulus to this device (:func:`not_measured`;
  the note says why). No value is invented for it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.stats
from numpy.typing import NDArray

__all__ = ["NOT_MEASURED", "Figure", "FigureSummary", "not_measured", "summarize"]

NOT_MEASURED = "not measured"


@dataclasses.dataclass(frozen=True)
class Figure:
    """One datasheet figure of D devices (values in SI, shown in ``unit`` after multiplying by ``scale``).

    Attributes
    ----------
    key, label, unit : str
    scale : float
        SI → ``unit`` factor.
    specified : float or None
        Specified value [SI].
    values, half_widths : ndarray, shape (D,)
        Measured value and its 95 % half-width per device [SI].
    relative_tolerance : float or None
        Allowed |measured − specified|/|specified|.
    absolute_tolerance : float
        Floor of the allowed difference [SI] (used when the specification is 0).
    note : str
    """

    key: str
    label: str
    unit: str
    scale: float
    specified: float | None
    values: NDArray[np.float64]
    half_widths: NDArray[np.float64]
    relative_tolerance: float | None = None
    absolute_tolerance: float = 0.0
    note: str = ""


@dataclasses.dataclass(frozen=True)
class FigureSummary:
    """A figure in its datasheet unit: mean, std and 95 % interval over the devices, and the status."""

    key: str
    label: str
    unit: str
    specified: float | None
    mean: float
    std: float
    uncertainty: float
    ci_low: float
    ci_high: float
    tolerance: float | None
    status: str
    devices: list[float]
    note: str


def summarize(figure: Figure) -> FigureSummary:
    """Mean, spread, 95 % uncertainty and status of a figure (see the module docstring)."""
    values = np.asarray(figure.values, dtype=np.float64) * figure.scale
    halves = np.asarray(figure.half_widths, dtype=np.float64) * abs(figure.scale)
    count = values.size
    mean = float(np.mean(values))
    std = float(np.std(values, ddof=1)) if count > 1 else 0.0
    if count > 1:
        uncertainty = float(scipy.stats.t.ppf(0.975, count - 1) * std / math.sqrt(count))
    else:
        uncertainty = float(halves[0])
    specified = None if figure.specified is None else figure.specified * figure.scale
    tolerance = None
    if specified is not None:
        relative = 0.0 if figure.relative_tolerance is None else figure.relative_tolerance * abs(specified)
        tolerance = max(relative, figure.absolute_tolerance * abs(figure.scale))
    if specified is None or tolerance is None or tolerance == 0.0 or not math.isfinite(mean):
        status = "report"
    else:
        difference = abs(mean - specified)
        if difference > tolerance + uncertainty:
            status = "fail"
        elif difference <= tolerance and uncertainty <= tolerance:
            status = "pass"
        else:
            status = "inconclusive"
    return FigureSummary(
        figure.key,
        figure.label,
        figure.unit,
        specified,
        mean,
        std,
        uncertainty,
        mean - uncertainty,
        mean + uncertainty,
        tolerance,
        status,
        [float(v) for v in values],
        figure.note,
    )


def not_measured(figure: Figure, reason: str) -> FigureSummary:
    """The row of a figure the bench could not measure: its specification, no value, status "not measured".

    ``figure`` gives the key, label, unit and specification (its values are not read); ``reason`` goes into
    the note.
    """
    specified = None if figure.specified is None else figure.specified * figure.scale
    nan = float("nan")
    return FigureSummary(
        figure.key, figure.label, figure.unit, specified, nan, nan, nan, nan, nan, None, NOT_MEASURED, [], reason
    )
