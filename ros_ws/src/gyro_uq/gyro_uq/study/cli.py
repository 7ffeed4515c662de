"""Command line of the study: ``gyro_study [--out DIR] [--quick] [--seed N] ...``."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

from gyro_uq.parallel import ClusterError, add_cluster_arguments, cluster_from_arguments
from gyro_uq.study.config import CASES, DEFAULT_BUDGET, QUICK_BUDGET, Criterion
from gyro_uq.study.runner import PARTS, StudyOptions, parts_from, run_study

__all__ = ["build_parser", "main", "options_from"]

_DESCRIPTION = """\
The uncertainty-quantification study of Abedin (2014, chapters 2-5) for the mass-spring and ring
gyroscopes, computed from gyro-emu's own models, and beyond it. Offline (no ROS/DDS needed).

Parts:
  robustness   peak-picked steady-state sense response: temporal mean/std against 100..6000 points,
               ensemble mean/std against the point index and against the number of paths (<= 100),
               without and with drift; a stated convergence criterion gives the points and paths needed
  sensitivity  std of the output against the std of each input (rate, mismatch, damping), time domain
               at the operating point and exact steady state, also at xi = 1e-9 / Q = 1e8; slopes + CIs
  frequency    |Q2/Q1| and |Q2/F1| for several rates and random devices; peak magnitude/frequency
               statistics against the mismatch spread
  qmc          quasi-Monte Carlo (scrambled Sobol', Latin hypercube) against Monte Carlo at equal budget
  sobol        Sobol' first/total/second-order indices of bias and scale factor (SALib)

Cluster: --workers N runs the time-domain Monte Carlo (robustness, sensitivity) on N local Dask worker
processes; --scheduler ADDRESS on an existing Dask cluster (docs/distributed.md). The results are the
same, bit for bit, as in one process.

Output (in --out): report.md, figures/*.png, results.npz + results.json (raw results, seed, digest),
timing.json. The same seed and options reproduce results.npz/results.json bit for bit.
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gyro_study", description=_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    d = DEFAULT_BUDGET
    c = Criterion()
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("gyro_study_out"),
        help="output folder, created if needed (default: ./gyro_study_out)",
    )
    parser.add_argument("--seed", type=int, default=2014, help="root seed of every random draw (default: 2014)")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="small budget for every part (under two minutes); explicit budget options still apply",
    )
    parser.add_argument(
        "--models", nargs="+", choices=sorted(CASES), default=list(CASES), help="gyroscopes to study (default: both)"
    )
    parser.add_argument(
        "--device",
        default="",
        help="study a part: preset name or device/Kalibr YAML file; its model and resonator values replace "
        "--models and the thesis operating point (the swept inputs keep the study's design)",
    )
    parser.add_argument("--parts", nargs="+", choices=PARTS, default=list(PARTS), help="parts to run (default: all)")
    budget = parser.add_argument_group("budget (defaults: the full study; --quick lowers them)")
    budget.add_argument("--paths", type=int, help=f"sample paths of the robustness sets (default {d.paths})")
    budget.add_argument(
        "--max-points",
        type=int,
        help=f"temporal statistics up to this many points, in steps of 100 (default {d.max_points})",
    )
    budget.add_argument("--uq-paths", type=int, help=f"time-domain paths per spread level (default {d.uq_paths})")
    budget.add_argument("--uq-levels", type=int, help=f"spread levels per input, including 0 (default {d.uq_levels})")
    budget.add_argument(
        "--uq-points", type=int, help=f"points averaged per path after the transient (default {d.uq_points})"
    )
    budget.add_argument(
        "--exact-samples",
        type=int,
        help=f"devices per level in the exact steady-state sweeps (default {d.exact_samples})",
    )
    budget.add_argument(
        "--freq-samples",
        type=int,
        help=f"devices per mismatch-spread level in the frequency response (default {d.freq_samples})",
    )
    budget.add_argument(
        "--qmc-max-exponent", type=int, help=f"largest QMC/MC budget 2^m, from 2^4 (default m = {max(d.qmc_exponents)})"
    )
    budget.add_argument(
        "--qmc-replicates", type=int, help=f"replicates per design and budget (default {d.qmc_replicates})"
    )
    budget.add_argument("--sobol-exponent", type=int, help=f"Saltelli base sample 2^m (default m = {d.sobol_exponent})")
    budget.add_argument(
        "--bootstrap", type=int, help=f"bootstrap resamples of the slope intervals (default {d.bootstrap})"
    )
    criterion = parser.add_argument_group("convergence criterion")
    criterion.add_argument(
        "--mean-tolerance",
        type=float,
        default=c.mean_tolerance,
        help=f"relative tolerance on means (default {c.mean_tolerance:g})",
    )
    criterion.add_argument(
        "--std-tolerance",
        type=float,
        default=c.std_tolerance,
        help=f"relative tolerance on standard deviations (default {c.std_tolerance:g})",
    )
    criterion.add_argument(
        "--confidence",
        type=float,
        default=c.confidence,
        help=f"confidence level of every interval (default {c.confidence:g})",
    )
    sim = parser.add_argument_group("simulation")
    sim.add_argument(
        "--samples-per-period",
        type=int,
        default=32,
        help="carrier steps per drive period, >= 16 (default 32; the thesis' 1 µs step is ~38)",
    )
    sim.add_argument(
        "--chunk",
        type=float,
        default=0.05,
        help="simulated seconds per carrier chunk before peak-picking (default 0.05)",
    )
    sim.add_argument(
        "--no-uq-noise",
        action="store_true",
        help="turn the rate noise off in the time-domain sensitivity runs (default: on, as the thesis)",
    )
    add_cluster_arguments(parser)
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    return parser


def options_from(args: argparse.Namespace) -> StudyOptions:
    """The study options an argument namespace asks for (budget overrides applied on top of the preset)."""
    budget = QUICK_BUDGET if args.quick else DEFAULT_BUDGET
    overrides = {
        "paths": args.paths,
        "max_points": args.max_points,
        "uq_paths": args.uq_paths,
        "uq_levels": args.uq_levels,
        "uq_points": args.uq_points,
        "exact_samples": args.exact_samples,
        "freq_samples": args.freq_samples,
        "qmc_replicates": args.qmc_replicates,
        "sobol_exponent": args.sobol_exponent,
        "bootstrap": args.bootstrap,
    }
    budget = dataclasses.replace(budget, **{k: v for k, v in overrides.items() if v is not None})
    if args.qmc_max_exponent is not None:
        budget = dataclasses.replace(budget, qmc_exponents=tuple(range(4, args.qmc_max_exponent + 1)))
    if budget.max_points < 100 or budget.max_points % 100:
        raise ValueError(f"--max-points={budget.max_points} must be a positive multiple of 100")
    if budget.paths < 3 or budget.uq_paths < 3:
        raise ValueError("--paths and --uq-paths must be at least 3")
    if budget.uq_levels < 3:
        raise ValueError(f"--uq-levels={budget.uq_levels} must be at least 3 to fit a slope")
    if args.samples_per_period < 16:
        raise ValueError(f"--samples-per-period={args.samples_per_period} must be at least 16")
    criterion = Criterion(args.mean_tolerance, args.std_tolerance, args.confidence)
    models = tuple(m for m in CASES if m in args.models)
    if args.device:
        from gyro_sim.device import load_device

        models = (load_device(args.device).model,)  # a ValueError names an unknown preset or a bad file
    return StudyOptions(
        device=args.device,
        seed=args.seed,
        models=models,
        parts=parts_from(args.parts),
        budget=budget,
        criterion=criterion,
        samples_per_period=args.samples_per_period,
        chunk=args.chunk,
        uq_noise=not args.no_uq_noise,
        quick=args.quick,
        plots=not args.no_plots,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``gyro_study``; returns the exit status (2 for bad input or an unreachable cluster)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        options = options_from(args)
        cluster = cluster_from_arguments(args)
    except ValueError as error:
        parser.error(str(error))
    try:
        run_study(options, args.out, progress=not args.no_progress, cluster=cluster)
    except (ValueError, ClusterError) as error:
        # The same message whether the bad value was found here or in a Dask task (re-raised as itself).
        print(f"gyro_study: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
