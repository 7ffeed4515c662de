"""Proofs 5-7: noise density independent of step and output rate, seeds, and bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.signal
import scipy.stats

from gyro_sim.core.demodulation import peak_pick, rate_response
from gyro_sim.core.parameters import MassSpringParameters, RingParameters, ring_from_geometry
from gyro_sim.core.population import Population, Uncertainty, unit_samples
from gyro_sim.core.random_streams import standard_normals
from gyro_sim.core.rate_profiles import ConstantRate, SampledRate, ThesisRamp, profile_from_mapping
from gyro_sim.core.reference import rk4_fixed_step
from gyro_sim.core.resonators import mass_spring_state_space, ring_state_space
from gyro_sim.core.simulator import GyroSimulator

DENSITY = 0.002  # (rad/s)/√Hz
BAND = (0.5, 3.0)  # Hz: well inside every configuration's bandwidth and below every Nyquist frequency


def _noise_density(output_rate: float, decimation: int, instances: int = 64, seconds: float = 8.0):
    """Estimated white-noise density of the calibrated rate error in BAND, and its relative std error."""
    population = Population.draw(
        "mass_spring", instances, seed=11, fixed={"drift_coefficient": 0.0, "rate_noise_density": DENSITY}
    )
    sim = GyroSimulator(population, output_rate=output_rate, decimation=decimation)
    sim.advance(round(0.5 * output_rate), ConstantRate(1.0))
    out = sim.advance(round(seconds * output_rate), ConstantRate(1.0))
    error = out.rate - 1.0
    segment = round(2.0 * output_rate)
    f, psd = scipy.signal.welch(error, fs=output_rate, nperseg=segment, axis=-1)  # one-sided
    band = (f >= BAND[0]) & (f <= BAND[1])
    hold = 1.0 / output_rate  # the noise is held over the output period
    gain = np.abs(rate_response(sim.state_space, f[band], sim.step, sim.demodulator_bandwidth, hold=hold)) ** 2
    # One-sided density 2σ2² for white noise of two-sided intensity σ2² (DriftNoiseParameters).
    density = np.sqrt(np.mean(psd[:, band] / gain) / 2.0)
    # Welch with 50 % overlap: about 2·seconds/segment_length independent averages per bin; the bins
    # and instances are independent. The relative std error of a mean of chi-square(2·K)/(2·K) is 1/√K.
    averages = instances * band.sum() * (seconds / (segment / output_rate)) * 1.9
    return density, 0.5 / math.sqrt(averages)


def test_output_noise_density_does_not_depend_on_step_or_output_rate() -> None:
    reference, sigma = _noise_density(1000.0, 1)
    halved_step, sigma_h = _noise_density(1000.0, 2)
    doubled_rate, sigma_d = _noise_density(2000.0, 1)
    # At carrier resolution too: noise drawn every 2.4 µs step would reach twice the drive frequency and
    # raise the density by about 18 % (DriftNoiseParameters).
    carrier_steps, sigma_c = _noise_density(1000.0, GyroSimulator.carrier_decimation(164536.0, 1000.0, 16))
    estimates = ((reference, sigma), (halved_step, sigma_h), (doubled_rate, sigma_d), (carrier_steps, sigma_c))
    # Each estimate against the specified density, and against the reference; 4 standard errors is a
    # 99.99 % two-sided bound for these near-Gaussian averages.
    for estimate, s in estimates:
        assert abs(estimate / DENSITY - 1) < 4 * s + 0.01
    for estimate, s in estimates[1:]:
        assert abs(estimate / reference - 1) < 4 * math.hypot(sigma, s)
    assert sigma < 0.01  # the test has the power to see a 4 % error


def test_counter_based_normals_are_standard_normal_and_independent() -> None:
    keys = Population.draw("mass_spring", 64, seed=5).noise_keys
    z = standard_normals(keys, 0, 4096)
    assert scipy.stats.kstest(z.ravel(), "norm").pvalue > 1e-3
    assert abs(np.corrcoef(z[:, :-1].ravel(), z[:, 1:].ravel())[0, 1]) < 0.01  # along time
    assert abs(np.corrcoef(z[:-1].ravel(), z[1:].ravel())[0, 1]) < 0.01  # across instances
    np.testing.assert_array_equal(standard_normals(keys[5:6], 100, 10), z[5:6, 100:110])


def _run(count: int, seed: int = 3) -> tuple[Population, np.ndarray]:
    population = Population.draw(
        "mass_spring",
        count,
        seed=seed,
        uncertainties=[
            Uncertainty("frequency_mismatch", 1e-4, 1e-4),
            Uncertainty("sense_quality_factor", 1000.0, 100.0),
            Uncertainty("rate_bias", 0.0, 0.01),
        ],
        fixed={"drift_coefficient": 0.0245, "drift_exponent": 1.0},
    )
    sim = GyroSimulator(population, output_rate=1000.0)
    out = sim.advance(100, ThesisRamp())
    return population, np.stack([out.rate, out.raw_rate, out.quadrature])


def test_same_seed_reproduces_bit_for_bit() -> None:
    _, first = _run(16)
    _, second = _run(16)
    np.testing.assert_array_equal(first, second)
    _, other = _run(16, seed=4)
    assert not np.array_equal(first, other)


def test_instance_is_identical_in_batches_of_10_and_1000() -> None:
    small, small_out = _run(10)
    large, large_out = _run(1000)
    for name, values in small.parameters.items():
        np.testing.assert_array_equal(values, large.parameters[name][:10], err_msg=name)
    np.testing.assert_array_equal(small.noise_keys, large.noise_keys[:10])
    np.testing.assert_array_equal(small_out, large_out[:, :10])
    np.testing.assert_array_equal(unit_samples(3, [7], 3)[0], unit_samples(3, np.arange(20), 3)[7])


def test_chunking_a_run_changes_no_bit() -> None:
    population = Population.draw("ring", 4, seed=1, uncertainties=[Uncertainty("mass_mismatch", 1e-4, 1e-4)])
    whole = GyroSimulator(population, output_rate=1000.0).advance(60, ThesisRamp())
    sim = GyroSimulator(population, output_rate=1000.0)
    parts = [sim.advance(n, ThesisRamp()) for n in (7, 33, 20)]
    np.testing.assert_array_equal(whole.rate, np.concatenate([p.rate for p in parts], axis=1))


def test_spreads_draw_the_requested_distribution() -> None:
    population = Population.draw(
        "mass_spring", 4000, seed=2, uncertainties=[Uncertainty("frequency_mismatch", 1e-4, 2e-5)]
    )
    values = population.parameters["frequency_mismatch"]
    assert values.mean() == pytest.approx(1e-4, rel=0.01)
    assert values.std() == pytest.approx(2e-5, rel=0.05)
    q = Population.draw("mass_spring", 4000, seed=2, uncertainties=[Uncertainty("sense_quality_factor", 1.0, 5.0)])
    assert np.all(q.parameters["sense_quality_factor"] > 0.5)  # truncated to the allowed range


@pytest.mark.parametrize(
    ("values", "name", "value_text"),
    [
        ({"mass": -1.0}, "mass", "-1.0"),
        ({"mass": 0.0}, "mass", "0.0"),
        ({"drive_natural_frequency": 0.0}, "drive_natural_frequency", "0.0"),
        ({"drive_quality_factor": 0.0}, "drive_quality_factor", "0.0"),
        ({"sense_quality_factor": -5.0}, "sense_quality_factor", "-5.0"),
        ({"mass": float("nan")}, "mass", "nan"),
        ({"drive_force_amplitude": float("inf")}, "drive_force_amplitude", "inf"),
        ({"frequency_mismatch": 0.7}, "frequency_mismatch", "0.7"),
    ],
)
def test_bad_mass_spring_parameter_names_value_and_range(values: dict, name: str, value_text: str) -> None:
    with pytest.raises(ValueError, match=name) as error:
        MassSpringParameters(**values)
    assert value_text in str(error.value)
    assert "allowed" in str(error.value)
    with pytest.raises(ValueError, match=name):
        mass_spring_state_space(**values)


@pytest.mark.parametrize(
    ("values", "name"),
    [
        ({"drive_damping_ratio": 1.5}, "drive_damping_ratio"),
        ({"sense_damping_ratio": 0.0}, "sense_damping_ratio"),
        ({"mass_mismatch": -0.9}, "mass_mismatch"),
        ({"natural_frequency": -1.0}, "natural_frequency"),
        ({"modal_mass": float("nan")}, "modal_mass"),
        ({"principal_axis_angle": 2.0}, "principal_axis_angle"),
    ],
)
def test_bad_ring_parameter_names_value_and_range(values: dict, name: str) -> None:
    with pytest.raises(ValueError, match=rf"{name}=.* is (outside the allowed range|not finite)"):
        RingParameters(**values)
    with pytest.raises(ValueError, match=name):
        ring_state_space(**values)


def test_bad_value_in_a_batch_names_the_instance() -> None:
    with pytest.raises(ValueError, match=r"sense_quality_factor\[2\]=-1.0"):
        mass_spring_state_space(sense_quality_factor=np.array([1000.0, 900.0, -1.0]))
    with pytest.raises(ValueError, match="unknown parameter"):
        mass_spring_state_space(quality=3.0)


def test_carrier_step_too_coarse_is_refused() -> None:
    population = Population.draw("mass_spring", 1)
    sim = GyroSimulator(population, output_rate=1000.0, decimation=1)
    with pytest.raises(ValueError, match="samples per drive period"):
        sim.advance(1, ConstantRate(0.0), record_carrier=True)
    with pytest.raises(ValueError, match="at least 16"):
        rk4_fixed_step(mass_spring_state_space(), ConstantRate(0.0), 1e-3, 1e-5)
    with pytest.raises(ValueError, match="too coarse"):
        t = np.arange(100) * 1e-5
        peak_pick(t, np.sin(164536.0 * t), 164536.0)


def test_bad_rate_inputs_and_options_are_refused() -> None:
    population = Population.draw("mass_spring", 2)
    sim = GyroSimulator(population, output_rate=200.0)
    with pytest.raises(ValueError, match="NaN or infinite"):
        sim.advance(2, np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="expected"):
        sim.advance(2, np.zeros(3))
    with pytest.raises(ValueError, match="demodulator_bandwidth"):
        GyroSimulator(population, output_rate=200.0, demodulator_bandwidth=150.0)
    with pytest.raises(ValueError, match="output_rate"):
        GyroSimulator(population, output_rate=-1.0)
    with pytest.raises(ValueError, match="rate profile 'ramp' is not known"):
        profile_from_mapping("ramp")
    with pytest.raises(ValueError, match="increase strictly"):
        SampledRate(np.array([0.0, 1.0, 1.0]), np.zeros(3))
    with pytest.raises(ValueError, match=r"decimation=2\.5 is not a whole number"):
        GyroSimulator(population, output_rate=200.0, decimation=2.5)
    with pytest.raises(ValueError, match="samples=0"):
        sim.advance(0, ConstantRate(0.0))
    with pytest.raises(ValueError, match=r"count=2\.5 is not a whole number"):
        Population.draw("mass_spring", 2.5)
    with pytest.raises(ValueError, match="model='gyro'"):
        Population.draw("gyro", 1)


def test_full_scale_range_clips_and_counts() -> None:
    population = Population.draw("mass_spring", 1, fixed={"rate_noise_density": 0.0, "drift_coefficient": 0.0})
    sim = GyroSimulator(population, output_rate=200.0, rate_range=5.0)
    out = sim.advance(100, ConstantRate(7.0))
    assert sim.saturation_count[0] == 100
    assert out.rate[0, -1] == pytest.approx(5.0, rel=1e-3)


def test_ring_geometry_helper_matches_ring_model_table() -> None:
    w, m0 = ring_from_geometry(500e-6, 5e-6, 40e-6)
    assert w / (2 * np.pi) == pytest.approx(11688.0, rel=1e-3)
    assert m0 == pytest.approx(3.50e-9, rel=5e-3)
    w20, _ = ring_from_geometry(500e-6, 5e-6, 40e-6, support_stiffness=36.3)
    assert w20 / (2 * np.pi) == pytest.approx(20000.0, rel=2e-3)
    assert dataclasses.asdict(RingParameters())["natural_frequency"] == pytest.approx(w)
