"""Datasheet figures: a measured quantity of D devices beside its specified value, and the pass/fail rule.

Comparison (the conformance rule of a lab's test report, with the 95 % uncertainty U of the measured
value: for one device its procedure's interval, for a population the t-interval of the mean). A figure is
compared in one of two kinds (:attr:`Figure.comparison`):

``"within"`` (a nominal value with a tolerance):

- **pass**: |measured − specified| <= tolerance and U <= tolerance;
- **fail**: |measured − specified| > tolerance + U (the difference is beyond doubt);
- **inconclusive**: otherwise (the record cannot test the figure to its tolerance);
- **report**: nothing specified (or a zero specification with only a relative tolerance).

``"at_most"`` (a limit: the specified value is an upper bound, no tolerance):

- **pass**: measured + U <= bound (below the limit beyond doubt);
- **fail**: measured − U > bound (above it beyond doubt);
- **inconclusive**: otherwise;
- **report**: no bound, or a bound of 0: a limit of nothing cannot be passed by a measurement with noise,
  and a measured magnitude (such as a largest |element|) is biased above 0 by the noise, so it cannot be
  failed honestly either.

For a population "measured" is the mean over the devices, as for every other row; the note of an
``"at_most"`` row counts the devices whose own value lies above the bound beyond their own U (the units a
lab's acceptance test of each unit would reject).

Either kind is **not measured** where the bench could not apply the procedure's stimulus to this device
(:func:`not_measured`; the note says why): no value is invented for it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.stats
from numpy.typing import NDArray

__all__ = ["COMPARISONS", "NOT_MEASURED", "Figure", "FigureSummary", "not_measured", "summarize"]

COMPARISONS = ("within", "at_most")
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
    comparison : {"within", "at_most"}
        ``"within"``: ``specified`` is a nominal value, compared within the tolerance; ``"at_most"``:
        ``specified`` is an upper bound, the tolerances must be left at None and 0 (module docstring).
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
    comparison: str = "within"

    def __post_init__(self) -> None:
        if self.comparison not in COMPARISONS:
            raise ValueError(f"figure {self.key!r}: comparison={self.comparison!r}; allowed: {list(COMPARISONS)}")
        if self.comparison == "at_most" and (self.relative_tolerance is not None or self.absolute_tolerance != 0.0):
            raise ValueError(
                f"figure {self.key!r}: an 'at_most' bound has no tolerance (relative_tolerance="
                f"{self.relative_tolerance!r}, absolute_tolerance={self.absolute_tolerance!r}); allowed: None and 0"
            )
        if self.comparison == "at_most" and not self.scale > 0.0:
            # A negative unit factor would turn the upper bound into a lower one.
            raise ValueError(f"figure {self.key!r}: an 'at_most' figure has scale={self.scale!r}; allowed: > 0")


@dataclasses.dataclass(frozen=True)
class FigureSummary:
    """A figure in its datasheet unit: mean, std and 95 % interval over the devices, and the status.

    ``specified`` is the nominal value (``comparison`` "within") or the upper bound ("at_most").
    """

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
    comparison: str = "within"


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
    note = figure.note
    tolerance = None
    if figure.comparison == "at_most":
        status = _at_most_status(mean, uncertainty, specified)
        if status != "report":
            assert specified is not None  # a bound was given
            above = f"{int(np.count_nonzero(values - halves > specified))} of {count} devices above the bound"
            note = f"{note}; {above}" if note else above
    else:
        if specified is not None:
            relative = 0.0 if figure.relative_tolerance is None else figure.relative_tolerance * abs(specified)
            tolerance = max(relative, figure.absolute_tolerance * abs(figure.scale))
        status = _within_status(mean, uncertainty, specified, tolerance)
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
        note,
        figure.comparison,
    )


def _within_status(mean: float, uncertainty: float, specified: float | None, tolerance: float | None) -> str:
    if specified is None or tolerance is None or tolerance == 0.0 or not math.isfinite(mean):
        return "report"
    difference = abs(mean - specified)
    if difference > tolerance + uncertainty:
        return "fail"
    if difference <= tolerance and uncertainty <= tolerance:
        return "pass"
    return "inconclusive"


def _at_most_status(mean: float, uncertainty: float, bound: float | None) -> str:
    if bound is None or bound == 0.0 or not math.isfinite(mean):
        return "report"
    if mean - uncertainty > bound:
        return "fail"
    if mean + uncertainty <= bound:
        return "pass"
    return "inconclusive"


def not_measured(figure: Figure, reason: str) -> FigureSummary:
    """The row of a figure the bench could not measure: its specification, no value, status "not measured".

    ``figure`` gives the key, label, unit, specification and comparison (its values are not read);
    ``reason`` goes into the note.
    """
    specified = None if figure.specified is None else figure.specified * figure.scale
    nan = float("nan")
    return FigureSummary(
        figure.key,
        figure.label,
        figure.unit,
        specified,
        nan,
        nan,
        nan,
        nan,
        nan,
        None,
        NOT_MEASURED,
        [],
        reason,
        figure.comparison,
    )
