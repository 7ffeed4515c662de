"""Quasi-Monte Carlo against plain Monte Carlo at equal budget (beyond the thesis).

The quantity is the ensemble mean (and standard deviation) of the exact steady-state sense/drive ratio
|Q2/Q1| at Ω = 2π rad/s over the thesis' three uncertain inputs — input rate, mismatch, damping — each
normal with the largest spread of the σ_in sweep: a smooth function of the inputs, the case where QMC
should win. For each budget N = 2^m, R independent replicates of each design estimate it:

- ``mc``: pseudo-random draws (:meth:`Population.draw`, a fresh seed per replicate);
- ``sobol``: scrambled Sobol' points (``scipy.stats.qmc.Sobol``, Owen scrambling, a fresh scramble per
  replicate), the first 2^m points;
- ``lhs``: Latin hypercube (``scipy.stats.qmc.LatinHypercube``).

All three are unbiased, so the replicates' root-mean-square error about a reference value (2^18 scrambled
Sobol' points) measures each design's error. The comparison is also made without any reference: the
ratio of the replicate variances has an F distribution under equal variance, which gives a p-value for
"QMC error below MC error" at each N.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats
from scipy.stats import qmc

from gyro_sim.core.population import Population, Uncertainty
from gyro_uq.study.config import Budget, ModelCase, derive_seed, drift_noise
from gyro_uq.study.steady_state import felt_rate, population_state_space, sense_outputs

__all__ = [
    "Quantity",
    "compare_designs",
    "design_points",
    "f_test_p_value",
    "ratio_quantity",
    "run_qmc",
    "thesis_uncertainties",
]

Quantity = Callable[[Population], NDArray[np.float64]]
METHODS = ("mc", "sobol", "lhs")
_EDGE = 2.0**-53  # design points are moved off the closed cube's faces: the transforms need (0, 1)


def thesis_uncertainties(case: ModelCase) -> tuple[Uncertainty, ...]:
    """The thesis' three inputs at their largest swept spread."""
    return tuple(sweep.uncertainty(sweep.max_spread) for sweep in case.inputs)


def ratio_quantity(population: Population) -> NDArray[np.float64]:
    """Exact steady sense/drive ratio |Q2/Q1| at the felt rate 2π + bias [1], shape (N,)."""
    return sense_outputs(population_state_space(population), felt_rate(population))[1]


def design_points(method: str, dimensions: int, exponent: int, seed: int) -> NDArray[np.float64] | None:
    """2^exponent points of a design in the open unit cube, shape (N, d); None for plain MC."""
    count = 2**exponent
    if method == "mc":
        return None
    if method == "sobol":
        points = qmc.Sobol(dimensions, scramble=True, rng=np.random.default_rng(seed)).random_base2(exponent)
    elif method == "lhs":
        points = qmc.LatinHypercube(dimensions, rng=np.random.default_rng(seed)).random(count)
    else:
        raise ValueError(f"method={method!r} is not known; allowed: {list(METHODS)}")
    return np.clip(points, _EDGE, 1.0 - _EDGE)


def _population(
    case: ModelCase,
    uncertainties: tuple[Uncertainty, ...],
    fixed: dict[str, float],
    method: str,
    exponent: int,
    seed: int,
) -> Population:
    points = design_points(method, len(uncertainties), exponent, seed)
    if points is None:
        return Population.draw(case.model, 2**exponent, seed=seed, uncertainties=uncertainties, fixed=fixed)
    return Population.from_unit_samples(case.model, points, seed, uncertainties, fixed)


def f_test_p_value(mc: NDArray[np.float64], other: NDArray[np.float64]) -> float:
    """One-sided p-value of var(other) >= var(mc) from R replicates each (F test on the variance ratio)."""
    ratio = np.var(mc, ddof=1) / np.var(other, ddof=1) if np.var(other, ddof=1) > 0 else np.inf
    return float(stats.f.sf(ratio, mc.size - 1, other.size - 1))


