"""The emulator node's ROS parameters: one table, built from the physics core's parameter specs.

Every parameter the node declares is a :class:`NodeParameter` in :data:`NODE_PARAMETERS`: its name, type
(from its default), unit, allowed range or choices, meaning, and whether it may change while the node
runs. The physical parameters come straight from :data:`~gyro_sim.core.parameters.MASS_SPRING_SPECS`,
:data:`~gyro_sim.core.parameters.RING_SPECS` and :data:`~gyro_sim.core.parameters.DRIFT_NOISE_SPECS`
(names, units, defaults, ranges), so the node, the core and the table of ``docs/parameters.md`` (generated
by ``python -m gyro_sim.node_parameters --write docs/parameters.md``) cannot disagree.

Naming
------
``model``
    ``mass_spring`` or ``ring``.
``mass_spring.<name>``, ``ring.<name>``
    The design (nominal) values of the resonator parameters; both models are declared, the active one is
    used. The two models share the name ``drive_force_amplitude`` with different defaults, hence the prefix.
``rate_noise_density``, ``drift_coefficient``, ``drift_exponent``, ``rate_bias``
    Nominal drift/noise coefficients (thesis eq. 2.10), changeable at run time.
``spread.<name>``
    Manufacturing spread of any resonator or drift/noise parameter across instances: the standard
    deviation of a normal distribution truncated to the parameter's range (or the half-width of a uniform
    one, ``spread_distribution``). Zero puts every instance at the design value.
``profile.kind``, ``profile.<field>``
    The built-in input-rate profile (the fields of :mod:`gyro_sim.core.rate_profiles`).

This module imports no DDS: :class:`EmulatorSettings` validates a complete set of values, which is what
both the startup and the set-parameters callback do.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from gyro_sim.core.errors import ERROR_MODEL_SPECS, REFERENCE_TEMPERATURE, ResonatorThermalModel
from gyro_sim.core.parameters import (
    DRIFT_NOISE_SPECS,
    MASS_SPRING_SPECS,
    RING_SPECS,
    MassSpringParameters,
    ParameterSpec,
    RingParameters,
    check_range,
)
from gyro_sim.core.part import AXES as PART_AXES
from gyro_sim.core.part import MAX_MISALIGNMENT, draw_part_population
from gyro_sim.core.population import Population, Uncertainty
from gyro_sim.core.rate_profiles import PROFILE_TYPES, RateProfile, profile_from_mapping
from gyro_sim.core.simulator import DEFAULT_RATE_RANGE
from gyro_sim.device import load_device, preset_names

__all__ = [
    "ERROR_PARAMETER_NAMES",
    "INPUT_SOURCES",
    "MODELS",
    "NODE_PARAMETERS",
    "OVERLOAD_POLICIES",
    "EmulatorSettings",
    "NodeParameter",
    "device_defaults",
    "markdown_table",
    "parameter_values",
    "params_file_error",
    "unknown_parameters_message",
    "with_markdown_table",
]

ParameterValue = bool | int | float | str | tuple[float, ...]

MODELS: Mapping[str, Mapping[str, ParameterSpec]] = {"mass_spring": MASS_SPRING_SPECS, "ring": RING_SPECS}
MODEL_PARAMETER_CLASSES = {"mass_spring": MassSpringParameters, "ring": RingParameters}
INPUT_SOURCES = ("profile", "vector3_stamped", "imu")
OVERLOAD_POLICIES = ("shed_raw", "keep_all")
AXES = ("x", "y", "z")
TEMPERATURE_SOURCES = ("parameter", "topic")
INT32_MAX = 2**31 - 1
# The IEEE 952 terms (the white noise N is rate_noise_density of the drift/noise parameters).
ERROR_PARAMETER_NAMES = tuple(name for name in ERROR_MODEL_SPECS if name != "rate_noise_density")
THERMAL_NAMES = (
    "frequency_coefficient",
    "quality_factor_coefficient",
    "differential_frequency_coefficient",
    "differential_frequency_coefficient_spread",
)
_THERMAL_TEXT = {
    "frequency_coefficient": "α_f: relative change of the modes' natural frequency per kelvin (silicon ≈ -30e-6)",
    "quality_factor_coefficient": "α_Q: relative change of the quality factors per kelvin",
    "differential_frequency_coefficient": "mean of d_i: change of the sense/drive frequency split per kelvin",
    "differential_frequency_coefficient_spread": "standard deviation of d_i over instances (drawn per device)",
}

# The thesis' σ1 = 0.0245 rad/s with a_d = 1 1/s describes a 0.5 s simulation: σ1·(exp(a_d·t) − 1) is
# 540 rad/s after 10 s. A node runs for hours, so its default is no drift; the parameter stays settable.
NODE_DRIFT_COEFFICIENT_DEFAULT = 0.0

_PROFILE_FIELDS: Mapping[str, tuple[str, str]] = {
    "steady_rate": ("rad/s", "thesis_ramp: final rate Ω_s of the smooth ramp of thesis eq. 2.9 (thesis: 2π)"),
    "ramp_time": ("s", "thesis_ramp: ramp duration T (thesis: 0.005)"),
    "value": ("rad/s", "constant: the input rate"),
    "final_rate": ("rad/s", "step: rate from step_time on"),
    "step_time": ("s", "step: time of the step, after the profile starts"),
    "initial_rate": ("rad/s", "step: rate before step_time"),
    "amplitude": ("rad/s", "sinusoid: amplitude"),
    "frequency": ("Hz", "sinusoid: frequency"),
    "offset": ("rad/s", "sinusoid: mean rate"),
    "phase": ("rad", "sinusoid: phase at the profile start"),
    "times": ("s", "sampled: sample times after the profile start, strictly increasing"),
    "rates": ("rad/s", "sampled: rates at those times, interpolated linearly, held outside them"),
}


@dataclass(frozen=True)
class NodeParameter:
    """One declared ROS parameter of the emulator node.

    Attributes
    ----------
    name : str
        Parameter name (dots separate the YAML nesting levels).
    default : bool, int, float, str or tuple of float
        Default value; its Python type fixes the ROS parameter type.
    description : str
        Meaning, shown by ``ros2 param describe``.
    unit : str
        SI unit ("" for dimensionless or non-numeric).
    read_only : bool
        True if a change at run time makes no sense (the population, the discretisation and the topics
        are built from it at startup).
    minimum, maximum : float, optional
        Allowed numeric range, with ``min_inclusive``/``max_inclusive`` for open bounds.
    choices : tuple of str
        Allowed values of a string parameter (empty: any non-empty string).
    allow_empty : bool
        A string parameter without choices may be "" (meaning "not set").
    """

    name: str
    default: ParameterValue
    description: str
    unit: str = ""
    read_only: bool = True
    minimum: float | None = None
    maximum: float | None = None
    min_inclusive: bool = True
    max_inclusive: bool = True
    choices: tuple[str, ...] = ()
    allow_empty: bool = False

    @property
    def range_text(self) -> str:
        """The allowed values as text: an interval, a list of choices, or ""."""
        if self.choices:
            return "one of: " + ", ".join(self.choices)
        if self.minimum is None and self.maximum is None:
            return ""
        low = "-inf" if self.minimum is None else f"{self.minimum:g}"
        high = "inf" if self.maximum is None else f"{self.maximum:g}"
        left = "[" if (self.min_inclusive and self.minimum is not None) else "("
        right = "]" if (self.max_inclusive and self.maximum is not None) else ")"
        return f"{left}{low}, {high}{right}"

    def descriptor(self) -> ParameterDescriptor:
        """The ROS parameter descriptor: description, constraints, read-only flag and numeric range.

        A ``FloatingPointRange``/``IntegerRange`` is given only where both bounds are finite (ROS ranges
        are closed and finite); open or one-sided bounds are enforced by :meth:`validate` in the node's
        set-parameters callback and stated in ``additional_constraints``.
        """
        unit = f" [{self.unit}]" if self.unit else ""
        descriptor = ParameterDescriptor(
            name=self.name,
            description=f"{self.description}{unit}",
            additional_constraints=self.range_text,
            read_only=self.read_only,
        )
        if self.minimum is not None and self.maximum is not None and not isinstance(self.default, bool):
            if isinstance(self.default, int):
                descriptor.integer_range = [
                    IntegerRange(from_value=int(self.minimum), to_value=int(self.maximum), step=1)
                ]
            elif isinstance(self.default, float):
                descriptor.floating_point_range = [
                    FloatingPointRange(from_value=float(self.minimum), to_value=float(self.maximum), step=0.0)
                ]
        return descriptor

    def _check_number(self, value: Any) -> float:
        return check_range(
            self.name,
            value,
            self.minimum,
            self.maximum,
            min_inclusive=self.min_inclusive,
            max_inclusive=self.max_inclusive,
            unit=self.unit,
        )

    def validate(self, value: Any) -> ParameterValue:
        """Return ``value`` in this parameter's type if it is allowed, else raise ``ValueError``."""
        default = self.default
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ValueError(f"{self.name}={value!r} must be true or false")
            return value
        if isinstance(default, int):
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise ValueError(f"{self.name}={value!r} must be an integer")
            self._check_number(value)
            return int(value)
        if isinstance(default, float):
            return self._check_number(value)
        if isinstance(default, str):
            if not isinstance(value, str):
                raise ValueError(f"{self.name}={value!r} must be a string")
            if self.choices and value not in self.choices:
                raise ValueError(f"{self.name}={value!r} is not allowed; {self.range_text}")
            if not self.choices and self.allow_empty and value == "":
                return value
            if not self.choices and (not value or value != value.strip()):
                raise ValueError(f"{self.name}={value!r} must be a non-empty string without surrounding spaces")
            return value
        values = tuple(float(v) for v in value)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"{self.name}={list(values)!r} contains NaN or infinite values")
        return values


