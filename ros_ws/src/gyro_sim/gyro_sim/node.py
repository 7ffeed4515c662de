"""`gyro_sim_node` / `ros2 run gyro_sim node`: the real-time MEMS gyroscope emulator node.

A thin shell around :class:`gyro_sim.emulator.GyroEmulator`: it declares the parameters of
:mod:`gyro_sim.node_parameters`, creates the publishers and the input subscription, and runs two timers,
one at the output rate (advance the physics by the elapsed clock time, publish) and one at 1 Hz
(``/diagnostics``, on the steady clock so that it reports even while ``/clock`` stands still).

Topics, per instance (prefix ``gyro_000/``, ``gyro_001/``, … when ``instances`` > 1):

- ``imu/data_raw`` (sensor_msgs/Imu): raw rate — pick-off amplitude over the nominal scale factor;
- ``imu/data`` (sensor_msgs/Imu): demodulated, low-passed, calibrated rate, quadrature rejected;
- ``truth/angular_velocity`` (geometry_msgs/Vector3Stamped): the true input rate;
- ``true_parameters`` (diagnostic_msgs/DiagnosticStatus, transient local): the instance's parameters.

and ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) for the node. Input: ``angular_velocity_in``.

Robustness (details in :mod:`gyro_sim.emulator`, :mod:`gyro_sim.rate_input` and docs/robustness.md):

- every input sample is accepted or dropped and counted by reason (non-finite, beyond
  ``input_limit_factor``·``rate_range``, stamp not increasing, stamp more than ``input_future_tolerance``
  ahead of the clock, input-buffer overflow); Ω' is clipped to ``input_angular_acceleration_limit``;
- the middleware's QoS event ``message_lost`` on the input subscription is counted
  (``input_messages_lost``). Not observable: samples overwritten in the subscription's own KEEP_LAST
  history (``qos_depth``) before the executor takes them: DDS reports neither a loss nor a rejection for
  them, and the input messages carry no sequence number to check;
- an instance whose state becomes non-finite is reset, reported at ERROR, and its Imu samples are marked
  invalid (``angular_velocity_covariance[0] = −1``) until it has settled;
- under overload (``overload_policy``) ``imu/data_raw`` is shed first, and a backlog beyond
  ``max_catch_up`` is skipped whole ticks; both counted with the stamps concerned (WARN "overloaded");
- a second publisher on this node's own ``imu/data`` (another emulator on the same namespace) is
  reported at ERROR and logged;
- start-up: an unreadable ``--params-file``, an unknown parameter override (the closest known names are
  given) or an invalid value ends the process with exit code 2 and one message, no traceback.
"""

from __future__ import annotations

import sys
import time
from typing import TYPE_CHECKING, Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, QoSMessageLostInfo, SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Imu, Temperature

from gyro_sim.messages import key_values, true_parameters_status
from gyro_sim.naming import (
    IMU_DATA,
    IMU_DATA_RAW,
    RATE_INPUT,
    TEMPERATURE_INPUT,
    TRUE_PARAMETERS,
    TRUTH_RATE,
    instance_name,
    ns_from_stamp,
    relative_topic,
)
from gyro_sim.shutdown import shutdown, spin_until_stopped, stop_on_signals

if TYPE_CHECKING:
    from gyro_sim.emulator import GyroEmulator

__all__ = ["GyroSimNode", "main"]

NODE_NAME = "gyro_sim"
CELSIUS_ZERO = 273.15  # K: sensor_msgs/Temperature is in degrees Celsius


def _python_value(value: Any) -> Any:
    """A ROS parameter value as plain Python (arrays as tuples of float)."""
    if isinstance(value, str | bool | int | float) or value is None:
        return value
    return tuple(float(v) for v in value)


