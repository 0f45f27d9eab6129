"""Batched closed loop: B runs of :func:`~modular_vtol_sim.loop.closed_loop.run_closed_loop` advanced together.

A sweep's runs share the vehicle's module count, the plant step, the controller rate and
the duration; they differ in gusts, payloads and failures. :func:`run_batch` keeps their
states as (B, ...) arrays and runs each run's ticks, one after another, in one compiled
call (:func:`advance_runs`), each tick calling the single-run kernel of each stage, so
every law keeps its one home:

1. the controller, :func:`~modular_vtol_allocator.control.controller.pose_control`;
2. the allocator's fast path, ``minimum_norm_allocation`` of
   :mod:`modular_vtol_allocator.allocation.kernels`, on the run's own fast-path arrays
   (:meth:`Allocator.fast_path_arrays`), its fixed inputs written after it as
   ``allocate()`` writes them;
3. the plant, :func:`~modular_vtol_sim.plant.actuators.hold_commands` then
   :func:`~modular_vtol_sim.plant.dynamics.advance_plant` for one tick.

Those kernels, and the ones they call with arrays, are inlined into the loop (numba's
``inline='always'``; each keeps its explicit signature for Python callers): a call that
passes arrays to a separately compiled kernel costs some 25 ns of argument handling,
and a vehicle-step made about ten of them. Inlined, the loop went from 0.75 to 0.45 us
per vehicle-step at B = 256 (bench/sim.py --batched), for 12 s more compilation once.
The loop and every kernel it inlines allocate nothing and are compiled without numba's
runtime (:data:`~modular_vtol_allocator.allocation.kernels.ALLOCATION_FREE`): with it,
each array view and inlined array argument cost a locked increment and decrement of a
reference count, over a third of the loop's time (0.59 against 0.37 us per
vehicle-step at B = 256 on the README's benchmark machine).

A run stops where it needs its own :meth:`Allocator.allocate`, as in the single-run loop:
a tick whose fast-path answer is not exact (outside the box: saturated), or every tick
when its allocator is not the project's. Python allocates those runs' ticks (the
allocator's warm start first brought up to the fast-path answers it did not see) and
the compiled call goes on. A disturbance that several runs have alike and that acts from
their start (a sweep's runs share the scenario's own gusts) is evaluated once for the
batch (:func:`~modular_vtol_sim.plant.disturbances.item_series`) and held in each run's
ring of samples (:func:`~modular_vtol_sim.plant.disturbances.hold_samples`) before the
plant needs it: the samples its own evaluation would give, bit for bit. So each run's
:class:`~modular_vtol_sim.loop.closed_loop.SimulationResult` is ``run_closed_loop``'s to
round-off (tested to 1e-9). Its ``wall_time`` is the batch's divided by B, and its
``mean_allocation_time`` counts the ticks its allocator allocated itself (the fast
path's, inside the compiled call, are not timed).

>>> from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
>>> from modular_vtol_sim.plant.scenario import Scenario
>>> vehicle = ring(PROTOTYPE_MODULE, 3, 0.7)
>>> results = run_batch([BatchRun(vehicle, Scenario(duration=0.2)) for _ in range(3)])
>>> [r.summary['diverged'] for r in results], results[0].position.shape
([False, False, False], (41, 3))
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from modular_vtol_allocator.allocation.allocator import EXACT_TOLERANCE, FastPathArrays
from modular_vtol_allocator.allocation.allocator import Allocator as ProjectAllocator
from modular_vtol_allocator.allocation.kernels import ALLOCATION_FREE, entry_point, minimum_norm_allocation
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
from modular_vtol_sim.plant.disturbances import (
    AXES,
    SAMPLES_PER_REFILL,
    DisturbanceTable,
    hold_samples,
    item_series,
    phasors,
)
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


#: Where a run of :func:`advance_runs` stands: at the start of its tick; its tick's
#: target waits for its allocator's ``allocate()``; its tick's commands are there (the
#: plant's turn); done.
TICK_START, AWAITING_ALLOCATION, ALLOCATED, FINISHED = 0, 1, 2, 3

#: Plant steps one :func:`advance_plant` call of :func:`advance_runs` takes at most: the
#: stage times of that many steps (2 per step and the first) fit in a ring of samples.
STEPS_PER_PLANT_CALL = (SAMPLES_PER_REFILL - 1) // 2


def _stack(parts: Sequence[NDArray[Any]], dtype: Any = np.float64) -> NDArray[Any]:
    return np.ascontiguousarray(np.stack(parts), dtype=dtype)


def _ragged(parts: Sequence[NDArray[Any]], dtype: Any) -> tuple[NDArray[Any], NDArray[np.int64]]:
    """``parts`` end to end and the offsets (B + 1,) of each in it."""
    offsets = np.zeros(len(parts) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([len(p) for p in parts])
    joined = np.concatenate([np.asarray(p, dtype=dtype) for p in parts]) if parts else np.zeros(0, dtype)
    return np.ascontiguousarray(joined), offsets


def _padded(parts: Sequence[NDArray[Any]], dtype: Any) -> NDArray[Any]:
    """``parts`` (of one number of dimensions) in one (B, ...) array, each at the start of
    its row, zeros after it (the largest shape along every axis)."""
    shape = tuple(max(part.shape[axis] for part in parts) for axis in range(parts[0].ndim))
    out = np.zeros((len(parts), *shape), dtype=dtype)
    for b, part in enumerate(parts):
        corner: tuple[int | slice, ...] = (b, *(slice(0, n) for n in part.shape))
        out[corner] = part
    return out


@njit(cache=True, inline='always')
def _fast_path(
    b: int,
    target: NDArray[np.float64],
    dims: NDArray[np.int64],
    rows: NDArray[np.int64],
    w0: NDArray[np.float64],
    pinv: NDArray[np.float64],
    range_gap: NDArray[np.float64],
    r0: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    free: NDArray[np.int64],
    gain: NDArray[np.float64],
    effectiveness: NDArray[np.float64],
    template: NDArray[np.float64],
    fixed_columns: NDArray[np.int64],
    fixed_inputs: NDArray[np.float64],
    tolerance: float,
    full: NDArray[np.float64],
    commands: NDArray[np.float64],
    achieved: NDArray[np.float64],
) -> bool:
    """Run b's fast path (``minimum_norm_allocation`` on its rows of the arrays of
    :class:`_FastPaths`) for ``target`` (6,) into ``commands`` (N, 4), its fixed inputs
    written as ``allocate()`` writes them, and ``achieved`` (6,); whether its answer is exact."""
    m, n, g, fixed = dims[b, 0], dims[b, 1], dims[b, 2], dims[b, 3]
    for c in range(full.shape[0]):
        full[c] = template[b, c]
    residual = minimum_norm_allocation(
        target, rows[b, :m], w0[b, :n], pinv[b, :n], range_gap[b, :g], r0[b, :m], lower[b, :n], upper[b, :n],
        free[b, :n], gain[b], effectiveness[b], tolerance, full, commands, achieved,
    )  # fmt: skip
    if not (0.0 <= residual <= tolerance):
        return False
    for f in range(fixed):
        column = fixed_columns[b, f]
        commands[column // 4, column % 4] = fixed_inputs[b, f]  # exactly as set, as allocate() writes them
    return True


@njit(
    'int64(int64, int64, float64, float64, float64, int64[::1], int64[::1], int64[::1], boolean[::1],'
    ' boolean[::1], boolean[::1], float64[::1], float64[:, ::1], float64[:, :, ::1], float64[:, :, :, ::1],'
    ' float64[:, :, ::1], float64[:, :, ::1], float64[:, :, ::1], float64[:, :, ::1], float64[:, :, ::1],'
    ' boolean[:, ::1], float64[:, ::1], float64[:, :, ::1], float64[::1], float64[:, ::1], float64[:, ::1],'
    ' float64[:, :, ::1],'
    ' float64[:, ::1], float64[::1], float64[::1], float64[:, :, ::1], boolean[::1], float64, boolean[::1],'
    ' int64[:, ::1], int64[:, ::1], float64[:, ::1], float64[:, :, ::1], float64[:, :, ::1], float64[:, ::1],'
    ' float64[:, ::1], float64[:, ::1], int64[:, ::1], float64[:, ::1], float64[:, :, ::1], float64[:, ::1],'
    ' int64[:, ::1], float64[:, ::1], float64[:, ::1], boolean[::1], float64[:, :, ::1], float64[:, ::1],'
    ' float64[:, ::1], int64[::1], float64[::1], int64[::1], boolean[::1], boolean[::1], float64[::1],'
    ' int64[::1], boolean[::1], boolean[::1], boolean[::1], float64[::1], float64[:, ::1], float64[:, :, ::1],'
    ' boolean[::1], float64[:, ::1], float64[::1], float64[::1], float64[:, ::1], float64[:, ::1],'
    ' float64[::1], float64[::1], float64[:, ::1], float64[:, :, ::1], float64[:, ::1], float64[:, ::1],'
    ' float64[:, ::1], int64[:, ::1], float64[:, ::1], int64[::1], int64[::1], float64[:, ::1], float64[:, :,'
    ' ::1], float64[:, :, ::1], int64[:, ::1], int64[:, ::1], float64[:, :, ::1], int64[:, ::1])',
    cache=True,
    **ALLOCATION_FREE,
)
def advance_runs(
    n_ticks: int,
    steps_per_tick: int,
    tick: float,
    dt: float,
    tolerance: float,
    phase: NDArray[np.int64],
    ticks: NDArray[np.int64],
    samples: NDArray[np.int64],
    saturated: NDArray[np.bool_],
    diverged: NDArray[np.bool_],
    plant_diverged: NDArray[np.bool_],
    thresholds: NDArray[np.float64],
    rec_time: NDArray[np.float64],
    rec_state: NDArray[np.float64],
    rec_commands: NDArray[np.float64],
    rec_flat_commands: NDArray[np.float64],
    rec_desired: NDArray[np.float64],
    rec_achieved: NDArray[np.float64],
    rec_true: NDArray[np.float64],
    rec_disturbance: NDArray[np.float64],
    rec_saturated: NDArray[np.bool_],
    setpoint_position: NDArray[np.float64],
    setpoint_rotation: NDArray[np.float64],
    setpoint_yaw: NDArray[np.float64],
    integral: NDArray[np.float64],
    new_integral: NDArray[np.float64],
    attitude_target: NDArray[np.float64],
    gains: NDArray[np.float64],
    controller_mass: NDArray[np.float64],
    controller_gravity: NDArray[np.float64],
    controller_inertia: NDArray[np.float64],
    fully_actuated: NDArray[np.bool_],
    max_tilt: float,
    fast: NDArray[np.bool_],
    dims: NDArray[np.int64],
    rows: NDArray[np.int64],
    w0: NDArray[np.float64],
    pinv: NDArray[np.float64],
    range_gap: NDArray[np.float64],
    r0: NDArray[np.float64],
    fast_lower: NDArray[np.float64],
    fast_upper: NDArray[np.float64],
    free: NDArray[np.int64],
    gain: NDArray[np.float64],
    effectiveness: NDArray[np.float64],
    template: NDArray[np.float64],
    fixed_columns: NDArray[np.int64],
    fixed_inputs: NDArray[np.float64],
    full: NDArray[np.float64],
    stale: NDArray[np.bool_],
    last_commands: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    fixed_index: NDArray[np.int64],
    fixed_value: NDArray[np.float64],
    fixed_offsets: NDArray[np.int64],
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
    principal: NDArray[np.bool_],
    inertia_moments: NDArray[np.float64],
    mass: NDArray[np.float64],
    gravity: NDArray[np.float64],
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
    shared_series: NDArray[np.float64],
    shared_rows: NDArray[np.int64],
) -> int:
    """Every run b not done and not waiting for ``allocate()``, tick after tick, as
    ``run_closed_loop`` does each tick, on row b of every (B, ...) array, in place.

    A tick (``ticks[b]``, where ``phase[b]`` says the run stands): record the state, time
    and applied wrench; stop the run (FINISHED) once past the last tick, or diverged (its
    plant diverged, or ``|p - p*|`` above ``thresholds[b]`` or NaN); the controller
    (:func:`pose_control`, the records' ``desired``); the fast path (:func:`_fast_path`)
    if ``fast[b]``, else or if not exact the run stops (AWAITING_ALLOCATION) for Python to
    put the tick's commands, achieved wrench and ``saturated`` in and set ALLOCATED; then
    :func:`hold_commands` (commands not finite: the previous ones held, saturated) and
    :func:`advance_plant` for ``steps_per_tick`` steps, in calls of at most
    :data:`STEPS_PER_PLANT_CALL`, each after the samples of ``shared_series[g]`` (G, K, 6)
    at its stage times are held in the ring of the run's table row ``shared_rows[b, g]``
    (-1: none).

    Arguments by group: the batch's ``n_ticks``, ``steps_per_tick``, controller ``tick``
    and plant ``dt`` (s), the exact-allocation ``tolerance``; each run's loop state; the
    records (B, K + 1, ...) as :class:`~modular_vtol_sim.loop.closed_loop.Records`; the
    controllers (as :func:`pose_control` takes them); the fast paths (as :class:`_FastPaths`
    holds them, ``full`` a work row, ``stale`` and ``last_commands`` the last fast-path
    answer the allocator has not seen); the plants (as :func:`hold_commands` and
    :func:`advance_plant` take them; each run's failed inputs ``fixed_offsets[b]:...``,
    disturbance table ``item_offsets[b]:...`` and ``sinusoid_offsets[b]:...``, phasors
    ``phasor_*[b]``); the shared disturbance samples.

    Returns -1, or a run whose controller input was not finite (nothing advanced after it).
    """
    for b in range(phase.shape[0]):
        f0, f1 = fixed_offsets[b], fixed_offsets[b + 1]
        i0, i1, s0, s1 = item_offsets[b], item_offsets[b + 1], sinusoid_offsets[b], sinusoid_offsets[b + 1]
        moments = (inertia_moments[b, 0], inertia_moments[b, 1], inertia_moments[b, 2])
        while phase[b] == TICK_START or phase[b] == ALLOCATED:
            k = ticks[b]
            if phase[b] == TICK_START:
                now = rec_state[b, k]
                body_state(state[b], body_to_principal[b], principal[b], now)
                rec_time[b, k] = start_time[b] + plant_steps[b] * dt
                for r in range(AXES):
                    rec_true[b, k, r] = applied[b, r]
                if k > 0 and not plant_diverged[b]:  # the wrench the plant's last step ended on
                    for r in range(AXES):
                        rec_disturbance[b, k, r] = last_evaluation[b, 1 + r] if disturbed[b] else 0.0
                samples[b] = k + 1
                dx = now[0] - setpoint_position[b, 0]
                dy = now[1] - setpoint_position[b, 1]
                dz = now[2] - setpoint_position[b, 2]
                if plant_diverged[b] or not math.sqrt(dx * dx + dy * dy + dz * dz) <= thresholds[b]:  # NaN: diverged
                    diverged[b] = True
                    phase[b] = FINISHED
                    break
                if k == n_ticks:
                    phase[b] = FINISHED
                    break
                if not pose_control(
                    now, setpoint_position[b], setpoint_rotation[b], setpoint_yaw[b], tick, saturated[b], integral[b],
                    new_integral[b], rec_desired[b, k], attitude_target[b], gains, controller_mass[b],
                    controller_gravity[b], controller_inertia[b], fully_actuated[b], max_tilt,
                ):  # fmt: skip
                    return b
                for axis in range(3):
                    integral[b, axis] = new_integral[b, axis]
                phase[b] = AWAITING_ALLOCATION
                exact = fast[b] and _fast_path(
                    b, rec_desired[b, k], dims, rows, w0, pinv, range_gap, r0, fast_lower, fast_upper, free, gain,
                    effectiveness, template, fixed_columns, fixed_inputs, tolerance, full[b], rec_commands[b, k],
                    rec_achieved[b, k],
                )  # fmt: skip
                if not exact:
                    break
                saturated[b] = False
                stale[b] = True
                for i in range(last_commands.shape[1]):
                    for j in range(last_commands.shape[2]):
                        last_commands[b, i, j] = rec_commands[b, k, i, j]
                phase[b] = ALLOCATED
            finite, was_clipped, now_settled = hold_commands(
                rec_flat_commands[b, k], lower[b], upper[b], fixed_index[f0:f1], fixed_value[f0:f1], target[b],
                inputs[b],
            )  # fmt: skip
            if finite:
                clipped[b], settled[b] = was_clipped, now_settled
            else:  # a bad allocation never reaches the plant: the last commands held
                saturated[b] = True
            rec_saturated[b, k] = saturated[b]
            remaining = steps_per_tick
            while remaining > 0 and not plant_diverged[b]:
                steps = min(remaining, STEPS_PER_PLANT_CALL)
                first = plant_steps[b]
                for g in range(shared_rows.shape[1]):
                    if shared_rows[b, g] >= 0:
                        hold_samples(
                            shared_rows[b, g], 2 * first, 2 * (first + steps) + 1, shared_series[g],
                            phasor_values[b], phasor_grid_index[b], phasor_rotations[b],
                        )  # fmt: skip
                done, settled[b], on_ground[b] = advance_plant(
                    steps, start_time[b], first, settled[b], on_ground[b], disturbed[b], ground[b], ground_z[b],
                    state[b], body_to_principal[b], moments, mass[b], gravity[b], dt, inputs[b], target[b], lag[b],
                    vane_step[b], lift[b], fa[b], wrench[b], applied[b], items[i0:i1], term_bounds[i0:i1],
                    sinusoids[s0:s1], last_evaluation[b], phasor_values[b], phasor_turn[b], phasor_grid_index[b],
                    phasor_rotations[b],
                )  # fmt: skip
                plant_steps[b] += done
                plant_diverged[b] = done < steps
                remaining -= steps
            ticks[b] = k + 1
            phase[b] = TICK_START
    return -1


#: :func:`advance_runs` called without numba's dispatch (dozens of arguments).
_advance_runs = entry_point(advance_runs)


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
        # each run's phasors at the start of its row (rows beyond its table unused)
        self.phasor_values = _padded([d.phasor_values for d in disturbances], np.float64)
        self.phasor_turn = _padded([d.phasor_turn for d in disturbances], np.float64)
        self.phasor_grid_index = _padded([d.phasor_grid_index for d in disturbances], np.int64)
        self.phasor_rotations = _padded([d.phasor_rotations for d in disturbances], np.int64)

    def table(self, b: int) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
        """Run b's disturbance table: items, term bounds, sinusoids."""
        i0, i1 = self.item_offsets[b], self.item_offsets[b + 1]
        s0, s1 = self.sinusoid_offsets[b], self.sinusoid_offsets[b + 1]
        return self.items[i0:i1], self.term_bounds[i0:i1], self.sinusoids[s0:s1]

    def shared_disturbances(self, grid_points: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """The disturbance items two or more runs have alike and that act from their start,
        evaluated once: ``(series, rows)``, ``series[g]`` (G, grid_points, 6) the sinusoid
        sums of item g at the grid indices (:func:`item_series`), ``rows[b, g]`` its row in
        run b's table (-1: not there, or evaluated by the run itself).

        Alike: the same window start and sinusoids, on the same time grid (start time and
        step), the run not started yet (the plant's first evaluation is at grid index 0).
        """
        members: dict[tuple[Any, ...], list[tuple[int, int]]] = {}
        for b in range(len(self.start_time)):
            if not self.disturbed[b] or self.steps[b] != 0:
                continue
            items, bounds, sinusoids = self.table(b)
            t0 = float(self.start_time[b])
            taken = set()
            for m in range(items.shape[0]):
                first, stop = bounds[m, 0], bounds[m, AXES]
                if first == stop or not items[m, 0] <= t0 < items[m, 1]:
                    continue
                key = (t0, self.dt, items[m, 0], tuple(bounds[m] - first), sinusoids[first:stop].tobytes())
                if key not in taken:  # a run with the same item twice shares one of them
                    taken.add(key)
                    members.setdefault(key, []).append((b, m))
        groups = [runs for runs in members.values() if len(runs) > 1]
        rows = np.full((len(self.start_time), len(groups)), -1, dtype=np.int64)
        series = np.zeros((len(groups), grid_points, AXES))
        for g, runs in enumerate(groups):
            b, m = runs[0]
            items, bounds, sinusoids = self.table(b)
            fresh = phasors(DisturbanceTable(items, bounds, sinusoids), 0.5 * self.dt)
            t_first = self.start_time[b]  # the plant's first stage time, as advance_plant computes it
            item_series(m, t_first, grid_points, items, bounds, sinusoids, *fresh, series[g])
            for b, m in runs:
                rows[b, g] = m
        return series, rows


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
        self.setpoint_yaw = np.array([s.yaw for s in setpoints], dtype=np.float64)
        self.integral = _stack([c.integral for c in controllers])
        self.new_integral = np.zeros_like(self.integral)
        self.attitude_target = np.zeros((len(controllers), 3, 3))


class _FastPaths:
    """The fast paths of the runs whose allocator is the project's
    (:meth:`Allocator.fast_path_arrays`) as (B, ...) arrays, each run's at the start of its
    row (zeros after it and for the other runs): ``dims[b]`` = (m, n, g, F), the
    allocated components, free inputs, rows of ``range_gap`` and fixed inputs of run b."""

    def __init__(self, allocators: Sequence[Any], n_modules: int) -> None:
        self.fast = np.array([isinstance(a, ProjectAllocator) for a in allocators])
        paths = [
            a.fast_path_arrays() if isinstance(a, ProjectAllocator) else _no_fast_path(n_modules) for a in allocators
        ]
        self.dims = np.array(
            [(p.rows.shape[0], p.free.shape[0], p.range_gap.shape[0], p.fixed_columns.shape[0]) for p in paths],
            dtype=np.int64,
        ).reshape(-1, 4)

        def padded(field: str) -> NDArray[Any]:
            return _padded([getattr(p, field) for p in paths], getattr(paths[0], field).dtype)

        self.rows, self.w0, self.pinv = padded('rows'), padded('w0'), padded('pinv')
        self.range_gap, self.r0, self.lower, self.upper = (
            padded('range_gap'),
            padded('r0'),
            padded('lower'),
            padded('upper'),
        )
        self.free = padded('free')
        self.gain, self.effectiveness, self.template = padded('gain'), padded('effectiveness'), padded('template')
        self.fixed_columns, self.fixed_inputs = padded('fixed_columns'), padded('fixed_inputs')
        self.full = np.zeros((len(allocators), 4 * n_modules))


def _no_fast_path(n_modules: int) -> FastPathArrays:
    """Arrays of no fast path, for a run allocated by its own allocator: nothing to allocate."""
    n_inputs = 4 * n_modules
    none, no_index = np.zeros(0), np.zeros(0, dtype=np.int64)
    return FastPathArrays(no_index, none, np.zeros((0, 0)), np.zeros((0, 0)), none, none, none, no_index,
                          np.ones(n_inputs), np.zeros((6, n_inputs)), np.zeros(n_inputs), no_index, none)  # fmt: skip


class _Allocators:
    """The runs' allocators: their fast paths packed (:class:`_FastPaths`), and what the
    batch's fast path answered that each allocator has not seen."""

    def __init__(self, runs: Sequence[PreparedRun]) -> None:
        self.allocators = [run.allocator for run in runs]
        n_runs, n_modules = len(runs), runs[0].loaded.n_modules
        self.paths = _FastPaths(self.allocators, n_modules)
        self.stale = np.zeros(n_runs, dtype=bool)  # allocate() has not seen the last fast-path answer
        self.last_commands = np.zeros((n_runs, n_modules, 4))  # that answer, per run
        self.solve_time = np.zeros(n_runs)

    def catch_up(self, run: int) -> None:
        """Give ``run``'s allocator the last answer the batch's fast path made for it, if it
        has not seen it: its warm start (``last_commands``) is then what allocate() leaves."""
        allocator = self.allocators[run]
        if self.stale[run] and isinstance(allocator, ProjectAllocator):
            allocator.reset(self.last_commands[run])
            self.stale[run] = False

    def allocate(self, run: int, target: NDArray[np.float64], commands: NDArray[np.float64],
                 achieved: NDArray[np.float64]) -> bool:  # fmt: skip
        """``run``'s allocator's answer to ``target`` (6,) into ``commands`` (N, 4) and
        ``achieved`` (6,); whether it was saturated."""
        start = time.perf_counter()
        self.catch_up(run)
        result = self.allocators[run].allocate(target)
        self.solve_time[run] += time.perf_counter() - start
        commands[...], achieved[...] = result.commands, result.achieved_wrench
        return bool(result.status == metrics.SATURATED_STATUS)


def run_batch(
    runs: Sequence[BatchRun], gains: ControllerGains = DEFAULT_GAINS, duration: float | None = None
) -> list[SimulationResult]:
    """Simulate every run of ``runs`` in closed loop, all at once: what ``run_closed_loop``
    returns for each (to round-off), in order.

    The results' arrays are views of the batch's records (one block each, no copy): a
    result kept alone keeps them all; copy its arrays to keep one run without the rest.

    Args:
        runs: the runs; their vehicles have the same number of modules, their scenarios
            the same time step (and duration unless ``duration`` is given).
        gains: the controller gains of every run.
        duration: overrides every scenario's duration (s).

    Raises:
        ModelError: no runs, or runs that differ in module count, time step or number of
            controller ticks; a vehicle supports neither control mode; a scenario with
            events (the batch's bodies do not change: run those one by one).
        ValueError: a run's controller input was not finite (as :meth:`PoseController.update_state`).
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
    n_runs, n_ticks, steps_per_tick = len(prepared), first.n_ticks, first.steps_per_tick
    plants, controllers, allocators = _Plants(prepared), _Controllers(prepared, gains), _Allocators(prepared)
    paths, rec = allocators.paths, Records.empty(n_ticks, first.loaded.n_modules, runs=n_runs)
    thresholds = np.array([run.scenario.divergence_threshold for run in prepared], dtype=np.float64)
    phase = np.full(n_runs, TICK_START, dtype=np.int64)
    ticks = np.zeros(n_runs, dtype=np.int64)
    samples = np.zeros(n_runs, dtype=np.int64)
    saturated = np.zeros(n_runs, dtype=bool)
    diverged = np.zeros(n_runs, dtype=bool)
    plant_diverged = np.zeros(n_runs, dtype=bool)
    flat_commands = rec.commands.reshape(n_runs, n_ticks + 1, -1)  # the same memory as (B, K + 1, 4N)
    wall_start = time.perf_counter()
    shared_series, shared_rows = plants.shared_disturbances(2 * n_ticks * steps_per_tick + 1)
    while True:
        stopped = _advance_runs(
            n_ticks, steps_per_tick, first.tick, plants.dt, EXACT_TOLERANCE, phase, ticks, samples, saturated,
            diverged, plant_diverged, thresholds, rec.time, rec.state, rec.commands, flat_commands, rec.desired,
            rec.achieved, rec.true, rec.disturbance, rec.saturated, controllers.setpoint_position,
            controllers.setpoint_rotation, controllers.setpoint_yaw, controllers.integral, controllers.new_integral,
            controllers.attitude_target, controllers.gains, controllers.mass, controllers.gravity, controllers.inertia,
            controllers.fully_actuated, controllers.max_tilt, paths.fast, paths.dims, paths.rows,
            paths.w0, paths.pinv, paths.range_gap, paths.r0, paths.lower, paths.upper, paths.free, paths.gain,
            paths.effectiveness, paths.template, paths.fixed_columns, paths.fixed_inputs, paths.full,
            allocators.stale, allocators.last_commands, plants.lower, plants.upper, plants.fixed_index,
            plants.fixed_value, plants.fixed_offsets, plants.clipped, plants.settled, plants.start_time, plants.steps,
            plants.on_ground, plants.disturbed, plants.ground, plants.ground_z, plants.state,
            plants.body_to_principal, plants.principal, plants.inertia_moments, plants.mass, plants.gravity,
            plants.inputs, plants.target, plants.lag, plants.vane_step, plants.lift, plants.fa, plants.wrench,
            plants.applied, plants.items, plants.term_bounds, plants.sinusoids, plants.item_offsets,
            plants.sinusoid_offsets, plants.last_evaluation, plants.phasor_values, plants.phasor_turn,
            plants.phasor_grid_index, plants.phasor_rotations, shared_series, shared_rows,
        )  # fmt: skip
        if stopped >= 0:
            raise ValueError(f'run {stopped}: controller input contains NaN or Inf')
        waiting = np.flatnonzero(phase == AWAITING_ALLOCATION)
        if not waiting.size:
            break
        for b in waiting.tolist():
            k = ticks[b]
            saturated[b] = allocators.allocate(b, rec.desired[b, k], rec.commands[b, k], rec.achieved[b, k])
            phase[b] = ALLOCATED
    wall = time.perf_counter() - wall_start
    results = []
    for b, run in enumerate(prepared):
        allocators.catch_up(b)  # each allocator left as its single run leaves it
        run.plant.actuators.clipped = bool(plants.clipped[b])
        own = Records(*(getattr(rec, f.name)[b] for f in dataclasses.fields(Records)))  # views of the batch's
        count = int(samples[b])
        for k in np.flatnonzero(np.isnan(own.disturbance[:count, 0])).tolist():  # tick 0; a diverged run's last
            own.disturbance[k] = run.plant.disturbances.evaluate(float(own.time[k]))
        results.append(simulation_result(run, own, count, bool(diverged[b]), allocators.solve_time[b], wall / n_runs))
    return results