def _from_spec(name: str, spec: ParameterSpec, *, read_only: bool, default: float | None = None) -> NodeParameter:
    return NodeParameter(
        name=name,
        default=float(spec.default if default is None else default),
        description=spec.description,
        unit=spec.unit,
        read_only=read_only,
        minimum=spec.minimum,
        maximum=spec.maximum,
        min_inclusive=spec.min_inclusive,
        max_inclusive=spec.max_inclusive,
    )


def _uncertain_names() -> list[str]:
    """Every parameter a population can spread, in a fixed order (mass-spring, ring, drift/noise)."""
    names: list[str] = []
    for specs in (*MODELS.values(), DRIFT_NOISE_SPECS):
        names.extend(n for n in specs if n not in names)
    return names


def _spread_parameter(name: str) -> NodeParameter:
    spec = {**RING_SPECS, **MASS_SPRING_SPECS, **DRIFT_NOISE_SPECS}[name]
    return NodeParameter(
        name=f"spread.{name}",
        default=0.0,
        description=(
            f"manufacturing spread of {name} across instances (standard deviation or half-width, see "
            "spread_distribution); 0: every instance at the design value"
        ),
        unit=spec.unit,
        minimum=0.0,
    )


def _profile_parameters() -> list[NodeParameter]:
    parameters = [
        NodeParameter(
            "profile.kind",
            "thesis_ramp",
            "built-in input rate used when input_source is 'profile'; its time starts at the node's first "
            "sample and restarts whenever a profile parameter changes",
            read_only=False,
            choices=tuple(PROFILE_TYPES),
        )
    ]
    seen: set[str] = set()
    for kind, cls in PROFILE_TYPES.items():
        for f in dataclasses.fields(cls):
            if f.name in seen:
                continue
            seen.add(f.name)
            if f.default is not dataclasses.MISSING:
                default = f.default
            elif f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            else:
                raise TypeError(f"rate profile {kind!r} field {f.name!r} has no default")
            unit, text = _PROFILE_FIELDS.get(f.name, ("", f"{kind}: field {f.name}"))
            value: ParameterValue = (
                tuple(float(v) for v in np.asarray(default).ravel()) if np.ndim(default) else float(default)
            )
            parameters.append(NodeParameter(f"profile.{f.name}", value, text, unit, read_only=False))
    return parameters


