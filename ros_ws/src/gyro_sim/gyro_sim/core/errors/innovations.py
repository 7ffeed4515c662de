"""The stochastic error terms drawn in innovations form: one normal per instance and output sample.

The flicker poles, the Gauss–Markov bias, the rate random walk and the white noise of an instance are one
linear Gaussian state-space model per sample (:class:`~gyro_sim.core.errors.processes.SampleModel`):
x⁺ = A·x + v, y = c·x + w. Drawing it as it stands needs a normal per state and sample. Its *innovations
form* draws the same law of the samples y with one: the Kalman one-step predictor of x from the past
samples,

    S_k = c·P_k·c + r,   K_k = (A·P_k·c + s)/S_k,   P_{k+1} = A·P_k·A + Q − S_k·K_k·K_kᵀ,
    y_k = c·x̂_k + e_k,   x̂_{k+1} = A·x̂_k + K_k·e_k,   e_k = √S_k·z_k,  z_k ~ N(0, 1),

factorises the joint density of (y_0, y_1, …) into the conditionals p(y_k | y_<k) = N(c·x̂_k, S_k), so
sampling each e_k independently draws the samples from their exact joint law, started at the prior x̂_0 =
0, P_0 = Var x_0 (the stationary variances of the Gauss–Markov states, 0 for the random walk, which starts
at 0). This is exact at every sample, not only once the filter has settled: P_k runs its own recursion.
A change of the sample length or of the model between samples is exact too (the recursion takes the new
A, Q, s, r).

P_k, K_k and S_k do not depend on the instance, only on its parameters: instances are grouped by equal
parameters of the processes, the recursion runs once per group and sample (O(n²)), and each instance costs
2n multiply-adds and one normal per sample. The normals are those of the stepping kernel's white noise
(:func:`~gyro_sim.core.random_streams.normal_pair`: number k of the stream drives sample k), from a
stream keyed by the instance's noise key and the turn-on seed; the kernel runs the same recursion in its
sample loop (:meth:`~gyro_sim.core.simulator.GyroSimulator.set_rate_noise_filter`), so a part's error
costs about a tenth of a physics step.

The white noise density N does not split a group (a population with a spread of N would otherwise make a
group, and a recursion, of every instance: 30 times slower at 1,000 instances). A group's recursion takes
the smallest N of its members, N_g; a member with a larger N adds independent white noise of density
√(N² − N_g²), which keeps its exact law (independent white noises add their variances, and white noise is
the only term of r that N changes). Its block of eight instances then takes both normals of a pair per
sample (pair :data:`~gyro_sim.core.random_streams.SPLIT_PAIRS` + k), one for the innovation and one for
the extra noise.

The filter keeps its states in the output's basis, u_j = c_j·x̂_j, so that a sample is y = e + Σ_j u_j and
u_j ← a_j·u_j + c_j·K_j·e (additions and multiply-adds, which a core runs side by side). A new sample
length rescales them by the new c_j over the old.

The states x̂ are conditional means, not the processes' states; :meth:`InnovationsFilter.draw_states`
draws the states from their conditional law N(x̂, P) and conditions the future on them, which keeps the
joint law of states and samples exact.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from gyro_sim.core.errors.processes import SampleModel, sample_model
from gyro_sim.core.kernel_source import LANES
from gyro_sim.core.random_streams import SPLIT_PAIRS, normal_pair

__all__ = ["FILTER_LANES", "InnovationsFilter", "riccati_gains"]

FILTER_LANES = LANES
"""Instances per block of the filter state: the stepping kernel's block width, which must be the same (a
block takes one or two normals per sample as a whole, here and in the kernel)."""


@njit(cache=True, error_model="numpy", boundscheck=False)
def riccati_gains(
    covariance: NDArray[np.float64],
    decay: NDArray[np.float64],
    output_gain: NDArray[np.float64],
    process_variance: NDArray[np.float64],
    cross_covariance: NDArray[np.float64],
    residual_variance: NDArray[np.float64],
    gain: NDArray[np.float64],
    innovation_sd: NDArray[np.float64],
) -> None:
    """Run the Riccati recursion of G groups over T samples: ``covariance`` (G, n, n) advances in place.

    Writes the gains K_k (G, T, n) and √S_k (G, T). A group without noise (S = 0) gets zero gains.
    """
    groups, n = decay.shape
    samples = gain.shape[1]
    pc = np.empty(n)
    k_vec = np.empty(n)
    for g in range(groups):
        p = covariance[g]
        a = decay[g]
        c = output_gain[g]
        q = process_variance[g]
        s = cross_covariance[g]
        r = residual_variance[g]
        for t in range(samples):
            variance = r
            for i in range(n):
                acc = 0.0
                for j in range(n):
                    acc += p[i, j] * c[j]
                pc[i] = acc
                variance += c[i] * acc
            if variance > 0.0:
                inv = 1.0 / variance
                for i in range(n):
                    k_vec[i] = (a[i] * pc[i] + s[i]) * inv
                innovation_sd[g, t] = np.sqrt(variance)
            else:
                for i in range(n):
                    k_vec[i] = 0.0
                innovation_sd[g, t] = 0.0
            for i in range(n):
                gain[g, t, i] = k_vec[i]
            # P⁺ = A P A + Q − S K Kᵀ, kept exactly symmetric (the upper triangle mirrored).
            for i in range(n):
                for j in range(i, n):
                    value = a[i] * a[j] * p[i, j] - variance * k_vec[i] * k_vec[j]
                    if i == j:
                        value += q[i]
                        if value < 0.0:  # rounding where a state is fully known
                            value = 0.0
                    p[i, j] = value
                    p[j, i] = value


@njit(cache=True, parallel=True, fastmath={"contract"}, error_model="numpy", boundscheck=False)
def _generate(
    keys: NDArray[np.uint64],
    first_sample: int,
    state: NDArray[np.float64],
    decay: NDArray[np.float64],
    gain: NDArray[np.float64],
    innovation_sd: NDArray[np.float64],
    group: NDArray[np.int64],
    extra_sd: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:
    # state (B, n, 8) block-major, lanes last, in the output basis; out (N, T). The same normals and the
    # same operations in the same order as the stepping kernel's filter (kernel_source: FILTER_ACCUMULATORS
    # partial sums, a block takes two normals per sample when one of its lanes has extra white noise).
    count = out.shape[0]
    n = state.shape[1]
    for block in prange(state.shape[0]):
        u = state[block]
        first = block * FILTER_LANES
        lanes = min(FILTER_LANES, count - first)
        split = False
        for lane in range(lanes):
            split = split or extra_sd[first + lane] != 0.0
        for t in range(out.shape[1]):
            sample = first_sample + t
            for lane in range(lanes):
                i = first + lane
                if split:
                    z, z_extra = normal_pair(keys[i], SPLIT_PAIRS + np.uint64(sample))
                else:
                    a, b = normal_pair(keys[i], np.uint64(sample >> 1))
                    z = b if sample & 1 else a
                    z_extra = 0.0
                g = group[i]
                e = innovation_sd[g, t] * z
                y0 = 0.0
                y1 = 0.0
                y2 = 0.0
                y3 = 0.0
                for j in range(n):
                    uj = u[j, lane]
                    r = j % 4
                    if r == 0:
                        y0 += uj
                    elif r == 1:
                        y1 += uj
                    elif r == 2:
                        y2 += uj
                    else:
                        y3 += uj
                    u[j, lane] = decay[g, j] * uj + gain[g, t, j] * e
                out[i, t] += e + ((y0 + y1) + (y2 + y3)) + extra_sd[i] * z_extra


class InnovationsFilter:
    """The stochastic error terms of N instances in innovations form (module docstring).

    Parameters
    ----------
    keys : ndarray of uint64, shape (N,)
        The stream keys of the instances' innovations (one normal per sample).
    sigma, correlation_time : ndarray, shape (N, P)
        σ [rad/s] and τc [s] of each instance's Gauss–Markov processes (flicker poles, correlated bias).
    walk : ndarray, shape (N,)
        Rate random walk K [rad/s/√s] (it starts at 0).
    white : ndarray, shape (N,)
        White rate noise density N [rad/s/√Hz].
    """

    def __init__(
        self,
        keys: NDArray[np.uint64],
        sigma: NDArray[np.float64],
        correlation_time: NDArray[np.float64],
        walk: NDArray[np.float64],
        white: NDArray[np.float64],
    ) -> None:
        self.keys = np.ascontiguousarray(keys, dtype=np.uint64)
        self.count = int(self.keys.size)
        self._sigma = np.asarray(sigma, dtype=np.float64).reshape(self.count, -1)
        self._tau = np.asarray(correlation_time, dtype=np.float64).reshape(self.count, -1)
        self._walk = np.broadcast_to(np.asarray(walk, dtype=np.float64), (self.count,)).copy()
        self.walking = bool(np.any(self._walk > 0.0))
        self.processes = self._sigma.shape[1]
        self.states = self.processes + int(self.walking)
        blocks = -(-self.count // FILTER_LANES)
        self.state = np.zeros((blocks, self.states, FILTER_LANES))
        self._group = np.zeros(self.count, dtype=np.int64)
        self._rows = np.zeros((0, 0))
        self.covariance = np.zeros((0, self.states, self.states))
        self._model: SampleModel | None = None
        self._model_step: float | None = None
        self._basis: NDArray[np.float64] | None = None  # c of the states' output basis, per group
        self._white = np.zeros(self.count)
        self._group_white = np.zeros(0)
        self._regroup(np.broadcast_to(np.asarray(white, dtype=np.float64), (self.count,)).copy(), initial=True)

    @property
    def group(self) -> NDArray[np.int64]:
        """Each instance's parameter group, shape (N,)."""
        return self._group

    @property
    def groups(self) -> int:
        return int(self._rows.shape[0])

    def _regroup(self, white: NDArray[np.float64], initial: bool = False) -> None:
        # A group is a set of instances with equal parameters of the processes and, after the start, equal
        # history of P. The white noise does not split groups: a group filters the smallest N of its
        # members, N_g, and a member with more draws the rest, √(N² − N_g²), as independent white noise
        # (a second normal per sample; the sum has the member's exact law). Otherwise a population with
        # a spread of N would make a group, and a Riccati recursion, of every instance.
        previous = np.zeros(self.count) if initial else self._group.astype(np.float64)
        rows = np.column_stack([self._sigma, self._tau, self._walk, previous])
        unique, first, inverse = np.unique(rows, axis=0, return_index=True, return_inverse=True)
        members = inverse.reshape(-1)
        group_white = np.full(unique.shape[0], np.inf)
        np.minimum.at(group_white, members, white)
        self._white = white
        self._group_white = group_white
        if initial:
            variance = unique[:, : self.processes] ** 2
            covariance = np.zeros((unique.shape[0], self.states, self.states))
            for g in range(unique.shape[0]):
                covariance[g, : self.processes, : self.processes] = np.diag(variance[g])
        else:
            covariance = self.covariance[self._group[first]].copy()
        if self._basis is not None and not initial:
            self._basis = self._basis[self._group[first]]
        self._rows = unique
        self._group = np.ascontiguousarray(inverse.reshape(-1), dtype=np.int64)
        self.covariance = np.ascontiguousarray(covariance)
        self._model = None
        self._model_step = None

    def set_white_noise(self, white: NDArray[np.float64]) -> None:
        """A new white rate noise density per instance [rad/s/√Hz], from the next sample on."""
        self._regroup(np.broadcast_to(np.asarray(white, dtype=np.float64), (self.count,)).copy())

    def model(self, h: float) -> SampleModel:
        """The groups' state-space model of one sample of length ``h`` [s] (a new h rescales the states)."""
        if self._model is None or self._model_step != h:
            p = self.processes
            rows = self._rows
            model = sample_model(rows[:, :p], rows[:, p : 2 * p], rows[:, 2 * p], self._group_white, h, self.walking)
            if self._basis is not None:
                self._rescale(model.output_gain / self._basis)
            self._basis = model.output_gain
            self._model = model
            self._model_step = h
        return self._model

    def extra_white(self, h: float) -> NDArray[np.float64]:
        """Standard deviation of each instance's white noise beyond its group's, per sample of length ``h``
        [rad/s], shape (N,): √((N² − N_g²)/h), 0 where the instance has its group's N."""
        excess = np.maximum(self._white**2 - self._group_white[self._group] ** 2, 0.0)
        return np.sqrt(excess / h)

    def _per_instance(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per-group rows (G, n) as the state's block layout (B, n, 8), padding lanes from instance 0."""
        blocks = self.state.shape[0] * FILTER_LANES
        index = np.zeros(blocks, dtype=np.int64)
        index[: self.count] = self._group
        return np.moveaxis(values[index].reshape(-1, FILTER_LANES, self.states), 2, 1)

    def _rescale(self, ratio: NDArray[np.float64]) -> None:
        if self.count:
            self.state *= self._per_instance(ratio)

    def coefficients(
        self, samples: int, h: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Advance P over ``samples`` samples of length ``h``: the decays a (G, n), the gains c∘K of the
        output basis (G, T, n) and √S (G, T)."""
        model = self.model(h)
        gain = np.empty((self.groups, samples, self.states))
        sd = np.empty((self.groups, samples))
        riccati_gains(
            self.covariance,
            model.decay,
            model.output_gain,
            model.process_variance,
            model.cross_covariance,
            model.residual_variance,
            gain,
            sd,
        )
        gain *= model.output_gain[:, None, :]
        return model.decay, gain, sd

    def advance(self, first_sample: int, samples: int, h: float, out: NDArray[np.float64]) -> None:
        """Add the next ``samples`` sample means [rad/s] to ``out`` (N, samples); sample k draws normal
        ``first_sample + k`` of each stream."""
        if out.shape != (self.count, samples) or not out.flags.c_contiguous:
            raise ValueError(f"out has shape {out.shape}; expected a C-contiguous ({self.count}, {samples}) array")
        if self.count == 0 or samples == 0:
            return
        decay, gain, sd = self.coefficients(samples, h)
        _generate(self.keys, first_sample, self.state, decay, gain, sd, self._group, self.extra_white(h), out)

    def _instance_major(self) -> NDArray[np.float64]:
        """The states (B, n, 8) as (N, n)."""
        return np.moveaxis(self.state, 1, 2).reshape(-1, self.states)[: self.count]

    def estimates(self) -> NDArray[np.float64]:
        """The conditional means x̂ of the states given the samples so far, shape (N, n) [rad/s]."""
        u = self._instance_major()
        if self._basis is None:
            return u.copy()
        return u / self._basis[self._group]

    def draw_states(self, normals: NDArray[np.float64]) -> NDArray[np.float64]:
        """Draw the states from N(x̂, P) with standard ``normals`` (N, n) and condition the future on them.

        Returns the states (N, n) [rad/s]: Gauss–Markov processes first, then the random walk. Afterwards
        x̂ is the drawn state and P = 0, so the samples that follow have the exact joint law with it.
        """
        if normals.shape != (self.count, self.states):
            raise ValueError(f"normals has shape {normals.shape}; expected ({self.count}, {self.states})")
        drawn = self.estimates()
        for g in range(self.groups):
            values, vectors = np.linalg.eigh(self.covariance[g])
            root = vectors * np.sqrt(np.maximum(values, 0.0))
            members = self._group == g
            drawn[members] += normals[members] @ root.T
        self.covariance[:] = 0.0
        basis = np.ones((self.count, self.states)) if self._basis is None else self._basis[self._group]
        padded = np.zeros((self.state.shape[0] * FILTER_LANES, self.states))  # padding lanes stay 0
        padded[: self.count] = drawn * basis
        self.state[:] = np.moveaxis(padded.reshape(-1, FILTER_LANES, self.states), 2, 1)
        return drawn
