"""``controller_node``: pose setpoint + odometry -> desired body wrench (the core is
:mod:`modular_vtol_allocator.control.controller`).

Subscribes ``odom`` (nav_msgs/Odometry), ``pose_setpoint`` (geometry_msgs/PoseStamped),
``achieved_wrench`` (the allocator's answer, for anti-windup) and ``formation_update``
(:mod:`.formation`: the controller of the new formation, its mass and inertia, is built
off the control path and takes over at the next odometry, the integral carried over); publishes
``wrench_setpoint`` (WrenchStamped in ``base_link``, FLU per REP-103) once per odometry
message, at most ``rate`` Hz, stamped with the odometry's time. Until a pose setpoint
arrives it holds the first position it saw, level. Invalid messages are rejected,
counted and reported on ``/diagnostics``; the last good wrench is never replaced by NaN:
an odometry message whose control step gives a non-finite wrench (finite but huge
values that overflow) is rejected too and leaves the integral as it was. Every callback
runs behind a :class:`.callback_guard.CallbackGuard` (an exception is counted, the node
keeps running, diagnostics say ERROR while it is recent).

A managed node (:mod:`.lifecycle`): configure loads the vehicle and builds the
controller, activate starts it from the next odometry (holding that position until a
pose setpoint arrives), deactivate stops ``wrench_setpoint``; diagnostics report the
control rate against ``rate``. ``autostart: true`` configures and activates at start-up.
``executor`` (read-only): ``single`` (the default) or ``events`` (the EventsExecutor, lower
latency: for 1 kHz odometry), as for the allocator (:func:`.node_main.spin_on_its_executor`).
The default leaves the CPU to the estimators of a lockstep graph on a small machine:
with ``events`` the loop ran up to 30 % faster on 2 cores and the failure detector fell
behind it in simulated time (``modular-vtol demo --scenario reconfigure``).
``realtime_priority`` (read-only; 0, the default: the normal scheduler; 1-99: SCHED_FIFO)
as for the allocator; the scheduler in use is ``scheduling`` on diagnostics.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry

from modular_vtol_allocator.control.controller import (
    DEFAULT_GAINS,
    PoseController,
    PoseSetpoint,
    flatten_parameters,
    gains_from_parameters,
    gains_to_parameters,
    select_mode,
)
from modular_vtol_allocator.reconfiguration.replanner import Plan
from modular_vtol_allocator.ros import messages as rm
from modular_vtol_allocator.ros.callback_guard import CallbackGuard
from modular_vtol_allocator.ros.diagnostics import make_array, make_status
from modular_vtol_allocator.ros.formation import FormationFollower
from modular_vtol_allocator.ros.lifecycle import ManagedNode
from modular_vtol_allocator.ros.loop_rate import LoopRate
from modular_vtol_allocator.ros.node_main import (
    EXECUTOR_PARAMETER,
    PUBLISHER_DEPTH,
    REALTIME_PRIORITY_PARAMETER,
    check_executor,
    run_node,
    spin_on_its_executor,
    thread_scheduling,
)
from modular_vtol_allocator.ros.parameters import POSITIVE, ParameterSpec, Range
from modular_vtol_model.model.config import load_vehicle
from modular_vtol_model.model.reconfiguration import FlightFormation

#: |achieved - requested| (N or N m) above which the allocator is taken as saturated. The
#: allocator is exact to 1e-6 when the wrench is attainable; 1e-4 leaves margin for the
#: float round trip through the messages.
SATURATION_TOLERANCE = 1e-4

#: How many recent setpoints are kept to match the allocator's answers by stamp.
SENT_HISTORY = 64

#: Seconds between two diagnostics messages.
DIAGNOSTICS_PERIOD = 1.0


def _flat_gain_defaults() -> dict[str, object]:
    """The gain parameters with their defaults, under the dotted names rclpy uses."""
    return flatten_parameters(next(iter(gains_to_parameters(DEFAULT_GAINS).values()))['ros__parameters'])


#: What each gain parameter is, with its unit (config/params/controller.yaml), and its range.
_GAIN_DESCRIPTIONS: dict[str, tuple[str, Range | None]] = {
    'rate': ('controller rate (Hz)', POSITIVE),
    'mode': ('control mode: auto (fa if rank B_FA = 6, else vt), fa or vt', None),
    'position.kp': ('position gains, world NED x, y, z (1/s^2), each >= 0', None),
    'position.ki': ('position integral gains, world NED x, y, z (1/s^3), each >= 0', None),
    'position.kd': ('velocity gains, world NED x, y, z (1/s), each >= 0', None),
    'position.integral_limit': ('bound on ki * integral per axis (m/s^2), each >= 0', None),
    'attitude.kp': ('attitude gains, body FRD axes (1/s^2), each >= 0', None),
    'attitude.kd': ('angular rate gains, body FRD axes (1/s), each >= 0', None),
    'max_tilt': (
        'largest tilt commanded in vt mode (rad), in (0, pi/2)',
        Range(math.ulp(0.0), math.nextafter(math.pi / 2, 0.0), 'in (0, pi/2)'),
    ),
}

#: The node's parameters; all are read at configure only, so all are read-only.
PARAMETERS = (
    ParameterSpec('vehicle_file', '', 'path of the vehicle YAML file (required)', read_only=True),
    ParameterSpec(
        'world_frame',
        rm.WORLD_FRAME,
        "frame id of odom and pose_setpoint: ENU (REP-103), or with '_ned'",
        read_only=True,
    ),
    ParameterSpec(
        'body_frame', rm.BODY_FRAME, "frame id of the wrenches: FLU (REP-103), or with '_frd'", read_only=True
    ),
    replace(EXECUTOR_PARAMETER, default='single'),
    REALTIME_PRIORITY_PARAMETER,
    *(
        ParameterSpec(name, default, _GAIN_DESCRIPTIONS[name][0], _GAIN_DESCRIPTIONS[name][1], read_only=True)
        for name, default in _flat_gain_defaults().items()
    ),
)


class ControllerNode(ManagedNode):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        """``kwargs`` go to rclpy's Node (e.g. ``context``, ``parameter_overrides`` in-process)."""
        super().__init__('controller_node', PARAMETERS, **kwargs)
        check_executor('controller_node', self.parameter_values['executor'])
        self.rejected = 0
        self.last_rejection = ''
        self.published = 0

    def configure(self) -> None:
        """Load the vehicle, build the controller, make the topics."""
        values = self.parameter_values
        gains = gains_from_parameters({name: values[name] for name in _flat_gain_defaults()}, 'parameters')
        self.vehicle = load_vehicle(values['vehicle_file'])
        self.mode = select_mode(self.vehicle, gains.mode)
        self.controller = PoseController(self.vehicle, self.mode, gains)
        self.gains = gains
        self.formation: FormationFollower[PoseController] = FormationFollower(
            self, FlightFormation(self.vehicle), self._build_for, self._swap, self._publish_diagnostics
        )
        self.min_period = 1.0 / gains.rate
        self.world_frame = values['world_frame']
        self.body_frame = values['body_frame']
        self.loop_rate = LoopRate(gains.rate)
        self._reset_tracking()
        self.wrench_pub = self.output_publisher(WrenchStamped, 'wrench_setpoint', PUBLISHER_DEPTH)
        self.diag_pub = self.diagnostics_publisher(PUBLISHER_DEPTH)
        self.guard = CallbackGuard.for_node(self)
        guarded = self.guard.wrap
        self.subscription(Odometry, 'odom', guarded(self._on_odom), 10)
        self.subscription(PoseStamped, 'pose_setpoint', guarded(self._on_setpoint), 10)
        self.subscription(WrenchStamped, 'achieved_wrench', guarded(self._on_achieved), 10)
        self.timer(DIAGNOSTICS_PERIOD, guarded(self._publish_diagnostics), while_inactive=True)
        self.get_logger().info(f'{self.vehicle.name}: mode {self.mode.value}, at most {gains.rate:g} Hz')

    def _build_for(self, formation: FlightFormation) -> PoseController:
        """The controller of ``formation``'s vehicle (mass, inertia; on the replanner's thread)."""
        return PoseController(formation.vehicle, select_mode(formation.vehicle, self.gains.mode), self.gains)

    def _swap(self, plan: Plan[PoseController]) -> None:
        """Control ``plan``'s vehicle from this odometry on, the integral carried over."""
        plan.built.integral = self.controller.integral.copy()
        self.controller = plan.built
        self.vehicle = plan.formation.vehicle
        self.mode = plan.built.mode

    def activate(self) -> None:
        """Start from the first odometry again: hold its position until a pose setpoint arrives."""
        self._reset_tracking()

    def _reset_tracking(self) -> None:
        self.setpoint: PoseSetpoint | None = None
        self.last_time: float | None = None
        self.last_wrench: np.ndarray | None = None
        self.sent: dict[float, np.ndarray] = {}  # recent wrench_setpoint by stamp (s), for anti-windup
        self.saturated = False
        self.controller.reset()
        self.loop_rate.reset()

    def _reject(self, why: str) -> None:
        self.rejected += 1
        self.last_rejection = why
        self.get_logger().warning(f'rejected {why}', throttle_duration_sec=1.0)

    def _on_setpoint(self, msg: PoseStamped) -> None:
        try:
            position, rotation = rm.pose_from_msg(msg, self.world_frame)
        except rm.MessageError as exc:
            self._reject(f'pose_setpoint: {exc}')
            return
        if self.setpoint is None or not np.allclose(position, self.setpoint.position):
            self.controller.reset()
        self.setpoint = PoseSetpoint(position=position, rotation=rotation)

    def _on_achieved(self, msg: WrenchStamped) -> None:
        try:
            achieved = rm.wrench_from_msg(msg, self.body_frame)
        except rm.MessageError as exc:
            self._reject(f'achieved_wrench: {exc}')
            return
        requested = self.sent.get(rm.stamp_to_seconds(msg.header.stamp))
        if requested is not None:  # the allocator's answer to one of our setpoints
            self.saturated = bool(np.max(np.abs(achieved - requested)) > SATURATION_TOLERANCE)

    def _on_odom(self, msg: Odometry) -> None:
        self.formation.poll()
        try:
            state = rm.odometry_from_msg(msg, self.world_frame, self.body_frame)
        except rm.MessageError as exc:
            self._reject(f'odom: {exc}')
            return
        now = rm.stamp_to_seconds(msg.header.stamp)
        if self.setpoint is None:
            self.setpoint = PoseSetpoint.level(state.position)
        if self.last_time is not None and now == self.last_time and self.last_wrench is not None:
            # The same instant again (a sim waiting for the graph): answer it, change nothing.
            self.wrench_pub.publish(rm.wrench_to_msg(self.last_wrench, msg.header.stamp, self.body_frame))
            return
        if self.last_time is not None and now - self.last_time < self.min_period * 0.999:
            if now > self.last_time:
                return  # faster than `rate`: skip this one
            self.controller.reset()  # time went backwards (sim restarted)
        dt = self.min_period if self.last_time is None or now <= self.last_time else now - self.last_time
        integral = self.controller.integral
        try:
            wrench = self.controller.update(
                state.position,
                state.velocity,
                state.rotation,
                state.angular_velocity,
                self.setpoint,
                dt,
                saturated=self.saturated,
            )
            out = rm.wrench_to_msg(wrench, msg.header.stamp, self.body_frame)
        except (ValueError, rm.MessageError) as exc:
            self.controller.integral = integral  # the rejected step leaves no trace
            self._reject(f'control step: {exc}')
            return
        self.last_time = now
        self.last_wrench = wrench
        self.sent[now] = wrench
        if len(self.sent) > SENT_HISTORY:
            del self.sent[next(iter(self.sent))]
        self.wrench_pub.publish(out)
        self.formation.output_made()
        self.published += 1
        self.loop_rate.tick(now)

    def _publish_diagnostics(self) -> None:
        now = self.get_clock().now().nanoseconds * 1e-9
        slow = self.loop_rate.shortfall(now)
        level = 'warn' if self.rejected else 'ok'
        if self.guard.recent():
            level, message = 'error', f'callback failed: {self.guard.last_failure}'
        elif not self.is_active:
            message = 'inactive: outputs stopped'
        elif self.setpoint is None:
            level, message = 'warn', 'waiting for odom'
        elif slow:
            level, message = 'warn', f'control {slow}'
        else:
            message = 'integral frozen (allocator saturated)' if self.saturated else 'tracking'
        values = {
            'mode': self.mode.value,
            'published': str(self.published),
            'saturated': str(self.saturated),
            'rejected_messages': str(self.rejected),
            'last_rejection': self.last_rejection,
            **self.lifecycle_values(),
            'scheduling': thread_scheduling(),
            **self.loop_rate.status_values(now),
            **self.formation.status_values(),
            **{k: str(v) for k, v in self.guard.status_values().items()},
        }
        status = make_status(f'{self.get_name()}: pose control', level, message, values, hardware_id=self.vehicle.name)
        self.diag_pub.publish(make_array([status], self.get_clock().now().to_msg()))


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run modular_vtol_allocator controller_node --ros-args --params-file FILE``."""
    return run_node(ControllerNode, 'controller_node', args, spin=spin_on_its_executor)


if __name__ == '__main__':
    raise SystemExit(main())
