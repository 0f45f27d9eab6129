"""``failure_detector``: odometry + the module commands -> a stopped fan or a stuck
actuator, published as a formation update (the core is
:mod:`modular_vtol_allocator.estimation.failure_detection`).

Topics (relative names):

- sub ``odom`` (nav_msgs/Odometry): the state of the formation's centre of mass;
- sub ``module_commands`` (std_msgs/Float64MultiArray, N x [T (N), alpha_x, alpha_y,
  alpha_z (rad)]): the allocator's commands. The message has no stamp: the commands
  that arrive after an odometry sample are the ones answering it, held until the next
  sample, and make one sample with it. An odometry sample still unanswered when the
  next arrives is dropped (counted as ``unanswered_odometry``), commands with no
  sample to answer (the allocator's hover failsafe, a repeat) are not used (counted as
  ``unpaired_commands``);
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

A fault the formation already holds (the allocator has not re-planned yet, so the
commands still ask the failed input for what it cannot make) is not published again:
the detector is reset and keeps watching.

A managed node (:mod:`.lifecycle`): configure loads the vehicle and builds the detector,
activate starts it from the next sample, deactivate stops the updates; ``autostart:
true`` configures and activates at start-up.

Run: ``ros2 run modular_vtol_allocator failure_detector --ros-args --params-file
config/params/failure_detector.yaml``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from std_msgs.msg import Float64MultiArray

from modular_vtol_allocator.estimation.failure_detection import (
    ActuatorFault,
    FaultDetector,
    FaultDetectorOptions,
    FaultKind,
)
from modular_vtol_allocator.ros import messages as rm
from modular_vtol_allocator.ros.estimation_node import INPUT_DEPTH, EstimationNode
from modular_vtol_allocator.ros.node_main import run_node
from modular_vtol_allocator.ros.parameters import NON_NEGATIVE, POSITIVE, ParameterSpec, Range
from modular_vtol_model.analysis.failures import ACTUATOR_NAMES, INPUTS_PER_MODULE
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.reconfiguration import FlightFormation, StuckActuator
from modular_vtol_model.model.state import RigidBodyState

NODE_NAME = 'failure_detector'

_DEFAULTS = FaultDetectorOptions()

#: The detector's scalar settings as parameters: description with the unit, and the range.
_OPTIONS: dict[str, tuple[str, Range]] = {
    'filter_time_constant': ('time constant of the low-pass filter on the residual and the commands (s)', NON_NEGATIVE),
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
    'stopped_fraction': ('a thrust held below this fraction of the hover thrust is a stopped fan (1)', POSITIVE),
    'value_memory': ('forgetting time constant of the held-value estimate (s)', POSITIVE),
}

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
        ParameterSpec(name, float(getattr(_DEFAULTS, name)), text, bounds, read_only=True)
        for name, (text, bounds) in _OPTIONS.items()
    ),
    ParameterSpec(
        'stuck_settle_time',
        0.3,
        'time from the declaration of a stuck actuator to its update, for the held-value estimate to settle (s)',
        NON_NEGATIVE,
        read_only=True,
    ),
)


def held_in(formation: FlightFormation, fault: ActuatorFault) -> bool:
    """Whether ``formation`` already holds ``fault``: its module failed, or (a stuck
    input) that input stuck."""
    if fault.module in formation.failed_modules:
        return True
    return fault.kind is FaultKind.STUCK and any(
        (s.module, s.actuator) == (fault.module, fault.actuator) for s in formation.stuck
    )


def with_fault(formation: FlightFormation, fault: ActuatorFault) -> FlightFormation:
    """``formation`` with ``fault``: the module failed for a stopped fan; for a stuck
    input, that input stuck at the estimated value (a vane's clipped to its limit; a
    stuck thrust is above ``stopped_fraction`` of T_hov, or it would be a stopped fan)."""
    if fault.kind is FaultKind.FAN_STOPPED:
        return dataclasses.replace(formation, failed_modules=tuple(sorted({*formation.failed_modules, fault.module})))
    value = fault.value
    if fault.actuator > 0:
        limit = formation.vehicle.module.vane_limit
        value = min(max(value, -limit), limit)
    stuck = (*formation.stuck, StuckActuator(fault.module, fault.actuator, value))
    return dataclasses.replace(formation, stuck=tuple(sorted(stuck, key=lambda s: (s.module, s.actuator))))


class FailureDetectorNode(EstimationNode[FaultDetector]):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        """``kwargs`` go to rclpy's Node (e.g. ``context``, ``parameter_overrides`` in-process)."""
        super().__init__(NODE_NAME, 'fault detection', PARAMETERS, **kwargs)
        #: Odometry samples dropped before commands answered them.
        self.unanswered_odometry = 0
        #: Commands that answered no odometry sample.
        self.unpaired_commands = 0
        #: Faults this node published, in order.
        self.declared: list[ActuatorFault] = []
        #: The largest significance seen since configure (sigma).
        self.peak_significance = 0.0

    def configure(self) -> None:
        """The detector's options, then the shell (vehicle, core, formation), then ``module_commands``."""
        values = self.parameter_values
        self.options = FaultDetectorOptions(
            force_std=tuple(float(v) for v in values['force_std']),  # type: ignore[arg-type]
            torque_std=tuple(float(v) for v in values['torque_std']),  # type: ignore[arg-type]
            **{name: float(values[name]) for name in _OPTIONS},
        )
        self.stuck_settle_time = float(values['stuck_settle_time'])
        self._pending: tuple[float, RigidBodyState] | None = None
        super().configure()
        self.subscription(Float64MultiArray, 'module_commands', self.guard.wrap(self._on_commands), INPUT_DEPTH)
        self.get_logger().info(f'watching the {4 * self.vehicle.n_modules} inputs of {self.vehicle.name}')

    def build_core(self, formation: FlightFormation) -> FaultDetector:
        """The detector for ``formation``'s vehicle."""
        return FaultDetector(formation.vehicle, self.options)

    def activate(self) -> None:
        """Forget an unanswered sample and the detector's state: start from the next sample."""
        super().activate()
        self._pending = None

    # ----- inputs -----------------------------------------------------------------------
    def on_odometry(self, sample_time: float, state: RigidBodyState) -> None:
        if self._pending is not None:
            self.unanswered_odometry += 1
        self._pending = (sample_time, state)

    def _on_commands(self, msg: Float64MultiArray) -> None:
        self.take_formation()
        try:
            commands = rm.module_commands_from_msg(msg, self.formation.vehicle.n_modules)
        except rm.MessageError as exc:
            self.reject(f'module_commands: {exc}')
            return
        if self._pending is None:
            self.unpaired_commands += 1
            return
        sample_time, state = self._pending
        self._pending = None
        if not self.admit(sample_time):
            return
        try:
            fault = self.core.update(sample_time, state, commands)
        except ModelError as exc:
            self.reject(f'sample at {sample_time:.3f} s: {exc}')
            return
        self.peak_significance = max(self.peak_significance, float(self.core.significance.max()))
        if fault is not None:
            self._publish_fault(sample_time, fault)
        self.sample_done(sample_time)

    def _publish_fault(self, sample_time: float, fault: ActuatorFault) -> None:
        """The update of the module docstring for a declared fault, once."""
        if self.awaiting_update:
            return
        formation = self.formation
        if held_in(formation, fault):
            self.core.reset()  # what the formation already says; keep watching for the next
            return
        if fault.kind is FaultKind.STUCK and sample_time - fault.time < self.stuck_settle_time:
            return
        if self.publish_update(with_fault(formation, fault), fault.label):
            self.declared.append(fault)
            self.get_logger().error(
                f'fault declared: {fault.label} (alarm at {fault.alarm_time:.3f} s, declared at {fault.time:.3f} s, '
                f'{fault.significance:.0f} sigma)'
            )

    # ----- diagnostics ------------------------------------------------------------------
    def report(self) -> tuple[str, str, dict[str, Any]]:
        detector = self.core
        significance = detector.significance
        best = int(np.argmax(detector.cusum))
        module, actuator = divmod(best, INPUTS_PER_MODULE)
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
            'best_hypothesis': f'module {module} {ACTUATOR_NAMES[actuator]}',
            'unanswered_odometry': self.unanswered_odometry,
            'unpaired_commands': self.unpaired_commands,
        }
        if held:
            return 'error', f"fault declared: {'; '.join(f.label for f in held)}", values
        if detector.alarm:
            return (
                'warn',
                f'alarm: a held input, not isolated (best match module {module} {ACTUATOR_NAMES[actuator]})',
                values,
            )
        if self.samples == 0:
            return 'warn', 'waiting for odom and module_commands', values
        return 'ok', 'no fault', values


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run modular_vtol_allocator failure_detector --ros-args --params-file FILE``."""
    return run_node(FailureDetectorNode, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
