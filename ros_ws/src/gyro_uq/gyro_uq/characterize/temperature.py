"""Temperature coefficients of bias and scale factor from temperature steps.

Procedure: at each temperature T₀ + ΔT (ΔT in ``steps``, K), after the settling time, the devices are
held at rest for ``dwell`` seconds (bias) and at ±``rate_fraction``·full scale for ``dwell`` each (scale
factor S(T) = (y₊ − y₋)/(2Ω)). The coefficients are the least-squares slopes over T: bias
coefficient dB/dT [rad/s/K] and scale-factor coefficient (dS/dT)/S(T₀) [1/K], each with 1.96 standard
errors of the slope as 95 % half-width. The measured slopes are the part's: the datasheet's linear
coefficients plus, for a device file with a ``resonator_thermal`` section, what the resonator's thermal
physics does to bias and scale factor (the datasheet row compares with the file's linear coefficients).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gyro_sim.core.rate_profiles import ConstantRate
from gyro_uq.characterize._plotting import pyplot
from gyro_uq.characterize.bench_device import BenchDevice
from gyro_uq.characterize.errors import CharacterizationError
from gyro_uq.characterize.row_fits import least_squares_rows

__all__ = ["TemperatureResult", "plot_temperature", "run_temperature"]

_Z95 = 1.959963984540054


@dataclasses.dataclass(frozen=True)
class TemperatureResult:
    """Temperature steps of D devices.

    Attributes
    ----------
    temperature : ndarray, shape (L,)   [K]
    bias, scale_factor : ndarray, shape (D, L)   [rad/s], [(rad/s)/(rad/s)]
    bias_coefficient, bias_coefficient_half_width : ndarray, shape (D,)   [rad/s/K]
    scale_factor_coefficient, scale_factor_coefficient_half_width : ndarray, shape (D,)   [1/K]
    """

    temperature: NDArray[np.float64]
    bias: NDArray[np.float64]
    scale_factor: NDArray[np.float64]
    bias_coefficient: NDArray[np.float64]
    bias_coefficient_half_width: NDArray[np.float64]
    scale_factor_coefficient: NDArray[np.float64]
    scale_factor_coefficient_half_width: NDArray[np.float64]


def _slope(x: NDArray[np.float64], y: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    design = np.column_stack([x - x.mean(), np.ones_like(x)])
    slope, intercept = least_squares_rows(design, y).T  # per device: independent of the devices beside it
    residual = y - (slope[:, None] * (x - x.mean()) + intercept[:, None])
    sigma2 = np.sum(residual**2, axis=1) / max(x.size - 2, 1)
    return slope, _Z95 * np.sqrt(sigma2 / np.sum((x - x.mean()) ** 2))


def run_temperature(
    dut: BenchDevice,
    steps: Sequence[float] = (-20.0, 0.0, 20.0),
    dwell: float = 5.0,
    rate_fraction: float = 0.5,
    *,
    progress: Callable[[int], None] | None = None,
) -> TemperatureResult:
    """Temperature steps (see the module docstring)."""
    if len(steps) < 3:
        raise CharacterizationError(f"temperature steps={list(steps)!r}; allowed: at least 3 temperatures")
    t0 = dut.reference_temperature
    temperatures = t0 + np.asarray(steps, dtype=np.float64)
    if np.any(temperatures <= 0.0):
        raise CharacterizationError(f"temperature steps {list(steps)!r} K reach <= 0 K from T₀ = {t0} K")
    rate = rate_fraction * dut.device.rate_range
    skip = round(dut.settling_time * dut.output_rate)
    bias, scale = [], []
    for temperature in temperatures:
        outputs = [
            dut.run(ConstantRate(r), dut.settling_time + dwell, temperature=float(temperature), progress=progress)
            .rate[:, skip:]
            .mean(axis=1)
            for r in (0.0, rate, -rate)
        ]
        bias.append(outputs[0])
        scale.append((outputs[1] - outputs[2]) / (2.0 * rate))
    bias_array, scale_array = np.stack(bias, axis=1), np.stack(scale, axis=1)
    b, b_half = _slope(temperatures, bias_array)
    s, s_half = _slope(temperatures, scale_array)
    reference = scale_array[:, int(np.argmin(np.abs(temperatures - t0)))]
    return TemperatureResult(temperatures, bias_array, scale_array, b, b_half, s / reference, s_half / reference)


def plot_temperature(result: TemperatureResult, name: str, path: Path) -> Path:
    """Bias and scale factor against temperature [PNG]."""
    plt = pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    celsius = result.temperature - 273.15
    for row in result.bias[:50]:
        left.plot(celsius, np.rad2deg(row), "o-", ms=3)
    for row in result.scale_factor[:50]:
        right.plot(celsius, (row - 1.0) * 1e6, "o-", ms=3)
    left.set_ylabel("bias [°/s]")
    right.set_ylabel("scale-factor error [ppm]")
    for ax in (left, right):
        ax.set_xlabel("temperature [°C]")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{name}: temperature steps")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
