"""The live device under test: a running ``gyro_sim`` node, driven over DDS in lockstep with its clock.

:class:`LiveDeviceUnderTest` has the interface of :class:`~gyro_uq.characterize.bench_device.BenchDevice`,
so ``gyro_characterize --live`` runs the offline procedures unchanged on a node it sees only from outside:
it plays the procedures' rate into the node's ``angular_velocity_in``, drives the node's time by
publishing ``/clock`` itself (the node runs with ``use_sim_time``), so the bench goes as fast as the node
and the DDS round trips allow, and records the device's ``imu/data`` (and ``imu/data_raw``).

One lockstep step (the arithmetic is in :mod:`gyro_uq.characterize.live_plan`):

1. the input samples of the next n output samples (n at most the node's ``max_samples_per_tick``, so that
   one timer tick simulates all of them) are published, then a barrier makes sure the node has taken them
   before the clock moves: rclpy's executor takes at most one message per subscription in each of its
   waits, and a timer that the new clock makes ready runs before the subscriptions of the next wait, so the
   bench sends as many ``get_parameter_types`` requests as input samples and waits for every answer (each
   answer is one wait of the node's executor, in which it took an input sample if one was pending);
2. ``/clock`` is set half a period past the newest of the n stamps;
3. the bench waits until ``imu/data``, ``imu/data_raw`` and ``truth/angular_velocity`` have each brought
   exactly those n stamps. A missing sample, a stamp off the grid, a sample the node marked invalid or a
   truth that differs from the input sent is an error naming the stamps: nothing is lost silently.

Stimuli beyond the rate are given through the node's parameters when it has them: ``turn_on_seed`` (a new
power-on), ``temperature`` [K] (with ``temperature_source`` parameter), and the linear acceleration in the
Imu input (``input_source`` imu). A node without one of them cannot be given that stimulus
(:attr:`LiveDeviceUnderTest.unavailable`); the datasheet marks those figures "not measured live" with the
reason. A lockstep failure raises :class:`~gyro_uq.characterize.errors.LiveRunError` (exit 1), a node not
set up for the bench :class:`~gyro_uq.characterize.errors.CharacterizationError` (exit 2).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from numpy.typing import ArrayLike, NDArray
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, GetParameterTypes, ListParameters, SetParameters
from rclpy.client import Client
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_parameters
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu

from gyro_sim.core.rate_profiles import ConstantRate, RateProfile
from gyro_sim.core.resonators import GyroStateSpace
from gyro_sim.device import Device, load_device
from gyro_sim.messages import stamp_from_ns
from gyro_sim.naming import IMU_DATA, IMU_DATA_RAW, RATE_INPUT, TRUTH_RATE, join_topic
from gyro_uq.bag.cdr import extract_imu_rates, extract_stamped_z
from gyro_uq.characterize.bench_device import BenchRecord
from gyro_uq.characterize.device_under_test import settling_time_of, specified_state_space
from gyro_uq.characterize.errors import CharacterizationError, LiveRunError
from gyro_uq.characterize.live_plan import (
    SampleGrid,
    describe_stamps,
    expected_truth,
    plan_inputs,
    truth_tolerance,
)

__all__ = ["LiveDeviceUnderTest", "LiveTarget", "normalize_namespace"]

_REQUIRED = (
    "use_sim_time",
    "model",
    "input_source",
    "input_axis",
    "output_rate",
    "decimation",
    "rate_range",
    "demodulator_bandwidth",
    "max_samples_per_tick",
    "max_catch_up",
    "qos_depth",
    "input_future_tolerance",
    "seed",
    "instances",
    "first_instance",
)
_OPTIONAL = ("device", "axes", "turn_on_seed", "temperature", "temperature_source")
_LIVE_INPUTS = ("vector3_stamped", "imu")
_RECEIVE_DEPTH = 10_000  # the bench's subscription history [messages]: far above one step's samples
_CLOCK_RETRY_S = 0.5  # re-publish /clock (best effort in the node) after this long without progress
_BARRIER_BATCH = 400  # parameter-service requests in flight at once (the node's service queue holds 1000)
# Input samples per lockstep step, at most: the node's input subscription is best effort, and a burst of
# 500 lost one sample in a trial run (the truth check stopped it); 64 keep the middleware's queues short.
_INPUT_BURST = 64
_POLL_S = 0.05  # spin timeout while setting up [s]
_UNKNOWN_NAME, _UNKNOWN_NAMESPACE = "_NODE_NAME_UNKNOWN_", "_NODE_NAMESPACE_UNKNOWN_"  # rmw: node not discovered yet
_TAKE_PAUSE_S = 0.0003  # pause between takes while the node works [s]: short against one step, long for a CPU


def normalize_namespace(namespace: str) -> str:
    """``gyro_000``, ``/gyro_000/`` → ``/gyro_000``; ``""`` or ``/`` → ``/``."""
    stripped = namespace.strip().strip("/")
    return "/" + stripped


@dataclasses.dataclass(frozen=True)
class LiveTarget:
    """The device's topics and the node that publishes them.

    Attributes
    ----------
    namespace : str
        The device's topic namespace (``/`` or ``/gyro_000``, ...).
    node_name, node_namespace : str
        The publishing node.
    """

    namespace: str
    node_name: str
    node_namespace: str

    @property
    def node(self) -> str:
        """Fully qualified node name, e.g. ``/gyro_sim``."""
        return join_topic(self.node_namespace, self.node_name)

    def topic(self, name: str) -> str:
        """A topic of the device, fully qualified."""
        return join_topic(self.namespace, name)


def _known(endpoint: Any) -> bool:
    """Whether an endpoint's node is discovered (rmw names it ``_NODE_NAME_UNKNOWN_`` until then)."""
    return endpoint.node_name != _UNKNOWN_NAME and _UNKNOWN_NAMESPACE not in endpoint.node_namespace


