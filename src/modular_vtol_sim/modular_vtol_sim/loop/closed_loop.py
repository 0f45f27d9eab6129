"""Headless closed loop: controller -> allocator -> actuators -> eq. (9), in one process, no DDS.

The same pure pieces the nodes use: :class:`~modular_vtol_allocator.control.controller.PoseController`
runs at ``gains.rate`` (200 Hz by default; the plant steps per tick are
``round(1 / (rate * time_step))``), the allocator solves FA-/VT-CCAP on each controller
tick, and the plant steps at ``scenario.time_step`` (1 ms) with the commands held in
between, as fast as the machine allows. The controller sees the true state (no sensor
model) and the allocator's status of the previous tick drives its anti-windup.

>>> import numpy as np
>>> from modular_vtol_model.model.module import ModuleParams
>>> from modular_vtol_model.model.vehicle import Vehicle
>>> from modular_vtol_sim.plant.scenario import scenario_from_mapping
>>> m = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.204, k_lift_yaw=0.082)
>>> planar3 = Vehicle.from_formation(m, psi=[0, -2 * np.pi / 3, 2 * np.pi / 3], r=[0.7] * 3, h=[0] * 3)
>>> push = scenario_from_mapping({'duration': 2.0, 'disturbances': [{'type': 'step', 'force': [0, 1, 0]}]})
>>> s = run_closed_loop(planar3, push).summary      # 1 N east from t = 0 (world NED)
>>> s['mode'], s['diverged'], s['saturated_fraction'], s['max_attitude_error_deg'] < 0.1
('fa', False, 0.0, True)

A run never raises for divergence: it stops, and ``summary['diverged']`` says so.

**Events** of the scenario (a payload picked up, a module docked, a fan stopped, ...)
happen in the plant at their times (:class:`~modular_vtol_sim.plant.dynamics.Plant`).
By default the controller and the allocator are not told: they fly on for the vehicle
they know, as they would until an estimator or a fault detector spoke (and after a dock
or an undock their commands no longer fit the plant, which refuses them and holds the
last ones). With ``informed`` they get each event's formation update
(:meth:`~modular_vtol_sim.plant.scenario.Scenario.formations`) at the first controller
tick at or after it: a controller and an allocator for the new formation (built before
the run), the integral and the allocator's last commands carried over, the failures
declared (:func:`~modular_vtol_allocator.reconfiguration.replanner.declare_failures`), as
the controller and allocator nodes do on a formation update. The recorded position is
that of the centre of mass, which jumps when a part joins or leaves.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, cast

import numpy as np
from numpy.typing import NDArray

from modular_vtol_allocator.control.controller import (
    AUTO_MODE,
    DEFAULT_GAINS,
    STATE_SIZE,
    ControllerGains,
    ControlMode,
    PoseController,
    select_mode,
)
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.reconfiguration import FlightFormation
from modular_vtol_model.model.vehicle import Vehicle
from modular_vtol_sim.loop import metrics
from modular_vtol_sim.plant.dynamics import Plant
from modular_vtol_sim.plant.scenario import Scenario

if TYPE_CHECKING:
    from modular_vtol_allocator.allocation.allocator import Allocator as ProjectAllocator

#: Part of a controller tick ignored when the duration is rounded up to whole ticks:
#: absorbs the round-off of ``duration / tick`` (10 s / 5 ms is 2000.0000000000002).
TICK_ROUNDING = 1e-9


class AllocationResult(Protocol):
    """What :meth:`Allocator.allocate` returns (modular_vtol_allocator.allocation.allocator)."""

    @property
    def status(self) -> str: ...  # read-only, so that a str subclass (AllocationStatus) fits

    commands: NDArray[np.float64]  # (N, 4) [T, alpha_x, alpha_y, alpha_z]
    achieved_wrench: NDArray[np.float64]  # (6,) body FRD
    residual: float


class Allocator(Protocol):
    """The allocator interface the loop needs."""

    def allocate(self, wrench: NDArray[np.float64]) -> AllocationResult: ...


def default_allocator(vehicle: Vehicle, mode: ControlMode) -> Allocator:
    """The project's allocator (``modular_vtol_allocator.allocation.allocator.Allocator``) in ``mode``."""
    from modular_vtol_allocator.allocation.allocator import Allocator as ProjectAllocator

    return ProjectAllocator(vehicle, mode=mode.value)


