"""The virtual test bench (gyro_uq.characterize): Allan extraction, round trips, raw nonlinearity, bad input.

Proofs are independent of the code under test: synthetic series from plain numpy, allantools, the
closed forms of docs/models.md §6 (gyro_sim.core.closed_forms), the configured device values.
"""

from __future__ import annotations

import dataclasses
import math

import allantools
import numpy as np
import pytest
import scipy.signal

from gyro_sim.core import allan_model, closed_forms
from gyro_sim.core.demodulation import rate_response
from gyro_sim.core.rate_profiles import ConstantRate, SinusoidalRate
from gyro_uq.characterize.allan_deviation import FIT_TAU_MIN, fit_noise_terms, run_allan
from gyro_uq.characterize.bandwidth import run_bandwidth
from gyro_uq.characterize.cli import main
from gyro_uq.characterize.device_under_test import DeviceUnderTest, load_bench_device
from gyro_uq.characterize.figures import Figure, summarize
from gyro_uq.characterize.runner import QUICK, characterize, write_outputs
from gyro_uq.characterize.scale_factor import run_scale_factor
from gyro_uq.stats.allan import octave_taus, overlapping_allan_deviation

PRESETS = ("thesis", "adis16495", "icm42688p", "crh03")


def _bench_device(name: str):
    device = load_bench_device(name)
    if name == "icm42688p":
        # Its output noise at rest is 0.3 LSB rms (the preset's resonator rolls the noise off well below its
        # 100 Hz low-pass), so rounding to the 0.061 °/s LSB is not dithered and N̂ per device lies anywhere from
        # 30 % low to 50 % high with its bias's place in the LSB; the closed-form quantization line does not
        # hold there. test_icm42688p_rounding_is_not_dithered checks that; the N round trip runs without the LSB.
        device = dataclasses.replace(device, error_parameters={**device.error_parameters, "quantization_step": 0.0})
    return device


def test_icm42688p_rounding_is_not_dithered() -> None:
    """Why the ICM-42688-P round trip runs with its quantization off, checked rather than claimed.

    The preset's LSB is right: 16-bit registers at ±2000 dps, 2000/32768 °/s (16.384 LSB/(°/s)), rounded
    after the digital low-pass as in the part. The closed forms (gyro_sim.core.allan_model) add
    (q²/12)·τ0/τ to N²/τ, which holds when the noise dithers the rounding (>= about 1 LSB rms per sample);
    it predicts N 1.8 % high. Here the noise at rest is below 0.5 LSB rms (0.26–0.30 measured), and the
    measured N of 4 devices (60 s, τ = 1 s: σ about 4 % each) departs from the prediction by more than
    15 % for at least one (29–51 % in a 300 s run). If the preset's noise comes to dither the LSB, this test
    fails: then run the round trip with the LSB on and compare with the closed form.
    """
    device = load_bench_device("icm42688p")
    lsb = device.error_parameters["quantization_step"]
    without_lsb = dataclasses.replace(device, error_parameters={**device.error_parameters, "quantization_step": 0.0})
    at_rest = DeviceUnderTest(without_lsb, devices=4, seed=3).run(ConstantRate(0.0), 2.0).rate
    assert np.max(np.std(at_rest, axis=1)) < 0.5 * lsb
    allan = run_allan(DeviceUnderTest(device, devices=4, seed=3), 60.0, 20.0)
    density = device.drift_noise["rate_noise_density"]
    predicted = math.sqrt(
        allan_model.white_rate_avar(1.0, density)
        + allan_model.rate_quantization_avar(1.0, lsb, 1.0 / device.output_rate)
    )
    assert predicted / density - 1.0 == pytest.approx(0.018, abs=0.002)
    assert np.max(np.abs(allan.angle_random_walk.value / predicted - 1.0)) > 0.15