def _build_table() -> tuple[NodeParameter, ...]:
    table: list[NodeParameter] = [
        NodeParameter(
            "device",
            "",
            "a part to emulate: a preset (" + ", ".join(preset_names()) + ") or a datasheet/Kalibr YAML file. Its "
            "values become the defaults of model, the model's design, the noise and error terms, output_rate, "
            "demodulator_bandwidth, rate_range, thermal.*, misalignment*; explicit -p values still win. The "
            "thesis' unbounded drift_coefficient is not taken from a file. Empty: the parameters alone",
            allow_empty=True,
        ),
        NodeParameter(
            "axes",
            "z",
            "z: single-axis devices (today's), sensing the z axis of frame_id; xyz: triads, three resonators per "
            "device sensing x, y and z, one Imu per device with all three components",
            choices=PART_AXES,
        ),
        NodeParameter(
            "model", "mass_spring", "resonator model: Davis mass-spring (thesis) or n=2 ring", choices=tuple(MODELS)
        ),
    ]
    for model, specs in MODELS.items():
        table.extend(_from_spec(f"{model}.{name}", spec, read_only=True) for name, spec in specs.items())
    for name, spec in DRIFT_NOISE_SPECS.items():
        default = NODE_DRIFT_COEFFICIENT_DEFAULT if name == "drift_coefficient" else None
        table.append(_from_spec(name, spec, read_only=False, default=default))
    table.extend(_from_spec(name, ERROR_MODEL_SPECS[name], read_only=True) for name in ERROR_PARAMETER_NAMES)
    table += [
        NodeParameter(
            "turn_on_seed",
            0,
            "the power-on: a new value is a new turn-on bias and new realisations of the error processes of "
            "the same devices (turn-on repeatability)",
            "",
            False,
            0,
            INT32_MAX,
        ),
        NodeParameter(
            "temperature",
            REFERENCE_TEMPERATURE,
            "the devices' temperature when temperature_source is parameter: drives the bias and scale-factor "
            "temperature coefficients and the resonator's thermal physics (thermal.*)",
            "K",
            False,
            0.0,
            None,
            False,
        ),
        NodeParameter(
            "temperature_source",
            "parameter",
            "parameter: the temperature parameter; topic: the last sensor_msgs/Temperature on temperature_in "
            "(degrees Celsius, as the message defines; the parameter's value until the first arrives)",
            choices=TEMPERATURE_SOURCES,
        ),
        *(
            NodeParameter(
                f"thermal.{name}",
                0.0,
                _THERMAL_TEXT[name],
                "1/K",
                True,
                0.0 if name.endswith("spread") else None,
            )
            for name in THERMAL_NAMES
        ),
        NodeParameter(
            "misalignment_stddev",
            0.0,
            "triads: standard deviation of each off-diagonal element of a device's cross-axis matrix, drawn per device",
            "rad",
            True,
            0.0,
            MAX_MISALIGNMENT,
        ),
        NodeParameter(
            "misalignment",
            (0.0,) * 9,
            "triads: the part's systematic cross-axis matrix E, row-major (rows: sensor axes x, y, z; "
            "columns: input axes); a device senses (I + E + its draw)·ω (unused with axes z)",
        ),
    ]
    table.extend(_spread_parameter(name) for name in _uncertain_names())
    table += [
        NodeParameter(
            "spread_distribution",
            "normal",
            "distribution of every spread parameter: normal (spread = standard deviation, truncated to the "
            "parameter's range) or uniform (spread = half-width)",
            choices=("normal", "uniform"),
        ),
        NodeParameter("instances", 1, "number N of randomised gyroscope instances in this node", "", True, 1, 1000),
        NodeParameter(
            "first_instance",
            0,
            "global index of the first instance: instance i of a seed is the same device in every batch",
            "",
            True,
            0,
            INT32_MAX,
        ),
        NodeParameter(
            "seed", 0, "root seed of the manufacturing draws and of the noise streams", "", True, 0, INT32_MAX
        ),
        NodeParameter("output_rate", 200.0, "rate of the published samples", "Hz", True, 0.0, 10000.0, False),
        NodeParameter(
            "decimation",
            5,
            "carrier resolution used internally: exact integration steps per output sample, step = "
            "1/(output_rate·decimation). The step maps are exact at any step, so the drive carrier (26 kHz "
            "mass-spring, 11.7 kHz ring) need not be resolved; this sets how finely the input rate is held "
            "and at which rate the demodulator low-pass runs",
            "",
            True,
            1,
            10000,
        ),
        NodeParameter(
            "demodulator_bandwidth",
            50.0,
            "bandwidth of the second-order Butterworth low-pass of the I/Q demodulator (imu/data); must be "
            "below output_rate/2",
            "Hz",
            True,
            0.0,
            None,
            False,
        ),
        NodeParameter(
            "rate_range",
            float(DEFAULT_RATE_RANGE),
            "full-scale range Ω_max (±2000 °/s): felt rates beyond it are clipped and counted as saturation",
            "rad/s",
            True,
            0.0,
            None,
            False,
        ),
        NodeParameter(
            "input_source",
            "profile",
            "where the true input rate comes from: the built-in profile, or the topic angular_velocity_in as "
            "geometry_msgs/Vector3Stamped or sensor_msgs/Imu (e.g. a simulator's perfect IMU)",
            choices=INPUT_SOURCES,
        ),
        NodeParameter(
            "input_axis",
            "z",
            "component of the subscribed angular velocity that is the rate about the gyroscope's sensing "
            "axis (quote it in -p: 'y' alone is read as a YAML boolean)",
            choices=AXES,
        ),
        NodeParameter(
            "input_limit_factor",
            4.0,
            "input guard: a subscribed rate with |Ω| above input_limit_factor·rate_range is dropped and counted "
            "(dropped_beyond_rate_limit); rates between rate_range and the limit are accepted and saturate",
            "",
            True,
            1.0,
            1000.0,
        ),
        NodeParameter(
            "input_angular_acceleration_limit",
            1.0e5,
            "input guard: the angular acceleration Ω' between two subscribed samples is clipped to ± this "
            "(counted per interval, clipped_angular_acceleration); it only limits the Euler Ω' term",
            "rad/s^2",
            True,
            1.0,
            1.0e9,
        ),
        NodeParameter(
            "input_future_tolerance",
            1.0,
            "input guard: a subscribed sample stamped more than this ahead of the node's clock is dropped and "
            "counted (dropped_stamp_in_future) without becoming the last stamp",
            "s",
            True,
            0.0,
            3600.0,
        ),
        NodeParameter(
            "settle_time_constants",
            15.0,
            "after an instance is reset (its state became non-finite), its Imu samples are marked invalid "
            "(angular_velocity_covariance[0] = -1) for this many of its slowest time constants (resonator "
            "envelope or demodulator low-pass, whichever is slower); 15 brings the ring-up transient from rest "
            "below 1e-5 of the rate",
            "",
            True,
            1.0,
            1000.0,
        ),
        NodeParameter(
            "overload_policy",
            "shed_raw",
            "what the node gives up while it is overloaded (behind by more than one tick's catch-up for "
            "longer than overload_after): shed_raw stops publishing imu/data_raw until the backlog is worked "
            "off (counted, shed_raw_samples); keep_all publishes every channel. Either way a backlog beyond "
            "max_catch_up is skipped whole ticks (stamps counted, skipped_samples)",
            choices=OVERLOAD_POLICIES,
        ),
        NodeParameter(
            "overload_after",
            1.0,
            "how long the backlog must stay above one tick's catch-up (max_samples_per_tick) before the node "
            "counts as overloaded: a scheduling hiccup is caught up in full, a node that cannot keep up "
            "degrades under overload_policy",
            "s",
            True,
            0.0,
            60.0,
        ),
        *_profile_parameters(),
        NodeParameter(
            "frame_id",
            "imu_link",
            "header.frame_id of the published messages; the sensing axis is this frame's z axis",
            read_only=False,
        ),
        NodeParameter(
            "max_catch_up",
            0.5,
            "largest backlog the node catches up on after a late tick or a clock jump; beyond it the oldest "
            "samples are skipped (counted in /diagnostics), so simulated time never lags the clock",
            "s",
            True,
            0.0,
            60.0,
            False,
        ),
        NodeParameter(
            "max_samples_per_tick",
            4,
            "most samples one timer tick simulates and publishes while catching up a backlog: bursts stay "
            "short, other callbacks run in between, the publishers' history is not overrun",
            "",
            True,
            1,
            1000,
        ),
        NodeParameter(
            "physics_threads",
            1,
            "threads of the numba stepping kernel (at most the number of cores); 1 leaves the other cores to "
            "DDS and the subscribers, and one thread steps N = 100 instances at 200 Hz in a fraction of a "
            "millisecond per tick",
            "",
            True,
            1,
            1024,
        ),
        NodeParameter(
            "qos_depth",
            100,
            "history depth of the reliable publishers and of the input subscription",
            "",
            True,
            1,
            10000,
        ),
    ]
    names = [p.name for p in table]
    assert len(set(names)) == len(names), "duplicate parameter names"
    return tuple(table)


