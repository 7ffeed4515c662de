"""Bandwidth and phase: a sine sweep, gain and phase against frequency, −3 dB bandwidth and group delay.

Procedure: the devices are driven with Ω = A·sin(2πft), A = ``amplitude_fraction``·full scale, at
log-spaced frequencies from ``f_min`` to the smaller of 3× the demodulator bandwidth and 0.4× the output
rate; at each the record starts after the settling time and spans whole cycles (at least ``cycles`` and
2 s). Sine, cosine and constant are fitted to the output at its sample times (each sample stamped at the
end of its period, like the node's header stamp); the complex gain is (a + ib)/A for the fit a·sin + b·cos.
Then five frequencies between the two sweep points that bracket |G| = 1/√2 refine the crossing, and the
−3 dB bandwidth is the root of a cubic in (log f, log |G|) through the two points each side of it.
Group delay: −Δφ/(2πΔf) between the two lowest frequencies.

The bracket is the population's one decision (all devices sit on one rate table): the first sweep point
where the devices' median gain is below 1/√2 (:func:`refinement_bracket`). A population measured in
instance ranges takes it once over all devices (``bracket``, :mod:`gyro_uq.characterize.ranges`); every
other number is per device and computed from that device's data alone.

Reference: :func:`gyro_sim.core.demodulation.rate_response` of each device's state space, the model's
documented small-signal response (resonator envelope, input hold, integrate-and-dump stamped at the end of
the step, Butterworth low-pass); its −3 dB point found by root finding and its group delay over the
same two frequencies.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from gyro_sim.core.demodulation import rate_response
from gyro_sim.core.rate_profiles import SinusoidalRate
from gyro_sim.core.resonators import GyroStateSpace
from gyro_uq.characterize._plotting import pyplot
from gyro_uq.characterize.bench_device import BenchDevice
from gyro_uq.characterize.errors import CharacterizationError
from gyro_uq.characterize.row_fits import least_squares_rows

__all__ = ["BandwidthResult", "model_bandwidth", "plot_bandwidth", "refinement_bracket", "run_bandwidth"]

_HALF_POWER = 1.0 / np.sqrt(2.0)


@dataclasses.dataclass(frozen=True)
class BandwidthResult:
    """Sine sweep of D devices.

    Attributes
    ----------
    frequency : ndarray, shape (F,)
        Sweep frequencies [Hz], increasing.
    gain : ndarray, shape (D, F), complex
        Measured complex gain (calibrated rate over input rate).
    model_gain : ndarray, shape (D, F), complex
        ``rate_response`` at the same frequencies.
    bandwidth, model_bandwidth : ndarray, shape (D,)
        −3 dB bandwidth measured and of the model [Hz].
    group_delay, model_group_delay : ndarray, shape (D,)
        Low-frequency group delay measured and of the model [s].
    sweep_frequency : ndarray, shape (P,)
        The sweep points before the refinement [Hz].
    sweep_magnitude : ndarray, shape (D, P)
        |G| there (the bracket's data).
    bracket : int
        The refinement lies between sweep points ``bracket`` − 1 and ``bracket``.
    """

    frequency: NDArray[np.float64]
    gain: NDArray[np.complex128]
    model_gain: NDArray[np.complex128]
    bandwidth: NDArray[np.float64]
    model_bandwidth: NDArray[np.float64]
    group_delay: NDArray[np.float64]
    model_group_delay: NDArray[np.float64]
    sweep_frequency: NDArray[np.float64]
    sweep_magnitude: NDArray[np.float64]
    bracket: int


def _measure(
    dut: BenchDevice, frequency: float, amplitude: float, cycles: int, progress: Callable[[int], None] | None
) -> NDArray[np.complex128]:
    settle = dut.settling_time
    span = np.ceil(max(cycles, 2.0 * frequency)) / frequency
    record = dut.run(SinusoidalRate(amplitude, frequency), settle + span, progress=progress)
    keep = record.time > settle
    t = record.time[keep]
    w = 2.0 * np.pi * frequency
    design = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    coefficients = least_squares_rows(design, record.rate[:, keep])
    return np.asarray((coefficients[:, 0] + 1j * coefficients[:, 1]) / amplitude, dtype=np.complex128)


def _distinct_state_spaces(dut: BenchDevice) -> tuple[list[GyroStateSpace], NDArray[np.intp]]:
    """One single-device state space per distinct device, and each device's index into that list.

    The bench fixes the resonator values of the device file, so a population has one. The model's numbers
    of a device are computed on its own one-device state space: the same, to the last bit, whatever devices
    are beside it (``rate_response`` over many devices rounds its products over the device axis with them).
    """
    ss = dut.state_space
    fingerprint = np.concatenate(
        [ss.a0.reshape(ss.count, -1), ss.a_rate.reshape(ss.count, -1), ss.force_input, ss.drive_frequency[:, None]],
        axis=1,
    )
    _, first, which = np.unique(fingerprint, axis=0, return_index=True, return_inverse=True)
    return [ss.select([i]) for i in first], np.asarray(which).ravel()


def model_bandwidth(dut: BenchDevice, f_max: float) -> NDArray[np.float64]:
    """−3 dB frequency of each device's ``rate_response`` [Hz] (root of |G| − 1/√2 below ``f_max``).

    Devices with the same state space (the bench fixes the resonator values of the device file, so all of a
    population) share one root search.
    """
    step = dut.step
    bw = dut.device.demodulator_bandwidth
    spaces, which = _distinct_state_spaces(dut)
    roots = []
    for one in spaces:

        def excess(f: float, one: GyroStateSpace = one) -> float:
            return float(np.abs(rate_response(one, [f], step, bw))[0, 0]) - _HALF_POWER

        roots.append(np.nan if excess(f_max) > 0 else scipy.optimize.brentq(excess, 1e-3, f_max, xtol=1e-6, rtol=1e-10))
    return np.asarray(roots)[which]


def refinement_bracket(
    sweep_frequency: NDArray[np.float64], sweep_magnitude: NDArray[np.float64], *, provisional: bool = False
) -> int:
    """Index k of the first sweep point where the devices' median |G| is below 1/√2: refine between k − 1 and k.

    Parameters
    ----------
    sweep_frequency : ndarray, shape (P,)
        The sweep points [Hz].
    sweep_magnitude : ndarray, shape (D, P)
        |G| of every device there.
    provisional : bool
        Where the median does not cross 1/√2 inside the sweep, return the nearest bracket (1 or P − 1)
        instead of raising: the choice of one instance range, which the population's decision replaces.

    Raises
    ------
    CharacterizationError
        The sweep does not bracket the −3 dB point (unless ``provisional``).
    """
    magnitude = np.median(sweep_magnitude, axis=0)
    below = np.flatnonzero(magnitude < _HALF_POWER)
    if below.size and below[0] > 0:
        return int(below[0])
    if provisional:
        return 1 if below.size else magnitude.size - 1
    f_min, f_max = float(sweep_frequency[0]), float(sweep_frequency[-1])
    raise CharacterizationError(
        f"the sweep {f_min:g}–{f_max:g} Hz does not bracket the −3 dB point (|G| = {magnitude.round(3)}); "
        "allowed: a device whose bandwidth lies inside the sweep (lower f_min or raise the output rate)"
    )


def run_bandwidth(
    dut: BenchDevice,
    points: int = 8,
    f_min: float = 0.5,
    amplitude_fraction: float = 0.1,
    cycles: int = 10,
    *,
    bracket: int | None = None,
    provisional: bool = False,
    progress: Callable[[int], None] | None = None,
) -> BandwidthResult:
    """Sine sweep and refinement at the −3 dB crossing (see the module docstring).

    ``bracket`` (1 … points − 1) refines between those sweep points, as the population decided; None
    decides from these devices (:func:`refinement_bracket`, with ``provisional`` passed on).
    """
    f_max = min(3.0 * dut.device.demodulator_bandwidth, 0.4 * dut.output_rate)
    if points < 4 or not (0.0 < f_min < f_max):
        raise CharacterizationError(
            f"sine sweep points={points!r}, f_min={f_min!r} Hz; allowed: >= 4 points and 0 < f_min < {f_max:g} Hz"
        )
    if bracket is not None and not (isinstance(bracket, int | np.integer) and 1 <= bracket < points):
        raise CharacterizationError(f"refinement bracket={bracket!r}; allowed: a whole number from 1 to {points - 1}")
    amplitude = amplitude_fraction * dut.device.rate_range
    sweep = np.geomspace(f_min, f_max, points)
    frequency = list(sweep)
    gains = [_measure(dut, f, amplitude, cycles, progress) for f in frequency]
    sweep_magnitude = np.abs(np.stack(gains, axis=1))
    k = refinement_bracket(sweep, sweep_magnitude, provisional=provisional) if bracket is None else int(bracket)
    refine = np.geomspace(frequency[k - 1], frequency[k], 7)[1:-1]
    frequency += list(refine)
    gains += [_measure(dut, f, amplitude, cycles, progress) for f in refine]
    order = np.argsort(frequency)
    f = np.asarray(frequency)[order]
    gain = np.stack(gains, axis=1)[:, order]
    bandwidth = np.array([_crossing(f, np.abs(g)) for g in gain])
    spaces, which = _distinct_state_spaces(dut)
    step, low_pass = dut.step, dut.device.demodulator_bandwidth
    model = np.stack([rate_response(one, f, step, low_pass)[0] for one in spaces])[which]
    phase = np.unwrap(np.angle(gain), axis=1)
    model_phase = np.unwrap(np.angle(model), axis=1)
    delay = -(phase[:, 1] - phase[:, 0]) / (2.0 * np.pi * (f[1] - f[0]))
    model_delay = -(model_phase[:, 1] - model_phase[:, 0]) / (2.0 * np.pi * (f[1] - f[0]))
    return BandwidthResult(
        f, gain, model, bandwidth, model_bandwidth(dut, f_max), delay, model_delay, sweep, sweep_magnitude, k
    )


def _crossing(f: NDArray[np.float64], magnitude: NDArray[np.float64]) -> float:
    """|G| = 1/√2 by a cubic in (log f, log |G|) through the two points each side of the first crossing.

    A straight line between the bracketing points alone is biased by the curvature of the roll-off: 1.2 %
    low on the ring at its 200 Hz step with the refined grid (points 18 % apart); the cubic leaves 0.06 %.
    """
    below = np.flatnonzero(magnitude < _HALF_POWER)
    if below.size == 0 or below[0] == 0:
        return float("nan")
    k = int(below[0])
    near = slice(max(0, k - 2), min(f.size, k + 2))
    x, y = np.log(f[near]), np.log(magnitude[near]) - np.log(_HALF_POWER)
    polynomial = np.polynomial.Polynomial.fit(x, y, min(3, x.size - 1))
    root = scipy.optimize.brentq(polynomial, np.log(f[k - 1]), np.log(f[k]))
    return float(np.exp(root))


def plot_bandwidth(result: BandwidthResult, name: str, path: Path) -> Path:
    """Bode plot: measured gain and phase against the model's ``rate_response`` [PNG]."""
    plt = pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    top.semilogx(result.frequency, 20 * np.log10(np.abs(result.gain[:50].T)), "o", ms=3, alpha=0.6)
    top.semilogx(result.frequency, 20 * np.log10(np.abs(result.model_gain[0])), "k-", lw=1, label="rate_response")
    top.axhline(-3.0103, color="0.5", ls=":")
    top.axvline(float(np.mean(result.bandwidth)), color="C3", ls="--", label="measured −3 dB")
    top.set_ylabel("gain [dB]")
    top.legend(fontsize=8)
    bottom.semilogx(result.frequency, np.rad2deg(np.unwrap(np.angle(result.gain[:50]), axis=1).T), "o", ms=3)
    bottom.semilogx(result.frequency, np.rad2deg(np.unwrap(np.angle(result.model_gain[0]))), "k-", lw=1)
    bottom.set_ylabel("phase [°]")
    bottom.set_xlabel("frequency [Hz]")
    for ax in (top, bottom):
        ax.grid(True, which="both", alpha=0.3)
    top.set_title(
        f"{name}: sine sweep, −3 dB at {np.mean(result.bandwidth):.4g} Hz "
        f"(model {np.mean(result.model_bandwidth):.4g} Hz)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
