"""Acceleration sensitivity (static ±1 g per axis, a tumble test): bias change per m/s² along x, y and z.

Procedure: at rest, the devices see +1 g and then −1 g (g₀ = 9.80665 m/s²) along each sensor axis in turn
(the error model's linear-acceleration input, REP-103 sensor frame), ``dwell`` seconds each after the
settling time; G_axis = (b₊ − b₋)/(2g₀). The 95 % half-width is 1.96·σ_b·√2/(2g₀), σ_b the standard
error of a dwell mean from its one-second block means.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gyro_sim.core.rate_profiles import ConstantRate
from gyro_sim.device.units import G0
from gyro_uq.characterize._plotting import pyplot
from gyro_uq.characterize.bench_device import BenchDevice

__all__ = ["AccelerationResult", "plot_acceleration", "run_acceleration"]

_Z95 = 1.959963984540054
AXES = ("x", "y", "z")


@dataclasses.dataclass(frozen=True)
class AccelerationResult:
    """g-sensitivity of D devices: ``sensitivity`` and ``half_width`` of shape (D, 3) [rad/s per m/s²]."""

    sensitivity: NDArray[np.float64]
    half_width: NDArray[np.float64]


def run_acceleration(
    dut: BenchDevice, dwell: float = 10.0, *, progress: Callable[[int], None] | None = None
) -> AccelerationResult:
    """The ±1 g tumble along x, y, z (see the module docstring)."""
    block = max(1, round(dut.output_rate))
    sensitivity, half = [], []
    for axis in range(3):
        means, errors = [], []
        for sign in (1.0, -1.0):
            accel = np.zeros(3)
            accel[axis] = sign * G0
            record = dut.run(ConstantRate(0.0), dwell, block=block, acceleration=accel, progress=progress)
            means.append(record.rate.mean(axis=1))
            errors.append(record.rate.std(axis=1, ddof=1) / np.sqrt(record.rate.shape[1]))
        sensitivity.append((means[0] - means[1]) / (2.0 * G0))
        half.append(_Z95 * np.hypot(errors[0], errors[1]) / (2.0 * G0))
    return AccelerationResult(np.stack(sensitivity, axis=1), np.stack(half, axis=1))


def plot_acceleration(result: AccelerationResult, name: str, path: Path) -> Path:
    """Measured g-sensitivity per axis with 95 % intervals [PNG]."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    scale = np.rad2deg(1.0) * G0  # rad/s per m/s² → °/s per g
    for device, (value, half) in enumerate(zip(result.sensitivity[:50], result.half_width[:50], strict=True)):
        ax.errorbar(np.arange(3) + 0.05 * device, value * scale, yerr=half * scale, fmt="o", ms=3)
    ax.set_xticks(range(3), AXES)
    ax.set_ylabel("g-sensitivity [°/s/g]")
    ax.set_title(f"{name}: static ±1 g tumble")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
