"""Source text of the stepping kernel, written out for one map layout (see :mod:`gyro_sim.core.stepping`).

Why generate code: a step is a few hundred multiply-adds per instance, and the only way to run them at
SIMD width is a loop over the eight lanes of a block whose body is straight-line code touching one
flat array at constant offsets. Then LLVM's loop vectoriser needs no run-time alias checks (which it
refuses for loops this short) and keeps every accumulator in a register. The polynomial orders and the
map entries that are structurally zero (the parity of an aligned gyroscope, see
:func:`gyro_sim.core.stepping.rate_parity_holds`) are therefore spelled out in the source: one kernel per
layout, compiled once and cached on disk by numba.

To read what runs for a configuration::

    .venv/bin/python -m gyro_sim.core.show_kernel --model ring --output-rate 200 --decimation 5

The kernel advances every block of eight instances by K steps: per output sample, the stochastic error
terms' innovations filter when it is set (one normal per sample drives it and the white noise); per step,
the felt rate (input times the sample's scale, bias, drift, held white noise, the sample's input-referred
error; clipped to the full-scale range), the demodulation integrals and the new state
as polynomials in u = Ω/Ω_max (plus the Ω' term, Euler and slope within the step, a polynomial in u
too, when any lane has a moving rate), the Butterworth section on
the demodulated phasors, and per output sample the raw and calibrated rate and the quadrature.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["FILTER_ACCUMULATORS", "LANES", "UNROLLED_FILTER_STATES", "kernel_source"]

LANES = 8
"""Instances per block: one 512-bit vector of float64 (:mod:`gyro_sim.core.simd`). The one source of the
lane count: the generated loops, the row offsets and the block layout of :mod:`gyro_sim.core.stepping`."""

_INDENT = " " * 20  # the body of "for lane in range(LANES):" in the template


def _row(offset: int) -> str:
    return f"d[{offset * LANES} + lane]"


def _step_body(entries: Sequence[tuple[int, int, int, int]], rows: dict[str, int], map_start: int, moving: bool) -> str:
    """The per-lane body of one step: felt rate, polynomial map, demodulation, filter, state update.

    ``moving``: the rate's slope (and, for a profile, curvature and cubic) within the step enter.
    """
    r = {name: _row(index) for name, index in rows.items()}
    lines = [
        f"omega = (rate_k + {r['base']}) * {r['scale']} + {r['bias']} + {r['drift']}"
        f" + {r['noise']} * {r['noise_scale']} + {r['error']}",
        f"{r['saturated']} += 1.0 if (omega > rate_range or omega < -rate_range) else 0.0",
        "omega = min(max(omega, -rate_range), rate_range)",
        f"{r['sum_rate']} += omega",
        "u = omega * inv_range",
    ]
    lines += [f"y{j} = {r[f'x{j}']}" for j in range(6)]
    # Each term's weight: 1 for the map, then the slope (per lane), curvature and cubic (shared).
    coefficient = {
        0: None,
        1: f"(dot_k + {r['base_dot']}) * {r['scale']}",
        2: f"curvature_k * {r['scale']}",
        3: f"cubic_k * {r['scale']}",
    }
    terms = sorted({t for t, _, _, _ in entries if t == 0 or moving})
    started: set[int] = set()
    for term in terms:
        degree = max(p for t, p, _, _ in entries if t == term)
        for power in range(degree + 1):
            if term == 0:
                weight = "p" if power else ""
                if power == 1:
                    lines.append("p = u")
                elif power > 1:
                    lines.append("p = p * u")
            else:
                weight = "q"
                lines.append(f"q = {coefficient[term]}" if power == 0 else "q = q * u")
            used = [(j, row, k) for k, (t, p, j, row) in enumerate(entries) if t == term and p == power]
            for j in sorted({j for j, _, _ in used}):
                lines.append(f"w{j} = {weight} * y{j}" if weight else f"w{j} = y{j}")
            for row in range(8):
                products = [f"{_row(map_start + k)} * w{j}" for j, rr, k in used if rr == row]
                if products:
                    lines.append(f"a{row} {'+=' if row in started else '='} " + " + ".join(products))
                    started.add(row)
    lines += [f"a{row} = 0.0" for row in range(8) if row not in started]
    lines += [
        # The step's I/Q integrals refer to the drive phase at its start: multiply by exp(-i*wd*t_k).
        "zs_re = y5 * a4 + y4 * a5",
        "zs_im = y5 * a5 - y4 * a4",
        "zd_re = y5 * a6 + y4 * a7",
        "zd_im = y5 * a7 - y4 * a6",
    ]
    for channel in ("zs_re", "zs_im", "zd_re", "zd_im"):
        w1, w2 = r[f"w1_{channel}"], r[f"w2_{channel}"]
        # Second-order low-pass, transposed direct form II.
        lines += [
            f"yy = lp_b0 * {channel} + {w1}",
            f"{w1} = lp_b1 * {channel} - lp_a1 * yy + {w2}",
            f"{w2} = lp_b2 * {channel} - lp_a2 * yy",
            f"{r[f'y_{channel}']} = yy",
            f"{r[f'sum_{channel}']} += {channel}",
        ]
    lines += [
        f"{r['x4']} = {r['r00']} * y4 + {r['r01']} * y5",
        f"{r['x5']} = {r['r10']} * y4 + {r['r11']} * y5",
    ]
    lines += [f"{r[f'x{j}']} = a{j}" for j in range(4)]
    return "\n".join(_INDENT + line for line in lines)


_TEMPLATE = """\
# Generated by gyro_sim.core.kernel_source for layout {layout_name}: do not edit.
# {entry_count} map entries: {order_count} powers of u in the map, {shape_count} in the rate shape terms;
# parity {parity}.
import math

