"""The closed loop of the estimation tests and bench, on the public pieces only, and their flights.

:class:`~modular_vtol_allocator.control.controller.PoseController` and
:class:`~modular_vtol_allocator.allocation.allocator.Allocator` at 200 Hz, the
:class:`~modular_vtol_sim.plant.dynamics.Plant` at 1 kHz with the commands held in
between, as ``run_closed_loop`` does, plus what that loop cannot do mid-flight:

* :meth:`HoverLoop.pick_up`: the plant picks up a payload at rest
  (``Plant.apply_event(AttachPayload(...))``: momentum conserved, the actual module
  inputs carried over, the time running on).
* :meth:`HoverLoop.fail`: inputs held at a value from now on (``ActuatorModel.fix_inputs``).
* :meth:`HoverLoop.use_control_vehicle`: controller and allocator rebuilt for another
  vehicle model (the controller's integral kept).

Odometry is that of the reference point, the control vehicle's centre of mass, which is
a fixed point of the structure (the plant integrates the loaded centre of mass): the
controller, the allocator's wrench and the estimators all refer to it.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from modular_vtol_allocator.allocation.allocator import Allocator
from modular_vtol_allocator.control.controller import (
    DEFAULT_GAINS,
    STATE_SIZE,
    ControllerGains,
    PoseController,
    PoseSetpoint,
    select_mode,
)
from modular_vtol_allocator.estimation.failure_detection import (
    ActuatorFault,
    FaultDetector,
    FaultDetectorOptions,
    with_fault,
)
from modular_vtol_allocator.estimation.payload import PayloadEstimate, PayloadEstimator
from modular_vtol_allocator.reconfiguration.replanner import declare_failures
from modular_vtol_model import load_vehicle
from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
from modular_vtol_model.model.reconfiguration import FlightFormation
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.vehicle import Payload, Vehicle
from modular_vtol_model.model.yaml_fields import read_yaml_file
from modular_vtol_sim.plant.actuators import ActuatorOptions
from modular_vtol_sim.plant.disturbances import DisturbanceSet, GustDisturbance
from modular_vtol_sim.plant.dynamics import Plant
from modular_vtol_sim.plant.events import AttachPayload
from modular_vtol_sim.plant.scenario import load_scenario

#: Plant step (s) and plant steps per controller tick: 1 kHz and 200 Hz.
PLANT_STEP = 1e-3
STEPS_PER_TICK = 5
#: The most ticks :meth:`HoverLoop.run` may take commands late.
LATE_TICKS = 8


def shifted(state: RigidBodyState, offset: NDArray[np.float64]) -> RigidBodyState:
    """The state of the structure's point ``offset`` (body FRD, m) from the point ``state``
    describes: ``p + R offset``, ``v + R (w x offset)``, the same R and w."""
    rotation, omega = state.rotation, state.angular_velocity
    return RigidBodyState(
        position=state.position + rotation @ offset,
        velocity=state.velocity + rotation @ np.cross(omega, offset),
        rotation=rotation,
        angular_velocity=omega,
    )


@dataclass(frozen=True, eq=False)
class Tick:
    """What an observer sees at one controller tick.

    Attributes:
        time: s.
        odometry: the reference point's state (world NED, body FRD).
        commands: (N, 4) the allocator's commands sent now, held until the next tick.
        achieved_wrench: (6,) the allocator's ``B_FA K(T_hov) u``, body FRD of the control vehicle.
        status: the allocator's status.
    """

    time: float
    odometry: RigidBodyState
    commands: NDArray[np.float64]
    achieved_wrench: NDArray[np.float64]
    status: str


class HoverLoop:
    """Hover at ``setpoint`` with a plant of ``plant_vehicle`` flown for ``control_vehicle``.

    The two vehicles share the structure frame (module positions and yaws).
    """

    def __init__(
        self,
        plant_vehicle: Vehicle,
        control_vehicle: Vehicle,
        setpoint: PoseSetpoint,
        actuators: ActuatorOptions | None = None,
        disturbances: DisturbanceSet | None = None,
        gains: ControllerGains = DEFAULT_GAINS,
    ) -> None:
        self.setpoint = setpoint
        self.gains = gains
        self.tick = STEPS_PER_TICK * PLANT_STEP
        self.use_control_vehicle(control_vehicle)
        start = self._plant_state(RigidBodyState.at_rest(setpoint.position), plant_vehicle)
        self.plant = Plant(
            plant_vehicle, dt=PLANT_STEP, actuators=actuators, disturbances=disturbances, initial_state=start
        )
        self.saturated_ticks = 0
        self._sent: collections.deque[NDArray[np.float64]] = collections.deque(maxlen=LATE_TICKS + 1)

    def use_control_vehicle(self, vehicle: Vehicle) -> None:
        """Controller and allocator for ``vehicle`` (whose centre of mass must stay the reference point)."""
        mode = select_mode(vehicle, self.gains.mode)
        previous = getattr(self, 'controller', None)
        self.controller = PoseController(vehicle, mode, self.gains)
        if previous is not None:
            self.controller.integral = previous.integral.copy()
        self.allocator = Allocator(vehicle, mode=mode.value)
        self.control_vehicle = vehicle

    def _plant_state(self, reference: RigidBodyState, vehicle: Vehicle) -> RigidBodyState:
        """The state of ``vehicle``'s centre of mass for the reference point's state."""
        return shifted(reference, vehicle.center_of_mass - self.control_vehicle.center_of_mass)

    def odometry(self) -> RigidBodyState:
        """The reference point's state now."""
        return shifted(self.plant.state, self.control_vehicle.center_of_mass - self.plant.vehicle.center_of_mass)

    def pick_up(self, payload: Payload) -> None:
        """From now on the plant's vehicle carries ``payload`` (structure frame), picked up at rest."""
        self.plant.apply_event(AttachPayload(payload))

    def fail(self, fixed_inputs: Mapping[int, float]) -> None:
        """Hold entries ``4 i + j`` of the plant's inputs at their values from now on."""
        self.plant.actuators.fix_inputs(fixed_inputs)

    def run(
        self, duration: float, observer: Callable[[Tick], None] | None = None, late: Callable[[], int] | None = None
    ) -> bool:
        """Fly ``duration`` s (whole ticks); False if the plant diverged. ``late`` gives, each
        tick, how many ticks late the plant takes the commands (the plant of a free-running
        graph runs a command from its next step, a loaded machine later): it runs the
        commands sent that many ticks before (the oldest kept, at most :data:`LATE_TICKS`)."""
        ticks = int(round(duration / self.tick))
        vector = np.empty(STATE_SIZE)
        saturated = False
        for _ in range(ticks):
            odometry = self.odometry()
            vector[0:3], vector[3:6] = odometry.position, odometry.velocity
            vector[6:15], vector[15:18] = odometry.rotation.reshape(-1), odometry.angular_velocity
            wrench = self.controller.update_state(vector, self.setpoint, self.tick, saturated)
            result = self.allocator.allocate(wrench)
            saturated = result.status == 'saturated'
            self.saturated_ticks += saturated
            self._sent.appendleft(result.commands)
            self.plant.set_commands(self._sent[min(late(), len(self._sent) - 1)] if late else result.commands)
            if observer is not None:
                observer(Tick(self.plant.time, odometry, result.commands, result.achieved_wrench, str(result.status)))
            if not self.plant.advance(STEPS_PER_TICK):
                return False
        return True

    def position_error(self) -> float:
        """|p - p*| of the reference point (m)."""
        return float(np.linalg.norm(self.odometry().position - self.setpoint.position))


