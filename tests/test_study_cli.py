"""Study command line: `gyro_study --quick` writes the report, figures and raw results, reproducibly.

Runs the installed console script twice with the same seed (in separate processes) and requires the raw
results to be identical bit for bit; checks that the report puts the thesis' numbers beside ours and
states its interpretation; and checks the physics in the quick results, not just that files appear.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(sys.executable).with_name("gyro_study")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _run(*args: str, timeout: float = 240.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=timeout, check=False)


@pytest.fixture(scope="module")
def quick_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, subprocess.CompletedProcess[str]]:
    first = tmp_path_factory.mktemp("quick_a")
    second = tmp_path_factory.mktemp("quick_b")
    shown = _run("--quick", "--seed", "7", "--out", str(first))
    assert shown.returncode == 0, shown.stderr[-2000:]
    hidden = _run("--quick", "--seed", "7", "--out", str(second), "--no-progress", "--no-plots")
    assert hidden.returncode == 0, hidden.stderr[-2000:]
    return first, second, shown


def test_help_documents_every_option() -> None:
    result = _run("--help", timeout=60)
    assert result.returncode == 0
    for option in (
        "--out",
        "--quick",
        "--seed",
        "--models",
        "--parts",
        "--paths",
        "--max-points",
        "--uq-paths",
        "--uq-levels",
        "--uq-points",
        "--exact-samples",
        "--freq-samples",
        "--qmc-max-exponent",
        "--qmc-replicates",
        "--sobol-exponent",
        "--bootstrap",
        "--mean-tolerance",
        "--std-tolerance",
        "--confidence",
        "--samples-per-period",
        "--chunk",
        "--no-uq-noise",
        "--no-plots",
        "--no-progress",
    ):
        assert option in result.stdout, option


def test_same_seed_reproduces_the_results_bit_for_bit(quick_runs) -> None:
    first, second, _ = quick_runs
    with np.load(first / "results.npz") as a, np.load(second / "results.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        assert len(a.files) > 200
        for key in a.files:
            x, y = a[key], b[key]
            assert x.dtype == y.dtype and x.shape == y.shape, key
            assert x.tobytes() == y.tobytes(), key
    assert (first / "results.json").read_bytes() == (second / "results.json").read_bytes()
    summary = json.loads((first / "results.json").read_text())
    assert summary["seed"] == 7 and len(summary["digest"]) == 64


def test_another_seed_gives_other_draws(quick_runs, tmp_path: Path) -> None:
    first, _, _ = quick_runs
    other = _run(
        "--quick",
        "--seed",
        "8",
        "--parts",
        "qmc",
        "--models",
        "ring",
        "--out",
        str(tmp_path),
        "--no-progress",
        "--no-plots",
    )
    assert other.returncode == 0, other.stderr[-2000:]
    with np.load(first / "results.npz") as a, np.load(tmp_path / "results.npz") as b:
        assert not np.array_equal(a["ring.qmc.mc.mean"], b["ring.qmc.mc.mean"])


def test_output_folder_holds_report_figures_and_progress(quick_runs) -> None:
    first, second, shown = quick_runs
    figures = sorted((first / "figures").glob("*.png"))
    assert len(figures) == 20
    for figure in figures:
        data = figure.read_bytes()
        assert data[:8] == PNG_SIGNATURE and len(data) > 10_000, figure.name
    assert not list((second / "figures").glob("*.png"))  # --no-plots
    assert "%|" in shown.stderr  # the tqdm bar, on stderr
    assert (first / "timing.json").is_file()
    report = (first / "report.md").read_text()
    for text in (
        "## 1. The thesis' numbers beside ours",
        "| 2,000 |",
        "| 3,600 |",
        "| 3,900 |",
        "| 50 |",
        "| 70 |",
        "26,187 points/s",
        "13,000 points at 0.5 s",
        "σ1 = 0.0245",
        "ξ = 1e-9",
        "mismatch ϑ = 0.01 %",
        "Qx = Qy = 1,000",
        "δm = 1e-4",
        "## 8. Reproducibility",
    ):
        assert text in report, text
    for figure in figures:
        assert f"(figures/{figure.name})" in report


def test_quick_results_carry_the_physics(quick_runs) -> None:
    first, _, _ = quick_runs
    summary = json.loads((first / "results.json").read_text())
    for model in ("mass_spring", "ring"):
        entry = summary["models"][model]
        rate = entry["sensitivity"]["inputs"]["rate"]
        scale = rate["reference"]["scale_factor_at_rest_ratio"]
        assert rate["fits"]["time.ratio"]["paired"] == pytest.approx(scale, rel=2e-3)
        assert rate["fits"]["exact.ratio"]["slope"] == pytest.approx(scale, rel=2e-3)
        mismatch = entry["sensitivity"]["inputs"]["mismatch"]
        closed = mismatch["reference"]["closed_form_ratio"]
        assert mismatch["fits"]["exact.ratio"]["paired"] == pytest.approx(closed, rel=0.01)
        qmc = entry["qmc"]["statistics"]["mean"]
        assert qmc["sobol"]["rmse"][-1] < qmc["mc"]["rmse"][-1]
        robustness = entry["robustness"]
        assert robustness["settings"]["no_drift"]["steady_points"] >= summary["budget"]["max_points"]
    mass_spring = summary["models"]["mass_spring"]
    names = [u["name"] for u in mass_spring["sobol"]["inputs"]]
    bias = mass_spring["sobol"]["outputs"]["bias"]
    assert bias["S1"][names.index("rate_bias")] > 0.9
    ratio_peak = mass_spring["frequency"]["points"]["operating"]["fits"]["q2_q1_frequency"]
    assert ratio_peak["paired"] == pytest.approx(164536.0, rel=1e-3)


def test_device_sets_the_model_and_the_operating_point(tmp_path: Path) -> None:
    """``--device crh03``: the ring model only, at the preset's resonator values; a bad device exits 2."""
    from gyro_sim.device import load_device

    part = load_device("crh03")
    result = _run("--device", "crh03", "--quick", "--parts", "frequency", "--no-plots", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr[-2000:]
    found = list(tmp_path.rglob("*.json"))
    entry = None
    for path in found:
        data = json.loads(path.read_text())
        if isinstance(data, dict) and "models" in data:
            entry = data["models"]
            break
    assert entry is not None, [p.name for p in found]
    assert list(entry) == ["ring"]
    for name, value in part.resonator.items():
        assert entry["ring"]["fixed"][name] == value
    bad = _run("--device", "no_such_part", "--quick", "--out", str(tmp_path / "bad"), timeout=60)
    assert bad.returncode == 2 and "no_such_part" in bad.stderr and "Traceback" not in bad.stderr
