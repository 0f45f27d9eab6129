"""``allocator_node``: wrench setpoints in, module commands out (FA-/VT-CCAP, eqs. 10-11).

Topics (relative names, so they follow the node's namespace):

- sub ``wrench_setpoint`` (geometry_msgs/WrenchStamped): frame ``body_frame`` (FLU,
  REP-103) or ``body_frame + '_frd'``; any other frame, NaN or Inf is rejected.
- pub ``module_commands`` (std_msgs/Float64MultiArray): N x [thrust (N), vane_x,
  vane_y, vane_z (rad)], layout dims ``modules`` / ``thrust,vane_x,vane_y,vane_z``
  (what ros2_control's forward_command_controller takes).
- pub ``achieved_wrench`` (geometry_msgs/WrenchStamped) in the frame of the setpoint,
  stamped with the setpoint's stamp (the watchdog's output: the time it is made).
- sub ``formation_update`` (std_msgs/String, :mod:`.formation`): the formation changes in
  flight (modules, payload, failed fans, stuck actuators); the new allocator (its box
  and hover thrust follow the new mass, eq. 21) is built off the control path and
  swapped in at the start of a cycle; a refused update changes nothing.
- pub ``/diagnostics`` (diagnostic_msgs/DiagnosticArray): status, residual, solve time,
  active limits, rejected messages, watchdog, the formation version and the latency from
  an update to the first command on it; every ``diagnostics_period`` and at that first
  command.

Parameters (``config/params/allocator.yaml``; all but ``vehicle_file``, ``executor`` and
``realtime_priority`` may change at run time, each change is validated by building a new allocator first):
``vehicle_file``, ``mode`` (fa|vt), ``body_frame``, ``priorities`` (string list, e.g.
``['tx,ty,tz', 'fx,fy', 'fz']``; vt mode drops fx, fy), ``wrench_weights`` (6), ``input_weights`` (4),
``preferred_input`` (4; T = 0 means T_hov), ``thrust_rate_limit`` (N/s, 0 = none),
``vane_rate_limit`` (rad/s, 0 = none), ``failed_modules`` (int list, ``[-1]`` = none;
failed modules hold their last command), ``setpoint_timeout`` (s, > 0), ``failsafe_hold``
(s, >= 0), ``max_setpoint_scale`` (> 0), ``max_solve_time`` (s, > 0: the time budget of
one allocation, default 0.4 ms; a cut-short answer is feasible and counted on
diagnostics), ``expected_rate`` (Hz, the setpoint rate diagnostics check the loop
against; 0 = none), ``watchdog_period`` (s), ``diagnostics_period`` (s), ``executor``
(``events``: rclpy's EventsExecutor, the default, lowest latency; ``single``:
SingleThreadedExecutor, the fallback), ``realtime_priority`` (0, the default: the normal
scheduler; 1-99: every thread under SCHED_FIFO at that priority, so a busy machine does
not delay the control loop or its re-plans, see :func:`.node_main.use_realtime_priority`;
the scheduler in use is ``scheduling`` on diagnostics), ``autostart`` (see below).

A managed node (:mod:`.lifecycle`): configure loads the vehicle and builds the
allocator (a bad vehicle file or parameter refuses it), activate starts the output in
the waiting state below, deactivate stops it (nothing more is published on
``module_commands`` or ``achieved_wrench``; diagnostics go on, saying inactive).
``autostart: true`` configures and activates at start-up.

Output failsafe (the watchdog, every ``watchdog_period``):

- before the first valid setpoint nothing is published on ``module_commands`` or
  ``achieved_wrench``; diagnostics say the node is waiting (WARN);
- after ``setpoint_timeout`` (default 0.1 s) without a valid setpoint the node publishes
  the allocation of the hover wrench (eq. 21, no disturbance) every ``watchdog_period``,
  for at most ``failsafe_hold`` (default 0.5 s), and reports WARN;
- then it publishes nothing and reports ERROR ("output stopped, downstream failsafe
  expected"): a controller that died must not leave the vehicle commanded by this
  node, so the stale-command failsafe of the autopilot bridge downstream takes over.
  ``failsafe_hold: 0`` stops right at the timeout. The next valid setpoint restarts
  the output.

Plausibility: a setpoint whose force or torque is more than ``max_setpoint_scale``
(default 10) times the largest attainable force or torque magnitude
(:meth:`.Allocator.attainable_magnitude_bounds`) is rejected as implausible, not
allocated: no controller asks for that in earnest.

Rejected setpoints (NaN, Inf, unknown frame, implausible) are counted, the reason is
logged (at most once a second) and shown on diagnostics; they leave the last good
output in place and do not count as a valid setpoint for the failsafe. The
subscription keeps every message (:data:`SETPOINT_QOS`), so a burst is counted
message by message rather than dropped by the middleware; messages the middleware
reports lost (rclpy's ``message_lost`` event) are counted as ``setpoints_lost`` on
diagnostics. Every callback runs behind a
:class:`.callback_guard.CallbackGuard`: an exception is counted and reported (ERROR
while recent), the node keeps running. Nothing non-finite is ever published.

Run: ``ros2 run modular_vtol_allocator allocator_node --ros-args --params-file
config/params/allocator.yaml`` or ``python -m modular_vtol_allocator.ros.allocator_node``.
"""

