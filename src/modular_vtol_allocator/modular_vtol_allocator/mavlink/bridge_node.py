"""``mavlink_bridge``: module commands -> autopilot outputs, autopilot telemetry -> odometry.

A thin shell over :class:`~modular_vtol_allocator.mavlink.bridge.MavlinkBridge`.

Subscribes ``module_commands`` (std_msgs/Float64MultiArray, (N, 4) rows
[T (N), alpha_x, alpha_y, alpha_z (rad)]). Publishes ``odom`` (nav_msgs/Odometry,
REP-103 ENU ``odom`` / FLU ``base_link`` unless the frame ids end in ``_ned``/``_frd``)
from the autopilot of ``odometry_link``; ``actuator_feedback`` (Float64MultiArray, one
per SERVO_OUTPUT_RAW / ACTUATOR_OUTPUT_STATUS, layout label ``LINK:KIND:FIRST_OUTPUT``);
``module_outputs`` ((N, 4) like ``module_commands``, the outputs the autopilots report,
when every actuator is reported, i.e. ArduPilot links); ``/diagnostics`` (one status per
link and one for the command stream) every ``diagnostics_period``.

Parameters: see ``config/params/mavlink_bridge.yaml``.
"""
from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from modular_vtol_allocator import ros_messages as rm
from modular_vtol_allocator.node_main import run_node
from modular_vtol_allocator.mavlink.bridge import BridgeSettings, Feedback, MavlinkBridge
from modular_vtol_allocator.mavlink.link import DEFAULT_TELEMETRY_RATES, LinkSettings
from modular_vtol_allocator.mavlink.output_map import ACTUATORS, load_output_map
from modular_vtol_allocator.mavlink.transport import LinkError
from modular_vtol_model.config import load_vehicle

NODE_NAME = 'mavlink_bridge'
_LEVELS = {0: DiagnosticStatus.OK, 1: DiagnosticStatus.WARN, 2: DiagnosticStatus.ERROR}


