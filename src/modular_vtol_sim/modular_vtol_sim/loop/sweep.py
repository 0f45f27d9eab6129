"""Robustness sweeps: the headless closed loop over seeded random gusts, payloads and failures.

Run k of a sweep draws its conditions from ``numpy.random.default_rng([seed, k])``, so
its result depends only on (seed, k), never on how many workers ran the sweep, on which
machine, or in which order. Each run is one self-contained, picklable
:class:`SweepTask`. Consecutive runs form a :class:`SweepBatch` (the sweep's inputs and
the run indices; the runs' tasks are drawn where it runs), the task an engine of
:mod:`modular_vtol_sim.loop.engines` runs: local processes (the default), a Dask
cluster, or any executor with ``submit`` and ``Future.result()``; nothing assumes one
machine. The rows are keyed by run index: each run is written once, in run order,
whatever order the batches finish in and however often an engine ran one again (a lost
worker's tasks).

**Batched.** A batch's runs go through the batched closed loop
(:func:`~modular_vtol_sim.loop.batched.run_batch`: its runs advanced together, the
scenario's own disturbances evaluated once), whose rows are ``run_task``'s to round-off
(1e-9), unless :func:`run_by_run_reason` names a reason to run them one by one
(``run_closed_loop``, one run per task): scenario events (the batched loop does not
change bodies), or an allocator factory that is not the project's (the batched loop's
gain is the project allocator's fast path). ``batched=False`` asks for that too.
A run's row does not depend on the batch it ran in.

Reproducibility: the drawn conditions of run k are bit-identical for any worker count.
So are the outcomes: the project's allocator is deterministic (the same targets in
the same order give bit-identical commands; the simulator gives it no time budget),
and a run leaves nothing behind in its process that reaches the next one: every
object a run uses (plant, controller, allocator with its warm start, the gust's
sinusoids) is built from its task, and the compiled kernels keep no state between
calls and read no memory they did not write. So a worker process runs any number of
runs one after another (tested: the same run first, tenth and hundredth in one process,
other runs in between and freed memory scribbled on before each).

What a run draws (:class:`SweepSpec`):

* a gust (:class:`~modular_vtol_sim.plant.disturbances.GustDisturbance`) added to the
  scenario's disturbances: force std ``s`` on x and y and ``s / 2`` on z (world NED, N),
  ``s`` uniform in ``gust_std``, its own seed;
* a payload of mass uniform in ``payload_mass`` (kg) at the module centroid shifted
  sideways by up to ``payload_offset`` (m, structure FRD), replacing the scenario's
  payload (a draw of 0 kg keeps the scenario's own, if any);
* with probability ``failure_fraction``, one single failure of
  :func:`modular_vtol_model.analysis.failures.single_failures` (a module or one actuator) from
  t = 0, given to the allocator (``set_failed_modules`` / ``set_stuck_actuator``) and
  to the plant (the failed inputs held at their value, T = 0 for a stopped fan, whatever
  is commanded: :meth:`~modular_vtol_sim.plant.actuators.ActuatorModel.fix_inputs`).

A run succeeds when it did not diverge and its final position error is at most
``success_error`` (m).

>>> from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
>>> from modular_vtol_sim.plant.scenario import Scenario
>>> rows = run_sweep(ring(PROTOTYPE_MODULE, 3, 0.7), Scenario(duration=0.5), SweepSpec(runs=2, seed=3))
>>> [row['run'] for row in rows], sorted(rows[0]) == sorted(CSV_COLUMNS)
([0, 1], True)
>>> [len(runs) for runs in batch_runs(10, workers=1)]  # at least 4 batches per worker
[2, 3, 2, 3]
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from modular_vtol_allocator.control.controller import AUTO_MODE, DEFAULT_GAINS, ControllerGains, select_mode
from modular_vtol_model.analysis.failures import Failure, FailureValue, parse_failure_value, single_failures
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.vehicle import Payload, Vehicle
from modular_vtol_sim.loop.engines import Engine, Executor, as_engine, local_engine
from modular_vtol_sim.plant.disturbances import GustDisturbance
from modular_vtol_sim.plant.scenario import Scenario

if TYPE_CHECKING:
    from modular_vtol_sim.loop.batched import BatchRun

#: Columns of the sweep CSV, one row per run (SI units; errors in m, attitude in deg).
CSV_COLUMNS = (
    'run',
    'seed',
    'gust_seed',
    'gust_std',
    'payload_mass',
    'payload_x',
    'payload_y',
    'payload_z',
    'failure',
    'final_error',
    'max_error',
    'max_attitude_deg',
    'saturated_fraction',
    'diverged',
    'success',
)


#: Corner frequency of the drawn gusts (Hz): the scenario files' turbulence.
GUST_CORNER_FREQUENCY = 0.5

#: Gust seeds are drawn below this (the scenario schema's non-negative integers).
GUST_SEED_LIMIT = 2**31

#: Most runs in one batch: the batched loop's cost per run is flat from a few dozen runs
#: on, while a batch's records (about 0.4 MB per five-second run) stay in memory until
#: its rows are made, and a batch is what a lost worker makes the engine run again.
MAX_BATCH_RUNS = 64

#: Batches per worker at least, when there are runs enough: they finish at different
#: times, so the workers stay busy to the end.
BATCHES_PER_WORKER = 4


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep varies.

    Attributes:
        runs: number of runs K >= 1.
        seed: base seed; run k uses ``default_rng([seed, k])``.
        gust_std: (low, high) of the gust force std on x and y (N, world NED).
        payload_mass: (low, high) payload mass (kg); a draw of 0 keeps the scenario's payload.
        payload_offset: largest sideways payload offset from the module centroid (m).
        failure_fraction: probability of a failure in a run, in [0, 1].
        failure_value: what a failed input does (only ``stuck_at_hover`` is simulated).
        duration: simulated time per run (s); None: the scenario's.
        success_error: largest final position error of a successful run (m).
    """

    runs: int
    seed: int = 0
    gust_std: tuple[float, float] = (0.0, 0.5)
    payload_mass: tuple[float, float] = (0.0, 1.0)
    payload_offset: float = 0.05
    failure_fraction: float = 0.5
    failure_value: FailureValue = FailureValue.STUCK_AT_HOVER
    duration: float | None = None
    success_error: float = 0.3

    def __post_init__(self) -> None:
        if int(self.runs) != self.runs or self.runs < 1:
            raise ModelError(f'runs must be an integer >= 1, got {self.runs}')
        if int(self.seed) != self.seed or self.seed < 0:
            raise ModelError(f'seed must be an integer >= 0, got {self.seed}')
        for name in ('gust_std', 'payload_mass'):
            low, high = getattr(self, name)
            if not (math.isfinite(low) and math.isfinite(high) and 0 <= low <= high):
                raise ModelError(f'{name} must be a range 0 <= low <= high, got {(low, high)}')
        if not (math.isfinite(self.payload_offset) and self.payload_offset >= 0):
            raise ModelError(f'payload offset must be >= 0, got {self.payload_offset}')
        if not 0.0 <= self.failure_fraction <= 1.0:
            raise ModelError(f'failure fraction must be in [0, 1], got {self.failure_fraction}')
        object.__setattr__(self, 'failure_value', parse_failure_value(self.failure_value))
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration > 0):
            raise ModelError(f'duration must be > 0, got {self.duration}')
        if not (math.isfinite(self.success_error) and self.success_error > 0):
            raise ModelError(f'success error must be > 0, got {self.success_error}')