@dataclass(eq=False)
class InformedControl:
    """What an informed run swaps in when its plant applies an event: the controller and
    the project's allocator for the formation after it (failures declared)."""

    formation: FlightFormation
    controller: PoseController
    allocator: ProjectAllocator

    def take_over(self, controller: PoseController, allocator: Any) -> tuple[PoseController, Any]:
        """This controller and allocator, from those flown until now (the project's
        allocator): the integral carried over, and the last commands when the module
        count stays (the allocator's rate limits go on from them)."""
        self.controller.integral = controller.integral.copy()
        if self.allocator.n_modules == allocator.n_modules:
            self.allocator.reset(allocator.last_commands())
        return self.controller, self.allocator


def informed_controls(
    formations: tuple[FlightFormation, ...], requested: str, gains: ControllerGains
) -> list[InformedControl]:
    """The controller and allocator of each formation, in ``requested`` mode (or the one it supports).

    Raises:
        ModelError: a formation supports neither control mode (or not the one asked).
    """
    from modular_vtol_allocator.reconfiguration.replanner import declare_failures

    controls = []
    for formation in formations:
        mode = select_mode(formation.vehicle, requested)
        allocator = cast('ProjectAllocator', default_allocator(formation.vehicle, mode))
        declare_failures(allocator, formation)
        controls.append(InformedControl(formation, PoseController(formation.vehicle, mode, gains), allocator))
    return controls


@dataclass(eq=False)
class SimulationResult:
    """Time series at the controller ticks and the summary of a run.

    Attributes (K samples):
        time: (K,) s.
        position: (K, 3) world NED (m).
        velocity: (K, 3) world NED (m/s).
        rotation: (K, 3, 3) body FRD -> world NED.
        attitude_error_deg: (K,) angle between R and the setpoint's R* (deg).
        tilt_deg: (K,) angle between body z and world z (deg).
        commands: (K, N, 4) allocator commands [T (N), alpha (rad) x3].
        desired_wrench: (K, 6) controller output, body FRD (N, N m).
        achieved_wrench: (K, 6) allocator's achieved wrench (linear model), body FRD.
        true_wrench: (K, 6) plant's [f_c; tau_c] (eq. 2 with actual thrust), body FRD.
        disturbance: (K, 6) [f_d world NED (N); tau_d body FRD (N m)].
        saturated: (K,) allocator status was 'saturated'.
        setpoint: (3,) world NED (m).
        summary: see :func:`summarise`.
    """

    time: NDArray[np.float64]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    rotation: NDArray[np.float64]
    attitude_error_deg: NDArray[np.float64]
    tilt_deg: NDArray[np.float64]
    commands: NDArray[np.float64]
    desired_wrench: NDArray[np.float64]
    achieved_wrench: NDArray[np.float64]
    true_wrench: NDArray[np.float64]
    disturbance: NDArray[np.float64]
    saturated: NDArray[np.bool_]
    setpoint: NDArray[np.float64]
    summary: dict[str, Any] = field(default_factory=dict)


@dataclass(eq=False)
class PreparedRun:
    """The pieces of one closed-loop run, built by :func:`prepare_run` (shared by
    :func:`run_closed_loop` and the batched loop, :mod:`modular_vtol_sim.loop.batched`).

    Attributes:
        loaded: the vehicle carrying the scenario's payload (controller, allocator, plant).
        mode: the control mode.
        controller, allocator, plant: the three parts; the plant's failed inputs are held.
        steps_per_tick: plant steps per controller tick; tick: its length (s).
        n_ticks: controller ticks of the run (the duration rounded up to whole ticks).
    """

    scenario: Scenario
    loaded: Vehicle
    mode: ControlMode
    controller: PoseController
    allocator: Allocator
    plant: Plant
    steps_per_tick: int
    tick: float
    n_ticks: int


def prepare_run(
    vehicle: Vehicle,
    scenario: Scenario,
    gains: ControllerGains = DEFAULT_GAINS,
    allocator: Allocator | None = None,
    duration: float | None = None,
    failed_inputs: Mapping[int, float] | None = None,
) -> PreparedRun:
    """The parts of :func:`run_closed_loop` (same arguments), ready to run."""
    loaded = scenario.vehicle_for(vehicle)
    plant = scenario.plant_of(loaded)
    requested = scenario.mode if scenario.mode != AUTO_MODE else gains.mode
    mode = select_mode(loaded, requested)
    controller = PoseController(loaded, mode, gains)
    alloc = allocator if allocator is not None else default_allocator(loaded, mode)
    if failed_inputs:
        plant.actuators.fix_inputs(failed_inputs)
    run_time = scenario.duration if duration is None else float(duration)
    steps_per_tick = max(1, int(round(1.0 / (gains.rate * plant.dt))))
    tick = steps_per_tick * plant.dt
    n_ticks = max(1, int(math.ceil(run_time / tick - TICK_ROUNDING)))
    return PreparedRun(scenario, loaded, mode, controller, alloc, plant, steps_per_tick, tick, n_ticks)


