"""The Allan deviation of every preset, simulated through the whole part (physics, demodulator, error model).

What this proves: the IEEE 952 terms enter the resonator input-referred, held over each output sample, and
come out of the exact physics and the demodulator with the Allan deviation of the configured model, at two
output rates and two integration steps (decimation 1 and 4), so no statistic depends on either.

Reference, written here from the closed forms (not from gyro_sim's code): white N²/τ, flicker
(2 ln 2/π)·B² (the flat floor; the fitted pole sum is within ±0.01 % of it inside its 1 … 1000 s band),
rate random walk K²τ/3, first-order Gauss–Markov (σ²τc²/τ²)·(2τ/τc − 3 + 4e^{−τ/τc} − e^{−2τ/τc}). The
constant biases (turn-on, the physics' bias) have no Allan variance. Estimator: ``allantools.oadev``.

Set-up: each preset at its own bandwidth B, at output rates 2.5·B (integration steps of one and of five
per sample) and 5·B (one step per sample). The resonator and the demodulator act on the input-referred
error as a low-pass of unit gain whose Allan deficit is about 1.5·T/τ for its slowest time constant T
(resonator envelope or low-pass, ``settling_time``); the shortest τ is the first octave above 300·T
(deficit below 0.5 %), 4 octaves up. The thesis preset runs without its exponential drift (eq. 2.10,
unbounded). icm42688p runs without its LSB: its 0.061 °/s step exceeds the noise reaching the output, so
the rounding is not dithered and has no closed form (the LSB grid itself is tested in test_part.py and
test_error_model.py).

Bounds and power (as test_error_model_allan.py): R = 128 devices, each 64 × the largest τ long, octave
τ; the mean Allan variance over devices must lie within 4 standard errors of the reference at every τ (SE
from the spread over devices; two-sided 6e-5 per τ). A 5 % error in the deviation is 10.25 % in the
variance. The test asserts 4·SE ≤ 6 % at the three shorter τ (measured 1.7–4.6 %), where such an error
is ≥ 2.8 SE beyond the bound (caught with probability ≥ 99.7 %), and 4·SE ≤ 8 % at the longest
(measured 5.4–6.9 %; the Gauss–Markov and random-walk terms, dominant there, leave few degrees of
freedom per device), where it is ≥ 1.1 SE beyond the bound (caught with probability ≥ 87 %). With 64
devices the longest τ's 4·SE reached 10.6 % for one realisation. The long-τ terms also have their own
powered proof on longer records in test_error_model_allan.py; this test proves the wiring through the
physics at every rate and step.
"""

from __future__ import annotations

import dataclasses
import math

import allantools
import numpy as np
import pytest

from gyro_sim.device import load_device
from gyro_sim.device.build import build_part

DEVICES = 128
CLUSTERS = 64
OCTAVES = 4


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
@pytest.mark.parametrize(("rate_per_bandwidth", "decimation"), [(2.5, 1), (2.5, 5), (5.0, 1)])
def test_part_allan_deviation_is_the_configured_models(preset: str, rate_per_bandwidth: float, decimation: int) -> None:
    device = load_device(preset)
    output_rate = rate_per_bandwidth * device.demodulator_bandwidth
    if preset == "icm42688p":
        device = dataclasses.replace(device, error_parameters={**device.error_parameters, "quantization_step": 0.0})
    part = build_part(device, DEVICES, seed=5, output_rate=output_rate, decimation=decimation, exponential_drift=False)
    slowest = float(np.max(part.simulator.settling_time()))
    taus = 2.0 ** (math.ceil(math.log2(300.0 * slowest)) + np.arange(OCTAVES))
    samples = int(CLUSTERS * taus[-1] * output_rate)
    settle = int(20.0 * slowest * output_rate) + 1
    part.advance(settle, np.zeros(settle * decimation), outputs=("rate",))
    chunk = int(64 * output_rate)
    rates = []
    for start in range(0, samples, chunk):
        count = min(chunk, samples - start)
        out = part.advance(count, np.zeros(count * decimation), outputs=("rate",))
        assert out.rate is not None
        rates.append(out.rate[:, 0, :].copy())
    rate = np.concatenate(rates, axis=1)
    avar = np.empty((DEVICES, taus.size))
    for d in range(DEVICES):
        found, adev, _, _ = allantools.oadev(rate[d], rate=output_rate, data_type="freq", taus=taus)
        np.testing.assert_allclose(found, taus)
        avar[d] = adev**2
    expected = reference_avar(taus, device.error_parameters, device.drift_noise["rate_noise_density"])
    ratio = avar.mean(axis=0) / expected
    se = avar.std(axis=0, ddof=1) / np.sqrt(DEVICES) / expected
    power = np.where(np.arange(OCTAVES) < OCTAVES - 1, 0.06, 0.08)
    assert np.all(4.0 * se <= power), f"too few devices for the stated power: 4·SE = {4 * se}"
    assert np.all(np.abs(ratio - 1.0) <= 4.0 * se), f"{preset}: τ = {taus}\nratio = {ratio}\nSE = {se}"
