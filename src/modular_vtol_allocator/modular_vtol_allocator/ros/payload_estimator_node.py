"""``payload_estimator``: odometry + the allocator's achieved wrench -> the payload the
vehicle carries, published as a formation update (the core is
:mod:`modular_vtol_allocator.estimation.payload`).

Topics (relative names):

- sub ``odom`` (nav_msgs/Odometry): the state of the reference point, the current
  formation's centre of mass (the point the allocator's wrench is about);
- sub ``achieved_wrench`` (geometry_msgs/WrenchStamped, ``body_frame`` FLU or ``_frd``):
  what the modules make, ``B_FA w`` (eq. 10), stamped with the setpoint's stamp, which
  is the stamp of the odometry the controller answered. An odometry message and the
  wrench of the same stamp make one sample: that wrench is held from that odometry to
  the next (eq. 9 over the interval, :mod:`~modular_vtol_allocator.estimation.motion`).
  Either may arrive first; one without its partner is forgotten after
  :data:`PAIRING_HISTORY` newer ones (the allocator's hover failsafe, stamped with its
  own time, never pairs);
- sub and pub ``formation_update`` (std_msgs/String, :mod:`.formation`): the estimator
  follows the formation (it estimates against the vehicle the allocator flies, a payload
  it carries counting as known) and publishes one whole-formation update when the
  payload it sees differs from the formation's;
- pub ``/diagnostics``: the estimate (mass, offset and their standard deviations, what is
  observable), converged, Assumptions 1 and 2 (eqs. 15, 20) of the estimated vehicle,
  the updates published and the common values of :mod:`.estimation_node`.

When the estimate has converged (:attr:`PayloadEstimate.converged`) and the payload it
gives (:func:`estimated_payload`) differs from the formation's by more than
``mass_threshold`` in mass or, both carrying one, ``position_threshold`` in lateral
position (the height along the thrust axis is not observable in hover), the node
publishes the current formation with that payload as version current + 1, once: until
that update has come back on its own subscription nothing more is published, and from
then on the estimate is against the new formation, whose payload is known, so the
residual is ~0 and nothing more is published unless the payload changes again.

A managed node (:mod:`.lifecycle`): configure loads the vehicle and builds the
estimator, activate starts it from the next sample, deactivate stops the updates;
``autostart: true`` configures and activates at start-up.

Run: ``ros2 run modular_vtol_allocator payload_estimator --ros-args --params-file
config/params/payload_estimator.yaml``.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped
from numpy.typing import NDArray

from modular_vtol_allocator.estimation.payload import PayloadEstimate, PayloadEstimator, PayloadEstimatorOptions
from modular_vtol_allocator.ros import messages as rm
from modular_vtol_allocator.ros.estimation_node import INPUT_DEPTH, EstimationNode
from modular_vtol_allocator.ros.node_main import run_node
from modular_vtol_allocator.ros.parameters import NON_NEGATIVE, POSITIVE, ParameterSpec, Range
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.reconfiguration import FlightFormation
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.vehicle import Payload

NODE_NAME = 'payload_estimator'

#: Unpaired odometry samples and wrenches kept, each, waiting for their partner (the
#: controller's own history of sent setpoints is as long).
PAIRING_HISTORY = 64

#: Any finite number (ranges are inclusive: the largest doubles, not Inf).
FINITE = Range(-sys.float_info.max, sys.float_info.max, 'finite')

_DEFAULTS = PayloadEstimatorOptions()

#: The estimator's settings as parameters: description with the unit, and the range.
_OPTIONS: dict[str, tuple[str, Range]] = {
    'filter_time_constant': ('time constant of the low-pass filter on every balance term (s)', NON_NEGATIVE),
    'memory': ('forgetting time constant: data this old weighs 1/e (s)', POSITIVE),
    'force_noise': ('standard deviation of a force-balance row: gusts, sensors (N)', POSITIVE),
    'torque_noise': ('standard deviation of a torque-balance row (N m)', POSITIVE),
    'prior_mass_std': ('prior standard deviation of the payload mass, about 0 (kg)', POSITIVE),
    'prior_moment_std': ('prior standard deviation of the first moments s_x, s_y, about 0 (kg m)', POSITIVE),
    'prior_height': (
        'prior height of a payload below the formation centre of mass, structure FRD z (m); unobservable in hover',
        FINITE,
    ),
    'prior_height_moment_std': ('standard deviation of s_z - m_p z0, the hold on the height (kg m)', POSITIVE),
    'min_mass': ('smallest payload reported, and what a release may leave (kg)', POSITIVE),
    'mass_tolerance': ('convergence bound on the mass standard deviation and spread (kg)', POSITIVE),
    'offset_tolerance': ('convergence bound on each lateral offset standard deviation and spread (m)', POSITIVE),
    'stability_window': ('time the estimate must stay within the tolerances to count as converged (s)', POSITIVE),
}

#: The node's parameters (besides :data:`.estimation_node.COMMON_PARAMETERS`), read at configure.
PARAMETERS = (
    *(
        ParameterSpec(name, float(getattr(_DEFAULTS, name)), text, bounds, read_only=True)
        for name, (text, bounds) in _OPTIONS.items()
    ),
    ParameterSpec(
        'mass_threshold',
        0.05,
        'a converged payload mass this far from the formation payload is published as an update (kg)',
        POSITIVE,
        read_only=True,
    ),
    ParameterSpec(
        'position_threshold',
        0.02,
        'a converged lateral payload position this far from the formation payload is published (m)',
        POSITIVE,
        read_only=True,
    ),
)


def estimated_payload(estimate: PayloadEstimate, min_mass: float) -> Payload | None:
    """The payload on the structure the estimate says (structure frame FRD).

    The core's :attr:`PayloadEstimate.payload` (the known payload with a detected added
    mass combined in) or, for a negative mass against a known payload (part or all of it
    has left), the known payload lighter by that much at its position, and None when
    less than ``min_mass`` (kg) is left. The core reports an offset only for an added
    mass, so where the rest of a partly released payload sits is not estimated.
    """
    known = estimate.nominal.payload
    if estimate.detected or known is None or estimate.mass >= 0.0:
        return estimate.payload
    remaining = known.mass + estimate.mass
    if remaining < min_mass:
        return None
    return Payload(mass=remaining, position=np.array(known.position, dtype=float))


def payload_differs(known: Payload | None, estimated: Payload | None, mass: float, position: float) -> bool:
    """Whether ``estimated`` differs from ``known`` by more than ``mass`` (kg) in mass (no
    payload: 0 kg) or, both being payloads, by more than ``position`` (m) in lateral
    position (structure x, y; the height along the thrust axis is not observable in hover)."""
    known_mass = known.mass if known is not None else 0.0
    estimated_mass = estimated.mass if estimated is not None else 0.0
    if abs(estimated_mass - known_mass) > mass:
        return True
    if known is None or estimated is None:
        return False
    lateral = np.asarray(estimated.position, dtype=float)[:2] - np.asarray(known.position, dtype=float)[:2]
    return math.hypot(float(lateral[0]), float(lateral[1])) > position


def _triple(values: NDArray[np.float64]) -> str:
    """Three numbers for a diagnostics value (m)."""
    return ', '.join(f'{float(v):.4f}' for v in values)


class PayloadEstimatorNode(EstimationNode[PayloadEstimator]):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        """``kwargs`` go to rclpy's Node (e.g. ``context``, ``parameter_overrides`` in-process)."""
        super().__init__(NODE_NAME, 'payload estimate', PARAMETERS, **kwargs)

    def configure(self) -> None:
        """The estimator's options, then the shell (vehicle, core, formation), then ``achieved_wrench``."""
        values = self.parameter_values
        self.options = PayloadEstimatorOptions(**{name: float(values[name]) for name in _OPTIONS})
        self.mass_threshold = float(values['mass_threshold'])
        self.position_threshold = float(values['position_threshold'])
        self._states: dict[float, RigidBodyState] = {}
        self._wrenches: dict[float, NDArray[np.float64]] = {}
        super().configure()
        self.subscription(WrenchStamped, 'achieved_wrench', self.guard.wrap(self._on_wrench), INPUT_DEPTH)
        self.get_logger().info(
            f'estimating the payload of {self.vehicle.name} ({self.vehicle.n_modules} modules); updates beyond '
            f'{self.mass_threshold:g} kg or {self.position_threshold:g} m'
        )

    def build_core(self, formation: FlightFormation) -> PayloadEstimator:
        """The estimator against ``formation``'s vehicle (its payload known)."""
        return PayloadEstimator(formation.vehicle, self.options)

    def activate(self) -> None:
        """Forget unpaired inputs and the estimate: start from the next sample."""
        super().activate()
        self._states.clear()
        self._wrenches.clear()

    # ----- inputs -----------------------------------------------------------------------
    def on_odometry(self, sample_time: float, state: RigidBodyState) -> None:
        wrench = self._wrenches.pop(sample_time, None)
        if wrench is None:
            _remember(self._states, sample_time, state)
            return
        self._estimate(sample_time, state, wrench)

    def _on_wrench(self, msg: WrenchStamped) -> None:
        self.take_formation()
        try:
            wrench = rm.wrench_from_msg(msg, self.body_frame)
        except rm.MessageError as exc:
            self.reject(f'achieved_wrench: {exc}')
            return
        sample_time = rm.stamp_to_seconds(msg.header.stamp)
        state = self._states.pop(sample_time, None)
        if state is None:
            _remember(self._wrenches, sample_time, wrench)
            return
        self._estimate(sample_time, state, wrench)

    def _estimate(self, sample_time: float, state: RigidBodyState, wrench: NDArray[np.float64]) -> None:
        if not self.admit(sample_time):
            return
        try:
            estimate = self.core.update(sample_time, state, wrench)
        except ModelError as exc:
            self.reject(f'sample at {sample_time:.3f} s: {exc}')
            return
        self._publish_if_changed(estimate)
        self.sample_done(sample_time)

    def _publish_if_changed(self, estimate: PayloadEstimate) -> None:
        """The update of the module docstring, once the estimate has converged."""
        if not estimate.converged or self.awaiting_update:
            return
        formation = self.formation
        known = formation.vehicle.payload
        payload = estimated_payload(estimate, self.options.min_mass)
        if not payload_differs(known, payload, self.mass_threshold, self.position_threshold):
            return
        if payload is None:
            what = 'payload released'
        else:
            what = f'payload {payload.mass:.3f} kg at [{_triple(np.asarray(payload.position))}] m'
        self.publish_update(dataclasses.replace(formation, vehicle=formation.vehicle.with_payload(payload)), what)

    # ----- diagnostics ------------------------------------------------------------------
    def report(self) -> tuple[str, str, dict[str, Any]]:
        estimate = self.core.estimate
        payload = estimated_payload(estimate, self.options.min_mass)
        known = self.formation.vehicle.payload
        values: dict[str, Any] = {
            'estimated_mass_kg': estimate.mass,
            'mass_std_kg': estimate.mass_std,
            'offset_m': _triple(estimate.offset),
            'offset_std_m': _triple(estimate.offset_std),
            'observable': ', '.join(
                f'{name}={flag}' for name, flag in zip(('mass', 'x', 'y', 'z'), estimate.observable, strict=True)
            ),
            'detected': estimate.detected,
            'converged': estimate.converged,
            'center_of_mass_shift_m': _triple(estimate.center_of_mass_shift),
            'assumption1': estimate.assumption1(),
            'assumption2': estimate.assumption2(),
            'formation_payload_kg': known.mass if known is not None else 0.0,
            'estimated_payload_kg': payload.mass if payload is not None else 0.0,
            'unpaired_odometry': len(self._states),
            'unpaired_wrenches': len(self._wrenches),
        }
        if self.samples == 0:
            return 'warn', 'waiting for odom and achieved_wrench of the same stamp', values
        if self.awaiting_update:
            return 'ok', f'formation update {self.last_update} published, waiting for it to come back', values
        if not estimate.converged:
            return 'ok', 'estimating', values
        return 'ok', f'converged: {estimate.mass:+.3f} kg against formation v{self.formation.version}', values


def _remember(pending: dict[float, Any], sample_time: float, value: Any) -> None:
    """Keep ``value`` for its partner, forgetting the oldest beyond :data:`PAIRING_HISTORY`."""
    pending[sample_time] = value
    while len(pending) > PAIRING_HISTORY:
        del pending[next(iter(pending))]


def main(args: list[str] | None = None) -> int:
    """Entry point: ``ros2 run modular_vtol_allocator payload_estimator --ros-args --params-file FILE``."""
    return run_node(PayloadEstimatorNode, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