NODE_PARAMETERS: Mapping[str, NodeParameter] = {p.name: p for p in _build_table()}
UNCERTAIN_NAMES: tuple[str, ...] = tuple(_uncertain_names())


def device_defaults(device: str) -> dict[str, ParameterValue]:
    """The node parameter values a device file sets (``device`` a preset name or a YAML path).

    Raises
    ------
    ValueError
        For an unknown preset or a bad file (:func:`gyro_sim.device.load_device`), naming what is wrong.
    """
    part = load_device(device)
    values: dict[str, ParameterValue] = {"model": part.model}
    values.update({f"{part.model}.{name}": float(value) for name, value in part.resonator.items()})
    # The thesis' drift grows without bound (540 rad/s after 10 s): a running node never takes it from a file.
    values.update({name: float(v) for name, v in part.drift_noise.items() if name != "drift_coefficient"})
    values.update({name: float(part.error_parameters[name]) for name in ERROR_PARAMETER_NAMES})
    values.update(
        output_rate=float(part.output_rate),
        demodulator_bandwidth=float(part.demodulator_bandwidth),
        rate_range=float(part.rate_range),
        temperature=float(part.error_parameters["reference_temperature"]),
        misalignment_stddev=float(part.misalignment_stddev),
        misalignment=tuple(float(v) for row in (part.misalignment or ((0.0,) * 3,) * 3) for v in row),
    )
    values.update({f"thermal.{name}": float(getattr(part.thermal, name)) for name in THERMAL_NAMES})
    return values


