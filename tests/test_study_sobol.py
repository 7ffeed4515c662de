"""Study, beyond the thesis: Sobol' indices of bias and scale factor, on cases with a known answer.

Mass-spring, output read with the nominal calibration from the exact steady state:

- bias: the device has no cross-coupling, so the rate bias (felt as an input rate) is the only source:
  its first-order index is 1 and every other index 0;
- scale factor: the sense/drive ratio is ≈ 2ΩQy/ωx near match, so with a 10 % spread of Qy and tiny
  spreads elsewhere Qy dominates; the mass and the drive Q do not enter a sense/drive ratio at all, so
  their total indices vanish (exactly: the Jansen estimator differences identical outputs);
- with two inputs of comparable effect the first-order indices match the linear prediction
  (∂k/∂x_i·σ_i)²/Σ_j(∂k/∂x_j·σ_j)² from finite differences of the same model.
"""

from __future__ import annotations

import numpy as np
import pytest

from gyro_sim.core.population import Population, Uncertainty
from gyro_uq.study.config import CASES
from gyro_uq.study.sobol import _bias_and_scale, sobol_indices
from gyro_uq.study.steady_state import bias_scale_factor
from gyro_uq.study.threads import limit_blas_threads

MASS = 3.6e-10


@pytest.fixture(autouse=True)
def _single_blas_thread():
    with limit_blas_threads(1):
        yield


def _indices(uncertainties: list[Uncertainty], exponent: int = 10) -> dict[str, dict[str, np.ndarray]]:
    case = CASES["mass_spring"]
    nominal = {**case.fixed, **{u.name: u.nominal for u in uncertainties if u.name != "rate_bias"}}
    fixed = {k: v for k, v in case.fixed.items() if k not in {u.name for u in uncertainties}}
    return sobol_indices("mass_spring", uncertainties, fixed, _bias_and_scale(nominal), exponent, seed=3, resamples=100)


def test_one_dominant_parameter_and_known_zeros() -> None:
    uncertainties = [
        Uncertainty("sense_quality_factor", 1000.0, 100.0),
        Uncertainty("frequency_mismatch", 1e-4, 1e-7),
        Uncertainty("mass", MASS, 0.05 * MASS),
        Uncertainty("drive_quality_factor", 1000.0, 100.0),
        Uncertainty("rate_bias", 0.0, 0.01),
    ]
    result = _indices(uncertainties)
    scale, bias = result["scale_factor"], result["bias"]
    # Scale factor: Qy alone.
    assert scale["S1"][0] == pytest.approx(1.0, abs=0.03)
    assert scale["ST"][0] == pytest.approx(1.0, abs=0.03)
    assert np.all(np.abs(scale["ST"][1:]) < 1e-3)
    assert np.all(np.abs(scale["ST"][[2, 3, 4]]) < 1e-12)
    # Bias: the rate bias b, read through the device's scale factor k: bias = b·k. First order, b alone;
    # Qy enters only through the product (E[b·k | Qy] = 0), so S1(Qy) = 0 and ST(Qy) = Var k / E[k²].
    assert bias["S1"][4] == pytest.approx(1.0, abs=0.03)
    assert bias["ST"][4] == pytest.approx(1.0, abs=0.03)
    assert abs(bias["S1"][0]) < 0.01
    expected_st = scale["variance"] / (scale["variance"] + scale["mean"] ** 2)
    assert 0.005 < expected_st < 0.02
    assert bias["ST"][0] == pytest.approx(expected_st, rel=0.1)
    assert np.all(np.abs(bias["ST"][[1, 2, 3]]) < 1e-6)
    assert np.all(np.abs(bias["ST"][[2, 3]]) < 1e-12)
    assert np.sqrt(bias["variance"]) == pytest.approx(0.01 * np.sqrt(scale["mean"] ** 2 + scale["variance"]), rel=0.05)


def test_two_inputs_split_the_variance_as_the_linear_prediction() -> None:
    uncertainties = [
        Uncertainty("sense_quality_factor", 1000.0, 2.0),
        Uncertainty("frequency_mismatch", 1e-4, 5e-6),
    ]
    result = _indices(uncertainties, exponent=11)["scale_factor"]
    case = CASES["mass_spring"]
    nominal = dict(case.fixed)
    derivatives = []
    for u in uncertainties:
        # Uniform transform: u = 0.5 ± 1e-3 puts the parameter at nominal ± 2e-3·spread, the rest nominal.
        probe = Uncertainty(u.name, u.nominal, u.spread, "uniform")
        population = Population.from_unit_samples("mass_spring", np.array([[0.499], [0.501]]), 0, [probe], nominal)
        _, scale = bias_scale_factor(population, nominal)
        derivatives.append((scale[1] - scale[0]) / (4e-3 * u.spread) * u.spread)
    contributions = np.square(derivatives)
    predicted = contributions / contributions.sum()
    assert 0.2 < predicted[0] < 0.8  # a genuine split, not one dominant input
    np.testing.assert_allclose(result["S1"], predicted, atol=0.03)
    np.testing.assert_allclose(result["ST"], predicted, atol=0.03)
    assert result["S1"].sum() == pytest.approx(1.0, abs=0.03)
