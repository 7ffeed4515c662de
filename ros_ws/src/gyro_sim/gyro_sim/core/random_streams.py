"""Counter-based standard normals: instance i's number k depends on (key_i, k) only.

A SplitMix64 hash of the instance key and the counter gives two 53-bit uniforms, and Box-Muller turns
them into two normals. The logarithm, sine and cosine are written out here as polynomials (accurate to a
few units in the last place) instead of libm calls, so that the stepping kernel's loop over eight
instances compiles to SIMD instructions: a libm call per lane would cost more than the whole step.

Because no state is carried, a batch of 10 and a batch of 1000 give instance i the same numbers, and
splitting a run into calls of any length changes no bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from gyro_sim.core.simd import bits_to_float, float_to_bits

__all__ = ["GOLDEN", "SPLIT_PAIRS", "normal_pair", "standard_normals"]

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_MANTISSA = np.uint64(0x000FFFFFFFFFFFFF)
_ONE_BITS = np.uint64(0x3FF0000000000000)
_INV_2_53 = 1.0 / 9007199254740992.0
_SQRT2 = math.sqrt(2.0)
_LN2_HI = 6.93147180369123816490e-01  # ln 2 split so that e·_LN2_HI is exact for |e| < 2^11
_LN2_LO = 1.90821492927058770002e-10
_HALF_PI = 0.5 * math.pi
# Series coefficients, highest power first (Horner): 2·atanh(s)/(2s) = Σ z^k/(2k+1) in z = s², k ≤ 11;
# (x − sin x)/x³ = Σ (−1)^k x^2k/(2k+3)!, k ≤ 7; (1 − cos x)/x² = Σ (−1)^k x^2k/(2k+2)!, k ≤ 8.
_ATANH_SERIES = tuple(1.0 / (2 * k + 1) for k in range(11, 0, -1))
_SIN_SERIES = tuple((-1.0) ** k / math.factorial(2 * k + 3) for k in range(7, -1, -1))
_COS_SERIES = tuple((-1.0) ** k / math.factorial(2 * k + 2) for k in range(8, -1, -1))


@njit(cache=True, inline="always")
def _mix64(z: np.uint64) -> np.uint64:
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


@njit(cache=True, inline="always")
def _horner(x: float, coefficients: tuple[float, ...]) -> float:
    acc = 0.0
    for c in coefficients:
        acc = acc * x + c
    return acc


@njit(cache=True, inline="always")
def _log_unit(u: float) -> float:
    """ln u for 0 < u ≤ 1 (normal numbers): exponent split off, atanh series on [1/√2, √2]."""
    bits = float_to_bits(u)
    exponent = np.int64(bits >> np.uint64(52)) - 1023
    m = bits_to_float((bits & _MANTISSA) | _ONE_BITS)  # in [1, 2)
    high = m > _SQRT2
    m = 0.5 * m if high else m
    exponent = exponent + 1 if high else exponent
    s = (m - 1.0) / (m + 1.0)  # |s| ≤ 0.1716
    z = s * s
    # 2·atanh(s) = 2s·Σ z^k/(2k+1); the terms beyond z^11 are below 1e-18 of the sum.
    series = _horner(z, _ATANH_SERIES)
    log_m = 2.0 * s + 2.0 * s * z * series
    e = float(exponent)
    return e * _LN2_HI + (log_m + e * _LN2_LO)


@njit(cache=True, inline="always")
def _sincos_turns(t: float) -> tuple[float, float]:
    """(sin 2πt, cos 2πt) for 0 ≤ t < 1: quadrant from 4t (exact), Taylor series on |x| ≤ π/4."""
    four_t = 4.0 * t
    quadrant = np.int64(four_t + 0.5)
    x = (four_t - float(quadrant)) * _HALF_PI
    x2 = x * x
    # Taylor terms through x^17 and x^18: the first neglected one is below 1.2e-19 at |x| = π/4.
    sin_p = _horner(x2, _SIN_SERIES)
    sin_x = x - x * x2 * sin_p  # x − x³/3! + x⁵/5! − …
    cos_p = _horner(x2, _COS_SERIES)
    cos_x = 1.0 - x2 * cos_p
    # Quadrant q: sin(qπ/2 + x), cos(qπ/2 + x) from sin x, cos x by a swap and signs (selects, no branches).
    swap = (quadrant & 1) == 1
    sine_sign = 1.0 - float(quadrant & 2)
    cosine_sign = 1.0 - float((quadrant + 1) & 2)
    sine = sine_sign * (cos_x if swap else sin_x)
    cosine = cosine_sign * (sin_x if swap else cos_x)
    return sine, cosine


SPLIT_PAIRS = np.uint64(1 << 62)
"""First pair counter of the two-normals-per-sample scheme: sample k takes pair SPLIT_PAIRS + k (both of its
normals), apart from the one-normal scheme's pairs k >> 1, so that a stream switching schemes never reuses
a normal (:mod:`gyro_sim.core.errors.innovations`)."""


@njit(cache=True, inline="always")
def normal_pair(key: np.uint64, pair: np.uint64) -> tuple[float, float]:
    """Standard normals 2·pair and 2·pair + 1 of the stream ``key``."""
    h1 = _mix64(key + (np.uint64(2) * pair + np.uint64(1)) * GOLDEN)
    h2 = _mix64(key + (np.uint64(2) * pair + np.uint64(2)) * GOLDEN)
    u1 = (float(h1 >> np.uint64(11)) + 0.5) * _INV_2_53  # in (0, 1): the logarithm never sees 0
    u2 = float(h2 >> np.uint64(11)) * _INV_2_53  # in [0, 1)
    radius = math.sqrt(-2.0 * _log_unit(u1))
    sine, cosine = _sincos_turns(u2)
    return radius * cosine, radius * sine


@njit(cache=True, parallel=True)
def standard_normals(keys: NDArray[np.uint64], first_index: int, count: int) -> NDArray[np.float64]:
    """The normals the stepping kernel uses: shape (len(keys), count), numbers first_index.. of each stream."""
    out = np.empty((keys.shape[0], count))
    for i in prange(keys.shape[0]):
        for k in range(count):
            index = first_index + k
            first, second = normal_pair(keys[i], np.uint64(index >> 1))
            out[i, k] = second if index & 1 else first
    return out