def parameter_values(overrides: Mapping[str, Any] | None = None) -> dict[str, ParameterValue]:
    """All parameter defaults, updated with ``overrides`` (unknown names are an error).

    A ``device`` among the overrides first replaces the defaults with the device's values
    (:func:`device_defaults`), as the node does at start-up; the other overrides win over both.
    """
    values: dict[str, ParameterValue] = {name: p.default for name, p in NODE_PARAMETERS.items()}
    unknown = sorted(set(overrides or {}) - set(values))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown}")
    device = (overrides or {}).get("device")
    if device:
        values.update(device_defaults(str(device)))
    values.update(overrides or {})
    return values


def params_file_error(arguments: Iterable[str]) -> str | None:
    """Why a ``--params-file`` among ROS command-line ``arguments`` cannot be used, or None.

    rcl parses the files in ``rclpy.init`` and fails with a stack of C-level messages; checking first
    that each file exists and is a YAML mapping gives one clear message for the common mistakes (rcl's own
    parser remains the judge of anything subtler, and its refusal is caught too).
    """
    import yaml  # a dependency of the ROS Python packages; imported here, only start-up needs it

    arguments = list(arguments)
    for index, argument in enumerate(arguments):
        if argument != "--params-file":
            continue
        if index + 1 >= len(arguments):
            return "--params-file needs a file name"
        path = arguments[index + 1]
        try:
            with open(path, encoding="utf-8") as stream:
                content = yaml.safe_load(stream)
        except OSError as error:
            return f"cannot read --params-file {path!r}: {error.strerror or error}"
        except yaml.YAMLError as error:
            where = getattr(error, "problem_mark", None)
            line = f" at line {where.line + 1}" if where is not None else ""
            return f"--params-file {path!r} is not valid YAML{line}: {getattr(error, 'problem', None) or error}"
        if not isinstance(content, dict):
            return (
                f"--params-file {path!r} must be a YAML mapping (node name: ros__parameters: ...), "
                f"not {type(content).__name__}"
            )
    return None