@dataclass(frozen=True, eq=False)
class SweepTask:
    """One run, self-contained and picklable: what a worker process (or machine) needs.

    Attributes:
        run: index k.
        seed: the sweep's base seed.
        vehicle: the vehicle without the drawn payload.
        scenario: the scenario with the drawn payload and gust.
        failure: the drawn failure, or None.
        gains: controller gains.
        duration: s, or None for the scenario's.
        success_error: m.
        gust_seed / gust_std: the drawn gust (for the CSV).
        allocator_factory: ``(vehicle, mode, failure) -> allocator``, a picklable
            top-level function; :func:`project_allocator` by default.
    """

    run: int
    seed: int
    vehicle: Vehicle
    scenario: Scenario
    failure: Failure | None
    gains: ControllerGains
    duration: float | None
    success_error: float
    gust_seed: int
    gust_std: float
    allocator_factory: Callable[[Vehicle, str, Failure | None], Any] | None = None


def project_allocator(vehicle: Vehicle, mode: str, failure: Failure | None) -> Any:
    """The project's allocator in ``mode`` with ``failure`` declared through its failure mode."""
    from modular_vtol_allocator.allocation.allocator import Allocator

    allocator = Allocator(vehicle, mode=mode)
    if failure is not None:
        modules, commands, stuck = failure.allocator_commands(vehicle)
        if modules:
            allocator.set_failed_modules(modules, commands=commands)
        for module, actuator, value in stuck:
            allocator.set_stuck_actuator(module, actuator, value)
    return allocator


