"""The error model's terms: Gauss–Markov law, turn-on draws, quantization grid, chunk and batch invariance,
g-sensitivity, temperature, bad input, and the closed-form Allan variances against the PSD integral.

Statistical bounds are 4 standard errors (two-sided, 6e-5 false alarm per check), the standard errors
estimated from independent instances; each test also asserts that its bound is small enough to see the
defect it guards against (stated per test).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate

from gyro_sim.core.allan_model import (
    FLICKER_FLOOR_FACTOR,
    gauss_markov_avar,
    rate_random_walk_avar,
    white_rate_avar,
)
from gyro_sim.core.errors import (
    ErrorModel,
    ResonatorThermalModel,
    clip_and_quantize,
    differential_coefficients,
    flicker_design,
    resonator_parameters_at,
)
from gyro_sim.core.population import Population, instance_keys

Z = 4.0


def _keys(n: int, seed: int = 3) -> np.ndarray:
    return instance_keys(seed, np.arange(n), "noise")


# ---------------------------------------------------------------------------------------------- closed forms


def _avar_from_psd(tau: float, psd) -> float:
    """σ²(τ) = (4/(πτ))∫_0^∞ S(x/(πτ))·sin⁴x/x² dx for a two-sided PSD S (independent of the closed forms).

    Integrated lobe by lobe over x ∈ [kπ, (k+1)π], k < 400, then the tail with sin⁴ → 3/8.
    """
    scale = 1.0 / (math.pi * tau)

    def integrand(x: float) -> float:
        return 4.0 * psd(x * scale) * math.sin(x) ** 4 / x**2 * scale

    lobes = 400
    total = sum(
        scipy.integrate.quad(integrand, k * math.pi, (k + 1) * math.pi, epsabs=0.0, epsrel=1e-10, limit=200)[0]
        for k in range(lobes)
    )
    tail = scipy.integrate.quad(
        lambda x: 4.0 * psd(x * scale) * 0.375 / x**2 * scale, lobes * math.pi, math.inf, epsabs=0.0
    )[0]
    return total + tail


@pytest.mark.parametrize("tau", [0.01, 0.3, 1.0, 7.0, 100.0])
def test_closed_forms_equal_the_psd_integral(tau: float) -> None:
    sigma, tc, n, k = 2e-3, 3.0, 1e-3, 4e-5
    gm = _avar_from_psd(tau, lambda f: 2.0 * sigma**2 * tc / (1.0 + (2.0 * math.pi * f * tc) ** 2))
    assert gauss_markov_avar(tau, sigma, tc) == pytest.approx(gm, rel=1e-4)
    rrw = _avar_from_psd(tau, lambda f: k**2 / (2.0 * math.pi * f) ** 2)
    assert rate_random_walk_avar(tau, k) == pytest.approx(rrw, rel=1e-3)
    assert white_rate_avar(tau, n) == pytest.approx(_avar_from_psd(tau, lambda f: n**2), rel=1e-3)


def test_gauss_markov_avar_series_joins_closed_form() -> None:
    a = np.array([0.5 - 1e-12, 0.5 + 1e-12])
    values = gauss_markov_avar(a, 1.0, 1.0)
    assert values[0] == pytest.approx(values[1], rel=1e-9)
    assert gauss_markov_avar(1e-8, 1.0, 1.0) == pytest.approx(2e-8 / 3.0, rel=1e-6)  # RRW limit 2σ²τ/(3τc)
    assert gauss_markov_avar(1e6, 1.0, 1.0) == pytest.approx(2e-6, rel=1e-5)  # white limit 2σ²τc/τ


def test_flicker_design_floor_is_flat_over_the_band() -> None:
    design = flicker_design(1.0, 1000.0)
    tau = np.logspace(0.0, 3.0, 2001)  # denser than the fit grid: the ripple between fit points counts
    adev = np.sqrt(design.allan_variance(tau, 1.0))
    assert design.poles == 11
    assert np.max(np.abs(adev / FLICKER_FLOOR_FACTOR - 1.0)) < 1e-4  # ±0.01 % of 0.664·B


# ---------------------------------------------------------------------------------------------- Gauss–Markov


def test_gauss_markov_stationary_variance_and_autocorrelation() -> None:
    """Stationary variance σ² and autocorrelation exp(−|τ|/τc) of the bias state, over 160000 instances.

    Power: 4·SE of the variance ratio is 1.4 % and of each correlation < 0.01, while a 5 % error in σ
    moves the variance by 10 % and a 5 % error in τc moves exp(−1) by 0.018 and exp(−2) by 0.013.
    """
    n, sigma, tc, dt = 160000, 2e-3, 4.0, 0.05
    model = ErrorModel(_keys(n), {"bias_stddev": sigma, "bias_correlation_time": tc})
    start = model.draw_gauss_markov_state()
    ratio = start.var() / sigma**2
    se = math.sqrt(2.0 / n)
    assert Z * se < 0.015 and abs(ratio - 1.0) < Z * se
    for lag_time in (0.5 * tc, tc, 2.0 * tc):
        model_lag = ErrorModel(_keys(n), {"bias_stddev": sigma, "bias_correlation_time": tc})
        x0 = model_lag.draw_gauss_markov_state()
        model_lag.advance(round(lag_time / dt), dt)
        x1 = model_lag.draw_gauss_markov_state()
        assert x1.var() / sigma**2 == pytest.approx(1.0, abs=Z * se)  # still stationary
        rho = float(np.corrcoef(x0, x1)[0, 1])
        expected = math.exp(-lag_time / tc)
        rho_se = (1.0 - expected**2) / math.sqrt(n)
        assert Z * rho_se < 0.01
        assert abs(rho - expected) < Z * rho_se, (lag_time, rho, expected)


def test_gauss_markov_sample_means_follow_the_exact_law() -> None:
    """Sample means: Var = 2σ²(a − 1 + e^{−a})/a², Cov(lag k) = σ²((1 − e^{−a})/a)²·e^{−(k−1)a} at a = 1.

    At a = h/τc = 1 the mean differs clearly from the point sample (variance 0.736σ², not σ²), so a step
    that outputs the state instead of the mean fails by 36 % against a 4·SE bound below 3 %.
    """
    n, sigma, tc, dt = 20000, 1.0, 1.0, 1.0
    means = ErrorModel(_keys(n, 5), {"bias_stddev": sigma, "bias_correlation_time": tc}).advance(6, dt)
    a = dt / tc
    var_expected = 2.0 * sigma**2 * (a - 1.0 + math.exp(-a)) / a**2
    se = math.sqrt(2.0 / n)
    assert means[:, 0].var() / var_expected == pytest.approx(1.0, abs=Z * se)
    for k in (1, 2, 4):
        cov = float(np.mean(means[:, 0] * means[:, k]))
        cov_expected = sigma**2 * ((1.0 - math.exp(-a)) / a) ** 2 * math.exp(-(k - 1) * a)
        cov_se = var_expected / math.sqrt(n)  # |Cov estimate| SE ≤ Var/√n for jointly normal pairs
        assert abs(cov - cov_expected) < Z * cov_se, (k, cov, cov_expected)


def test_flicker_sum_sample_means_follow_the_exact_law() -> None:
    """The flicker pole sum's sample means: variance and lag covariances from each pole's closed form.

    Reference (from the Ornstein–Uhlenbeck autocovariance σ²e^{−|t|/τ}, not from the code's steps): pole j
    of variance σ_j² = B²·u_j, a_j = h/τ_j, has Var(mean) = 2σ_j²(a_j − 1 + e^{−a_j})/a_j² and
    Cov(lag k ≥ 1) = σ_j²((1 − e^{−a_j})/a_j)²e^{−(k−1)a_j}; the poles are independent, so the sum's
    moments are the sums. At h = 1 s the poles' within-sample parts (drawn as one residual normal, see
    processes.py) are 6.8 % of the variance: a residual left out, or two poles given the same innovation,
    moves the variance by more than 6 % against a 4·SE bound of 2.5 % (50,000 instances).
    """
    n, b, dt = 50000, 1.0, 1.0
    means = ErrorModel(_keys(n, 11), {"bias_instability": b}).advance(4, dt)
    design = flicker_design(1.0, 1000.0)
    sigma2 = b**2 * design.unit_variances
    a = dt / design.correlation_times
    var_expected = float(np.sum(2.0 * sigma2 * (a - 1.0 + np.exp(-a)) / a**2))
    se = math.sqrt(2.0 / n)
    assert Z * se < 0.026
    assert means[:, 0].var() / var_expected == pytest.approx(1.0, abs=Z * se)
    for k in (1, 3):
        cov = float(np.mean(means[:, 0] * means[:, k]))
        cov_expected = float(np.sum(sigma2 * ((1.0 - np.exp(-a)) / a) ** 2 * np.exp(-(k - 1) * a)))
        cov_se = var_expected / math.sqrt(n)  # |Cov estimate| SE ≤ Var/√n for jointly normal pairs
        assert abs(cov - cov_expected) < Z * cov_se, (k, cov, cov_expected)


# ---------------------------------------------------------------------------------------------- turn-on


def test_turn_on_bias_new_draw_per_seed_same_device_otherwise() -> None:
    """Same device and seed: identical; new seed: an independent N(0, σ²) draw (20000 devices).

    Power: 4·SE of the std ratio is 2 %, of the correlation between seeds 0.028.
    """
    n, sigma = 20000, 0.01
    keys = _keys(n)
    first = ErrorModel(keys, {"turn_on_bias_stddev": sigma}, turn_on_seed=0).turn_on_bias
    again = ErrorModel(keys, {"turn_on_bias_stddev": sigma}, turn_on_seed=0).turn_on_bias
    other = ErrorModel(keys, {"turn_on_bias_stddev": sigma}, turn_on_seed=1).turn_on_bias
    np.testing.assert_array_equal(first, again)
    subset = ErrorModel(keys[[7, 4000, 19999]], {"turn_on_bias_stddev": sigma}, turn_on_seed=1).turn_on_bias
    np.testing.assert_array_equal(subset, other[[7, 4000, 19999]])  # batch does not matter
    assert np.all(first != other)
    se = 1.0 / math.sqrt(2.0 * n)
    assert abs(other.std() / sigma - 1.0) < Z * se
    assert abs(float(np.corrcoef(first, other)[0, 1])) < Z / math.sqrt(n)
    # The whole start is new: the random processes change with the seed too, the device's params do not.
    params = {"turn_on_bias_stddev": sigma, "bias_stddev": 1e-3, "rate_noise_density": 1e-3}
    a = ErrorModel(keys[:4], params, turn_on_seed=2).advance(10, 0.01)
    b = ErrorModel(keys[:4], params, turn_on_seed=3).advance(10, 0.01)
    assert not np.any(a == b)


# ---------------------------------------------------------------------------------------------- output stage


def test_quantization_on_the_lsb_grid_and_clipping_counted() -> None:
    rng = np.random.default_rng(1)
    lsb, full_scale = 0.0076 * math.pi / 180.0, 0.5
    x = rng.normal(0.0, 0.3, (3, 5000))
    out, saturated = clip_and_quantize(x, lsb, full_scale)
    codes = out / lsb
    np.testing.assert_allclose(codes, np.rint(codes), rtol=0.0, atol=1e-9)
    assert np.all(np.abs(out) <= full_scale)
    inside = np.abs(x) <= full_scale - lsb
    assert np.all(np.abs(out - x)[inside] <= 0.5 * lsb * (1.0 + 1e-12))
    np.testing.assert_array_equal(saturated, np.sum(np.abs(x) > full_scale, axis=1))
    plain, _ = clip_and_quantize(x, 0.0, full_scale)
    np.testing.assert_array_equal(plain, np.clip(x, -full_scale, full_scale))


def test_measure_applies_quantization_last() -> None:
    lsb = 1e-3
    model = ErrorModel(_keys(4), {"rate_noise_density": 1e-3, "quantization_step": lsb, "turn_on_bias_stddev": 1e-2})
    result = model.measure(np.full(200, 0.1), 0.01)
    codes = result.rate / lsb
    np.testing.assert_allclose(codes, np.rint(codes), rtol=0.0, atol=1e-9)


# ---------------------------------------------------------------------------------------------- invariance

_ALL_TERMS = {
    "rate_noise_density": 1e-3,
    "bias_instability": 2e-4,
    "rate_random_walk": 1e-5,
    "bias_stddev": 5e-4,
    "bias_correlation_time": 30.0,
    "turn_on_bias_stddev": 1e-3,
    "g_sensitivity_x": 1e-4,
    "g_sensitivity_z": -3e-4,
    "bias_temperature_coefficient": 1e-5,
    "scale_factor_temperature_coefficient": 5e-5,
}


def test_chunked_calls_equal_one_call_bit_for_bit() -> None:
    n, total, dt = 5, 1000, 0.002
    rng = np.random.default_rng(0)
    accel = rng.normal(0.0, 3.0, (n, total, 3))
    temp = 300.0 + rng.normal(0.0, 1.0, total)
    whole = ErrorModel(_keys(n), _ALL_TERMS).advance(total, dt, acceleration=accel, temperature=temp)
    chunked = ErrorModel(_keys(n), _ALL_TERMS)
    parts, start = [], 0
    for size in (1, 2, 97, 400, 500):
        parts.append(
            chunked.advance(
                size, dt, acceleration=accel[:, start : start + size], temperature=temp[start : start + size]
            )
        )
        start += size
    np.testing.assert_array_equal(np.concatenate(parts, axis=1), whole)


def test_instance_independent_of_its_batch() -> None:
    keys = _keys(50)
    big = ErrorModel(keys, _ALL_TERMS).advance(300, 0.01)
    small = ErrorModel(keys[[3, 41]], _ALL_TERMS).advance(300, 0.01)
    np.testing.assert_array_equal(small, big[[3, 41]])


# ---------------------------------------------------------------------------------------------- deterministic


def test_g_sensitivity_and_temperature_coefficients() -> None:
    params = {
        "g_sensitivity_x": 1e-4,
        "g_sensitivity_y": 2e-4,
        "g_sensitivity_z": -5e-4,
        "bias_temperature_coefficient": 3e-6,
        "scale_factor_temperature_coefficient": 40e-6,
        "reference_temperature": 298.15,
    }
    model = ErrorModel(_keys(2), params)
    accel = np.array([[1.0, 0.0, 9.80665], [0.0, -2.0, 0.0]])  # (T=2, 3)
    temp = np.array([308.15, 288.15])
    error = model.advance(2, 0.01, acceleration=accel, temperature=temp)
    expected = np.array([1e-4 * 1.0 - 5e-4 * 9.80665 + 3e-6 * 10.0, 2e-4 * -2.0 + 3e-6 * -10.0])
    np.testing.assert_allclose(error, np.broadcast_to(expected, (2, 2)), rtol=1e-12, atol=1e-15)
    measured = ErrorModel(_keys(2), params).measure(np.array([1.0, 1.0]), 0.01, temperature=temp).rate
    np.testing.assert_allclose(measured[0], [1.0 + 40e-6 * 10.0 + 3e-6 * 10.0, 1.0 - 40e-6 * 10.0 - 3e-6 * 10.0])


def test_resonator_parameters_follow_temperature() -> None:
    """Frequency and Q by their coefficients, mismatch by each instance's drawn differential coefficient.

    4000 instances: the drawn coefficients' std is checked to 4·SE = 4.5 %, enough to see a 10 % spread error.
    """
    thermal = ResonatorThermalModel(
        frequency_coefficient=-30e-6,
        quality_factor_coefficient=-2e-3,
        differential_frequency_coefficient=1e-6,
        differential_frequency_coefficient_spread=2e-6,
    )
    population = Population.draw("mass_spring", 4000, seed=9, fixed={"frequency_mismatch": 1e-4})
    d = differential_coefficients(population, thermal)
    assert abs(d.std() / 2e-6 - 1.0) < Z / math.sqrt(2 * 4000)
    assert abs(d.mean() - 1e-6) < Z * 2e-6 / math.sqrt(4000)
    hot = resonator_parameters_at(population, 298.15 + 20.0, thermal)
    base = population.parameters
    np.testing.assert_allclose(hot["frequency_mismatch"], 1e-4 + d * 20.0, rtol=1e-12)
    np.testing.assert_allclose(hot["drive_natural_frequency"], base["drive_natural_frequency"] * (1 - 600e-6))
    np.testing.assert_allclose(hot["sense_quality_factor"], base["sense_quality_factor"] * (1 - 0.04))
    ring = Population.draw("ring", 3, seed=9)
    hot_ring = resonator_parameters_at(ring, 298.15 + 10.0, thermal)
    ratio = 1.0 / np.sqrt(1.0 + hot_ring["mass_mismatch"])  # ω02/ω01
    np.testing.assert_allclose(ratio - 1.0, differential_coefficients(ring, thermal) * 10.0, rtol=1e-9)
    np.testing.assert_allclose(hot_ring["drive_damping_ratio"], ring.parameters["drive_damping_ratio"] / (1 - 0.02))


# ---------------------------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("rate_noise_density", -1e-3),
        ("bias_instability", -1.0),
        ("rate_random_walk", -1e-6),
        ("bias_stddev", -1.0),
        ("bias_correlation_time", 0.0),
        ("bias_correlation_time", -5.0),
        ("quantization_step", -1e-3),
    ],
)
def test_bad_parameters_are_rejected_by_name(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=rf"{name}.*{value}.*allowed range"):
        ErrorModel(_keys(2), {name: value})


def test_bad_inputs_are_rejected() -> None:
    model = ErrorModel(_keys(2), _ALL_TERMS)
    with pytest.raises(ValueError, match="acceleration has shape"):
        model.advance(5, 0.01, acceleration=np.zeros((4, 3)))
    with pytest.raises(ValueError, match="dt"):
        model.advance(5, 0.0)
    with pytest.raises(ValueError, match="unknown parameter"):
        ErrorModel(_keys(2), {"bias_instabilty": 1.0})
    with pytest.raises(ValueError, match="turn_on_seed"):
        ErrorModel(_keys(2), {}, turn_on_seed=-1)
