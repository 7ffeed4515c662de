"""Run the whole study: every part for every gyroscope, then write results, figures and the report."""

from __future__ import annotations

import json
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from gyro_uq.parallel import ClusterSettings, RangeExecutor
from gyro_uq.study import plots, report
from gyro_uq.study.config import (
    CASES,
    DEFAULT_BUDGET,
    THESIS,
    Budget,
    Criterion,
    ModelCase,
    case_for_device,
    derive_seed,
)
from gyro_uq.study.frequency_response import frequency_work, run_frequency_response
from gyro_uq.study.qmc import qmc_work, run_qmc
from gyro_uq.study.results import jsonable, write_results
from gyro_uq.study.robustness import robustness_plan, run_robustness
from gyro_uq.study.sensitivity import run_sensitivity, sensitivity_work
from gyro_uq.study.sobol import run_sobol
from gyro_uq.study.threads import limit_blas_threads

__all__ = ["PARTS", "StudyOptions", "run_study"]

PARTS = ("robustness", "sensitivity", "frequency", "qmc", "sobol")

# Rough cost of one progress tick of the frequency-domain parts, in the simulated path-milliseconds the
# time-domain parts count, so that the bar advances evenly (measured on the 2-core machine).
_FREQUENCY_TICK = 3000
_QMC_TICK = 1500
_SOBOL_TICK = 60000


@dataclass(frozen=True)
class StudyOptions:
    """Everything that determines the results (the output folder and `plots` do not)."""

    seed: int = 2014
    models: tuple[str, ...] = ("mass_spring", "ring")
    parts: tuple[str, ...] = PARTS
    budget: Budget = field(default_factory=lambda: DEFAULT_BUDGET)
    criterion: Criterion = field(default_factory=Criterion)
    samples_per_period: int = 32
    chunk: float = 0.05
    uq_noise: bool = True
    quick: bool = False
    plots: bool = True
    device: str = ""

    def case(self, model: str) -> ModelCase:
        """The case of ``model``: the thesis operating point, or the device's (``device``) if one is given."""
        if not self.device:
            return CASES[model]
        from gyro_sim.device import load_device

        part = load_device(self.device)
        return case_for_device(CASES[model], part.name, part.resonator)


def _work(options: StudyOptions) -> int:
    total = 0
    for model in options.models:
        case = options.case(model)
        budget = options.budget
        if "robustness" in options.parts:
            total += int(robustness_plan(case, budget)["work"])
        if "sensitivity" in options.parts:
            total += sensitivity_work(case, budget)
        if "frequency" in options.parts:
            total += frequency_work(budget) * _FREQUENCY_TICK
        if "qmc" in options.parts:
            total += qmc_work(budget) * _QMC_TICK
        if "sobol" in options.parts:
            total += _SOBOL_TICK
    return total


def _versions() -> dict[str, str]:
    import numba
    import SALib
    import scipy

    salib = getattr(SALib, "__version__", None)
    if salib is None:
        from importlib.metadata import version

        salib = version("SALib")
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
        "SALib": salib,
    }


