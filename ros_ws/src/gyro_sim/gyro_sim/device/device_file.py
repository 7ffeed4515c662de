"""Device files: a gyroscope described in datasheet units (YAML) or in the Kalibr ``imu.yaml`` convention.

Datasheet file (every value "<number> <unit>", or a mapping ``{value: ..., source: ...}`` citing it)::

    device: {name: ADIS16495-1, model: mass_spring, source: "ADIS16495 data sheet Rev. C"}
    gyroscope:
      angle_random_walk: 0.09 deg/sqrt(h)      # or rate_noise_density: ... deg/s/sqrt(Hz)
      bias_instability: 0.8 deg/h
      rate_random_walk: 0.0 deg/h/sqrt(h)
      bias_stddev: 0 deg/s
      bias_correlation_time: 100 s
      turn_on_bias_stddev: 0.2 deg/s
      g_sensitivity: 0.009 deg/s/g             # or {x: ..., y: ..., z: ...}
      bias_temperature_coefficient: 0.005 deg/s/K
      scale_factor_temperature_coefficient: 50 ppm/K
      reference_temperature: 25 degC
      quantization_step: 0.061 deg/s/LSB
      bandwidth: 50 Hz                         # the demodulator bandwidth
      range: 2000 deg/s                        # the full-scale range
      output_rate: 1000 Hz
    resonator: {drive_natural_frequency: 25 kHz, drive_quality_factor: 1000, ...}   # MODEL_SPECS names
    resonator_thermal:                         # the physics' temperature coefficients (thermal.py)
      frequency_coefficient: -30 ppm/K
      quality_factor_coefficient: -0.2 %/K
      differential_frequency_coefficient: 0 ppm/K
      differential_frequency_coefficient_spread: 2 ppm/K
    triad:                                     # axes xyz only
      misalignment_stddev: 1 mrad              # off-diagonal draws per device
      misalignment: [[0, 0.001, 0], [0, 0, 0], [0, 0, 0]]   # systematic cross-axis matrix (optional)

Kalibr file: ``gyroscope_noise_density`` [rad/s/√Hz], ``gyroscope_random_walk`` [rad/s²/√Hz],
``update_rate`` [Hz] as bare numbers (Kalibr's convention); its accelerometer keys and ``rostopic`` are
accepted and ignored. Every other field of a device (model, resonator, bandwidth, range, output rate and
the terms a file does not set) comes from the default device, :data:`DEFAULT_DEVICE` (the thesis
device). The thesis' exponential drift (eq. 2.10) belongs to the thesis preset only and is not inherited.
"""

from __future__ import annotations

import importlib.resources
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from gyro_sim.core.errors import ERROR_MODEL_SPECS, ResonatorThermalModel
from gyro_sim.core.parameters import DRIFT_NOISE_SPECS
from gyro_sim.core.resonators import MODEL_SPECS
from gyro_sim.core.simulator import DEFAULT_RATE_RANGE
from gyro_sim.device.units import parse_quantity

__all__ = ["DEFAULT_DEVICE", "Device", "load_device", "preset_names"]

DEFAULT_DEVICE = "thesis"

# Gyroscope fields of a datasheet file: (kind of quantity, the SI parameter it sets).
_GYRO_FIELDS: Mapping[str, tuple[str, str]] = {
    "angle_random_walk": ("rate_noise_density", "rate_noise_density"),
    "rate_noise_density": ("rate_noise_density", "rate_noise_density"),
    "bias_instability": ("rate", "bias_instability"),
    "flicker_band_low": ("time", "flicker_band_low"),
    "flicker_band_high": ("time", "flicker_band_high"),
    "rate_random_walk": ("rate_random_walk", "rate_random_walk"),
    "bias_stddev": ("rate", "bias_stddev"),
    "bias_correlation_time": ("time", "bias_correlation_time"),
    "turn_on_bias_stddev": ("rate", "turn_on_bias_stddev"),
    "bias_temperature_coefficient": ("bias_temperature_coefficient", "bias_temperature_coefficient"),
    "scale_factor_temperature_coefficient": (
        "relative_temperature_coefficient",
        "scale_factor_temperature_coefficient",
    ),
    "reference_temperature": ("temperature", "reference_temperature"),
    "quantization_step": ("rate", "quantization_step"),
    "bandwidth": ("frequency", "demodulator_bandwidth"),
    "range": ("rate", "rate_range"),
    "output_rate": ("frequency", "output_rate"),
}
_DRIFT_FIELDS: Mapping[str, str] = {"drift_coefficient": "rate", "drift_exponent": "frequency", "rate_bias": "rate"}
_KALIBR_GYRO = {"gyroscope_noise_density": "rate_noise_density", "gyroscope_random_walk": "rate_random_walk"}
_KALIBR_OTHER = {"accelerometer_noise_density", "accelerometer_random_walk", "rostopic", "update_rate"}
_RESONATOR_KINDS = {"rad/s": "angular_frequency", "kg": "mass", "N": "force", "rad": "angle", "1": "dimensionless"}
_DEVICE_SCALARS = ("demodulator_bandwidth", "rate_range", "output_rate")
# Values that must be > 0 once converted (the error-model specs check the rest).
_POSITIVE = {"demodulator_bandwidth", "rate_range", "output_rate"}


