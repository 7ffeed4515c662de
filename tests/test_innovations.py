"""The stochastic error terms in innovations form: the joint law of the samples, the kernel's copy, limits.

The reference law is written here from the continuous-time autocovariances, not from the code's
state-space matrices: a sample is the mean of the error over its interval I_k = [t_k, t_k + h_k), so

* Gauss–Markov (σ² e^{−|t−s|/τ}, stationary): Var = 2σ²(a − 1 + e^{−a})/a², a = h_k/τ; for k < l
  Cov = σ²τ²(1 − e^{−h_k/τ})(1 − e^{−h_l/τ})e^{−(t_l − t_k − h_k)/τ}/(h_k h_l);
* rate random walk from 0 (K² min(t, s)): Var = K²(t_k + h_k/3); for k < l Cov = K²(t_k + h_k/2);
* white (N² δ(t − s)): Var = N²/h_k.

Statistical bounds are 4 standard errors (Var of a covariance estimate of jointly normal samples is
(C_kk C_ll + C_kl²)/n), 36 entries per check, two checks: a false alarm of about 5e-3 per run.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gyro_sim.core.errors import ErrorModel
from gyro_sim.core.errors.innovations import InnovationsFilter
from gyro_sim.core.part import GyroPart, draw_part_population
from gyro_sim.core.population import instance_keys
from gyro_sim.device import load_device
from gyro_sim.device.build import build_part

Z = 4.0
SIGMA, TAU, WALK, WHITE = 1.0, 0.5, 1.0, 0.7  # rad/s, s, rad/s/√s, rad/s/√Hz: comparable shares below
MORE_WHITE = 1.4  # rad/s/√Hz: instances of the same filter group with twice the white noise
LENGTHS = (0.5, 0.5, 0.5, 0.5, 0.2, 0.2, 0.2, 0.2)  # s: the sample length changes after the fourth


def _reference(lengths: tuple[float, ...], white: float = WHITE) -> np.ndarray:
    starts = np.concatenate([[0.0], np.cumsum(lengths)])
    count = len(lengths)
    cov = np.zeros((count, count))
    for k in range(count):
        for m in range(k, count):
            hk, hm = lengths[k], lengths[m]
            if k == m:
                a = hk / TAU
                gm = 2.0 * SIGMA**2 * (a - 1.0 + math.exp(-a)) / a**2
                cov[k, k] = gm + WALK**2 * (starts[k] + hk / 3.0) + white**2 / hk
            else:
                gap = starts[m] - starts[k + 1]
                gm = (
                    SIGMA**2
                    * TAU**2
                    * (1.0 - math.exp(-hk / TAU))
                    * (1.0 - math.exp(-hm / TAU))
                    * math.exp(-gap / TAU)
                    / (hk * hm)
                )
                cov[k, m] = cov[m, k] = gm + WALK**2 * (starts[k] + hk / 2.0)
    return cov


def test_samples_have_the_exact_joint_law_from_power_on_through_a_change_of_sample_length() -> None:
    """Gauss–Markov bias, random walk and white noise together, 200,000 instances, 8 samples from power-on.

    The transient is where an innovations form goes wrong: the walk starts at 0 (its variance grows from
    K²h/3), the gains move with P_k, and the sample length changes. Power (computed by changing the model
    in a scratch run): leaving out the cross-covariance of the state noise with the sample's own noise puts
    an entry 102 SE off; starting from the settled gains (P_0 = P_∞) 157 SE; the bound is 4 SE.

    Another 200,000 instances in the same filter have twice the white noise (MORE_WHITE): they share the
    group's recursion (its N is the smaller one) and draw the rest as extra white noise, so they must have
    the joint law with MORE_WHITE. Without the extra noise their variances would be (1.4² − 0.7²)/h short,
    over 100 SE at every sample.
    """
    n = 200_000
    keys = instance_keys(11, np.arange(2 * n), "noise")
    white = np.repeat([WHITE, MORE_WHITE], n)
    noise_filter = InnovationsFilter(
        keys, np.full((2 * n, 1), SIGMA), np.full((2 * n, 1), TAU), np.full(2 * n, WALK), white
    )
    assert noise_filter.groups == 1
    samples = np.zeros((2 * n, len(LENGTHS)))
    for k, h in enumerate(LENGTHS):
        column = np.zeros((2 * n, 1))
        noise_filter.advance(k, 1, h, column)
        samples[:, k] = column[:, 0]
    for part, level in ((samples[:n], WHITE), (samples[n:], MORE_WHITE)):
        reference = _reference(LENGTHS, level)
        estimate = part.T @ part / n
        se = np.sqrt((np.outer(np.diag(reference), np.diag(reference)) + reference**2) / n)
        assert np.all(np.abs(estimate - reference) < Z * se), (level, np.round((estimate - reference) / se, 1))
        assert np.all(np.abs(part.mean(axis=0)) < Z * np.sqrt(np.diag(reference) / n))


def _no_deterministic_terms(device: str) -> dict[str, float]:
    parameters = dict(load_device(device).error_parameters)
    for name in parameters:
        if name.startswith(("turn_on", "g_sensitivity", "bias_temperature", "scale_factor_temp", "quantization")):
            parameters[name] = 0.0
    return parameters


@pytest.mark.parametrize(
    ("axes", "band_high", "groups"), [("z", 1000.0, 1), ("xyz", 1000.0, 1), ("z", 1e5, 1), ("xyz", 1000.0, 2)]
)
def test_the_kernel_draws_what_the_error_model_draws(axes: str, band_high: float, groups: int) -> None:
    """The stepping kernel's copy of the filter (part felt rate at zero input) against ErrorModel.advance
    with the same keys and N, in calls of 300 and 400 samples: one group (12 states, the kernel's unrolled
    code; 16 with the band to 1e5 s, its loop) or two (a Gauss–Markov σ per instance, the loop). Then the
    population's N doubles at run time for some instances (z: 3 of the 6, in one block of eight; xyz: the
    first block of the 18 resonators' three): one normal pair per sample in a block with such an instance
    (the extra white noise beyond the group's N), one normal per sample in the others.

    Both run the same recursion in the same order, so they agree to rounding (a defect in either copy,
    a wrong state, gain, normal or sample index, is of the size of the samples themselves).
    """
    device = load_device("adis16495")
    parameters = dict(
        _no_deterministic_terms("adis16495"), bias_stddev=2e-4, bias_correlation_time=0.05, flicker_band_high=band_high
    )
    part = build_part(dataclasses.replace(device, error_parameters=parameters), 6, seed=5, axes=axes)
    count = part.population.count
    if groups == 2:  # the same resonators, a Gauss–Markov σ of 2e-4 or 4e-4 rad/s
        parameters["bias_stddev"] = np.where(np.arange(count) % 2 == 0, 2e-4, 4e-4)
        part = GyroPart(part.population, axes=axes, error_parameters=parameters, output_rate=part.output_rate)
    white = part.simulator.drift_noise["rate_noise_density"].copy()
    model = ErrorModel(part.population.noise_keys, dict(parameters, rate_noise_density=white))
    h = 1.0 / part.output_rate
    rate = np.zeros((3, 300)) if axes == "xyz" else np.zeros(300)
    felt = part.advance(300, rate, outputs=("felt_rate",)).felt_rate
    assert felt is not None
    expected = model.advance(300, h)
    np.testing.assert_allclose(felt.reshape(count, -1), expected, rtol=0.0, atol=1e-12 * np.abs(expected).max())
    noise_filter = part.simulator.rate_noise_filter
    assert noise_filter is not None and noise_filter.groups == groups
    assert noise_filter.states == (12 if band_high == 1000.0 else 16)

    boosted = np.arange(count) < min(8, count // 2)  # z: 3 of the 6 in one block; xyz: the first of three
    changed = np.where(boosted, 2.0 * white, white)
    part.simulator.update_drift_noise({"rate_noise_density": changed})
    model.noise_filter.set_white_noise(changed)
    assert np.all((model.noise_filter.extra_white(h) > 0.0) == boosted)
    rate = np.zeros((3, 400)) if axes == "xyz" else np.zeros(400)
    felt = part.advance(400, rate, outputs=("felt_rate",)).felt_rate
    assert felt is not None
    expected = model.advance(400, h)
    assert part.simulator.rate_noise_filter.groups == groups  # N splits no group
    np.testing.assert_allclose(felt.reshape(count, -1), expected, rtol=0.0, atol=1e-12 * np.abs(expected).max())
    # The doubled N shows: those instances' sample variance is about (2N)²/h plus the slower terms.
    late = expected[:, 100:]
    assert np.var(late[boosted]) > 3.0 * np.var(late[~boosted])


def test_a_flicker_band_wider_than_the_kernel_carries_is_refused_with_its_size() -> None:
    """24 filter states in the kernel: a band of 1e-3 … 1e8 s has 27 poles and is refused by name."""
    parameters = {"bias_instability": 1e-5, "flicker_band_low": 1e-3, "flicker_band_high": 1e8}
    population = draw_part_population("mass_spring", 2, seed=1)
    with pytest.raises(ValueError, match=r"noise filter has \d+ states; the kernel carries at most 24"):
        GyroPart(population, error_parameters=parameters)
