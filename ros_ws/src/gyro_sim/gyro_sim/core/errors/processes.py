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

The normals come from the counter-based streams of :mod:`gyro_sim.core.random_streams` (pair 0 of a
process's stream sets its stationary start, pair k + 1 drives sample k), so a run split into calls of
any length gives the same bits, and an instance's numbers do not depend on its batch.

The poles of the flicker sum share their normals (exact, and half the draws). Pole j's z₂ enters only
the sample mean, never a state or a later sample, so Σ_j c₂ⱼ·z₂ⱼ is one normal of variance Σ_j c₂ⱼ²
independent of every z₁: the sum's output and its states have the same joint law when it is drawn as
one "residual" normal. A sum of F poles then needs F + 1 normals per sample instead of 2F: pair k + 1 of
pole 2m's stream gives the innovations z₁ of poles 2m and 2m + 1, and the residual is the spare second
normal of the last pair (F odd) or the first normal of pair k + 1 of pole 1's stream (F even; that
stream is otherwise used for pole 1's start only). The correlated bias, the random walk and the white
noise keep their own streams, so a term's realisation does not depend on which other terms are on.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from gyro_sim.core.random_streams import normal_pair
from gyro_sim.core.simd import prefer_wide_vectors

__all__ = ["ErrorProcesses", "GaussMarkovCoefficients", "gauss_markov_initial"]

_SERIES_LIMIT = 0.5  # below this a = h/τc the cancelling closed form is replaced by its series
_SERIES_TERMS = 30  # terms (−1)^(k+1)(2^(k−1) − 2)a^k/k!, k = 3..32: the last is below 1e-40 at a = 0.5
_INV_SQRT12 = 1.0 / math.sqrt(12.0)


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


@njit(cache=True, parallel=True)
def gauss_markov_initial(keys: NDArray[np.uint64], sigma: NDArray[np.float64]) -> NDArray[np.float64]:
    """Stationary start x₀ = σ·z of each (instance, process), z the first normal of pair 0 of its stream."""
    out = np.empty(keys.shape)
    for i in prange(keys.shape[0]):
        for p in range(keys.shape[1]):
            first, _ = normal_pair(keys[i, p], np.uint64(0))
            out[i, p] = sigma[i, p] * first
    return out


_LANES = 8  # SIMD width in float64 (a block's width is a multiple of it)
_MAX_WIDTH = 64  # instances per block at most: long enough for LLVM to vectorise with run-time alias checks


@njit(cache=True, parallel=True, error_model="numpy", boundscheck=False)
def _advance_blocks(
    first_sample: int,
    samples: int,
    flicker_poles: int,
    flicker_residual: NDArray[np.float64],
    gm_keys: NDArray[np.uint64],
    gm_state: NDArray[np.float64],
    gm_coefficients: NDArray[np.float64],
    walk_keys: NDArray[np.uint64],
    walk_state: NDArray[np.float64],
    walk_step: NDArray[np.float64],
    white_keys: NDArray[np.uint64],
    white_sd: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:
    # Block-major arrays, lanes last: (B, P, W), (B, P, 5, W) = (φ, innovation, mean gain, mean z1,
    # mean z2), (B, W); out is (N, samples), instance-major. Processes 0 … flicker_poles − 1 are the
    # flicker poles, which share their normals (module docstring; their mean z2 is in flicker_residual).
    # Each loop over a block's lanes starts at 0 on a block's own views: LLVM vectorises it (hash,
    # logarithm, sine and cosine of normal_pair included) behind run-time overlap checks, which it does
    # not do for a loop starting at a run-time offset. No fast-math: a lane computes the same bits in a
    # vector or a scalar loop, so neither the width nor the block an instance lands in changes a bit. A
    # sample's totals are added to ``out`` as they are made (the block's rows stay in cache), so no
    # block-major copy of the output is built.
    n = out.shape[0]
    n_processes = gm_keys.shape[1]
    width = gm_keys.shape[2]
    for block in prange(gm_keys.shape[0]):
        prefer_wide_vectors()
        keys = gm_keys[block]
        state = gm_state[block]
        coefficients = gm_coefficients[block]
        w_keys = walk_keys[block]
        w_state = walk_state[block]
        w_step = walk_step[block]
        n_keys = white_keys[block]
        n_sd = white_sd[block]
        residual = flicker_residual[block]
        first = block * width
        lanes = min(width, n - first)  # the padding lanes of the last block are computed, never written
        total = np.empty(width)
        z_a = np.empty(width)
        z_b = np.empty(width)
        walking = False
        white = False
        for lane in range(width):
            walking = walking or w_step[lane] != 0.0
            white = white or n_sd[lane] != 0.0
        for k in range(samples):
            pair = np.uint64(first_sample + k + 1)
            for lane in range(width):
                total[lane] = 0.0
            # A pair of poles per stream: its normals are drawn into scratch rows first, then each pole's
            # update reads one of them (a loop over as few arrays as the single-process loop below: with
            # more, LLVM's run-time overlap checks give up on vectorising and the draws cost 2.5x).
            for m in range(flicker_poles // 2):
                key = keys[2 * m]
                for lane in range(width):
                    z_a[lane], z_b[lane] = normal_pair(key[lane], pair)
                for pole, z in ((2 * m, z_a), (2 * m + 1, z_b)):
                    x_p = state[pole]
                    c = coefficients[pole]
                    for lane in range(width):
                        x = x_p[lane]
                        total[lane] += c[2, lane] * x + c[3, lane] * z[lane]
                        x_p[lane] = c[0, lane] * x + c[1, lane] * z[lane]
            if flicker_poles % 2 == 1:
                key = keys[flicker_poles - 1]
                for lane in range(width):
                    z_a[lane], z_b[lane] = normal_pair(key[lane], pair)
                x_p = state[flicker_poles - 1]
                c = coefficients[flicker_poles - 1]
                for lane in range(width):
                    x = x_p[lane]
                    total[lane] += c[2, lane] * x + c[3, lane] * z_a[lane] + residual[lane] * z_b[lane]
                    x_p[lane] = c[0, lane] * x + c[1, lane] * z_a[lane]
            elif flicker_poles > 0:
                key = keys[1]
                for lane in range(width):
                    z_a[lane], z_b[lane] = normal_pair(key[lane], pair)
                for lane in range(width):
                    total[lane] += residual[lane] * z_a[lane]
            for p in range(flicker_poles, n_processes):
                key = keys[p]
                x_p = state[p]
                c = coefficients[p]
                for lane in range(width):
                    z1, z2 = normal_pair(key[lane], pair)
                    x = x_p[lane]
                    total[lane] += c[2, lane] * x + c[3, lane] * z1 + c[4, lane] * z2
                    x_p[lane] = c[0, lane] * x + c[1, lane] * z1
            if walking:
                for lane in range(width):
                    z1, z2 = normal_pair(w_keys[lane], pair)
                    total[lane] += w_state[lane] + w_step[lane] * (0.5 * z1 + _INV_SQRT12 * z2)
                    w_state[lane] += w_step[lane] * z1
            if white:
                for lane in range(width):
                    z1, _ = normal_pair(n_keys[lane], pair)
                    total[lane] += n_sd[lane] * z1
            for lane in range(lanes):
                out[first + lane, k] += total[lane]


def _blocks(values: NDArray, width: int, blocks: int) -> NDArray:
    """(N, ...) → (blocks, ..., width), padded with copies of instance 0 (never returned)."""
    array = np.moveaxis(np.asarray(values), 0, -1)
    pad = blocks * width - array.shape[-1]
    if pad:
        array = np.concatenate([array, np.repeat(array[..., :1], pad, axis=-1)], axis=-1)
    shaped = array.reshape(*array.shape[:-1], blocks, width)
    return np.ascontiguousarray(np.moveaxis(shaped, -2, 0))


def _unblock(values: NDArray, n: int) -> NDArray:
    """(blocks, ..., width) → (N, ...)."""
    joined = np.moveaxis(values, 0, -2)
    flat = joined.reshape(*joined.shape[:-2], joined.shape[-2] * joined.shape[-1])
    return np.moveaxis(flat[..., :n], -1, 0)


class ErrorProcesses:
    """The random processes of N instances, kept in the kernel's block-major layout between advances.

    Parameters
    ----------
    gm_keys, gm_state : ndarray, shape (N, P)
        Stream keys and start states [rad/s] of the Gauss–Markov processes: the flicker poles first, then
        the correlated bias.
    walk_keys, white_keys : ndarray of uint64, shape (N,)
        Stream keys of the rate random walk (which starts at 0) and of the white noise.
    flicker_poles : int
        How many of the P processes are poles of the flicker sum (they share their normals).

    The keys and the step's coefficients are laid out once (the coefficients again only when the sample
    length changes), the states stay laid out: an advance touches only the states and its output.
    """

    def __init__(
        self,
        gm_keys: NDArray[np.uint64],
        gm_state: NDArray[np.float64],
        walk_keys: NDArray[np.uint64],
        white_keys: NDArray[np.uint64],
        flicker_poles: int = 0,
    ) -> None:
        n = int(walk_keys.shape[0])
        self.count = n
        self.processes = int(gm_keys.shape[1])
        if not 0 <= flicker_poles <= self.processes:
            raise ValueError(f"flicker_poles={flicker_poles!r}; allowed: 0 to the {self.processes} processes")
        self.flicker_poles = int(flicker_poles)
        self._width = min(_MAX_WIDTH, max(_LANES, -(-n // _LANES) * _LANES))
        self._block_count = -(-n // self._width)
        self._gm_keys = self._blocked(gm_keys)
        self._gm_state = self._blocked(gm_state)
        self._walk_keys = self._blocked(walk_keys)
        self._walk_state = self._blocked(np.zeros(n))
        self._white_keys = self._blocked(white_keys)
        self._step: tuple[NDArray[np.float64], ...] | None = None

    def _blocked(self, values: NDArray) -> NDArray:
        return _blocks(values, self._width, self._block_count)

    @property
    def gauss_markov_state(self) -> NDArray[np.float64]:
        """The Gauss–Markov states at the end of the last sample [rad/s], shape (N, P) (a copy)."""
        return np.array(_unblock(self._gm_state, self.count), order="C")

    @property
    def walk_state(self) -> NDArray[np.float64]:
        """The rate random walk at the end of the last sample [rad/s], shape (N,) (a copy)."""
        return np.array(_unblock(self._walk_state, self.count), order="C")

    def set_step(
        self, coefficients: GaussMarkovCoefficients, walk_step: NDArray[np.float64], white_sd: NDArray[np.float64]
    ) -> None:
        """The step's coefficients: Gauss–Markov (N, P) arrays, ``walk_step`` K·√h and ``white_sd`` N/√h (N,)."""
        c = coefficients
        stacked = np.stack([c.phi, c.innovation, c.mean_gain, c.mean_z1, c.mean_z2], axis=2)
        residual = np.sqrt(np.sum(c.mean_z2[:, : self.flicker_poles] ** 2, axis=1))
        self._step = tuple(self._blocked(a) for a in (stacked, walk_step, white_sd, residual))

    def advance(self, first_sample: int, samples: int, out: NDArray[np.float64]) -> None:
        """Add the sample means of all processes to ``out`` (N, samples) and advance their states in place.

        Sample k of this call draws pair ``first_sample + k + 1`` of every stream, and the sums run in a
        fixed order, so a run split into calls of any length gives the same bits.
        """
        if self._step is None:
            raise ValueError("set_step must be called before advance")
        if out.shape != (self.count, samples) or not out.flags.c_contiguous:
            raise ValueError(f"out has shape {out.shape}; expected a C-contiguous ({self.count}, {samples}) array")
        if self.count == 0 or samples == 0:
            return
        coefficients, walk_step, white_sd, residual = self._step
        _advance_blocks(
            first_sample,
            samples,
            self.flicker_poles,
            residual,
            self._gm_keys,
            self._gm_state,
            coefficients,
            self._walk_keys,
            self._walk_state,
            walk_step,
            self._white_keys,
            white_sd,
            out,
        )
