"""The hot loop: advance N gyroscope instances by K exact steps (numba, parallel over instances).

One pass per step and instance: the rate the resonator feels (input + bias + drift + white noise, thesis
eq. 2.11), the demodulation integrals of the step (linear functionals of the state at its start, see
:mod:`gyro_sim.core.discretization`), the second-order low-pass of the demodulated phasors, and the
state transition, all as Horner evaluations of the per-instance polynomials in u = Ω/Ω_max. Nothing
about the carrier is stored unless carrier samples are asked for.

Instances never interact, so instance i computes bit-identical results whatever the batch it is in
and however many threads run. The white noise is counter-based (a SplitMix64 hash of the instance key
and the global step index, then Box-Muller), so it too is independent of batching and chunking.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

__all__ = ["advance_kernel", "pack_step_map", "standard_normals"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_TWO_PI = 2.0 * math.pi
_INV_2_53 = 1.0 / 9007199254740992.0
_RENORMALISE_EVERY = 1 << 16


@njit(cache=True, inline="always")
def _mix64(z: np.uint64) -> np.uint64:
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


@njit(cache=True, inline="always")
def _normal_pair(key: np.uint64, index: np.int64) -> tuple[float, float]:
    """The two standard normals of stream ``key`` at indices 2m and 2m+1, m = index // 2.

    SplitMix64 in counter mode gives two 53-bit uniforms, Box-Muller turns them into two normals.
    """
    pair = np.uint64(index >> 1)
    h1 = _mix64(key + (np.uint64(2) * pair + np.uint64(1)) * _GOLDEN)
    h2 = _mix64(key + (np.uint64(2) * pair + np.uint64(2)) * _GOLDEN)
    u1 = (float(h1 >> np.uint64(11)) + 0.5) * _INV_2_53  # in (0, 1): log never sees 0
    u2 = float(h2 >> np.uint64(11)) * _INV_2_53
    radius = math.sqrt(-2.0 * math.log(u1))
    angle = _TWO_PI * u2
    return radius * math.cos(angle), radius * math.sin(angle)


@njit(cache=True, inline="always")
def _normal(key: np.uint64, index: np.int64) -> float:
    """Standard normal number ``index`` of the stream ``key``."""
    first, second = _normal_pair(key, index)
    return second if index & 1 else first


@njit(cache=True, parallel=True)
def standard_normals(keys: NDArray[np.uint64], first_index: int, count: int) -> NDArray[np.float64]:
    """The normals the kernel uses: shape (len(keys), count), numbers first_index.. of each stream."""
    out = np.empty((keys.shape[0], count))
    for i in prange(keys.shape[0]):
        for k in range(count):
            out[i, k] = _normal(keys[i], np.int64(first_index + k))
    return out


def pack_step_map(
    transition: NDArray[np.float64],
    euler_transition: NDArray[np.float64],
    sense_row: NDArray[np.complex128],
    drive_row: NDArray[np.complex128],
) -> NDArray[np.float64]:
    """Pack the per-instance polynomials into the kernel's layout, shape (N, P+2, 6, 8).

    Index [i, o, j, r]: order o of u (o = P+1 is the Euler term, weighted by Ω' instead of u^o), state
    column j, output row r = the four new state components, then Re/Im of the sense and drive
    functionals. Rows last and contiguous so that one step is 36 eight-wide multiply-adds.
    """
    n, orders = transition.shape[:2]
    packed = np.zeros((n, orders + 1, 6, 8))
    packed[:, :orders, :, :4] = np.swapaxes(transition, 2, 3)
    packed[:, :orders, :, 4] = sense_row.real
    packed[:, :orders, :, 5] = sense_row.imag
    packed[:, :orders, :, 6] = drive_row.real
    packed[:, :orders, :, 7] = drive_row.imag
    packed[:, orders, :, :4] = np.swapaxes(euler_transition, 1, 2)
    return packed


@njit(cache=True, parallel=True, fastmath={"contract"})
def advance_kernel(
    step_map: NDArray[np.float64],
    drive_rotation: NDArray[np.float64],
    state: NDArray[np.float64],
    oscillator: NDArray[np.float64],
    filter_state: NDArray[np.complex128],
    sos: NDArray[np.float64],
    base_rate: NDArray[np.float64],
    base_rate_dot: NDArray[np.float64],
    rate_bias: NDArray[np.float64],
    drift_coefficient: NDArray[np.float64],
    drift_exponent: NDArray[np.float64],
    noise_scale: NDArray[np.float64],
    keys: NDArray[np.uint64],
    step_index0: int,
    step: float,
    rate_range: float,
    decimation: int,
    nominal_scale_factor: complex,
    ratio_scale_factor: NDArray[np.complex128],
    ratio_at_rest: NDArray[np.complex128],
    out_raw_rate: NDArray[np.float64],
    out_rate: NDArray[np.float64],
    out_quadrature: NDArray[np.float64],
    out_sense: NDArray[np.complex128],
    out_drive: NDArray[np.complex128],
    out_sense_filtered: NDArray[np.complex128],
    out_drive_filtered: NDArray[np.complex128],
    out_rate_felt: NDArray[np.float64],
    carrier: NDArray[np.float64],
    saturation_count: NDArray[np.int64],
) -> None:
    """Advance every instance by ``base_rate.shape[1]`` steps of length ``step``, in place.

    Shapes: N instances, K steps, K/decimation output samples. step_map (N, P+2, 6, 8) from
    :func:`pack_step_map`; drive_rotation (N, 2, 2); state (N, 4) and oscillator (N, 2) = (sin, cos) of
    the drive phase, updated; filter_state (N, 4) complex, the biquad's two delays for sense and drive,
    updated; sos (6,) one biquad section b0 b1 b2 a0 a1 a2 with a0 = 1; base_rate and base_rate_dot
    (1 or N, K) [rad/s, rad/s²] at step midpoints; rate_bias, drift_coefficient [rad/s], drift_exponent
    [1/s], noise_scale (σ2/√h, rad/s) and keys (N,); step_index0 is the global index of the first step
    (time origin of the drift, counter of the noise). Outputs per output sample (N, K/decimation): mean
    demodulated sense and drive phasors over the output period, low-passed phasors at its end, mean felt
    rate; and from them the raw rate (over the complex nominal sense scale factor), the calibrated rate
    and the quadrature (from the instance's ratio scale factor and ratio at rest, shape (N,) complex).
    carrier (N, 2, K) receives the drive and sense pick-offs at each step start, or is (N, 2, 0).
    """
    n = state.shape[0]
    n_orders = step_map.shape[1] - 1
    n_steps = base_rate.shape[1]
    shared_rate = base_rate.shape[0] == 1
    record_carrier = carrier.shape[2] > 0
    inv_range = 1.0 / rate_range
    b0, b1, b2, a1, a2 = sos[0], sos[1], sos[2], sos[4], sos[5]
    inv_decimation = 1.0 / decimation
    nominal_conj = nominal_scale_factor.conjugate()
    inv_nominal = 1.0 / abs(nominal_scale_factor)
    for i in prange(n):
        coefficients = step_map[i]
        x0 = state[i, 0]
        x1 = state[i, 1]
        x2 = state[i, 2]
        x3 = state[i, 3]
        x4 = oscillator[i, 0]
        x5 = oscillator[i, 1]
        r00 = drive_rotation[i, 0, 0]
        r01 = drive_rotation[i, 0, 1]
        r10 = drive_rotation[i, 1, 0]
        r11 = drive_rotation[i, 1, 1]
        ws1 = filter_state[i, 0]
        ws2 = filter_state[i, 1]
        wd1 = filter_state[i, 2]
        wd2 = filter_state[i, 3]
        row = np.int64(0) if shared_rate else np.int64(i)
        sf_conj = ratio_scale_factor[i].conjugate()
        inv_sf_sq = 1.0 / (abs(ratio_scale_factor[i]) ** 2)
        rest = ratio_at_rest[i]
        noisy = noise_scale[i] != 0.0
        drifting = drift_coefficient[i] != 0.0
        spare = 0.0
        sum_sense = 0.0j
        sum_drive = 0.0j
        sum_rate = 0.0
        pending = 0
        m = 0
        for k in range(n_steps):
            index = step_index0 + k
            omega = base_rate[row, k] + rate_bias[i]
            if drifting:
                omega += drift_coefficient[i] * (math.exp(drift_exponent[i] * (index + 0.5) * step) - 1.0)
            if noisy:
                # Box-Muller gives a pair per two consecutive indices: reuse the second within a call.
                if (index & 1) == 0 or k == 0:
                    first, second = _normal_pair(keys[i], np.int64(index))
                    omega += noise_scale[i] * (first if (index & 1) == 0 else second)
                    spare = second
                else:
                    omega += noise_scale[i] * spare
            if omega > rate_range:
                omega = rate_range
                saturation_count[i] += 1
            elif omega < -rate_range:
                omega = -rate_range
                saturation_count[i] += 1
            u = omega * inv_range
            omega_dot = base_rate_dot[row, k]
            if record_carrier:
                carrier[i, 0, k] = x0
                carrier[i, 1, k] = x1

            # One pass gives the new state and this step's demodulation integrals: rows of the packed
            # map weighted by u^o·x_j (and Ω'·x_j for the Euler term).
            # Scalar accumulators and state: the compiler keeps them in registers (arrays would alias
            # step_map and be reloaded on every multiply-add).
            acc0 = acc1 = acc2 = acc3 = acc4 = acc5 = acc6 = acc7 = 0.0
            power = 1.0
            for o in range(n_orders + 1):
                if o == n_orders:
                    power = omega_dot
                    if power == 0.0:
                        break
                w0 = power * x0
                w1 = power * x1
                w2 = power * x2
                w3 = power * x3
                w4 = power * x4
                w5 = power * x5
                c = coefficients[o]
                acc0 += c[0, 0] * w0 + c[1, 0] * w1 + c[2, 0] * w2 + c[3, 0] * w3 + c[4, 0] * w4 + c[5, 0] * w5
                acc1 += c[0, 1] * w0 + c[1, 1] * w1 + c[2, 1] * w2 + c[3, 1] * w3 + c[4, 1] * w4 + c[5, 1] * w5
                acc2 += c[0, 2] * w0 + c[1, 2] * w1 + c[2, 2] * w2 + c[3, 2] * w3 + c[4, 2] * w4 + c[5, 2] * w5
                acc3 += c[0, 3] * w0 + c[1, 3] * w1 + c[2, 3] * w2 + c[3, 3] * w3 + c[4, 3] * w4 + c[5, 3] * w5
                acc4 += c[0, 4] * w0 + c[1, 4] * w1 + c[2, 4] * w2 + c[3, 4] * w3 + c[4, 4] * w4 + c[5, 4] * w5
                acc5 += c[0, 5] * w0 + c[1, 5] * w1 + c[2, 5] * w2 + c[3, 5] * w3 + c[4, 5] * w4 + c[5, 5] * w5
                acc6 += c[0, 6] * w0 + c[1, 6] * w1 + c[2, 6] * w2 + c[3, 6] * w3 + c[4, 6] * w4 + c[5, 6] * w5
                acc7 += c[0, 7] * w0 + c[1, 7] * w1 + c[2, 7] * w2 + c[3, 7] * w3 + c[4, 7] * w4 + c[5, 7] * w5
                power *= u
            # The integrals are referred to the drive phase at the step start: multiply by exp(−iωd·t_k).
            phase = complex(x5, -x4)
            zs = phase * complex(acc4, acc5)
            zd = phase * complex(acc6, acc7)

            # Second-order low-pass (transposed direct form II), state carried across calls.
            ys = b0 * zs + ws1
            ws1 = b1 * zs - a1 * ys + ws2
            ws2 = b2 * zs - a2 * ys
            yd = b0 * zd + wd1
            wd1 = b1 * zd - a1 * yd + wd2
            wd2 = b2 * zd - a2 * yd
            sum_sense += zs
            sum_drive += zd
            sum_rate += omega
            pending += 1
            if pending == decimation:
                pending = 0
                out_sense[i, m] = sum_sense * inv_decimation
                out_drive[i, m] = sum_drive * inv_decimation
                out_rate_felt[i, m] = sum_rate * inv_decimation
                out_sense_filtered[i, m] = ys
                out_drive_filtered[i, m] = yd
                # Rate estimates, as in gyro_sim.core.demodulation (raw_rate, calibrated_rate,
                # quadrature_rate), inlined because they cost more than the step in numpy.
                mean_sense = sum_sense * inv_decimation
                projection = (mean_sense * nominal_conj).real
                magnitude = math.sqrt(mean_sense.real**2 + mean_sense.imag**2) * inv_nominal
                out_raw_rate[i, m] = magnitude if projection >= 0.0 else -magnitude
                # ys/yd as ys·conj(yd)/|yd|²: one real division instead of a guarded complex one.
                drive_power = yd.real * yd.real + yd.imag * yd.imag
                # Before the drive has moved at all (the very first step from rest) there is no ratio.
                ratio = ys * yd.conjugate() * (1.0 / drive_power) if drive_power > 0.0 else rest
                out_rate[i, m] = ((ratio - rest) * sf_conj).real * inv_sf_sq
                out_quadrature[i, m] = (ratio * sf_conj).imag * inv_sf_sq
                sum_sense = 0.0j
                sum_drive = 0.0j
                sum_rate = 0.0
                m += 1

            s_next = r00 * x4 + r01 * x5
            c_next = r10 * x4 + r11 * x5
            x0 = acc0
            x1 = acc1
            x2 = acc2
            x3 = acc3
            x4 = s_next
            x5 = c_next
            if (index + 1) % _RENORMALISE_EVERY == 0:
                # Keep the drive oscillator on the unit circle (rounding drifts its amplitude); tied to
                # the global step index so that chunking a run differently changes no bit.
                norm = math.sqrt(x4 * x4 + x5 * x5)
                x4 /= norm
                x5 /= norm
        state[i, 0] = x0
        state[i, 1] = x1
        state[i, 2] = x2
        state[i, 3] = x3
        oscillator[i, 0] = x4
        oscillator[i, 1] = x5
        filter_state[i, 0] = ws1
        filter_state[i, 1] = ws2
        filter_state[i, 2] = wd1
        filter_state[i, 3] = wd2