from __future__ import annotations

import gc
import math
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

from modular_vtol_allocator.allocation.allocator import DEFAULT_MAX_SOLVE_TIME, AllocationResult, Allocator
from modular_vtol_allocator.allocation.priorities import (
    ALLOCATED_COMPONENTS,
    COMPONENT_NAMES,
    DEFAULT_LEVELS,
    AllocationMode,
    parse_mode,
)
from modular_vtol_allocator.allocation.rate_limits import RateLimits
from modular_vtol_allocator.reconfiguration.replanner import Plan, declare_failures
from modular_vtol_allocator.ros.callback_guard import CallbackGuard
from modular_vtol_allocator.ros.diagnostics import make_array, make_status
from modular_vtol_allocator.ros.formation import FormationFollower
from modular_vtol_allocator.ros.lifecycle import ManagedNode
from modular_vtol_allocator.ros.loop_rate import LoopRate
from modular_vtol_allocator.ros.messages import (
    BODY_FRAME,
    MessageError,
    module_commands_to_msg,
    wrench_from_msg,
    wrench_to_msg,
)
from modular_vtol_allocator.ros.node_main import (
    EXECUTOR_PARAMETER,
    PUBLISHER_DEPTH,
    REALTIME_PRIORITY_PARAMETER,
    check_executor,
    run_node,
    spin_on_its_executor,
    thread_scheduling,
)
from modular_vtol_allocator.ros.parameters import NON_NEGATIVE, POSITIVE, ParameterSpec
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.config import load_vehicle
from modular_vtol_model.model.reconfiguration import FlightFormation
from modular_vtol_model.model.vehicle import Vehicle

NODE_NAME = 'allocator_node'

#: ROS parameter arrays cannot be empty in a YAML file: ``failed_modules: [-1]`` means none.
NO_MODULE = -1

#: QoS of the ``wrench_setpoint`` subscription: reliable, keep all. With keep-last 10 a
#: 10 kHz burst of 6001 setpoints reached the callback as 402, and with keep-last 10000
#: as 5083 (Fast DDS caps a history at 5000 samples by default): the reader overwrote
#: the rest silently. Keeping all, a reader that falls behind refuses new samples
#: instead, the reliable writer sends them again later, and a sample the writer itself
#: had to drop is a gap the middleware reports as lost (``message_lost``). A backlog
#: drains at the node's rate: a rejection costs tens of microseconds.
SETPOINT_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)

