"""Variance of the two published rates due to the white rate noise: the Imu angular_velocity_covariance.

The rate noise σ2·ζ(t) of thesis eq. 2.10 (density σ2 [(rad/s)/√Hz]) reaches each output through a linear
response H(f) — the resonator's envelope, the step hold and the integrate-and-dump, and for ``imu/data``
the demodulator low-pass — given by :func:`gyro_sim.core.demodulation.rate_response`. The output variance
is σ2²·2∫|H(f)|²df over the step's Nyquist band, linear in σ2², so the integral is computed once per
instance at σ2 = 1 and scaled.

- ``imu/data`` (demodulated): exactly :func:`gyro_sim.core.demodulation.rate_noise_variance` with the
  demodulator bandwidth (the sample is the low-pass output at the sample instant). The unfiltered
  response is computed once and the low-pass applied to it, which gives the same integral (checked in
  the tests) at half the cost.
- ``imu/data_raw``: the raw rate is the magnitude of the mean sense phasor over the output period over
  the nominal scale factor. Its response is the core's unfiltered response (bandwidth None, normalised to
  the instance's own calibrated scale factor) times the raw channel's gain g = |SF_instance|/|SF_nominal|
  (its uncalibrated scale-factor error) times the moving average over the ``decimation`` steps of the
  output period, |(1/D)·Σ_m exp(−i2πf·m·h)|². Leaving the average out overstates the raw noise (by 30 %
  in standard deviation for the ring at decimation 5), leaving g out by 1/g (27 % at ϑ = 3.9e-4). This is
  the small-signal variance for rates well above the quadrature: a raw channel dominated by quadrature is
  not linear in the rate.

Instances with identical parameters share one computation. Only the white-noise part: bias and drift are
deterministic per instance and not in the covariance.
"""

from __future__ import annotations

import numpy as np
import scipy.signal
from numpy.typing import ArrayLike, NDArray

from gyro_sim.core.demodulation import lowpass_section, rate_response
from gyro_sim.core.resonators import GyroStateSpace

__all__ = ["RateNoiseModel", "moving_average_gain"]

POINTS = 4096  # frequency points over the step's Nyquist band, as the core's rate_noise_variance


def moving_average_gain(frequency: ArrayLike, step: float, decimation: int) -> NDArray[np.float64]:
    """|(1/D)·Σ_m exp(−i2πf·m·h)|² = (sin(D·x)/(D·sin x))² with x = π·f·h, for f up to 1/(2h)."""
    x = np.pi * np.asarray(frequency, dtype=np.float64) * step
    safe = np.where(x == 0.0, 1.0, np.sin(x))
    return np.where(x == 0.0, 1.0, np.sin(decimation * x) / (decimation * safe)) ** 2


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
        table = np.stack([ss.parameters[name] for name in sorted(ss.parameters)], axis=1)
        unique, inverse = np.unique(table, axis=0, return_inverse=True)
        first = np.array([np.flatnonzero(inverse.ravel() == k)[0] for k in range(unique.shape[0])])
        distinct = ss.select(first)
        f = np.linspace(0.0, 0.5 / step, POINTS)
        unfiltered = np.abs(rate_response(distinct, f, step, None)) ** 2
        _, lowpass = scipy.signal.sosfreqz(lowpass_section(bandwidth, step)[None, :], worN=f, fs=1.0 / step)
        demodulated = 2.0 * np.trapezoid(unfiltered * np.abs(lowpass) ** 2, f, axis=-1)
        raw_gain = np.abs(distinct.sense_scale_factor()) / abs(nominal_scale_factor)
        raw = raw_gain**2 * 2.0 * np.trapezoid(unfiltered * moving_average_gain(f, step, decimation), f, axis=-1)
        self.unit_demodulated: NDArray[np.float64] = demodulated[inverse.ravel()]
        self.unit_raw: NDArray[np.float64] = raw[inverse.ravel()]
        self.raw_gain: NDArray[np.float64] = raw_gain[inverse.ravel()]

    def variances(self, noise_density: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(demodulated, raw) variances [(rad/s)²] for per-instance densities σ2 [(rad/s)/√Hz]."""
        density_sq = np.asarray(noise_density, dtype=np.float64) ** 2
        return self.unit_demodulated * density_sq, self.unit_raw * density_sq