def unknown_parameters_message(names: Iterable[str], known: Iterable[str]) -> str | None:
    """A refusal naming each unknown parameter and the known names closest to it (difflib), or None.

    ROS silently ignores an override (``-p name:=value`` or a params-file entry) of a parameter the node
    never declares, so a typo such as ``output_rat`` would run with the default without a word.
    """
    known = sorted(set(known))
    unknown = sorted(set(names) - set(known))
    if not unknown:
        return None
    parts = []
    for name in unknown:
        close = difflib.get_close_matches(name, known, n=3, cutoff=0.6)
        hint = f" (closest known: {', '.join(close)})" if close else ""
        parts.append(f"{name!r}{hint}")
    return f"unknown parameter(s) {'; '.join(parts)}: this node declares no such name"


@dataclass(frozen=True)
class EmulatorSettings:
    """A validated, complete configuration of the emulator, built from parameter values.

    Attributes
    ----------
    model : str
        ``mass_spring`` or ``ring``.
    design : dict of float
        Design (nominal) values of the active model's resonator parameters (SI units).
    drift_noise : dict of float
        Nominal drift/noise coefficients.
    spreads : dict of float
        Spread of every parameter of the active model and of the drift/noise model.
    profile : RateProfile
        The built-in input-rate profile (used when ``input_source`` is ``profile``).
    values : dict
        The parameter values these settings were built from.
    """

    model: str
    design: dict[str, float]
    drift_noise: dict[str, float]
    spreads: dict[str, float]
    spread_distribution: str
    instances: int
    first_instance: int
    seed: int
    output_rate: float
    decimation: int
    demodulator_bandwidth: float
    rate_range: float
    input_source: str
    input_axis: str
    profile_kind: str
    profile: RateProfile
    frame_id: str
    max_catch_up: float
    max_samples_per_tick: int
    physics_threads: int
    qos_depth: int
    input_limit_factor: float
    input_angular_acceleration_limit: float
    input_future_tolerance: float
    settle_time_constants: float
    overload_policy: str
    overload_after: float
    device: str
    axes: str
    error_parameters: dict[str, float]
    turn_on_seed: int
    temperature: float
    temperature_source: str
    thermal: ResonatorThermalModel
    misalignment_stddev: float
    misalignment: tuple[tuple[float, ...], ...] | None
    values: dict[str, ParameterValue] = field(repr=False)

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> EmulatorSettings:
        """Validate a complete set of parameter values.

        Raises
        ------
        ValueError
            Naming the first offending parameter, its value and what is allowed.
        """
        missing = sorted(set(NODE_PARAMETERS) - set(values))
        if missing:
            raise ValueError(f"missing parameter value(s) {missing}")
        checked = {name: NODE_PARAMETERS[name].validate(values[name]) for name in NODE_PARAMETERS}
        model = str(checked["model"])
        specs = MODELS[model]
        design = {name: float(_number(checked, f"{model}.{name}")) for name in specs}
        MODEL_PARAMETER_CLASSES[model](**design)  # the core's own validation of the design point
        drift_noise = {name: float(_number(checked, name)) for name in DRIFT_NOISE_SPECS}
        active = set(specs) | set(DRIFT_NOISE_SPECS)
        spreads: dict[str, float] = {}
        for name in UNCERTAIN_NAMES:
            spread = float(_number(checked, f"spread.{name}"))
            if name in active:
                spreads[name] = spread
            elif spread != 0.0:
                raise ValueError(f"spread.{name}={spread!r} is set, but model {model!r} has no parameter {name!r}")
        kind = str(checked["profile.kind"])
        # Every kind's fields are validated, not only the active one's: a bad profile.times must be refused
        # when it is set, not later when someone switches profile.kind to sampled.
        profiles = {name: _profile(name, checked) for name in PROFILE_TYPES}
        profile = profiles[kind]
        output_rate = float(_number(checked, "output_rate"))
        bandwidth = float(_number(checked, "demodulator_bandwidth"))
        if bandwidth >= 0.5 * output_rate:
            raise ValueError(
                f"demodulator_bandwidth={bandwidth!r} Hz must be below half the output_rate ({0.5 * output_rate:g} Hz)"
            )
        axes = str(checked["axes"])
        flat = checked["misalignment"]
        assert isinstance(flat, tuple)  # validate() keeps a double array a tuple
        if len(flat) != 9:
            raise ValueError(f"misalignment has {len(flat)} values; allowed: 9 (a 3 x 3 matrix, row-major)")
        if max(abs(v) for v in flat) > MAX_MISALIGNMENT:
            raise ValueError(
                f"misalignment={list(flat)} is not a small rotation; allowed: every element within ±{MAX_MISALIGNMENT}"
            )
        # A device file's triad section sets these for every node; a single-axis device has no cross-axis
        # matrix, so they are kept as given and used only with axes xyz.
        stddev = float(_number(checked, "misalignment_stddev"))
        errors = {name: float(_number(checked, name)) for name in ERROR_PARAMETER_NAMES}
        if errors["flicker_band_high"] <= errors["flicker_band_low"]:
            raise ValueError(
                f"flicker_band_high={errors['flicker_band_high']!r} s must exceed flicker_band_low="
                f"{errors['flicker_band_low']!r} s"
            )
        if errors["quantization_step"] > float(_number(checked, "rate_range")):
            raise ValueError(
                f"quantization_step={errors['quantization_step']!r} rad/s exceeds rate_range; allowed: up to "
                "the full-scale range"
            )
        thermal = ResonatorThermalModel(
            **{name: float(_number(checked, f"thermal.{name}")) for name in THERMAL_NAMES},
            reference_temperature=errors["reference_temperature"],
        )
        return cls(
            model=model,
            design=design,
            drift_noise=drift_noise,
            spreads=spreads,
            spread_distribution=str(checked["spread_distribution"]),
            instances=int(_number(checked, "instances")),
            first_instance=int(_number(checked, "first_instance")),
            seed=int(_number(checked, "seed")),
            output_rate=output_rate,
            decimation=int(_number(checked, "decimation")),
            demodulator_bandwidth=bandwidth,
            rate_range=float(_number(checked, "rate_range")),
            input_source=str(checked["input_source"]),
            input_axis=str(checked["input_axis"]),
            profile_kind=kind,
            profile=profile,
            frame_id=str(checked["frame_id"]),
            max_catch_up=float(_number(checked, "max_catch_up")),
            max_samples_per_tick=int(_number(checked, "max_samples_per_tick")),
            physics_threads=int(_number(checked, "physics_threads")),
            qos_depth=int(_number(checked, "qos_depth")),
            input_limit_factor=float(_number(checked, "input_limit_factor")),
            input_angular_acceleration_limit=float(_number(checked, "input_angular_acceleration_limit")),
            input_future_tolerance=float(_number(checked, "input_future_tolerance")),
            settle_time_constants=float(_number(checked, "settle_time_constants")),
            overload_policy=str(checked["overload_policy"]),
            overload_after=float(_number(checked, "overload_after")),
            device=str(checked["device"]),
            axes=axes,
            error_parameters=errors,
            turn_on_seed=int(_number(checked, "turn_on_seed")),
            temperature=float(_number(checked, "temperature")),
            temperature_source=str(checked["temperature_source"]),
            thermal=thermal,
            misalignment_stddev=stddev,
            misalignment=None if not any(flat) else tuple(tuple(flat[3 * r : 3 * r + 3]) for r in range(3)),
            values=checked,
        )

    def updated(self, changes: Mapping[str, Any]) -> EmulatorSettings:
        """These settings with some parameter values changed, validated as a whole."""
        unknown = sorted(set(changes) - set(NODE_PARAMETERS))
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown}")
        return EmulatorSettings.from_values({**self.values, **changes})

    def uncertainties(self) -> list[Uncertainty]:
        """One :class:`Uncertainty` per parameter of the active model and of the drift/noise model.

        Always all of them, in the specs' order, so that a parameter's draw for instance i depends only on
        the seed, i and that parameter's own nominal and spread (its column of unit samples never moves).
        """
        nominal = {**self.design, **self.drift_noise}
        return [
            Uncertainty(name, nominal[name], self.spreads[name], self.spread_distribution)  # type: ignore[arg-type]
            for name in (*MODELS[self.model], *DRIFT_NOISE_SPECS)
        ]

    def draw_population(self) -> Population:
        """The resonator instances' true parameters: seeded, reproducible, independent of the batch size.

        ``instances`` counts devices; a triad device d is resonator instances 3d, 3d + 1, 3d + 2
        (:func:`gyro_sim.core.part.part_instances`).
        """
        return draw_part_population(
            self.model,
            self.instances,
            self.seed,
            axes=self.axes,
            first_device=self.first_instance,
            uncertainties=self.uncertainties(),
        )


