"""Allan deviation test (IEEE Std 952-1997 Annex C): N, B and K of a long static record, with confidence intervals.

Procedure: the devices sit still (Ω = 0, reference temperature) for ``duration``; the calibrated rate is
kept as block means at about 100 Hz (exact for the Allan deviation at multiples of the block); the
overlapping Allan deviation (:func:`gyro_uq.stats.allan.overlapping_allan_deviation`) is taken at two points
per octave. The model

    σ²(τ) = N²/τ + (2 ln 2/π)·B² + K²·τ/3 + c/τ²

is fitted by weighted least squares (N², B², K² >= 0; weights EDF/(2σ⁴) from the fitted curve, iterated;
c of either sign absorbs the demodulator's and the resonator's short-τ correlation, −1 % of σ at 1 s on
the thesis device). So N is the −1/2 line read at τ = 1 s, K the +1/2 line read at τ = 3 s, and B the
flat floor over 0.664, sitting at ``floor_tau``, the minimum of the fitted curve; each term is read where
it dominates, not where the others add to it (reading min σ/0.664 directly is biased high by the
neighbouring slopes: 9 % on the ADIS16495-1 preset).

Confidence interval of each term: the 95 % interval of its variance coefficient from the number of
independent clusters at its reading τ — the τ of the fit range where that coefficient is best determined
by one Allan point, i.e. where 1.96·√(2/EDF)·σ²(τ)/basis(τ) is smallest, EDF from
:func:`gyro_uq.stats.allan.equivalent_degrees_of_freedom` (white rate for N, flicker rate for B, random-walk
rate for K; about 1.5, 1 and 1 times the number of independent clusters T/τ).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from gyro_sim.core import allan_model
from gyro_sim.core.errors import flicker_design
from gyro_sim.core.rate_profiles import ConstantRate
from gyro_sim.device import Device
from gyro_uq.characterize._plotting import pyplot
from gyro_uq.characterize.bench_device import BenchDevice
from gyro_uq.characterize.errors import CharacterizationError
from gyro_uq.stats.allan import (
    BIAS_INSTABILITY_FACTOR,
    NoiseModel,
    equivalent_degrees_of_freedom,
    independent_clusters,
    octave_taus,
    overlapping_allan_deviation,
)

__all__ = ["AllanResult", "NoiseTerm", "configured_allan_variance", "fit_noise_terms", "plot_allan", "run_allan"]

BASE_RATE = 100.0  # Hz: block-mean rate of the kept record
FIT_TAU_MIN = 0.1  # s: shorter τ sit in the demodulator's roll-off
_Z95 = 1.959963984540054
_TERMS = ("angle_random_walk", "bias_instability", "rate_random_walk")
_NOISE_MODELS: tuple[NoiseModel, ...] = ("white_rate", "flicker_rate", "rate_random_walk")
_FLOOR = BIAS_INSTABILITY_FACTOR**2


@dataclasses.dataclass(frozen=True)
class NoiseTerm:
    """One IEEE 952 coefficient of each device.

    Attributes
    ----------
    value : ndarray, shape (D,)
        N [rad/√s], B [rad/s] or K [rad/s/√s].
    low, high : ndarray, shape (D,)
        95 % confidence interval [same unit].
    reading_tau : ndarray, shape (D,)
        τ at which the coefficient is best determined [s].
    clusters : ndarray of int, shape (D,)
        Independent clusters T/τ at the reading τ.
    edf : ndarray, shape (D,)
        Equivalent degrees of freedom there.
    """

    value: NDArray[np.float64]
    low: NDArray[np.float64]
    high: NDArray[np.float64]
    reading_tau: NDArray[np.float64]
    clusters: NDArray[np.int64]
    edf: NDArray[np.float64]

    @property
    def half_width(self) -> NDArray[np.float64]:
        """Larger distance from the value to an end of the interval [same unit]."""
        return np.maximum(self.high - self.value, self.value - self.low)


@dataclasses.dataclass(frozen=True)
class AllanResult:
    """Allan deviation of D devices and the terms read from it.

    Attributes
    ----------
    taus : ndarray, shape (K,)
        τ [s].
    adev : ndarray, shape (D, K)
        σ(τ) [rad/s].
    fit_coefficients : ndarray, shape (D, 4)
        (c [rad²/s⁰], N², B²·0.441, K²) of the fitted σ²(τ) = c/τ² + N²/τ + 0.441B² + K²τ/3.
    fit_tau_min : float
        Shortest τ in the fit [s].
    floor_tau : ndarray, shape (D,)
        τ of the fitted curve's minimum, where the flat floor sits [s].
    angle_random_walk, bias_instability, rate_random_walk : NoiseTerm
    duration : float
        Record length [s].
    sample_rate : float
        Rate of the kept block means [Hz].
    """

    taus: NDArray[np.float64]
    adev: NDArray[np.float64]
    fit_coefficients: NDArray[np.float64]
    fit_tau_min: float
    floor_tau: NDArray[np.float64]
    angle_random_walk: NoiseTerm
    bias_instability: NoiseTerm
    rate_random_walk: NoiseTerm
    duration: float
    sample_rate: float

    def fitted_adev(self, taus: NDArray[np.float64]) -> NDArray[np.float64]:
        """σ(τ) of each device's fitted model, shape (D, len(taus)) [rad/s]."""
        return np.sqrt(np.maximum(_basis(np.asarray(taus)) @ self.fit_coefficients.T, 0.0)).T


