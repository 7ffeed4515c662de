"""Cross-axis sensitivity of triads: a constant rotation about x, y and z in turn, the response matrix G.

Procedure: the devices are built as triads (:func:`gyro_sim.device.build.build_part` with ``axes="xyz"``,
the single-axis bench's seed and first device index: triad device i of a seed is the same draw in every
instance range; its axes x, y, z are resonator instances 3i … 3i + 2, so its z axis is not the
single-axis device i). After settling at rest they are recorded at rest, then at +r and −r about x, y and
z in turn (r = ``fraction`` · full scale, default 10 %), ``dwell`` seconds each after the settling time
(:attr:`DeviceUnderTest.settling_time`; the bench fixes the resonator values, so a triad's axes settle as
the single-axis devices). The order rest, +x, −x, +y, −y, +z, −z keeps each ± pair adjacent, so a slow bias
drift barely enters their difference. From the calibrated outputs y_b (b = x, y, z):

- response matrix G[b, a] = (ȳ_b(+r about a) − ȳ_b(−r about a)) / (2r): d(output b)/d(rate a); the
  bias, constant over the pair, and every even-order term cancel;
- cross-axis sensitivity C[b, a] = G[b, a] / G[b, b] (b ≠ a; C[b, b] = 1): the output of axis b per unit
  rate about a in units of b's own scale factor. For the emulated part (row b of M·ω feeds axis b, then
  b's own gain S_b) C[b, a] = M[b, a] / M[b, b], whatever S_b;
- the even part (ȳ_b(+r) + ȳ_b(−r))/2 − ȳ_b(rest): what the ± difference removed beside the bias (even
  nonlinearity, bias drift over the record), kept for the datasheet.json.

95 % half-widths: 1.96 standard errors of each dwell mean, from ten block means of the dwell (the blocks
are nearly independent for the white noise; a bias drift within a dwell is only partly seen), propagated
to G (the ± records are independent) and to C = G_ba/G_bb (different records: independent too).

The part's envelope (:func:`cross_axis_bound`): each off-diagonal E_ba is the device file's systematic
value plus a normal draw of standard deviation ``misalignment_stddev`` (docs/error_model.md §Triads), so
|C_ba| <= (|E_ba| + 3σ)/(1 + E_bb) is its 3σ envelope; the largest over the six pairs is the bound. The
largest of six independent 3σ elements exceeds its bound for 1 − (1 − 0.0027)⁶ ≈ 1.6 % of the devices:
a population's datasheet counts them (:mod:`gyro_uq.characterize.figures`, "at_most").
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gyro_sim.core.part import MAX_MISALIGNMENT, GyroPart
from gyro_sim.device import Device
from gyro_sim.device.build import build_part
from gyro_uq.characterize._plotting import pyplot
from gyro_uq.characterize.device_under_test import DeviceUnderTest
from gyro_uq.characterize.errors import CharacterizationError

__all__ = [
    "AXES",
    "OFF_DIAGONAL",
    "CrossAxisResult",
    "cross_axis_bound",
    "cross_axis_envelope",
    "plot_cross_axis",
    "random_misalignment",
    "run_cross_axis",
]

_Z95 = 1.959963984540054
_BLOCKS = 10  # block means per dwell: the standard error of its mean
_CHUNK_SAMPLES = 20_000  # output samples per advance: bounds the (3N, chunk) work arrays
AXES = ("x", "y", "z")
OFF_DIAGONAL = ~np.eye(3, dtype=bool)  # the six (b, a) pairs b ≠ a, row-major: xy, xz, yx, yz, zx, zy


@dataclasses.dataclass(frozen=True)
class CrossAxisResult:
    """Cross-axis test of D triads (index [device, b, a]: output axis b, rotation axis a).

    Attributes
    ----------
    input_rate : float
        r [rad/s], the magnitude of each rotation.
    rest : ndarray, shape (D, 3)
        Mean output of each axis at rest [rad/s].
    response, response_half_width : ndarray, shape (D, 3, 3)
        G[b, a] = d(output b)/d(rate a) and its 95 % half-width (dimensionless).
    sensitivity, sensitivity_half_width : ndarray, shape (D, 3, 3)
        C[b, a] = G[b, a]/G[b, b] (diagonal 1) and its 95 % half-width (diagonal 0), dimensionless.
    even_response : ndarray, shape (D, 3, 3)
        (ȳ_b(+r about a) + ȳ_b(−r about a))/2 − ȳ_b(rest) [rad/s].
    """

    input_rate: float
    rest: NDArray[np.float64]
    response: NDArray[np.float64]
    response_half_width: NDArray[np.float64]
    sensitivity: NDArray[np.float64]
    sensitivity_half_width: NDArray[np.float64]
    even_response: NDArray[np.float64]

    @property
    def largest(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Largest |C[b, a]| over the six pairs per device, and that element's 95 % half-width, shape (D,)."""
        off = np.abs(self.sensitivity[:, OFF_DIAGONAL])  # (D, 6)
        pick = np.argmax(off, axis=1)
        rows = np.arange(off.shape[0])
        return off[rows, pick], self.sensitivity_half_width[:, OFF_DIAGONAL][rows, pick]