def _number(checked: Mapping[str, ParameterValue], name: str) -> float:
    """The checked value of a numeric parameter (``validate`` has matched its type to the default's)."""
    value = checked[name]
    if isinstance(value, (str, tuple)):
        raise TypeError(f"parameter {name!r} holds {value!r}, not a number")
    return value


def _profile(kind: str, checked: Mapping[str, ParameterValue]) -> RateProfile:
    """The profile of ``kind`` from the checked values; a refusal names the fields with plain numbers."""
    names = [f.name for f in dataclasses.fields(PROFILE_TYPES[kind])]
    try:
        return profile_from_mapping(
            kind,
            {
                n: (
                    np.asarray(checked[f"profile.{n}"])
                    if isinstance(checked[f"profile.{n}"], tuple)
                    else checked[f"profile.{n}"]
                )
                for n in names
            },
        )
    except ValueError as error:
        shown = ", ".join(f"profile.{n}={_format_default(checked[f'profile.{n}'])}" for n in names)
        raise ValueError(f"invalid {kind} profile ({shown}): {error}") from None


def _format_default(value: ParameterValue) -> str:
    if isinstance(value, tuple):
        return "[" + ", ".join(f"{v:g}" for v in value) + "]"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def markdown_table(parameters: Iterable[NodeParameter] | None = None) -> str:
    """The parameters as a Markdown table (name, default, unit, allowed, runtime, meaning), for the docs."""
    rows = [
        "| parameter | default | unit | allowed | runtime | meaning |",
        "|---|---|---|---|---|---|",
    ]
    for p in parameters if parameters is not None else NODE_PARAMETERS.values():
        allowed = p.range_text.replace("|", "\\|")
        text = p.description.replace("|", "\\|")
        runtime = "yes" if not p.read_only else "no"
        rows.append(f"| `{p.name}` | {_format_default(p.default)} | {p.unit} | {allowed} | {runtime} | {text} |")
    return "\n".join(rows)


