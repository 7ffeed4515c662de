"""Variance of the two published rates due to the white rate noise: the Imu angular_velocity_covariance.

Both variances are :func:`gyro_sim.core.demodulation.rate_noise_variance` (``imu/data`` with the
demodulator bandwidth, ``imu/data_raw`` with the output period's moving average and the raw channel's
uncalibrated gain); they are linear in σ2², so they are computed once per distinct instance at σ2 = 1
and scaled. Only the white-noise part: bias and drift are deterministic per instance and not in the
covariance.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gyro_sim.core.demodulation import rate_noise_variance
from gyro_sim.core.resonators import GyroStateSpace

__all__ = ["RateNoiseModel"]


class RateNoiseModel:
    """Per-instance variance of ``imu/data`` and ``imu/data_raw`` per unit noise density squared.

    Parameters
    ----------
    ss : GyroStateSpace
        The instances' state-space models.
    step : float
        Integration step h [s].
    decimation : int
        Steps per output sample.
    bandwidth : float
        Demodulator low-pass bandwidth [Hz].
    nominal_scale_factor : complex
        Sense phasor per unit rate of the design [m/(rad/s)], the raw channel's divisor.

    Attributes
    ----------
    unit_demodulated, unit_raw : ndarray, shape (N,)
        Output variances for σ2 = 1 (rad/s)/√Hz [(rad/s)²].
    raw_gain : ndarray, shape (N,)
        |SF_instance|/|SF_nominal|: the raw rate per unit true rate (without quadrature).
    """

    def __init__(
        self, ss: GyroStateSpace, step: float, decimation: int, bandwidth: float, nominal_scale_factor: complex
    ) -> None:
        # Instances with identical parameters share one computation (a batch is often a few designs).
        table = np.stack([ss.parameters[name] for name in sorted(ss.parameters)], axis=1)
        unique, inverse = np.unique(table, axis=0, return_inverse=True)
        first = np.array([np.flatnonzero(inverse.ravel() == k)[0] for k in range(unique.shape[0])])
        distinct = ss.select(first)
        demodulated = rate_noise_variance(distinct, 1.0, step, bandwidth, decimation=decimation)
        raw = rate_noise_variance(
            distinct, 1.0, step, None, decimation=decimation, nominal_scale_factor=nominal_scale_factor
        )
        raw_gain = np.abs(distinct.sense_scale_factor()) / abs(nominal_scale_factor)
        self.unit_demodulated: NDArray[np.float64] = demodulated[inverse.ravel()]
        self.unit_raw: NDArray[np.float64] = raw[inverse.ravel()]
        self.raw_gain: NDArray[np.float64] = raw_gain[inverse.ravel()]

    def variances(self, noise_density: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(demodulated, raw) variances [(rad/s)²] for per-instance densities σ2 [(rad/s)/√Hz]."""
        density_sq = np.asarray(noise_density, dtype=np.float64) ** 2
        return self.unit_demodulated * density_sq, self.unit_raw * density_sq