def _unused(message: bytes) -> None:
    """Callback of the stream subscriptions, which no executor spins (they are taken directly)."""


def _parameter_value(value: Any) -> Any:
    """rcl_interfaces/ParameterValue as Python (None when the node has no such parameter)."""
    kind = value.type
    if kind == ParameterType.PARAMETER_NOT_SET:
        return None
    if kind == ParameterType.PARAMETER_BOOL:
        return bool(value.bool_value)
    if kind == ParameterType.PARAMETER_INTEGER:
        return int(value.integer_value)
    if kind == ParameterType.PARAMETER_DOUBLE:
        return float(value.double_value)
    if kind == ParameterType.PARAMETER_STRING:
        return str(value.string_value)
    if kind == ParameterType.PARAMETER_DOUBLE_ARRAY:
        return tuple(float(v) for v in value.double_array_value)
    if kind == ParameterType.PARAMETER_INTEGER_ARRAY:
        return tuple(int(v) for v in value.integer_array_value)
    if kind == ParameterType.PARAMETER_STRING_ARRAY:
        return tuple(str(v) for v in value.string_array_value)
    return None


class LiveDeviceUnderTest:
    """One device of a running ``gyro_sim`` node on the bench (see the module docstring).

    Parameters
    ----------
    device : Device
        The part the node is expected to run: the datasheet's specification, the rate table's full scale,
        the sweep's response model. The node's model, output rate, full-scale range and demodulator
        bandwidth must be the device's (checked).
    namespace : str, optional
        The device's topic namespace (``/`` for a single-instance node, ``/gyro_003`` for one instance of
        several); default: the first namespace, in sort order, that publishes ``imu/data``.
    timeout : float
        [s] to wait for discovery, for the node's answers and for each lockstep step.

    Raises
    ------
    CharacterizationError
        No node publishes ``imu/data`` in ``namespace`` (the message lists those that do), the publisher is
        not a gyro_sim node ready for the bench (``use_sim_time``, ``input_source``), it does not run
        ``device``, or another node publishes ``/clock``.
    """

    def __init__(self, device: Device, namespace: str | None = None, *, timeout: float = 5.0) -> None:
        if not (math.isfinite(timeout) and timeout > 0.0):
            raise CharacterizationError(f"timeout={timeout!r} s; allowed: a finite time > 0 s")
        self.device = device
        self.timeout = float(timeout)
        self._context = Context()
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)
        try:
            self._node = rclpy.create_node(f"gyro_characterize_{os.getpid()}", context=self._context)
            self._executor = SingleThreadedExecutor(context=self._context)
            self._executor.add_node(self._node)
            # The lockstep's streams and barrier answers are taken directly from their handles, never through an
            # executor: rclpy's executor wakes once per message and answer, which would cost more than the node.
            self._taker = rclpy.create_node(f"gyro_characterize_{os.getpid()}_streams", context=self._context)
            self.target = self._discover(None if namespace is None else normalize_namespace(namespace))
            self.parameters = self._read_parameters()
            self._check_node()
            self._connect()
            self._start()
        except BaseException:
            self.close()
            raise
        self._state_space, population = specified_state_space(device)
        self._settling_time = settling_time_of(population, device.demodulator_bandwidth)
        self._settled = False
        self._temperature: float | None = self.parameters.get("temperature")

    # ------------------------------------------------------------------------------------------ set-up

    def _spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() >= deadline:
                return False
            self._executor.spin_once(timeout_sec=_POLL_S)
        return True

    def _imu_publishers(self) -> dict[str, list[Any]]:
        """Namespace → publishers of every ``imu/data`` (sensor_msgs/msg/Imu) topic in the graph.

        A publisher whose node is not known yet (its endpoint discovered before its node's name) is left out
        until it is.
        """
        found = {}
        suffix = "/" + IMU_DATA
        for name, types in self._node.get_topic_names_and_types():
            if name.endswith(suffix) and "sensor_msgs/msg/Imu" in types:
                publishers = self._node.get_publishers_info_by_topic(name)
                if publishers and all(_known(p) for p in publishers):
                    found[normalize_namespace(name[: -len(suffix)])] = publishers
        return found

    def _discover(self, namespace: str | None) -> LiveTarget:
        found: dict[str, list[Any]] = {}

        def present() -> bool:
            found.clear()
            found.update(self._imu_publishers())
            return namespace in found if namespace is not None else bool(found)

        if not self._spin_until(present, self.timeout):
            domain = os.environ.get("ROS_DOMAIN_ID", "0")
            others = sorted(found) or "none"
            wanted = f"--namespace {namespace}: no node publishes {join_topic(namespace or '/', IMU_DATA)}"
            if namespace is None:
                wanted = "no node publishes imu/data"
            raise CharacterizationError(
                f"{wanted} (waited {self.timeout:g} s on ROS_DOMAIN_ID={domain}); namespaces that publish "
                f"imu/data: {others}; start a gyro_sim node with use_sim_time, or give one of those namespaces"
            )
        if namespace is None:
            self._spin_until(lambda: False, 0.3)  # let the rest of the graph arrive before choosing the first
            present()
            namespace = sorted(found)[0]
        publishers = found[namespace]
        if len(publishers) != 1:
            nodes = sorted(join_topic(p.node_namespace, p.node_name) for p in publishers)
            raise CharacterizationError(
                f"{join_topic(namespace, IMU_DATA)} has {len(publishers)} publishers {nodes}; the bench needs "
                "exactly one device on the namespace (give each emulator its own namespace)"
            )
        return LiveTarget(namespace, publishers[0].node_name, publishers[0].node_namespace)

    def _call(self, future: Future, what: str) -> Any:
        if not self._spin_until(future.done, self.timeout):
            raise LiveRunError(f"the node {self.target.node} did not answer {what} within {self.timeout:g} s")
        result = future.result()
        if result is None:
            raise LiveRunError(f"the node {self.target.node} failed to answer {what}: {future.exception()}")
        return result

    def _client(self, srv_type: type, name: str) -> Client:
        return self._node.create_client(srv_type, f"{self.target.node}/{name}", qos_profile=qos_profile_parameters)

    def _read_parameters(self) -> dict[str, Any]:
        lister = self._client(ListParameters, "list_parameters")
        getter = self._client(GetParameters, "get_parameters")
        try:
            if not self._spin_until(lambda: lister.service_is_ready() and getter.service_is_ready(), self.timeout):
                raise CharacterizationError(
                    f"the node {self.target.node} (publisher of {self.target.topic(IMU_DATA)}) offers no parameter "
                    f"services within {self.timeout:g} s"
                )
            # get_parameters answers nothing at all if one name is undeclared: ask for the declared ones only.
            listed = self._call(lister.call_async(ListParameters.Request()), "list_parameters")
            declared = set(listed.result.names)
            names = [name for name in (*_REQUIRED, *_OPTIONAL) if name in declared]
            response = self._call(getter.call_async(GetParameters.Request(names=names)), "get_parameters")
        finally:
            self._node.destroy_client(lister)
            self._node.destroy_client(getter)
        values: dict[str, Any] = dict.fromkeys((*_REQUIRED, *_OPTIONAL))
        values.update({name: _parameter_value(v) for name, v in zip(names, response.values, strict=True)})
        missing = [name for name in _REQUIRED if values[name] is None]
        if missing:
            raise CharacterizationError(
                f"the node {self.target.node} publishing {self.target.topic(IMU_DATA)} has no parameter(s) "
                f"{missing}: it is not a gyro_sim emulator node"
            )
        return {name: value for name, value in values.items() if value is not None}

    def _check_node(self) -> None:
        p, node, device = self.parameters, self.target.node, self.device
        if not p["use_sim_time"]:
            raise CharacterizationError(
                f"the node {node} has use_sim_time false: the live bench drives the node's time on /clock; "
                "start it with -p use_sim_time:=true"
            )
        if p.get("axes", "z") != "z":
            raise CharacterizationError(
                f"the node {node} has axes {p['axes']!r}: the live bench characterises single-axis devices; "
                "start it with -p axes:=z"
            )
        if p["input_source"] not in _LIVE_INPUTS:
            raise CharacterizationError(
                f"the node {node} has input_source {p['input_source']!r}: the bench plays its rate into "
                f"{RATE_INPUT}; start it with -p input_source:=vector3_stamped (or imu); allowed: {list(_LIVE_INPUTS)}"
            )
        wanted: dict[str, str | float] = {
            "model": device.model,
            "output_rate": device.output_rate,
            "rate_range": device.rate_range,
            "demodulator_bandwidth": device.demodulator_bandwidth,
        }
        wrong = [
            f"{name} {p[name]!r} (the device's {value!r})"
            for name, value in wanted.items()
            if (p[name] != value if isinstance(value, str) else not math.isclose(p[name], float(value), rel_tol=1e-9))
        ]
        if wrong:
            overrides = " ".join(f"-p {name}:={value!r}" for name, value in wanted.items())
            raise CharacterizationError(
                f"the node {node} does not run --device {device.name}: its {', '.join(wrong)}; start it with "
                f"the device's values ({overrides}) or give the --device it runs"
            )
        spec = p.get("device")
        if spec:
            try:
                runs = load_device(spec)
            except ValueError as error:
                raise CharacterizationError(
                    f"the node {node} has device {spec!r}, which the bench cannot load: {error}"
                ) from None
            if dataclasses.replace(runs, name="", sources={}) != dataclasses.replace(device, name="", sources={}):
                raise CharacterizationError(
                    f"the node {node} runs device {spec!r}, not --device {device.name}; give the --device it runs"
                )

    @property
    def _input_topic(self) -> str:
        return join_topic(self.target.node_namespace, RATE_INPUT)

    def _connect(self) -> None:
        if self._node.count_publishers("/clock"):
            others = sorted(
                join_topic(i.node_namespace, i.node_name) for i in self._node.get_publishers_info_by_topic("/clock")
            )
            raise CharacterizationError(
                f"{others} already publish /clock: the live bench must be the only clock of the node {self.target.node}"
            )
        stream = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=_RECEIVE_DEPTH, reliability=ReliabilityPolicy.RELIABLE
        )
        self._clock = self._node.create_publisher(Clock, "/clock", 10)
        self._input_type: type = Imu if self.parameters["input_source"] == "imu" else Vector3Stamped
        self._input = self._node.create_publisher(self._input_type, self._input_topic, stream)
        self._received: dict[str, list[bytes]] = {IMU_DATA: [], IMU_DATA_RAW: [], TRUTH_RATE: []}
        self._subscriptions = {
            name: self._taker.create_subscription(
                Vector3Stamped if name == TRUTH_RATE else Imu, self.target.topic(name), _unused, stream, raw=True
            )
            for name in self._received
        }
        self._setter = self._client(SetParameters, "set_parameters")
        self._barrier_client = self._taker.create_client(
            GetParameterTypes, f"{self.target.node}/get_parameter_types", qos_profile=qos_profile_parameters
        )

        def matched() -> bool:
            return (
                self._clock.get_subscription_count() > 0
                and self._input.get_subscription_count() > 0
                and all(s.get_publisher_count() > 0 for s in self._subscriptions.values())
                and self._setter.service_is_ready()
                and self._barrier_client.service_is_ready()
            )

        if not self._spin_until(matched, self.timeout):
            raise CharacterizationError(
                f"the node {self.target.node} did not connect within {self.timeout:g} s: /clock, {self._input_topic} "
                f"and its {self.target.namespace} topics {IMU_DATA}, {IMU_DATA_RAW}, {TRUTH_RATE} must all match"
            )

    def _take(self) -> None:
        """Move every message waiting on the device's topics into ``_received`` (raw CDR bytes)."""
        for name, subscription in self._subscriptions.items():
            messages = self._received[name]
            handle = subscription.handle
            with handle:
                while (taken := handle.take_message(subscription.msg_type, True)) is not None:
                    messages.append(taken[0])

    def _wait(self, condition: Callable[[], bool], timeout: float, tick: Callable[[], None] | None = None) -> bool:
        """Take the streams until ``condition()`` or ``timeout`` [s]; ``tick`` runs every _CLOCK_RETRY_S."""
        deadline = time.monotonic() + timeout
        retry = time.monotonic() + _CLOCK_RETRY_S
        while True:
            self._take()
            if condition():
                return True
            now = time.monotonic()
            if now >= deadline:
                return False
            if tick is not None and now >= retry:
                tick()
                retry = now + _CLOCK_RETRY_S
            time.sleep(_TAKE_PAUSE_S)

    def _node_clock(self) -> int:
        """The node's ROS time [ns] from its /diagnostics (1 Hz on its steady clock); 0 before any /clock."""
        stamps: list[int] = []
        prefix = f"{self.target.node}:"

        def take(message: DiagnosticArray) -> None:
            if any(status.name.startswith(prefix) for status in message.status):
                stamps.append(message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec)

        subscription = self._node.create_subscription(DiagnosticArray, "/diagnostics", take, 10)
        try:
            if not self._spin_until(lambda: bool(stamps), max(self.timeout, 3.0)):
                raise CharacterizationError(
                    f"the node {self.target.node} published no /diagnostics within {max(self.timeout, 3.0):g} s"
                )
        finally:
            self._node.destroy_subscription(subscription)
        return stamps[-1]

    @property
    def _chunk(self) -> int:
        """Most output samples per lockstep step: one tick's worth that the node catches up without loss."""
        p = self.parameters
        rate = float(p["output_rate"])
        return max(
            1,
            min(
                int(p["max_samples_per_tick"]),  # one timer tick simulates them all
                int(p["qos_depth"]) // 2,  # the node's publisher history holds them
                int(float(p["max_catch_up"]) * rate),  # the node does not skip them as a backlog
                int(0.5 * float(p["input_future_tolerance"]) * rate),  # their inputs are not "in the future"
            ),
        )

    def _publish_clock(self, clock_ns: int) -> None:
        self._clock.publish(Clock(clock=stamp_from_ns(clock_ns)))
        self._clock_ns = clock_ns

    def _start(self) -> None:
        """Start the node's clock where it stands (or at 1 s) and learn its sample grid from its first samples."""
        p = self.parameters
        period = round(1e9 / float(p["output_rate"]))
        start = self._node_clock()
        clock = start if start > 0 else 1_000_000_000
        self._publish_clock(clock)
        self._knot: tuple[int, float] | None = None
        self._grid: SampleGrid | None = None
        deadline = time.monotonic() + self.timeout
        while self._grid is None:
            if time.monotonic() > deadline:
                raise LiveRunError(
                    f"the node {self.target.node} published no {self.target.topic(IMU_DATA)} within "
                    f"{self.timeout:g} s of /clock running from {describe_stamps([start])}"
                )
            clock += self._chunk * period
            self._send_inputs(np.array([clock - period // 2]), np.zeros(1), None)
            self._knot = (clock - period // 2, 0.0)
            self._publish_clock(clock)
            self._wait(lambda: bool(self._received[IMU_DATA]), _CLOCK_RETRY_S)
            if self._received[IMU_DATA]:
                stamps, _ = extract_stamped_z(self._received[IMU_DATA][:1], "imu")
                self._grid = SampleGrid(int(stamps[0]), float(p["output_rate"]), int(p["decimation"]))
        # Every sample due at this clock, then the lockstep continues from the newest.
        grid = self._grid
        newest = int((clock - grid.first_ns) // grid.period_ns)
        self._collect(0, newest + 1, check_truth=None)
        self._last_slot = newest

    # ------------------------------------------------------------------------------------------ lockstep

    def _send_inputs(
        self, stamps: NDArray[np.int64], rates: NDArray[np.float64], acceleration: NDArray[np.float64] | None
    ) -> None:
        axis = str(self.parameters["input_axis"])
        for stamp, rate in zip(stamps.tolist(), rates.tolist(), strict=True):
            if self._input_type is Imu:
                # The node interpolates the acceleration of the samples that carry one (REP-145: covariance[0]
                # not −1): every sample carries the record's, zero without a tumble, as offline.
                msg = Imu()
                msg.orientation_covariance[0] = -1.0
                setattr(msg.angular_velocity, axis, rate)
                if acceleration is not None:
                    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = (
                        float(a) for a in acceleration
                    )
            else:
                msg = Vector3Stamped()
                setattr(msg.vector, axis, rate)
            msg.header.stamp = stamp_from_ns(stamp)
            msg.header.frame_id = "gyro_characterize"
            self._input.publish(msg)
        self._barrier(len(stamps) + 1)

    def _barrier(self, waits: int) -> None:
        """Make the node's executor wait ``waits`` times (each takes one pending input sample), then return.

        Each request is one answer from one of the node's waits; the answers are only counted.
        """
        handle = self._barrier_client.handle
        request = GetParameterTypes.Request(names=[])
        remaining = waits
        while remaining > 0:
            batch = min(remaining, _BARRIER_BATCH)
            with handle:
                for _ in range(batch):
                    handle.send_request(request)
            answers = [0]

            def answered(answers: list[int] = answers, batch: int = batch) -> bool:
                with handle:
                    while handle.take_response(GetParameterTypes.Response)[0] is not None:
                        answers[0] += 1
                return answers[0] >= batch

            if not self._wait(answered, self.timeout):
                raise LiveRunError(
                    f"the node {self.target.node} answered {answers[0]} of {batch} get_parameter_types requests within "
                    f"{self.timeout:g} s (the barrier that makes sure it has taken the input samples before the "
                    "clock moves)"
                )
            remaining -= batch

    def _collect(
        self, first_slot: int, count: int, check_truth: tuple[NDArray[np.float64], float] | None
    ) -> dict[str, NDArray[np.float64]]:
        """Wait for slots first_slot… on the three topics; their values by topic, checked (module docstring)."""
        grid = self._grid
        assert grid is not None
        wanted = grid.stamps(first_slot, count)
        received = self._received
        # /clock is best effort in the node: a lost one is sent again.
        self._wait(
            lambda: all(len(messages) >= count for messages in received.values()),
            self.timeout,
            lambda: self._publish_clock(self._clock_ns),
        )
        values: dict[str, NDArray[np.float64]] = {}
        for name, messages in received.items():
            taken = list(messages)
            messages.clear()
            stamps, rates = extract_stamped_z(taken, "vector3_stamped" if name == TRUTH_RATE else "imu")
            topic = self.target.topic(name)
            slots, on_grid = grid.slots_of(stamps)
            strange = stamps[~on_grid | (slots < first_slot) | (slots >= first_slot + count)]
            if strange.size:
                raise LiveRunError(
                    f"{topic} brought stamps {describe_stamps(strange)} outside the samples due "
                    f"({describe_stamps(wanted)}): another clock or bench drives the node {self.target.node}"
                )
            index = slots - first_slot
            if np.unique(index).size != index.size:
                raise LiveRunError(f"{topic} brought a stamp twice among {describe_stamps(stamps)}")
            present = np.zeros(count, dtype=bool)
            present[index] = True
            if not present.all():
                raise LiveRunError(
                    f"{topic}: no sample for stamps {describe_stamps(wanted[~present])} within {self.timeout:g} s "
                    f"after /clock reached {describe_stamps([self._clock_ns])}; a missing sample is an error (is the "
                    f"node overloaded, shedding {IMU_DATA_RAW}, or driven by another clock? see its /diagnostics)"
                )
            if name == IMU_DATA:
                _, _, valid = extract_imu_rates(taken, "z")
                if not valid.all():
                    raise LiveRunError(
                        f"{topic}: the node marked the samples at {describe_stamps(stamps[~valid])} invalid "
                        "(an instance reset after a non-finite state; see its /diagnostics)"
                    )
            ordered = np.empty(count)
            ordered[index] = rates
            values[name] = ordered
        if check_truth is not None:
            expected, tolerance = check_truth
            off = np.abs(values[TRUTH_RATE] - expected) > tolerance
            if off.any():
                raise LiveRunError(
                    f"the node {self.target.node} simulated the samples at {describe_stamps(wanted[off])} with an "
                    f"input other than the one sent (largest difference "
                    f"{float(np.max(np.abs(values[TRUTH_RATE] - expected)[off])):.3g} rad/s): input samples reached it "
                    "late or were lost"
                )
        return values

    def _advance(
        self,
        rate: RateProfile,
        samples: int,
        acceleration: NDArray[np.float64] | None,
        progress: Callable[[int], None] | None,
    ) -> dict[str, NDArray[np.float64]]:
        grid = self._grid
        assert grid is not None
        record_start_ns = grid.stamp(self._last_slot + 1) - round(grid.period_ns)
        input_room = max(1, min(_INPUT_BURST, int(self.parameters["qos_depth"]) // 2))
        parts: dict[str, list[NDArray[np.float64]]] = {IMU_DATA: [], IMU_DATA_RAW: [], TRUTH_RATE: []}
        done = 0
        while done < samples:
            count = min(self._chunk, samples - done)
            while True:
                midpoints = grid.step_midpoints(self._last_slot + 1, count)
                profile = np.asarray(rate.rate((midpoints - record_start_ns) * 1e-9), dtype=np.float64)
                profile = np.broadcast_to(profile, midpoints.shape).astype(np.float64)
                stamps, values = plan_inputs(midpoints, profile, self._knot, record_start=done == 0)
                if stamps.size <= input_room or count == 1:
                    break
                count = max(1, count * input_room // (2 * stamps.size))  # the node's input queue holds them
            knots_t, knots_v = stamps, values
            if self._knot is not None:
                knots_t = np.concatenate([[self._knot[0]], stamps])
                knots_v = np.concatenate([[self._knot[1]], values])
            truth = expected_truth(knots_t, knots_v, midpoints, grid.decimation)
            self._send_inputs(stamps, values, acceleration)
            self._knot = (int(stamps[-1]), float(values[-1]))
            self._publish_clock(grid.clock_for(self._last_slot + count))
            got = self._collect(self._last_slot + 1, count, (truth, truth_tolerance(knots_v, knots_t)))
            for name, part in got.items():
                parts[name].append(part)
            self._last_slot += count
            done += count
            if progress is not None:
                progress(count)
        return {name: np.concatenate(chunks) for name, chunks in parts.items()}

    # ------------------------------------------------------------------------------------------ BenchDevice

    @property
    def output_rate(self) -> float:
        return float(self.parameters["output_rate"])

    @property
    def settling_time(self) -> float:
        """Settling time of the specified device (:func:`~gyro_uq.characterize.device_under_test.settling_time_of`)."""
        return self._settling_time

    @property
    def state_space(self) -> GyroStateSpace:
        """The device file's resonator (the specification: the node is not looked into)."""
        return self._state_space

    @property
    def step(self) -> float:
        """The node's integration step 1/(output_rate·decimation) [s]."""
        return 1.0 / (self.output_rate * int(self.parameters["decimation"]))

    @property
    def reference_temperature(self) -> float:
        return float(self.device.error_parameters["reference_temperature"])

    @property
    def unavailable(self) -> Mapping[str, str]:
        """What this node cannot be given, with the reason (module docstring)."""
        missing = {}
        for name in ("turn_on_seed", "temperature"):
            if name not in self.parameters:
                missing[name] = f"not measured live: the node has no {name} parameter"
        if "temperature" not in missing and self.parameters.get("temperature_source", "parameter") != "parameter":
            missing["temperature"] = (
                f"not measured live: the node's temperature_source is {self.parameters['temperature_source']} "
                "(the bench sets the temperature parameter; start it with temperature_source parameter)"
            )
        missing["triad"] = (
            "not measured live: the live bench drives one axis of a single-axis node (axes z); the cross-axis "
            "test needs rates about x, y and z into a triad"
        )
        if self.parameters["input_source"] != "imu":
            missing["acceleration"] = (
                f"not measured live: the node's input_source is {self.parameters['input_source']}, which carries "
                "no linear_acceleration (start it with input_source imu)"
            )
        return missing

    def _set(self, name: str, value: Any) -> None:
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        response = self._call(self._setter.call_async(request), "set_parameters")
        result = response.results[0]
        if not result.successful:
            raise CharacterizationError(f"the node {self.target.node} refused {name}={value!r}: {result.reason}")

    def settle(self) -> None:
        """Run the device at rest for the settling time (once)."""
        if not self._settled:
            self._settled = True
            self.run(ConstantRate(0.0), self.settling_time)

    def power_on(self, turn_on_seed: int) -> None:
        """A new power-on: set the node's ``turn_on_seed`` (the physics keeps running).

        Set even when the node has that seed already, as offline every power-on restarts the error processes;
        a node that re-powers only on a change continues them then (docs/characterize.md).
        """
        if "turn_on_seed" not in self.parameters:
            raise CharacterizationError(self.unavailable["turn_on_seed"])
        self._set("turn_on_seed", int(turn_on_seed))

    def run(
        self,
        rate: RateProfile,
        duration: float,
        *,
        raw: bool = False,
        block: int = 1,
        acceleration: ArrayLike | None = None,
        temperature: float | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> BenchRecord:
        """Drive the node with ``rate`` for ``duration`` seconds in lockstep; its outputs (BenchDevice.run)."""
        if not (np.isfinite(duration) and duration > 0.0):
            raise CharacterizationError(f"record duration={duration!r} s; allowed: a finite duration > 0 s")
        accel = None if acceleration is None else np.asarray(acceleration, dtype=np.float64).reshape(3)
        if accel is not None and "acceleration" in self.unavailable:
            raise CharacterizationError(self.unavailable["acceleration"])
        if temperature is not None and "temperature" in self.unavailable:
            raise CharacterizationError(self.unavailable["temperature"])
        if "temperature" in self.parameters:
            wanted = self.reference_temperature if temperature is None else float(temperature)
            if self._temperature != wanted:
                self._set("temperature", wanted)
                self._temperature = wanted
        self.settle()
        block = int(block)
        blocks = max(1, round(duration * self.output_rate / block))
        got = self._advance(rate, blocks * block, accel, progress)

        def means(values: NDArray[np.float64]) -> NDArray[np.float64]:
            return np.asarray(values.reshape(blocks, block).mean(axis=1), dtype=np.float64)

        fs = self.output_rate / block
        return BenchRecord(
            time=(np.arange(blocks, dtype=np.float64) + 1.0) / fs,
            true_rate=means(got[TRUTH_RATE]),
            rate=means(got[IMU_DATA])[None, :],
            raw_rate=means(got[IMU_DATA_RAW])[None, :] if raw else None,
            sample_rate=fs,
        )

    # ------------------------------------------------------------------------------------------ life

    def describe(self) -> dict[str, Any]:
        """What identifies this run for the datasheet header: node, namespace, its parameters."""
        return {
            "node": self.target.node,
            "namespace": self.target.namespace,
            "node_parameters": {k: v for k, v in sorted(self.parameters.items()) if not isinstance(v, tuple)},
        }

    def close(self) -> None:
        """Leave the graph (the node's clock stays where the bench left it)."""
        try:
            if hasattr(self, "_executor"):
                self._executor.shutdown()
            if hasattr(self, "_taker"):
                self._taker.destroy_node()
            if hasattr(self, "_node"):
                self._node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self._context)

    def __enter__(self) -> LiveDeviceUnderTest:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