@dataclass(frozen=True)
class Device:
    """A gyroscope part in SI units, ready for a Population, an ErrorModel and a GyroSimulator.

    Attributes
    ----------
    name, model : str
        Part name; resonator model (``mass_spring`` or ``ring``).
    error_parameters : dict
        :data:`~gyro_sim.core.errors.ERROR_MODEL_SPECS` values (SI) except ``rate_noise_density``.
    drift_noise : dict
        :data:`~gyro_sim.core.parameters.DRIFT_NOISE_SPECS` values (SI): the white noise N lives here.
    resonator : dict
        Resonator parameter values (SI) overriding the model's defaults.
    demodulator_bandwidth, rate_range, output_rate : float
        [Hz], [rad/s], [Hz].
    sources : dict
        Field → citation text from the file.
    thermal : ResonatorThermalModel
        Temperature coefficients of the resonator physics (reference temperature: the gyroscope's).
    misalignment_stddev : float
        Triads: standard deviation of each off-diagonal cross-axis element [rad].
    misalignment : tuple of three tuples, or None
        Triads: the systematic cross-axis matrix E (dimensionless).
    """

    name: str
    model: str
    error_parameters: dict[str, float]
    drift_noise: dict[str, float]
    resonator: dict[str, float]
    demodulator_bandwidth: float
    rate_range: float
    output_rate: float
    sources: dict[str, str] = field(default_factory=dict)
    thermal: ResonatorThermalModel = field(default_factory=ResonatorThermalModel)
    misalignment_stddev: float = 0.0
    misalignment: tuple[tuple[float, ...], ...] | None = None


def preset_names() -> list[str]:
    """Names of the presets shipped as package data (``gyro_sim/device/presets/*.yaml``)."""
    root = importlib.resources.files("gyro_sim.device") / "presets"
    return sorted(p.name.removesuffix(".yaml") for p in root.iterdir() if p.name.endswith(".yaml"))


def _read_preset(name: str) -> dict[str, Any]:
    names = preset_names()
    if name not in names:
        raise ValueError(f"device={name!r} is not a preset or an existing file; allowed presets: {names}")
    text = (importlib.resources.files("gyro_sim.device") / "presets" / f"{name}.yaml").read_text(encoding="utf-8")
    return _yaml_mapping(text, f"preset {name}")


def _yaml_mapping(text: str, origin: str) -> dict[str, Any]:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ValueError(f"{origin} is not valid YAML: {error}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{origin} holds {type(data).__name__}; a YAML mapping is required")
    return data


def _value_and_source(entry: Any) -> tuple[Any, str | None]:
    if isinstance(entry, dict):
        if "value" not in entry:
            raise ValueError(f"entry {entry!r} has no 'value'; allowed keys: value, source, note")
        return entry["value"], entry.get("source")
    return entry, None


def _check_value(name: str, si: float, raw: Any, unit: str) -> float:
    spec = ERROR_MODEL_SPECS.get(name) or DRIFT_NOISE_SPECS.get(name)
    try:
        if spec is not None:
            spec.validate(si, name=name)
        elif name in _POSITIVE and not si > 0.0:
            raise ValueError(f"{name}={si!r} {unit} is outside the allowed range (0, inf) {unit}")
    except ValueError as error:
        raise ValueError(f"{name}={raw!r}: {error}") from None
    return si