def _basis(taus: NDArray[np.float64]) -> NDArray[np.float64]:
    t = np.asarray(taus, dtype=np.float64)
    return np.stack([1.0 / t**2, 1.0 / t, np.ones_like(t), t / 3.0], axis=-1)


def check_record(duration: float, tau_max: float) -> None:
    """Raise :class:`CharacterizationError` unless the record can give N, B and K up to ``tau_max``."""
    if not (math.isfinite(tau_max) and tau_max >= 3.0):
        raise CharacterizationError(
            f"tau_max={tau_max!r} s: K is read at τ = 3 s, so the τ range must reach at least 3 s"
        )
    if not (math.isfinite(duration) and duration >= 3.0 * tau_max):
        raise CharacterizationError(
            f"the static record of {duration:g} s is too short for τ up to {tau_max:g} s: the longest τ needs "
            f"at least 3 independent clusters, i.e. a record of >= {3.0 * tau_max:g} s; "
            f"use --allan-duration >= {3.0 * tau_max:g} or --tau-max <= {duration / 3.0:g}"
        )


def fit_noise_terms(
    taus: NDArray[np.float64], avar: NDArray[np.float64], n_samples: int, sample_rate: float
) -> tuple[NDArray[np.float64], list[tuple[float, float, float, float, int, float]]]:
    """Weighted least-squares fit of c/τ², N²/τ, 0.441B², K²τ/3 to one device's Allan variance.

    Returns the four coefficients and, per term (N, B, K), (value, low, high, reading τ, clusters, EDF).
    """
    basis = _basis(taus)
    m = np.round(taus * sample_rate).astype(np.int64)
    edfs = np.stack([equivalent_degrees_of_freedom(n_samples, m, model) for model in _NOISE_MODELS])
    model = avar.copy()
    # c/τ² may take either sign: NNLS on (+1/τ², −1/τ², 1/τ, 1, τ/3), all >= 0.
    split = np.concatenate([basis[:, :1], -basis[:, :1], basis[:, 1:]], axis=1)
    coefficients = np.zeros(4)
    for _ in range(4):
        terms = np.abs(basis[:, 1:] * coefficients[1:]) if np.any(coefficients[1:]) else np.ones((taus.size, 3))
        shares = terms / terms.sum(axis=1, keepdims=True)
        edf = 1.0 / np.sum(shares / edfs.T, axis=1)
        weight = np.sqrt(edf / 2.0) / model
        solution, _ = scipy.optimize.nnls(split * weight[:, None], avar * weight)
        coefficients = np.concatenate([[solution[0] - solution[1]], solution[2:]])
        model = np.maximum(basis @ coefficients, 1e-3 * avar)
    readings = []
    for j in range(3):
        edf_j = edfs[j]
        # δc from one Allan point: 1.96·√(2/EDF)·σ²(τ)/basis(τ); the best-determined point is the reading τ.
        delta = _Z95 * np.sqrt(2.0 / edf_j) * model / basis[:, j + 1]
        # N is read at τ = 1 s (IEEE 952), the others where one point determines them best.
        k = int(np.argmin(np.abs(np.log(taus)))) if j == 0 else int(np.argmin(delta))
        c = coefficients[j + 1]
        scale = 1.0 / _FLOOR if j == 1 else 1.0
        value = math.sqrt(c * scale)
        low = math.sqrt(max(c - delta[k], 0.0) * scale)
        high = math.sqrt((c + delta[k]) * scale)
        clusters = int(independent_clusters(n_samples, m[k : k + 1])[0])
        readings.append((value, low, high, float(taus[k]), clusters, float(edf_j[k])))
    return coefficients, readings


