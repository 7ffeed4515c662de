"""Run segments and liveness of the UQ node's engine, without DDS (issue 9, defects 5 and 6)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gyro_uq.demo import DemoResult, exit_code
from gyro_uq.merge import main as merge_main
from gyro_uq.stats.accumulator import SHARED, UqSettings
from gyro_uq.stats.liveness import DEAD, NEVER, OK, STALE, Liveness
from gyro_uq.stats.resume import ResumeHold
from gyro_uq.stats.segments import SegmentedRun

P = 5_000_000
T0 = 1_750_000_000_000_000_000 + 777
SETTINGS = UqSettings(P, steady_start=0.1)


def restarted_run(run: SegmentedRun, instances: range, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """1000 samples, then the emulator restarts 60 s later and sends 600 more (another bias)."""
    first = np.arange(1, 1001)
    second = np.arange(1, 601) + 1000 + 60 * 200
    rates = {}
    for name, k, bias in (("first", first, 0.01), ("second", second, -0.02)):
        stamps = T0 + k * P
        run.add("truth", SHARED, stamps, np.ones(k.size))
        values = 1.0 + bias + rng.normal(0, 0.01, (12, k.size))
        rates[name] = values
        for i in instances:
            run.add("data", i, stamps, values[i])
        run.current.process()
    run.current.process(final=True)
    return rates


def test_a_restart_after_a_gap_starts_a_new_segment_with_its_own_statistics() -> None:
    closed = []
    run = SegmentedRun(SETTINGS, segment_gap=10.0, on_close=closed.append)
    rates = restarted_run(run, range(12), np.random.default_rng(1))
    assert run.index == 1 and len(closed) == 1 and "jumped +60.005 s" in run.reason
    summary = run.summary()
    assert [s["index"] for s in summary["segments"]] == [0, 1]
    old, new = summary["earlier_segments"][0], summary
    assert old["loss"]["data"]["received"] == 12 * 1000 and new["loss"]["data"]["received"] == 12 * 600
    assert old["lossless"] and new["lossless"]  # the restart is not a gap of 12 000 missing samples
    # Each segment's steady window starts 0.1 s after its own origin (its first stamp minus one period).
    for part, name, count in ((old, "first", 1000), (new, "second", 600)):
        error = rates[name][:, 19:] - 1.0
        np.testing.assert_allclose(part["channels"]["data"]["instances"]["error_mean"], error.mean(axis=1),
                                   rtol=1e-10, atol=1e-14)  # fmt: skip
        assert part["channels"]["data"]["instances"]["steady_count"] == [count - 19] * 12


def test_merge_combines_segments_of_equal_origin_and_keeps_restarts_apart(tmp_path: Path) -> None:
    single = SegmentedRun(SETTINGS, origin_ns=T0)
    restarted_run(single, range(12), np.random.default_rng(2))
    files = []
    for name, instances in (("a", range(0, 5)), ("b", range(5, 12))):
        part = SegmentedRun(SETTINGS, origin_ns=T0)
        restarted_run(part, instances, np.random.default_rng(2))
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(part.summary()))
        files.append(str(path))
    assert merge_main([*files, "-o", str(tmp_path / "merged")]) == 0
    merged = json.loads((tmp_path / "merged" / "uq_summary.json").read_text())
    expected = single.summary()
    assert len(merged["segments"]) == 2 and merged["segments"][1]["instances"] == 12
    for got, want in ((merged["earlier_segments"][0], expected["earlier_segments"][0]), (merged, expected)):
        for field in ("error_mean", "error_std", "steady_count", "received"):
            np.testing.assert_allclose(got["channels"]["data"]["instances"][field],
                                       want["channels"]["data"]["instances"][field], rtol=1e-12)  # fmt: skip
        assert got["origin_ns"] == want["origin_ns"]


def test_liveness_goes_stale_then_dead_and_counts_the_overdue_samples() -> None:
    live = Liveness(stale_timeout=2.0, dead_timeout=10.0, sample_period_ns=P)
    live.expect([("data", 0), ("data", 1)], 0)
    live.arrived(("data", 0), 1_000_000_000)
    states = {s.key: s for s in live.report(2_500_000_000).streams}
    assert states[("data", 0)].state == OK and states[("data", 1)].state == NEVER
    stale = live.report(3_500_000_000).streams[0]
    assert stale.state == STALE and stale.overdue_samples == 500  # 2.5 s at 200 Hz
    dead = live.report(11_000_000_000).streams[0]
    assert dead.state == DEAD and dead.overdue_samples == 2000
    live.arrived(("data", 0), 11_100_000_000)
    assert live.report(11_200_000_000).streams[0].overdue_samples == 0


def test_only_a_stream_heard_before_and_silent_for_stale_timeout_resumes() -> None:
    live = Liveness(stale_timeout=2.0, dead_timeout=10.0, sample_period_ns=P)
    live.expect([("data", 0)], 0)
    assert not live.resumed_after_silence(("data", 0), 5_000_000_000)  # never heard: the run's start, not a resume
    live.arrived(("data", 0), 5_000_000_000)
    assert not live.resumed_after_silence(("data", 0), 6_999_999_999)
    assert live.resumed_after_silence(("data", 0), 7_000_000_000)
    live.restart(7_000_000_000)  # a new segment: expected afresh, so its samples are not held any more
    assert not live.resumed_after_silence(("data", 0), 20_000_000_000)


def test_the_resume_hold_keeps_every_item_in_order_and_releases_on_restart_or_after_its_bound() -> None:
    """A hold that dropped, reordered or never released items fails here (they are counted one by one)."""
    hold: ResumeHold[int] = ResumeHold(hold_s=2.0)
    assert hold.admit("a", [1, 2], resumed=False, now_s=0.0) == [1, 2]  # a stream that keeps delivering
    assert hold.admit("a", [3], resumed=True, now_s=0.0) == [] and hold.holds("a")
    assert hold.admit("a", [4, 5], resumed=True, now_s=1.9) == [] and hold.held_count() == 3
    assert hold.held_for(1.9) == pytest.approx(1.9)
    assert hold.admit("a", [6], resumed=False, now_s=1.95) == [3, 4, 5, 6]  # restart seen: released whole
    assert not hold.holds("a") and hold.expired == 0
    assert hold.admit("b", [7], resumed=True, now_s=10.0) == []
    assert hold.admit("b", [], resumed=True, now_s=11.9) == []
    assert hold.admit("b", [8], resumed=True, now_s=12.0) == [7, 8] and hold.expired == 1  # bound: same run
    assert hold.admit("c", [], resumed=True, now_s=0.0) == [] and not hold.holds("c")  # nothing to hold
    assert ResumeHold[int](hold_s=0.0).admit("a", [1], resumed=True, now_s=0.0) == [1]
    with pytest.raises(ValueError, match=r"hold_s=-1\.0 s must be a finite value >= 0"):
        ResumeHold[int](hold_s=-1.0)


def test_demo_exits_non_zero_when_nothing_was_received(tmp_path: Path) -> None:
    """Defect 6 (last part): the demo exited 0 with a run that received nothing."""

    def result(received: dict[str, int]) -> DemoResult:
        return DemoResult(tmp_path, tmp_path, tmp_path, tmp_path, None, None, None, received, False, False,
                          {"uq": 0, "emulator": 0})  # fmt: skip

    assert exit_code(result({})) == 1
    assert exit_code(result({"data": 0, "truth": 0})) == 1
    assert exit_code(result({"data": 10, "truth": 10})) == 0
