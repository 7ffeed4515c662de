"""Sobol' sensitivity indices of the output bias and scale factor (beyond the thesis).

The outputs are those of :func:`gyro_uq.study.steady_state.bias_scale_factor`: bias [rad/s] and scale
factor [1] of each device read with the nominal design's calibration, from the exact steady state. The
inputs are *all* uncertain parameters of the case (``ModelCase.global_inputs``), independent, each with
its stated distribution; a few of them (the mass, the drive Q for the mass-spring) provably do not enter
a sense/drive-ratio output and serve as known zeros.

SALib is used rather than ``scipy.stats.sobol_indices``: it takes a seed for its bootstrap (scipy's
bootstrap of the indices is unseeded, so its intervals would not reproduce bit for bit) and it also
estimates the second-order indices, which show the interactions (e.g. ring quadrature needs both a mass
mismatch and a principal-axis angle). Design: Saltelli's extension of a scrambled Sobol' sequence,
N·(2d + 2) evaluations; estimators of Saltelli et al. (2010) for S1 and Jansen for ST; intervals are
SALib's bootstrap (normal approximation, ``conf_level``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from SALib.analyze import sobol as sobol_analyze
from SALib.sample import sobol as sobol_sample

from gyro_sim.core.population import Population, Uncertainty
from gyro_uq.study.config import Budget, ModelCase, derive_seed
from gyro_uq.study.steady_state import bias_scale_factor

__all__ = ["OUTPUTS", "run_sobol", "sobol_indices"]

Model = Callable[[Population], Mapping[str, NDArray[np.float64]]]
OUTPUTS = ("bias", "scale_factor")
_EDGE = 2.0**-53


def _bias_and_scale(nominal: Mapping[str, float]) -> Model:
    def evaluate(population: Population) -> dict[str, NDArray[np.float64]]:
        bias, scale = bias_scale_factor(population, nominal)
        return {"bias": bias, "scale_factor": scale}

    return evaluate


def sobol_indices(
    model_name: str,
    uncertainties: Sequence[Uncertainty],
    fixed: Mapping[str, float],
    evaluate: Model,
    exponent: int,
    seed: int,
    *,
    resamples: int = 1000,
    confidence: float = 0.95,
    second_order: bool = True,
) -> dict[str, dict[str, NDArray[np.float64]]]:
    """First-, total- (and second-) order Sobol' indices of each output of ``evaluate``.

    Parameters
    ----------
    model_name : str
        ``"mass_spring"`` or ``"ring"``.
    uncertainties : sequence of Uncertainty
        The d uncertain parameters and their distributions.
    fixed : mapping
        Every other parameter.
    evaluate : callable
        Maps a population to a dict of outputs of shape (N,).
    exponent : int
        Base sample N = 2^exponent.
    seed : int
        Seeds the scrambling, the devices and the bootstrap.

    Returns
    -------
    dict
        Per output: ``S1``, ``S1_conf``, ``ST``, ``ST_conf`` of shape (d,) and, with ``second_order``,
        ``S2``, ``S2_conf`` of shape (d, d) (upper triangle); ``variance`` and ``mean`` of the output.
    """
    names = [u.name for u in uncertainties]
    problem = {"num_vars": len(names), "names": names, "bounds": [[0.0, 1.0]] * len(names)}
    unit = sobol_sample.sample(problem, 2**exponent, calc_second_order=second_order, scramble=True, seed=seed)
    unit = np.clip(unit, _EDGE, 1.0 - _EDGE)
    population = Population.from_unit_samples(model_name, unit, seed, uncertainties, fixed)
    outputs = evaluate(population)
    result: dict[str, dict[str, NDArray[np.float64]]] = {}
    for name, values in outputs.items():
        y = np.asarray(values, dtype=np.float64)
        if not np.ptp(y) > 0.0:
            # A constant output has no variance to apportion; the indices are undefined.
            d = len(names)
            result[name] = {
                **{key: np.full(d, np.nan) for key in ("S1", "S1_conf", "ST", "ST_conf")},
                **({"S2": np.full((d, d), np.nan), "S2_conf": np.full((d, d), np.nan)} if second_order else {}),
                "mean": np.asarray(y.mean()),
                "variance": np.asarray(0.0),
            }
            continue
        analysis = sobol_analyze.analyze(
            problem,
            y,
            calc_second_order=second_order,
            num_resamples=resamples,
            conf_level=confidence,
            seed=derive_seed(seed, "bootstrap", name),
        )
        entry = {key: np.asarray(analysis[key], dtype=np.float64) for key in ("S1", "S1_conf", "ST", "ST_conf")}
        if second_order:
            entry["S2"] = np.asarray(analysis["S2"], dtype=np.float64)
            entry["S2_conf"] = np.asarray(analysis["S2_conf"], dtype=np.float64)
        entry["mean"] = np.asarray(y.mean())
        entry["variance"] = np.asarray(y.var(ddof=1))
        result[name] = entry
    return result


def run_sobol(
    case: ModelCase, budget: Budget, seed: int, *, confidence: float = 0.95
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Sobol' indices of bias and scale factor for every uncertain parameter of ``case``."""
    uncertainties = case.global_inputs
    fixed = {k: v for k, v in case.fixed.items() if k not in {u.name for u in uncertainties}}
    nominal = {**case.fixed, **{u.name: u.nominal for u in uncertainties if u.name != "rate_bias"}}
    indices = sobol_indices(
        case.model,
        uncertainties,
        fixed,
        _bias_and_scale(nominal),
        budget.sobol_exponent,
        derive_seed(seed, "sobol", case.model),
        resamples=budget.sobol_bootstrap,
        confidence=confidence,
    )
    arrays: dict[str, np.ndarray] = {}
    summary: dict[str, Any] = {
        "inputs": [
            {"name": u.name, "nominal": u.nominal, "spread": u.spread, "distribution": u.distribution}
            for u in uncertainties
        ],
        "base_samples": 2**budget.sobol_exponent,
        "evaluations": 2**budget.sobol_exponent * (2 * len(uncertainties) + 2),
        "outputs": {},
    }
    for output, entry in indices.items():
        for key, values in entry.items():
            arrays[f"{output}.{key}"] = values
        summary["outputs"][output] = {
            "mean": float(entry["mean"]),
            "std": float(np.sqrt(entry["variance"])),
            "S1": entry["S1"].tolist(),
            "S1_conf": entry["S1_conf"].tolist(),
            "ST": entry["ST"].tolist(),
            "ST_conf": entry["ST_conf"].tolist(),
            "largest_S2": _largest_pair(entry["S2"], [u.name for u in uncertainties]),
        }
    return arrays, summary


def _largest_pair(s2: NDArray[np.float64], names: list[str]) -> dict[str, Any]:
    if not np.any(np.isfinite(s2)):
        return {"pair": [], "S2": None}
    upper = np.where(np.isfinite(s2), s2, -np.inf)
    i, j = np.unravel_index(int(np.argmax(upper)), upper.shape)
    return {"pair": [names[i], names[j]], "S2": float(s2[i, j])}