def run_allan(
    dut: BenchDevice,
    duration: float,
    tau_max: float | None = None,
    *,
    progress: Callable[[int], None] | None = None,
) -> AllanResult:
    """Static record of ``duration`` [s] and the Allan deviation up to ``tau_max`` (default duration/3) [s]."""
    limit = duration / 3.0 if tau_max is None else float(tau_max)
    check_record(duration, limit)
    block = max(1, round(dut.output_rate / BASE_RATE))
    record = dut.run(ConstantRate(0.0), duration, block=block, progress=progress)
    n = record.rate.shape[1]
    taus = octave_taus(n, record.sample_rate, points_per_octave=2)
    taus = taus[taus <= limit * (1.0 + 1e-9)]
    fit = taus >= FIT_TAU_MIN
    if np.count_nonzero(fit) < 6:
        raise CharacterizationError(
            f"the τ range {FIT_TAU_MIN:g} s to {limit:g} s has {np.count_nonzero(fit)} octave points; "
            "the four-term fit needs at least 6: use a longer record (--allan-duration >= 30)"
        )
    adev = np.concatenate(
        [
            overlapping_allan_deviation(record.rate[i : i + 16], record.sample_rate, taus).adev
            for i in range(0, record.rate.shape[0], 16)
        ]
    )
    dense = np.geomspace(taus[fit][0], taus[-1], 400)
    coefficients, readings, floors = [], [], []
    for device in range(adev.shape[0]):
        c, r = fit_noise_terms(taus[fit], adev[device, fit] ** 2, n, record.sample_rate)
        coefficients.append(c)
        readings.append(r)
        # One device at a time: a product over the device axis would round with the devices beside it.
        floors.append(dense[np.argmin(np.sqrt(np.maximum(_basis(dense) @ c, 0.0)))])
    coefficients_array = np.array(coefficients)
    floor_tau = np.array(floors)

    def term(j: int) -> NoiseTerm:
        rows = np.array([r[j] for r in readings])
        return NoiseTerm(rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4].astype(np.int64), rows[:, 5])

    return AllanResult(
        taus,
        adev,
        coefficients_array,
        float(taus[fit][0]),
        floor_tau,
        term(0),
        term(1),
        term(2),
        n / record.sample_rate,
        record.sample_rate,
    )


def configured_allan_variance(device: Device, taus: NDArray[np.float64], sample_rate: float) -> NDArray[np.float64]:
    """The configured model's Allan variance [rad²/s²]: the closed forms of :mod:`gyro_sim.core.allan_model`.

    White (N), the realised flicker design (B over its band), rate random walk, the Gauss–Markov bias and
    the dithered rate quantization at ``sample_rate`` (the output rate: the LSB is applied per output sample).
    """
    p = device.error_parameters
    avar = allan_model.white_rate_avar(taus, device.drift_noise["rate_noise_density"])
    if p["bias_instability"] > 0.0:
        design = flicker_design(p["flicker_band_low"], p["flicker_band_high"])
        avar = avar + design.allan_variance(taus, p["bias_instability"])
    avar = avar + allan_model.rate_random_walk_avar(taus, p["rate_random_walk"])
    if p["bias_stddev"] > 0.0:
        avar = avar + allan_model.gauss_markov_avar(taus, p["bias_stddev"], p["bias_correlation_time"])
    if p["quantization_step"] > 0.0:
        avar = avar + allan_model.rate_quantization_avar(taus, p["quantization_step"], 1.0 / sample_rate)
    return avar


def plot_allan(result: AllanResult, device: Device, path: Path) -> Path:
    """Allan deviation of every device, the fitted model over it and the configured model beside [PNG]."""
    plt = pyplot()
    to_deg_h = 180.0 / math.pi * 3600.0
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    for row in result.adev[:50]:
        ax.loglog(result.taus, row * to_deg_h, color="0.6", lw=0.7, alpha=0.6)
    dense = np.geomspace(result.taus[0], result.taus[-1], 300)
    fit_dense = dense[dense >= result.fit_tau_min]
    ax.loglog(fit_dense, result.fitted_adev(fit_dense).mean(axis=0) * to_deg_h, "C0", lw=2, label="fitted model")
    configured = np.sqrt(configured_allan_variance(device, dense, device.output_rate)) * to_deg_h
    ax.loglog(dense, configured, "C3--", lw=1.5, label="configured model (closed forms)")
    n = result.angle_random_walk.value.mean()
    k = result.rate_random_walk.value.mean()
    b = result.bias_instability.value.mean()
    ax.loglog(dense, n / np.sqrt(dense) * to_deg_h, "C2:", lw=1, label="N/√τ")
    if k > 0:
        ax.loglog(dense, k * np.sqrt(dense / 3.0) * to_deg_h, "C4:", lw=1, label="K·√(τ/3)")
    if b > 0:
        ax.axhline(b * BIAS_INSTABILITY_FACTOR * to_deg_h, color="C1", ls=":", lw=1, label="0.664·B")
    rad_to_deg = 180.0 / math.pi
    lines = [
        "measured (mean) / configured",
        f"N {n * rad_to_deg * 60:.4g} / {device.drift_noise['rate_noise_density'] * rad_to_deg * 60:.4g} °/√h",
        f"B {b * to_deg_h:.4g} / {device.error_parameters['bias_instability'] * to_deg_h:.4g} °/h "
        f"(floor at {np.median(result.floor_tau):.3g} s)",
        f"K {k * to_deg_h * 60:.4g} / {device.error_parameters['rate_random_walk'] * to_deg_h * 60:.4g} °/h/√h",
    ]
    ax.text(
        0.02,
        0.02,
        "\n".join(lines),
        transform=ax.transAxes,
        fontsize=8,
        va="bottom",
        bbox={"facecolor": "white", "alpha": 0.8},
    )
    ax.set_xlabel("τ [s]")
    ax.set_ylabel("Allan deviation [°/h]")
    ax.set_title(f"{device.name}: overlapping Allan deviation ({result.adev.shape[0]} device(s))")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
