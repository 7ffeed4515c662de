"""Study, beyond the thesis: quasi-Monte Carlo beats Monte Carlo at equal budget on a smooth quantity.

The quantity is the ensemble mean of the exact steady sense/drive ratio |Q2/Q1| over the thesis' three
uncertain inputs. The test is statistical and robust: with 30 independent replicates of each design, the
one-sided F test of "scrambled-Sobol' variance >= MC variance" must reject at p < 1e-6, and the fitted
convergence orders must be near 1/2 for MC and near 1 for Sobol'. A control (MC against MC) must not
reject, so the test can tell the designs apart only when they differ.
"""

from __future__ import annotations

import numpy as np
import pytest

from gyro_uq.study.config import CASES
from gyro_uq.study.qmc import _order, compare_designs, f_test_p_value, ratio_quantity, thesis_uncertainties
from gyro_uq.study.threads import limit_blas_threads

REPLICATES = 30


@pytest.fixture(scope="module")
def estimates() -> dict[str, np.ndarray]:
    case = CASES["mass_spring"]
    with limit_blas_threads(1):
        return compare_designs(
            case, thesis_uncertainties(case), ratio_quantity, (4, 6, 8), REPLICATES, seed=5, methods=("mc", "sobol")
        )


def test_sobol_error_is_below_monte_carlo_error_at_equal_budget(estimates: dict[str, np.ndarray]) -> None:
    mc, sobol = estimates["mc.mean"], estimates["sobol.mean"]
    for j in range(mc.shape[1]):
        assert f_test_p_value(mc[:, j], sobol[:, j]) < 1e-6
    # At N = 256 the variance ratio is large, not merely significant.
    assert np.var(mc[:, -1], ddof=1) > 30 * np.var(sobol[:, -1], ddof=1)
    # Both designs are unbiased: their replicate means agree within a few of MC's standard errors.
    se = np.std(mc[:, -1], ddof=1) / np.sqrt(REPLICATES)
    assert abs(mc[:, -1].mean() - sobol[:, -1].mean()) < 4 * se


def test_convergence_orders_are_one_half_and_about_one(estimates: dict[str, np.ndarray]) -> None:
    exponents = (4, 6, 8)
    reference = estimates["sobol.mean"][:, -1].mean()  # 7680 points: far below MC's error at N = 256
    rmse = {m: np.sqrt(np.mean((estimates[f"{m}.mean"] - reference) ** 2, axis=0)) for m in ("mc", "sobol")}
    assert _order(exponents, rmse["mc"]) == pytest.approx(0.5, abs=0.15)
    assert _order(exponents, rmse["sobol"]) > 0.8


def test_f_test_does_not_reject_equal_designs() -> None:
    rng = np.random.default_rng(9)
    a, b = rng.standard_normal(REPLICATES), rng.standard_normal(REPLICATES)
    assert f_test_p_value(a, b) > 1e-3
    assert f_test_p_value(a, 0.05 * b) < 1e-6