def _systematic(device: Device) -> NDArray[np.float64]:
    """The device file's systematic cross-axis matrix E (3, 3); zeros without one."""
    return np.zeros((3, 3)) if device.misalignment is None else np.asarray(device.misalignment, dtype=np.float64)


def random_misalignment(result: CrossAxisResult, device: Device) -> NDArray[np.float64]:
    """The drawn part of each device's off-diagonal E_ba, from the measured C: C_ba·(1 + E_bb) − E_ba, (D, 6).

    E the device file's systematic matrix (its diagonal is not drawn), so this is the draw of standard
    deviation ``misalignment_stddev`` (clipped at ±0.1), six per device in :data:`OFF_DIAGONAL` order.
    """
    e = _systematic(device)
    measured = result.sensitivity * (1.0 + np.diag(e))[None, :, None]
    return (measured - e[None, :, :])[:, OFF_DIAGONAL]


def cross_axis_envelope(device: Device) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The part's 3σ interval of each C[b, a]: ((E_ba ∓ 3σ) clipped to ±0.1)/(1 + E_bb), (low, high) of (3, 3).

    E the device file's systematic matrix, σ its ``misalignment_stddev`` (the part clips a drawn element to
    ±:data:`~gyro_sim.core.part.MAX_MISALIGNMENT`, so the envelope is clipped too). The diagonal is 1.
    """
    e = _systematic(device)
    spread = 3.0 * device.misalignment_stddev
    scale = (1.0 + np.diag(e))[:, None]
    low = np.clip(e - spread, -MAX_MISALIGNMENT, MAX_MISALIGNMENT) / scale
    high = np.clip(e + spread, -MAX_MISALIGNMENT, MAX_MISALIGNMENT) / scale
    low[~OFF_DIAGONAL] = high[~OFF_DIAGONAL] = 1.0
    return low, high


def cross_axis_bound(device: Device) -> float:
    """The part's 3σ envelope of max over b ≠ a of |C[b, a]|: max (|E_ba| + 3σ)/(1 + E_bb) (module docstring).

    The largest magnitude of :func:`cross_axis_envelope` off the diagonal. 0 for a part without
    misalignment (its datasheet row is then "report").
    """
    low, high = cross_axis_envelope(device)
    return float(np.max(np.maximum(np.abs(low), np.abs(high))[OFF_DIAGONAL]))


def run_cross_axis(
    dut: DeviceUnderTest,
    dwell: float = 10.0,
    fraction: float = 0.1,
    *,
    progress: Callable[[int], None] | None = None,
) -> CrossAxisResult:
    """Rest, then ±``fraction``·full scale about x, y, z in turn, on the DUT's devices as triads.

    Parameters
    ----------
    dut : DeviceUnderTest
        The single-axis bench: its device, seed and first device index (the triads are built from them).
    dwell : float
        Kept record per rotation [s] (after the settling time); at least ten output samples.
    fraction : float
        r / full scale, in (0, 1).
    progress : callable, optional
        Called with output samples × 3 (three resonators per triad) after each chunk.
    """
    samples = round(dwell * dut.output_rate) if np.isfinite(dwell) else 0
    if samples < _BLOCKS:
        raise CharacterizationError(
            f"cross-axis dwell={dwell!r} s; allowed: at least {_BLOCKS} output samples "
            f"({_BLOCKS / dut.output_rate:g} s)"
        )
    if not 0.0 < fraction < 1.0:
        raise CharacterizationError(f"cross-axis rate fraction={fraction!r}; allowed: 0 < fraction < 1 of full scale")
    part = build_part(
        dut.device, dut.devices, dut.seed, axes="xyz", first_device=dut.first_instance, exponential_drift=False
    )
    rate = fraction * dut.device.rate_range
    settle = max(1, round(dut.settling_time * dut.output_rate))
    block = samples // _BLOCKS

    def per_resonator(count: int) -> None:
        if progress is not None:
            progress(3 * count)

    tick = None if progress is None else per_resonator
    _hold(part, np.zeros(3), settle, tick)  # from power-on: the drive amplitude and the filters
    rest_mean, _ = _dwell(part, np.zeros(3), settle, block, tick)
    means: dict[float, list[NDArray[np.float64]]] = {1.0: [], -1.0: []}
    errors: dict[float, list[NDArray[np.float64]]] = {1.0: [], -1.0: []}
    for axis in range(3):
        for sign in (1.0, -1.0):
            omega = np.zeros(3)
            omega[axis] = sign * rate
            mean, error = _dwell(part, omega, settle, block, tick)
            means[sign].append(mean)
            errors[sign].append(error)
    # Stacked along the last axis: [device, b, a], a the rotation axis.
    y_plus, y_minus = np.stack(means[1.0], axis=2), np.stack(means[-1.0], axis=2)
    se_plus, se_minus = np.stack(errors[1.0], axis=2), np.stack(errors[-1.0], axis=2)
    response = (y_plus - y_minus) / (2.0 * rate)
    response_half = _Z95 * np.hypot(se_plus, se_minus) / (2.0 * rate)
    diagonal = np.einsum("dbb->db", response)[:, :, None]
    diagonal_half = np.einsum("dbb->db", response_half)[:, :, None]
    sensitivity = response / diagonal
    sensitivity_half = np.hypot(response_half, sensitivity * diagonal_half) / np.abs(diagonal)
    sensitivity[:, ~OFF_DIAGONAL] = 1.0
    sensitivity_half[:, ~OFF_DIAGONAL] = 0.0
    even = 0.5 * (y_plus + y_minus) - rest_mean[:, :, None]
    return CrossAxisResult(float(rate), rest_mean, response, response_half, sensitivity, sensitivity_half, even)


def _hold(part: GyroPart, omega: NDArray[np.float64], samples: int, progress: Callable[[int], None] | None) -> None:
    """Advance at the constant rate ``omega`` (x, y, z) [rad/s] for ``samples`` output samples, discarded."""
    done = 0
    while done < samples:
        count = min(_CHUNK_SAMPLES, samples - done)
        part.advance(count, _constant(part, omega, count), outputs=("rate",))
        done += count
        if progress is not None:
            progress(count)


def _dwell(
    part: GyroPart,
    omega: NDArray[np.float64],
    settle: int,
    block: int,
    progress: Callable[[int], None] | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Settle at ``omega``, then the mean output per device and axis over ten blocks and its standard error."""
    _hold(part, omega, settle, progress)
    total = _BLOCKS * block
    chunk = max(block, (_CHUNK_SAMPLES // block) * block)
    blocks = []
    done = 0
    while done < total:
        count = min(chunk, total - done)
        out = part.advance(count, _constant(part, omega, count), outputs=("rate",))
        assert out.rate is not None  # asked for in outputs
        d, a, t = out.rate.shape
        blocks.append(out.rate.reshape(d, a, t // block, block).mean(axis=3))
        done += count
        if progress is not None:
            progress(count)
    means = np.concatenate(blocks, axis=2)  # (D, 3, blocks)
    return means.mean(axis=2), means.std(axis=2, ddof=1) / np.sqrt(_BLOCKS)


def _constant(part: GyroPart, omega: NDArray[np.float64], samples: int) -> NDArray[np.float64]:
    """The rate (x, y, z) held over the integration steps of ``samples`` output samples, shape (3, K)."""
    steps = samples * part.simulator.decimation
    return np.repeat(np.asarray(omega, dtype=np.float64)[:, None], steps, axis=1)


def plot_cross_axis(result: CrossAxisResult, device: Device, path: Path) -> Path:
    """The six measured C[b, a] per device with 95 % intervals, beside the part's 3σ envelope of each [PNG, %].

    The configured draw of each device is the emulator's internal state, not something a lab sees: the
    plot shows the measurements and the device file's envelope (:func:`cross_axis_envelope`) only.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    labels = [f"{AXES[b]}←{AXES[a]}" for b in range(3) for a in range(3) if b != a]
    values = result.sensitivity[:50][:, OFF_DIAGONAL] * 100.0
    halves = result.sensitivity_half_width[:50][:, OFF_DIAGONAL] * 100.0
    for index, (value, half) in enumerate(zip(values, halves, strict=True)):
        ax.errorbar(np.arange(6) + 0.03 * index, value, yerr=half, fmt="o", ms=3)
    low, high = cross_axis_envelope(device)
    enveloped = device.misalignment_stddev > 0.0 or device.misalignment is not None
    if enveloped:
        for pair, (lo, hi) in enumerate(zip(low[OFF_DIAGONAL], high[OFF_DIAGONAL], strict=True)):
            ax.hlines([lo * 100.0, hi * 100.0], pair - 0.3, pair + 0.3 + 0.03 * len(values), colors="0.4", lw=0.8)
    ax.set_xticks(range(6), labels)
    ax.set_xlabel("output axis ← rotation axis")
    ax.set_ylabel("cross-axis sensitivity C [%]")
    title = f"{device.name}: triads, ±{np.rad2deg(result.input_rate):.3g} °/s about x, y, z"
    ax.set_title(title + (" (bars: the part's 3σ envelope)" if enveloped else ""), fontsize=9)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
