"""The emulator as a part: devices from a preset, triads publishing one Imu with three axes (no DDS).

Proofs: the published covariance is the simulated per-axis variance (sample variance of a long static
record of a white-noise-only triad; bounds from the record's effective sample count), the Imu and truth
bytes are the REP-145 messages, a triad's profile turns it about ``input_axis`` only, the device's values
become the node's defaults and an explicit value wins, turn_on_seed is a new power-on at run time.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu

from gyro_sim.device import load_device
from gyro_sim.emulator import GyroEmulator, SampleMessages
from gyro_sim.node_parameters import EmulatorSettings, parameter_values

NS = 1_000_000_000
PERIOD = 5_000_000  # ns at 200 Hz


def settings(**overrides: object) -> EmulatorSettings:
    return EmulatorSettings.from_values(parameter_values(overrides))


def run(emulator: GyroEmulator, ticks: int, start: int = NS) -> list[SampleMessages]:
    emulator.tick(start)
    return [s for k in range(1, ticks + 1) for s in emulator.tick(start + k * PERIOD)]


def vectors(samples: list[SampleMessages], device: int) -> np.ndarray:
    out = []
    for s in samples:
        w = deserialize_message(s.demodulated[device], Imu).angular_velocity
        out.append((w.x, w.y, w.z))
    return np.array(out)


def test_device_values_become_the_defaults_and_explicit_values_win() -> None:
    part = load_device("adis16495")
    config = settings(device="adis16495")
    assert config.output_rate == part.output_rate and config.rate_range == part.rate_range
    assert config.demodulator_bandwidth == part.demodulator_bandwidth
    assert config.drift_noise["rate_noise_density"] == part.drift_noise["rate_noise_density"]
    assert config.error_parameters["bias_instability"] == part.error_parameters["bias_instability"]
    assert config.drift_noise["drift_coefficient"] == 0.0  # never the thesis' unbounded drift
    overridden = settings(device="adis16495", output_rate=400.0, demodulator_bandwidth=40.0)
    assert overridden.output_rate == 400.0 and overridden.rate_range == part.rate_range
    with pytest.raises(ValueError, match="not a preset"):
        settings(device="no_such_part")


def test_triad_publishes_one_imu_per_device_with_three_axes_and_the_simulated_covariance() -> None:
    """White noise only (thesis N = 1e-3 rad/s/√Hz, no drift): var of each axis over 30 s vs the covariance.

    At 200 Hz with the 50 Hz low-pass the samples are correlated over a few samples; 6000 samples give an
    effective count above 1500, so the sample variance has a relative standard error below 3.7 % and the
    bound 15 % (4 SE) catches a covariance off by the factor 2 of, say, a missing decimation or a wrong
    filter noise bandwidth.
    """
    at_rest = {"profile.kind": "constant", "profile.value": 0.0}
    emulator = GyroEmulator(settings(axes="xyz", instances=2, drift_coefficient=0.0, rate_bias=0.0, **at_rest))
    samples = run(emulator, 200)  # settle 1 s
    samples = run(emulator, 6000, start=2 * NS)
    for device in range(2):
        values = vectors(samples, device)
        message = deserialize_message(samples[-1].demodulated[device], Imu)
        covariance = np.array(message.angular_velocity_covariance).reshape(3, 3)
        assert np.count_nonzero(covariance - np.diag(np.diag(covariance))) == 0
        np.testing.assert_allclose(np.diag(covariance), emulator.rate_variance[device])
        measured = values.var(axis=0, ddof=1)
        np.testing.assert_allclose(measured / np.diag(covariance), 1.0, atol=0.15)
        assert np.all(np.abs(values.mean(axis=0)) < 0.05)  # about zero: the three axes are really sensed
        truth = deserialize_message(samples[-1].truth, Vector3Stamped).vector
        assert (truth.x, truth.y, truth.z) == (0.0, 0.0, 0.0)


def test_a_triads_profile_turns_it_about_input_axis_and_truth_is_the_vector() -> None:
    config = settings(
        axes="xyz",
        input_axis="x",
        rate_noise_density=0.0,
        drift_coefficient=0.0,
        rate_bias=0.0,
        misalignment_stddev=0.001,
        **{"profile.kind": "constant", "profile.value": 0.5},
    )
    emulator = GyroEmulator(config)
    samples = run(emulator, 400)
    values = vectors(samples, 0)[-1]
    m = emulator.part.misalignment[0]
    np.testing.assert_allclose(values, 0.5 * m[:, 0], rtol=0, atol=2e-4)  # column x of the drawn matrix
    truth = deserialize_message(samples[-1].truth, Vector3Stamped).vector
    assert (truth.x, truth.y, truth.z) == (0.5, 0.0, 0.0)
    parameters = emulator.instance_parameters(0)
    assert parameters["axes"] == "xyz" and "frequency_mismatch_y" in parameters
    assert parameters["misalignment_xy"] == m[0, 1]


def test_subscribed_vectors_and_acceleration_drive_a_triad() -> None:
    g = 2e-3  # rad/s per m/s², on every axis
    config = settings(
        axes="xyz",
        input_source="imu",
        rate_noise_density=0.0,
        drift_coefficient=0.0,
        rate_bias=0.0,
        g_sensitivity_x=g,
    )
    emulator = GyroEmulator(config)
    emulator.tick(NS)
    for k in range(1, 401):
        stamp = NS + k * PERIOD
        emulator.push_input(stamp, (0.0, 0.2, 0.0), stamp, acceleration=(9.80665, 0.0, 0.0))
    samples = [s for k in range(1, 401) for s in emulator.tick(NS + k * PERIOD)]
    values = vectors(samples, 0)[-1]
    np.testing.assert_allclose(values, [g * 9.80665, 0.2 + g * 9.80665, g * 9.80665], rtol=0, atol=2e-4)


def test_turn_on_seed_at_run_time_is_a_new_power_on() -> None:
    config = settings(rate_noise_density=0.0, drift_coefficient=0.0, rate_bias=0.0, turn_on_bias_stddev=0.1)
    emulator = GyroEmulator(config)
    first = emulator.part.errors.turn_on_bias.copy()
    emulator.apply(config.updated({"turn_on_seed": 3}))
    second = emulator.part.errors.turn_on_bias
    assert first[0] != second[0] and math.isfinite(second[0])
    emulator.apply(config.updated({"turn_on_seed": 0}))
    np.testing.assert_array_equal(emulator.part.errors.turn_on_bias, first)  # the same device, the same start


def test_temperature_from_the_topic_moves_the_bias_and_bad_values_are_counted_and_dropped() -> None:
    beta = 1e-3  # rad/s per K
    config = settings(
        temperature_source="topic",
        rate_noise_density=0.0,
        drift_coefficient=0.0,
        rate_bias=0.0,
        bias_temperature_coefficient=beta,
        **{"profile.kind": "constant", "profile.value": 0.0},
    )
    emulator = GyroEmulator(config)
    before = run(emulator, 200)
    assert emulator.set_temperature(config.temperature + 10.0)
    assert not emulator.set_temperature(float("nan")) and not emulator.set_temperature(-3.0)
    assert emulator.dropped_temperatures == 2 and emulator.temperature == config.temperature + 10.0
    after = [s for k in range(201, 601) for s in emulator.tick(NS + k * PERIOD)]
    z0 = deserialize_message(before[-1].demodulated[0], Imu).angular_velocity.z
    z1 = deserialize_message(after[-1].demodulated[0], Imu).angular_velocity.z
    assert abs((z1 - z0) - beta * 10.0) < 1e-6


def test_run_time_refusals_name_the_value() -> None:
    config = settings()
    with pytest.raises(ValueError, match="temperature"):
        config.updated({"temperature": -5.0})
    with pytest.raises(ValueError, match="turn_on_seed"):
        config.updated({"turn_on_seed": -1})
