#!/usr/bin/env python3
"""Allan deviation of one preset through the whole part, with its datasheet's N, B and K: docs/part_allan.png.

Simulates D devices of a preset with :func:`gyro_sim.device.build.build_part` (resonator physics, I/Q
demodulator and the IEEE 952 error model input-referred in the stepping kernel, output stage last) at
rest, for a long static record at a low output rate, and plots

* the overlapping Allan deviation of the published calibrated rate (``imu/data``) from the project's
  estimator (:func:`gyro_uq.stats.allan.overlapping_allan_deviation`): the root of the mean Allan variance
  over the devices, with the band between the smallest and largest device;
* the closed form of the configured model (:mod:`gyro_sim.core.allan_model`): white N²/τ, the realised
  flicker pole sum (:meth:`~gyro_sim.core.errors.FlickerDesign.allan_variance`, flat at 0.664·B inside
  its band and falling beyond it), K²τ/3 and a Gauss–Markov bias if the preset has one;
* the datasheet lines: N (slope −1/2, read at τ = 1 s), the bias-instability floor 0.664·B, and K (slope
  +1/2, read at τ = 3 s).

As in tests/test_part_allan.py, the output rate is low (20 Hz) and the demodulator bandwidth lowered to
5 Hz, so that a record of days stays small; the thesis' exponential drift is off. The low-pass still
lowers the white noise's Allan deviation by about 2 % at τ = 1 s (less than 0.5 % from 5 s on): that is
the part's electronics, not a defect of the model. The constant biases (turn-on, the physics' own) have no
Allan variance.

Usage: ``.venv/bin/python scripts/plot_part_allan.py [--preset adis16495] [--devices 16] [--output PATH]``
(about a minute here for the defaults: 16 devices × 2.4 days at 20 Hz).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from gyro_sim.core.allan_model import FLICKER_FLOOR_FACTOR, gauss_markov_avar
from gyro_sim.core.errors import flicker_design
from gyro_sim.device import Device, load_device, preset_names
from gyro_sim.device.build import build_part
from gyro_uq.stats.allan import octave_taus, overlapping_allan_deviation

RAD_S_TO_DEG_H = 180.0 / math.pi * 3600.0
OUTPUT_RATE = 20.0  # Hz
BANDWIDTH = 5.0  # Hz: the 2nd-order low-pass settles in ~0.1 s, below the shortest τ plotted
SETTLE = 30.0  # s before the record: the resonator's envelope and the low-pass
CHUNK = 2**16  # samples per advance (bounds the working memory)


def model_avar(device: Device, tau: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
    """Allan variance of each configured term [(rad/s)²] at ``tau`` [s], from the closed forms."""
    p = device.error_parameters
    terms = {"white (N)": device.drift_noise["rate_noise_density"] ** 2 / tau}
    if p["bias_instability"] > 0.0:
        design = flicker_design(p["flicker_band_low"], p["flicker_band_high"])
        terms["flicker (B, realised pole sum)"] = design.allan_variance(tau, p["bias_instability"])
    if p["rate_random_walk"] > 0.0:
        terms["rate random walk (K)"] = p["rate_random_walk"] ** 2 * tau / 3.0
    if p["bias_stddev"] > 0.0:
        terms["Gauss–Markov"] = gauss_markov_avar(tau, p["bias_stddev"], p["bias_correlation_time"])
    return terms


def simulate(device: Device, devices: int, samples: int, seed: int) -> NDArray[np.float32]:
    """Published calibrated rate of ``devices`` devices at rest [rad/s], shape (D, samples), float32.

    float32 keeps the record small; its rounding (about 1e-7 of the turn-on bias) is far below the noise.
    """
    part = build_part(device, devices, seed=seed, output_rate=OUTPUT_RATE, exponential_drift=False)
    settle = round(SETTLE * OUTPUT_RATE)
    part.advance(settle, np.zeros(settle), outputs=("rate",))
    record = np.empty((devices, samples), dtype=np.float32)
    for start in range(0, samples, CHUNK):
        count = min(CHUNK, samples - start)
        out = part.advance(count, np.zeros(count), outputs=("rate",))
        assert out.rate is not None  # asked for
        record[:, start : start + count] = out.rate[:, 0, :]
    return record


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    root = Path(__file__).resolve().parents[1]
    parser.add_argument("--preset", default="adis16495", choices=preset_names())
    parser.add_argument("--devices", type=int, default=16)
    parser.add_argument("--samples", type=int, default=2**22, help="record length per device (default 2.4 days)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--output", type=Path, default=root / "docs" / "part_allan.png")
    options = parser.parse_args()
    if options.devices < 1 or options.samples < 64:
        print(f"--devices={options.devices}, --samples={options.samples}: need >= 1 and >= 64", file=sys.stderr)
        return 2

    loaded = load_device(options.preset)
    device = dataclasses.replace(loaded, demodulator_bandwidth=BANDWIDTH, output_rate=OUTPUT_RATE)
    start = time.perf_counter()
    record = simulate(device, options.devices, options.samples, options.seed)
    simulated = time.perf_counter() - start
    taus = octave_taus(options.samples, OUTPUT_RATE, points_per_octave=2)
    taus = taus[taus >= 1.0]
    allan = overlapping_allan_deviation(record.astype(np.float64), OUTPUT_RATE, taus)
    avar = allan.adev**2
    mean_adev = np.sqrt(avar.mean(axis=0))
    terms = model_avar(device, allan.taus)
    model = np.sqrt(sum(terms.values()))

    p = device.error_parameters
    n_density = device.drift_noise["rate_noise_density"]
    b, k = p["bias_instability"], p["rate_random_walk"]
    print(
        f"{options.preset}: {options.devices} devices x {options.samples / OUTPUT_RATE / 86400:.2f} days at "
        f"{OUTPUT_RATE:g} Hz simulated in {simulated:.1f} s"
    )
    print(f"{'tau [s]':>10} {'simulated [deg/h]':>18} {'model [deg/h]':>14} {'ratio':>7}")
    for t, s, m in zip(allan.taus, mean_adev, model, strict=True):
        print(f"{t:>10.1f} {s * RAD_S_TO_DEG_H:>18.4g} {m * RAD_S_TO_DEG_H:>14.4g} {s / m:>7.3f}")

    scale = RAD_S_TO_DEG_H
    fig, ax = plt.subplots(figsize=(7.5, 4.8), constrained_layout=True)
    ax.fill_between(
        allan.taus,
        allan.adev.min(axis=0) * scale,
        allan.adev.max(axis=0) * scale,
        color="tab:blue",
        alpha=0.18,
        lw=0,
        label=f"simulated, range over {options.devices} devices",
    )
    ax.loglog(
        allan.taus,
        mean_adev * scale,
        "o-",
        color="tab:blue",
        ms=3.5,
        lw=1.4,
        label="simulated (root of the mean Allan variance)",
    )
    ax.loglog(allan.taus, model * scale, color="black", lw=1.2, label="closed form of the configured model")
    line_tau = np.logspace(math.log10(allan.taus[0]) - 0.3, math.log10(allan.taus[-1]) + 0.3, 50)
    arw_deg = n_density * 180.0 / math.pi * 60.0
    ax.loglog(
        line_tau,
        n_density / np.sqrt(line_tau) * scale,
        "--",
        color="tab:green",
        lw=1.0,
        label=f"N = {arw_deg:.3g} °/√h: slope −1/2, read at τ = 1 s",
    )
    ax.plot([1.0], [n_density * scale], "s", color="tab:green", ms=6)
    if b > 0.0:
        floor = FLICKER_FLOOR_FACTOR * b * scale
        ax.axhline(
            floor,
            ls="--",
            color="tab:orange",
            lw=1.0,
            label=f"0.664·B, B = {b * scale:.3g} °/h (flat over {p['flicker_band_low']:g}–"
            f"{p['flicker_band_high']:g} s)",
        )
        ax.axvspan(p["flicker_band_low"], p["flicker_band_high"], color="tab:orange", alpha=0.06, lw=0)
    if k > 0.0:
        rrw_deg = k * 180.0 / math.pi * 3600.0 * 60.0
        ax.loglog(
            line_tau,
            k * np.sqrt(line_tau / 3.0) * scale,
            "--",
            color="tab:red",
            lw=1.0,
            label=f"K = {rrw_deg:.3g} °/h/√h: slope +1/2, read at τ = 3 s",
        )
        ax.plot([3.0], [k * scale], "s", color="tab:red", ms=6)
    ax.set_xlabel("averaging time τ [s]")
    ax.set_ylabel("Allan deviation [°/h]")
    ax.set_title(
        f"{device.name} ({options.preset} preset) through the whole part: physics, demodulator, error model",
        fontsize=9.5,
    )
    low = min(float(np.min(allan.adev)), k if k > 0.0 else math.inf)  # K's marker lies far below the curve
    ax.set_ylim(low * scale / 2.0, max(float(np.max(allan.adev)), n_density) * scale * 2.0)
    ax.set_xlim(line_tau[0], line_tau[-1])
    ax.grid(which="both", alpha=0.25)
    ax.legend(fontsize=7.5, loc="upper right")
    options.output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(options.output, dpi=100)
    print(f"wrote {options.output} ({options.output.stat().st_size / 1024:.0f} kB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
