"""``mavlink_vehicle``: serve the simulated vehicle's ``odom`` as a MAVLink vehicle.

Subscribes ``odom`` (nav_msgs/Odometry; REP-103 ENU ``odom`` / FLU ``base_link``, or
``_ned``/``_frd`` frame ids) and serves it through
:class:`~modular_vtol_sim.plant.mavlink_vehicle.VehicleEndpoint` (HEARTBEAT, SYS_STATUS,
ATTITUDE_QUATERNION, ATTITUDE, LOCAL_POSITION_NED, ODOMETRY) so a ground station, MAVProxy
or MAVSDK can watch the simulated flight. Only its ground station (``gcs_system_id``, or
the first that speaks) is obeyed; streams stop once ``odom`` is older than
``state_timeout``. Publishes ``/diagnostics`` every ``diagnostics_period``: ERROR while a
callback failed recently (:class:`CallbackGuard`), WARN while odom is stale or after a
rejected one. Parameters: ``config/params/mavlink_vehicle.yaml``.
"""

from __future__ import annotations

import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile

from modular_vtol_allocator.mavlink.transport import LinkError
from modular_vtol_allocator.ros import messages as rm
from modular_vtol_allocator.ros.callback_guard import CallbackGuard
from modular_vtol_allocator.ros.diagnostics import make_array, make_status
from modular_vtol_allocator.ros.node_main import run_node
from modular_vtol_allocator.ros.parameters import POSITIVE, ParameterSpec, closed, declare
from modular_vtol_sim.plant.mavlink_vehicle import (
    DEFAULT_REQUEST_BUDGET,
    DEFAULT_STATE_TIMEOUT,
    DEFAULT_URL,
    VehicleEndpoint,
)

NODE_NAME = 'mavlink_vehicle'

#: The node's parameters (config/params/mavlink_vehicle.yaml); all are read at start-up only.
PARAMETERS = tuple(
    ParameterSpec(name, default, description, bounds, read_only=True)
    for name, default, description, bounds in (
        ('url', DEFAULT_URL, 'MAVLink endpoint, udpout:HOST:PORT (the ground station) or udpin:HOST:PORT', None),
        ('system_id', 1, 'MAVLink system id of the simulated vehicle', closed(1, 255)),
        ('gcs_system_id', 0, 'system id of the ground station obeyed; 0 = the first that speaks', closed(0, 255)),
        ('state_rate', 30.0, 'rate of the attitude, position and odometry streams (Hz)', POSITIVE),
        ('state_timeout', DEFAULT_STATE_TIMEOUT, 'age of odom after which the state streams stop (s)', POSITIVE),
        (
            'request_message_budget',
            DEFAULT_REQUEST_BUDGET,
            'MAV_CMD_REQUEST_MESSAGE answered per second (1/s)',
            POSITIVE,
        ),
        ('loop_rate', 100.0, 'rate of receiving and sending (Hz)', POSITIVE),
        ('diagnostics_period', 1.0, 'period of /diagnostics (s)', POSITIVE),
        ('world_frame', rm.WORLD_FRAME, "frame id odom is read in: ENU (REP-103), or with '_ned'", None),
        ('body_frame', rm.BODY_FRAME, "child frame id odom is read in: FLU (REP-103), or with '_frd'", None),
    )
)


class MavlinkVehicleNode(Node):
    """See the module docstring."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__(NODE_NAME, **node_options)
        values = declare(self, PARAMETERS)
        value = values.__getitem__
        system_id = int(value('system_id'))
        state_rate, loop_rate = float(value('state_rate')), float(value('loop_rate'))
        if not 1 <= system_id <= 255 or state_rate <= 0 or loop_rate <= 0 or value('diagnostics_period') <= 0:
            raise ValueError('system_id must be in [1, 255]; state_rate, loop_rate, diagnostics_period > 0')
        self.world_frame, self.body_frame = value('world_frame'), value('body_frame')
        self.endpoint = VehicleEndpoint(
            value('url'),
            system_id=system_id,
            state_rate=state_rate,
            gcs_system_id=int(value('gcs_system_id')),
            state_timeout=float(value('state_timeout')),
            request_budget=float(value('request_message_budget')),
        )
        self.last_error = ''
        self.guard = CallbackGuard.for_node(self)
        qos = QoSProfile(depth=10)
        self.create_subscription(Odometry, 'odom', self.guard.wrap(self._on_odom), qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', qos)
        self.create_timer(1.0 / loop_rate, self.guard.wrap(self.endpoint.service))
        self.create_timer(float(value('diagnostics_period')), self.guard.wrap(self._publish_diagnostics))
        self.get_logger().info(f'serving odom as MAVLink system {system_id} on {value("url")}')

    def _on_odom(self, msg: Odometry) -> None:
        try:
            state = rm.odometry_from_msg(msg, self.world_frame, self.body_frame)
        except rm.MessageError as exc:
            self.endpoint.counters.rejected_states += 1
            self.last_error = str(exc)
            self.get_logger().warn(f'odom rejected: {exc}', throttle_duration_sec=1.0)
            return
        self.endpoint.update_state(state)

    def _publish_diagnostics(self) -> None:
        endpoint = self.endpoint
        counters = endpoint.counters
        if self.guard.recent():
            level, message = 'error', f'callback failed: {self.guard.last_failure}'
        elif not endpoint.fresh(time.monotonic()):  # the endpoint's clock
            level, message = 'warn', f'no odom for {endpoint.state_timeout:g} s: state streams stopped'
        elif counters.rejected_states:
            level, message = 'warn', 'odom rejected'
        else:
            level, message = 'ok', 'serving'
        ground_station = (
            '-'
            if endpoint.ground_station is None
            else f'system {endpoint.ground_station[1]} at {endpoint.ground_station[0]}'
        )
        values: dict[str, Any] = dict(vars(counters))
        values.update(
            {
                'armed': endpoint.armed,
                'ground station': ground_station,
                'ground station components': sorted(endpoint.ground_stations),
                'last error': self.last_error or '-',
                **self.guard.status_values(),
            }
        )
        status = make_status(f'{NODE_NAME}: endpoint', level, message, values, hardware_id=NODE_NAME)
        self.diag_pub.publish(make_array([status], self.get_clock().now().to_msg()))

    def destroy_node(self) -> None:
        self.endpoint.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run modular_vtol_sim mavlink_vehicle --ros-args --params-file FILE``."""
    return run_node(MavlinkVehicleNode, NODE_NAME, args, configuration_errors=(LinkError,))


if __name__ == '__main__':
    raise SystemExit(main())