def make_tasks(
    vehicle: Vehicle,
    scenario: Scenario,
    spec: SweepSpec,
    gains: ControllerGains = DEFAULT_GAINS,
    allocator_factory: Callable[[Vehicle, str, Failure | None], Any] | None = None,
    runs: range | None = None,
) -> list[SweepTask]:
    """The K runs of a sweep (or those of ``runs``); run k's draws come from
    ``default_rng([spec.seed, k])`` only."""
    failures = single_failures(vehicle, spec.failure_value)
    bare = vehicle.with_payload(None)  # every run that draws a payload flies it instead of the vehicle's own
    tasks = []
    for k in range(spec.runs) if runs is None else runs:
        rng = np.random.default_rng([spec.seed, k])
        gust_std = float(rng.uniform(*spec.gust_std))
        gust_seed = int(rng.integers(GUST_SEED_LIMIT))
        mass = float(rng.uniform(*spec.payload_mass))
        radius, angle = spec.payload_offset * math.sqrt(rng.uniform()), rng.uniform(-math.pi, math.pi)
        position = vehicle.module_centroid + np.array([radius * math.cos(angle), radius * math.sin(angle), 0.0])
        failed = rng.uniform() < spec.failure_fraction
        choice = int(rng.integers(len(failures)))
        gust = GustDisturbance(
            force_std=(gust_std, gust_std, gust_std / 2), corner_frequency=GUST_CORNER_FREQUENCY, seed=gust_seed
        )
        payload = Payload(mass=mass, position=position) if mass > 0 else scenario.payload
        run_scenario = dataclasses.replace(scenario, payload=payload, disturbances=(*scenario.disturbances, gust))
        tasks.append(
            SweepTask(
                run=k,
                seed=spec.seed,
                vehicle=bare if mass > 0 else vehicle,
                scenario=run_scenario,
                failure=failures[choice] if failed else None,
                gains=gains,
                duration=spec.duration,
                success_error=spec.success_error,
                gust_seed=gust_seed,
                gust_std=gust_std,
                allocator_factory=allocator_factory,
            )
        )
    return tasks


def _allocator_and_failed_inputs(task: SweepTask) -> tuple[Any, dict[int, float] | None]:
    """The run's allocator (its factory's, the drawn failure declared) and the plant inputs
    its failure holds."""
    loaded = task.scenario.vehicle_for(task.vehicle)
    requested = task.scenario.mode if task.scenario.mode != AUTO_MODE else task.gains.mode
    factory = project_allocator if task.allocator_factory is None else task.allocator_factory
    allocator = factory(loaded, select_mode(loaded, requested).value, task.failure)
    return allocator, None if task.failure is None else task.failure.fixed_inputs(loaded)


def _row(task: SweepTask, summary: dict[str, Any]) -> dict[str, Any]:
    """The CSV row of ``task`` from its run's summary."""
    payload = task.scenario.payload
    where = np.zeros(3) if payload is None else payload.position
    success = (not summary['diverged']) and summary['final_position_error'] <= task.success_error
    return {
        'run': task.run, 'seed': task.seed, 'gust_seed': task.gust_seed, 'gust_std': task.gust_std,
        'payload_mass': 0.0 if payload is None else float(payload.mass),
        'payload_x': float(where[0]), 'payload_y': float(where[1]), 'payload_z': float(where[2]),
        'failure': 'none' if task.failure is None else task.failure.label,
        'final_error': summary['final_position_error'], 'max_error': summary['max_position_error'],
        'max_attitude_deg': summary['max_attitude_error_deg'], 'saturated_fraction': summary['saturated_fraction'],
        'diverged': bool(summary['diverged']), 'success': bool(success),
    }  # fmt: skip


def run_task(task: SweepTask) -> dict[str, Any]:
    """Simulate one run on its own (``run_closed_loop``, in whatever process or machine it
    lands) and return its CSV row."""
    from modular_vtol_sim.loop.closed_loop import run_closed_loop

    allocator, failed = _allocator_and_failed_inputs(task)
    # The run's own allocator holds the drawn failure; scenario events still happen in the
    # plant, unannounced to the controller and allocator (informed=False).
    summary = run_closed_loop(
        task.vehicle,
        task.scenario,
        task.gains,
        allocator=allocator,
        duration=task.duration,
        failed_inputs=failed,
        informed=False,
    ).summary
    return _row(task, summary)