# ----- the flights of the tests and the bench -------------------------------------------

REPO = Path(__file__).resolve().parents[2]
#: planar3, the paper's triangle (config/vehicles/planar3.yaml).
PLANAR3 = load_vehicle(REPO / 'config' / 'vehicles' / 'planar3.yaml')
#: A vehicle that survives any single stopped fan (failure analysis, ``thrust_lost``): a
#: ring of 8 prototype modules at r = 0.7 m with the thrust range widened to 6 N. No
#: formation of prototype modules (T_bar = 1.2 N) with distinct thrust columns does.
RING8 = ring(dataclasses.replace(PROTOTYPE_MODULE, thrust_range=6.0), 8, 0.7)
#: The shipped gust scenario: its gusts (GustDisturbance, seed 7) and actuators.
GUSTS = load_scenario(REPO / 'config' / 'scenarios' / 'gusts.yaml')


def _scenario_gust() -> GustDisturbance:
    (gust,) = GUSTS.disturbances
    assert isinstance(gust, GustDisturbance)
    return gust


GUST = _scenario_gust()
#: The detector's noise model: the gust scenario's standard deviations; its actuators.
GUST_NOISE = FaultDetectorOptions(
    force_std=GUST.force_std,
    torque_std=GUST.torque_std,
    thrust_time_constant=GUSTS.actuators.thrust_time_constant,
    vane_rate_limit=GUSTS.actuators.vane_rate_limit,
)
SETPOINT = PoseSetpoint.level([0.0, 0.0, -1.0])