@dataclass(eq=False)
class Records:
    """What a run records at its controller ticks 0..K (K + 1 rows, NaN where not reached).

    Attributes:
        time: (K + 1,) s; state: (K + 1, 18) ``[p, v, R row-major, omega]`` (Plant.write_state);
        commands: (K + 1, N, 4); desired, achieved, true: (K + 1, 6) wrenches, body FRD;
        disturbance: (K + 1, 6) ``(f_d world NED, tau_d body FRD)`` at the tick;
        saturated: (K + 1,) flags.
    """

    time: NDArray[np.float64]
    state: NDArray[np.float64]
    commands: NDArray[np.float64]
    desired: NDArray[np.float64]
    achieved: NDArray[np.float64]
    true: NDArray[np.float64]
    disturbance: NDArray[np.float64]
    saturated: NDArray[np.bool_]

    @classmethod
    def empty(cls, ticks: int, n_modules: int, runs: int | None = None) -> Records:
        """Records of ``ticks`` ticks (``ticks + 1`` rows), NaN; with ``runs``, those of
        that many runs, run first: (runs, ticks + 1, ...)."""
        rows = (ticks + 1,) if runs is None else (runs, ticks + 1)
        return cls(
            np.full(rows, np.nan), np.full((*rows, STATE_SIZE), np.nan), np.full((*rows, n_modules, 4), np.nan),
            np.full((*rows, 6), np.nan), np.full((*rows, 6), np.nan), np.full((*rows, 6), np.nan),
            np.full((*rows, 6), np.nan), np.zeros(rows, dtype=bool),
        )  # fmt: skip


def run_closed_loop(
    vehicle: Vehicle,
    scenario: Scenario,
    gains: ControllerGains = DEFAULT_GAINS,
    allocator: Allocator | None = None,
    duration: float | None = None,
    failed_inputs: Mapping[int, float] | None = None,
    informed: bool | None = None,
) -> SimulationResult:
    """Simulate ``scenario`` for ``vehicle`` (its payload applied) in closed loop.

    Args:
        vehicle: the vehicle (the scenario's payload, if any, replaces its own).
        scenario: setpoint, initial state, disturbances, actuators, ground.
        gains: controller gains; ``gains.rate`` is the controller and allocator rate.
        allocator: an allocator for the payload-carrying vehicle; the project's by default.
        duration: overrides ``scenario.duration`` (s).
        failed_inputs: entries ``4 i + j`` of the plant's inputs held at a value from t = 0
            (a failure; see :meth:`ActuatorModel.fix_inputs`). Tell the allocator too.
        informed: tell the controller and the allocator of the scenario's events (see
            the module docstring); ``scenario.informed`` by default. The project's
            allocator is built for each formation, so neither ``allocator`` nor
            ``failed_inputs`` may be given with it.

    Raises:
        ModelError: the vehicle, or in an informed run a formation after an event,
            supports neither control mode (or not the one asked); or ``informed`` with
            ``allocator`` or ``failed_inputs``.
    """
    informed = scenario.informed if informed is None else informed
    if informed and scenario.events and (allocator is not None or failed_inputs):
        raise ModelError(
            f'{scenario.name}: an informed run builds the allocator of each formation after an event, so it takes'
            ' no allocator or failed inputs of its own (fly it uninformed, or give its failures as events)'
        )
    run = prepare_run(vehicle, scenario, gains, allocator, duration, failed_inputs)
    controller, alloc, plant, tick, n_ticks = run.controller, run.allocator, run.plant, run.tick, run.n_ticks
    setpoint = scenario.setpoint
    controls: list[InformedControl] = []
    if informed:
        requested = scenario.mode if scenario.mode != AUTO_MODE else gains.mode
        controls = informed_controls(scenario.formations(vehicle), requested, gains)
    told = 0  # events the controller and allocator were told of
    n_modules = max([run.loaded.n_modules] + [c.formation.vehicle.n_modules for c in controls])
    rec = Records.empty(n_ticks, n_modules)
    rec_t, rec_x, rec_u, rec_wd, rec_wa = rec.time, rec.state, rec.commands, rec.desired, rec.achieved
    rec_wt, rec_sat = rec.true, rec.saturated

    target_x, target_y, target_z = setpoint.position.tolist()
    threshold = scenario.divergence_threshold
    saturated = False
    diverged = False
    solve_time = 0.0
    samples = 0
    wall_start = time.perf_counter()
    for k in range(n_ticks + 1):
        state = rec_x[k]
        plant.write_state(state)
        rec_t[k] = plant.time
        rec_wt[k] = plant.true_wrench
        samples = k + 1
        error = math.hypot(state[0] - target_x, state[1] - target_y, state[2] - target_z)  # |p - p*|, NaN-safe below
        if plant.diverged or not error <= threshold:
            diverged = True
            break
        if k == n_ticks:
            break
        while told < min(len(controls), len(plant.events_applied)):
            controller, alloc = controls[told].take_over(controller, alloc)
            told += 1
        wrench = controller.update_state(state, setpoint, tick, saturated)
        t0 = time.perf_counter()
        result = alloc.allocate(wrench)
        solve_time += time.perf_counter() - t0
        saturated = result.status == metrics.SATURATED_STATUS
        commands = result.commands
        try:
            plant.set_commands(commands)
        except ValueError:  # a bad allocation never reaches the plant: hold the last commands
            saturated = True
        rec_u[k, : len(commands)] = commands  # fewer modules than recorded: NaN beyond
        rec_wd[k], rec_wa[k], rec_sat[k] = wrench, result.achieved_wrench, saturated
        plant.advance(run.steps_per_tick)
    wall = time.perf_counter() - wall_start
    rec.disturbance[:samples] = plant.disturbances.evaluate_grid(rec.time[:samples], tick)
    return simulation_result(run, rec, samples, diverged, solve_time, wall)