def _from_datasheet(data: Mapping[str, Any], base: Device, origin: str) -> Device:
    sections = {"device", "gyroscope", "resonator", "drift", "resonator_thermal", "triad"}
    unknown = sorted(set(data) - sections)
    if unknown:
        raise ValueError(f"{origin}: unknown section(s) {unknown}; allowed: {sorted(sections)}")
    header = data.get("device") or {}
    model = str(header.get("model", base.model))
    if model not in MODEL_SPECS:
        raise ValueError(f"{origin}: device.model={model!r}; allowed: {sorted(MODEL_SPECS)}")
    errors = dict(base.error_parameters)
    drift = {name: 0.0 if name != "rate_noise_density" else base.drift_noise[name] for name in DRIFT_NOISE_SPECS}
    scalars = {name: getattr(base, name) for name in _DEVICE_SCALARS}
    sources: dict[str, str] = {}
    gyro = data.get("gyroscope") or {}
    unknown = sorted(set(gyro) - set(_GYRO_FIELDS) - {"g_sensitivity"})
    if unknown:
        raise ValueError(f"{origin}: unknown gyroscope field(s) {unknown}; allowed: {sorted(_GYRO_FIELDS)}")
    if "angle_random_walk" in gyro and "rate_noise_density" in gyro:
        raise ValueError(f"{origin}: give angle_random_walk or rate_noise_density, not both (they are one term)")
    for key, entry in gyro.items():
        raw, source = _value_and_source(entry)
        if source:
            sources[key] = str(source)
        if key == "g_sensitivity":
            axes = raw if isinstance(raw, dict) else {"x": raw, "y": raw, "z": raw}
            if set(axes) - {"x", "y", "z"}:
                raise ValueError(f"g_sensitivity={raw!r}; allowed: one quantity or a mapping of x, y, z")
            for axis, quantity in axes.items():
                errors[f"g_sensitivity_{axis}"] = parse_quantity(f"g_sensitivity.{axis}", quantity, "g_sensitivity")
            continue
        kind, name = _GYRO_FIELDS[key]
        si = _check_value(name, parse_quantity(key, raw, kind), raw, "SI")
        if name == "rate_noise_density":
            drift[name] = si
        elif name in scalars:
            scalars[name] = si
        else:
            errors[name] = si
    for key, entry in (data.get("drift") or {}).items():
        if key not in _DRIFT_FIELDS:
            raise ValueError(f"{origin}: unknown drift field {key!r}; allowed: {sorted(_DRIFT_FIELDS)}")
        raw, _ = _value_and_source(entry)
        drift[key] = _check_value(key, parse_quantity(key, raw, _DRIFT_FIELDS[key]), raw, "SI")
    resonator = dict(base.resonator) if model == base.model else {}
    specs = MODEL_SPECS[model]
    for key, entry in (data.get("resonator") or {}).items():
        if key not in specs:
            raise ValueError(f"{origin}: unknown resonator parameter {key!r} for {model}; allowed: {sorted(specs)}")
        raw, source = _value_and_source(entry)
        if source:
            sources[f"resonator.{key}"] = str(source)
        si = parse_quantity(key, raw, _RESONATOR_KINDS[specs[key].unit])
        try:
            resonator[key] = specs[key].validate(si)
        except ValueError as error:
            raise ValueError(f"{key}={raw!r}: {error}") from None
    thermal = _thermal_section(data.get("resonator_thermal") or {}, errors["reference_temperature"], origin)
    stddev, matrix = _triad_section(data.get("triad") or {}, origin)
    return Device(
        str(header.get("name", origin)),
        model,
        errors,
        drift,
        resonator,
        sources=sources,
        thermal=thermal,
        misalignment_stddev=stddev,
        misalignment=matrix,
        **scalars,
    )


_THERMAL_FIELDS = (
    "frequency_coefficient",
    "quality_factor_coefficient",
    "differential_frequency_coefficient",
    "differential_frequency_coefficient_spread",
)


def _thermal_section(section: Mapping[str, Any], reference: float, origin: str) -> ResonatorThermalModel:
    unknown = sorted(set(section) - set(_THERMAL_FIELDS))
    if unknown:
        raise ValueError(f"{origin}: unknown resonator_thermal field(s) {unknown}; allowed: {list(_THERMAL_FIELDS)}")
    values = {
        key: parse_quantity(key, _value_and_source(entry)[0], "relative_temperature_coefficient")
        for key, entry in section.items()
    }
    try:
        return ResonatorThermalModel(**values, reference_temperature=reference)
    except ValueError as error:
        raise ValueError(f"{origin}: resonator_thermal: {error}") from None