#: Parameters that must be finite and > 0, and those that must be finite and >= 0.
POSITIVE_PARAMETERS = (
    'setpoint_timeout',
    'watchdog_period',
    'diagnostics_period',
    'max_setpoint_scale',
    'max_solve_time',
)
NON_NEGATIVE_PARAMETERS = ('thrust_rate_limit', 'vane_rate_limit', 'failsafe_hold')

#: The node's parameters (see the module docstring): default, unit, range, read-only.
PARAMETERS = (
    ParameterSpec('vehicle_file', '', 'path of the vehicle YAML file (required), read at start-up', read_only=True),
    ParameterSpec('mode', 'fa', 'allocation mode: fa (6-D wrench, eq. 10) or vt (thrust and torques, eq. 11)'),
    ParameterSpec('body_frame', BODY_FRAME, "frame id of the setpoints: FLU (REP-103), or the same with '_frd'"),
    ParameterSpec(
        'priorities',
        [','.join(level) for level in DEFAULT_LEVELS[parse_mode('fa')]],
        "wrench components by level, most important first, e.g. ['tx,ty,tz', 'fx,fy', 'fz'] (vt drops fx, fy)",
    ),
    ParameterSpec('wrench_weights', [1.0] * 6, 'W_v, 6 weights [fx, fy, fz, tx, ty, tz] inside a level (1/N, 1/(N m))'),
    ParameterSpec('input_weights', [0.0] * 4, 'W_u, 4 weights [T, ax, ay, az] (1/N, 1/rad); all 0: 1/range'),
    ParameterSpec('preferred_input', [0.0] * 4, 'u_pref [T (N), ax, ay, az (rad)]; T = 0 means the hover thrust'),
    ParameterSpec('thrust_rate_limit', 0.0, 'largest thrust change per module (N/s); 0 = none', NON_NEGATIVE),
    ParameterSpec('vane_rate_limit', 0.0, 'largest vane angle change (rad/s); 0 = none', NON_NEGATIVE),
    ParameterSpec(
        'failed_modules', [NO_MODULE], 'indices of failed modules, which hold their last command; [-1] = none'
    ),
    ParameterSpec('setpoint_timeout', 0.1, 'time without a valid setpoint before the hover failsafe (s)', POSITIVE),
    ParameterSpec(
        'failsafe_hold',
        0.5,
        'time the hover failsafe lasts before the output stops (s); 0 = stop at once',
        NON_NEGATIVE,
    ),
    ParameterSpec(
        'max_setpoint_scale',
        10.0,
        'setpoints with |f| or |tau| above this multiple of the attainable maximum are rejected (1)',
        POSITIVE,
    ),
    ParameterSpec('max_solve_time', DEFAULT_MAX_SOLVE_TIME, 'time budget of one allocation (s)', POSITIVE),
    ParameterSpec(
        'expected_rate',
        200.0,
        'rate the setpoints should arrive at (Hz; the controller rate), checked on diagnostics; 0 = none',
        NON_NEGATIVE,
    ),
    ParameterSpec('watchdog_period', 0.01, 'period of the output failsafe check (s)', POSITIVE),
    ParameterSpec('diagnostics_period', 0.5, 'period of /diagnostics (s)', POSITIVE),
    EXECUTOR_PARAMETER,
    REALTIME_PRIORITY_PARAMETER,
)

#: Parameter defaults by name.
DEFAULTS: dict[str, Any] = {spec.name: spec.default for spec in PARAMETERS}

#: Parameters fixed at start-up.
READ_ONLY = tuple(spec.name for spec in PARAMETERS if spec.read_only)