class GyroSimNode(Node):
    """Emulates N randomised MEMS vibratory gyroscopes and publishes what each would report.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (e.g. ``context``, ``cli_args``).

    Raises
    ------
    ValueError, rclpy.exceptions.ParameterException
        If a parameter value is invalid (the message names it and what is allowed).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        # The physics (numba, scipy) is imported here rather than at module level so that main() has
        # installed its SIGINT/SIGTERM handlers before the second these imports take: a signal during
        # startup is then remembered and ends the process cleanly as soon as the node is built.
        from gyro_sim.emulator import GyroEmulator
        from gyro_sim.node_parameters import (
            NODE_PARAMETERS,
            EmulatorSettings,
            device_defaults,
            unknown_parameters_message,
        )

        self._parameter_names = tuple(NODE_PARAMETERS)
        # The device goes first: its values are the defaults of the parameters declared after it, so an
        # explicit -p still overrides any of them.
        device_parameter = NODE_PARAMETERS["device"]
        device = self.declare_parameter("device", device_parameter.default, device_parameter.descriptor()).value
        defaults = device_defaults(NODE_PARAMETERS["device"].validate(device)) if device else {}  # type: ignore[arg-type]
        for p in NODE_PARAMETERS.values():
            if p.name == "device":
                continue
            value = defaults.get(p.name, p.default)
            self.declare_parameter(p.name, list(value) if isinstance(value, tuple) else value, p.descriptor())
        refusal = unknown_parameters_message(self._parameter_overrides, self._parameters)
        if refusal:
            raise ValueError(refusal)
        settings = EmulatorSettings.from_values(
            {name: _python_value(self.get_parameter(name).value) for name in self._parameter_names}
        )
        self._emulator: GyroEmulator = GyroEmulator(settings)

        stream = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=settings.qos_depth,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
        latched = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        namespaces = self._emulator.namespaces

        def publisher(msg_type: type, namespace: str, name: str, qos: QoSProfile) -> Any:
            # rclpy gives every publisher default QoS-event handlers (incompatible QoS/type warnings), and
            # the default executor walks all of them at every wait: 400 publishers at N = 100 cost more
            # than the physics. The first instance keeps them, so a mismatched subscriber is still reported.
            events = None if namespace == namespaces[0] else PublisherEventCallbacks(use_default_callbacks=False)
            return self.create_publisher(msg_type, relative_topic(namespace, name), qos, event_callbacks=events)

        raw = [publisher(Imu, ns, IMU_DATA_RAW, stream) for ns in namespaces]
        self._publish_raw = [p.publish for p in raw]
        demodulated = [publisher(Imu, ns, IMU_DATA, stream) for ns in namespaces]
        self._publish_demodulated = [p.publish for p in demodulated]
        self._demodulated_topic = demodulated[0].topic_name
        truth = [publisher(Vector3Stamped, ns, TRUTH_RATE, stream) for ns in namespaces]
        self._publish_truth = [p.publish for p in truth]
        # Matched readers per stream (the middleware's endpoint matching, not the graph): a driver such as
        # the demo starts its clock only when every writer has its reader, so no first sample is lost.
        # The truth: its first instance's writer (a UQ node reads one truth per emulator range).
        self._stream_publishers = {"imu_data": [*demodulated, truth[0]], "imu_data_raw": raw}
        self._true_parameter_publishers = [
            publisher(DiagnosticStatus, ns, TRUE_PARAMETERS, latched) for ns in namespaces
        ]
        self._diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)

        # Best effort matches both reliable and best-effort publishers of the input.
        input_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=settings.qos_depth, reliability=ReliabilityPolicy.BEST_EFFORT
        )
        self._axis = settings.input_axis
        lost = SubscriptionEventCallbacks(message_lost=self._on_input_lost)
        if settings.input_source == "vector3_stamped":
            self.create_subscription(
                Vector3Stamped, RATE_INPUT, self._on_vector3_stamped, input_qos, event_callbacks=lost
            )
        elif settings.input_source == "imu":
            self.create_subscription(Imu, RATE_INPUT, self._on_imu, input_qos, event_callbacks=lost)
        if settings.temperature_source == "topic":
            self.create_subscription(Temperature, TEMPERATURE_INPUT, self._on_temperature, input_qos)
        self._triad = settings.axes == "xyz"
        self._own_topic = self._demodulated_topic
        self._reported_publishers = 1

        self._tick_timer = self.create_timer(1.0 / settings.output_rate, self._on_tick)
        self._last_diagnostics_ns: int | None = None
        self._diagnostics_timer = self.create_timer(
            1.0, self._on_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._publish_true_parameters()
        self.get_logger().info(
            f"emulating {self._emulator.devices} {settings.model} gyroscope(s) ({settings.axes}"
            f"{', device ' + settings.device if settings.device else ''}) at {settings.output_rate:g} Hz, "
            f"input: {settings.input_source}"
        )

    # ------------------------------------------------------------------------------------------ callbacks

    def _on_tick(self) -> None:
        start = time.perf_counter()
        start_cpu = time.thread_time()
        skipped = self._emulator.clock.skipped_samples
        samples = self._emulator.tick(self.get_clock().now().nanoseconds)
        for sample in samples:
            if sample.raw is not None:  # None: shed under overload (counted by the emulator)
                for publish, data in zip(self._publish_raw, sample.raw, strict=True):
                    publish(data)
            for publish, data in zip(self._publish_demodulated, sample.demodulated, strict=True):
                publish(data)
            for publish in self._publish_truth:
                publish(sample.truth)
        if samples:
            self._emulator.stats.record_tick(len(samples), time.perf_counter() - start, time.thread_time() - start_cpu)
        if self._emulator.clock.skipped_samples != skipped:
            self.get_logger().warning(
                f"skipped {self._emulator.clock.skipped_samples - skipped} samples: the backlog exceeded "
                "max_catch_up (clock jump or a stalled process)",
                throttle_duration_sec=5.0,
            )

    def _on_vector3_stamped(self, msg: Vector3Stamped) -> None:
        stamp = msg.header.stamp
        v = msg.vector
        self._emulator.push_input(
            ns_from_stamp(stamp.sec, stamp.nanosec),
            (v.x, v.y, v.z) if self._triad else getattr(v, self._axis),
            self.get_clock().now().nanoseconds,
        )

    def _on_imu(self, msg: Imu) -> None:
        stamp = msg.header.stamp
        w = msg.angular_velocity
        a = msg.linear_acceleration
        # REP-145: linear_acceleration_covariance[0] = -1 means the message carries no acceleration.
        acceleration = None if msg.linear_acceleration_covariance[0] == -1.0 else (a.x, a.y, a.z)
        self._emulator.push_input(
            ns_from_stamp(stamp.sec, stamp.nanosec),
            (w.x, w.y, w.z) if self._triad else getattr(w, self._axis),
            self.get_clock().now().nanoseconds,
            acceleration,
        )

    def _on_temperature(self, msg: Temperature) -> None:
        self._emulator.set_temperature(msg.temperature + CELSIUS_ZERO)

    def _on_input_lost(self, info: QoSMessageLostInfo) -> None:
        self._emulator.note_input_lost(info.total_count_change)

    def _check_own_topic(self) -> None:
        count = self.count_publishers(self._own_topic)
        self._emulator.note_publishers(count)
        if count > 1 and count != self._reported_publishers:
            self.get_logger().error(
                f"{count} publishers on {self._own_topic}: another emulator runs on this namespace; their "
                "samples mix on every topic (give each its own namespace, e.g. --ros-args -r __ns:=/other)"
            )
        self._reported_publishers = count

    def _on_diagnostics(self) -> None:
        now = self.get_clock().now()
        window = (now.nanoseconds - self._last_diagnostics_ns) * 1e-9 if self._last_diagnostics_ns is not None else 0.0
        self._last_diagnostics_ns = now.nanoseconds
        self._check_own_topic()
        level, summary, values = self._emulator.health(now.nanoseconds, window)
        for stream, publishers in self._stream_publishers.items():
            values[f"unmatched_{stream}_publishers"] = sum(1 for p in publishers if p.get_subscription_count() == 0)
        status = DiagnosticStatus(
            level=bytes([level]),
            name=f"{self.get_fully_qualified_name()}: MEMS gyroscope emulator",
            message=summary,
            hardware_id=f"gyro_sim/{self._emulator.settings.model}/seed_{self._emulator.settings.seed}",
            values=key_values(values),
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = now.to_msg()
        self._diagnostics_publisher.publish(array)

    def _changes(self, parameters: list[Parameter]) -> dict[str, Any]:
        return {p.name: _python_value(p.value) for p in parameters if p.name in self._parameter_names}

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        changes = self._changes(parameters)
        if changes:
            try:
                self._emulator.settings.updated(changes)
            except ValueError as error:
                return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        changes = self._changes(parameters)
        if changes and self._emulator.apply(self._emulator.settings.updated(changes)):
            self._publish_true_parameters()
        if changes:
            self.get_logger().info(f"parameters changed: {changes}")

    def _publish_true_parameters(self) -> None:
        emulator = self._emulator
        settings = emulator.settings
        for index, (namespace, publisher) in enumerate(
            zip(emulator.namespaces, self._true_parameter_publishers, strict=True)
        ):
            instance = int(emulator.population.instances[index])
            name = namespace or instance_name(instance)
            publisher.publish(
                true_parameters_status(
                    name, settings.model, settings.seed, instance, emulator.instance_parameters(index)
                )
            )


def main(args: list[str] | None = None) -> int:
    """Run the emulator node until SIGINT or SIGTERM; 0 on a clean stop, 2 on any bad start-up input.

    The signals set a flag (:mod:`gyro_sim.shutdown`, the idiom of every node and tool): the executor's
    current callback completes, then the node is destroyed and rclpy shut down in order, without a traceback.
    """
    from gyro_sim.node_parameters import params_file_error

    problem = params_file_error(sys.argv if args is None else args)
    if problem:
        rclpy.logging.get_logger(NODE_NAME).error(problem)
        return 2
    node = None
    with stop_on_signals() as stop:
        try:
            try:
                rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
            except _rclpy.RCLError as error:
                # rcl parses --ros-args here: an unreadable or malformed --params-file, a bad -p or remap.
                rclpy.logging.get_logger(NODE_NAME).error(f"invalid command-line arguments: {error}")
                return 2
            try:
                node = GyroSimNode()
            except (ValueError, ParameterException) as error:
                rclpy.logging.get_logger(NODE_NAME).error(f"invalid parameters: {error}")
                return 2
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            spin_until_stopped(executor, stop)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            stop.ignore_further()
            shutdown(node)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
