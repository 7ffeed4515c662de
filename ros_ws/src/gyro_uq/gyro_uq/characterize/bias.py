"""Bias tests: in-run bias of a static record, and turn-on to turn-on repeatability over K starts.

- In-run bias: the mean output at rest over ``duration``; its 95 % half-width is 1.96 times the standard
  error of the mean of ten-second block means (the blocks are nearly independent for the white and flicker
  terms at these lengths).
- Turn-on repeatability: the same devices powered on ``starts`` times (``turn_on_seed`` = 0 … K−1 of the
  error model: a new turn-on bias and new error processes each time), a static record of
  ``duration_per_start`` each; the repeatability is the sample standard deviation (K − 1 degrees of
  freedom) of the K start means, with its chi-square 95 % interval. ``starts`` = 0 runs the in-run test
  alone (a device that cannot be powered on anew, :attr:`BenchDevice.unavailable`): no power-on at all,
  the repeatability NaN and no start means.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy.stats
from numpy.typing import NDArray

from gyro_sim.core.rate_profiles import ConstantRate
from gyro_uq.characterize._plotting import pyplot
from gyro_uq.characterize.bench_device import BenchDevice
from gyro_uq.characterize.errors import CharacterizationError

__all__ = ["BiasResult", "plot_bias", "run_bias"]

_Z95 = 1.959963984540054
_BLOCK = 10.0  # s


@dataclasses.dataclass(frozen=True)
class BiasResult:
    """Bias tests of D devices.

    Attributes
    ----------
    in_run_bias, in_run_half_width : ndarray, shape (D,)
        Mean at rest and its 95 % half-width [rad/s].
    start_means : ndarray, shape (D, K)
        Mean at rest of each start [rad/s].
    repeatability, repeatability_low, repeatability_high : ndarray, shape (D,)
        Standard deviation over the starts and its 95 % interval [rad/s].
    """

    in_run_bias: NDArray[np.float64]
    in_run_half_width: NDArray[np.float64]
    start_means: NDArray[np.float64]
    repeatability: NDArray[np.float64]
    repeatability_low: NDArray[np.float64]
    repeatability_high: NDArray[np.float64]


def run_bias(
    dut: BenchDevice,
    duration: float = 600.0,
    starts: int = 10,
    duration_per_start: float = 30.0,
    *,
    progress: Callable[[int], None] | None = None,
) -> BiasResult:
    """Run both bias tests (see the module docstring); the devices end powered on with seed 0.

    ``starts`` = 0: the in-run test only, without any power-on.
    """
    if starts < 3 and starts != 0:
        raise CharacterizationError(
            f"turn-on starts={starts!r}; allowed: >= 3 (a spread needs several starts), or 0 (in-run bias only)"
        )
    if duration < 2 * _BLOCK:
        raise CharacterizationError(f"in-run bias duration={duration!r} s; allowed: >= {2 * _BLOCK:g} s")
    if starts:
        dut.power_on(0)
    block = max(1, round(_BLOCK * dut.output_rate))
    record = dut.run(ConstantRate(0.0), duration, block=block, progress=progress)
    blocks = record.rate
    in_run = blocks.mean(axis=1)
    half = _Z95 * blocks.std(axis=1, ddof=1) / np.sqrt(blocks.shape[1])
    if not starts:
        nothing = np.full(in_run.shape, np.nan)
        return BiasResult(in_run, half, np.zeros((in_run.size, 0)), nothing, nothing, nothing)
    means = []
    for k in range(starts):
        dut.power_on(k)
        means.append(dut.run(ConstantRate(0.0), duration_per_start, progress=progress).rate.mean(axis=1))
    dut.power_on(0)
    start_means = np.stack(means, axis=1)
    spread = start_means.std(axis=1, ddof=1)
    dof = starts - 1
    low = spread * np.sqrt(dof / scipy.stats.chi2.ppf(0.975, dof))
    high = spread * np.sqrt(dof / scipy.stats.chi2.ppf(0.025, dof))
    return BiasResult(in_run, half, start_means, spread, low, high)


def plot_bias(result: BiasResult, name: str, path: Path) -> Path:
    """Start means of each device (turn-on repeatability) [PNG]."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    starts = np.arange(result.start_means.shape[1])
    for row in result.start_means[:50]:
        ax.plot(starts, np.rad2deg(row), "o-", ms=3, lw=0.8, alpha=0.7)
    ax.set_xlabel("turn-on seed (start)")
    ax.set_ylabel("bias at rest [°/s]")
    ax.set_title(f"{name}: turn-on repeatability {np.rad2deg(np.mean(result.repeatability)):.3g} °/s (1σ)")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
