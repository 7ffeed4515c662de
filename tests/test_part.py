"""GyroPart: the error model wired into the physics, triads, temperature, power-on, bad input (no DDS).

References are written here from the equations (the sense response of docs/models.md §6.3, the drawn
misalignment matrix applied by hand) or are sample statistics over independent devices.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gyro_sim.core.errors import ResonatorThermalModel
from gyro_sim.core.part import GyroPart, draw_part_population, misalignment_matrices, part_instances
from gyro_sim.core.population import Population
from gyro_sim.core.simulator import GyroSimulator
from gyro_sim.device import load_device
from gyro_sim.device.build import build_part

OUTPUT_RATE = 200.0
QUIET = {"rate_noise_density": 0.0, "drift_coefficient": 0.0, "rate_bias": 0.0}


def _steady_output(part: GyroPart, rate: np.ndarray | float, seconds: float = 1.0, **kwargs: object) -> np.ndarray:
    """Mean published rate (D, A) over ``seconds`` after 1 s of settling at a constant input."""
    samples = int(seconds * OUTPUT_RATE)
    steps = samples * part.simulator.decimation
    if part.axis_count == 1:
        omega = np.full(steps, float(rate))  # type: ignore[arg-type]
    else:
        omega = np.repeat(np.asarray(rate, dtype=np.float64)[:, None], steps, axis=1)
    part.advance(samples, omega, **kwargs)  # type: ignore[arg-type]
    out = part.advance(samples, omega, **kwargs)  # type: ignore[arg-type]
    assert out.rate is not None
    return out.rate.mean(axis=2)


def test_a_constant_error_is_the_same_as_the_same_rate_added_to_the_input() -> None:
    """Input-referred: a turn-on bias b gives bit for bit the output of the input Ω + b (no output stage)."""
    population = Population.draw("mass_spring", 4, seed=2, fixed=QUIET)
    part = GyroPart(population, error_parameters={"turn_on_bias_stddev": 0.05}, output_rate=OUTPUT_RATE)
    bias = part.errors.turn_on_bias
    plain = GyroSimulator(population, output_rate=OUTPUT_RATE)
    omega = np.full(400, 0.3)
    out = part.advance(400, omega, outputs=("rate",))
    reference = plain.advance(400, omega[None, :] + bias[:, None], outputs=("rate",))
    assert out.rate is not None and reference.rate is not None
    np.testing.assert_array_equal(out.rate[:, 0, :], reference.rate)


def test_triad_rotation_about_each_axis_shows_on_the_others_through_the_drawn_matrix() -> None:
    """Rotation about axis a alone: axis b reads S_b·M_ba·Ω (S_b its own scale factor).

    S_b is taken from the diagonal response, so G_ba/G_bb = M_ba/M_bb is checked without it. Tolerance
    2e-6 on ratios of size ~1e-2 (the physics' nonlinearity at 0.3 rad/s is below 1e-6 of the rate); a
    transposed or missing matrix is off by ~1e-2 and fails.
    """
    device = dataclasses.replace(
        load_device("thesis"), drift_noise={**load_device("thesis").drift_noise, **QUIET}, misalignment_stddev=0.01
    )
    part = build_part(device, 3, seed=4, axes="xyz", output_rate=OUTPUT_RATE, exponential_drift=False)
    omega = 0.3
    rest = _steady_output(part, np.zeros(3))
    response = np.stack([(_steady_output(part, omega * np.eye(3)[a]) - rest) / omega for a in range(3)], axis=2)
    m = part.misalignment  # (D, 3, 3): row b (sensor axis), column a (input axis)
    assert np.all(np.abs(m[:, ~np.eye(3, dtype=bool)]) > 0.0)  # every off-diagonal element drawn
    diagonal = np.einsum("dbb->db", response)
    np.testing.assert_allclose(response / diagonal[:, :, None], m / np.einsum("dbb->db", m)[:, :, None], atol=2e-6)
    assert np.all(np.abs(diagonal - 1.0) < 0.05)  # each axis sees its own rotation at about unit gain


def test_triad_devices_are_device_major_instances_and_misalignment_is_fixed_per_device() -> None:
    np.testing.assert_array_equal(part_instances(5, 2, "xyz"), [15, 16, 17, 18, 19, 20])
    np.testing.assert_array_equal(part_instances(5, 2, "z"), [5, 6])
    keys = draw_part_population("ring", 4, seed=1, axes="xyz").noise_keys[2::3]
    first = misalignment_matrices(keys, 0.002)
    np.testing.assert_array_equal(first, misalignment_matrices(keys, 0.002))
    np.testing.assert_array_equal(first[1:], misalignment_matrices(keys[1:], 0.002))  # batch-independent
    off = first[:, ~np.eye(3, dtype=bool)]
    assert 0.0005 < np.std(off) < 0.004


def test_temperature_moves_the_mismatch_by_the_drawn_differential_coefficient() -> None:
    """Over 400 devices Δϑ/ΔT has the configured mean and spread (bounds: 4 standard errors)."""
    thermal = ResonatorThermalModel(
        differential_frequency_coefficient=2e-6, differential_frequency_coefficient_spread=1e-6
    )
    population = Population.draw("mass_spring", 400, seed=8, fixed=QUIET)
    part = GyroPart(population, thermal=thermal, output_rate=OUTPUT_RATE)
    start = part.simulator.tuned_parameters["frequency_mismatch"].copy()
    part.advance(2, np.zeros(2), temperature=thermal.reference_temperature + 20.0)
    slope = (part.simulator.tuned_parameters["frequency_mismatch"] - start) / 20.0
    n = slope.size
    assert abs(slope.mean() - 2e-6) < 4.0 * 1e-6 / math.sqrt(n)
    assert abs(slope.std(ddof=1) / 1e-6 - 1.0) < 4.0 / math.sqrt(2.0 * n)


def _sense_ratio(drive: float, mismatch: float, sense_q: float) -> complex:
    """Y/X per unit rate at the drive frequency ωx, docs/models.md §6.3: 2iωx/(ωy² − ωx² + iωxωy/Qy)."""
    wy = drive * (1.0 + mismatch)
    return 2j * drive / (wy**2 - drive**2 + 1j * drive * wy / sense_q)


def test_temperature_changes_scale_factor_through_the_physics_as_the_sense_response_predicts() -> None:
    """Thermal physics only: the factory-calibrated output's gain at T is Re(r_T·conj(r_0))/|r_0|².

    r from the closed-form sense response with ωx(T) = ωx(1 + α_f ΔT), ϑ(T) = ϑ + d·ΔT, Q(T) = Q(1 + α_Q ΔT).
    The predicted change is 0.4 % here; the bound 2e-4 is 1/20 of it, so dropping either the mismatch or
    the frequency term fails.
    """
    thermal = ResonatorThermalModel(
        frequency_coefficient=-30e-6, quality_factor_coefficient=-2e-3, differential_frequency_coefficient=5e-6
    )
    population = Population.draw("mass_spring", 1, seed=3, fixed=QUIET)
    p = {k: float(v[0]) for k, v in population.parameters.items()}
    part = GyroPart(population, thermal=thermal, output_rate=OUTPUT_RATE, nominal=p)
    omega, delta = 0.5, 15.0
    t0 = thermal.reference_temperature
    gain0 = float(_steady_output(part, omega, temperature=t0)[0, 0]) / omega
    gain1 = float(_steady_output(part, omega, temperature=t0 + delta)[0, 0]) / omega
    r0 = _sense_ratio(p["drive_natural_frequency"], p["frequency_mismatch"], p["sense_quality_factor"])
    r1 = _sense_ratio(
        p["drive_natural_frequency"] * (1.0 - 30e-6 * delta),
        p["frequency_mismatch"] + 5e-6 * delta,
        p["sense_quality_factor"] * (1.0 - 2e-3 * delta),
    )
    predicted = (r1 * r0.conjugate()).real / abs(r0) ** 2
    assert abs(predicted - 1.0) > 4e-3
    assert abs(gain1 / gain0 - predicted) < 2e-4, (gain1 / gain0, predicted)


def test_datasheet_temperature_coefficients_move_bias_and_scale_factor_by_beta_and_s() -> None:
    beta, s, delta = 1e-4, 300e-6, 10.0
    population = Population.draw("mass_spring", 2, seed=6, fixed=QUIET)
    errors = {"bias_temperature_coefficient": beta, "scale_factor_temperature_coefficient": s}
    part = GyroPart(population, error_parameters=errors, output_rate=OUTPUT_RATE)
    t0 = part.errors.parameters["reference_temperature"][0]
    rest0 = _steady_output(part, 0.0, temperature=t0)
    rest1 = _steady_output(part, 0.0, temperature=t0 + delta)
    np.testing.assert_allclose(rest1 - rest0, beta * delta, rtol=1e-6)
    omega = 1.0
    gain0 = (_steady_output(part, omega, temperature=t0) - rest0) / omega
    gain1 = (_steady_output(part, omega, temperature=t0 + delta) - rest1) / omega
    np.testing.assert_allclose(gain1 / gain0, 1.0 + s * delta, rtol=2e-6)


def test_power_on_redraws_the_turn_on_bias_of_the_same_devices() -> None:
    population = Population.draw("mass_spring", 300, seed=9, fixed=QUIET)
    part = GyroPart(population, error_parameters={"turn_on_bias_stddev": 0.01}, turn_on_seed=0)
    first = part.errors.turn_on_bias.copy()
    again = GyroPart(population, error_parameters={"turn_on_bias_stddev": 0.01}, turn_on_seed=0)
    np.testing.assert_array_equal(first, again.errors.turn_on_bias)
    part.power_on(1)
    second = part.errors.turn_on_bias
    assert np.corrcoef(first, second)[0, 1] < 0.25  # independent draws: |r| < 0.25 at 4.3 sigma for n = 300
    assert abs(np.std(second) / 0.01 - 1.0) < 4.0 / math.sqrt(600)


def test_quantized_output_lies_on_the_lsb_grid_and_saturation_is_counted() -> None:
    population = Population.draw("mass_spring", 2, seed=1, fixed={**QUIET, "rate_noise_density": 1e-3})
    lsb = 1e-3
    part = GyroPart(population, error_parameters={"quantization_step": lsb}, rate_range=2.0, output_rate=OUTPUT_RATE)
    out = part.advance(400, np.full(400, 0.3))
    assert out.rate is not None and out.raw_rate is not None
    np.testing.assert_allclose(out.rate / lsb, np.rint(out.rate / lsb), atol=1e-9)
    assert np.all(out.saturated == 0)
    out = part.advance(400, np.full(400, 3.0))
    assert np.all(out.saturated > 0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"axes": "xy"}, "axes='xy'; allowed"),
        ({"axes": "z", "misalignment_stddev": 0.01}, "triads only"),
        ({"axes": "xyz", "misalignment_stddev": 0.2}, "misalignment_stddev"),
        ({"axes": "xyz", "misalignment": [[0, 0.5, 0], [0, 0, 0], [0, 0, 0]]}, "small"),
        ({"error_parameters": {"rate_noise_density": 1e-3}}, "rate_noise_density"),
        ({"error_parameters": {"bias_correlation_time": 0.0}}, "bias_correlation_time"),
        ({"error_parameters": {"bias_stddev": -1.0}}, "bias_stddev"),
        ({"error_parameters": {"not_a_term": 1.0}}, "unknown error parameter"),
    ],
)
def test_bad_part_configuration_names_the_field(kwargs: dict, message: str) -> None:
    axes = kwargs.get("axes", "z")
    population = draw_part_population("mass_spring", 1, axes=axes if axes in ("z", "xyz") else "z")
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        GyroPart(population, **kwargs)


def test_bad_inputs_to_advance_name_the_shape_or_value() -> None:
    part = GyroPart(draw_part_population("mass_spring", 1, axes="xyz"), axes="xyz", output_rate=OUTPUT_RATE)
    with pytest.raises(ValueError, match=r"expected \(3, 4\)"):
        part.advance(4, np.zeros(4))
    with pytest.raises(ValueError, match="temperature"):
        part.advance(4, np.zeros((3, 4)), temperature=-1.0)