def gusts(seed: int = GUST.seed) -> DisturbanceSet:
    """The gust scenario's disturbance with another seed if asked."""
    return DisturbanceSet([dataclasses.replace(GUST, seed=seed)])


def fly_pick_up(
    mass: float,
    offset: NDArray[np.float64],
    controller_knows_mass: bool,
    pick_up_time: float = 1.0,
    after: float = 4.0,
    disturbances: DisturbanceSet | None = None,
) -> tuple[list[PayloadEstimate], HoverLoop]:
    """planar3 hovers, picks up ``mass`` (kg) at ``offset`` (m, structure FRD from the
    nominal centre of mass) at ``pick_up_time``, hovers ``after`` s more, with the gust
    scenario's actuators; the payload estimate (nominal vehicle, from t = 0) at every tick.

    ``controller_knows_mass``: from the pick-up, controller and allocator use the nominal
    geometry with the payload's mass at the nominal centre of mass (T_hov and thrust box
    at the loaded hover thrust), since planar3's nominal thrust box may not lift it.
    """
    loop = HoverLoop(PLANAR3, PLANAR3, SETPOINT, actuators=GUSTS.actuators, disturbances=disturbances)
    estimator = PayloadEstimator(PLANAR3)
    estimates: list[PayloadEstimate] = []

    def observe(tick: Tick) -> None:
        estimates.append(estimator.update(tick.time, tick.odometry, tick.achieved_wrench))

    assert loop.run(pick_up_time, observe)
    loop.pick_up(Payload(mass=mass, position=PLANAR3.center_of_mass + offset))
    if controller_knows_mass:
        loop.use_control_vehicle(PLANAR3.with_payload(Payload(mass, PLANAR3.center_of_mass.copy())))
    assert loop.run(after, observe)
    return estimates, loop


def convergence_time(estimates: list[PayloadEstimate], pick_up_time: float) -> float:
    """Time from the pick-up to the start of the last unbroken run of converged estimates;
    inf if the last estimate is not converged, nan if the flag never dropped after the pick-up."""
    after = [e for e in estimates if e.time > pick_up_time]
    unconverged = [k for k, e in enumerate(after) if not e.converged]
    if not unconverged:
        return math.nan
    if unconverged[-1] == len(after) - 1:
        return math.inf
    return after[unconverged[-1] + 1].time - pick_up_time


@dataclass(eq=False)
class FaultRun:
    """A flight with a fault: the detector, the loop, the fault declared at each tick after
    the declaration, and the fault time (s)."""

    detector: FaultDetector
    loop: HoverLoop
    faults: list[ActuatorFault]
    fault_time: float


def fly_fault(
    vehicle: Vehicle,
    fixed_inputs: Mapping[int, float],
    after: float,
    reconfigure: bool,
    fault_time: float = 2.0,
    disturbances: DisturbanceSet | None = None,
    options: FaultDetectorOptions = GUST_NOISE,
) -> FaultRun:
    """Gusty hover (the gust scenario's, by default), inputs held from ``fault_time``,
    ``after`` s more; with ``reconfigure`` the declared fault is given to the allocator."""
    loop = HoverLoop(vehicle, vehicle, SETPOINT, actuators=GUSTS.actuators, disturbances=disturbances or gusts())
    detector = FaultDetector(vehicle, options)
    faults: list[ActuatorFault] = []

    def observe(tick: Tick) -> None:
        fault = detector.update(tick.time, tick.odometry, tick.commands)
        if fault is not None:
            if not faults and reconfigure:
                fault.reconfigure(loop.allocator)
            faults.append(fault)

    assert loop.run(fault_time, observe)
    assert not detector.alarm, 'alarm before the fault'
    loop.fail(fixed_inputs)
    assert loop.run(after, observe)
    return FaultRun(detector, loop, faults, fault_time)


def gusty_hover(
    vehicle: Vehicle, duration: float, seed: int = GUST.seed, options: FaultDetectorOptions = GUST_NOISE
) -> tuple[FaultDetector, float]:
    """Fault-free gusty hover for ``duration`` s: the detector and the largest significance it saw (sigma)."""
    loop = HoverLoop(vehicle, vehicle, SETPOINT, actuators=GUSTS.actuators, disturbances=gusts(seed))
    detector = FaultDetector(vehicle, options)
    peak = 0.0

    def observe(tick: Tick) -> None:
        nonlocal peak
        detector.update(tick.time, tick.odometry, tick.commands)
        peak = max(peak, float(detector.significance.max()))

    assert loop.run(duration, observe)
    return detector, peak


