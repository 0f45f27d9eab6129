"""``failure_detector``: odometry + the module commands -> a stopped fan or a stuck
actuator, published as a formation update (the core is
:mod:`modular_vtol_allocator.estimation.failure_detection`).

Topics (relative names):

- sub ``odom`` (nav_msgs/Odometry): the state of the formation's centre of mass;
- sub ``module_commands`` (std_msgs/Float64MultiArray, N x [T (N), alpha_x, alpha_y,
  alpha_z (rad)]) and ``achieved_wrench`` (geometry_msgs/WrenchStamped): the allocator's
  commands and, stamped with the odometry sample they answer, the wrench it achieved with
  them, ``B_FA K(T_hov) u``: its value stamps the commands
  (:mod:`~modular_vtol_allocator.estimation.command_pairing`), whatever order the two
  topics and the odometry arrive in. The commands answering sample k are taken to be in
  force from sample k + ``command_delay`` (1: a free-running sim, which steps right
  after publishing a sample with the commands it has; 0: a lockstep sim); the detector's
  ``command_lag`` covers what load adds to that
  (:mod:`~modular_vtol_allocator.estimation.failure_detection`). Counted on
  ``/diagnostics``: commands stamped by their arrival (``unmatched_commands``, their
  achieved wrench not found), commands dropped unmatched before any odometry
  (``dropped_commands``) and samples that went with earlier commands than theirs
  (``late_samples``: none known yet, or the controller skipped one);
- sub and pub ``formation_update`` (std_msgs/String, :mod:`.formation`): the detector
  follows the formation (B_FA of eq. 10, mass and inertia of eq. 9: those of the
  vehicle the allocator flies) and publishes one whole-formation update per declared
  fault: the module failed for a stopped fan (at once: the vehicle needs the re-plan
  now), the actuator stuck at the estimated value for a stuck one (once the estimate
  has had ``stuck_settle_time`` to settle; a vane's value is clipped to its limit);
- pub ``/diagnostics``: ERROR naming the declared faults while the formation (or the
  update on its way) holds them, WARN for an alarm that is not isolated (a held input
  whose column of B_FA cannot be told from another's, e.g. planar3's yaw vanes), the
  largest significance and its hypothesis, and the common values of
  :mod:`.estimation_node`.

Re-arming: the detector of each new formation holds that formation's failed modules
and stuck actuators (the actuators make their held value whatever is commanded, so the
commands the allocator sends before it has re-planned are no fault) and takes over from
the detector before it (:meth:`.FaultDetector.take_over`): the last sample, the
actuators' state and the doubt of late commands, so the recovery manoeuvre that follows
a declaration is predicted, not mistaken for a second fault. The residual's baseline
goes on too (frozen at the alarm; for another vehicle, e.g. a payload, re-centred on the
residual the new model leaves), so the new detector watches from its first sample:
nothing is learnt again, and a fault in the first moments of a formation is not missed.
Each re-arming is logged (INFO). While the formation holds a failure, a further fault is
declared only if it stands out by ``held_isolation_margin`` and stays isolated for
``held_confirmation_time``: the recovery, commands at their limits and, in a loaded
graph, run late by the sim (usually up to 7 control periods, at times up to 34, 170 ms),
is when the residual is least reliable.

A managed node (:mod:`.lifecycle`): configure loads the vehicle and builds the detector,
activate starts it from the next sample, deactivate stops the updates; ``autostart:
true`` configures and activates at start-up.

Run: ``ros2 run modular_vtol_allocator failure_detector --ros-args --params-file
config/params/failure_detector.yaml``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped
from std_msgs.msg import Float64MultiArray

from modular_vtol_allocator.estimation.command_pairing import CommandPairing
from modular_vtol_allocator.estimation.failure_detection import (
    ActuatorFault,
    FaultDetector,
    FaultDetectorOptions,
    FaultKind,
    held_in,
    with_fault,
)
from modular_vtol_allocator.ros import messages as rm
from modular_vtol_allocator.ros.estimation_node import INPUT_DEPTH, EstimationNode
from modular_vtol_allocator.ros.node_main import run_node
from modular_vtol_allocator.ros.parameters import COUNT, NON_NEGATIVE, POSITIVE, ParameterSpec, Range
from modular_vtol_model.analysis.failures import ACTUATOR_NAMES, INPUTS_PER_MODULE
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.reconfiguration import FlightFormation
from modular_vtol_model.model.state import RigidBodyState

NODE_NAME = 'failure_detector'

_DEFAULTS = FaultDetectorOptions()

#: The detector's scalar settings as parameters: description with the unit, and the range.
_OPTIONS: dict[str, tuple[str, Range]] = {
    'filter_time_constant': ('time constant of the low-pass filter on the residual and the inputs (s)', NON_NEGATIVE),
    'baseline_time_constant': (
        'time constant of the slow baseline taken off the residual: wind, model error (s)',
        POSITIVE,
    ),
    'threshold': ('CUSUM reference: the smallest significance that accumulates (sigma)', POSITIVE),
    'persistence': ('CUSUM decision level: the alarm (sigma s)', POSITIVE),
    'min_fit': (
        'share of the whitened residual a hypothesis must explain to count, in (0, 1]',
        Range(math.ulp(0.0), 1.0, 'in (0, 1]'),
    ),
    'isolation_margin': ('sigma by which the best column of B_FA must beat the second to be declared', POSITIVE),
    'held_isolation_margin': (
        'the same once the formation holds a failure: a further fault in the recovery (sigma)',
        POSITIVE,
    ),
    'held_confirmation_time': (
        'and it must stay isolated, the same column on every sample, for this long (s)',
        NON_NEGATIVE,
    ),
    'stopped_fraction': ('a thrust held below this fraction of the hover thrust is a stopped fan (1)', POSITIVE),
    'value_memory': ('forgetting time constant of the held-value estimate (s)', POSITIVE),
    'thrust_time_constant': ("the actuators' first-order thrust lag (s; 0 = none)", NON_NEGATIVE),
    'learning_time': ('quiet flight the baseline is learnt over after a (re)start or a new vehicle (s)', NON_NEGATIVE),
}

#: The isolation margin of a further fault once one is held (sigma): the false ones seen in
#: a loaded graph's recovery stood out by 15 sigma at most, a stopped fan by 25 and more.
HELD_ISOLATION_MARGIN = 20.0
#: How long a further fault must stay isolated once one is held (s): the false ones seen in
#: a loaded graph's recovery (the sim running commands up to 170 ms late) lasted 0.1 s.
HELD_CONFIRMATION_TIME = 0.5

#: The actuators and the command timing of a graph run on the shipped scenarios
#: (config/scenarios/*.yaml: a 20 ms thrust lag, 10 rad/s vanes; under load a free-running
#: sim usually takes commands up to 7 control periods late, which ``command_lag`` covers;
#: the rarer lags of up to 34 periods are left to the held-failure guards): the node's defaults, not the core's
#: (which assume ideal actuators and commands on time, as a one-process loop has).
GRAPH_DEFAULTS = {
    'thrust_time_constant': 0.02,
    'held_isolation_margin': HELD_ISOLATION_MARGIN,
    'held_confirmation_time': HELD_CONFIRMATION_TIME,
}
#: Samples a command may act late in a graph on a loaded machine (see GRAPH_DEFAULTS).
GRAPH_COMMAND_LAG = 8
#: The vanes' rate limit of the shipped scenarios (rad/s); the parameter's 0 means none.
GRAPH_VANE_RATE_LIMIT = 10.0

#: The node's parameters (besides :data:`.estimation_node.COMMON_PARAMETERS`), read at configure.
PARAMETERS = (
    ParameterSpec(
        'force_std',
        list(_DEFAULTS.force_std),
        'standard deviation of the fault-free force residual per body FRD axis x, y, z: gusts, model error '
        '(N, 3 numbers > 0)',
        read_only=True,
    ),
    ParameterSpec(
        'torque_std',
        list(_DEFAULTS.torque_std),
        'the same for the torque residual (N m, 3 numbers > 0)',
        read_only=True,
    ),
    *(
        ParameterSpec(name, float(GRAPH_DEFAULTS.get(name, getattr(_DEFAULTS, name))), text, bounds, read_only=True)
        for name, (text, bounds) in _OPTIONS.items()
    ),
    ParameterSpec(
        'vane_rate_limit',
        GRAPH_VANE_RATE_LIMIT,
        "the actuators' largest vane speed (rad/s; 0 = none)",
        NON_NEGATIVE,
        read_only=True,
    ),
    ParameterSpec(
        'command_lag',
        GRAPH_COMMAND_LAG,
        'samples the commands may act later than command_delay says (load, message delays); 0 = exactly then',
        COUNT,
        read_only=True,
    ),
    ParameterSpec(
        'command_delay',
        1,
        'samples from the odometry sample module_commands answer to the first they act on: '
        '1 a free-running sim, 0 a lockstep sim',
        COUNT,
        read_only=True,
    ),
    ParameterSpec(
        'stuck_settle_time',
        0.3,
        'time from the declaration of a stuck actuator to its update, for the held-value estimate to settle (s)',
        NON_NEGATIVE,
        read_only=True,
    ),
)


def describe_input(index: int) -> str:
    """``'module 4 thrust'`` for input ``4 i + j``."""
    module, actuator = divmod(index, INPUTS_PER_MODULE)
    return f'module {module} {ACTUATOR_NAMES[actuator]}'


class FailureDetectorNode(EstimationNode[FaultDetector]):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        """``kwargs`` go to rclpy's Node (e.g. ``context``, ``parameter_overrides`` in-process)."""
        super().__init__(NODE_NAME, 'fault detection', PARAMETERS, **kwargs)
        #: Valid commands received.
        self.commands_received = 0
        #: Faults this node published, in order.
        self.declared: list[ActuatorFault] = []
        #: The largest significance seen since configure (sigma).
        self.peak_significance = 0.0

    def configure(self) -> None:
        """The detector's options, then the shell (vehicle, core, formation), then ``module_commands``."""
        values = self.parameter_values
        rate = float(values['vane_rate_limit'])
        self.options = FaultDetectorOptions(
            force_std=tuple(float(v) for v in values['force_std']),  # type: ignore[arg-type]
            torque_std=tuple(float(v) for v in values['torque_std']),  # type: ignore[arg-type]
            vane_rate_limit=rate if rate > 0 else math.inf,
            command_lag=int(values['command_lag']),
            **{name: float(values[name]) for name in _OPTIONS},
        )
        self.stuck_settle_time = float(values['stuck_settle_time'])
        self.pairing: CommandPairing[RigidBodyState] = CommandPairing(int(values['command_delay']))
        super().configure()
        self._watched = self.core
        self.subscription(Float64MultiArray, 'module_commands', self.guard.wrap(self._on_commands), INPUT_DEPTH)
        self.subscription(WrenchStamped, 'achieved_wrench', self.guard.wrap(self._on_achieved), INPUT_DEPTH)
        self.get_logger().info(f'watching the {4 * self.vehicle.n_modules} inputs of {self.vehicle.name}')

    def build_core(self, formation: FlightFormation) -> FaultDetector:
        """The detector for ``formation``: its vehicle, its failed modules and stuck actuators held."""
        return FaultDetector.for_formation(formation, self.options)

    def activate(self) -> None:
        """Forget the commands and the detector's state: start from the next commands and sample."""
        super().activate()
        self.pairing.reset()

    # ----- inputs -----------------------------------------------------------------------
    def _on_commands(self, msg: Float64MultiArray) -> None:
        self.take_formation()
        try:
            commands = rm.module_commands_from_msg(msg, self.formation.vehicle.n_modules)
        except rm.MessageError as exc:
            self.reject(f'module_commands: {exc}')
            return
        if not np.all(np.isfinite(commands)):
            self.reject('module_commands: NaN or Inf')
            return
        self.commands_received += 1
        self.pairing.commands(commands, self.core.allocated_wrench(commands))
        self._take_ready()

    def _on_achieved(self, msg: WrenchStamped) -> None:
        self.take_formation()
        try:
            wrench = rm.wrench_from_msg(msg, self.body_frame)
        except rm.MessageError as exc:
            self.reject(f'achieved_wrench: {exc}')
            return
        self.pairing.answer(rm.stamp_to_seconds(msg.header.stamp), wrench)
        self._take_ready()

    def on_odometry(self, sample_time: float, state: RigidBodyState) -> None:
        self.pairing.odometry(sample_time, state)
        self._take_ready()

    def _take_ready(self) -> None:
        """Run the detector on each sample whose commands are known, in stamp order."""
        for sample_time, state, commands in self.pairing.ready():
            self._rearm()
            if not self.admit(sample_time):
                continue
            try:
                fault = self.core.update(sample_time, state, commands)
            except ModelError as exc:
                self.reject(f'sample at {sample_time:.3f} s: {exc}')
                continue
            self.peak_significance = max(self.peak_significance, float(self.core.significance.max()))
            if fault is not None:
                self._publish_fault(sample_time, fault)
            self.sample_done(sample_time)

    def _rearm(self) -> None:
        """A detector built for a new formation takes over from the one it replaces (module docstring)."""
        detector, previous = self.core, self._watched
        if detector is previous:
            return
        self._watched = detector
        if previous.vehicle.n_modules != detector.vehicle.n_modules:
            self.get_logger().info(f'watching formation v{self.formation.version} from its first sample')
            return
        detector.take_over(previous)
        if detector.learning:
            why = 'still learning its residual baseline'
        else:
            why = 'residual baseline carried over (frozen at the alarm; re-centred on the new model for a new vehicle)'
        held = len(self.formation.failed_modules) + len(self.formation.stuck)
        self.get_logger().info(
            f're-armed on {self.formation.describe()}: {held} held failure(s) predicted, watching at once; {why}'
        )

    def _publish_fault(self, sample_time: float, fault: ActuatorFault) -> None:
        """The update of the module docstring for a declared fault, once."""
        if self.awaiting_update:
            return
        if fault.kind is FaultKind.STUCK and sample_time - fault.time < self.stuck_settle_time:
            return
        if self.publish_update(with_fault(self.formation, fault), fault.label):
            self.declared.append(fault)
            self.get_logger().error(
                f'fault declared: {fault.label} (alarm at {fault.alarm_time:.3f} s, declared at {fault.time:.3f} s, '
                f'{fault.significance:.0f} sigma; {fault.margin:.0f} sigma beyond the next hypothesis, '
                f'{describe_input(fault.runner_up)})'
            )

    # ----- diagnostics ------------------------------------------------------------------
    def report(self) -> tuple[str, str, dict[str, Any]]:
        detector = self.core
        significance = detector.significance
        best = int(np.argmax(detector.cusum))
        on_its_way = self.declared[-1] if self.awaiting_update and self.declared else None
        held = [f for f in self.declared if f is on_its_way or held_in(self.formation, f)]
        fault = detector.fault
        values: dict[str, Any] = {
            'alarm': detector.alarm,
            'alarm_time': 'none' if detector.alarm_time is None else detector.alarm_time,
            'fault': fault.label if fault is not None else 'none',
            'faults_declared': len(self.declared),
            'declared_faults': '; '.join(f.label for f in self.declared) or 'none',
            'largest_significance': float(significance.max()),
            'peak_significance': self.peak_significance,
            'threshold': self.options.threshold,
            'largest_cusum': float(detector.cusum[best]),
            'persistence': self.options.persistence,
            'best_hypothesis': describe_input(best),
            'learning': detector.learning,
            'command_doubt': float(np.trace(detector.doubt)),
            'commands_received': self.commands_received,
            'unmatched_commands': self.pairing.unmatched_commands,
            'dropped_commands': self.pairing.dropped_commands,
            'late_samples': self.pairing.late_samples,
        }
        if held:
            return 'error', f"fault declared: {'; '.join(f.label for f in held)}", values
        if detector.alarm:
            return 'warn', f'alarm: a held input, not isolated (best match {describe_input(best)})', values
        if self.samples == 0:
            return 'warn', 'waiting for odom and module_commands', values
        return 'ok', 'no fault', values


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run modular_vtol_allocator failure_detector --ros-args --params-file FILE``."""
    return run_node(FailureDetectorNode, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
