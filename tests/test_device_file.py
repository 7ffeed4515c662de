"""Device files: unit conversions against hand-computed values, presets from the installed package,
Kalibr files, and bad input naming field, value and what is allowed."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

import gyro_sim
from gyro_sim.device import load_device, parse_quantity, preset_names

DEG = math.pi / 180.0


@pytest.mark.parametrize(
    ("text", "kind", "si"),
    [
        ("1 deg/sqrt(h)", "rate_noise_density", math.pi / 180.0 / 60.0),  # 1 °/√h = π/180/60 rad/√s
        ("0.15 °/√hr", "rate_noise_density", 0.15 * math.pi / 180.0 / 60.0),
        ("0.0028 dps/√Hz", "rate_noise_density", 0.0028 * math.pi / 180.0),
        ("1 deg/h", "rate", math.pi / 180.0 / 3600.0),
        ("2000 °/s", "rate", 2000.0 * math.pi / 180.0),
        ("1 deg/h/sqrt(h)", "rate_random_walk", math.pi / 180.0 / 3600.0 / 60.0),
        ("1 deg/s/g", "g_sensitivity", math.pi / 180.0 / 9.80665),
        ("50 ppm/°C", "relative_temperature_coefficient", 50e-6),
        ("0.005 dps/K", "bias_temperature_coefficient", 0.005 * math.pi / 180.0),
        ("25 °C", "temperature", 298.15),
        ("2 min", "time", 120.0),
        ("14 kHz", "angular_frequency", 2.0 * math.pi * 14e3),
    ],
)
def test_conversions_equal_hand_computed_values(text: str, kind: str, si: float) -> None:
    assert parse_quantity("field", text, kind) == pytest.approx(si, rel=1e-12)


def test_presets_load_from_the_installed_package() -> None:
    assert "site-packages" in gyro_sim.__file__  # the non-editable install, not the source tree
    names = preset_names()
    assert {"thesis", "adis16495", "icm42688p", "crh03"} <= set(names)
    for name in names:
        device = load_device(name)
        assert device.rate_range > 0 and device.demodulator_bandwidth > 0
    adis = load_device("adis16495")
    assert adis.drift_noise["rate_noise_density"] == pytest.approx(0.09 * DEG / 60.0)
    assert adis.error_parameters["bias_instability"] == pytest.approx(0.8 * DEG / 3600.0)
    assert adis.drift_noise["drift_coefficient"] == 0.0  # the thesis drift is not inherited
    assert "Rev. C" in adis.sources["angle_random_walk"]
    assert load_device("crh03").model == "ring"


def test_kalibr_file_takes_the_rest_from_the_default_device(tmp_path: Path) -> None:
    path = tmp_path / "imu.yaml"
    path.write_text("gyroscope_noise_density: 1.7e-4\ngyroscope_random_walk: 2.0e-5\nupdate_rate: 200.0\n")
    device = load_device(path)
    thesis = load_device("thesis")
    assert device.drift_noise["rate_noise_density"] == 1.7e-4
    assert device.error_parameters["rate_random_walk"] == 2.0e-5
    assert device.output_rate == 200.0
    assert device.model == thesis.model and device.rate_range == thesis.rate_range


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ("angle_random_walk: 0.15", r"angle_random_walk=0.15 has no unit; allowed units: .*deg/sqrt\(h\)"),
        ("angle_random_walk: 0.15 furlong", r"angle_random_walk='0.15 furlong' has the unknown unit"),
        ("angle_random_walk: -0.15 deg/sqrt(h)", r"rate_noise_density.*-0.15.*allowed range"),
        ("bias_correlation_time: 0 s", r"bias_correlation_time.*0.*allowed range \(0, inf\)"),
        ("bias_correlation_time: -3 s", r"bias_correlation_time.*-3.*allowed range"),
        ("bias_instability: fast", r"bias_instability='fast' has no number"),
    ],
)
def test_bad_values_are_rejected_by_name(tmp_path: Path, line: str, match: str) -> None:
    path = tmp_path / "part.yaml"
    path.write_text(f"gyroscope:\n  {line}\n")
    with pytest.raises(ValueError, match=match):
        load_device(path)


def test_unknown_preset_and_kalibr_negative_density(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"device='no_such_part' is not a preset.*allowed presets: \["):
        load_device("no_such_part")
    path = tmp_path / "imu.yaml"
    path.write_text("gyroscope_noise_density: -1.0e-4\n")
    with pytest.raises(ValueError, match=r"rate_noise_density.*-0.0001.*allowed range"):
        load_device(path)


def _readme_yaml_blocks() -> list[str]:
    """The ```yaml blocks of README.md's section "Emulate your part", in order."""
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("\n## Emulate your part\n") :]
    section = section[: section.index("\n## ", 1)]
    return re.findall(r"```yaml\n(.*?)```", section, flags=re.DOTALL)


def test_readme_device_files_load_with_the_values_they_state(tmp_path: Path) -> None:
    """README's datasheet and Kalibr examples are valid device files and mean what their units say.

    Power: the section's two YAML blocks must be found (a pattern matching nothing fails), every field is
    loaded by load_device (an unknown field, unit or section raises), and the SI values are compared with
    hand conversions (a unit read wrongly fails).
    """
    blocks = _readme_yaml_blocks()
    assert len(blocks) == 2, "README's 'Emulate your part' should hold a datasheet and a Kalibr example"
    datasheet, kalibr = tmp_path / "my_gyro.yaml", tmp_path / "imu.yaml"
    datasheet.write_text(blocks[0], encoding="utf-8")
    kalibr.write_text(blocks[1], encoding="utf-8")
    part = load_device(datasheet)
    assert part.name == "my-gyro" and part.model == "mass_spring"
    assert part.drift_noise["rate_noise_density"] == pytest.approx(0.15 * DEG / 60.0, rel=1e-12)
    p = part.error_parameters
    assert p["bias_instability"] == pytest.approx(2.0 * DEG / 3600.0, rel=1e-12)
    assert p["rate_random_walk"] == pytest.approx(1.0 * DEG / 3600.0 / 60.0, rel=1e-12)
    assert p["bias_correlation_time"] == 200.0
    assert p["g_sensitivity_x"] == p["g_sensitivity_z"] == pytest.approx(0.005 * DEG / 9.80665, rel=1e-12)
    assert p["scale_factor_temperature_coefficient"] == pytest.approx(30e-6, rel=1e-12)
    assert p["reference_temperature"] == pytest.approx(298.15, rel=1e-12)
    assert (part.demodulator_bandwidth, part.output_rate) == (50.0, 400.0)
    assert part.rate_range == pytest.approx(500.0 * DEG, rel=1e-12)
    assert part.thermal.frequency_coefficient == pytest.approx(-30e-6, rel=1e-12)
    assert part.misalignment_stddev == pytest.approx(1e-3, rel=1e-12)
    imu = load_device(kalibr)
    assert imu.drift_noise["rate_noise_density"] == 1.7e-4
    assert imu.error_parameters["rate_random_walk"] == 2.0e-5
    assert imu.output_rate == 200.0