@dataclass(frozen=True, eq=False)
class SweepBatch:
    """Consecutive runs of a sweep, one engine task: picklable, self-contained; its runs'
    tasks are drawn (:func:`make_tasks`) where it runs.

    Attributes:
        vehicle, scenario, spec, gains, allocator_factory: the sweep's, as :func:`make_tasks` takes them.
        runs: the run indices, consecutive.
        batched: run them together (:func:`~modular_vtol_sim.loop.batched.run_batch`), or
            one by one (:func:`run_task`).
    """

    vehicle: Vehicle
    scenario: Scenario
    spec: SweepSpec
    gains: ControllerGains
    allocator_factory: Callable[[Vehicle, str, Failure | None], Any] | None
    runs: range
    batched: bool

    def tasks(self) -> list[SweepTask]:
        """The runs' tasks, as :func:`make_tasks` draws them."""
        return make_tasks(self.vehicle, self.scenario, self.spec, self.gains, self.allocator_factory, self.runs)


def run_by_run_reason(scenario: Scenario, allocator_factory: Callable[..., Any] | None = None) -> str | None:
    """Why a sweep of ``scenario`` with ``allocator_factory`` runs its runs one by one, or None
    if the batched loop takes them."""
    if scenario.events:
        return f'scenario {scenario.name!r} has events, and the batched loop does not change bodies'
    if allocator_factory is not None and allocator_factory is not project_allocator:
        name = getattr(allocator_factory, '__qualname__', repr(allocator_factory))
        return f"the allocator factory {name} is not the project's, whose fast path the batched loop runs"
    return None