def _flicker_white_and_random_walk(rng, series: int, samples: int, fs: float, n: float, b: float, k: float):
    """White rate noise N, flicker B and rate random walk K with numpy alone (independent of the emulator).

    Flicker: 15 first-order Gauss–Markov processes with correlation times 2 per decade from 0.01 s to 1e5 s,
    each of variance B²·Δ/π (Δ = ln 10/2 their log spacing), so that the sum's PSD is B²/(2π|f|) between
    the ends (by the GM terms' closed form the Allan floor 0.664·B is within 1 % from 1 s to 1e4 s, and 7 % low at
    0.1 s, where the white term is 8 times the floor).
    """
    rate = n * math.sqrt(fs) * rng.standard_normal((series, samples))
    rate += np.cumsum(k / math.sqrt(fs) * rng.standard_normal((series, samples)), axis=1)
    spacing = math.log(10.0) / 2.0
    sigma = b * math.sqrt(spacing / math.pi)
    for correlation_time in np.logspace(-2, 5, 15):
        a = math.exp(-1.0 / (fs * correlation_time))
        drive = sigma * math.sqrt(1.0 - a * a) * rng.standard_normal((series, samples))
        drive[:, 0] = sigma * rng.standard_normal(series)  # stationary start
        rate += scipy.signal.lfilter([1.0], [1.0, -a], drive, axis=1)
    return rate


# White meets the floor at 0.8 s, the floor meets the random walk at 12 s; a 20-minute record reaches 400 s.
DEG = math.pi / 180.0
DESIGNED_N, DESIGNED_B, DESIGNED_K = 0.1 * DEG / 60.0, 10.0 * DEG / 3600.0, 200.0 * DEG / 3600.0 / 60.0


def test_allan_terms_of_a_synthetic_series_with_known_n_b_and_k() -> None:
    """N, B and K fitted to numpy series of known terms within 3 %, 10 %, 10 %; the deviation equals allantools'.

    32 series of 20 min at 100 Hz. Power (scatter of 128 series of this design): per series N̂ 3 %, B̂ 5 %,
    K̂ 16 % (1σ); the mean of 32 has σ 0.6 %, 1 % and 2.8 %, so the bounds are >= 3.5σ from the truth
    while the 25 % low K of the old designed-device test, or a B or K off by 15 %, is caught. K is
    checked as √(mean K̂²): K̂² is linear in the data (the fit is unbiased in it: 0.98 ± 0.03 over 128
    series) while the mean of √ is pulled low by the per-series scatter (Jensen, about −1.3 % here).
    """
    rng = np.random.default_rng(20261215)
    fs = 100.0
    rate = _flicker_white_and_random_walk(rng, 32, 120_000, fs, DESIGNED_N, DESIGNED_B, DESIGNED_K)
    taus = octave_taus(rate.shape[1], fs, points_per_octave=2)
    taus = taus[taus >= FIT_TAU_MIN]
    adev = overlapping_allan_deviation(rate, fs, taus).adev
    readings = np.array([[term[0] for term in fit_noise_terms(taus, a**2, rate.shape[1], fs)[1]] for a in adev])
    assert np.mean(readings[:, 0]) == pytest.approx(DESIGNED_N, rel=0.03)
    assert np.mean(readings[:, 1]) == pytest.approx(DESIGNED_B, rel=0.10)
    assert math.sqrt(np.mean(readings[:, 2] ** 2)) == pytest.approx(DESIGNED_K, rel=0.10)
    reference = allantools.oadev(rate[0], rate=fs, data_type="freq", taus=taus)
    np.testing.assert_allclose(adev[0], reference[1], rtol=1e-9)


@pytest.mark.parametrize("name", PRESETS)
def test_round_trip_of_each_preset(name: str) -> None:
    """Configure → characterise: N within 3 %, calibrated scale factor within 10 ppm of 1, bandwidth within 2 %.

    Power: 4 devices × 300 s; N̂ per device has σ ≈ 1.7 % at τ = 1 s (EDF ≈ 450), the mean ≈ 0.9 %, so
    3 % is > 3σ and a 5 % error is caught; the rate table (11 points, 5 s dwell) gives the mean scale factor
    to about 3 ppm (1σ). The bandwidth reference is rate_response (the model's documented response).
    """
    device = _bench_device(name)
    dut = DeviceUnderTest(device, devices=4, seed=3)
    allan = run_allan(dut, 300.0, 60.0)
    assert np.mean(allan.angle_random_walk.value) == pytest.approx(device.drift_noise["rate_noise_density"], rel=0.03)
    table = run_scale_factor(dut, 11, 5.0)
    assert abs(np.mean(table.calibrated.scale_factor) - 1.0) < 10e-6
    sweep = run_bandwidth(dut, 6)
    # Tighter than the 2 %: the sweep agrees with rate_response to <= 0.13 % (−3 dB) and 0.25 % (group
    # delay) on every preset, while the straight-line −3 dB reading (1.2 % low on crh03) and the old
    # rate_response without the held input's images (3 % low on crh03) are caught.
    np.testing.assert_allclose(sweep.bandwidth, sweep.model_bandwidth, rtol=0.005)
    np.testing.assert_allclose(sweep.group_delay, sweep.model_group_delay, rtol=0.02)


