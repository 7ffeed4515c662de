#!/usr/bin/env python3
"""Benchmark of the gyro_sim core: throughput, accuracy and memory, measured side by side in one run.

Prints simulated seconds per wall second (real-time factor, RTF) of the exact batched scheme at 1 kHz
output and at carrier resolution (16 and 32 steps per drive period) for growing instance counts, with
per-instance randomised parameters (frequency mismatch and sense Q drawn per instance, white rate
noise on), returning the calibrated rate only (the Monte Carlo case) and all eight outputs; the same
thesis case with solve_ivp RK45 at rtol 1e-6 (the thesis' ode45) and with the thesis' fixed-step RK4;
the error of each against a DOP853 reference (rtol 1e-10) computed in the same run; the speed and error
ratios; memory per instance; and whether each target of the core issue is met. Throughput is the
median over calls of 100 ms of output each (the machines are shared: the median ignores preempted calls).

"Every term on" (issue 11): a GyroPart (gyro_sim.device.build_part) of the ADIS16495 preset at 1 kHz whose
device has every IEEE 952 term on (bias instability B, rate random walk K, a Gauss–Markov bias, turn-on
bias, g-sensitivity under a constant 1 g, bias and scale-factor temperature coefficients under a constant
35 °C input, quantization), against the same part with white noise alone, their calls interleaved in one
loop so that both see the same machine, in calls of 1 s of output; the slowdown is the ratio of their
median call times (target: at most 1.2), with the quartiles of the per-pair ratios as its spread. A third
part, interleaved too, has every term on and a 10 % spread of the white noise density N over its
instances (each instance its own N: the innovations filter must not run a recursion per instance). One
retune of the resonator (what a moving temperature costs per RETUNE_STEP) is timed at the same count.

Usage: .venv/bin/python scripts/bench_core.py [--quick] [--error-model-only]
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import math
import resource
import time

import numpy as np
from scipy.integrate import solve_ivp

from gyro_sim.core.errors import ERROR_MODEL_SPECS, ResonatorThermalModel, resonator_parameters_at
from gyro_sim.core.parameters import DriftNoiseParameters
from gyro_sim.core.part import GyroPart
from gyro_sim.core.population import Population, Uncertainty
from gyro_sim.core.rate_profiles import ThesisRamp
from gyro_sim.core.reference import rk4_fixed_step, solve_reference
from gyro_sim.core.resonators import mass_spring_state_space
from gyro_sim.core.simulator import GyroSimulator
from gyro_sim.device import Device, load_device
from gyro_sim.device.build import build_part
from gyro_sim.device.units import G0

W = 164536.0
THESIS_END = 0.2
UNCERTAIN = [Uncertainty("frequency_mismatch", 1e-4, 1e-4), Uncertainty("sense_quality_factor", 1000.0, 50.0)]


def population(count: int, noise: bool = True) -> Population:
    fixed = {"drift_coefficient": 0.0, "rate_noise_density": 0.001 if noise else 0.0}
    return Population.draw("mass_spring", count, seed=1, uncertainties=UNCERTAIN, fixed=fixed)


def throughput(
    count: int, decimation: int, min_wall: float, max_sim: float, outputs: tuple[str, ...] | None
) -> tuple[float, float, float, str]:
    """(setup seconds, RTF, bytes of working memory per instance, kernel layout) for count instances.

    The RTF is the simulated time of one call over the median wall time of the calls: the machines are
    shared, and the median ignores the calls another job preempted.
    """
    start = time.perf_counter()
    sim = GyroSimulator(population(count), output_rate=1000.0, decimation=decimation)
    setup = time.perf_counter() - start
    # 100 ms of output per call at 1 kHz (fewer samples at carrier steps, to bound the call length).
    chunk = max(1, min(100, round(5e6 / (count * decimation))))
    profile = ThesisRamp()
    sim.advance(chunk, profile, outputs=outputs)  # JIT (or load the cached kernel)
    walls: list[float] = []
    start = time.perf_counter()
    while (time.perf_counter() - start < min_wall and len(walls) * chunk / 1000.0 < max_sim) or len(walls) < 5:
        call = time.perf_counter()
        sim.advance(chunk, profile, outputs=outputs)
        walls.append(time.perf_counter() - call)
    assert sim._blocks is not None  # set up by the constructor
    layout = sim._blocks.layout.name
    per_instance = sim.state_bytes / count
    del sim
    gc.collect()
    return setup, (chunk / 1000.0) / float(np.median(walls)), per_instance, layout


DEG = math.pi / 180.0
ACCELERATION = np.array([0.0, 0.0, G0])  # m/s²: the part lies flat, 1 g along its sensing axis
TEMPERATURE = 308.15  # K (35 °C): 10 K above the coefficients' reference temperature


def error_model_devices() -> tuple[Device, Device]:
    """(every IEEE 952 term on, white noise alone): the ADIS16495 preset at 1 kHz output.

    The preset sets B, K, turn-on bias, g-sensitivity, both temperature coefficients and the LSB; it has no
    Gauss–Markov bias, so one is added (σ 0.001 °/s, τc 300 s, the CRH03 preset's values). The white-noise
    device keeps the preset's N and resonator and sets every other error term to its default (zero).
    """
    preset = load_device("adis16495")
    every = dict(preset.error_parameters, bias_stddev=0.001 * DEG, bias_correlation_time=300.0)
    on = [
        name
        for name in (
            "bias_instability",
            "rate_random_walk",
            "turn_on_bias_stddev",
            "g_sensitivity_z",
            "bias_temperature_coefficient",
            "scale_factor_temperature_coefficient",
            "quantization_step",
        )
        if every[name] == 0.0
    ]
    if on:
        raise ValueError(f"the adis16495 preset no longer sets {on}; choose values for them here")
    white = {name: spec.default for name, spec in ERROR_MODEL_SPECS.items() if name != "rate_noise_density"}
    none = ResonatorThermalModel()
    return (
        dataclasses.replace(preset, error_parameters=every, output_rate=1000.0, thermal=none),
        dataclasses.replace(preset, error_parameters=white, output_rate=1000.0, thermal=none),
    )


def error_model_cost(count: int, min_wall: float) -> dict[str, float]:
    """Every term on against white noise alone, calls interleaved; median call times and the ratio.

    Returns the RTF of each (simulated time of a call over the median wall time of its calls), their
    ratio of median call times, the quartiles of the per-pair ratios and of each RTF, the set-up time
    of each part and the wall time of one resonator retune.
    """
    every, white = error_model_devices()
    # The every-term device again, with a 10 % spread of N over the population: every instance has its own
    # white noise, which must not cost a recursion per instance (gyro_sim.core.errors.innovations).
    nominal_n = float(every.drift_noise["rate_noise_density"])
    spread = [*UNCERTAIN, Uncertainty("rate_noise_density", nominal_n, 0.1 * nominal_n)]
    parts: dict[str, GyroPart] = {}
    setup: dict[str, float] = {}
    for label, device, uncertain in (
        ("white", white, UNCERTAIN),
        ("every", every, UNCERTAIN),
        ("spread", every, spread),
    ):
        start = time.perf_counter()
        parts[label] = build_part(device, count, seed=1, uncertainties=uncertain)
        setup[label] = time.perf_counter() - start
    # 1 s of output per call (at most 1e7 instance-samples): calls much longer than the scheduler's time
    # slice, so that a preempted slice moves a call's time by little (100 ms calls at 1,000 instances
    # last a few ms, and their times were bimodal on the shared machine).
    chunk = max(1, min(1000, round(1e7 / count)))
    still = np.zeros(chunk)

    def call(label: str) -> None:
        if label != "white":
            parts[label].advance(chunk, still, acceleration=ACCELERATION, temperature=TEMPERATURE, outputs=("rate",))
        else:
            parts[label].advance(chunk, still, outputs=("rate",))

    walls: dict[str, list[float]] = {label: [] for label in parts}
    for label in parts:
        call(label)  # JIT (or load the cached kernels)
    start = time.perf_counter()
    while time.perf_counter() - start < min_wall or len(walls["every"]) < 7:
        for label in parts:
            begin = time.perf_counter()
            call(label)
            walls[label].append(time.perf_counter() - begin)
    white_walls, every_walls = np.array(walls["white"]), np.array(walls["every"])
    spread_walls = np.array(walls["spread"])
    simulated = chunk / 1000.0
    part = parts["every"]
    start = time.perf_counter()
    part.simulator.retune(resonator_parameters_at(part.population, TEMPERATURE, part.thermal, part.differential))
    retune = time.perf_counter() - start
    out = {
        "calls": float(white_walls.size),
        "white_rtf": simulated / float(np.median(white_walls)),
        "every_rtf": simulated / float(np.median(every_walls)),
        "ratio": float(np.median(every_walls) / np.median(white_walls)),
        "spread_rtf": simulated / float(np.median(spread_walls)),
        "spread_ratio": float(np.median(spread_walls) / np.median(white_walls)),
        "setup_spread": setup["spread"],
        "setup_white": setup["white"],
        "setup_every": setup["every"],
        "retune": retune,
    }
    for q in (25, 75):
        out[f"ratio_q{q}"] = float(np.percentile(every_walls / white_walls, q))
        # A long call is a low RTF: the RTF's lower quartile is the call time's upper quartile.
        out[f"white_rtf_q{q}"] = simulated / float(np.percentile(white_walls, 100 - q))
        out[f"every_rtf_q{q}"] = simulated / float(np.percentile(every_walls, 100 - q))
        out[f"spread_rtf_q{q}"] = simulated / float(np.percentile(spread_walls, 100 - q))
        out[f"spread_ratio_q{q}"] = float(np.percentile(spread_walls / white_walls, q))
    parts.clear()
    gc.collect()
    return out


def amplitude(times: np.ndarray, signal: np.ndarray) -> float:
    basis = np.stack([np.cos(W * times), np.sin(W * times)], axis=1)
    coefficients, *_ = np.linalg.lstsq(basis, signal, rcond=None)
    return float(np.hypot(*coefficients))


def report_error_model_cost(count: int, quick: bool) -> dict[str, float]:
    """Print the every-term-on case (:func:`error_model_cost`) and return its figures."""
    print(f"\n== every IEEE 952 term on against white noise alone: GyroPart, adis16495, 1 kHz, {count} instances")
    print("   calls interleaved (white, every, spread, white, ...); RTF from the median call, [quartiles]; rate only")
    cost = error_model_cost(count, 20.0 if quick else 40.0)
    for label, name in (("white noise alone", "white"), ("every term on", "every"), ("... N spread 10 %", "spread")):
        print(
            f"{label:>20}: RTF {cost[f'{name}_rtf']:>7.3g} [{cost[f'{name}_rtf_q25']:.3g}, "
            f"{cost[f'{name}_rtf_q75']:.3g}]  set-up {cost[f'setup_{name}']:.1f} s"
        )
    print(
        f"{'slowdown':>20}: {cost['ratio']:.2f} x (per-pair ratios, quartiles [{cost['ratio_q25']:.2f}, "
        f"{cost['ratio_q75']:.2f}], {cost['calls']:.0f} pairs of calls)"
    )
    print(
        f"{'with N spread':>20}: {cost['spread_ratio']:.2f} x [{cost['spread_ratio_q25']:.2f}, "
        f"{cost['spread_ratio_q75']:.2f}] (every instance its own N: a second normal per sample, no recursion each)"
    )
    print(f"{'one retune':>20}: {cost['retune']:.2f} s (the resonator's step maps at a new temperature)")
    return cost


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="smaller counts and shorter runs (about 2 minutes)")
    parser.add_argument(
        "--error-model-only",
        action="store_true",
        help="only the every-term-on case (10,000 instances; 1,000 with --quick)",
    )
    args = parser.parse_args()
    error_count = 1000 if args.quick else 10000
    if args.error_model_only:
        cost = report_error_model_cost(error_count, args.quick)
        verdict = "met" if cost["ratio"] <= 1.2 else "NOT met"
        print(f"\n  target: slowdown <= 1.2 at {error_count:,} instances: {verdict}")
        return 0
    counts = [1, 100, 1000, 10000] if args.quick else [1, 100, 1000, 10000, 100000]
    carrier_counts = [1, 100, 500] if args.quick else [1, 100, 500, 1000]
    carrier_decimation = GyroSimulator.carrier_decimation(W, 1000.0, 16)

    print("== exact batched scheme, thesis mass-spring, per-instance mismatch and Q, white rate noise on")
    print("   'rate' = only the calibrated rate is returned (the Monte Carlo case); 'all' = all eight outputs")
    header = f"{'instances':>10} {'steps':>16} {'outputs':>8} {'setup s':>8} {'RTF':>9} {'inst-steps/s':>13}"
    print(f"{header} {'B/instance':>11}  kernel")
    results: dict[tuple[str, str, int], float] = {}

    def row(count: int, label: str, decimation: int, outputs: tuple[str, ...] | None, max_sim: float) -> None:
        setup, rtf, per, layout = throughput(count, decimation, 2.0, max_sim, outputs)
        kind = "rate" if outputs else "all"
        results[(label, kind, count)] = rtf
        steps = rtf * count * 1000 * decimation
        print(f"{count:>10} {label:>16} {kind:>8} {setup:>8.2f} {rtf:>9.3g} {steps:>13.3g} {per:>11.0f}  {layout}")

    for count in counts:
        row(count, "1 kHz", 1, ("rate",), 20.0)
        row(count, "1 kHz", 1, None, 20.0)
    for samples_per_period in (16, 32):
        decimation = GyroSimulator.carrier_decimation(W, 1000.0, samples_per_period)
        for count in carrier_counts:
            row(count, f"carrier {samples_per_period}/period", decimation, None, 0.5)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(f"peak resident memory of this process: {rss / 2**20:.0f} MiB")

    cost = report_error_model_cost(error_count, args.quick)

    print("\n== accuracy on the thesis case (ramp to 2π rad/s, 0.2 s, 0.01 % mismatch): state at 0.2 s")
    ss = mass_spring_state_space(frequency_mismatch=1e-4)
    profile = ThesisRamp()
    period = 2 * np.pi / W
    window = THESIS_END - 4 * period + np.arange(128) * (4 * period / 128)
    start = time.perf_counter()
    reference = solve_reference(ss, profile, np.r_[window, THESIS_END], rtol=1e-10)
    dop853_wall = time.perf_counter() - start
    x_ref = reference.state[0, :, -1]
    sense_ref = amplitude(window, reference.state[0, 1, :-1])
    scale = np.abs(ss.steady_state_phasor(0.0)[0, 0]) * np.array([1, 1, W, W])

    def state_error(x: np.ndarray) -> float:
        return float(np.max(np.abs(x - x_ref) / scale))

    exact = {}
    for label, decimation in (("exact, 1 kHz steps", 1), ("exact, carrier steps", carrier_decimation)):
        pop = Population.draw(
            "mass_spring", 1, fixed={**DriftNoiseParameters.none().as_dict(), "frequency_mismatch": 1e-4}
        )
        sim = GyroSimulator(pop, output_rate=1000.0, decimation=decimation)
        sim.advance(1, profile)
        sim = GyroSimulator(pop, output_rate=1000.0, decimation=decimation)
        start = time.perf_counter()
        sim.advance(round(THESIS_END * 1000), profile)
        wall = time.perf_counter() - start
        exact[label] = (state_error(sim.state[0]), THESIS_END / wall)

    rhs_matrices = (ss.a0[0], ss.a_rate[0], ss.a_rate_sq[0], ss.a_rate_dot[0], ss.force_input[0])

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        a0, a1, a2, a3, b = rhs_matrices
        r = float(profile.rate(float(t)))
        rd = float(profile.rate_dot(float(t)))
        return a0 @ x + r * (a1 @ x) + r * r * (a2 @ x) + rd * (a3 @ x) + b * np.sin(W * t)

    start = time.perf_counter()
    rk45 = solve_ivp(rhs, (0, THESIS_END), np.zeros(4), method="RK45", rtol=1e-6, t_eval=[THESIS_END])
    rk45_wall = time.perf_counter() - start
    rk45_error = state_error(rk45.y[:, -1])

    rk4 = {}
    for step in (1e-6, 1e-5):
        start = time.perf_counter()
        trajectory = rk4_fixed_step(ss, profile, THESIS_END, step, check_resolution=False)
        wall = time.perf_counter() - start
        tail = trajectory.time >= THESIS_END - 4 * period - 1e-12
        sense = amplitude(trajectory.time[tail], trajectory.state[0, 1, tail])
        rk4[step] = (sense / sense_ref - 1, THESIS_END / wall, np.max(np.abs(trajectory.state[0, 1])))

    print(f"{'method':>24} {'RTF (1 inst.)':>14} {'scaled state error':>19}")
    print(f"{'DOP853 rtol 1e-10':>24} {THESIS_END / dop853_wall:>14.4f} {'(reference)':>19}")
    print(f"{'RK45 rtol 1e-6':>24} {THESIS_END / rk45_wall:>14.4f} {rk45_error:>19.3g}")
    for label, (error, rtf) in exact.items():
        print(f"{label:>24} {rtf:>14.2f} {error:>19.3g}")
    for step, (bias, rtf, peak) in rk4.items():
        print(f"{f'RK4 fixed {step * 1e6:g} us':>24} {rtf:>14.4f} {'sense bias':>8} {bias:+.4%} (peak {peak:.2g} m)")

    per_instance_rate = max(results[("1 kHz", "all", c)] * c for c in counts)
    rk45_rtf = THESIS_END / rk45_wall
    error_ratio = rk45_error / exact["exact, 1 kHz steps"][0]
    print("\n== targets (all from this run)")
    error_label = f"every term on, {error_count:,} instances: slowdown <= 1.2"
    checks = [
        ("10,000 instances at 1 kHz >= 10x real time (rate)", results[("1 kHz", "rate", 10000)], 10.0, 1),
        ("100,000 instances at 1 kHz >= real time (rate)", results.get(("1 kHz", "rate", 100000), math.nan), 1.0, 1),
        ("500 instances at carrier resolution >= real time", results[("carrier 16/period", "all", 500)], 1.0, 1),
        ("per-instance speed vs RK45 >= 1e5 (all outputs)", per_instance_rate / rk45_rtf, 1e5, 1),
        ("error 100x smaller than RK45", error_ratio, 100.0, 1),
        (error_label, cost["ratio"], 1.2, -1),
    ]
    for label, value, target, sign in checks:
        verdict = "met" if sign * value >= sign * target else ("not measured" if np.isnan(value) else "NOT met")
        print(f"  {label:<56} measured {value:>10.3g}  target {target:>7.3g}  {verdict}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
