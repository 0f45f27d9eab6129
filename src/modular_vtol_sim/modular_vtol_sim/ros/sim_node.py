"""``sim_node``: the plant of eq. (9) as a ROS 2 node.

Subscribes ``module_commands`` (std_msgs/Float64MultiArray, (N, 4) rows
[T, alpha_x, alpha_y, alpha_z]) and ``disturbance`` (WrenchStamped, a run-time
constant disturbance); publishes ``odom`` (nav_msgs/Odometry, REP-103: ENU ``odom``,
FLU ``base_link``), ``true_wrench`` and ``disturbance_wrench`` (WrenchStamped in the
body frame), ``/clock`` when ``use_sim_time`` is set, and ``/diagnostics``.

The plant steps ``time_step`` at a time; every ``1 / publish_rate`` of simulated time
it publishes. ``real_time_factor`` paces simulated time against the wall clock
(0 = as fast as possible). With ``lockstep`` the node waits, after each ``odom``, for
the ``module_commands`` that answer it, so no command is missed at any speed. The
plant does not move before the first command arrives: the initial state is published
until the graph is connected. Nor does it move while the parameter ``paused`` is true
(settable at run time): ``modular-vtol run`` starts the sim paused and releases it once
the recorder has subscribed every topic, so the bag holds the flight from t = 0.

Invalid input (NaN, Inf, wrong size, a disturbance that overflows in the world frame)
is rejected, counted and reported; the held commands and disturbance stay.

The scenario's events (a payload picked up or let go, a module docked or undocked, a
fan stopped, a vane stuck) happen in the plant at their times
(:class:`~modular_vtol_sim.plant.dynamics.Plant` applies them at the step boundary at or
after each); the node logs each one and counts them in its diagnostics
(``events_applied``, ``last_event``). It tells no other node: the controller and the
allocator learn of an event from a formation update (an estimator's or a detector's,
or an operator's). After a dock or an undock ``module_commands`` must have the new
number of rows; commands of the old size are rejected. **odom is the centre of mass**
of the vehicle flown now: its position and velocity jump when a part joins or leaves (by
the logged centre-of-mass shift, in the world frame), while the structure itself does not
move in that instant.

A managed node (:mod:`modular_vtol_allocator.ros.lifecycle`): configure loads the
vehicle and the scenario and builds the plant, activate starts the loop's stepping and
publishing (paced as above from there), deactivate stops both after the current turn
(the plant holds its state; activating again goes on from it). Diagnostics report the
wall-clock rate of the state messages against ``publish_rate x real_time_factor``.
``autostart: true`` configures and activates at start-up. The
subscription callbacks and the loop's publishing run behind a
:class:`~modular_vtol_allocator.ros.callback_guard.CallbackGuard`: an exception is counted
and reported (diagnostics ERROR while it is recent) and the loop goes on.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from modular_vtol_allocator.ros import messages as rm
from modular_vtol_allocator.ros.callback_guard import CallbackGuard
from modular_vtol_allocator.ros.diagnostics import make_array, make_status
from modular_vtol_allocator.ros.lifecycle import ManagedNode
from modular_vtol_allocator.ros.loop_rate import LoopRate
from modular_vtol_allocator.ros.node_main import PUBLISHER_DEPTH, run_node, spin_until_shutdown
from modular_vtol_allocator.ros.parameters import NON_NEGATIVE, POSITIVE, ParameterSpec
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model import frames
from modular_vtol_model.model.config import load_vehicle
from modular_vtol_model.model.vehicle import Vehicle
from modular_vtol_sim.plant.dynamics import Plant
from modular_vtol_sim.plant.events import AppliedEvent
from modular_vtol_sim.plant.scenario import load_scenario

#: Wall seconds between two diagnostics messages.
DIAGNOSTICS_PERIOD = 1.0

#: Longest wall time the loop waits, while the node is not active, before it looks at
#: the context again (s).
INACTIVE_POLL_S = 0.1

#: Wall seconds to wait for the executor thread at shutdown.
SHUTDOWN_JOIN_SECONDS = 2.0

#: The node's parameters (config/params/sim.yaml); all but ``paused`` are read at configure only.
PARAMETERS = (
    ParameterSpec('vehicle_file', '', 'path of the vehicle YAML file (required)', read_only=True),
    ParameterSpec('scenario_file', '', "path of a scenario YAML ('' = none)", read_only=True),
    ParameterSpec('time_step', 0.001, 'plant integration step (s)', POSITIVE, read_only=True),
    ParameterSpec(
        'publish_rate', 200.0, 'rate of odom and the wrenches, in simulated time (Hz)', POSITIVE, read_only=True
    ),
    ParameterSpec(
        'real_time_factor', 1.0, 'simulated over wall time (1); 0 = as fast as possible', NON_NEGATIVE, read_only=True
    ),
    ParameterSpec('lockstep', False, 'wait after each odom for the module_commands answering it', read_only=True),
    ParameterSpec(
        'lockstep_timeout', 1.0, 'wall time to wait for module_commands in lockstep (s)', POSITIVE, read_only=True
    ),
    ParameterSpec('paused', False, 'the plant does not move while true (settable at run time)'),
    ParameterSpec('world_frame', rm.WORLD_FRAME, "frame id of odom: ENU (REP-103), or with '_ned'", read_only=True),
    ParameterSpec('body_frame', rm.BODY_FRAME, "child frame id of odom: FLU (REP-103), or with '_frd'", read_only=True),
)


class SimNode(ManagedNode):
    """The simulated vehicle; see the module docstring for topics and parameters."""

    def __init__(self, **kwargs: Any) -> None:
        """``kwargs`` go to rclpy's Node (e.g. ``context``, ``parameter_overrides`` in-process)."""
        super().__init__('sim_node', PARAMETERS, **kwargs)
        self._lock = threading.Lock()  # the plant, between the callbacks and the loop
        self._outputs_lock = threading.Lock()  # one turn of the loop's publishing, against deactivate
        self._commands_arrived = threading.Event()
        self._activated = threading.Event()  # set while active: the loop steps and publishes
        self._destroyed = False  # the loop ends once the node is destroyed
        self._started = False
        self._paused = bool(self.parameter_values['paused'])
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.rejected = 0
        self.last_rejection = ''
        self.lockstep_timeouts = 0

    def configure(self) -> None:
        """Load the vehicle and the scenario, build the plant, make the topics."""
        param = self.parameter_values.__getitem__
        vehicle = load_vehicle(param('vehicle_file'))
        scenario_file = param('scenario_file')
        if scenario_file:
            scenario = load_scenario(scenario_file)
            self.plant = scenario.make_plant(vehicle, dt=param('time_step'))
        else:
            self.plant = Plant(vehicle, dt=param('time_step'))
        self._events_logged = len(self.plant.events_applied)  # those at t = 0 are applied already
        rate = float(param('publish_rate'))
        self.steps_per_publish = max(1, int(round(1.0 / (rate * self.plant.dt))))
        self.real_time_factor = float(param('real_time_factor'))
        self.lockstep = bool(param('lockstep'))
        self.lockstep_timeout = float(param('lockstep_timeout'))
        self.world_frame = param('world_frame')
        self.body_frame = param('body_frame')
        self.publish_clock = bool(self.get_parameter('use_sim_time').value)
        if self.real_time_factor < 0 or rate <= 0:
            raise ModelError('real_time_factor must be >= 0 and publish_rate > 0')
        self._started = False
        #: State messages per wall second against publish_rate x real_time_factor (none when 0).
        self.loop_rate = LoopRate(rate * self.real_time_factor)

        qos = QoSProfile(depth=PUBLISHER_DEPTH)
        self.odom_pub = self.output_publisher(Odometry, 'odom', qos)
        self.true_pub = self.output_publisher(WrenchStamped, 'true_wrench', qos)
        self.dist_pub = self.output_publisher(WrenchStamped, 'disturbance_wrench', qos)
        self.diag_pub = self.diagnostics_publisher(qos)
        self.clock_pub = self.output_publisher(Clock, '/clock', qos) if self.publish_clock else None
        self.guard = CallbackGuard.for_node(self)
        self.subscription(Float64MultiArray, 'module_commands', self.guard.wrap(self._on_commands), qos)
        self.subscription(WrenchStamped, 'disturbance', self.guard.wrap(self._on_disturbance), qos)
        self._guarded_publish_state = self.guard.wrap(self.publish_state)
        # on the wall clock: sim time stands still while paused or inactive
        self.timer(DIAGNOSTICS_PERIOD, self.guard.wrap(self.publish_diagnostics), while_inactive=True, wall_clock=True)
        self.get_logger().info(
            f'{self.vehicle.name}: {self.vehicle.n_modules} modules, dt {self.plant.dt * 1e3:g} ms, '
            f'publish every {self.steps_per_publish} steps, real-time factor {self.real_time_factor:g}, '
            f'lockstep {self.lockstep}'
        )

    @property
    def vehicle(self) -> Vehicle:
        """The vehicle the plant flies now (the scenario's events change it)."""
        return self.plant.vehicle

    def activate(self) -> None:
        """The loop publishes from its next turn on; the plant moves once commands arrive."""
        self.loop_rate.reset()
        self._activated.set()

    def deactivate(self) -> None:
        """Wait for the loop's current turn of publishing to end: nothing is published after."""
        self._activated.clear()
        with self._outputs_lock:
            self._commands_arrived.set()  # end a lockstep wait now

    # ----- inputs -----------------------------------------------------------------------
    def _on_commands(self, msg: Float64MultiArray) -> None:
        try:
            with self._lock:  # the module count changes with a dock or an undock
                commands = rm.module_commands_from_msg(msg, self.plant.vehicle.n_modules)
                self.plant.set_commands(commands)
                self._started = True
        except (rm.MessageError, ValueError) as exc:
            self._reject(f'module_commands: {exc}')
            return
        self._commands_arrived.set()

    def _on_disturbance(self, msg: WrenchStamped) -> None:
        """A constant run-time disturbance; body-frame forces are turned into the world frame
        with the attitude at receipt, world-frame torques into the body frame likewise."""
        frame = msg.header.frame_id
        f, t = msg.wrench.force, msg.wrench.torque
        force = np.array([f.x, f.y, f.z], dtype=float)
        torque = np.array([t.x, t.y, t.z], dtype=float)
        try:
            if not (np.all(np.isfinite(force)) and np.all(np.isfinite(torque))):
                raise rm.MessageError('disturbance contains NaN or Inf')
            with self._lock:
                rotation = self.plant.state.rotation
                if frame in (self.world_frame, self.world_frame + frames.NED_SUFFIX):
                    ned = rm.world_frame_is_ned(frame, self.world_frame)
                    force_ned = force if ned else frames.enu_to_ned(force)
                    torque_ned = torque if ned else frames.enu_to_ned(torque)
                    world_force, body_torque = force_ned, rotation.T @ torque_ned
                else:
                    frd = rm.body_frame_is_frd(frame, self.body_frame)
                    force_frd = force if frd else frames.flu_to_frd(force)
                    torque_frd = torque if frd else frames.flu_to_frd(torque)
                    world_force, body_torque = rotation @ force_frd, torque_frd
                if not (np.all(np.isfinite(world_force)) and np.all(np.isfinite(body_torque))):
                    raise rm.MessageError('disturbance overflows when rotated into the plant frames')
                self.plant.disturbances.set_runtime_wrench(world_force, body_torque)
        except (rm.MessageError, ValueError) as exc:
            self._reject(f'disturbance: {exc}')

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Run-time changes: only ``paused`` (a bool) takes effect; the others are read at start-up."""
        for p in params:
            if p.name == 'paused':
                if p.type_ != Parameter.Type.BOOL:
                    return SetParametersResult(successful=False, reason='paused must be a bool')
                self._paused = bool(p.value)
        return SetParametersResult(successful=True)

    def _reject(self, why: str) -> None:
        self.rejected += 1
        self.last_rejection = why
        self.get_logger().warning(f'rejected {why}', throttle_duration_sec=1.0)

    # ----- outputs ----------------------------------------------------------------------
    def _stamp(self):
        if self.publish_clock:
            return rm.seconds_to_stamp(self.plant.time)
        return self.get_clock().now().to_msg()

    def publish_state(self) -> None:
        """odom, true_wrench, disturbance_wrench and /clock at the plant's time."""
        with self._lock:
            state = self.plant.state
            true_wrench = self.plant.true_wrench
            disturbance = self.plant.disturbance_wrench_body
            sim_time = self.plant.time
        stamp = self._stamp()
        if self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=rm.seconds_to_stamp(sim_time)))
        self.odom_pub.publish(rm.odometry_to_msg(state, stamp, self.world_frame, self.body_frame))
        self.true_pub.publish(rm.wrench_to_msg(true_wrench, stamp, self.body_frame))
        self.dist_pub.publish(rm.wrench_to_msg(disturbance, stamp, self.body_frame))
        self.loop_rate.tick(time.monotonic())

    def publish_diagnostics(self) -> None:
        """One DiagnosticStatus: OK, WARN on clipped commands or rejections, ERROR once diverged."""
        plant = self.plant
        slow = self.loop_rate.shortfall(time.monotonic())
        if self.guard.recent():
            level, message = 'error', f'callback failed: {self.guard.last_failure}'
        elif not self.is_active:
            level, message = 'ok', 'inactive: outputs stopped'
        elif plant.diverged:
            level, message = 'error', 'diverged: state held at its last finite value'
        elif self.rejected or plant.commands_clipped:
            level, message = 'warn', 'commands clipped' if plant.commands_clipped else 'input rejected'
        elif slow and self._started and not self._paused:
            level, message = 'warn', f'state publishing {slow} (real_time_factor)'
        else:
            level, message = 'ok', 'running' if self._started else 'waiting for module_commands'
            if self._paused:
                message = 'paused'
        values = {
            'sim_time': f'{plant.time:.3f}',
            'steps': str(plant.steps),
            'rejected_messages': str(self.rejected),
            'last_rejection': self.last_rejection,
            'commands_clipped': str(plant.commands_clipped),
            'lockstep_timeouts': str(self.lockstep_timeouts),
            'events_applied': str(len(plant.events_applied)),
            'last_event': describe_event(plant.events_applied[-1]) if plant.events_applied else '',
            **self.lifecycle_values(),
            **self.loop_rate.status_values(time.monotonic()),
            **{k: str(v) for k, v in self.guard.status_values().items()},
        }
        status = make_status(f'{self.get_name()}: plant', level, message, values, hardware_id=self.vehicle.name)
        self.diag_pub.publish(make_array([status], self._stamp()))

    # ----- the loop -------------------------------------------------------------------------
    def destroy_node(self) -> None:
        """Destroy the node and end :meth:`run`'s loop."""
        self._destroyed = True
        self._activated.set()
        super().destroy_node()

    def run(self) -> None:
        """Step and publish until shutdown (a publish that fails because the context has
        just been shut down by a signal ends the loop; any other failure propagates)."""
        try:
            self._loop()
        except Exception:
            if rclpy.ok(context=self.context):
                raise

    def _loop(self) -> None:
        wall_start: float | None = None
        sim_start = 0.0
        while rclpy.ok(context=self.context):
            if not self._activated.wait(INACTIVE_POLL_S):
                wall_start = None  # the pacing starts again at the next activation
                continue
            if self._destroyed:
                return
            period = self.steps_per_publish * self.plant.dt
            self._commands_arrived.clear()
            with self._outputs_lock:
                if not self.is_active:
                    continue
                self._guarded_publish_state()
            if not self._started or self._paused:
                self._commands_arrived.wait(period)
                continue
            if self.lockstep and not self._commands_arrived.wait(self.lockstep_timeout):
                if not rclpy.ok(context=self.context):
                    break
                self.lockstep_timeouts += 1
                self.get_logger().warning('lockstep: no module_commands within the timeout', throttle_duration_sec=1.0)
            with self._lock:
                for _ in range(self.steps_per_publish):
                    if not self.plant.step():
                        break
                sim_elapsed = self.plant.time
                applied = self.plant.events_applied[self._events_logged :]
                self._events_logged += len(applied)
            for event in applied:
                self.get_logger().info(describe_event(event))
            if wall_start is None:
                wall_start, sim_start = time.monotonic(), sim_elapsed - period
            if self.real_time_factor > 0:
                delay = wall_start + (sim_elapsed - sim_start) / self.real_time_factor - time.monotonic()
                if delay > 0:
                    time.sleep(delay)


def describe_event(applied: AppliedEvent) -> str:
    """One line: when, what, and how far the centre of mass (odom) jumped, world NED."""
    shift = ', '.join(f'{c:+.4f}' for c in applied.com_shift)
    return f't = {applied.time:.3f} s: {applied.event.name}; centre of mass moved by [{shift}] m (NED)'


def _spin_and_step(node: SimNode) -> None:
    """Callbacks on an executor thread, the plant loop on this one."""
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    spinner = threading.Thread(target=spin_until_shutdown, args=(executor,), daemon=True)
    spinner.start()
    try:
        node.run()
    finally:
        executor.shutdown(timeout_sec=SHUTDOWN_JOIN_SECONDS)
        spinner.join(timeout=SHUTDOWN_JOIN_SECONDS)


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run modular_vtol_sim sim_node --ros-args --params-file FILE``."""
    return run_node(SimNode, 'sim_node', args, spin=_spin_and_step)


if __name__ == '__main__':
    raise SystemExit(main())
