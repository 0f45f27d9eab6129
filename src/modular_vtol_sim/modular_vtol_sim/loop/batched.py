"""Batched closed loop: B runs of :func:`~modular_vtol_sim.loop.closed_loop.run_closed_loop` advanced together.

A sweep's runs share the vehicle's module count, the plant step, the controller rate and
the duration; they differ in gusts, payloads and failures. :func:`run_batch` keeps their
states as (B, ...) arrays and makes each stage of a controller tick one compiled call
over the runs, each of which calls the single-run kernel of that stage, so every law
keeps its one home:

1. the controller, :func:`~modular_vtol_allocator.control.controller.pose_control`;
2. the allocator's fast path, ``minimum_norm_allocation`` of
   :mod:`modular_vtol_allocator.allocation.kernels`, on each run's own fast-path arrays;
3. the plant, :func:`~modular_vtol_sim.plant.actuators.hold_commands` then
   :func:`~modular_vtol_sim.plant.dynamics.advance_plant` for one tick.

A run is allocated by its own :meth:`Allocator.allocate` instead, as in the single-run
loop, when the fast path's answer is not exact (outside the box: a saturated tick), when
the run has failed inputs, or when its allocator is not the project's; the allocator's
warm start is first brought up to the fast-path answers it did not see. So each run's
:class:`~modular_vtol_sim.loop.closed_loop.SimulationResult` is ``run_closed_loop``'s to
round-off (tested to 1e-9); its ``wall_time`` is the batch's divided by B.

>>> from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
>>> from modular_vtol_sim.plant.scenario import Scenario
>>> vehicle = ring(PROTOTYPE_MODULE, 3, 0.7)
>>> results = run_batch([BatchRun(vehicle, Scenario(duration=0.2)) for _ in range(3)])
>>> [r.summary['diverged'] for r in results], results[0].position.shape
([False, False, False], (41, 3))
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from modular_vtol_allocator.allocation.allocator import EXACT_TOLERANCE
from modular_vtol_allocator.allocation.allocator import Allocator as ProjectAllocator
from modular_vtol_allocator.allocation.kernels import entry_point, minimum_norm_allocation
from modular_vtol_allocator.control.controller import (
    DEFAULT_GAINS,
    GAIN_ROWS,
    ControllerGains,
    ControlMode,
    pose_control,
)
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.vehicle import Vehicle
from modular_vtol_sim.loop import metrics
from modular_vtol_sim.loop.closed_loop import (
    Allocator,
    PreparedRun,
    Records,
    SimulationResult,
    prepare_run,
    simulation_result,
)
from modular_vtol_sim.plant.actuators import hold_commands
from modular_vtol_sim.plant.dynamics import advance_plant, body_state
from modular_vtol_sim.plant.scenario import Scenario


@dataclass(frozen=True, eq=False)
class BatchRun:
    """One run of a batch: the arguments of ``run_closed_loop`` that may differ between runs.

    Attributes:
        vehicle: the vehicle (the scenario's payload, if any, replaces its own).
        scenario: setpoint, initial state, disturbances, actuators, ground.
        allocator: an allocator for the payload-carrying vehicle; the project's by default.
        failed_inputs: plant inputs ``4 i + j`` held at a value from t = 0 (tell the allocator too).
    """

    vehicle: Vehicle
    scenario: Scenario
    allocator: Allocator | None = None
    failed_inputs: Mapping[int, float] | None = None


class _FastPath(NamedTuple):
    """The arrays ``minimum_norm_allocation`` takes of one project allocator (its fast path)."""

    rows: NDArray[np.int64]
    w0: NDArray[np.float64]
    pinv: NDArray[np.float64]
    range_gap: NDArray[np.float64]
    r0: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    free: NDArray[np.int64]
    gain: NDArray[np.float64]
    fa: NDArray[np.float64]
    template: NDArray[np.float64]


def _fast_path(allocator: Any) -> _FastPath | None:
    """The fast-path arrays of ``allocator`` if the batch may run its fast path itself: a
    project allocator without failed or stuck inputs (whose answers allocate() post-edits).

    These are the allocator's own (private) arrays, read once, as ``allocate`` passes them
    to the kernel; an allocator without them is simply allocated run by run.
    """
    if not isinstance(allocator, ProjectAllocator) or allocator.fixed_mask().any():
        return None
    try:
        a = allocator
        return _FastPath(a._rows, a._w0, a._pinv, a._range_gap, a._r0, a._free_lower, a._free_upper,
                         a._free_index, a._gain, a._fa, a._fixed_template)  # fmt: skip
    except AttributeError:
        return None


def _stack(parts: Sequence[NDArray[Any]], dtype: Any = np.float64) -> NDArray[Any]:
    return np.ascontiguousarray(np.stack(parts), dtype=dtype)


def _ragged(parts: Sequence[NDArray[Any]], dtype: Any) -> tuple[NDArray[Any], NDArray[np.int64]]:
    """``parts`` end to end and the offsets (B + 1,) of each in it."""
    offsets = np.zeros(len(parts) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([len(p) for p in parts])
    joined = np.concatenate([np.asarray(p, dtype=dtype) for p in parts]) if parts else np.zeros(0, dtype)
    return np.ascontiguousarray(joined), offsets


@njit(
    'boolean(boolean[::1], float64[:, ::1], float64[:, ::1], float64[:, :, ::1], float64[::1], float64,'
    ' boolean[::1], float64[:, ::1], float64[:, ::1], float64[:, ::1], float64[:, :, ::1], float64[:, ::1],'
    ' float64[::1], float64[::1], float64[:, :, ::1], boolean[::1], float64)',
    cache=True,
)
def control_batch(
    active: NDArray[np.bool_],
    states: NDArray[np.float64],
    setpoint_positions: NDArray[np.float64],
    setpoint_rotations: NDArray[np.float64],
    setpoint_yaws: NDArray[np.float64],
    dt: float,
    saturated: NDArray[np.bool_],
    integrals: NDArray[np.float64],
    new_integrals: NDArray[np.float64],
    wrenches: NDArray[np.float64],
    desired: NDArray[np.float64],
    gains: NDArray[np.float64],
    masses: NDArray[np.float64],
    gravities: NDArray[np.float64],
    inertias: NDArray[np.float64],
    fully_actuated: NDArray[np.bool_],
    max_tilt: float,
) -> bool:
    """:func:`pose_control` for every ``active`` run b on row b of each (B, ...) array; False if
    a run's input was not finite."""
    for b in range(active.shape[0]):
        if active[b] and not pose_control(
            states[b], setpoint_positions[b], setpoint_rotations[b], setpoint_yaws[b], dt, saturated[b],
            integrals[b], new_integrals[b], wrenches[b], desired[b], gains, masses[b], gravities[b],
            inertias[b], fully_actuated[b], max_tilt,
        ):  # fmt: skip
            return False
    return True


@njit(
    'void(boolean[::1], float64[:, ::1], int64[:, ::1], float64[:, ::1], float64[:, :, ::1], float64[:, :, ::1],'
    ' float64[:, ::1], float64[:, ::1], float64[:, ::1], int64[:, ::1], float64[:, ::1], float64[:, :, ::1],'
    ' float64, float64[:, ::1], float64[:, ::1], float64[:, :, ::1], float64[:, ::1], float64[::1])',
    cache=True,
)
def fast_path_batch(
    active: NDArray[np.bool_],
    targets: NDArray[np.float64],
    rows: NDArray[np.int64],
    w0: NDArray[np.float64],
    pinv: NDArray[np.float64],
    range_gap: NDArray[np.float64],
    r0: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    free: NDArray[np.int64],
    gain: NDArray[np.float64],
    fa: NDArray[np.float64],
    tolerance: float,
    template: NDArray[np.float64],
    full: NDArray[np.float64],
    commands: NDArray[np.float64],
    achieved: NDArray[np.float64],
    residual: NDArray[np.float64],
) -> None:
    """The allocator's fast path (``minimum_norm_allocation``) for every ``active`` run b on
    row b of each array (the allocator's as in :class:`_FastPath`); ``full`` starts from
    ``template``. ``residual[b]`` is the kernel's answer (a residual or its return code)."""
    for b in range(active.shape[0]):
        if active[b]:
            for c in range(full.shape[1]):
                full[b, c] = template[b, c]
            residual[b] = minimum_norm_allocation(
                targets[b], rows[b], w0[b], pinv[b], range_gap[b], r0[b], lower[b], upper[b], free[b], gain[b],
                fa[b], tolerance, full[b], commands[b], achieved[b],
            )  # fmt: skip


@njit(
    'void(boolean[::1], int64, float64[:, :, ::1], float64[:, ::1], float64[:, ::1], int64[::1], float64[::1],'
    ' int64[::1], boolean[::1], boolean[::1], boolean[::1], float64[::1], int64[::1], boolean[::1],'
    ' boolean[::1], boolean[::1], float64[::1], float64[:, ::1], float64[:, :, ::1], float64[:, ::1],'
    ' float64[::1], float64[::1], float64, float64[:, ::1], float64[:, ::1], float64[::1], float64[::1],'
    ' float64[:, ::1], float64[:, :, ::1], float64[:, ::1], float64[:, ::1], float64[:, ::1], int64[:, ::1],'
    ' float64[:, ::1], int64[::1], int64[::1], float64[:, ::1], float64[:, ::1], float64[:, ::1], int64[::1],'
    ' int64[::1], int64[::1])',
    cache=True,
)
def plant_batch(
    active: NDArray[np.bool_],
    steps: int,
    commands: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    fixed_index: NDArray[np.int64],
    fixed_value: NDArray[np.float64],
    fixed_offsets: NDArray[np.int64],
    held: NDArray[np.bool_],
    clipped: NDArray[np.bool_],
    settled: NDArray[np.bool_],
    start_time: NDArray[np.float64],
    plant_steps: NDArray[np.int64],
    on_ground: NDArray[np.bool_],
    disturbed: NDArray[np.bool_],
    ground: NDArray[np.bool_],
    ground_z: NDArray[np.float64],
    state: NDArray[np.float64],
    body_to_principal: NDArray[np.float64],
    inertia_moments: NDArray[np.float64],
    mass: NDArray[np.float64],
    gravity: NDArray[np.float64],
    dt: float,
    inputs: NDArray[np.float64],
    target: NDArray[np.float64],
    lag: NDArray[np.float64],
    vane_step: NDArray[np.float64],
    lift: NDArray[np.float64],
    fa: NDArray[np.float64],
    wrench: NDArray[np.float64],
    applied: NDArray[np.float64],
    items: NDArray[np.float64],
    term_bounds: NDArray[np.int64],
    sinusoids: NDArray[np.float64],
    item_offsets: NDArray[np.int64],
    sinusoid_offsets: NDArray[np.int64],
    last_evaluation: NDArray[np.float64],
    phasor_values: NDArray[np.float64],
    phasor_turn: NDArray[np.float64],
    phasor_grid_index: NDArray[np.int64],
    phasor_rotations: NDArray[np.int64],
    done: NDArray[np.int64],
) -> None:
    """One tick of the plant for every ``active`` run b: :func:`hold_commands` of its
    ``commands[b]`` (``held[b]`` False when not finite, the previous ones kept), then
    :func:`advance_plant` for ``steps`` steps on row b (its disturbance table and phasors
    the slices ``item_offsets[b]:item_offsets[b + 1]`` and ``sinusoid_offsets[b]:...``,
    its failed inputs those of ``fixed_offsets``); ``done[b]`` the steps it took."""
    for b in range(active.shape[0]):
        if not active[b]:
            continue
        f0, f1 = fixed_offsets[b], fixed_offsets[b + 1]
        finite, was_clipped, now_settled = hold_commands(
            commands[b].ravel(), lower[b], upper[b], fixed_index[f0:f1], fixed_value[f0:f1], target[b], inputs[b]
        )
        held[b] = finite
        if finite:
            clipped[b], settled[b] = was_clipped, now_settled
        i0, i1, s0, s1 = item_offsets[b], item_offsets[b + 1], sinusoid_offsets[b], sinusoid_offsets[b + 1]
        moments = (inertia_moments[b, 0], inertia_moments[b, 1], inertia_moments[b, 2])
        done[b], settled[b], on_ground[b] = advance_plant(
            steps, start_time[b], plant_steps[b], settled[b], on_ground[b], disturbed[b], ground[b], ground_z[b],
            state[b], body_to_principal[b], moments, mass[b], gravity[b], dt, inputs[b], target[b], lag[b],
            vane_step[b], lift[b], fa[b], wrench[b], applied[b], items[i0:i1], term_bounds[i0:i1],
            sinusoids[s0:s1], last_evaluation[b], phasor_values[s0:s1], phasor_turn[s0:s1],
            phasor_grid_index[i0:i1], phasor_rotations[i0:i1],
        )  # fmt: skip


@njit('void(float64[:, ::1], float64[:, :, ::1], boolean[::1], float64[:, ::1])', cache=True)
def states_batch(
    state: NDArray[np.float64], body_to_principal: NDArray[np.float64], principal: NDArray[np.bool_],
    out: NDArray[np.float64],
) -> None:  # fmt: skip
    """:func:`body_state` of every run b into ``out[b]``."""
    for b in range(state.shape[0]):
        body_state(state[b], body_to_principal[b], principal[b], out[b])


#: The kernels above, called without numba's dispatch (dozens of arguments each).
_control_batch = entry_point(control_batch)
_fast_path_batch = entry_point(fast_path_batch)
_plant_batch = entry_point(plant_batch)
_states_batch = entry_point(states_batch)


class _Plants:
    """The runs' plants as (B, ...) arrays (copies of each :class:`Plant`'s kernel arrays)."""

    def __init__(self, runs: Sequence[PreparedRun]) -> None:
        plants = [run.plant for run in runs]
        bodies = [p.body_arrays for p in plants]
        disturbances = [p.disturbance_arrays() for p in plants]
        self.dt = plants[0].dt
        self.lower = _stack([p.actuators.flat_bounds[0] for p in plants])
        self.upper = _stack([p.actuators.flat_bounds[1] for p in plants])
        fixed = [p.actuators.fixed_inputs for p in plants]
        self.fixed_index, self.fixed_offsets = _ragged([f[0] for f in fixed], np.int64)
        self.fixed_value, _ = _ragged([f[1] for f in fixed], np.float64)
        self.held = np.ones(len(plants), dtype=bool)
        self.clipped = np.array([p.actuators.clipped for p in plants])
        self.settled = np.array([p.actuators.settled for p in plants])
        self.start_time = np.array([p.time for p in plants])
        self.steps = np.array([p.steps for p in plants], dtype=np.int64)
        self.on_ground = np.array([p.on_ground for p in plants])
        self.disturbed = np.array([p.disturbances.active for p in plants])
        self.ground = np.array([p.ground is not None for p in plants])
        self.ground_z = np.array([0.0 if p.ground is None else p.ground.height for p in plants])
        self.principal = np.array([p.body.principal_axes is not None for p in plants])
        self.state = _stack([b.state for b in bodies])
        self.body_to_principal = _stack([b.body_to_principal for b in bodies])
        self.inertia_moments = _stack([np.array(b.inertia_moments) for b in bodies])
        self.mass = np.array([b.mass for b in bodies], dtype=np.float64)
        self.gravity = np.array([b.gravity for b in bodies], dtype=np.float64)
        self.inputs = _stack([b.inputs for b in bodies])
        self.target = _stack([b.target for b in bodies])
        self.lag = np.array([b.lag for b in bodies], dtype=np.float64)
        self.vane_step = np.array([b.vane_step for b in bodies], dtype=np.float64)
        self.lift = _stack([b.lift for b in bodies])
        self.fa = _stack([b.fa for b in bodies])
        self.wrench = _stack([b.wrench for b in bodies])
        self.applied = _stack([b.applied for b in bodies])
        self.items, self.item_offsets = _ragged([d.items for d in disturbances], np.float64)
        self.term_bounds, _ = _ragged([d.term_bounds for d in disturbances], np.int64)
        self.sinusoids, self.sinusoid_offsets = _ragged([d.sinusoids for d in disturbances], np.float64)
        self.last_evaluation = _stack([d.last_evaluation for d in disturbances])
        self.phasor_values, _ = _ragged([d.phasor_values for d in disturbances], np.float64)
        self.phasor_turn, _ = _ragged([d.phasor_turn for d in disturbances], np.float64)
        self.phasor_grid_index, _ = _ragged([d.phasor_grid_index for d in disturbances], np.int64)
        self.phasor_rotations, _ = _ragged([d.phasor_rotations for d in disturbances], np.int64)
        self.done = np.zeros(len(plants), dtype=np.int64)

    def time(self) -> NDArray[np.float64]:
        """(B,) each plant's time, as :attr:`Plant.time` (s)."""
        return self.start_time + self.steps * self.dt

    def tick(self, active: NDArray[np.bool_], steps: int, commands: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Hold ``commands`` (B, N, 4) and advance the ``active`` runs ``steps`` steps; returns
        (B,) the active runs whose commands were not finite (held: the previous ones)."""
        _plant_batch(
            active, steps, commands, self.lower, self.upper, self.fixed_index, self.fixed_value, self.fixed_offsets,
            self.held, self.clipped, self.settled, self.start_time, self.steps, self.on_ground, self.disturbed,
            self.ground, self.ground_z, self.state, self.body_to_principal, self.inertia_moments, self.mass,
            self.gravity, self.dt, self.inputs, self.target, self.lag, self.vane_step, self.lift, self.fa,
            self.wrench, self.applied, self.items, self.term_bounds, self.sinusoids, self.item_offsets,
            self.sinusoid_offsets, self.last_evaluation, self.phasor_values, self.phasor_turn,
            self.phasor_grid_index, self.phasor_rotations, self.done,
        )  # fmt: skip
        self.steps[active] += self.done[active]
        return active & ~self.held


class _Controllers:
    """The runs' controllers as (B, ...) arrays (all with the batch's gains)."""

    def __init__(self, runs: Sequence[PreparedRun], gains: ControllerGains) -> None:
        controllers = [run.controller for run in runs]
        setpoints = [run.scenario.setpoint for run in runs]
        self.gains = np.array([getattr(gains, name) for name in GAIN_ROWS], dtype=np.float64)
        self.max_tilt = float(gains.max_tilt)
        self.mass = np.array([c.mass for c in controllers], dtype=np.float64)
        self.gravity = np.array([c.gravity for c in controllers], dtype=np.float64)
        self.inertia = _stack([c.inertia for c in controllers])
        self.fully_actuated = np.array([c.mode is ControlMode.FULLY_ACTUATED for c in controllers])
        self.setpoint_position = _stack([s.position for s in setpoints])
        self.setpoint_rotation = _stack([s.rotation for s in setpoints])
        self.setpoint_yaw = np.array([s.yaw for s in setpoints])
        self.integral = _stack([c.integral for c in controllers])
        self.new_integral = np.zeros_like(self.integral)
        self.desired = np.zeros((len(controllers), 3, 3))

    def update(
        self, active: NDArray[np.bool_], states: NDArray[np.float64], dt: float, saturated: NDArray[np.bool_],
        wrenches: NDArray[np.float64],
    ) -> None:  # fmt: skip
        """One controller step of the ``active`` runs into ``wrenches`` (B, 6).

        Raises:
            ValueError: a run's state was not finite (as :meth:`PoseController.update_state`).
        """
        if not _control_batch(
            active, states, self.setpoint_position, self.setpoint_rotation, self.setpoint_yaw, dt, saturated,
            self.integral, self.new_integral, wrenches, self.desired, self.gains, self.mass, self.gravity,
            self.inertia, self.fully_actuated, self.max_tilt,
        ):  # fmt: skip
            raise ValueError('controller input contains NaN or Inf')
        self.integral[active] = self.new_integral[active]


class _Allocators:
    """The runs' allocators: the fast path of those that allow it as (B, ...) arrays."""

    def __init__(self, runs: Sequence[PreparedRun]) -> None:
        self.allocators = [run.allocator for run in runs]
        paths = [_fast_path(a) for a in self.allocators]
        reference = next((p for p in paths if p is not None), None)
        shapes = None if reference is None else [a.shape for a in reference]
        # a batch allocates itself the runs whose fast path has the shapes of the first one
        self.fast = np.array([p is not None and [a.shape for a in p] == shapes for p in paths])
        n_runs = len(runs)
        self.stale = np.zeros(n_runs, dtype=bool)  # allocate() has not seen the last fast-path answer
        self.last_commands = np.zeros((n_runs, runs[0].loaded.n_modules, 4))  # that answer, per run
        self.solve_time = np.zeros(n_runs)
        if reference is None:
            self.arrays: tuple[NDArray[Any], ...] = ()
            return
        columns = []
        for field, example in zip(_FastPath._fields, reference, strict=True):
            parts = [getattr(p, field) if self.fast[b] else np.zeros_like(example) for b, p in enumerate(paths)]
            columns.append(_stack(parts, example.dtype))
        self.arrays = tuple(columns)
        self.full = np.zeros_like(columns[-1])
        self.residual = np.zeros(n_runs)

    def catch_up(self, run: int) -> None:
        """Give ``run``'s allocator the last answer the batch's fast path made for it, if it
        has not seen it: its warm start (``last_commands``) is then what allocate() leaves."""
        allocator = self.allocators[run]
        if self.stale[run] and isinstance(allocator, ProjectAllocator):
            allocator.reset(self.last_commands[run])
            self.stale[run] = False

    def allocate(
        self, active: NDArray[np.bool_], targets: NDArray[np.float64], commands: NDArray[np.float64],
        achieved: NDArray[np.float64], saturated: NDArray[np.bool_],
    ) -> None:  # fmt: skip
        """Allocate ``targets`` (B, 6) of the ``active`` runs into ``commands`` (B, N, 4) and
        ``achieved`` (B, 6); ``saturated`` (B,) as the single-run loop sets it."""
        exact = active & ~self.fast
        met = np.zeros_like(active)
        if self.arrays:
            fast = active & self.fast
            start = time.perf_counter()
            rows, w0, pinv, range_gap, r0, lower, upper, free, gain, fa, template = self.arrays
            _fast_path_batch(
                fast, targets, rows, w0, pinv, range_gap, r0, lower, upper, free, gain, fa, EXACT_TOLERANCE,
                template, self.full, commands, achieved, self.residual,
            )  # fmt: skip
            met = fast & (self.residual >= 0.0) & (self.residual <= EXACT_TOLERANCE)
            if met.any():
                self.solve_time[met] += (time.perf_counter() - start) / np.count_nonzero(fast)
                self.last_commands[met] = commands[met]
            saturated[met] = False
            exact |= fast & ~met
        for b in np.flatnonzero(exact).tolist() if exact.any() else ():
            allocator = self.allocators[b]
            start = time.perf_counter()
            self.catch_up(b)
            result = allocator.allocate(targets[b])
            self.solve_time[b] += time.perf_counter() - start
            commands[b], achieved[b] = result.commands, result.achieved_wrench
            saturated[b] = result.status == metrics.SATURATED_STATUS
        self.stale = (self.stale | met) & ~exact


def run_batch(
    runs: Sequence[BatchRun], gains: ControllerGains = DEFAULT_GAINS, duration: float | None = None
) -> list[SimulationResult]:
    """Simulate every run of ``runs`` in closed loop, all at once: what ``run_closed_loop``
    returns for each (to round-off), in order.

    Args:
        runs: the runs; their vehicles have the same number of modules, their scenarios
            the same time step (and duration unless ``duration`` is given).
        gains: the controller gains of every run.
        duration: overrides every scenario's duration (s).

    Raises:
        ModelError: no runs, or runs that differ in module count, time step or number of
            controller ticks; a vehicle supports neither control mode; a scenario with
            events (the batch's bodies do not change: run those one by one).
    """
    if not runs:
        raise ModelError('a batch needs at least one run')
    with_events = [k for k, run in enumerate(runs) if run.scenario.events]
    if with_events:
        raise ModelError(f'runs {with_events} have scenario events: the batched loop does not change bodies')
    prepared = [prepare_run(r.vehicle, r.scenario, gains, r.allocator, duration, r.failed_inputs) for r in runs]
    first = prepared[0]
    shape = (first.loaded.n_modules, first.plant.dt, first.steps_per_tick, first.n_ticks)
    for run in prepared[1:]:
        if (run.loaded.n_modules, run.plant.dt, run.steps_per_tick, run.n_ticks) != shape:
            raise ModelError(
                'the runs of a batch must share the module count, the time step and the duration: '
                f'{first.loaded.name} {shape} vs {run.loaded.name} '
                f'{(run.loaded.n_modules, run.plant.dt, run.steps_per_tick, run.n_ticks)}'
            )
    n_runs, n_ticks = len(prepared), first.n_ticks
    plants, controllers, allocators = _Plants(prepared), _Controllers(prepared, gains), _Allocators(prepared)
    rec = Records.empty(n_ticks, first.loaded.n_modules, (n_runs,))
    thresholds = np.array([run.scenario.divergence_threshold for run in prepared])
    saturated = np.zeros(n_runs, dtype=bool)
    finished = np.zeros(n_runs, dtype=bool)
    diverged = np.zeros(n_runs, dtype=bool)
    plant_diverged = np.zeros(n_runs, dtype=bool)
    samples = np.zeros(n_runs, dtype=np.int64)
    wall_start = time.perf_counter()
    for k in range(n_ticks + 1):
        states = rec.state[k]
        _states_batch(plants.state, plants.body_to_principal, plants.principal, states)
        rec.time[k] = plants.time()
        rec.true[k] = plants.applied
        samples[~finished] = k + 1
        offset = states[:, 0:3] - controllers.setpoint_position
        error = np.sqrt(np.sum(offset * offset, axis=1))  # |p - p*|; NaN fails the test below
        stop = ~finished & (plant_diverged | ~(error <= thresholds))
        diverged |= stop
        finished |= stop
        if k == n_ticks or finished.all():
            break
        active = ~finished
        controllers.update(active, states, first.tick, saturated, rec.desired[k])
        allocators.allocate(active, rec.desired[k], rec.commands[k], rec.achieved[k], saturated)
        saturated |= plants.tick(active, first.steps_per_tick, rec.commands[k])
        rec.saturated[k] = saturated & active  # a run's last sample records no allocation
        plant_diverged |= active & (plants.done < first.steps_per_tick)
    wall = time.perf_counter() - wall_start
    results = []
    for b, run in enumerate(prepared):
        allocators.catch_up(b)  # each allocator left as its single run leaves it
        run.plant.actuators.clipped = bool(plants.clipped[b])
        own = Records(*(np.ascontiguousarray(getattr(rec, f.name)[:, b]) for f in dataclasses.fields(Records)))
        results.append(
            simulation_result(run, own, int(samples[b]), bool(diverged[b]), allocators.solve_time[b], wall / n_runs)
        )
    return results


#: Batch sizes :func:`batched_throughput` times by default.
THROUGHPUT_SIZES = (1, 64, 256, 1024)


def batched_throughput(
    vehicle: Vehicle,
    scenario: Scenario,
    sizes: Sequence[int] = THROUGHPUT_SIZES,
    duration: float = 2.0,
    seed: int = 0,
) -> list[dict[str, float]]:
    """Time :func:`run_batch` on a gust sweep without failures, one batch per size in ``sizes``.

    The runs are those of ``modular-vtol sweep`` (:func:`~modular_vtol_sim.loop.sweep.make_tasks`:
    a seeded gust and payload each, ``failure_fraction`` 0) of ``duration`` s. Rows:
    ``runs`` (B), ``us_per_vehicle_step`` (the whole call, set-up and results included),
    ``loop_us_per_vehicle_step`` (the loop alone), ``real_time_factor`` (simulated
    vehicle-seconds per wall second, whole call) and ``diverged`` (runs).
    """
    from modular_vtol_sim.loop.sweep import SweepSpec, make_tasks

    rows = []
    for size in sizes:
        tasks = make_tasks(vehicle, scenario, SweepSpec(runs=size, seed=seed, failure_fraction=0.0))
        runs = [BatchRun(task.vehicle, task.scenario) for task in tasks]
        start = time.perf_counter()
        results = run_batch(runs, duration=duration)
        elapsed = time.perf_counter() - start
        vehicle_steps = sum(r.summary['duration'] / r.summary['time_step'] for r in results)
        loop = sum(r.summary['wall_time'] for r in results)  # each run's share of the loop
        rows.append(
            {
                'runs': float(size),
                'us_per_vehicle_step': elapsed / vehicle_steps * 1e6,
                'loop_us_per_vehicle_step': loop / vehicle_steps * 1e6,
                'real_time_factor': vehicle_steps * results[0].summary['time_step'] / elapsed,
                'diverged': float(sum(r.summary['diverged'] for r in results)),
            }
        )
    return rows


def throughput_table(rows: Sequence[Mapping[str, float]]) -> str:
    """:func:`batched_throughput`'s rows as a text table."""
    lines = [f"{'B':>6}{'us/vehicle-step':>17}{'(loop)':>9}{'x real time':>13}{'diverged':>10}"]
    for row in rows:
        lines.append(
            f"{row['runs']:>6.0f}{row['us_per_vehicle_step']:>17.2f}{row['loop_us_per_vehicle_step']:>9.2f}"
            f"{row['real_time_factor']:>12.0f}x{row['diverged']:>10.0f}"
        )
    return '\n'.join(lines)