def simulation_result(
    run: PreparedRun, rec: Records, samples: int, diverged: bool, solve_time: float, wall: float
) -> SimulationResult:
    """The :class:`SimulationResult` of ``run`` from its first ``samples`` records.

    Args:
        diverged: the run stopped on divergence.
        solve_time: seconds spent allocating; wall: seconds of the loop (s).
    """
    sl = slice(0, samples)
    rot = rec.state[sl, 6:15].reshape(samples, 3, 3)
    setpoint = run.scenario.setpoint
    att = metrics.attitude_error_deg(rot, setpoint.rotation)
    tilt = metrics.tilt_deg(rot)
    result = SimulationResult(
        time=rec.time[sl], position=rec.state[sl, 0:3], velocity=rec.state[sl, 3:6], rotation=rot,
        attitude_error_deg=att, tilt_deg=tilt, commands=rec.commands[sl], desired_wrench=rec.desired[sl],
        achieved_wrench=rec.achieved[sl], true_wrench=rec.true[sl], disturbance=rec.disturbance[sl],
        saturated=rec.saturated[sl], setpoint=setpoint.position.copy(),
    )  # fmt: skip
    result.summary = summarise(result, diverged=diverged)
    duration = float(rec.time[samples - 1])
    result.summary.update(
        {
            'vehicle': run.loaded.name,
            'scenario': run.scenario.name,
            'mode': run.mode.value,
            'duration': duration,
            'controller_rate': 1.0 / run.tick,
            'time_step': run.plant.dt,
            'commands_clipped_by_plant': bool(run.plant.commands_clipped),
            'mean_allocation_time': solve_time / max(1, min(samples, run.n_ticks)),
            'wall_time': wall,
            'real_time_factor': duration / wall if wall > 0 else math.inf,
        }
    )
    return result


def summarise(result: SimulationResult, diverged: bool) -> dict[str, Any]:
    """Summary metrics of a run (definitions: :mod:`modular_vtol_sim.loop.metrics`).

    Keys: ``final_position_error`` (m), ``max_position_error`` (m),
    ``max_attitude_error_deg`` (deg, from the setpoint attitude), ``max_tilt_deg``,
    ``saturated_fraction`` (controller ticks whose allocation was saturated),
    ``saturated_intervals`` ([start, end] s), ``max_disturbance_force`` (N),
    ``diverged`` (position error over the threshold, or non-finite).
    """
    error = metrics.position_error(result.position, result.setpoint)
    finite = np.isfinite(error)
    sat = result.saturated[:-1] if len(result.saturated) > 1 else result.saturated
    return {
        'final_position_error': float(error[-1]) if finite[-1] else math.inf,
        'max_position_error': float(error[finite].max()) if finite.any() else math.inf,
        'max_attitude_error_deg': float(np.nanmax(result.attitude_error_deg)),
        'final_attitude_error_deg': float(result.attitude_error_deg[-1]),
        'max_tilt_deg': float(np.nanmax(result.tilt_deg)),
        'saturated_fraction': metrics.saturated_fraction(sat, empty=0.0),
        'saturated_intervals': metrics.saturated_intervals(result.time, result.saturated),
        'max_disturbance_force': float(np.nanmax(np.linalg.norm(result.disturbance[:, :3], axis=1))),
        'diverged': bool(diverged or not finite.all()),
    }
