"""Scale-factor test (IEEE Std 1431-2004 rate-table test): scale factor, nonlinearity and asymmetry of both channels.

Procedure: a stepped rate table over ±``fraction``·full scale (``points`` rates, 0 included, played in
the order 0, +r1, −r1, +r2, −r2, ... so that a slow bias drift does not alias into the slope); at each
rate the devices settle (:attr:`BenchDevice.settling_time`) and the output is averaged over
``dwell`` seconds. Per channel (calibrated ``rate``, uncalibrated ``raw_rate``):

- scale factor S and bias b: least-squares line output = S·Ω + b (S in (rad/s)/(rad/s); error in ppm);
- nonlinearity: the largest residual from that best-fit straight line, in ppm of the full-scale output
  S·Ω_max;
- asymmetry: (S₊ − S₋)/S in ppm, S₊ and S₋ the lines through the points Ω >= 0 and Ω <= 0.

The 95 % half-width of S is 1.96 standard errors of the least-squares slope. Every fit is per device
(:func:`~gyro_uq.characterize.row_fits.least_squares_rows`), so a device's figures do not depend on the
devices measured beside it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gyro_sim.core.rate_profiles import ConstantRate
from gyro_uq.characterize._plotting import pyplot
from gyro_uq.characterize.bench_device import BenchDevice
from gyro_uq.characterize.errors import CharacterizationError
from gyro_uq.characterize.row_fits import least_squares_rows

__all__ = [
    "ChannelLinearity",
    "ScaleFactorResult",
    "fit_linearity",
    "plot_scale_factor",
    "rate_table",
    "run_scale_factor",
]

_Z95 = 1.959963984540054


@dataclasses.dataclass(frozen=True)
class ChannelLinearity:
    """Linearity of one channel of D devices (arrays of shape (D,)).

    Attributes
    ----------
    scale_factor : S [(rad/s)/(rad/s)]
    scale_factor_half_width : 95 % half-width of S
    bias : b [rad/s]
    nonlinearity_ppm : largest best-fit-line residual [ppm of S·Ω_max]
    asymmetry_ppm : (S₊ − S₋)/S [ppm]
    """

    scale_factor: NDArray[np.float64]
    scale_factor_half_width: NDArray[np.float64]
    bias: NDArray[np.float64]
    nonlinearity_ppm: NDArray[np.float64]
    asymmetry_ppm: NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class ScaleFactorResult:
    """Rate-table test of D devices.

    Attributes
    ----------
    input_rate : ndarray, shape (M,)
        Table rates [rad/s], in play order.
    rate, raw_rate : ndarray, shape (D, M)
        Mean outputs [rad/s].
    full_scale : float
        Ω_max of the nonlinearity [rad/s] (the largest table rate).
    calibrated, raw : ChannelLinearity
    """

    input_rate: NDArray[np.float64]
    rate: NDArray[np.float64]
    raw_rate: NDArray[np.float64]
    full_scale: float
    calibrated: ChannelLinearity
    raw: ChannelLinearity


def rate_table(full_scale: float, points: int, fraction: float = 0.95) -> NDArray[np.float64]:
    """Table rates 0, +r1, −r1, ... up to ±fraction·full_scale [rad/s]; ``points`` odd, >= 5."""
    if points < 5 or points % 2 == 0:
        raise CharacterizationError(f"rate-table points={points!r}; allowed: an odd number >= 5 (0 and ± pairs)")
    levels = np.linspace(0.0, fraction * full_scale, points // 2 + 1)[1:]
    return np.concatenate([[0.0], np.ravel(np.column_stack([levels, -levels]))])


def fit_linearity(rates: NDArray[np.float64], outputs: NDArray[np.float64]) -> ChannelLinearity:
    """Best-fit straight line, nonlinearity and asymmetry of outputs (D, M) against rates (M,)."""
    design = np.column_stack([rates, np.ones_like(rates)])
    slope, bias = least_squares_rows(design, outputs).T
    residual = outputs - (slope[:, None] * rates[None, :] + bias[:, None])
    dof = max(rates.size - 2, 1)
    sigma2 = np.sum(residual**2, axis=1) / dof
    slope_se = np.sqrt(sigma2 / np.sum((rates - rates.mean()) ** 2))
    full_scale = float(np.max(np.abs(rates)))
    nonlinearity = np.max(np.abs(residual), axis=1) / (np.abs(slope) * full_scale) * 1e6

    def side_slope(mask: NDArray[np.bool_]) -> NDArray[np.float64]:
        d = np.column_stack([rates[mask], np.ones(np.count_nonzero(mask))])
        return least_squares_rows(d, outputs[:, mask])[:, 0]

    asymmetry = (side_slope(rates >= 0) - side_slope(rates <= 0)) / slope * 1e6
    return ChannelLinearity(slope, _Z95 * slope_se, bias, nonlinearity, asymmetry)


def run_scale_factor(
    dut: BenchDevice,
    points: int = 11,
    dwell: float = 5.0,
    fraction: float = 0.95,
    *,
    progress: Callable[[int], None] | None = None,
) -> ScaleFactorResult:
    """Play the rate table and fit both channels (see the module docstring)."""
    if not dwell > 0.0:
        raise CharacterizationError(f"rate-table dwell={dwell!r} s; allowed: > 0 s")
    rates = rate_table(dut.device.rate_range, points, fraction)
    settle = dut.settling_time
    skip = round(settle * dut.output_rate)
    cal, raw = [], []
    for r in rates:
        record = dut.run(ConstantRate(float(r)), settle + dwell, raw=True, progress=progress)
        cal.append(record.rate[:, skip:].mean(axis=1))
        assert record.raw_rate is not None
        raw.append(record.raw_rate[:, skip:].mean(axis=1))
    cal_means, raw_means = np.stack(cal, axis=1), np.stack(raw, axis=1)
    return ScaleFactorResult(
        rates,
        cal_means,
        raw_means,
        float(np.max(rates)),
        fit_linearity(rates, cal_means),
        fit_linearity(rates, raw_means),
    )


def plot_scale_factor(result: ScaleFactorResult, name: str, path: Path) -> Path:
    """Best-fit-line residuals of both channels against the table rate, in ppm of full scale [PNG]."""
    plt = pyplot()
    order = np.argsort(result.input_rate)
    x = np.rad2deg(result.input_rate[order])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, outputs, fit, title in (
        (axes[0], result.rate, result.calibrated, "calibrated rate"),
        (axes[1], result.raw_rate, result.raw, "raw channel"),
    ):
        line = fit.scale_factor[:, None] * result.input_rate[None, :] + fit.bias[:, None]
        residual = (outputs - line) / (np.abs(fit.scale_factor[:, None]) * result.full_scale) * 1e6
        for row in residual[:50]:
            ax.plot(x, row[order], "o-", ms=3, lw=0.8, alpha=0.7)
        ax.set_title(
            f"{title}: S − 1 = {np.mean(fit.scale_factor - 1) * 1e6:.3g} ppm, "
            f"NL {np.mean(fit.nonlinearity_ppm):.3g} ppm FS",
            fontsize=9,
        )
        ax.set_xlabel("table rate [°/s]")
        ax.set_ylabel("residual from best-fit line [ppm FS]")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{name}: rate-table test (IEEE 1431)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