import numpy as np
from numba import njit, prange

from gyro_sim.core.random_streams import SPLIT_PAIRS, normal_pair
from gyro_sim.core.simd import float_to_bits, prefer_wide_vectors

RENORMALISE_EVERY = {renormalise}


@njit(cache=True, parallel=True, fastmath={{"contract"}}, error_model="numpy", boundscheck=False)
def advance_blocks(
    buf, count, base, base_dot, base_shape, step_index0, step, rate_range, decimation, sos, nominal_re, nominal_im,
    inv_nominal, out_raw, out_rate, out_quad, out_sense, out_drive, out_sense_filtered, out_drive_filtered,
    out_felt, carrier, rate_error, rate_scale, filter_a, filter_gain, filter_sd,
    filter_group,
):
    n_blocks = buf.shape[0]
    n_steps = base.shape[1]
    shared = base.shape[0] == 1
    shaped = base_shape.shape[1] > 0
    record = carrier.shape[2] > 0
    want_raw = out_raw.shape[1] > 0
    want_rate = out_rate.shape[1] > 0
    want_quad = out_quad.shape[1] > 0
    want_felt = out_felt.shape[1] > 0
    want_sense = out_sense.shape[1] > 0
    want_drive = out_drive.shape[1] > 0
    want_sense_filtered = out_sense_filtered.shape[1] > 0
    want_drive_filtered = out_drive_filtered.shape[1] > 0
    has_error = rate_error.shape[1] > 0
    has_scale = rate_scale.shape[1] > 0
    # One column: held over the whole call (a constant acceleration or temperature), read once per sample.
    error_held = rate_error.shape[1] == 1
    scale_held = rate_scale.shape[1] == 1
    # The stochastic error terms in innovations form (gyro_sim.core.errors.innovations), driven by this
    # sample's normal, which then stands for the white noise too (its noise_scale row is 0).
    filtering = filter_sd.shape[1] > 0
    filter_states = filter_a.shape[1]  # a multiple of the chunk (padded with states that stay 0)
    # One group of UNROLLED_FILTER_STATES (padded) states: straight-line SIMD code; otherwise a loop
    # per lane (any size, any number of groups).
    one_group = filter_sd.shape[0] == 1 and filter_states == {unrolled}
    inv_range = 1.0 / rate_range
    inv_decimation = 1.0 / decimation
    first_sample = step_index0 // decimation  # step_index0 is a whole number of output samples
    lp_b0 = sos[0]  # the Butterworth section (its a0 is 1)
    lp_b1 = sos[1]
    lp_b2 = sos[2]
    lp_a1 = sos[4]
    lp_a2 = sos[5]
    for block in prange(n_blocks):
        d = buf[block]
        prefer_wide_vectors()
        first = block * {lanes}
        lanes = min({lanes}, count - first)
        noisy = filtering
        drifting = False
        for lane in range({lanes}):
            noisy = noisy or {noise_scale} != 0.0
            drifting = drifting or {drift_c} != 0.0
        # A lane whose white noise exceeds its filter group's: the block draws two normals per sample
        # (instances only: padding lanes copy instance 0).
        split = False
        for lane in range(lanes):
            split = split or {white_extra} != 0.0
{filter_constants}
        # A held error or scale is written once per call: the error into its base row when the filter
        # adds to it per sample, else straight into the error row.
        if error_held:
            for lane in range(lanes):
                {error_base} = rate_error[first + lane, 0]
                {error} = rate_error[first + lane, 0]
        if scale_held:
            for lane in range(lanes):
                {scale} = rate_scale[first + lane, 0]
        pending = 0
        m = 0
        for k in range(n_steps):
            index = step_index0 + k
            if noisy and pending == 0:
                # One normal per output sample (the noise is held over the output period), two per pair.
                # Calls start on a sample boundary, so the sample index is a count, not a division.
                sample = first_sample + m
                if split:
                    # Both normals of a pair of its own: the innovation's, and the extra white noise's.
                    pair = SPLIT_PAIRS + np.uint64(sample)
                    for lane in range({lanes}):
                        first_normal, second_normal = normal_pair(float_to_bits({key}), pair)
                        {noise} = first_normal
                        {spare} = second_normal
                elif (sample & 1) == 0 or k == 0:
                    pair = np.uint64(sample >> 1)
                    odd = (sample & 1) == 1
                    for lane in range({lanes}):
                        first_normal, second_normal = normal_pair(float_to_bits({key}), pair)
                        {noise} = second_normal if odd else first_normal
                        {spare} = second_normal
                else:
                    for lane in range({lanes}):
                        {noise} = {spare}
            if pending == 0:
                # The input-referred sensor error and scale of this output sample (held over its steps).
                if has_error and not error_held:
                    for lane in range(lanes):
                        {error_base} = rate_error[first + lane, m]
                        {error} = rate_error[first + lane, m]
                if has_scale and not scale_held:
                    for lane in range(lanes):
                        {scale} = rate_scale[first + lane, m]
                if filtering:
                    sd = filter_sd[0, m]
                    if one_group:
{filter_unrolled}
                    else:
                        for lane in range(lanes):
                            g = filter_group[first + lane]
                            e = filter_sd[g, m] * d[{noise_row} + lane]
                            y0 = 0.0
                            y1 = 0.0
                            y2 = 0.0
                            y3 = 0.0
                            for j in range(0, filter_states, 4):
                                at = ({filter_row} + j) * {lanes} + lane
                                x = d[at]
                                y0 += x
                                d[at] = filter_a[g, j] * x + filter_gain[g, m, j] * e
                                x = d[at + {lanes}]
                                y1 += x
                                d[at + {lanes}] = filter_a[g, j + 1] * x + filter_gain[g, m, j + 1] * e
                                x = d[at + 2 * {lanes}]
                                y2 += x
                                d[at + 2 * {lanes}] = filter_a[g, j + 2] * x + filter_gain[g, m, j + 2] * e
                                x = d[at + 3 * {lanes}]
                                y3 += x
                                d[at + 3 * {lanes}] = filter_a[g, j + 3] * x + filter_gain[g, m, j + 3] * e
                            y = e + ((y0 + y1) + (y2 + y3)) + {white_extra} * {spare}
                            {error} = ({error_base} if has_error else 0.0) + y
            if drifting:
                t = (index + 0.5) * step
                for lane in range({lanes}):
                    {drift} = {drift_c} * (math.exp({drift_a} * t) - 1.0)
            moving = False
            curvature_k = 0.0
            cubic_k = 0.0
            if shaped:
                # A profile's curvature and cubic within the step (shared by all instances).
                curvature_k = base_shape[0, k]
                cubic_k = base_shape[1, k]
                moving = curvature_k != 0.0 or cubic_k != 0.0
            if shared:
                rate_k = base[0, k]
                dot_k = base_dot[0, k]
                moving = moving or dot_k != 0.0
            else:
                rate_k = 0.0
                dot_k = 0.0
                for lane in range(lanes):
                    {base} = base[first + lane, k]
                    {base_dot} = base_dot[first + lane, k]
                    moving = moving or base_dot[first + lane, k] != 0.0
            if record:
                for lane in range(lanes):
                    carrier[first + lane, 0, k] = {x0}
                    carrier[first + lane, 1, k] = {x1}
            if moving:
                for lane in range({lanes}):
{moving_body}
            else:
                for lane in range({lanes}):
{plain_body}
            pending += 1
            if pending == decimation:
                pending = 0
                for lane in range({lanes}):
                    # Means over the output period; the sums restart in the same pass.
                    ms_re = {sum_zs_re} * inv_decimation
                    ms_im = {sum_zs_im} * inv_decimation
                    {mean_zs_re} = ms_re
                    {mean_zs_im} = ms_im
                    {mean_zd_re} = {sum_zd_re} * inv_decimation
                    {mean_zd_im} = {sum_zd_im} * inv_decimation
                    {mean_rate} = {sum_rate} * inv_decimation
                    {sum_zs_re} = 0.0
                    {sum_zs_im} = 0.0
                    {sum_zd_re} = 0.0
                    {sum_zd_im} = 0.0
                    {sum_rate} = 0.0
                    # Rates as in gyro_sim.core.demodulation (raw_rate, calibrated_rate, quadrature_rate).
                    projection = ms_re * nominal_re + ms_im * nominal_im
                    magnitude = math.sqrt(ms_re * ms_re + ms_im * ms_im) * inv_nominal
                    {out_raw} = magnitude if projection >= 0.0 else -magnitude
                    ys_re = {y_zs_re}
                    ys_im = {y_zs_im}
                    yd_re = {y_zd_re}
                    yd_im = {y_zd_im}
                    drive_power = yd_re * yd_re + yd_im * yd_im
                    # Before the drive has moved at all (the first step from rest) there is no ratio.
                    moving = drive_power > 0.0
                    inv_power = 1.0 / (drive_power if moving else 1.0)
                    ratio_re = (ys_re * yd_re + ys_im * yd_im) * inv_power if moving else {rest_re}
                    ratio_im = (ys_im * yd_re - ys_re * yd_im) * inv_power if moving else {rest_im}
                    dr_re = ratio_re - {rest_re}
                    dr_im = ratio_im - {rest_im}
                    {out_rate} = (dr_re * {sf_re} + dr_im * {sf_im}) * {inv_sf_sq}
                    {out_quad} = (ratio_im * {sf_re} - ratio_re * {sf_im}) * {inv_sf_sq}
                # Only the outputs asked for (an array of zero columns is not written): at 1 kHz and many
                # instances the memory traffic of every output costs more than the physics.
                if want_raw:
                    for lane in range(lanes):
                        out_raw[first + lane, m] = {out_raw}
                if want_rate:
                    for lane in range(lanes):
                        out_rate[first + lane, m] = {out_rate}
                if want_quad:
                    for lane in range(lanes):
                        out_quad[first + lane, m] = {out_quad}
                if want_felt:
                    for lane in range(lanes):
                        out_felt[first + lane, m] = {mean_rate}
                if want_sense:
                    for lane in range(lanes):
                        out_sense[first + lane, m] = complex({mean_zs_re}, {mean_zs_im})
                if want_drive:
                    for lane in range(lanes):
                        out_drive[first + lane, m] = complex({mean_zd_re}, {mean_zd_im})
                if want_sense_filtered:
                    for lane in range(lanes):
                        out_sense_filtered[first + lane, m] = complex({y_zs_re}, {y_zs_im})
                if want_drive_filtered:
                    for lane in range(lanes):
                        out_drive_filtered[first + lane, m] = complex({y_zd_re}, {y_zd_im})
                m += 1
            if (index + 1) % RENORMALISE_EVERY == 0:
                # Keep the drive oscillator on the unit circle (rounding drifts its amplitude); tied to
                # the global step index so that chunking a run differently changes no bit.
                for lane in range({lanes}):
                    norm = math.sqrt({x4} * {x4} + {x5} * {x5})
                    {x4} = {x4} / norm
                    {x5} = {x5} / norm