# The generated table of a document sits between these two lines; the text around it is written by hand.
TABLE_BEGIN = "<!-- generated by `python -m gyro_sim.node_parameters --write docs/parameters.md`: do not edit -->"
TABLE_END = "<!-- end of the generated table -->"


def with_markdown_table(document: str, table: str | None = None) -> str:
    """``document`` with the lines between :data:`TABLE_BEGIN` and :data:`TABLE_END` replaced by ``table``.

    Parameters
    ----------
    document : str
        Markdown text holding each marker exactly once, on a line of its own, ``TABLE_BEGIN`` first.
    table : str, optional
        The new table; default :func:`markdown_table` of every node parameter.

    Raises
    ------
    ValueError
        If a marker is missing, repeated or out of order (nothing is replaced then).
    """
    lines = document.split("\n")
    begins = [i for i, line in enumerate(lines) if line == TABLE_BEGIN]
    ends = [i for i, line in enumerate(lines) if line == TABLE_END]
    if len(begins) != 1 or len(ends) != 1 or begins[0] > ends[0]:
        raise ValueError(
            f"the document must hold the line {TABLE_BEGIN!r} once, followed later by {TABLE_END!r} once; "
            f"found the first {len(begins)} time(s) and the second {len(ends)} time(s)"
        )
    body = (markdown_table() if table is None else table).split("\n")
    return "\n".join([*lines[: begins[0] + 1], *body, *lines[ends[0] :]])


def main(argv: list[str] | None = None) -> int:
    """Print the parameter table, or rewrite the generated table of a document (``--write PATH``)."""
    import argparse
    from pathlib import Path

    parser = argparse.ArgumentParser(
        prog="python -m gyro_sim.node_parameters", description="The emulator node's parameters as a Markdown table."
    )
    parser.add_argument(
        "--write", type=Path, metavar="PATH", help="replace the table between the markers of PATH (docs/parameters.md)"
    )
    args = parser.parse_args(argv)
    if args.write is None:
        print(markdown_table())
        return 0
    try:
        args.write.write_text(with_markdown_table(args.write.read_text(encoding="utf-8")), encoding="utf-8")
    except (OSError, ValueError) as error:
        parser.exit(2, f"{parser.prog}: {args.write}: {error}\n")
    return 0


if __name__ == "__main__":  # pragma: no cover - documentation helper
    raise SystemExit(main())
