"""The SIMD stepping kernel: exactness of the parity skip, the step against the expansion, outputs, cache.

The physics of the kernel's results is proven against solve_ivp and the closed forms elsewhere; these
tests pin the kernel's own machinery: that skipping the entries the Ω → −Ω symmetry makes zero changes
nothing, that a step is the documented map (Horner in u of the transition, drive rotation), that the
output selection returns the same numbers, that the noise generator's polynomials are accurate, and
that generated kernels are cached where documented.
"""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from kernel_warmup import kernel_layouts
from numba import njit

from gyro_sim.core.errors import ERROR_MODEL_SPECS
from gyro_sim.core.kernel_source import LANES
from gyro_sim.core.population import Population, Uncertainty
from gyro_sim.core.random_streams import _log_unit, _sincos_turns
from gyro_sim.core.rate_profiles import SinusoidalRate, ThesisRamp
from gyro_sim.core.resonators import state_space
from gyro_sim.core.show_kernel import main as show_kernel
from gyro_sim.core.simulator import OUTPUTS, RATE_OUTPUTS, GyroSimulator
from gyro_sim.core.stepping import (
    KERNEL_CACHE_ENV,
    MapLayout,
    compile_kernel,
    kernel_cache_dir,
    load_kernel,
    rate_parity_holds,
)
from gyro_sim.device import load_device
from gyro_sim.device.build import build_part

MASS_SPRING_SPREAD = [
    Uncertainty("frequency_mismatch", 1e-4, 1e-4),
    Uncertainty("sense_quality_factor", 1000.0, 100.0),
    Uncertainty("rate_bias", 0.0, 0.05),
]


def _population(model: str, count: int = 11, **fixed: float) -> Population:
    spread = MASS_SPRING_SPREAD if model == "mass_spring" else [Uncertainty("mass_mismatch", 1e-4, 1e-4)]
    values = {"drift_coefficient": 0.0245, "drift_exponent": 1.0, "rate_noise_density": 0.001, **fixed}
    return Population.draw(model, count, seed=7, uncertainties=spread, fixed=values)


def test_parity_holds_for_aligned_gyroscopes_only() -> None:
    assert rate_parity_holds(state_space("mass_spring", count=3))
    assert rate_parity_holds(state_space("ring", count=3, mass_mismatch=1e-4))
    # Principal axes away from the electrodes couple the axes at rest: no symmetry, the dense map.
    assert not rate_parity_holds(state_space("ring", count=3, mass_mismatch=1e-4, principal_axis_angle=0.1))
    parity, dense = MapLayout(4, True).entries, MapLayout(4, False).entries
    assert set(parity) < set(dense) and 2 * len(parity) == len(dense)


@pytest.mark.parametrize(("model", "decimation"), [("mass_spring", 1), ("ring", 1), ("mass_spring", 419)])
def test_skipping_the_parity_zeros_changes_nothing(model: str, decimation: int) -> None:
    population = _population(model)
    samples = 40 if decimation > 1 else 200
    sims = [GyroSimulator(population, decimation=decimation, exploit_parity=exploit) for exploit in (True, False)]
    assert [sim._blocks.layout.parity for sim in sims] == [True, False]
    runs = [sim.advance(samples, ThesisRamp()) for sim in sims]
    for name in OUTPUTS:
        parity, dense = getattr(runs[0], name), getattr(runs[1], name)
        # The skipped coefficients are rounding noise of zero: agreement to rounding, not to tolerance.
        # The Butterworth section behind rate, quadrature and the filtered phasors amplifies rounding by
        # up to (step rate / bandwidth)², 7e7 at carrier steps: those get that allowance.
        filtered = name in ("rate", "quadrature", "sense_filtered", "drive_filtered")
        allowed = (1e-16 * (1.0 / (sims[0].step * sims[0].demodulator_bandwidth)) ** 2 if filtered else 0) + 1e-12
        scale = np.max(np.abs(dense))
        assert np.max(np.abs(parity - dense)) <= allowed * scale, name