"""


UNROLLED_FILTER_STATES = 12
"""Filter size spelled out in the kernel as straight-line SIMD code (smaller filters are padded to it):
the default flicker band (10 poles) with the Gauss–Markov bias and the random walk. Larger filters, and
filters of several parameter groups, run a loop per lane. Each unrolled state costs compile time."""

FILTER_ACCUMULATORS = 4
"""Partial sums of the filter's output: state j adds to sum j mod 4, then e + ((y0 + y1) + (y2 + y3)) (a
single running sum is a chain of dependent multiply-adds, the kernel's slowest part). The standalone
generator (gyro_sim.core.errors.innovations) sums in the same order."""


def _filter_unrolled(rows: dict[str, int]) -> str:
    """The single-group filter of UNROLLED_FILTER_STATES states: one fused loop over the lanes.

    Per lane: the innovation e = √S·z, the output y = e + Σ_j x_j (the states are kept in the output's
    basis, gyro_sim.core.errors.innovations), the states x_j ← a_j·x_j + g_j·e, and the sample's error row.
    The decays a_j are loaded once per block (``_filter_constants``), the gains g_j once per sample. The
    sum is plain additions, the updates multiply-adds: they run on different pipes.
    """
    count = UNROLLED_FILTER_STATES
    lines = [f"k_{j} = filter_gain[0, m, {j}]" for j in range(count)]
    lines.append(f"for lane in range({LANES}):")
    lines.append(f"    e = sd * {_row(rows['noise'])}")
    lines += [f"    y{i} = 0.0" for i in range(FILTER_ACCUMULATORS)]
    for j in range(count):
        x = _row(rows[f"f{j}"])
        lines += [f"    x = {x}", f"    y{j % FILTER_ACCUMULATORS} += x", f"    {x} = a_{j} * x + k_{j} * e"]
    error = _row(rows["error"])
    # The extra white noise is 0 unless the block draws two normals per sample (then spare is its normal).
    lines.append(f"    y = e + ((y0 + y1) + (y2 + y3)) + {_row(rows['white_extra'])} * {_row(rows['spare'])}")
    lines.append(f"    {error} = ({_row(rows['error_base'])} if has_error else 0.0) + y")
    return "\n".join(" " * 24 + line for line in lines)


def _filter_constants(capacity: int) -> str:
    lines = []
    for j in range(capacity):
        lines.append(f"a_{j} = filter_a[0, {j}] if filter_states > {j} else 0.0")
    return "\n".join(" " * 8 + line for line in lines)


def kernel_source(
    name: str,
    entries: Sequence[tuple[int, int, int, int]],
    rows: dict[str, int],
    map_start: int,
    parity: bool,
    renormalise_every: int,
) -> str:
    """Python source of ``advance_blocks`` for the map ``entries`` (term, power of u, state column, output row).

    ``rows`` names the fixed rows of a block (offsets in units of eight lanes); the map entries follow
    from row ``map_start`` on, in the order given. Term 0 is the map Φ(Ω), terms 1-3 the rate's slope,
    curvature and cubic within the step.
    """
    r = {key: _row(index) for key, index in rows.items()}
    return _TEMPLATE.format(
        filter_unrolled=_filter_unrolled(rows),
        unrolled=UNROLLED_FILTER_STATES,
        filter_constants=_filter_constants(UNROLLED_FILTER_STATES),
        noise_row=rows["noise"] * LANES,
        filter_row=rows["f0"],
        layout_name=name,
        entry_count=len(entries),
        order_count=len({p for t, p, _, _ in entries if t == 0}),
        shape_count=len({(t, p) for t, p, _, _ in entries if t > 0}),
        parity="exploited" if parity else "not assumed",
        renormalise=renormalise_every,
        lanes=LANES,
        moving_body=_step_body(entries, rows, map_start, moving=True),
        plain_body=_step_body(entries, rows, map_start, moving=False),
        **r,
    )
