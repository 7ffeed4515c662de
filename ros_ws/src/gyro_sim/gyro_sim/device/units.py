"""Datasheet units → SI: quantities written as "<number> <unit>", one table per kind of quantity.

Each kind lists its allowed unit spellings and their factor to SI. Spellings are normalised first (° → deg,
√ → sqrt, hr → h, sec → s, dps → deg/s, °C → degC, spaces removed), so "0.15 °/√hr" and "0.15 deg/sqrt(h)"
are the same. Temperature differences: 1 degC = 1 K in coefficients (per-degC equals per-K).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping

__all__ = ["G0", "UNITS", "parse_quantity"]

G0 = 9.80665  # m/s², standard gravity (the "g" of °/s/g)
_DEG = math.pi / 180.0
_H = 3600.0
_SQRT_H = 60.0  # √(3600 s)

UNITS: Mapping[str, Mapping[str, float]] = {
    # Angle random walk / rate noise density: SI rad/s/√Hz = rad/√s.
    "rate_noise_density": {
        "rad/s/sqrt(Hz)": 1.0,
        "rad/sqrt(s)": 1.0,
        "deg/s/sqrt(Hz)": _DEG,
        "mdeg/s/sqrt(Hz)": 1e-3 * _DEG,
        "deg/sqrt(s)": _DEG,
        "deg/sqrt(h)": _DEG / _SQRT_H,
        "deg/h/sqrt(Hz)": _DEG / _H,
    },
    # Rates and rate-valued biases: SI rad/s. "/LSB" spellings for the output resolution.
    "rate": {
        "rad/s": 1.0,
        "deg/s": _DEG,
        "mdeg/s": 1e-3 * _DEG,
        "deg/h": _DEG / _H,
        "rad/s/LSB": 1.0,
        "deg/s/LSB": _DEG,
        "mdeg/s/LSB": 1e-3 * _DEG,
    },
    # Rate random walk: SI rad/s/√s = rad/s²/√Hz (Kalibr's gyroscope_random_walk).
    "rate_random_walk": {
        "rad/s/sqrt(s)": 1.0,
        "rad/s^2/sqrt(Hz)": 1.0,
        "deg/s/sqrt(s)": _DEG,
        "deg/s/sqrt(h)": _DEG / _SQRT_H,
        "deg/h/sqrt(h)": _DEG / _H / _SQRT_H,
    },
    "time": {"s": 1.0, "ms": 1e-3, "min": 60.0, "h": _H},
    "frequency": {"Hz": 1.0, "kHz": 1e3},
    "angular_frequency": {"rad/s": 1.0, "Hz": 2.0 * math.pi, "kHz": 2e3 * math.pi},
    # g-sensitivity: SI rad/s per m/s².
    "g_sensitivity": {
        "rad/s/(m/s^2)": 1.0,
        "rad/s/g": 1.0 / G0,
        "deg/s/g": _DEG / G0,
        "deg/h/g": _DEG / _H / G0,
    },
    # Bias temperature coefficient: SI rad/s/K.
    "bias_temperature_coefficient": {
        "rad/s/K": 1.0,
        "deg/s/K": _DEG,
        "deg/s/degC": _DEG,
        "mdeg/s/K": 1e-3 * _DEG,
        "mdeg/s/degC": 1e-3 * _DEG,
        "deg/h/K": _DEG / _H,
        "deg/h/degC": _DEG / _H,
    },
    # Relative coefficients: SI 1/K.
    "relative_temperature_coefficient": {
        "1/K": 1.0,
        "ppm/K": 1e-6,
        "ppm/degC": 1e-6,
        "%/K": 1e-2,
        "%/degC": 1e-2,
    },
    "temperature": {"K": 1.0},  # degC is an offset, handled in parse_quantity
    "mass": {"kg": 1.0, "g": 1e-3, "mg": 1e-6, "ug": 1e-9},
    "force": {"N": 1.0, "mN": 1e-3, "uN": 1e-6, "nN": 1e-9},
    "angle": {"rad": 1.0, "mrad": 1e-3, "urad": 1e-6, "deg": _DEG},
    "dimensionless": {"1": 1.0, "ppm": 1e-6, "%": 1e-2},
}

_REPLACEMENTS = (
    ("°C", "degC"),
    ("℃", "degC"),
    ("°", "deg"),
    ("µ", "u"),
    ("μ", "u"),
    ("²", "^2"),
    ("dps", "deg/s"),
    ("/sec", "/s"),
    ("/hr", "/h"),
    ("(hr)", "(h)"),
    ("√hr", "sqrt(h)"),
)
_NUMBER = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")


def _normalise(unit: str) -> str:
    text = unit.replace(" ", "")
    for old, new in _REPLACEMENTS:
        text = text.replace(old, new)
    text = re.sub(r"√\(?([A-Za-z]+)\)?", r"sqrt(\1)", text)
    text = re.sub(r"sqrt([A-Za-z]+)", r"sqrt(\1)", text)
    return text.replace("sqrt(hr)", "sqrt(h)")


def parse_quantity(field: str, value: object, kind: str) -> float:
    """The SI value of ``value`` ("<number> <unit>") for a quantity of kind ``kind``.

    Raises
    ------
    ValueError
        Naming ``field``, the value and the allowed units, if the value has no unit, an unknown unit or
        no number.
    """
    allowed = UNITS[kind]
    shown = ", ".join(list(allowed) + (["degC"] if kind == "temperature" else []))
    if isinstance(value, bool) or not isinstance(value, str | int | float):
        raise ValueError(f"{field}={value!r} is not a quantity; write '<number> <unit>' with a unit from: {shown}")
    match = _NUMBER.match(str(value))
    if match is None:
        raise ValueError(f"{field}={value!r} has no number; write '<number> <unit>' with a unit from: {shown}")
    number, unit = float(match.group(1)), _normalise(match.group(2))
    if not unit and kind != "dimensionless":
        raise ValueError(f"{field}={value!r} has no unit; allowed units: {shown}")
    if kind == "temperature" and unit == "degC":
        return number + 273.15
    if not unit:
        return number
    if unit not in allowed:
        raise ValueError(f"{field}={value!r} has the unknown unit {match.group(2)!r}; allowed units: {shown}")
    return number * allowed[unit]
