"""What the study computes: operating points, uncertain inputs, budgets, tolerances and the thesis' numbers.

Everything a reader needs to reproduce or question a number is here, in one place, with units:

- :data:`CASES` — per gyroscope, the thesis operating point (mass-spring: ϑ = 0.01 %, Q = 1000; ring:
  ξ = 0.01, δm = 1e-4), the light-damping point used only in the frequency domain (Q = 1e8, ξ = 1e-9),
  the thesis' three uncertain inputs with the spreads swept, and the uncertain parameters of the Sobol'
  and QMC studies.
- :class:`Budget` — sample counts and durations; :data:`DEFAULT_BUDGET` and :data:`QUICK_BUDGET`.
- :class:`Criterion` — the convergence criterion that replaces reading the thesis' plots.
- :data:`THESIS` — the thesis' own numbers, printed beside ours.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from gyro_sim.core.parameters import MASS_SPRING_SPECS, RING_SPECS
from gyro_sim.core.population import Uncertainty

__all__ = [
    "CASES",
    "DEFAULT_BUDGET",
    "QUICK_BUDGET",
    "STEADY_RATE",
    "THESIS",
    "Budget",
    "Criterion",
    "InputSweep",
    "ModelCase",
    "derive_seed",
    "drift_noise",
]

STEADY_RATE = 2.0 * math.pi  # rad/s, thesis Ω_s (eq. 2.9 with n = 2)
RAMP_TIME = 0.005  # s, thesis eq. 2.9

# Thesis eq. 2.10: a_d = 1 1/s, σ1 = 0.0245 rad/s, σ2 = 0.001 (rad/s)/√Hz.
THESIS_DRIFT_COEFFICIENT = 0.0245
THESIS_DRIFT_EXPONENT = 1.0
THESIS_NOISE_DENSITY = 0.001


def drift_noise(drift: bool, noise: bool = True) -> dict[str, float]:
    """Drift/noise parameters: "with drift" turns σ1 on; the noise σ2 is the same in both (thesis §2.5.3.2)."""
    return {
        "rate_noise_density": THESIS_NOISE_DENSITY if noise else 0.0,
        "drift_coefficient": THESIS_DRIFT_COEFFICIENT if drift else 0.0,
        "drift_exponent": THESIS_DRIFT_EXPONENT,
        "rate_bias": 0.0,
    }


def derive_seed(seed: int, *labels: str | int) -> int:
    """A non-negative 63-bit seed for one part of the study, fixed by the root seed and the labels.

    Each part draws from its own stream, so changing the budget of one part never changes another's draws.
    """
    words = [int(seed)] + [zlib.crc32(str(label).encode()) for label in labels]
    return int(np.random.SeedSequence(words).generate_state(1, np.uint64)[0] >> np.uint64(1))


@dataclass(frozen=True)
class InputSweep:
    """One of the thesis' uncertain inputs and the spreads σ_in swept for it.

    Attributes
    ----------
    key : str
        Short name used in file keys (``rate``, ``mismatch``, ``damping``).
    parameter : str
        The population parameter that carries the uncertainty. The input rate is carried by
        ``rate_bias``: the felt rate is Ω(t) + b with b ~ N(0, σ_Ω), i.e. a steady rate N(2π, σ_Ω).
    label, unit : str
        For tables and plots.
    nominal : float
        Nominal value of ``parameter`` [its unit].
    max_spread : float
        Largest standard deviation swept [unit of ``parameter``]; the levels are evenly spaced from 0.
    """

    key: str
    parameter: str
    label: str
    unit: str
    nominal: float
    max_spread: float

    def levels(self, count: int) -> np.ndarray:
        """The spreads σ_in swept, shape (count,), from 0 to ``max_spread``."""
        return np.linspace(0.0, self.max_spread, int(count))

    def uncertainty(self, spread: float) -> Uncertainty:
        return Uncertainty(self.parameter, self.nominal, float(spread), "normal")


@dataclass(frozen=True)
class ModelCase:
    """One gyroscope as the study treats it.

    Attributes
    ----------
    model : str
        ``"mass_spring"`` or ``"ring"``.
    fixed : dict
        The thesis operating point (parameters not listed take their spec defaults).
    light_damping : dict
        Overrides for the light-damping point, studied in the frequency domain only: a time response at
        Q = 1e8 or ξ = 1e-9 would need hours of simulated time to settle (τ = 2Q/ω0 = 1/(ξω0)).
    inputs : tuple of InputSweep
        The thesis' uncertain inputs at the operating point.
    light_inputs : tuple of InputSweep
        The same inputs at the light-damping point (smaller mismatch spreads: the response there is
        steep in the mismatch).
    mismatch : InputSweep
        The mismatch input of the frequency-response study (peak statistics against its spread).
    global_inputs : tuple of Uncertainty
        All uncertain parameters of the Sobol' and QMC studies, with their distributions.
    thesis_point : int
        Point index (after the transient) at which the thesis took the ensemble over paths (4501, 6201).
    thesis_paths : int
        Paths the thesis settled on (50, 70).
    min_duration : float
        Shortest robustness run [s] (mass-spring: the thesis' 0.5 s, ≈ 13,000 peaks).
    """

    model: str
    title: str
    fixed: Mapping[str, float]
    light_damping: Mapping[str, float]
    light_label: str
    inputs: tuple[InputSweep, ...]
    light_inputs: tuple[InputSweep, ...]
    mismatch: InputSweep
    light_mismatch: InputSweep
    global_inputs: tuple[Uncertainty, ...]
    thesis_point: int
    thesis_paths: int
    min_duration: float
    specs: Mapping[str, object] = field(default_factory=dict)

    @property
    def drive_frequency(self) -> float:
        key = "drive_natural_frequency" if self.model == "mass_spring" else "natural_frequency"
        return float(self.fixed.get(key, self.specs[key].default))  # type: ignore[attr-defined]

    @property
    def peaks_per_second(self) -> float:
        """Peak-picked points per second of carrier: one per drive period, ωd/2π [1/s]."""
        return self.drive_frequency / (2.0 * math.pi)


_MS_W = MASS_SPRING_SPECS["drive_natural_frequency"].default
_RING_W = RING_SPECS["natural_frequency"].default

_RATE = InputSweep("rate", "rate_bias", "input rate Ω", "rad/s", 0.0, 0.1 * STEADY_RATE)

MASS_SPRING = ModelCase(
    model="mass_spring",
    title="Mass-spring gyroscope",
    fixed={"frequency_mismatch": 1e-4, "drive_quality_factor": 1000.0, "sense_quality_factor": 1000.0},
    light_damping={"drive_quality_factor": 1e8, "sense_quality_factor": 1e8},
    light_label="Q = 1e8",
    inputs=(
        _RATE,
        InputSweep("mismatch", "frequency_mismatch", "frequency mismatch ϑ", "1", 1e-4, 2e-5),
        InputSweep("damping", "sense_quality_factor", "quality factor Q_y", "1", 1000.0, 100.0),
    ),
    light_inputs=(
        _RATE,
        InputSweep("mismatch", "frequency_mismatch", "frequency mismatch ϑ", "1", 1e-4, 5e-6),
        InputSweep("damping", "sense_quality_factor", "quality factor Q_y", "1", 1e8, 1e7),
    ),
    mismatch=InputSweep("mismatch", "frequency_mismatch", "frequency mismatch ϑ", "1", 1e-4, 5e-5),
    light_mismatch=InputSweep("mismatch", "frequency_mismatch", "frequency mismatch ϑ", "1", 1e-4, 1e-5),
    global_inputs=(
        Uncertainty("frequency_mismatch", 1e-4, 5e-5),
        Uncertainty("drive_quality_factor", 1000.0, 100.0),
        Uncertainty("sense_quality_factor", 1000.0, 100.0),
        Uncertainty("drive_natural_frequency", _MS_W, 0.005 * _MS_W),
        Uncertainty("mass", MASS_SPRING_SPECS["mass"].default, 0.05 * MASS_SPRING_SPECS["mass"].default),
        Uncertainty("rate_bias", 0.0, 0.01),
    ),
    thesis_point=4501,
    thesis_paths=50,
    min_duration=0.5,
    specs=MASS_SPRING_SPECS,
)

RING = ModelCase(
    model="ring",
    title="Ring gyroscope (n = 2)",
    fixed={"mass_mismatch": 1e-4, "drive_damping_ratio": 0.01, "sense_damping_ratio": 0.01},
    light_damping={"drive_damping_ratio": 1e-9, "sense_damping_ratio": 1e-9},
    light_label="ξ = 1e-9",
    inputs=(
        _RATE,
        InputSweep("mismatch", "mass_mismatch", "mass mismatch δm", "1", 1e-4, 5e-5),
        InputSweep("damping", "sense_damping_ratio", "damping ratio ξ", "1", 0.01, 0.001),
    ),
    light_inputs=(
        _RATE,
        InputSweep("mismatch", "mass_mismatch", "mass mismatch δm", "1", 1e-4, 5e-6),
        InputSweep("damping", "sense_damping_ratio", "damping ratio ξ", "1", 1e-9, 1e-10),
    ),
    mismatch=InputSweep("mismatch", "mass_mismatch", "mass mismatch δm", "1", 1e-4, 5e-5),
    light_mismatch=InputSweep("mismatch", "mass_mismatch", "mass mismatch δm", "1", 1e-4, 1e-5),
    global_inputs=(
        Uncertainty("mass_mismatch", 1e-4, 5e-5),
        Uncertainty("drive_damping_ratio", 0.01, 0.001),
        Uncertainty("sense_damping_ratio", 0.01, 0.001),
        Uncertainty("principal_axis_angle", 0.0, math.radians(2.0)),
        Uncertainty("natural_frequency", _RING_W, 0.005 * _RING_W),
        Uncertainty("rate_bias", 0.0, 0.01),
    ),
    thesis_point=6201,
    thesis_paths=70,
    min_duration=0.0,
    specs=RING_SPECS,
)

CASES: Mapping[str, ModelCase] = {"mass_spring": MASS_SPRING, "ring": RING}


def case_for_device(case: ModelCase, name: str, resonator: Mapping[str, float]) -> ModelCase:
    """The study's case of a device's model at the device's resonator values (``gyro_study --device``).

    The device's values replace the operating point (``fixed``); the swept and uncertain inputs keep their
    nominal values and spreads (they are the study's design), so a device's value of a swept input is
    overridden where that input is swept.
    """
    return dataclasses.replace(case, title=f"{case.title}: {name}", fixed={**case.fixed, **resonator})


@dataclass(frozen=True)
class Criterion:
    """The stated convergence criterion (see :func:`gyro_uq.stats.convergence.convergence_point`).

    An estimate has converged at count n when every later estimate stays within ``tolerance·|e_n|`` of it
    *and* every later confidence-interval half-width (level ``confidence``) is below the same tolerance.
    The mean and the standard deviation get their own relative tolerances: a standard deviation from
    n paths cannot be known better than about ±1.96/√(2(n−1)) (chi-square), ±14 % at 100 paths.
    """

    mean_tolerance: float = 1e-3
    std_tolerance: float = 0.2
    confidence: float = 0.95
    sweep_mean: tuple[float, ...] = (1e-2, 3e-3, 1e-3, 3e-4)
    sweep_std: tuple[float, ...] = (0.3, 0.2, 0.15, 0.1)


@dataclass(frozen=True)
class Budget:
    """Sample counts of every part (the default study and ``--quick`` differ only here).

    Attributes
    ----------
    paths : int
        Sample paths of the robustness study (thesis: 100).
    max_points : int
        Temporal statistics over 100, 200, ..., max_points peak-picked points (thesis: 6000).
    full_length : bool
        Run the robustness set for at least the case's ``min_duration`` (the thesis' 0.5 s).
    uq_paths, uq_levels, uq_points : int
        Time-domain σ_out-against-σ_in study: paths per spread level, number of levels (including 0), and
        points averaged per path after the transient (thesis: 2000).
    exact_samples : int
        Devices per level in the exact (frequency-domain) version of the same study.
    freq_samples, freq_levels, freq_curves, freq_grid : int
        Frequency response: devices per mismatch-spread level, number of levels, sample curves plotted,
        and points of the plotted frequency grid.
    qmc_exponents : tuple of int
        Budgets N = 2^m compared, MC against QMC.
    qmc_replicates : int
        Independent replicates per method and budget.
    qmc_reference_exponent : int
        2^m scrambled-Sobol' points for the reference value.
    sobol_exponent : int
        Saltelli base sample 2^m (N·(2d + 2) model evaluations).
    bootstrap : int
        Bootstrap resamples for the slope intervals.
    sobol_bootstrap : int
        Bootstrap resamples for the Sobol' index intervals (SALib's bootstrap dominates that part's time).
    permutations : int
        Random path orders over which the paths-needed count is summarised.
    """

    paths: int = 100
    max_points: int = 6000
    full_length: bool = True
    uq_paths: int = 100
    uq_levels: int = 8
    uq_points: int = 2000
    exact_samples: int = 4000
    freq_samples: int = 500
    freq_levels: int = 9
    freq_curves: int = 8
    freq_grid: int = 2001
    qmc_exponents: tuple[int, ...] = tuple(range(4, 13))
    qmc_replicates: int = 50
    qmc_reference_exponent: int = 18
    sobol_exponent: int = 13
    bootstrap: int = 1000
    sobol_bootstrap: int = 300
    permutations: int = 200


DEFAULT_BUDGET = Budget()
QUICK_BUDGET = Budget(
    paths=16,
    max_points=1500,
    full_length=False,
    uq_paths=16,
    uq_levels=4,
    uq_points=500,
    exact_samples=256,
    freq_samples=48,
    freq_levels=4,
    freq_curves=3,
    freq_grid=401,
    qmc_exponents=tuple(range(4, 9)),
    qmc_replicates=12,
    qmc_reference_exponent=13,
    sobol_exponent=8,
    bootstrap=100,
    sobol_bootstrap=50,
    permutations=20,
)

# The thesis' own answers (Abedin 2014, §2.5.3.2 and chapters 3 and 5 as listed in its figure captions).
THESIS: Mapping[str, Mapping[str, object]] = {
    "mass_spring": {
        "temporal_points": 2000,
        "ensemble_mean_points": 3600,
        "ensemble_std_points": 3900,
        "ensemble_mean_with_drift": "no consistency",
        "paths": 50,
        "path_point": 4501,
        "points_at_0.5s": 13000,
    },
    "ring": {
        "temporal_points": "n/a (chapter 4 missing from our copy)",
        "ensemble_mean_points": "n/a (chapter 4 missing)",
        "ensemble_std_points": "n/a (chapter 4 missing)",
        "ensemble_mean_with_drift": "n/a",
        "paths": 70,
        "path_point": 6201,
        "points_at_0.5s": "n/a",
    },
}