def _triad_section(section: Mapping[str, Any], origin: str) -> tuple[float, tuple[tuple[float, ...], ...] | None]:
    from gyro_sim.core.part import MAX_MISALIGNMENT

    unknown = sorted(set(section) - {"misalignment_stddev", "misalignment"})
    if unknown:
        raise ValueError(f"{origin}: unknown triad field(s) {unknown}; allowed: misalignment_stddev, misalignment")
    stddev = 0.0
    if "misalignment_stddev" in section:
        raw = _value_and_source(section["misalignment_stddev"])[0]
        stddev = parse_quantity("misalignment_stddev", raw, "angle")
        if not 0.0 <= stddev <= MAX_MISALIGNMENT:
            raise ValueError(
                f"misalignment_stddev={raw!r} is {stddev:.4g} rad; allowed: 0 to {MAX_MISALIGNMENT} rad (a small "
                "rotation)"
            )
    matrix = None
    if "misalignment" in section:
        raw = _value_and_source(section["misalignment"])[0]
        ok = isinstance(raw, list) and len(raw) == 3 and all(isinstance(row, list) and len(row) == 3 for row in raw)
        if not ok or any(isinstance(v, bool) or not isinstance(v, int | float) for row in raw for v in row):
            raise ValueError(f"misalignment={raw!r}; allowed: a 3 x 3 list of bare numbers (dimensionless)")
        if max(abs(float(v)) for row in raw for v in row) > MAX_MISALIGNMENT:
            raise ValueError(
                f"misalignment={raw!r} is not a small rotation; allowed: every element within ±{MAX_MISALIGNMENT}"
            )
        matrix = tuple(tuple(float(v) for v in row) for row in raw)
    return stddev, matrix


def _from_kalibr(data: Mapping[str, Any], base: Device, origin: str) -> Device:
    unknown = sorted(set(data) - set(_KALIBR_GYRO) - _KALIBR_OTHER)
    if unknown:
        raise ValueError(
            f"{origin}: unknown Kalibr key(s) {unknown}; allowed: {sorted(set(_KALIBR_GYRO) | _KALIBR_OTHER)}"
        )
    errors = dict(base.error_parameters)
    drift = {name: 0.0 if name != "rate_noise_density" else base.drift_noise[name] for name in DRIFT_NOISE_SPECS}
    for key, name in _KALIBR_GYRO.items():
        if key in data:
            value = data[key]
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{key}={value!r} is not a number; Kalibr values are bare SI numbers")
            si = _check_value(name, float(value), value, "SI")
            (drift if name == "rate_noise_density" else errors)[name] = si
    rate = base.output_rate
    if "update_rate" in data:
        rate = _check_value("output_rate", float(data["update_rate"]), data["update_rate"], "Hz")
    return replace(base, name=origin, error_parameters=errors, drift_noise=drift, output_rate=rate, sources={})


def _base_device() -> Device:
    errors = {name: spec.default for name, spec in ERROR_MODEL_SPECS.items() if name != "rate_noise_density"}
    drift = {name: spec.default for name, spec in DRIFT_NOISE_SPECS.items()}
    return Device("defaults", "mass_spring", errors, drift, {}, 50.0, DEFAULT_RATE_RANGE, 1000.0)


def load_device(spec: str | Path) -> Device:
    """The device of a preset name, a datasheet YAML file or a Kalibr ``imu.yaml`` file.

    Raises
    ------
    ValueError
        For an unknown preset, malformed YAML, an unknown field, a value without or with an unknown unit,
        or a value outside its allowed range (negative densities, τc ≤ 0, ...), naming field, value and
        what is allowed.
    """
    default = _from_datasheet(_read_preset(DEFAULT_DEVICE), _base_device(), f"preset {DEFAULT_DEVICE}")
    text = str(spec)
    path = Path(text)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise ValueError(f"device={text!r}: no such file; allowed: an existing YAML file or {preset_names()}")
        data, origin = _yaml_mapping(path.read_text(encoding="utf-8"), text), path.stem
    else:
        data, origin = _read_preset(text), text
    if any(key in data for key in _KALIBR_GYRO):
        return _from_kalibr(data, default, origin)
    return _from_datasheet(data, _base_device() if text == DEFAULT_DEVICE else default, origin)
