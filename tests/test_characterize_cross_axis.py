"""Cross-axis sensitivity of triads (gyro_uq.characterize.cross_axis) and the "at most" datasheet comparison.

The reference is the configured truth of the part, not the procedure: the misalignment matrix M (D, 3, 3)
drawn by an identically built triad part (``build_part(axes="xyz")``, ``part.misalignment``), from which
C_ref[b, a] = M[b, a]/M[b, b] (docs/error_model.md §Triads: axis b feels row b of M·ω, then its own
gain). The procedure only sees the published outputs, as a lab would.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gyro_sim.device import Device
from gyro_sim.device.build import build_part
from gyro_uq.characterize.cross_axis import (
    OFF_DIAGONAL,
    CrossAxisResult,
    cross_axis_bound,
    random_misalignment,
    run_cross_axis,
)
from gyro_uq.characterize.device_under_test import DeviceUnderTest, load_bench_device
from gyro_uq.characterize.errors import CharacterizationError
from gyro_uq.characterize.figures import Figure, summarize
from gyro_uq.characterize.runner import cross_axis_figures

SEED, FIRST = 2, 3  # devices 3 and 4 of seed 2: a range that does not start at 0
DWELL = 30.0  # s, the full bench's: C's 95 % half-width is about 3e-5 per element for adis16495
FIXED = ((0.05, 0.01, 0.0), (0.0, 0.0, 0.0), (0.0, -0.002, 0.0))  # systematic E, with a diagonal term


def _triad_device(stddev: float, fixed: tuple[tuple[float, ...], ...] | None = None) -> Device:
    return dataclasses.replace(load_bench_device("adis16495"), misalignment_stddev=stddev, misalignment=fixed)


def _drawn(device: Device, devices: int) -> np.ndarray:
    """M (D, 3, 3) of the same devices, from the part itself."""
    return build_part(device, devices, SEED, axes="xyz", first_device=FIRST, exponential_drift=False).misalignment


def _one(result: CrossAxisResult, index: int) -> CrossAxisResult:
    """Device ``index`` alone (its arrays sliced; the rate is shared)."""
    per_device = {
        f.name: getattr(result, f.name)[index : index + 1] for f in dataclasses.fields(result) if f.name != "input_rate"
    }
    return dataclasses.replace(result, **per_device)


@pytest.fixture(scope="module")
def measured() -> dict[float, tuple[Device, CrossAxisResult]]:
    """adis16495 (its full noise and error model) as triads of 1 and 5 mrad, the 5 mrad one with a fixed E."""
    found = {}
    for stddev, fixed in ((0.001, None), (0.005, FIXED)):
        device = _triad_device(stddev, fixed)
        found[stddev] = (device, run_cross_axis(DeviceUnderTest(device, 2, SEED, first_instance=FIRST), DWELL))
    return found


@pytest.mark.parametrize("stddev", [0.001, 0.005])
def test_measured_cross_axis_is_the_drawn_matrix(measured, stddev) -> None:
    """Measured C equals M[b, a]/M[b, b] of the drawn matrix within 1e-4 (absolute), each of 2 devices.

    Measured here: largest error 5.8e-5, 1.7 half-widths. Power: a transposed matrix (C[a, b] for
    C[b, a]) is off by 1.6–3.1 mrad at 1 mrad and 12–14 mrad at 5 mrad, the wrong triads (first device
    ignored: other draws) by 1.5–13 mrad, a swapped rotation sign by 2|C|: all more than ten times the
    bound; with the fixed E_xx = 0.05 an unnormalised G (C = G_ba) is off by 0.05/1.05·M_xa, 3e-4 and
    6e-4 at the worst element of the two devices. The half-widths are checked not to be too small: every
    error lies within 4 of them.
    """
    device, result = measured[stddev]
    m = _drawn(device, 2)
    reference = m / np.einsum("dbb->db", m)[:, :, None]
    error = (result.sensitivity - reference)[:, OFF_DIAGONAL]
    assert np.max(np.abs(reference[:, OFF_DIAGONAL])) > 0.5 * stddev  # the draws are there to be seen
    assert np.max(np.abs(error)) < 1e-4
    assert np.max(np.abs(error) / result.sensitivity_half_width[:, OFF_DIAGONAL]) < 4.0
    np.testing.assert_array_equal(np.einsum("dbb->db", result.sensitivity), 1.0)
    # The drawn part of E from C and the device file's systematic matrix: M − I − E_fixed off the diagonal.
    fixed = np.zeros((3, 3)) if device.misalignment is None else np.asarray(device.misalignment)
    draws = (m - np.eye(3) - fixed)[:, OFF_DIAGONAL]
    assert np.max(np.abs(random_misalignment(result, device) - draws)) < 1.1e-4
    # G's diagonal is M's times each axis' calibrated scale factor (1 within a few ppm and the noise).
    assert np.max(np.abs(np.einsum("dbb->db", result.response) / np.einsum("dbb->db", m) - 1.0)) < 1e-3


def test_zero_misalignment_gives_no_cross_axis_and_the_bias_cancels() -> None:
    """M = I: every |C[b, a]| < 1e-5, and the rest record reads each axis' own turn-on bias.

    A quiet adis16495 (white noise, bias instability and rate random walk off) keeping its turn-on bias of
    0.05 °/s per axis. Power: an estimate from the + record alone (ȳ_b/r) would read bias/r, about 4e-3;
    a rotation about the wrong axis gives |C| near 1; the wrong triads read other turn-on biases (the rest
    check compares with the turn-on bias of the same instances 3i … 3i + 2 of an identically built part,
    to 1e-9 rad/s of about 1e-3).
    """
    base = load_bench_device("adis16495")
    device = dataclasses.replace(
        base,
        drift_noise={**base.drift_noise, "rate_noise_density": 0.0},
        error_parameters={**base.error_parameters, "bias_instability": 0.0, "rate_random_walk": 0.0},
        misalignment_stddev=0.0,
        misalignment=None,
    )
    result = run_cross_axis(DeviceUnderTest(device, 2, SEED, first_instance=FIRST), 1.0)
    assert np.max(np.abs(result.sensitivity[:, OFF_DIAGONAL])) < 1e-5
    bias = build_part(device, 2, SEED, axes="xyz", first_device=FIRST, exponential_drift=False).errors.turn_on_bias
    assert np.min(np.abs(bias)) > 1e-5
    np.testing.assert_allclose(result.rest, np.reshape(bias, (2, 3)), rtol=0, atol=1e-9)
    assert cross_axis_bound(device) == 0.0
    (row, _) = [summarize(f) for f in cross_axis_figures(device, result)]
    assert row.status == "report"  # a bound of nothing cannot be tested with noise


def test_bound_is_the_envelope_and_a_misconfigured_spec_fails(measured) -> None:
    """The 5 mrad triads against their own device file pass, against a file claiming 0.5 mrad they fail.

    Bound by hand: max over b ≠ a of (|E_ba| + 3σ)/(1 + E_bb) = (0.01 + 0.015)/1.05 for the pair x←y.
    One device at a time (its own 95 % interval; two devices' t-interval with one degree of freedom cannot
    pass anything). The devices' largest |C| are 10.2 and 12.0 mrad (±0.04), above 1.5 mrad beyond doubt.
    """
    device, result = measured[0.005]
    assert cross_axis_bound(device) == pytest.approx((0.01 + 0.015) / 1.05, rel=1e-12)
    claims_less = dataclasses.replace(device, misalignment_stddev=0.0005, misalignment=None)
    for index in range(2):
        alone = _one(result, index)
        good, rms = (summarize(f) for f in cross_axis_figures(device, alone))
        wrong, _ = (summarize(f) for f in cross_axis_figures(claims_less, alone))
        assert good.comparison == "at_most" and good.tolerance is None
        assert good.status == "pass", good
        assert wrong.status == "fail", wrong
        assert "1 of 1 devices above the bound" in wrong.note
        assert rms.specified == pytest.approx(5.0) and rms.status == "report"  # mrad


def test_at_most_rule() -> None:
    """pass = m + U <= bound, fail = m − U > bound, else inconclusive; bound 0 or none: report; bad use refused."""
    half = np.array([0.1])

    def status(value: float, bound: float | None) -> str:
        return summarize(Figure("c", "c", "1", 1.0, bound, np.array([value]), half, comparison="at_most")).status

    assert [status(0.8, 1.0), status(0.95, 1.0), status(1.2, 1.0), status(0.5, 0.0), status(0.5, None)] == [
        "pass",
        "inconclusive",
        "fail",
        "report",
        "report",
    ]
    assert status(math.nan, 1.0) == "report"
    with pytest.raises(ValueError, match="tolerance"):
        Figure("c", "c", "1", 1.0, 1.0, half, half, 0.1, comparison="at_most")
    with pytest.raises(ValueError, match="scale"):
        Figure("c", "c", "1", -1.0, 1.0, half, half, comparison="at_most")
    with pytest.raises(ValueError, match="within"):
        Figure("c", "c", "1", 1.0, 1.0, half, half, comparison="below")


def test_bad_dwell_and_fraction_are_refused_by_name() -> None:
    dut = DeviceUnderTest(_triad_device(0.001), 1)
    with pytest.raises(CharacterizationError, match=r"dwell=0\.001 s; allowed: at least 10 output samples"):
        run_cross_axis(dut, 0.001)
    with pytest.raises(CharacterizationError, match=r"fraction=1\.5; allowed"):
        run_cross_axis(dut, 1.0, 1.5)