def test_a_step_is_the_expanded_map() -> None:
    """Kernel state after K steps against numpy: x ← Φ(u)·(x, s, c) with Φ from the expansion."""
    population = _population("ring", count=9, drift_coefficient=0.0, rate_noise_density=0.0, rate_bias=0.0)
    sim = GyroSimulator(population, output_rate=1000.0)
    rate = np.linspace(-3.0, 5.0, 25)
    sim.advance(rate.size, rate)
    x = np.zeros((sim.count, 4))
    oscillator = np.tile([0.0, 1.0], (sim.count, 1))
    rotation = sim.discrete.drive_rotation
    for omega in rate:
        phi = sim.discrete.transition_at(omega)
        x = np.einsum("nij,nj->ni", phi, np.concatenate([x, oscillator], axis=1))
        oscillator = np.einsum("nij,nj->ni", rotation, oscillator)
    np.testing.assert_allclose(sim.state, x, rtol=1e-12, atol=1e-12 * np.max(np.abs(x)))
    np.testing.assert_allclose(sim.oscillator, oscillator, rtol=0, atol=1e-13)


def test_output_selection_returns_the_same_numbers() -> None:
    population = _population("mass_spring")
    full = GyroSimulator(population).advance(50, SinusoidalRate(1.0, 3.0))
    chosen = GyroSimulator(population).advance(50, SinusoidalRate(1.0, 3.0), outputs=("rate",))
    np.testing.assert_array_equal(chosen.rate, full.rate)
    assert chosen.raw_rate is None and chosen.sense_filtered is None
    rates = GyroSimulator(population).advance(50, SinusoidalRate(1.0, 3.0), outputs=RATE_OUTPUTS)
    for name in RATE_OUTPUTS:
        np.testing.assert_array_equal(getattr(rates, name), getattr(full, name))
    with pytest.raises(ValueError, match=r"outputs names unknown field\(s\) \['speed'\]"):
        GyroSimulator(population).advance(5, SinusoidalRate(1.0, 3.0), outputs=("rate", "speed"))


@njit(cache=True)
def _logs_and_sines(u: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    log = np.empty_like(u)
    sine = np.empty_like(t)
    cosine = np.empty_like(t)
    for i in range(u.size):
        log[i] = _log_unit(u[i])
    for i in range(t.size):
        sine[i], cosine[i] = _sincos_turns(t[i])
    return log, sine, cosine


def test_noise_polynomials_match_libm() -> None:
    rng = np.random.default_rng(3)
    u = np.concatenate([rng.uniform(0.0, 1.0, 200_000), 2.0 ** -rng.uniform(0, 53, 20_000), [1.0, 2.0**-53, 0.5]])
    u = u[u > 0]
    t = np.concatenate([rng.uniform(0.0, 1.0, 200_000), np.arange(16) / 16.0])
    log, sine, cosine = _logs_and_sines(u, t)
    exact = np.log(u)
    assert np.max(np.abs(log - exact) / np.maximum(np.abs(exact), 1.0)) < 1e-15
    assert np.max(np.abs(sine - np.sin(2 * np.pi * t))) < 2e-15
    assert np.max(np.abs(cosine - np.cos(2 * np.pi * t))) < 2e-15


def test_generated_kernels_live_in_the_cache_directory_and_concurrent_processes_compile_once(tmp_path: Path) -> None:
    """Two fresh processes started together with their own cache directory: the kernel source is written
    there, one compiles it (under the lock file) while the other waits and loads the cached machine code,
    and both give bit-identical results. Without the lock both would compile (two cache misses)."""
    script = (
        "import numpy as np\n"
        "from gyro_sim.core.population import Population\n"
        "from gyro_sim.core.simulator import GyroSimulator\n"
        "from gyro_sim.core.rate_profiles import ThesisRamp\n"
        "from gyro_sim.core.stepping import load_kernel\n"
        # 5 kHz: the cheapest layout to compile (degree 3), which this test compiles in its own directory.
        "sim = GyroSimulator(Population.draw('mass_spring', 3, seed=1), output_rate=5000.0)\n"
        "rate = float(sim.advance(20, ThesisRamp()).rate[2, -1])\n"
        "print(repr(rate), load_kernel(sim.kernel_layout).cache_misses)\n"
    )
    env = {**os.environ, KERNEL_CACHE_ENV: str(tmp_path)}
    processes = [
        subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, text=True) for _ in range(2)
    ]
    outputs = [process.communicate(timeout=600)[0].split() for process in processes]
    assert [process.returncode for process in processes] == [0, 0]
    sources = sorted(tmp_path.glob("lanes_degree*_parity_*.py"))
    assert len(sources) == 1, sorted(p.name for p in tmp_path.iterdir())
    assert "Generated by gyro_sim.core.kernel_source" in sources[0].read_text()
    assert any((tmp_path / "__pycache__").glob("*.nbi")), "numba cached no machine code"
    assert outputs[0][0] == outputs[1][0] and math.isfinite(float(outputs[0][0]))
    assert sorted(int(output[1]) for output in outputs) == [0, 1], outputs  # one compiled, one loaded
    assert kernel_cache_dir().is_dir()


