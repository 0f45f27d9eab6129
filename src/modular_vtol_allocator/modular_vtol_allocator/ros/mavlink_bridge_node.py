"""``mavlink_bridge``: module commands -> autopilot outputs, autopilot telemetry -> odometry.

A thin shell over :class:`~modular_vtol_allocator.mavlink.bridge.MavlinkBridge`.

Subscribes ``module_commands`` (std_msgs/Float64MultiArray, (N, 4) rows
[T (N), alpha_x, alpha_y, alpha_z (rad)]). Publishes ``odom`` (nav_msgs/Odometry,
REP-103 ENU ``odom`` / FLU ``base_link`` unless the frame ids end in ``_ned``/``_frd``)
from the autopilot of ``odometry_link``; ``actuator_feedback`` (Float64MultiArray, one
per SERVO_OUTPUT_RAW / ACTUATOR_OUTPUT_STATUS, layout label ``LINK:KIND:FIRST_OUTPUT``);
``module_outputs`` ((N, 4) like ``module_commands``, the outputs the autopilots report,
when every actuator is reported, i.e. ArduPilot links); ``/diagnostics`` (one status per
link, one for the command stream and one for the node's callbacks) every
``diagnostics_period``.

Each link obeys and hears only its autopilot: the output map's ``target_system`` /
``target_component`` (defaults 1 / 1; component 0 takes any component of the system)
at the address first heard from (udpin) or configured (udpout). Telemetry that is not
finite or beyond ``max_position`` / ``max_speed`` / ``max_angular_rate`` never reaches
``odom``. Every callback runs under a :class:`CallbackGuard` (ERROR on ``/diagnostics``
while a failure is recent).

A managed node (:mod:`.lifecycle`): configure loads and checks the output map, the
vehicle and the settings and opens the links, sending nothing; only activate starts the
MAVLink traffic (heartbeats, telemetry requests, outputs). Deactivate sends the failsafe
on every driven link and closes the links, so the autopilot is commanded by nobody and
its own failsafe acts; activating again reopens them. Diagnostics report the MAVLink
loop's rate against ``loop_rate``. ``autostart: true`` configures and activates at
start-up.

Stopping: SIGINT/SIGTERM shut rclpy down, then ``run_node`` destroys the node, and
:meth:`MavlinkBridgeNode.destroy_node` sends the failsafe on every driven link before it
closes them. The links are this node's own sockets, so the messages leave although the
rclpy context is already gone.

Parameters: see ``config/params/mavlink_bridge.yaml``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import rclpy.logging
from nav_msgs.msg import Odometry
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from modular_vtol_allocator.mavlink.bridge import ERROR, OK, WARN, BridgeSettings, Feedback, MavlinkBridge
from modular_vtol_allocator.mavlink.link import DEFAULT_TELEMETRY_RATES, LinkSettings
from modular_vtol_allocator.mavlink.output_map import ACTUATORS, load_output_map
from modular_vtol_allocator.mavlink.telemetry import TelemetryLimits
from modular_vtol_allocator.mavlink.transport import LinkError
from modular_vtol_allocator.ros import messages as rm
from modular_vtol_allocator.ros.callback_guard import CallbackGuard
from modular_vtol_allocator.ros.diagnostics import make_array, make_status
from modular_vtol_allocator.ros.lifecycle import ManagedNode
from modular_vtol_allocator.ros.loop_rate import LoopRate
from modular_vtol_allocator.ros.node_main import REALTIME_PRIORITY_PARAMETER, run_node, thread_scheduling
from modular_vtol_allocator.ros.parameters import COUNT, POSITIVE, ParameterSpec, closed
from modular_vtol_model.model.config import load_vehicle

NODE_NAME = 'mavlink_bridge'
#: Bridge report levels -> diagnostics level names.
_LEVEL_NAMES = {OK: 'ok', WARN: 'warn', ERROR: 'error'}
_DEFAULT_LIMITS = TelemetryLimits()

#: MAVLink system and component ids a sender may use.
MAVLINK_ID = closed(1, 255)

#: The node's parameters (config/params/mavlink_bridge.yaml); all are read at configure only.
PARAMETERS = tuple(
    ParameterSpec(name, default, description, bounds, read_only=True)
    for name, default, description, bounds in (
        ('output_map_file', '', 'path of the actuator -> autopilot output map YAML (required)', None),
        ('vehicle_file', '', 'path of the vehicle YAML; optional: the map must then cover its modules', None),
        ('link_urls', [''], "overrides 'LINK=URL' of the output map's link URLs; [''] = none", None),
        ('source_system', 255, 'MAVLink system id of the bridge', MAVLINK_ID),
        ('source_component', 191, 'MAVLink component id of the bridge', MAVLINK_ID),
        ('heartbeat_period', 1.0, 'period of the heartbeat sent to each autopilot (s)', POSITIVE),
        ('link_timeout', 3.0, 'time without an autopilot heartbeat before the link is down: failsafe (s)', POSITIVE),
        ('ack_timeout', 0.25, 'time before a COMMAND_LONG without COMMAND_ACK is sent again (s)', POSITIVE),
        ('max_retries', 3, 'resends of a COMMAND_LONG before giving up (count)', COUNT),
        (
            'telemetry_rates',
            [f'{k}={v:g}' for k, v in DEFAULT_TELEMETRY_RATES.items()],
            "telemetry asked for, 'MESSAGE=RATE' (Hz, > 0)",
            None,
        ),
        ('command_timeout', 0.2, 'age of module_commands after which they are stale: failsafe outputs (s)', POSITIVE),
        ('max_output_rate', 200.0, 'largest output message rate per link (Hz)', POSITIVE),
        ('failsafe_repeat_period', 0.5, 'period of the repeated failsafe messages (s)', POSITIVE),
        ('allow_arming', False, 'the bridge may arm the autopilot (never unless true)', None),
        ('odometry_link', '', "link whose state estimate is published on odom ('' = the first)", None),
        (
            'max_position',
            _DEFAULT_LIMITS.max_position,
            'largest plausible distance from the local origin (m)',
            POSITIVE,
        ),
        ('max_speed', _DEFAULT_LIMITS.max_speed, 'largest plausible speed (m/s)', POSITIVE),
        ('max_angular_rate', _DEFAULT_LIMITS.max_angular_rate, 'largest plausible angular rate (rad/s)', POSITIVE),
        ('loop_rate', 100.0, 'rate of receiving, heartbeats and failsafe checks (Hz)', POSITIVE),
        ('diagnostics_period', 1.0, 'period of /diagnostics (s)', POSITIVE),
        ('world_frame', rm.WORLD_FRAME, "frame id of odom: ENU (REP-103), or with '_ned'", None),
        ('body_frame', rm.BODY_FRAME, "child frame id of odom: FLU (REP-103), or with '_frd'", None),
    )
) + (REALTIME_PRIORITY_PARAMETER,)


class MavlinkBridgeNode(ManagedNode):
    """See the module docstring."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__(NODE_NAME, PARAMETERS, **node_options)
        self.bridge: MavlinkBridge | None = None

    def configure(self) -> None:
        """Load and check the output map, the vehicle and the settings; open the links
        (a port in use refuses), sending nothing."""
        value = self.parameter_values.__getitem__
        map_file = value('output_map_file')
        if not map_file:
            raise ValueError('parameter output_map_file is required')
        vehicle_file = value('vehicle_file')
        n_modules = len(load_vehicle(vehicle_file).positions) if vehicle_file else None
        output_map = load_output_map(map_file, n_modules)
        self.output_map = output_map.with_urls(_pairs(value('link_urls'), 'link_urls'))
        rates = {name: float(rate) for name, rate in _pairs(value('telemetry_rates'), 'telemetry_rates').items()}
        self.link_settings = LinkSettings(
            source_system=int(value('source_system')),
            source_component=int(value('source_component')),
            heartbeat_period=float(value('heartbeat_period')),
            link_timeout=float(value('link_timeout')),
            ack_timeout=float(value('ack_timeout')),
            max_retries=int(value('max_retries')),
            telemetry_rates=rates,
        )
        self.settings = BridgeSettings(
            command_timeout=float(value('command_timeout')),
            max_output_rate=float(value('max_output_rate')),
            failsafe_repeat_period=float(value('failsafe_repeat_period')),
            allow_arming=bool(value('allow_arming')),
            odometry_link=value('odometry_link'),
            telemetry_limits=TelemetryLimits(
                max_position=float(value('max_position')),
                max_speed=float(value('max_speed')),
                max_angular_rate=float(value('max_angular_rate')),
            ),
        )
        loop_rate = float(value('loop_rate'))
        diagnostics_period = float(value('diagnostics_period'))
        if loop_rate <= 0 or diagnostics_period <= 0:
            raise ValueError('loop_rate and diagnostics_period must be > 0')
        self.world_frame = value('world_frame')
        self.body_frame = value('body_frame')
        self.n_modules = self.output_map.n_modules
        self.bridge = MavlinkBridge(self.output_map, self.settings, self.link_settings)
        self._outputs: dict[tuple[int, int], float] = {}
        self.loop_rate = LoopRate(loop_rate)
        self.guard = CallbackGuard.for_node(self)

        qos = QoSProfile(depth=10)
        self.odom_pub = self.output_publisher(Odometry, 'odom', qos)
        self.feedback_pub = self.output_publisher(Float64MultiArray, 'actuator_feedback', qos)
        self.outputs_pub = self.output_publisher(Float64MultiArray, 'module_outputs', qos)
        self.diag_pub = self.diagnostics_publisher(qos)
        self.subscription(Float64MultiArray, 'module_commands', self.guard.wrap(self._on_commands), qos)
        self.timer(1.0 / loop_rate, self.guard.wrap(self._step))
        self.timer(diagnostics_period, self.guard.wrap(self._publish_diagnostics), while_inactive=True)
        for spec in self.output_map.links:
            self.get_logger().info(f'link {spec.name}: {spec.url} ({spec.backend.value}, target {spec.target_system})')

    def activate(self) -> None:
        """Start the MAVLink traffic (links reopened after a deactivate)."""
        if self.bridge is None:
            self.bridge = MavlinkBridge(self.output_map, self.settings, self.link_settings)
        self.loop_rate.reset()

    def deactivate(self) -> None:
        """Failsafe on every driven link, then close the links: the autopilot is
        commanded by nobody and its own failsafe acts."""
        self._stop_links('deactivated')

    def _stop_links(self, why: str) -> None:
        if self.bridge is None:
            return
        told = self.bridge.shutdown()
        self.bridge = None
        if told:
            # Not the node's logger: its /rosout publisher is gone once the context is.
            rclpy.logging.get_logger(NODE_NAME).info(f"{why}: failsafe sent on link(s) {', '.join(told)}")

    def _on_commands(self, msg: Float64MultiArray) -> None:
        bridge = self.bridge
        if bridge is None:  # links closed by a deactivate in progress
            return
        try:
            commands = rm.module_commands_from_msg(msg, self.n_modules)
        except rm.MessageError as exc:
            bridge.reject(str(exc))
            self.get_logger().warn(f'module_commands rejected: {exc}', throttle_duration_sec=1.0)
            return
        if not bridge.submit(commands):
            self.get_logger().warn(bridge.last_command_error, throttle_duration_sec=1.0)

    def _step(self) -> None:
        bridge = self.bridge
        if bridge is None:
            return
        result = bridge.step()
        self.loop_rate.tick(self._now())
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
        msg.layout.dim = [
            MultiArrayDimension(
                label=f'{feedback.link}:{feedback.kind}:{feedback.first_output}', size=len(values), stride=len(values)
            )
        ]
        msg.data = values
        self.feedback_pub.publish(msg)
        self._outputs.update({k: v for k, v in feedback.actuators.items() if np.isfinite(v)})
        if len(self._outputs) == self.n_modules * len(ACTUATORS):
            outputs = np.array([[self._outputs[(i, k)] for k in range(len(ACTUATORS))] for i in range(self.n_modules)])
            self.outputs_pub.publish(rm.module_commands_to_msg(outputs))

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _publish_diagnostics(self) -> None:
        reports = [] if self.bridge is None else self.bridge.reports()
        statuses = [
            make_status(
                f'{NODE_NAME}: {report.name}',
                _LEVEL_NAMES[report.level],
                report.message,
                dict(report.values),
                hardware_id=NODE_NAME,
            )
            for report in reports
        ]
        now = self._now()
        slow = self.loop_rate.shortfall(now)
        if self.guard.recent():
            level, message = 'error', f'callback failed: {self.guard.last_failure}'
        elif not self.is_active:
            level, message = 'ok', 'inactive: nothing sent to the autopilots'
        elif slow:
            level, message = 'warn', f'MAVLink {slow} (loop_rate)'
        else:
            level, message = 'ok', 'running'
        values = {
            **self.lifecycle_values(),
            'scheduling': thread_scheduling(),
            **self.loop_rate.status_values(now),
            **self.guard.status_values(),
        }
        statuses.append(make_status(f'{NODE_NAME}: callbacks', level, message, values, hardware_id=NODE_NAME))
        self.diag_pub.publish(make_array(statuses, self.get_clock().now().to_msg()))

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Close the links the configure opened."""
        self._stop_links('cleaned up')
        return super().on_cleanup(state)

    def destroy_node(self) -> None:
        """Failsafe on every driven link, then close them (the node's stop path)."""
        self._stop_links('stopping')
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
