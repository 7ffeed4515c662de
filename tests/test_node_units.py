"""The emulator node's pure parts, without DDS: parameters, messages, input buffer, sample clock, noise model.

Each of these is what the node wires together; here they are checked one by one against the physics core
and against REP-145, so that the integration tests (tests/test_node_integration.py) only need to show the
wiring.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu

from gyro_sim.core import (
    DRIFT_NOISE_SPECS,
    MASS_SPRING_SPECS,
    RING_SPECS,
    GyroSimulator,
    Population,
    Uncertainty,
)
from gyro_sim.core.demodulation import moving_average_gain, rate_noise_variance
from gyro_sim.core.rate_profiles import ConstantRate, StepRate, ThesisRamp
from gyro_sim.emulator import GyroEmulator
from gyro_sim.messages import (
    ImuBatchEncoder,
    TruthEncoder,
    header_padding,
    imu_message,
    parameters_of,
    true_parameters_status,
)
from gyro_sim.node_parameters import (
    NODE_PARAMETERS,
    TABLE_BEGIN,
    TABLE_END,
    EmulatorSettings,
    markdown_table,
    parameter_values,
    with_markdown_table,
)
from gyro_sim.noise_model import RateNoiseModel
from gyro_sim.rate_input import ProfileRateSource, TimestampedRateBuffer
from gyro_sim.realtime import RealTimeStats, SampleClock

NS = 1_000_000_000


def settings(**overrides: object) -> EmulatorSettings:
    return EmulatorSettings.from_values(parameter_values(overrides))


# ---------------------------------------------------------------------------------------------- parameters


@pytest.mark.parametrize(("prefix", "specs"), [("mass_spring.", MASS_SPRING_SPECS), ("ring.", RING_SPECS), ("", {})])
def test_physical_parameters_come_from_the_core_specs(prefix: str, specs: dict) -> None:
    for name, spec in (specs or DRIFT_NOISE_SPECS).items():
        p = NODE_PARAMETERS[f"{prefix}{name}"]
        assert p.unit == spec.unit
        assert (p.minimum, p.maximum, p.min_inclusive, p.max_inclusive) == (
            spec.minimum,
            spec.maximum,
            spec.min_inclusive,
            spec.max_inclusive,
        )
        expected = 0.0 if name == "drift_coefficient" else spec.default
        assert p.default == expected
        assert p.read_only == bool(prefix)  # resonator design values are fixed, drift/noise may change
        assert f"spread.{name}" in NODE_PARAMETERS


def test_node_defaults_drift_zero_noise_thesis_output_200_hz() -> None:
    assert NODE_PARAMETERS["drift_coefficient"].default == 0.0
    assert NODE_PARAMETERS["rate_noise_density"].default == 0.001
    assert NODE_PARAMETERS["output_rate"].default == 200.0
    s = settings()
    assert s.model == "mass_spring" and s.instances == 1 and s.input_source == "profile"
    assert isinstance(s.profile, ThesisRamp)


def test_descriptors_carry_description_range_and_read_only() -> None:
    d = NODE_PARAMETERS["drift_exponent"].descriptor()  # [0, 50] 1/s: finite, becomes a ROS range
    assert d.floating_point_range[0].from_value == 0.0 and d.floating_point_range[0].to_value == 50.0
    assert "1/s" in d.description and not d.read_only
    d = NODE_PARAMETERS["mass_spring.mass"].descriptor()  # (0, inf): no ROS range, stated and validated
    assert not d.floating_point_range and d.additional_constraints == "(0, inf)" and d.read_only
    d = NODE_PARAMETERS["instances"].descriptor()
    assert d.integer_range[0].from_value == 1 and d.integer_range[0].to_value == 1000
    assert NODE_PARAMETERS["model"].descriptor().additional_constraints == "one of: mass_spring, ring"
    runtime = sorted(p.name for p in NODE_PARAMETERS.values() if not p.read_only)
    assert runtime == sorted(
        [
            "frame_id",
            "temperature",
            "turn_on_seed",
            *DRIFT_NOISE_SPECS,
            *(n for n in NODE_PARAMETERS if n.startswith("profile.")),
        ]
    )


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"rate_noise_density": -1.0}, "rate_noise_density=-1.0"),
        ({"mass_spring.mass": 0.0}, "mass=0.0"),
        ({"ring.drive_damping_ratio": 1.0}, "ring.drive_damping_ratio=1.0"),
        ({"model": "tuning_fork"}, "model='tuning_fork'"),
        ({"spread.frequency_mismatch": -1e-4}, "spread.frequency_mismatch"),
        ({"spread.mass_mismatch": 1e-4}, "model 'mass_spring' has no parameter 'mass_mismatch'"),
        ({"demodulator_bandwidth": 100.0}, "below half the output_rate"),
        ({"profile.kind": "step", "profile.step_time": -1.0}, "step_time"),
        ({"profile.kind": "sampled", "profile.times": (0.0, 0.0)}, "increase strictly"),
        ({"frame_id": ""}, "frame_id"),
        ({"instances": 0}, "instances=0"),
    ],
)
def test_invalid_values_are_rejected_with_a_reason(overrides: dict, message: str) -> None:
    with pytest.raises(ValueError) as error:
        settings(**overrides)
    assert message in str(error.value)


def test_update_validates_the_merged_configuration() -> None:
    s = settings()
    changed = s.updated({"profile.kind": "constant", "profile.value": 1.5, "rate_bias": 0.01})
    assert changed.profile == ConstantRate(1.5) and changed.drift_noise["rate_bias"] == 0.01
    assert s.profile_kind == "thesis_ramp"  # the original is untouched
    with pytest.raises(ValueError, match="drift_exponent"):
        s.updated({"drift_exponent": 51.0})


def test_population_is_seed_reproducible_and_independent_of_the_batch() -> None:
    spread = {"spread.frequency_mismatch": 2e-4, "spread.sense_quality_factor": 50.0, "seed": 7}
    twenty = settings(instances=20, **spread).draw_population()
    again = settings(instances=20, **spread).draw_population()
    tail = settings(instances=5, first_instance=15, **spread).draw_population()
    np.testing.assert_array_equal(twenty.parameters["frequency_mismatch"], again.parameters["frequency_mismatch"])
    np.testing.assert_array_equal(twenty.parameters["frequency_mismatch"][15:], tail.parameters["frequency_mismatch"])
    assert np.unique(twenty.parameters["frequency_mismatch"]).size == 20
    # Spreading Q does not move the mismatch draws: every parameter has its own column of unit samples.
    mismatch_only = settings(instances=20, **{**spread, "spread.sense_quality_factor": 0.0}).draw_population()
    np.testing.assert_array_equal(
        twenty.parameters["frequency_mismatch"], mismatch_only.parameters["frequency_mismatch"]
    )
    assert np.all(mismatch_only.parameters["sense_quality_factor"] == 1000.0)


def test_markdown_table_lists_every_parameter() -> None:
    table = markdown_table()
    assert all(f"`{name}`" in table for name in NODE_PARAMETERS)


# ---------------------------------------------------------------------------------------------- messages


def test_imu_batch_bytes_are_the_rep145_message() -> None:
    variance = np.array([1e-6, 2e-6, 3e-6])
    encoder = ImuBatchEncoder("imu_link", variance, unsensed_variance=1218.0)
    stamp = 1_700_000_123 * NS + 456_789_012
    rates = np.array([0.1, -2.5, 6.283185307179586])
    for i, data in enumerate(encoder.encode(stamp, rates)):
        msg = deserialize_message(data, Imu)
        expected = imu_message(stamp, "imu_link", rates[i], variance[i], 1218.0)
        assert msg == expected
        assert msg.header.stamp.sec == 1_700_000_123 and msg.header.stamp.nanosec == 456_789_012
        assert msg.orientation_covariance[0] == -1.0 and msg.linear_acceleration_covariance[0] == -1.0
        assert msg.angular_velocity.z == rates[i] and msg.angular_velocity.x == 0.0
        assert list(msg.angular_velocity_covariance) == [1218.0, 0, 0, 0, 1218.0, 0, 0, 0, variance[i]]
    later = encoder.encode(stamp + 5_000_000, rates[::-1])
    assert deserialize_message(later[0], Imu).header.stamp.nanosec == 461_789_012


def test_batch_bytes_are_deterministic_their_header_padding_is_zero() -> None:
    """rclpy leaves the alignment padding after the frame id as it finds it in memory: a CI run saw two
    emulators of one configuration publish bytes that differed there (0x0b). The encoders zero it, for
    every frame id length modulo 8 (before the fix this held only by chance)."""
    for frame_id in ("a", "ab", "imu", "imu_", "imu_l", "imu_li", "imu_lin", "imu_link", "imu_link_"):
        for data in (
            *ImuBatchEncoder(frame_id, np.array([1e-6, 2e-6]), unsensed_variance=4.0).encode(NS, np.ones(2)),
            TruthEncoder(frame_id).encode(NS, 1.0),
        ):
            padding = header_padding(bytes(data))
            assert bytes(data)[padding] == bytes(padding.stop - padding.start), frame_id
            assert (
                deserialize_message(bytes(data), Imu if len(data) > 100 else Vector3Stamped).header.frame_id == frame_id
            )


def test_truth_bytes_are_a_vector3_stamped() -> None:
    msg = deserialize_message(TruthEncoder("base_link").encode(3 * NS + 5, 1.25), Vector3Stamped)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (3, 5, "base_link")
    assert (msg.vector.x, msg.vector.y, msg.vector.z) == (0.0, 0.0, 1.25)


def test_true_parameters_status_round_trips_floats_exactly() -> None:
    values = {"frequency_mismatch": 1.2345678901234567e-4, "mass": 3.6e-10}
    status = true_parameters_status("gyro_007", "mass_spring", 3, 7, values)
    parsed = parameters_of(status.values)
    assert parsed["instance"] == "7" and parsed["model"] == "mass_spring"
    assert float(parsed["frequency_mismatch"]) == values["frequency_mismatch"]
    assert status.hardware_id == "gyro_sim/mass_spring/seed_3/instance_7"


# ---------------------------------------------------------------------------------------------- input


def test_input_buffer_drops_and_counts_bad_samples() -> None:
    buffer = TimestampedRateBuffer()
    assert buffer.push(1 * NS, 1.0)
    assert not buffer.push(2 * NS, math.nan)
    assert not buffer.push(2 * NS, math.inf)
    assert not buffer.push(int(0.5 * NS), 2.0)  # stamp going backwards
    assert not buffer.push(1 * NS, 2.0)  # duplicate stamp
    assert buffer.push(2 * NS, 3.0)
    assert (buffer.drops.non_finite, buffer.drops.stamp_not_increasing, buffer.drops.total) == (2, 2, 4)
    assert buffer.accepted == 2 and len(buffer) == 2


def test_input_buffer_interpolates_holds_and_differentiates() -> None:
    buffer = TimestampedRateBuffer()
    empty_rate, empty_dot = buffer.sample(np.array([0.0, 1.0]), 0)
    assert np.all(empty_rate == 0) and np.all(empty_dot == 0)  # at rest before any input
    origin = 100 * NS
    buffer.push(origin + 1 * NS, 1.0)
    buffer.push(origin + 2 * NS, 3.0)
    rate, rate_dot = buffer.sample(np.array([0.5, 1.0, 1.5, 2.0, 2.5]), origin)
    np.testing.assert_allclose(rate, [1.0, 1.0, 2.0, 3.0, 3.0])
    np.testing.assert_allclose(rate_dot, [0.0, 2.0, 2.0, 0.0, 0.0])
    buffer.push(origin + 3 * NS, 0.0)
    buffer.discard_before(origin + int(2.5 * NS))
    assert len(buffer) == 2 and buffer.latest_stamp == origin + 3 * NS  # keeps the sample before 2.5 s
    buffer.reset()
    assert len(buffer) == 0 and buffer.push(origin, 1.0)


def test_profile_source_time_origin() -> None:
    source = ProfileRateSource(StepRate(final_rate=2.0, step_time=0.1), origin=10.0)
    rate, _ = source.sample(np.array([10.05, 10.15]))
    np.testing.assert_array_equal(rate, [0.0, 2.0])


# ---------------------------------------------------------------------------------------------- real time


def test_sample_clock_one_sample_per_jittered_tick_and_exact_stamps() -> None:
    clock = SampleClock(200.0, max_catch_up=0.5)
    start = 1_000 * NS
    assert clock.plan(start).samples == 0 and clock.started
    rng = np.random.default_rng(1)
    for k in range(1, 1001):  # ticks wander by up to ±0.45 period
        plan = clock.plan(start + k * 5_000_000 + int(rng.uniform(-0.45, 0.45) * 5_000_000))
        assert plan.samples == 1 and plan.first_slot == k
        assert clock.stamp_ns(k) == start - 2_500_000 + k * 5_000_000
        assert clock.stamp_ns(k) <= start + k * 5_000_000 - 2_250_000  # always in the past when published
    assert clock.late_samples == 0 and clock.skipped_samples == 0


def test_sample_clock_stamps_do_not_drift_at_a_rate_without_whole_nanosecond_periods() -> None:
    clock = SampleClock(300.0, max_catch_up=0.5)
    clock.plan(NS)
    assert clock.stamp_ns(3_000_000) - clock.stamp_ns(0) == 10_000 * NS  # 10 000 s, exactly


def test_sample_clock_catches_up_in_short_bursts_skips_and_reanchors() -> None:
    clock = SampleClock(100.0, max_catch_up=0.2, max_samples_per_tick=4)
    start = 50 * NS
    clock.plan(start)
    assert clock.plan(start + 10_000_000).samples == 1
    late = clock.plan(start + 40_000_000)  # two ticks missed: catch up, simulated time keeps the clock's pace
    assert (late.first_slot, late.samples, late.skipped) == (2, 3, 0) and clock.late_samples == 2
    now = start + 10 * NS  # 9.96 s of backlog: 0.2 s (20 samples) simulated, the rest skipped and counted
    jump = clock.plan(now)
    assert (jump.first_slot, jump.samples, jump.skipped) == (981, 4, 976) and clock.skipped_samples == 976
    bursts = [clock.plan(now).samples for _ in range(5)]  # the backlog, worked off in bursts of 4
    assert bursts == [4, 4, 4, 4, 0] and clock.produced == 1000 and clock.stamp_ns(1000) <= now
    assert clock.late_samples == 2 + 19  # all but the newest of the 20 caught-up samples were late
    assert clock.plan(now + 10_000_000).samples == 1
    clock.plan(start + 1 * NS)  # the clock went back 9 s (simulator reset)
    assert clock.clock_jumps_back == 1
    plan = clock.plan(start + 1 * NS + 10_000_000)
    assert plan.samples == 1 and plan.first_slot == 1002
    assert clock.stamp_ns(1002) == start + 1 * NS + 5_000_000


def test_sample_clock_waits_for_a_nonzero_clock() -> None:
    clock = SampleClock(200.0, max_catch_up=0.5)
    assert clock.plan(0).samples == 0 and not clock.started  # use_sim_time before the first /clock


def test_step_times_are_the_integration_step_midpoints() -> None:
    clock = SampleClock(200.0, max_catch_up=0.5)
    clock.plan(NS)
    plan = clock.plan(NS + 10_000_000)  # slots 1 and 2 (anchor half a period before the first tick)
    times = clock.step_times(plan, decimation=5)
    np.testing.assert_allclose(times, (np.arange(10) + 0.5) * 1e-3)


def test_overrun_is_work_longer_than_a_period() -> None:
    stats = RealTimeStats(output_period=0.005)
    stats.record_tick(1, 0.001, 0.001)
    stats.record_tick(2, 0.006, 0.0015)  # preempted: 6 ms of wall time, 1.5 ms of CPU
    assert stats.overruns == 1 and stats.samples == 3
    assert stats.take_window() == (3, pytest.approx(0.007), pytest.approx(0.0025), 0.006)
    assert stats.take_window() == (0, 0.0, 0.0, 0.0)


# ---------------------------------------------------------------------------------------------- noise


@pytest.mark.parametrize(
    ("model", "uncertain"), [("ring", "principal_axis_angle"), ("mass_spring", "frequency_mismatch")]
)
def test_noise_model_equals_core_for_imu_data_and_matches_simulated_noise(model: str, uncertain: str) -> None:
    spread = {"principal_axis_angle": 0.1, "frequency_mismatch": 3e-4}[uncertain]
    population = Population.draw(model, 3, 1, [Uncertainty(uncertain, 0.0, spread)], fixed={"drift_coefficient": 0.0})
    sim = GyroSimulator(population, output_rate=200.0, decimation=5, demodulator_bandwidth=50.0)
    noise = RateNoiseModel(sim.state_space, sim.step, 5, 50.0, sim.nominal_scale_factor)
    np.testing.assert_allclose(
        noise.unit_demodulated, rate_noise_variance(sim.state_space, 1.0, sim.step, 50.0, decimation=5)
    )
    output = sim.advance(8000, ConstantRate(1.0))  # 40 s: the variance estimates are good to about 4 %
    settled = slice(200, None)
    for name, series, unit in (("raw", output.raw_rate, noise.unit_raw), ("data", output.rate, noise.unit_demodulated)):
        measured = np.var(series[:, settled], axis=1)
        predicted = unit * 0.001**2
        np.testing.assert_allclose(measured, predicted, rtol=0.1, err_msg=name)
    assert moving_average_gain([0.0], 1e-3, 5)[0] == 1.0


# ---------------------------------------------------------------------------------------------- emulator


def test_emulator_ticks_publishable_samples_and_never_integrates_a_dropped_input() -> None:
    emulator = GyroEmulator(settings(input_source="vector3_stamped", rate_noise_density=0.0))
    start = 5 * NS
    assert emulator.tick(start) == []
    anchor = emulator.clock.anchor_ns
    assert emulator.push_input(anchor, 1.0)
    assert not emulator.push_input(anchor + 1_000_000, math.nan)
    assert emulator.push_input(anchor + 2_000_000, 1.0)
    assert not emulator.push_input(anchor + 1_000_000, 50.0)  # backwards
    samples = []
    for k in range(1, 101):
        emulator.push_input(anchor + (k + 1) * 5_000_000, 1.0)
        samples += emulator.tick(start + k * 5_000_000)
    assert len(samples) == 100
    truth = [deserialize_message(s.truth, Vector3Stamped).vector.z for s in samples]
    assert truth == [1.0] * 100  # the NaN and the out-of-order 50 rad/s never reached the physics
    rate = [deserialize_message(s.demodulated[0], Imu).angular_velocity.z for s in samples]
    assert all(np.isfinite(rate)) and abs(rate[-1] - 1.0) < 1e-3
    _, _, values = emulator.health(start + 100 * 5_000_000, 0.5)
    assert values["dropped_inputs"] == 2 and values["dropped_non_finite"] == 1
    assert values["dropped_stamp_not_increasing"] == 1


def test_emulator_runtime_changes() -> None:
    emulator = GyroEmulator(settings(instances=2, **{"spread.rate_noise_density": 1e-4}))
    densities = emulator.simulator.drift_noise["rate_noise_density"].copy()
    variance = emulator.rate_variance.copy()
    emulator.tick(NS)
    emulator.tick(NS + 5_000_000)
    changed = emulator.apply(emulator.settings.updated({"rate_noise_density": 0.002, "frame_id": "gyro_frame"}))
    assert changed
    np.testing.assert_allclose(emulator.simulator.drift_noise["rate_noise_density"] - densities, 0.001)
    np.testing.assert_allclose(emulator.rate_variance / variance, (densities + 0.001) ** 2 / densities**2)
    assert (
        emulator.instance_parameters(1)["rate_noise_density"]
        == emulator.population.drift_noise["rate_noise_density"][1]
    )
    sample = emulator.tick(NS + 10_000_000)[0]
    assert deserialize_message(sample.raw[0], Imu).header.frame_id == "gyro_frame"
    assert not emulator.apply(emulator.settings.updated({"profile.kind": "constant", "profile.value": 2.0}))
    assert emulator.profile_source.origin == emulator.clock.elapsed  # the new profile starts now


@pytest.mark.parametrize(("model", "spread"), [("mass_spring", "frequency_mismatch"), ("ring", "mass_mismatch")])
def test_noise_free_demodulated_rate_matches_the_profile_truth_after_settling(model: str, spread: str) -> None:
    """README tolerance: without noise, |rate − truth| ≤ 1e-5·|truth| from 0.3 s on (thesis ramp to 2π)."""
    emulator = GyroEmulator(settings(model=model, rate_noise_density=0.0, seed=2, **{f"spread.{spread}": 1e-4}))
    emulator.tick(NS)
    samples = [s for k in range(1, 201) for s in emulator.tick(NS + k * 5_000_000)]
    rate = np.array([deserialize_message(s.demodulated[0], Imu).angular_velocity.z for s in samples])
    truth = np.array([deserialize_message(s.truth, Vector3Stamped).vector.z for s in samples])
    assert np.all(truth[1:] == 2 * math.pi)
    settled = np.arange(1, 201) * 0.005 >= 0.3
    assert np.max(np.abs(rate - truth)[settled]) <= 1e-5 * 2 * math.pi


ROOT = Path(__file__).resolve().parents[1]


def _generated_block(document: str) -> list[str]:
    """The lines strictly between the two marker lines of docs/parameters.md."""
    lines = document.splitlines()
    assert lines.count(TABLE_BEGIN) == 1 and lines.count(TABLE_END) == 1, "docs/parameters.md lacks its markers"
    return lines[lines.index(TABLE_BEGIN) + 1 : lines.index(TABLE_END)]


def test_parameters_document_is_the_generated_table() -> None:
    """docs/parameters.md holds exactly the table the code declares (every name, default, unit, range, text).

    Power: an exact comparison, so a parameter added, removed, renamed or with a changed default, range,
    runtime flag or description fails until the table is regenerated.
    """
    block = _generated_block((ROOT / "docs" / "parameters.md").read_text(encoding="utf-8"))
    missing = [name for name in NODE_PARAMETERS if not any(row.startswith(f"| `{name}` |") for row in block)]
    assert not missing, f"docs/parameters.md lacks {missing}: regenerate it (see its first section)"
    assert block == markdown_table().splitlines(), (
        "docs/parameters.md's table differs from the code: "
        "run python -m gyro_sim.node_parameters --write docs/parameters.md"
    )


def test_table_writer_replaces_only_the_generated_block() -> None:
    document = f"# title\n\nhand-written text\n{TABLE_BEGIN}\n| stale | table |\n{TABLE_END}\n\nmore text\n"
    written = with_markdown_table(document)
    assert written.startswith("# title\n\nhand-written text\n")
    assert written.endswith(f"{TABLE_END}\n\nmore text\n")
    assert "stale" not in written
    assert _generated_block(written) == markdown_table().splitlines()
    for broken in (document.replace(TABLE_END, ""), document + TABLE_BEGIN + "\n", f"{TABLE_END}\n{TABLE_BEGIN}\n"):
        with pytest.raises(ValueError, match="must hold the line"):
            with_markdown_table(broken)


def test_readme_short_parameter_list_agrees_with_the_code() -> None:
    """README's list of the most used parameters names real parameters, with their defaults and runtime flags.

    Rows name one or more parameters (patterns such as ``spread.<name>`` are skipped); the default cell
    holds one value for all of them or one per name, each led by the generated table's default text.
    """
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "(docs/parameters.md)" in readme
    section = readme[readme.index("### Parameters") :]
    section = section[: section.index("\n#")]
    generated = {}
    for row in markdown_table().splitlines()[2:]:
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        generated[cells[0].strip("`")] = (cells[1], cells[4])
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    assert len(rows) >= 8
    checked = 0
    for row in rows:
        name_cell, default_cell, runtime, _ = (c.strip() for c in row.strip("|").split(" | "))
        names = re.findall(r"`([^`]+)`", name_cell.split("(")[0])
        defaults = [d.split()[0] for d in default_cell.split(", ")]
        assert len(defaults) in (1, len(names)), row
        for name, default in zip(names, defaults * len(names) if len(defaults) == 1 else defaults, strict=True):
            if "<" in name or "*" in name:
                continue
            assert name in generated, f"README names {name!r}, which is not a parameter"
            assert (default, runtime) == generated[name], f"README row for {name!r} disagrees with the code"
            checked += 1
    assert checked >= 15