def test_ring_sine_response_equals_rate_response_with_the_rate_exact_within_steps() -> None:
    """Ring at its 200 Hz step, noise off: a pure sine's gain, fitted by least squares, equals rate_response.

    The simulator integrates a rate profile exactly within each 5 ms step, so a modulation at ν reaches the
    resonator at ν only. Power: at 42 Hz the image-summed gain of a held input (what rate_response modelled
    while the input was held at the step midpoints) is 3.8 % below the measured gain (0.7334 against 0.7625)
    and the baseband sinc² of hold and dump lower still; the bound is 1e-4 in gain and 1e-4 rad in phase.
    """
    device = load_bench_device("crh03")
    quiet = dataclasses.replace(
        device,
        drift_noise={**device.drift_noise, "rate_noise_density": 0.0},
        error_parameters={
            **device.error_parameters,
            "bias_stddev": 0.0,
            "bias_instability": 0.0,
            "rate_random_walk": 0.0,
            "turn_on_bias_stddev": 0.0,
        },
    )
    sim = DeviceUnderTest(quiet, devices=1, seed=3).simulator
    frequency = 42.0
    out = sim.advance(600, SinusoidalRate(1.0, frequency), outputs=("rate",))
    t, rate = out.time[200:], out.rate[0, 200:]  # after 1 s: the envelope and the low-pass have settled
    w = 2.0 * np.pi * frequency
    (a, b, _), *_ = np.linalg.lstsq(np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)]), rate, rcond=None)
    measured = complex(a, b)  # a·sin + b·cos = Im((a + ib)·e^{iwt})
    predicted = rate_response(sim.state_space, [frequency], sim.step, quiet.demodulator_bandwidth)[0, 0]
    assert abs(measured) == pytest.approx(abs(predicted), rel=1e-4)
    assert abs(np.angle(measured / predicted)) < 1e-4


def test_designed_device_resolves_n_b_and_k_and_a_misconfigured_spec_fails() -> None:
    """The emulator with the synthetic test's design: N, B, K each dominate a decade of a 20-minute record.

    N = 0.1 °/√h, B = 10 °/h, K = 200 °/h/√h at 1 kHz kept as 100 Hz block means (white meets the floor at
    0.8 s, the floor meets the random walk at 12 s). The old
    design (N 0.5 °/√h, K 30 °/h/√h) met the floor at 529 s, beyond the record's 400 s: there K̂ scatters by
    90 % per device and 38 % of the fits put K² at 0, so its 16-device mean (25 % low) was noise, not a bias
    of the fit. Power as in the synthetic test: with 32 devices the
    mean N̂, B̂ and √(mean K̂²) have σ 0.6 %, 1 % and 2.8 %; the bounds 3 %, 10 %, 10 % catch a 15 % error in
    B or K. A spec with N 20 % higher than configured must come out "fail".
    """
    base = load_bench_device("thesis")
    device = dataclasses.replace(
        base,
        # The flicker band spans the fit's τ (0.1 s to 400 s) with a decade to spare each side: with the default
        # 1 s lower end the floor is 0.68 of 0.664·B at 0.1 s, which the flat-floor fit pays for in N (−2.7 %).
        error_parameters={
            **base.error_parameters,
            "bias_instability": DESIGNED_B,
            "rate_random_walk": DESIGNED_K,
            "flicker_band_low": 0.01,
            "flicker_band_high": 1e4,
        },
        drift_noise={**base.drift_noise, "rate_noise_density": DESIGNED_N},
        output_rate=1000.0,
        demodulator_bandwidth=20.0,
    )
    allan = run_allan(DeviceUnderTest(device, devices=32, seed=5), 1200.0)
    n = allan.angle_random_walk
    assert np.mean(n.value) == pytest.approx(DESIGNED_N, rel=0.03)
    assert np.mean(allan.bias_instability.value) == pytest.approx(DESIGNED_B, rel=0.10)
    assert math.sqrt(np.mean(allan.rate_random_walk.value**2)) == pytest.approx(DESIGNED_K, rel=0.10)
    good = summarize(Figure("n", "N", "rad/√s", 1.0, DESIGNED_N, n.value, n.half_width, 0.03))
    wrong = summarize(Figure("n", "N", "rad/√s", 1.0, 1.2 * DESIGNED_N, n.value, n.half_width, 0.03))
    assert good.status == "pass" and wrong.status == "fail"