def run_study(
    options: StudyOptions,
    out: Path,
    *,
    progress: bool = True,
    log: Callable[[str], object] | None = None,
    cluster: ClusterSettings | None = None,
) -> dict[str, Any]:
    """Run the selected parts for the selected gyroscopes and write everything into ``out``.

    ``cluster`` says where the time-domain Monte Carlo (robustness, sensitivity) runs: in process (None
    or one worker), on a LocalCluster or on an existing Dask scheduler. It never changes a result: the
    instance ranges are merged in instance order (:mod:`gyro_uq.parallel`).

    Returns
    -------
    dict
        The summary written to ``results.json`` (plus ``digest``) and the timings.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    say = log if log is not None else (lambda text: print(text, file=sys.stderr))
    arrays: dict[str, np.ndarray] = {}
    summary: dict[str, Any] = {
        "seed": options.seed,
        "options": {k: v for k, v in asdict(options).items() if k not in {"budget", "criterion", "plots"}},
        "budget": asdict(options.budget),
        "criterion": asdict(options.criterion),
        "versions": _versions(),
        "thesis": THESIS,
        "models": {},
    }
    timings: dict[str, float] = {}
    start = time.perf_counter()
    bar = tqdm(
        total=_work(options),
        unit="work",
        file=sys.stderr,
        mininterval=0.5,
        disable=not progress,
        smoothing=0.05,
        bar_format="{l_bar}{bar}| {percentage:3.0f}% [{elapsed}<{remaining}]",
    )

    def tick(amount: int) -> None:
        bar.update(amount)

    with limit_blas_threads(1), RangeExecutor(cluster, say=say) as executor:
        for model in options.models:
            case = options.case(model)
            entry: dict[str, Any] = {
                "title": case.title,
                "fixed": dict(case.fixed),
                "light_damping": dict(case.light_damping),
            }
            entry["seeds"] = {part: derive_seed(options.seed, part, model) for part in options.parts}
            for part in options.parts:
                bar.set_description(f"{model}: {part}")
                began = time.perf_counter()
                if part == "robustness":
                    part_arrays, part_summary = run_robustness(
                        case,
                        options.budget,
                        options.criterion,
                        options.seed,
                        samples_per_period=options.samples_per_period,
                        chunk=options.chunk,
                        progress=tick,
                        executor=executor,
                    )
                elif part == "sensitivity":
                    part_arrays, part_summary = run_sensitivity(
                        case,
                        options.budget,
                        options.seed,
                        confidence=options.criterion.confidence,
                        noise=options.uq_noise,
                        samples_per_period=options.samples_per_period,
                        chunk=options.chunk,
                        progress=tick,
                        executor=executor,
                    )
                elif part == "frequency":
                    part_arrays, part_summary = run_frequency_response(
                        case,
                        options.budget,
                        options.seed,
                        confidence=options.criterion.confidence,
                        progress=lambda n: tick(n * _FREQUENCY_TICK),
                    )
                elif part == "qmc":
                    part_arrays, part_summary = run_qmc(
                        case, options.budget, options.seed, progress=lambda n: tick(n * _QMC_TICK)
                    )
                elif part == "sobol":
                    part_arrays, part_summary = run_sobol(
                        case, options.budget, options.seed, confidence=options.criterion.confidence
                    )
                    tick(_SOBOL_TICK)
                else:
                    raise ValueError(f"part {part!r} is not known; allowed: {list(PARTS)}")
                timings[f"{model}.{part}"] = time.perf_counter() - began
                arrays.update({f"{model}.{part}.{k}": v for k, v in part_arrays.items()})
                entry[part] = part_summary
            summary["models"][model] = entry
    bar.close()
    timings["compute"] = time.perf_counter() - start
    say(f"gyro_study: computed in {timings['compute']:.1f} s; writing results to {out}")
    digest = write_results(out, arrays, summary)
    figure_names: dict[str, list[str]] = {}
    if options.plots:
        began = time.perf_counter()
        for model in options.models:
            case = options.case(model)
            view = {k[len(model) + 1 :]: v for k, v in arrays.items() if k.startswith(f"{model}.")}
            names = []
            for part in options.parts:
                for figure in plots.FIGURES[part]:
                    names.append(figure(case, view, summary["models"][model], figures))
            figure_names[model] = names
        timings["plots"] = time.perf_counter() - began
    timings["total"] = time.perf_counter() - start
    report.write_report(out / "report.md", summary, digest, timings, figure_names, options)
    with open(out / "timing.json", "w", encoding="utf-8") as handle:
        json.dump(jsonable({"seconds": timings, "out": str(out)}), handle, indent=1)
        handle.write("\n")
    say(f"gyro_study: done in {timings['total']:.1f} s (digest {digest[:16]}); report: {out / 'report.md'}")
    return {**summary, "digest": digest, "timings": timings}


def parts_from(names: Sequence[str]) -> tuple[str, ...]:
    """Validated, de-duplicated part names in the canonical order."""
    unknown = sorted(set(names) - set(PARTS))
    if unknown:
        raise ValueError(f"unknown part(s) {unknown}; allowed: {list(PARTS)}")
    return tuple(p for p in PARTS if p in names)