def graph_options() -> FaultDetectorOptions:
    """The detector's settings in a graph: those of the node's parameter file
    (config/params/failure_detector.yaml; the scenario's actuators, the command timing)."""
    values = read_yaml_file(REPO / 'config' / 'params' / 'failure_detector.yaml')['/**']['ros__parameters']
    names = (
        'filter_time_constant', 'baseline_time_constant', 'threshold', 'persistence', 'min_fit', 'isolation_margin',
        'held_isolation_margin', 'held_confirmation_time', 'stopped_fraction', 'value_memory',
        'thrust_time_constant', 'vane_rate_limit', 'learning_time',
    )  # fmt: skip
    return FaultDetectorOptions(
        force_std=tuple(values['force_std']),
        torque_std=tuple(values['torque_std']),
        command_lag=int(values['command_lag']),
        **{name: float(values[name]) for name in names},
    )


#: The scenario of the graph's reconfiguration flight (config/scenarios/reconfigure.yaml on
#: config/vehicles/ring8.yaml): RING8 carrying 0.5 kg 5 cm forward of its centre.
LOADED_RING8 = RING8.with_payload(Payload(0.5, np.array([0.05, 0.0, 0.0])))


@dataclass(eq=False)
class GraphFaultRun:
    """:func:`fly_fault_as_in_a_graph`: every fault declared (in order), the detector watching
    at the end, the loop, the fault time (s) and the largest significance the detectors
    re-armed after a declaration saw (sigma)."""

    declared: list[ActuatorFault]
    detector: FaultDetector
    loop: HoverLoop
    fault_time: float
    peak_after: float


def fly_fault_as_in_a_graph(
    vehicle: Vehicle,
    fixed_inputs: Mapping[int, float],
    options: FaultDetectorOptions,
    seed: int,
    fault_time: float = 1.0,
    after: float = 3.0,
    late: tuple[int, int] = (1, 3),
    update_ticks: int = 2,
    replan_ticks: int = 8,
) -> GraphFaultRun:
    """Gusty hover (seed ``seed``), inputs held from ``fault_time``, ``after`` s more, with
    the detector, the formation updates and the allocator timed as in a free-running graph
    under load: the detector takes the commands as sent while the plant runs each
    ``late`` (lowest, highest) ticks late (drawn each tick, seeded); each declared fault's
    formation reaches the detector ``update_ticks`` after the declaration (a detector for
    it takes over, as the node's does) and the allocator ``replan_ticks`` after."""
    loop = HoverLoop(vehicle, vehicle, SETPOINT, actuators=GUSTS.actuators, disturbances=gusts(seed))
    jitter = np.random.default_rng(seed)
    detector = FaultDetector.for_formation(FlightFormation(vehicle), options)
    declared: list[ActuatorFault] = []
    updates: list[tuple[int, FlightFormation]] = []  # (tick of the declaration, the formation holding it)
    ticks, peak, rearmed = 0, 0.0, False

    def observe(tick: Tick) -> None:
        nonlocal detector, ticks, peak, rearmed
        ticks += 1
        for declared_at, formation in updates:
            if ticks - declared_at == replan_ticks:
                declare_failures(loop.allocator, formation)
            if ticks - declared_at == update_ticks:
                successor = FaultDetector.for_formation(formation, options)
                successor.take_over(detector)
                detector, rearmed = successor, True
        fault = detector.update(tick.time, tick.odometry, tick.commands)
        if rearmed:
            peak = max(peak, float(detector.significance.max()))
        if fault is not None and (not declared or fault.time != declared[-1].time):
            declared.append(fault)
            formation = with_fault(updates[-1][1] if updates else FlightFormation(vehicle), fault)
            updates.append((ticks, dataclasses.replace(formation, version=len(declared))))

    def lateness() -> int:
        return int(jitter.integers(late[0], late[1] + 1))

    assert loop.run(fault_time, observe, lateness)
    assert not declared and not detector.alarm, 'alarm before the fault'
    loop.fail(fixed_inputs)
    assert loop.run(after, observe, lateness)
    return GraphFaultRun(declared, detector, loop, fault_time, peak)