def test_raw_channel_nonlinearity_matches_the_back_action_closed_form() -> None:
    """Thesis device: raw output ∝ matched ratio × drive amplitude (docs/models.md §6.1, §6.4).

    The closed-form raw rate at each table rate Ω is Ω·[ratio(Ω)/(Ω·ratio'(0))]·[amplitude(Ω)/amplitude(0)];
    its best-fit-line nonlinearity (numpy polyfit here) is about 4.2 % FS at ±95 % of ±2000 °/s. The
    measured one must agree within 2 % of itself (noise: < 0.1 %); neglecting back-action predicts ~0.
    """
    device = load_bench_device("thesis")
    dut = DeviceUnderTest(device, devices=2, seed=1)
    table = run_scale_factor(dut, 11, 2.0)
    p = dut.population.parameters
    q, w = p["drive_quality_factor"][0], p["drive_natural_frequency"][0]
    rates = table.input_rate
    slope0 = closed_forms.matched_ratio_mass_spring(1e-6, q, w) / 1e-6
    raw = closed_forms.matched_ratio_mass_spring(rates, q, w) / slope0 * np.sign(rates)
    raw = raw * closed_forms.drive_amplitude(1.0, q, w, rates) / closed_forms.drive_amplitude(1.0, q, w, 0.0)
    line = np.polyfit(rates, raw, 1)
    predicted = np.max(np.abs(raw - np.polyval(line, rates))) / (abs(line[0]) * np.max(rates)) * 1e6
    assert predicted > 1e4
    np.testing.assert_allclose(table.raw.nonlinearity_ppm, predicted, rtol=0.02)


TINY = dataclasses.replace(
    QUICK,
    allan_duration=60.0,
    tau_max=10.0,
    table_points=5,
    table_dwell=1.0,
    sweep_points=5,
    bias_duration=20.0,
    turn_on_starts=3,
    turn_on_duration=2.0,
    tumble_dwell=2.0,
    temperature_dwell=1.0,
    cross_axis_dwell=1.0,
)


def test_outputs_are_reproducible_bit_for_bit(tmp_path) -> None:
    """Two runs with one seed write identical datasheet.md, datasheet.json and imu.yaml; another seed differs.

    The plots are drawn for the first run only (they are not compared; drawing them is most of a short run).
    """
    device = load_bench_device("adis16495")
    for run, seed in (("a", 7), ("b", 7), ("c", 8)):
        write_outputs(characterize(device, 2, seed, TINY), tmp_path / run, plots=run == "a")
    for name in ("datasheet.md", "datasheet.json", "imu.yaml"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert (tmp_path / "a" / "datasheet.json").read_bytes() != (tmp_path / "c" / "datasheet.json").read_bytes()
    text = (tmp_path / "a" / "imu.yaml").read_text()
    for key in ("gyroscope_noise_density", "gyroscope_random_walk", "update_rate", "rostopic"):
        assert key in text
    assert (tmp_path / "a" / "allan_deviation.png").stat().st_size > 0


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--device", "no_such_part"], ["no_such_part", "thesis"]),
        (["--device", "thesis", "--allan-duration", "20", "--tau-max", "10"], ["too short", ">= 30"]),
        (["--device", "thesis", "--tau-max", "1"], ["3 s"]),
        (["--device", "thesis", "--live", "--devices", "2"], ["--devices 2", "allowed: 1"]),
        (["--device", "thesis", "--live", "--seed", "3"], ["--seed", "seed parameter"]),
        (["--device", "thesis", "--namespace", "gyro"], ["--namespace", "--live"]),
    ],
)
def test_bad_input_exits_2_naming_what_is_wrong(argv, words, capsys, tmp_path) -> None:
    assert main([*argv, "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    for word in words:
        assert word in err
