"""Writing the bench's outputs: datasheet.md, datasheet.json and Kalibr's imu.yaml."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from gyro_uq.characterize.figures import FigureSummary

__all__ = ["write_datasheet_json", "write_datasheet_markdown", "write_kalibr"]


def _number(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "—"
    return f"{value:.5g}"


def write_datasheet_markdown(path: Path, header: Mapping[str, Any], rows: Sequence[FigureSummary]) -> Path:
    """A table in datasheet units: specified, measured, uncertainty (95 %), tolerance, status."""
    devices = int(header["devices"])
    lines = [
        f"# Datasheet: {header['device']} (gyro-emu virtual test bench, {header['mode']})",
        "",
        f"Devices: {devices} (seed {header['seed']}); mode: {header['mode']}; output rate "
        f"{header['output_rate']:g} Hz. {header['composition']}",
        "",
    ]
    spread = " std |" if devices > 1 else ""
    lines.append(
        f"| figure | unit | specified | measured{' (mean)' if devices > 1 else ''} |{spread} "
        "uncertainty (95 %) | tolerance | result | note |"
    )
    lines.append("|---|---|---|---|" + ("---|" if devices > 1 else "") + "---|---|---|---|")
    for row in rows:
        std = f" {_number(row.std)} |" if devices > 1 else ""
        specified = _number(row.specified)
        if row.comparison == "at_most" and row.specified is not None:
            specified = f"≤ {specified}"
        lines.append(
            f"| {row.label} | {row.unit} | {specified} | {_number(row.mean)} |{std} "
            f"±{_number(row.uncertainty)} | {_number(row.tolerance)} | {row.status} | {row.note} |"
        )
    lines += [
        "",
        "Result: pass = within tolerance with an uncertainty below it; fail = beyond tolerance plus "
        "uncertainty; inconclusive = the record cannot decide; report = nothing specified; not measured = the "
        "bench could not apply the procedure's stimulus to this device (the note says why; no value is given). "
        "A bound (≤ s): pass = measured + uncertainty ≤ s, fail = measured − uncertainty > s.",
        "",
    ]
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def write_datasheet_json(
    path: Path,
    header: Mapping[str, Any],
    rows: Sequence[FigureSummary],
    matrices: Mapping[str, Any] | None = None,
) -> Path:
    """Every figure with its per-device values; no wall-clock data, so a seed gives the same bytes.

    ``matrices`` (JSON-ready, e.g. the per-device cross-axis matrices) goes under the key ``"matrices"``.
    """
    data = {**header, "figures": {row.key: {k: v for k, v in vars(row).items() if k != "key"} for row in rows}}
    if matrices is not None:
        data["matrices"] = dict(matrices)
    path.write_text(json.dumps(data, indent=1, sort_keys=True, allow_nan=True) + "\n", encoding="utf-8")
    return path


def write_kalibr(path: Path, noise_density: float, random_walk: float, update_rate: float, rostopic: str) -> Path:
    """Kalibr ``imu.yaml`` (gyroscope keys; rad/s/√Hz, rad/s²/√Hz, Hz): the measured N and K."""
    text = (
        "# Kalibr IMU noise file written by gyro_characterize from the measured Allan deviation (gyroscope only;\n"
        "# the accelerometer is not characterised by this bench).\n"
        f"gyroscope_noise_density: {noise_density!r}  # rad/s/sqrt(Hz), N\n"
        f"gyroscope_random_walk: {random_walk!r}  # rad/s^2/sqrt(Hz), K\n"
        f"update_rate: {update_rate!r}  # Hz\n"
        f"rostopic: {rostopic}\n"
    )
    path.write_text(text, encoding="utf-8")
    return path