def batch_runs(runs: int, workers: int = 1, batched: bool = True) -> list[range]:
    """Runs ``0 ... runs - 1`` in consecutive batches of sizes that differ by one at most: at
    least :data:`BATCHES_PER_WORKER` per worker (while there are runs enough) and at most
    :data:`MAX_BATCH_RUNS` runs each; one run per batch when not ``batched``."""
    count = runs if not batched else max(math.ceil(runs / MAX_BATCH_RUNS), min(runs, BATCHES_PER_WORKER * workers))
    bounds = [k * runs // count for k in range(count + 1)] if runs else [0]
    return [range(a, b) for a, b in itertools.pairwise(bounds)]


def run_sweep_batch(batch: SweepBatch) -> list[dict[str, Any]]:
    """Simulate a batch's runs (in whatever process or machine it lands) and return their
    CSV rows, in run order."""
    tasks = batch.tasks()
    if not batch.batched:
        return [run_task(task) for task in tasks]
    from modular_vtol_sim.loop.batched import run_batch

    results = run_batch([batch_run_of(task) for task in tasks], tasks[0].gains, tasks[0].duration)
    return [_row(task, result.summary) for task, result in zip(tasks, results, strict=True)]


def batch_run_of(task: SweepTask) -> BatchRun:
    """The run of ``task`` for :func:`~modular_vtol_sim.loop.batched.run_batch`: an intact
    run's allocator is the project's in the run's mode (run_batch's own), a failed run's
    its factory's with the failure declared, and the plant holds its failed inputs."""
    from modular_vtol_sim.loop.batched import BatchRun

    if task.failure is None and task.allocator_factory in (None, project_allocator):
        return BatchRun(task.vehicle, task.scenario)
    return BatchRun(task.vehicle, task.scenario, *_allocator_and_failed_inputs(task))


def run_sweep(
    vehicle: Vehicle,
    scenario: Scenario,
    spec: SweepSpec,
    gains: ControllerGains = DEFAULT_GAINS,
    workers: int = 1,
    executor: Engine | Executor | None = None,
    progress: Callable[[int, int], None] | None = None,
    allocator_factory: Callable[[Vehicle, str, Failure | None], Any] | None = None,
    batched: bool = True,
) -> list[dict[str, Any]]:
    """Run the sweep; rows sorted by run index, each run once (identical for any engine
    and number of workers).

    Args:
        workers: processes of the default engine
            (:func:`~modular_vtol_sim.loop.engines.local_engine`); with ``executor``, the
            workers to make batches for unless the engine says how many it has.
        executor: an :class:`~modular_vtol_sim.loop.engines.Engine` (local processes, a
            Dask cluster: :func:`~modular_vtol_sim.loop.engines.open_engine`) or any
            object with ``submit`` whose futures have ``result()``.
        progress: called with (runs done, runs) as runs finish.
        allocator_factory: see :class:`SweepTask`.
        batched: run the runs together in batches where :func:`run_by_run_reason` allows.

    Raises:
        RuntimeError: the engine returned no row for some run (an engine that lost a task).
    """
    if int(workers) != workers or workers < 1:
        raise ModelError(f'workers must be an integer >= 1, got {workers}')
    together = batched and run_by_run_reason(scenario, allocator_factory) is None

    def work(parallel: int) -> list[SweepBatch]:
        return [
            SweepBatch(vehicle, scenario, spec, gains, allocator_factory, runs, together)
            for runs in batch_runs(spec.runs, parallel, together)
        ]

    if executor is not None:
        engine = as_engine(executor)
        return _collect(engine, work(getattr(engine, 'workers', None) or workers), progress)
    with local_engine(workers) as engine:
        return _collect(engine, work(workers), progress)


def _collect(
    engine: Engine, work: Sequence[SweepBatch], progress: Callable[[int, int], None] | None
) -> list[dict[str, Any]]:
    """Run every batch on ``engine``; report progress as runs come back; one row per run, in run order.

    A run that comes back twice (an engine that ran its batch again) keeps its first row:
    the second is bit-identical, the run being a function of its task alone.
    """
    rows: dict[int, dict[str, Any]] = {}
    runs = sum(len(batch.runs) for batch in work)
    for _, batch_rows in engine.results(run_sweep_batch, work):
        for row in batch_rows:
            if row['run'] in rows:
                continue
            rows[row['run']] = row
            if progress is not None:
                progress(len(rows), runs)
    missing = [run for batch in work for run in batch.runs if run not in rows]
    if missing:
        raise RuntimeError(f'the engine returned no row for runs {missing}')
    return [rows[run] for run in sorted(rows)]


def write_csv(rows: Sequence[dict[str, Any]], path: str | Path) -> None:
    """One row per run, columns :data:`CSV_COLUMNS` (floats written exactly, as repr)."""
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.DictWriter(stream, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def summarise_sweep(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Success rate overall, with and without a failure; error percentiles (m); diverged runs."""
    final = np.array([r['final_error'] for r in rows], dtype=float)
    maxima = np.array([r['max_error'] for r in rows], dtype=float)

    def rate(subset: list[dict[str, Any]]) -> float | None:
        return None if not subset else sum(r['success'] for r in subset) / len(subset)

    finite = final[np.isfinite(final)]
    return {
        'runs': len(rows),
        'success_rate': rate(list(rows)),
        'success_rate_intact': rate([r for r in rows if r['failure'] == 'none']),
        'success_rate_failed': rate([r for r in rows if r['failure'] != 'none']),
        'diverged': sum(r['diverged'] for r in rows),
        'final_error_median': float(np.median(finite)) if finite.size else math.inf,
        'final_error_p95': float(np.percentile(finite, 95)) if finite.size else math.inf,
        'max_error_max': float(np.max(maxima)) if maxima.size else math.inf,
    }


def plot_sweep(rows: Sequence[dict[str, Any]], path: str | Path, title: str = '') -> None:
    """Success rate (intact / failed), final and max error distributions, error vs gust: one PNG."""
    import matplotlib.pyplot as plt

    fig = sweep_figure(rows, title)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def sweep_figure(rows: Sequence[dict[str, Any]], title: str = '') -> Any:
    """The matplotlib Figure that :func:`plot_sweep` writes (Agg backend); the caller closes it."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    summary = summarise_sweep(rows)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    labels = ['all', 'intact', 'failed']
    rates = [summary['success_rate'], summary['success_rate_intact'], summary['success_rate_failed']]
    axes[0].bar(labels, [0.0 if r is None else r for r in rates], color=['grey', 'tab:green', 'tab:red'])
    axes[0].set_ylim(0, 1)
    axes[0].set_ylabel('success rate')
    final = np.array([r['final_error'] for r in rows], dtype=float)
    maxima = np.array([r['max_error'] for r in rows], dtype=float)
    bins = max(5, int(math.sqrt(len(rows))))
    axes[1].hist([final[np.isfinite(final)], maxima[np.isfinite(maxima)]], bins=bins, label=['final', 'max'])
    axes[1].set_xlabel('position error (m)')
    axes[1].set_ylabel('runs')
    axes[1].legend()
    failed = np.array([r['failure'] != 'none' for r in rows])
    gust = np.array([r['gust_std'] for r in rows], dtype=float)
    for mask, colour, name in ((~failed, 'tab:green', 'intact'), (failed, 'tab:red', 'failed')):
        axes[2].scatter(gust[mask], maxima[mask], c=colour, label=name, s=14)
    axes[2].set_xlabel('gust force std (N)')
    axes[2].set_ylabel('max position error (m)')
    axes[2].legend()
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(title or f"{summary['runs']} runs, success {summary['success_rate']:.0%}")
    fig.tight_layout()
    return fig


#: Batch sizes :func:`batched_throughput` times by default.
THROUGHPUT_SIZES = (1, 64, 256, 1024)


def batched_throughput(
    vehicle: Vehicle,
    scenario: Scenario,
    sizes: Sequence[int] = THROUGHPUT_SIZES,
    duration: float = 5.0,
    seed: int = 0,
    failure_fraction: float = 0.0,
) -> list[dict[str, float]]:
    """Time the batched loop (:func:`~modular_vtol_sim.loop.batched.run_batch`) on a gust
    sweep, one batch per size in ``sizes``.

    The runs are those of ``modular-vtol sweep`` (:func:`make_tasks`: a seeded gust and
    payload each, a failure in ``failure_fraction`` of them, 0 by default) of ``duration``
    s. Rows: ``runs`` (B), ``us_per_vehicle_step`` (the whole call, set-up and results
    included, wall clock), ``cpu_us_per_vehicle_step`` (the same in this process's CPU
    time: what a shared machine's other load does not change), ``loop_us_per_vehicle_step``
    (the loop alone, wall clock), ``allocate_us_per_vehicle_step`` (the part of the loop
    in the allocators' own ``allocate()``, for the ticks the fast path could not answer),
    ``real_time_factor`` (simulated vehicle-seconds per wall second, whole call) and
    ``diverged`` (runs).
    """
    from modular_vtol_sim.loop.batched import run_batch

    rows = []
    for size in sizes:
        tasks = make_tasks(vehicle, scenario, SweepSpec(runs=size, seed=seed, failure_fraction=failure_fraction))
        runs = [batch_run_of(task) for task in tasks]
        start, cpu_start = time.perf_counter(), time.process_time()
        results = run_batch(runs, duration=duration)
        elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu_start
        vehicle_steps = sum(r.summary['duration'] / r.summary['time_step'] for r in results)
        loop = sum(r.summary['wall_time'] for r in results)  # each run's share of the loop
        allocate = sum(r.summary['mean_allocation_time'] * r.summary['duration'] * r.summary['controller_rate']
                       for r in results)  # fmt: skip
        rows.append(
            {
                'runs': float(size),
                'us_per_vehicle_step': elapsed / vehicle_steps * 1e6,
                'cpu_us_per_vehicle_step': cpu / vehicle_steps * 1e6,
                'loop_us_per_vehicle_step': loop / vehicle_steps * 1e6,
                'allocate_us_per_vehicle_step': allocate / vehicle_steps * 1e6,
                'real_time_factor': vehicle_steps * results[0].summary['time_step'] / elapsed,
                'diverged': float(sum(r.summary['diverged'] for r in results)),
            }
        )
    return rows


def throughput_table(rows: Sequence[Mapping[str, float]]) -> str:
    """:func:`batched_throughput`'s rows as a text table."""
    header = f"{'B':>6}{'us/vehicle-step':>17}{'(CPU)':>8}{'(loop)':>9}{'(alloc)':>9}"
    lines = [header + f"{'x real time':>13}{'diverged':>10}"]
    for row in rows:
        lines.append(
            f"{row['runs']:>6.0f}{row['us_per_vehicle_step']:>17.2f}{row['cpu_us_per_vehicle_step']:>8.2f}"
            f"{row['loop_us_per_vehicle_step']:>9.2f}{row['allocate_us_per_vehicle_step']:>9.2f}"
            f"{row['real_time_factor']:>12.0f}x{row['diverged']:>10.0f}"
        )
    return '\n'.join(lines)


__all__ = [
    'CSV_COLUMNS',
    'THROUGHPUT_SIZES',
    'SweepBatch',
    'SweepSpec',
    'SweepTask',
    'batch_run_of',
    'batched_throughput',
    'batch_runs',
    'make_tasks',
    'plot_sweep',
    'project_allocator',
    'run_by_run_reason',
    'run_sweep',
    'run_sweep_batch',
    'run_task',
    'summarise_sweep',
    'sweep_figure',
    'throughput_table',
    'write_csv',
]