def build_allocator(
    vehicle: Vehicle,
    values: dict[str, Any],
    formation: FlightFormation | None = None,
    previous: Allocator | None = None,
) -> Allocator:
    """The allocator the parameter ``values`` describe for ``vehicle``, with the failures of
    ``formation`` (the vehicle's own, none, by default) and the ``failed_modules``
    parameter, warm-started from ``previous`` when it has as many modules; raises
    ModelError if the values are invalid."""
    input_weights = list(values['input_weights'])
    preferred = [float(v) for v in values['preferred_input']]
    if len(preferred) != 4:
        raise ModelError(f'preferred_input must be 4 numbers [T, ax, ay, az], got {preferred}')
    if preferred[0] == 0.0:
        preferred[0] = vehicle.hover_thrust
    for name in POSITIVE_PARAMETERS + NON_NEGATIVE_PARAMETERS:
        value = float(values[name])
        positive = name in POSITIVE_PARAMETERS
        if not (math.isfinite(value) and (value > 0 if positive else value >= 0)):
            raise ModelError(f'{name} must be finite and {">" if positive else ">="} 0, got {value}')
    limits = RateLimits(
        thrust=float(values['thrust_rate_limit']) or None,
        vane=float(values['vane_rate_limit']) or None,
    )
    mode = parse_mode(values['mode'])
    assigned = {COMPONENT_NAMES[i] for i in ALLOCATED_COMPONENTS[mode]}
    levels = [[c.strip() for c in level.split(',') if c.strip()] for level in values['priorities']]
    if mode is AllocationMode.VT:  # one priorities list serves both modes: vt drops fx, fy
        levels = [[c for c in level if c.lower() in assigned] for level in levels]
        levels = [level for level in levels if level]
    allocator = Allocator(
        vehicle,
        mode,
        priorities=levels,
        wrench_weights=values['wrench_weights'],
        input_weights=None if not any(input_weights) else input_weights,
        preferred=preferred,
        rate_limits=limits,
        max_solve_time=float(values['max_solve_time']),
    )
    if previous is not None and previous.n_modules == allocator.n_modules:
        allocator.reset(previous.last_commands())
    declare_failures(allocator, formation or FlightFormation(vehicle), held=failed_modules(values))
    return allocator


def failed_modules(values: dict[str, Any]) -> list[int]:
    """The ``failed_modules`` parameter without the :data:`NO_MODULE` placeholder."""
    return [int(i) for i in values['failed_modules'] if int(i) != NO_MODULE]


def implausibility(wrench: np.ndarray | Sequence[float], force_limit: float, torque_limit: float) -> str:
    """Why a finite body wrench (6,) FRD (N, N m) is implausible (its force or torque
    magnitude above the limit), or '' if it is not. Compares the largest component first,
    so a wrench near the largest float does not overflow the norm. Plain floats: this runs
    once per setpoint, and six numbers cost less in Python than in numpy calls."""
    values = wrench.tolist() if isinstance(wrench, np.ndarray) else [float(v) for v in wrench]
    for name, (x, y, z), limit, unit in (
        ('force', values[:3], force_limit, 'N'),
        ('torque', values[3:], torque_limit, 'N m'),
    ):
        largest = max(abs(x), abs(y), abs(z))
        # |part| >= its largest component: that one alone decides while the norm could overflow
        magnitude = largest if largest > limit else math.hypot(x, y, z)
        if magnitude > limit:
            return (
                f'implausible {name}: |{name}| >= {magnitude:.3g} {unit}, above {limit:.3g} {unit} (max_setpoint_scale)'
            )
    return ''


