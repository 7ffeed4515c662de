"""Proof 1: the exact discretisation against scipy solve_ivp DOP853 (rtol 1e-10) on the thesis case.

The thesis case: smooth ramp to 2π rad/s in 5 ms (eq. 2.9), 0.2 s, Table 2-1 device with 0, 0.01, 0.02
and 0.03 % frequency mismatch; and the ring at ξ = 0.01 with δm = 1e-4. Compared: the steady-state
amplitude of the sense and drive carriers over the last four drive periods, relative error < 1e-6.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from gyro_sim.core.parameters import DriftNoiseParameters
from gyro_sim.core.population import Population
from gyro_sim.core.rate_profiles import ThesisRamp
from gyro_sim.core.reference import solve_reference
from gyro_sim.core.resonators import state_space
from gyro_sim.core.simulator import GyroSimulator

DURATION = 0.2
OUTPUT_RATE = 1000.0
CASES = {
    "mass_spring_0": ("mass_spring", {"frequency_mismatch": 0.0}),
    "mass_spring_1e-4": ("mass_spring", {"frequency_mismatch": 1e-4}),
    "mass_spring_2e-4": ("mass_spring", {"frequency_mismatch": 2e-4}),
    "mass_spring_3e-4": ("mass_spring", {"frequency_mismatch": 3e-4}),
    "ring": ("ring", {"mass_mismatch": 1e-4, "drive_damping_ratio": 0.01, "sense_damping_ratio": 0.01}),
}


def _window(model: str, values: dict[str, float]) -> np.ndarray:
    """Carrier sample times of the emulator in the last four drive periods before DURATION."""
    simulator = _simulator(model, values)
    step = simulator.step
    period = 2 * np.pi / float(simulator.state_space.drive_frequency[0])
    last = round(DURATION / step) - 1
    first = last - int(np.ceil(4 * period / step))
    return np.arange(first, last + 1) * step


def _simulator(model: str, values: dict[str, float]) -> GyroSimulator:
    population = Population.draw(model, 1, fixed={**DriftNoiseParameters.none().as_dict(), **values})
    ss = state_space(model, count=1, **values)
    decimation = GyroSimulator.carrier_decimation(float(ss.drive_frequency[0]), OUTPUT_RATE, 32)
    return GyroSimulator(population, output_rate=OUTPUT_RATE, decimation=decimation)


def _reference(case: str) -> tuple[np.ndarray, np.ndarray]:
    model, values = CASES[case]
    times = _window(model, values)
    trajectory = solve_reference(state_space(model, count=1, **values), ThesisRamp(), times, rtol=1e-10)
    return times, trajectory.state[0]


def _amplitude(times: np.ndarray, signal: np.ndarray, frequency: float) -> float:
    basis = np.stack([np.cos(frequency * times), np.sin(frequency * times)], axis=1)
    coefficients, *_ = np.linalg.lstsq(basis, signal, rcond=None)
    return float(np.hypot(*coefficients))


@pytest.fixture(scope="module")
def references() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    # Each DOP853 run takes 10-30 s of pure Python: spread them over the machine's two cores.
    with ProcessPoolExecutor(max_workers=2) as pool:
        return dict(zip(CASES, pool.map(_reference, CASES), strict=True))


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_steady_envelope_matches_dop853(case: str, references: dict) -> None:
    model, values = CASES[case]
    times, reference_state = references[case]
    simulator = _simulator(model, values)
    samples = round(DURATION * OUTPUT_RATE)
    output = simulator.advance(samples, ThesisRamp(), record_carrier=True)
    index = np.searchsorted(output.carrier_time, times - 0.25 * simulator.step)
    np.testing.assert_allclose(output.carrier_time[index], times, rtol=0, atol=1e-12)
    w = float(simulator.state_space.drive_frequency[0])
    for channel, name in ((0, "drive"), (1, "sense")):
        ours = _amplitude(times, output.carrier[0, channel, index], w)
        theirs = _amplitude(times, reference_state[channel], w)
        assert abs(ours / theirs - 1) < 1e-6, f"{case} {name}: {ours!r} vs DOP853 {theirs!r}"
    # The thesis reads the sense amplitude off a steady state; it must be one by 0.2 s.
    assert theirs > 0
