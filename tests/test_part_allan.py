"""The Allan deviation of every preset, simulated through the whole part (physics, demodulator, error model).

What this proves: the IEEE 952 terms enter the resonator input-referred, held over each output sample, and
come out of the exact physics and the demodulator with the Allan deviation of the configured model, at two
output rates and two integration steps (decimation 1 and 4), so no statistic depends on either.

Reference, written here from the closed forms (not from gyro_sim's code): white N²/τ, flicker
(2 ln 2/π)·B² (the flat floor; the fitted pole sum is within ±0.01 % of it inside its 1 … 1000 s band),
rate random walk K²τ/3, first-order Gauss–Markov (σ²τc²/τ²)·(2τ/τc − 3 + 4e^{−τ/τc} − e^{−2τ/τc}). The
constant biases (turn-on, the physics' bias) have no Allan variance. Estimator: ``allantools.oadev``.

Set-up: the demodulator bandwidth is 5 Hz and τ ≥ 4 s, so the resonator and the 2nd-order low-pass act
on the error as unity gain (their Allan correction is below 2·10⁻⁴ there); output rates 20 and 50 Hz. The
thesis preset runs without its exponential drift (eq. 2.10, unbounded). icm42688p runs without its LSB:
its 0.061 °/s step exceeds the noise reaching the output, so the rounding is not dithered and has no closed
form (the LSB grid itself is tested in test_error_model.py).

Bounds and power (as test_error_model_allan.py): R = 96 devices, each 64 × the largest τ long, octave τ
4 … 128 s; the mean Allan variance over devices must lie within 4 standard errors of the reference at
every τ (SE from the spread over devices; two-sided 6e-5 per τ). A 5 % error in the deviation is 10.25 %
in the variance; the test asserts 4·SE ≤ 7.3 % at every τ, so such an error lies ≥ 1.6 SE beyond the bound at
the longest τ and ≥ 10 SE at the shortest: caught with probability ≥ 95 % at 128 s and ~1 below.
"""

from __future__ import annotations

import math

import allantools
import numpy as np
import pytest

from gyro_sim.device import load_device
from gyro_sim.device.build import build_part

DEVICES = 96
CLUSTERS = 64
TAUS = 4.0 * 2.0 ** np.arange(6)  # s
BANDWIDTH = 5.0  # Hz


def reference_avar(tau: np.ndarray, terms: dict[str, float], white: float) -> np.ndarray:
    """The configured model's Allan variance [(rad/s)²], from the closed forms of IEEE 952 Annex C."""
    x = tau / terms["bias_correlation_time"]
    gauss_markov = terms["bias_stddev"] ** 2 / x**2 * (2.0 * x - 3.0 + 4.0 * np.exp(-x) - np.exp(-2.0 * x))
    return (
        white**2 / tau
        + 2.0 * math.log(2.0) / math.pi * terms["bias_instability"] ** 2
        + terms["rate_random_walk"] ** 2 * tau / 3.0
        + gauss_markov
    )


@pytest.mark.parametrize("preset", ["thesis", "adis16495", "icm42688p", "crh03"])
@pytest.mark.parametrize(("output_rate", "decimation"), [(20.0, 1), (20.0, 4), (50.0, 1)])
def test_part_allan_deviation_is_the_configured_models(preset: str, output_rate: float, decimation: int) -> None:
    device = load_device(preset)
    errors = dict(device.error_parameters, quantization_step=0.0) if preset == "icm42688p" else device.error_parameters
    import dataclasses

    device = dataclasses.replace(device, error_parameters=errors, demodulator_bandwidth=BANDWIDTH)
    part = build_part(device, DEVICES, seed=5, output_rate=output_rate, decimation=decimation, exponential_drift=False)
    samples = int(CLUSTERS * TAUS[-1] * output_rate)
    settle = int(20.0 * output_rate)  # 20 s: far beyond the 5 Hz filter's and the envelope's time constants
    part.advance(settle, np.zeros(settle * decimation), outputs=("rate",))
    chunk = int(512 * output_rate)
    rates = []
    for start in range(0, samples, chunk):
        count = min(chunk, samples - start)
        out = part.advance(count, np.zeros(count * decimation), outputs=("rate",))
        assert out.rate is not None
        rates.append(out.rate[:, 0, :])
    rate = np.concatenate(rates, axis=1)
    avar = np.empty((DEVICES, TAUS.size))
    for d in range(DEVICES):
        taus, adev, _, _ = allantools.oadev(rate[d], rate=output_rate, data_type="freq", taus=TAUS)
        np.testing.assert_allclose(taus, TAUS)
        avar[d] = adev**2
    expected = reference_avar(TAUS, errors, device.drift_noise["rate_noise_density"])
    ratio = avar.mean(axis=0) / expected
    se = avar.std(axis=0, ddof=1) / np.sqrt(DEVICES) / expected
    assert np.all(4.0 * se <= 0.073), f"too few devices for the stated power: 4·SE = {4 * se}"
    assert np.all(np.abs(ratio - 1.0) <= 4.0 * se), f"{preset}: τ = {TAUS}\nratio = {ratio}\nSE = {se}"
