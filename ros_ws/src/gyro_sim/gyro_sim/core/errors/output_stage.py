"""The output stage: full-scale clipping, then quantization to the output LSB (applied last).

Clipping follows :class:`~gyro_sim.core.simulator.GyroSimulator`'s convention: a symmetric full-scale
range ±``rate_range`` [rad/s] (default :data:`~gyro_sim.core.simulator.DEFAULT_RATE_RANGE`, ±2000 °/s),
values beyond it set to the limit and counted per instance. Quantization rounds to the nearest multiple
of the LSB q [rad/s] (ties to even); the largest code is ⌊rate_range/q⌋, so a clipped sample stays on the
grid and inside the range. q = 0 means no quantization.

Both run in one compiled pass per instance (the arithmetic of ``np.clip`` and ``np.rint`` in the same order,
so the bits are numpy's): at 10,000 instances and 1 kHz the numpy version's temporaries cost as much as the
resonator physics.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike, NDArray

from gyro_sim.core.parameters import check_range
from gyro_sim.core.simulator import DEFAULT_RATE_RANGE

__all__ = ["clip_and_quantize"]


@njit(cache=True, parallel=True, error_model="numpy")
def _clip_and_round(
    values: NDArray[np.float64],
    lsb: NDArray[np.float64],
    full_scale: float,
    out: NDArray[np.float64],
    saturated: NDArray[np.int64],
) -> None:
    # Comparisons, not min/max: a NaN passes through unclipped and uncounted, as in np.clip.
    for i in prange(values.shape[0]):
        q = lsb[i]
        top = np.floor(full_scale / q) if q > 0.0 else 0.0
        clipped = 0
        for k in range(values.shape[1]):
            v = values[i, k]
            if abs(v) > full_scale:
                clipped += 1
            if v > full_scale:
                v = full_scale
            elif v < -full_scale:
                v = -full_scale
            if q > 0.0:
                code = np.rint(v / q)
                if code > top:
                    code = top
                elif code < -top:
                    code = -top
                v = code * q
            out[i, k] = v
        saturated[i] = clipped


def clip_and_quantize(
    rate: ArrayLike, quantization_step: ArrayLike = 0.0, rate_range: float = DEFAULT_RATE_RANGE
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Clip ``rate`` (N, T) [rad/s] to ±``rate_range`` and round it to the LSB grid.

    Parameters
    ----------
    rate : array, shape (N, T)
    quantization_step : float or array of shape (N,)
        LSB q [rad/s] per instance; 0 leaves the values unrounded.
    rate_range : float
        Full-scale range [rad/s].

    Returns
    -------
    output : ndarray, shape (N, T)
    saturated : ndarray of int, shape (N,)
        Samples clipped per instance.
    """
    full_scale = check_range("rate_range", rate_range, 0.0, None, min_inclusive=False, unit="rad/s")
    values = np.atleast_2d(np.asarray(rate, dtype=np.float64))
    lsb = np.broadcast_to(np.asarray(quantization_step, dtype=np.float64), (values.shape[0],))
    if not (np.all(np.isfinite(lsb)) and np.all(lsb >= 0.0)):
        raise ValueError(f"quantization_step={quantization_step!r} rad/s; allowed: finite values >= 0")
    if np.any(lsb > full_scale):
        raise ValueError(f"quantization_step={quantization_step!r} rad/s exceeds rate_range={full_scale} rad/s")
    out = np.empty(values.shape)
    saturated = np.zeros(values.shape[0], dtype=np.int64)
    _clip_and_round(np.ascontiguousarray(values), np.ascontiguousarray(lsb), float(full_scale), out, saturated)
    return out, saturated