class AllocatorNode(ManagedNode):
    """The ROS shell around :class:`~modular_vtol_allocator.allocation.allocator.Allocator`,
    a managed node (:mod:`.lifecycle`): configure loads the vehicle and builds the
    allocator, activate starts the output and its failsafe watchdog."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, PARAMETERS, **kwargs)
        self._values: dict[str, Any] = {name: self.parameter_values[name] for name in DEFAULTS}
        check_executor(NODE_NAME, self._values['executor'])
        self._node_clock = self.get_clock()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._lost = 0
        self._rejected = 0
        self._implausible = 0
        self._last_rejection = ''
        self._timeouts = 0
        self._cut_short = 0
        self._reset_output()

    def configure(self) -> None:
        """Load the vehicle, build the allocator, make the topics and timers."""
        path = self._values['vehicle_file']
        if not path:
            raise ModelError(f'{NODE_NAME}: parameter vehicle_file is required')
        self.vehicle = load_vehicle(path)
        self.allocator = build_allocator(self.vehicle, self._values)
        #: (N, N m) the largest attainable force and torque magnitudes, every module working.
        self._attainable_bounds = self.allocator.attainable_magnitude_bounds()
        self._use_values()
        self._formation: FormationFollower[tuple[Allocator, tuple[float, float]]] = FormationFollower(
            self, FlightFormation(self.vehicle), self._build_for, self._swap, self.publish_diagnostics
        )
        self._commands_pub = self.output_publisher(Float64MultiArray, 'module_commands', PUBLISHER_DEPTH)
        self._commands_msg = Float64MultiArray()  # filled and published per allocation
        self._achieved_msg = WrenchStamped()
        self._achieved_pub = self.output_publisher(WrenchStamped, 'achieved_wrench', PUBLISHER_DEPTH)
        self._diagnostics_pub = self.diagnostics_publisher(PUBLISHER_DEPTH)
        self._guard = CallbackGuard.for_node(self)
        self.subscription(
            WrenchStamped,
            'wrench_setpoint',
            self._guard.wrap(self._on_setpoint),
            SETPOINT_QOS,
            event_callbacks=SubscriptionEventCallbacks(message_lost=self._guard.wrap(self._on_message_lost)),
        )
        self._loop_rate = LoopRate(float(self._values['expected_rate']))
        self._watchdog = self.timer(self._values['watchdog_period'], self._guard.wrap(self._on_watchdog))
        self._diagnostics_timer = self.timer(
            self._values['diagnostics_period'], self._guard.wrap(self.publish_diagnostics), while_inactive=True
        )
        self.get_logger().info(
            f'allocating for {self.vehicle.name} ({self.vehicle.n_modules} modules), mode {self.allocator.mode}'
        )

    def activate(self) -> None:
        """Start from the waiting state: nothing is published before the first valid setpoint."""
        self._reset_output()
        self._loop_rate.reset()

    def _build_for(self, formation: FlightFormation) -> tuple[Allocator, tuple[float, float]]:
        """The allocator of ``formation`` and its attainable bounds (on the replanner's thread)."""
        allocator = build_allocator(formation.vehicle, dict(self._values), formation)
        return allocator, allocator.attainable_magnitude_bounds()

    def _swap(self, plan: Plan[tuple[Allocator, tuple[float, float]]]) -> None:
        """Fly on ``plan`` from this cycle on: its vehicle (hover thrust and box, eq. 21),
        allocator and setpoint bounds."""
        allocator, bounds = plan.built
        if self._last_result is not None and allocator.n_modules == self.allocator.n_modules:
            allocator.reset(self.allocator.last_commands())
            declare_failures(allocator, plan.formation, held=failed_modules(self._values))
        self.vehicle = plan.formation.vehicle
        self.allocator = allocator
        self._attainable_bounds = bounds
        self._use_values()

    def _reset_output(self) -> None:
        self._last_valid: float | None = None
        self._last_allocation_time: float | None = None
        self._last_result: AllocationResult | None = None
        self._output_frame = self._values['body_frame']
        self._timed_out = False
        self._stopped = False

    # ----- callbacks ----------------------------------------------------------------
    def _on_setpoint(self, msg: WrenchStamped) -> None:
        self._formation.poll()
        try:
            wrench = wrench_from_msg(msg, self._body_frame)
        except MessageError as exc:
            self._reject(str(exc))
            return
        reason = implausibility(wrench, self._force_limit, self._torque_limit)
        if reason:
            self._implausible += 1
            self._reject(reason)
            return
        now = self._now()
        self._loop_rate.tick(now)
        self._last_valid = now
        self._timed_out = False
        self._stopped = False
        self._output_frame = msg.header.frame_id
        self._allocate_and_publish(wrench, now, msg.header.stamp)

    def _on_message_lost(self, info: Any) -> None:
        """The middleware reports setpoints it lost before this node could take them."""
        self._lost += int(info.total_count_change)
        self.get_logger().warn(f'{self._lost} wrench setpoints lost by the middleware', throttle_duration_sec=1.0)

    def _on_watchdog(self) -> None:
        """The output failsafe of the module docstring: nothing before the first valid
        setpoint, hover for at most ``failsafe_hold`` after ``setpoint_timeout``, then nothing."""
        self._formation.poll()
        if self._last_valid is None or self._stopped:
            return
        now = self._now()
        silent = now - self._last_valid
        timeout, hold = self._values['setpoint_timeout'], self._values['failsafe_hold']
        if silent <= timeout:
            return
        if silent > timeout + hold:
            self._stopped = True
            self.get_logger().error(f'no setpoint for {silent:.3g} s: output stopped, downstream failsafe expected')
            self.publish_diagnostics()
            return
        if not self._timed_out:
            self._timed_out = True
            self._timeouts += 1
            self.get_logger().warn(f'no valid setpoint for {timeout:g} s: holding hover for at most {hold:g} s')
            self.publish_diagnostics()
        self._allocate_and_publish(self.vehicle.hover_wrench(), now)

    def _on_set_parameters(self, params: Sequence[Parameter]) -> SetParametersResult:
        values = dict(self._values)
        for p in params:
            if p.name not in DEFAULTS:
                continue
            if p.name in READ_ONLY:
                return SetParametersResult(successful=False, reason=f'{p.name} is read-only')
            values[p.name] = p.value
        if not hasattr(self, 'allocator'):  # unconfigured: configure validates them
            self._values = values
            return SetParametersResult(successful=True)
        previous = self.allocator if self._last_result is not None else None
        try:
            allocator = build_allocator(self.vehicle, values, self._formation.formation, previous)
        except (ModelError, ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        for name in ('watchdog_period', 'diagnostics_period'):
            if values[name] != self._values[name]:
                timer = self._watchdog if name == 'watchdog_period' else self._diagnostics_timer
                timer.timer_period_ns = int(values[name] * 1e9)
        self._values = values
        self.allocator = allocator
        self._loop_rate.expected = float(values['expected_rate'])
        self._use_values()
        return SetParametersResult(successful=True)

    def _use_values(self) -> None:
        """Take the values the setpoint path reads per message out of the parameter dict."""
        self._body_frame: str = self._values['body_frame']
        self._force_limit, self._torque_limit = self._setpoint_limits

    @property
    def _setpoint_limits(self) -> tuple[float, float]:
        """(force (N), torque (N m)) above which a setpoint is implausible."""
        scale = float(self._values['max_setpoint_scale'])
        force, torque = self._attainable_bounds
        return scale * force, scale * torque

    # ----- helpers ------------------------------------------------------------------
    def _output_state(self) -> str:
        """'waiting', 'setpoints', 'hover' (failsafe hold) or 'stopped'."""
        if self._last_valid is None:
            return 'waiting'
        if self._stopped:
            return 'stopped'
        return 'hover' if self._timed_out else 'setpoints'

    def _now(self) -> float:
        return self._node_clock.now().nanoseconds * 1e-9

    def _reject(self, reason: str) -> None:
        self._rejected += 1
        self._last_rejection = reason
        self.get_logger().warn(f'rejected wrench setpoint: {reason}', throttle_duration_sec=1.0)

    def _allocate_and_publish(self, wrench: np.ndarray, now: float, stamp: Any = None) -> None:
        """Allocate and publish at time ``now`` (s, node clock); ``achieved_wrench`` carries
        ``stamp`` (the setpoint's; the current time if None)."""
        dt = None
        if self._last_allocation_time is not None and now > self._last_allocation_time:
            dt = now - self._last_allocation_time
        try:
            result = self.allocator.allocate(wrench, dt=dt)
            self._cut_short += result.cut_short
            commands = module_commands_to_msg(result.commands, out=self._commands_msg)
            if stamp is None:
                stamp = self._node_clock.now().to_msg()
            achieved = wrench_to_msg(result.achieved_wrench, stamp, self._output_frame, out=self._achieved_msg)
        except (ModelError, MessageError) as exc:
            self._reject(f'allocation failed: {exc}')
            return
        self._last_allocation_time = now
        self._last_result = result
        self._commands_pub.publish(commands)
        self._achieved_pub.publish(achieved)
        self._formation.output_made()

    def publish_diagnostics(self) -> None:
        """Publish the allocator's DiagnosticStatus on ``/diagnostics``."""
        result = self._last_result
        now = self._now()
        values: dict[str, Any] = {
            'mode': str(self.allocator.mode),
            'modules': self.vehicle.n_modules,
            'failed_modules': ','.join(str(i) for i in self.allocator.failed_modules) or 'none',
            'rejected_setpoints': self._rejected,
            'implausible_setpoints': self._implausible,
            'setpoints_lost': self._lost,
            'last_rejection': self._last_rejection or 'none',
            'watchdog_timeouts': self._timeouts,
            'output': self._output_state(),
            **self.lifecycle_values(),
            'scheduling': thread_scheduling(),
            **self._loop_rate.status_values(now),
            **self._formation.status_values(),
            **self._guard.status_values(),
        }
        if result is not None:
            values.update(
                status=str(result.status),
                residual=float(result.residual),
                solve_time_us=float(result.solve_time * 1e6),
                method=result.method,
                iterations=result.iterations,
                active_limits=', '.join(result.active_limits()) or 'none',
                unreachable=', '.join(result.unreachable) or 'none',
                dropped=', '.join(result.dropped) or 'none',
            )
        values['cut_short_allocations'] = self._cut_short
        silent = None if self._last_valid is None else now - self._last_valid
        slow = self._loop_rate.shortfall(now)
        if self._guard.recent():
            level, message = 'error', f'callback failed: {self._guard.last_failure}'
        elif not self.is_active:
            level, message = 'ok', 'inactive: outputs stopped'
        elif silent is None:
            level, message = 'warn', 'waiting for the first valid setpoint: nothing published'
        elif self._stopped:
            level, message = 'error', f'no setpoint for {silent:.3g} s: output stopped, downstream failsafe expected'
        elif self._timed_out or result is None:
            level, message = (
                'warn',
                f"no valid setpoint for {silent:.3g} s: holding hover for at most {self._values['failsafe_hold']:g} s",
            )
        elif result.status != 'exact' or result.cut_short or result.dropped:
            level, message = 'warn', allocation_summary(result)
        elif slow:
            level, message = 'warn', f'setpoint {slow}'
        else:
            level, message = 'ok', 'exact'
        status = make_status(f'{self.get_name()}: allocation', level, message, values, hardware_id=self.vehicle.name)
        self._diagnostics_pub.publish(make_array([status], self.get_clock().now().to_msg()))


def allocation_summary(result: AllocationResult) -> str:
    """One line for an allocation that is not simply exact: saturated or out of the range
    of B (with the components it cannot make), the components vt mode dropped, cut short."""
    parts = [f'{result.status}, residual {result.residual:.3g}']
    if result.unreachable:
        parts.append(f"outside the range of B: {', '.join(result.unreachable)}")
    if result.dropped:
        parts.append(f"not allocated in vt mode: {', '.join(result.dropped)}")
    if result.cut_short:
        parts.append(f'cut short after {result.iterations} iterations (max_solve_time)')
    return '; '.join(parts)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``allocator_node`` (exit status as :func:`.node_main.run_node`)."""
    status = run_node(AllocatorNode, NODE_NAME, args, spin=spin_on_its_executor)
    gc.collect()  # free what the node made before the interpreter exits
    return status


if __name__ == '__main__':
    sys.exit(main())