class MavlinkBridgeNode(Node):
    """See the module docstring."""

    def __init__(self, **node_options) -> None:
        super().__init__(NODE_NAME, **node_options)
        declare = self.declare_parameter
        declare('output_map_file', '')
        declare('vehicle_file', '')
        declare('link_urls', [''])
        declare('source_system', 255)
        declare('source_component', 191)
        declare('heartbeat_period', 1.0)
        declare('link_timeout', 3.0)
        declare('ack_timeout', 0.25)
        declare('max_retries', 3)
        declare('telemetry_rates', [f'{k}={v:g}' for k, v in DEFAULT_TELEMETRY_RATES.items()])
        declare('command_timeout', 0.2)
        declare('max_output_rate', 200.0)
        declare('failsafe_repeat_period', 0.5)
        declare('allow_arming', False)
        declare('odometry_link', '')
        declare('loop_rate', 100.0)
        declare('diagnostics_period', 1.0)
        declare('world_frame', rm.WORLD_FRAME)
        declare('body_frame', rm.BODY_FRAME)
        value = lambda name: self.get_parameter(name).value  # noqa: E731

        map_file = value('output_map_file')
        if not map_file:
            raise ValueError('parameter output_map_file is required')
        vehicle_file = value('vehicle_file')
        n_modules = len(load_vehicle(vehicle_file).positions) if vehicle_file else None
        output_map = load_output_map(map_file, n_modules)
        output_map = output_map.with_urls(_pairs(value('link_urls'), 'link_urls'))
        rates = {name: float(rate) for name, rate in _pairs(value('telemetry_rates'), 'telemetry_rates').items()}
        link_settings = LinkSettings(
            source_system=int(value('source_system')),
            source_component=int(value('source_component')),
            heartbeat_period=float(value('heartbeat_period')),
            link_timeout=float(value('link_timeout')),
            ack_timeout=float(value('ack_timeout')),
            max_retries=int(value('max_retries')),
            telemetry_rates=rates,
        )
        settings = BridgeSettings(
            command_timeout=float(value('command_timeout')),
            max_output_rate=float(value('max_output_rate')),
            failsafe_repeat_period=float(value('failsafe_repeat_period')),
            allow_arming=bool(value('allow_arming')),
            odometry_link=value('odometry_link'),
        )
        loop_rate = float(value('loop_rate'))
        diagnostics_period = float(value('diagnostics_period'))
        if loop_rate <= 0 or diagnostics_period <= 0:
            raise ValueError('loop_rate and diagnostics_period must be > 0')
        self.world_frame = value('world_frame')
        self.body_frame = value('body_frame')
        self.n_modules = output_map.n_modules
        self.bridge = MavlinkBridge(output_map, settings, link_settings)
        self._outputs: dict[tuple[int, int], float] = {}

        qos = QoSProfile(depth=10)
        self.odom_pub = self.create_publisher(Odometry, 'odom', qos)
        self.feedback_pub = self.create_publisher(Float64MultiArray, 'actuator_feedback', qos)
        self.outputs_pub = self.create_publisher(Float64MultiArray, 'module_outputs', qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', qos)
        self.create_subscription(Float64MultiArray, 'module_commands', self._on_commands, qos)
        self.create_timer(1.0 / loop_rate, self._step)
        self.create_timer(diagnostics_period, self._publish_diagnostics)
        for spec in output_map.links:
            self.get_logger().info(f'link {spec.name}: {spec.url} ({spec.backend.value}, target {spec.target_system})')

    def _on_commands(self, msg: Float64MultiArray) -> None:
        try:
            commands = rm.module_commands_from_msg(msg, self.n_modules)
        except rm.MessageError as exc:
            self.bridge.reject(str(exc))
            self.get_logger().warn(f'module_commands rejected: {exc}', throttle_duration_sec=1.0)
            return
        if not self.bridge.submit(commands):
            self.get_logger().warn(self.bridge.last_command_error, throttle_duration_sec=1.0)

    def _step(self) -> None:
        result = self.bridge.step()
        if result.state is not None:
            try:
                stamp = self.get_clock().now().to_msg()
                self.odom_pub.publish(rm.odometry_to_msg(result.state, stamp, self.world_frame, self.body_frame))
            except (rm.MessageError, ValueError) as exc:
                self.get_logger().warn(f'odometry not published: {exc}', throttle_duration_sec=1.0)
        for feedback in result.feedback:
            self._publish_feedback(feedback)

    def _publish_feedback(self, feedback: Feedback) -> None:
        values = [v for v in feedback.values if np.isfinite(v)]
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(
            label=f'{feedback.link}:{feedback.kind}:{feedback.first_output}', size=len(values), stride=len(values)
        )]
        msg.data = values
        self.feedback_pub.publish(msg)
        self._outputs.update({k: v for k, v in feedback.actuators.items() if np.isfinite(v)})
        if len(self._outputs) == self.n_modules * len(ACTUATORS):
            outputs = np.array([[self._outputs[(i, k)] for k in range(len(ACTUATORS))] for i in range(self.n_modules)])
            self.outputs_pub.publish(rm.module_commands_to_msg(outputs))

    def _publish_diagnostics(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        for report in self.bridge.reports():
            msg.status.append(DiagnosticStatus(
                level=_LEVELS[report.level], name=f'{NODE_NAME}: {report.name}', message=report.message,
                hardware_id=NODE_NAME, values=[KeyValue(key=k, value=v) for k, v in report.values],
            ))
        self.diag_pub.publish(msg)

    def destroy_node(self) -> None:
        self.bridge.close()
        super().destroy_node()


def _pairs(entries: list[str], name: str) -> dict[str, str]:
    """``['a=x', 'b=y']`` -> ``{'a': 'x', 'b': 'y'}``; empty strings are skipped."""
    result = {}
    for entry in entries:
        if not entry:
            continue
        key, sep, item = entry.partition('=')
        if not sep or not key or not item:
            raise ValueError(f"parameter {name}: entries must be 'NAME=VALUE', got {entry!r}")
        result[key.strip()] = item.strip()
    return result


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run modular_vtol_allocator mavlink_bridge --ros-args --params-file FILE``."""
    return run_node(MavlinkBridgeNode, NODE_NAME, args, configuration_errors=(LinkError,))


if __name__ == '__main__':
    raise SystemExit(main())