def test_drift_noise_updates_reach_the_kernel_and_bad_ones_change_nothing() -> None:
    fixed = {"drift_coefficient": 0.0, "rate_noise_density": 0.0, "rate_bias": 0.0}
    sim = GyroSimulator(Population.draw("mass_spring", 3, seed=7, fixed=fixed))
    before = sim.advance(5, SinusoidalRate(0.0, 1.0), outputs=("felt_rate",)).felt_rate
    np.testing.assert_array_equal(before, 0.0)
    sim.update_drift_noise({"rate_bias": [0.1, 0.2, 0.3]})
    after = sim.advance(5, SinusoidalRate(0.0, 1.0), outputs=("felt_rate",)).felt_rate
    np.testing.assert_allclose(after, np.array([[0.1], [0.2], [0.3]]) * np.ones((1, 5)), rtol=1e-15)
    with pytest.raises(ValueError, match="rate_noise_density"):
        sim.update_drift_noise({"rate_noise_density": -1.0})
    with pytest.raises(ValueError, match="unknown drift/noise parameter"):
        sim.update_drift_noise({"noise": 1.0})
    assert sim.drift_noise["rate_noise_density"].tolist() == [0.0, 0.0, 0.0]
    again = sim.advance(5, SinusoidalRate(0.0, 1.0), outputs=("felt_rate",)).felt_rate
    np.testing.assert_allclose(again, after, rtol=1e-15)


def test_show_kernel_prints_the_source_that_is_compiled(capsys: pytest.CaptureFixture[str]) -> None:
    # What the command prints must be the very file numba compiled from the kernel cache, not a re-rendering.
    assert show_kernel(["--model", "ring", "--output-rate", "200", "--decimation", "5"]) == 0
    header, source = capsys.readouterr().out.split("\n", 1)
    layout = GyroSimulator(Population.draw("ring", 1), output_rate=200.0, decimation=5).kernel_layout
    assert layout.name in header
    assert source in [p.read_text() for p in kernel_cache_dir().glob(f"lanes_{layout.name}_*.py")]
    assert f"for lane in range({LANES}):" in source


def test_the_warm_up_layouts_are_layouts_and_bad_names_are_refused() -> None:
    """tests/kernel_layouts.txt (what conftest compiles in the background) names layouts of this version."""
    names = kernel_layouts()
    assert names and all(MapLayout.from_name(name).name == name for name in names)
    with pytest.raises(ValueError, match="not of the form"):
        MapLayout.from_name("degree7_dense")
    result = subprocess.run(
        [sys.executable, "-m", "gyro_sim.core.compile_kernels", "degree4_shape10_parity", "bogus"],
        env=dict(os.environ),
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2 and "layout name 'bogus' is not of the form" in result.stderr


def test_compile_kernel_compiles_the_signature_that_simulators_call() -> None:
    """Ahead-of-time compilation is useful only if a simulator's calls then compile nothing more: one
    signature after compile_kernel and calls with white noise alone, with held error rows and with the
    innovations filter (a part with every term on)."""
    device = load_device("adis16495")
    part = build_part(device, 2, seed=1)
    layout = part.simulator.kernel_layout
    compile_kernel(layout)
    kernel = load_kernel(layout)
    assert len(kernel.signatures) == 1
    part.advance(3, np.zeros(3), outputs=("rate",))
    part.advance(3, np.zeros(3), acceleration=np.array([0.0, 0.0, 9.8]), temperature=300.0)
    assert part.simulator.rate_noise_filter is not None
    # The same resonator with white noise alone: no filter (the kernel's empty filter arrays).
    white_only = {name: spec.default for name, spec in ERROR_MODEL_SPECS.items() if name != "rate_noise_density"}
    white = build_part(dataclasses.replace(device, error_parameters=white_only), 2, seed=1)
    assert white.simulator.rate_noise_filter is None and white.simulator.kernel_layout == layout
    white.advance(3, np.zeros(3), outputs=("rate",))
    assert len(kernel.signatures) == 1, kernel.signatures