def compare_designs(
    case: ModelCase,
    uncertainties: tuple[Uncertainty, ...],
    quantity: Quantity,
    exponents: tuple[int, ...],
    replicates: int,
    seed: int,
    *,
    fixed: dict[str, float] | None = None,
    methods: tuple[str, ...] = METHODS,
    progress: Callable[[int], object] | None = None,
) -> dict[str, NDArray[np.float64]]:
    """Replicated estimates of the mean and std of ``quantity`` per design and budget.

    Returns
    -------
    dict
        ``<method>.mean`` and ``<method>.std``, shape (R, len(exponents)) [unit of the quantity].
    """
    settings = {**case.fixed, **drift_noise(False, noise=False), **(fixed or {})}
    out: dict[str, NDArray[np.float64]] = {}
    for method in methods:
        means = np.empty((replicates, len(exponents)))
        stds = np.empty((replicates, len(exponents)))
        for j, exponent in enumerate(exponents):
            for r in range(replicates):
                population = _population(
                    case, uncertainties, settings, method, exponent, derive_seed(seed, method, exponent, r)
                )
                values = quantity(population)
                means[r, j] = values.mean()
                stds[r, j] = values.std(ddof=1)
            if progress is not None:
                progress(1)
        out[f"{method}.mean"] = means
        out[f"{method}.std"] = stds
    return out


def _order(exponents: tuple[int, ...], rmse: NDArray[np.float64]) -> float:
    """Fitted convergence order p of rmse ∝ N^−p (least squares in log-log)."""
    n = 2.0 ** np.asarray(exponents, dtype=np.float64)
    ok = rmse > 0
    if ok.sum() < 2:
        return float("nan")
    slope = np.polyfit(np.log(n[ok]), np.log(rmse[ok]), 1)[0]
    return float(-slope)


def run_qmc(
    case: ModelCase, budget: Budget, seed: int, *, progress: Callable[[int], object] | None = None
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """MC, scrambled Sobol' and Latin hypercube at equal budgets, with RMSE, order and F tests."""
    uncertainties = thesis_uncertainties(case)
    exponents = tuple(budget.qmc_exponents)
    estimates = compare_designs(
        case,
        uncertainties,
        ratio_quantity,
        exponents,
        budget.qmc_replicates,
        derive_seed(seed, "qmc", case.model),
        progress=progress,
    )
    settings = {**case.fixed, **drift_noise(False, noise=False)}
    reference_population = _population(
        case,
        uncertainties,
        settings,
        "sobol",
        budget.qmc_reference_exponent,
        derive_seed(seed, "qmc-reference", case.model),
    )
    reference_values = ratio_quantity(reference_population)
    reference = {"mean": float(reference_values.mean()), "std": float(reference_values.std(ddof=1))}
    arrays: dict[str, np.ndarray] = {"exponents": np.asarray(exponents), **estimates}
    summary: dict[str, Any] = {
        "quantity": "exact steady |Q2/Q1| at Ω = 2π rad/s",
        "inputs": [{"name": u.name, "nominal": u.nominal, "spread": u.spread} for u in uncertainties],
        "replicates": budget.qmc_replicates,
        "budgets": [2**m for m in exponents],
        "reference": {**reference, "points": 2**budget.qmc_reference_exponent},
        "statistics": {},
    }
    for statistic in ("mean", "std"):
        entry: dict[str, Any] = {}
        for method in METHODS:
            values = estimates[f"{method}.{statistic}"]
            rmse = np.sqrt(np.mean((values - reference[statistic]) ** 2, axis=0))
            arrays[f"{method}.{statistic}.rmse"] = rmse
            entry[method] = {"rmse": rmse.tolist(), "order": _order(exponents, rmse)}
            if method != "mc":
                entry[method]["p_value_below_mc"] = [
                    f_test_p_value(estimates[f"mc.{statistic}"][:, j], values[:, j]) for j in range(len(exponents))
                ]
                entry[method]["rmse_ratio_to_mc"] = (rmse / np.asarray(entry["mc"]["rmse"])).tolist()
        summary["statistics"][statistic] = entry
    return arrays, summary


def qmc_work(budget: Budget) -> int:
    """Progress ticks of :func:`run_qmc` (one per design and budget)."""
    return len(METHODS) * len(budget.qmc_exponents)
