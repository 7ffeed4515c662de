"""Exact discretisation of the error model's random processes, as means over each output sample.

A gyroscope's output sample k is the mean of the continuous error over its interval [t_k, t_k + h), so
that averaging m samples gives the exact mean over m·h and the Allan variance of the samples is the
continuous process's Allan variance at τ = m·h, whatever h is. Each process is advanced by the exact joint
Gaussian law of (state at the interval's end, mean over the interval) given the state at its start:

* first-order Gauss–Markov x (variance σ², correlation time τc, dx = −x/τc dt + σ√(2/τc) dW), a = h/τc,
  φ = exp(−a): the state is the exact AR(1) x⁺ = φx + w, Var w = σ²(1 − φ²) = −σ²·expm1(−2a); the mean
  is x·(1 − φ)/a + v with Var v = (2σ²/a²)·(a − 2(1 − φ) + (1 − φ²)/2) and Cov(w, v) = σ²(1 − φ)²/a.
  The bracket is ~a³/3 for small a, where its closed form cancels: it is summed as its series there.
  The state starts stationary, x₀ ~ N(0, σ²).
* rate random walk r = K·W(t), r₀ = 0: r⁺ = r + K√h·z₁, mean = r + K√h·(z₁/2 + z₂/√12)
  (Var = K²h/3, Cov with the increment K²h/2).
* white rate noise of density N [rad/s/√Hz]: its mean over h has variance N²/h.

Together they are one linear Gaussian state-space model per output sample (:class:`SampleModel`): a
state vector x of the Gauss–Markov states (flicker poles, correlated bias) and the random walk, a diagonal
transition A, independent state noises v of variances Q, and the sample mean y = c·x + w whose noise w
(the within-sample parts of every process and the white noise) is correlated with v. The law of the
samples y_k is what the error model must reproduce; :mod:`gyro_sim.core.errors.innovations` draws it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["GaussMarkovCoefficients", "SampleModel", "sample_model"]

_SERIES_LIMIT = 0.5  # below this a = h/τc the cancelling closed form is replaced by its series
_SERIES_TERMS = 30  # terms (−1)^(k+1)(2^(k−1) − 2)a^k/k!, k = 3..32: the last is below 1e-40 at a = 0.5


def _mean_bracket(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """a − 2(1 − e^{−a}) + (1 − e^{−2a})/2 for a ≥ 0, without cancellation."""
    closed = a + 2.0 * np.expm1(-a) - 0.5 * np.expm1(-2.0 * a)
    small = a < _SERIES_LIMIT
    if np.any(small):
        x = a[small]
        series = np.zeros_like(x)
        term_power = x**3 / 6.0  # a^k/k! at k = 3
        for k in range(3, 3 + _SERIES_TERMS):
            series += (-1.0) ** (k + 1) * (2.0 ** (k - 1) - 2.0) * term_power
            term_power = term_power * x / (k + 1)
        closed = closed.copy()
        closed[small] = series
    return closed


class GaussMarkovCoefficients:
    """Per-(instance, process) coefficients of one exact step of length h (arrays of equal shape).

    Attributes
    ----------
    phi : state decay φ = exp(−h/τc)
    innovation : standard deviation of w, σ·√(1 − φ²)
    mean_gain : (1 − φ)/a, the mean's dependence on the start state
    mean_z1, mean_z2 : the mean's noise v = mean_z1·z₁ + mean_z2·z₂ with w = innovation·z₁
    """

    def __init__(self, sigma: NDArray[np.float64], correlation_time: NDArray[np.float64], h: float) -> None:
        """``sigma`` [rad/s] and ``correlation_time`` [s] of each process (same shape), step ``h`` [s]."""
        sigma = np.asarray(sigma, dtype=np.float64)
        a = h / np.asarray(correlation_time, dtype=np.float64)
        one_minus_phi = -np.expm1(-a)
        one_minus_phi_sq = -np.expm1(-2.0 * a)
        self.phi = np.exp(-a)
        self.innovation = sigma * np.sqrt(one_minus_phi_sq)
        self.mean_gain = one_minus_phi / a
        var_v = 2.0 * sigma**2 * _mean_bracket(a) / a**2
        cov_wv = sigma**2 * one_minus_phi**2 / a
        with np.errstate(divide="ignore", invalid="ignore"):
            self.mean_z1 = np.where(self.innovation > 0.0, cov_wv / self.innovation, 0.0)
        # Rounding can leave Var v − c² a hair below zero where it is ~0 (σ = 0).
        self.mean_z2 = np.sqrt(np.maximum(var_v - self.mean_z1**2, 0.0))


@dataclass(frozen=True)
class SampleModel:
    """One output sample of the stochastic error terms as a state-space model, per parameter group.

    x⁺ = diag(decay)·x + v and y = output_gain·x + w, Var v = diag(process_variance),
    Cov(v, w) = cross_covariance, Var w = residual_variance; the units of x, y and √Var are rad/s.

    Attributes
    ----------
    decay : ndarray, shape (G, n)
        φ of each state (1 for the random walk).
    output_gain : ndarray, shape (G, n)
        The sample mean's dependence on the state at the sample's start.
    process_variance, cross_covariance : ndarray, shape (G, n)
        [rad²/s²]
    residual_variance : ndarray, shape (G,)
        [rad²/s²]
    """

    decay: NDArray[np.float64]
    output_gain: NDArray[np.float64]
    process_variance: NDArray[np.float64]
    cross_covariance: NDArray[np.float64]
    residual_variance: NDArray[np.float64]


def sample_model(
    sigma: NDArray[np.float64],
    correlation_time: NDArray[np.float64],
    walk: NDArray[np.float64],
    white: NDArray[np.float64],
    h: float,
    walking: bool,
) -> SampleModel:
    """The exact law of one sample of length ``h`` [s] for G groups.

    Parameters
    ----------
    sigma, correlation_time : ndarray, shape (G, P)
        The Gauss–Markov processes' σ [rad/s] and τc [s].
    walk : ndarray, shape (G,)
        K [rad/s/√s] of the rate random walk; its state is the last one when ``walking``.
    white : ndarray, shape (G,)
        N [rad/s/√Hz] of the white rate noise.
    """
    gm = GaussMarkovCoefficients(sigma, correlation_time, h)
    decay = [gm.phi]
    gain = [gm.mean_gain]
    process = [gm.innovation**2]
    cross = [gm.innovation * gm.mean_z1]
    residual = np.sum(gm.mean_z1**2 + gm.mean_z2**2, axis=1) + white**2 / h
    if walking:
        step_variance = walk**2 * h
        decay.append(np.ones_like(walk)[:, None])
        gain.append(np.ones_like(walk)[:, None])
        process.append(step_variance[:, None])
        cross.append(0.5 * step_variance[:, None])
        residual = residual + step_variance / 3.0

    def joined(rows: list[NDArray[np.float64]]) -> NDArray[np.float64]:
        return np.ascontiguousarray(np.concatenate(rows, axis=1))

    return SampleModel(joined(decay), joined(gain), joined(process), joined(cross), np.ascontiguousarray(residual))
