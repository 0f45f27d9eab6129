"""Robustness sweeps: same seed, same results with 1 and 2 workers, and for a run first,
tenth or hundredth in one process; draws depend on (seed, k) only; failures reach the
allocator; CSV, plot and the ``sweep`` command. Dask: test_sweep_dask.py."""

from __future__ import annotations

import concurrent.futures
import csv
import itertools
import json
import math
import multiprocessing
from dataclasses import dataclass

import numpy as np
import pytest

from modular_vtol_model import load_vehicle
from modular_vtol_model.analysis.failures import Failure
from modular_vtol_model.errors import ModelError
from modular_vtol_sim.cli.main import main
from modular_vtol_sim.loop.sweep import (
    CSV_COLUMNS,
    SweepSpec,
    make_tasks,
    run_sweep,
    run_task,
    summarise_sweep,
    write_csv,
)
from modular_vtol_sim.plant.disturbances import StepDisturbance
from modular_vtol_sim.plant.dynamics import RigidBodyState
from modular_vtol_sim.plant.scenario import Scenario

#: Short runs: 2 s of simulated time each (the machine has 2 shared cores).
SPEC = SweepSpec(runs=4, seed=11, duration=2.0, gust_std=(0.1, 0.6), failure_fraction=0.5)

#: Starts 1.8 m from the setpoint: the allocator is saturated on every tick from the
#: first, so each run goes through the cascade's active-set kernel and its warm start.
SATURATING = Scenario(name='far', initial_state=RigidBodyState.at_rest(np.array([1.5, -1.0, -1.0])))


def _scribble_on_freed_memory() -> None:
    """Leave NaN and huge numbers in memory just freed, of the sizes the plant, the
    controller and the allocator allocate, so that the next allocations of those sizes
    likely get it back: a kernel that read memory it did not write would change its answer."""
    junk = [np.full(size, np.nan) for size in range(1, 256) for _ in range(4)]
    junk += [np.full((size, size), 1e300) for size in range(1, 32)]
    del junk


#: Columns drawn from (seed, k) alone, before any simulation.
DRAWN = ('run', 'seed', 'gust_seed', 'gust_std', 'payload_mass', 'payload_x', 'payload_y', 'payload_z', 'failure')


@dataclass
class Allocation:
    status: str
    commands: np.ndarray
    achieved_wrench: np.ndarray
    residual: float


class ClippedPseudoInverse:
    """A deterministic stand-in allocator: least squares on the free inputs, clipped to the box."""

    def __init__(self, vehicle, failure: Failure | None) -> None:
        self.fa = vehicle.fa_matrix
        self.lower, self.upper = vehicle.wrench_box()
        self.gain = np.tile(np.diag(vehicle.module.gain(vehicle.hover_thrust)), vehicle.n_modules)
        self.fixed = np.zeros(self.lower.size)
        self.free = np.ones(self.lower.size, dtype=bool)
        if failure is not None:
            columns, values = failure.fixed_wrench(vehicle)
            self.free[columns] = False
            self.fixed[columns] = values
        self.pinv = np.linalg.pinv(self.fa[:, self.free])

    def allocate(self, wrench):
        w = self.fixed.copy()
        w[self.free] = np.clip(
            self.pinv @ (wrench - self.fa @ self.fixed), self.lower[self.free], self.upper[self.free]
        )
        achieved = self.fa @ w
        residual = float(np.linalg.norm(wrench - achieved))
        return Allocation(
            'exact' if residual <= 1e-6 else 'saturated', (w / self.gain).reshape(-1, 4), achieved, residual
        )


def deterministic_allocator(vehicle, mode: str, failure: Failure | None) -> ClippedPseudoInverse:
    return ClippedPseudoInverse(vehicle, failure)


class InlineExecutor:
    """Not a concurrent.futures executor: only ``submit`` and ``result()``, like a cluster client."""

    class _Done:
        def __init__(self, value) -> None:
            self.value = value

        def result(self):
            return self.value

    def submit(self, fn, *args):
        return self._Done(fn(*args))


@pytest.fixture
def planar3(vehicles_dir):
    return load_vehicle(vehicles_dir / 'planar3.yaml')


def test_same_seed_identical_rows_with_one_and_two_workers(planar3) -> None:
    """With a deterministic allocator every column is bit-identical, for any worker count."""
    scenario = Scenario(name='hover')
    fork = multiprocessing.get_context('fork')  # the stand-in lives in this test module
    with concurrent.futures.ProcessPoolExecutor(1, mp_context=fork) as pool:
        one = run_sweep(planar3, scenario, SPEC, executor=pool, allocator_factory=deterministic_allocator)
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=fork) as pool:
        two = run_sweep(planar3, scenario, SPEC, executor=pool, allocator_factory=deterministic_allocator)
    assert one == two
    assert [r['run'] for r in one] == list(range(SPEC.runs))
    assert {r['failure'] for r in one} != {'none'} and len({r['gust_seed'] for r in one}) == SPEC.runs


def test_project_allocator_identical_rows_with_one_and_two_workers(planar3) -> None:
    """The project's allocator too: every column, metrics included, is bit-identical for
    1 and 2 workers, whose processes each run several runs in turn."""
    scenario = Scenario(name='hover')
    one = run_sweep(planar3, scenario, SPEC, workers=1)
    two = run_sweep(planar3, scenario, SPEC, workers=2)
    assert one == two
    assert {r['failure'] for r in one} != {'none'}


def test_reused_worker_gives_the_rows_of_a_fresh_process_per_run(planar3) -> None:
    """The default engine's one worker runs all runs in turn; a pool that starts a new
    process for every run is the reference (nothing can pass from one run to the next)."""
    spec = SweepSpec(runs=4, seed=12, duration=0.5, gust_std=(0.1, 0.6), failure_fraction=0.5)
    forkserver = multiprocessing.get_context('forkserver')
    with concurrent.futures.ProcessPoolExecutor(1, mp_context=forkserver, max_tasks_per_child=1) as fresh:
        reference = run_sweep(planar3, SATURATING, spec, executor=fresh)
    assert run_sweep(planar3, SATURATING, spec, workers=1) == reference
    assert all(row['saturated_fraction'] > 0 for row in reference)  # the cascade's active set ran


def test_same_run_first_tenth_and_hundredth_in_one_process_is_bit_identical(planar3) -> None:
    """One process runs 100 runs, other conditions in between (failures, saturation,
    gusts, payloads) and freed memory scribbled on before each: the probe run gives the
    same row, every column, at positions 1, 10 and 100."""
    spec = SweepSpec(runs=49, seed=31, duration=0.2, gust_std=(0.1, 2.0), failure_fraction=0.6)
    probe, *saturated = make_tasks(planar3, SATURATING, spec)
    hover = make_tasks(planar3, Scenario(name='hover'), spec)
    others = [task for pair in itertools.zip_longest(saturated, hover) for task in pair if task is not None]
    order = [probe, *others[:8], probe, *others[8:], probe]
    assert len(order) == 100 and [k for k, task in enumerate(order) if task is probe] == [0, 9, 99]
    rows = []
    for task in order:
        _scribble_on_freed_memory()
        rows.append(run_task(task))
    first, tenth, hundredth = rows[0], rows[9], rows[99]
    assert first == tenth == hundredth
    assert first['run'] == 0 and first['saturated_fraction'] > 0
    assert any(r['failure'] != 'none' for r in rows) and any(r['saturated_fraction'] == 0 for r in rows)


def test_draws_depend_on_seed_and_run_index_only(planar3) -> None:
    scenario = Scenario(name='hover')
    few = make_tasks(planar3, scenario, SweepSpec(runs=3, seed=5))
    many = make_tasks(planar3, scenario, SweepSpec(runs=6, seed=5))
    other = make_tasks(planar3, scenario, SweepSpec(runs=3, seed=6))

    def key(task):
        payload = task.scenario.payload
        return task.gust_seed, task.gust_std, task.failure, None if payload is None else payload.mass

    assert [key(t) for t in few] == [key(t) for t in many[:3]]
    assert [key(t) for t in few] != [key(t) for t in other]
    for task in many:  # the scenario keeps its own disturbances and gains one gust
        assert len(task.scenario.disturbances) == len(scenario.disturbances) + 1


def test_failures_reach_the_allocator_and_the_plant(planar3) -> None:
    """A module stuck at hover: the commands the plant gets for it stay at [T_hov, 0, 0, 0]."""
    spec = SweepSpec(runs=3, seed=2, duration=1.0, failure_fraction=1.0, payload_mass=(0.0, 0.0))
    tasks = make_tasks(planar3, Scenario(name='hover'), spec)
    assert all(t.failure is not None for t in tasks)
    from modular_vtol_sim.loop.closed_loop import run_closed_loop
    from modular_vtol_sim.loop.sweep import project_allocator

    failure = Failure(modules=(1,), value='stuck_at_hover')
    allocator = project_allocator(planar3, 'fa', failure)
    push = Scenario(name='push', duration=1.0, disturbances=(StepDisturbance(force=(0.0, 0.5, 0.0)),))
    result = run_closed_loop(planar3, push, allocator=allocator)
    held = result.commands[:-1, 1]
    assert np.allclose(held, [planar3.hover_thrust, 0.0, 0.0, 0.0])
    assert not np.allclose(result.commands[:-1, 0], [planar3.hover_thrust, 0.0, 0.0, 0.0])
    row = run_task(tasks[0])
    assert row['failure'] == tasks[0].failure.label


def test_any_executor_with_submit_and_result(planar3) -> None:
    spec = SweepSpec(runs=2, seed=3, duration=1.0)
    inline = run_sweep(
        planar3, Scenario(name='hover'), spec, executor=InlineExecutor(), allocator_factory=deterministic_allocator
    )
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=multiprocessing.get_context('fork')) as pool:
        local = run_sweep(
            planar3, Scenario(name='hover'), spec, executor=pool, allocator_factory=deterministic_allocator
        )
    assert inline == local


class ReplayingEngine:
    """An engine that, as after a lost worker, hands back some runs twice, in reverse
    order, and may drop the last run."""

    def __init__(self, repeated: tuple[int, ...], drop_last: bool = False) -> None:
        self.repeated = repeated
        self.drop_last = drop_last

    def results(self, fn, arguments):
        indices = list(range(len(arguments) - (1 if self.drop_last else 0)))[::-1]
        for index in [*indices[:2], *self.repeated, *indices[2:]]:
            yield index, fn(arguments[index])


def test_each_run_once_in_run_order_whatever_the_engine_hands_back(planar3) -> None:
    spec = SweepSpec(runs=4, seed=5, duration=0.2)
    expected = [run_task(task) for task in make_tasks(planar3, Scenario(name='hover'), spec)]
    progress: list[tuple[int, int]] = []
    rows = run_sweep(
        planar3, Scenario(name='hover'), spec, executor=ReplayingEngine(repeated=(3, 2)),
        progress=lambda done, total: progress.append((done, total)),
    )  # fmt: skip
    assert rows == expected and [row['run'] for row in rows] == [0, 1, 2, 3]
    assert progress == [(1, 4), (2, 4), (3, 4), (4, 4)]
    with pytest.raises(RuntimeError, match=r'no row for runs \[3\]'):
        run_sweep(planar3, Scenario(name='hover'), spec, executor=ReplayingEngine(repeated=(), drop_last=True))


def test_stopped_fan_reaches_the_plant_and_planar3_cannot_hover(planar3) -> None:
    """A stopped fan (T = 0, vanes silent): two of planar3's fans give at most 31.8 N
    against its 44.1 N weight, so a run with a thrust lost falls; a lost vane (held at 0)
    and intact runs hover. Seed 3 draws one of each."""
    spec = SweepSpec(
        runs=4,
        seed=3,
        duration=2.0,
        failure_fraction=0.5,
        failure_value='thrust_lost',
        payload_mass=(0.0, 0.0),
        gust_std=(0.0, 0.0),
    )
    rows = run_sweep(planar3, Scenario(name='hover'), spec, executor=InlineExecutor())
    assert [r['failure'] for r in rows] == ['module 2 thrust lost', 'none', 'module 1 vane_z lost', 'none']
    for row in rows:
        fan_stopped = 'thrust' in row['failure']
        assert row['success'] == (not fan_stopped), row
        assert (row['max_error'] > 1.0) == fan_stopped, row  # falls at about g / 3


def test_spec_refuses_bad_values() -> None:
    with pytest.raises(ModelError, match='runs must be'):
        SweepSpec(runs=0)
    with pytest.raises(ModelError, match='failure fraction'):
        SweepSpec(runs=2, failure_fraction=1.5)


def test_csv_and_summary(tmp_path) -> None:
    rows = [
        {
            **{k: 0 for k in CSV_COLUMNS},
            'run': 0,
            'failure': 'none',
            'final_error': 0.1,
            'max_error': 0.2,
            'success': True,
            'diverged': False,
        },
        {
            **{k: 0 for k in CSV_COLUMNS},
            'run': 1,
            'failure': 'module 0 stuck at hover',
            'final_error': 0.5,
            'max_error': 0.9,
            'success': False,
            'diverged': False,
        },
    ]
    path = tmp_path / 'runs.csv'
    write_csv(rows, path)
    with open(path, newline='') as stream:
        back = list(csv.DictReader(stream))
    assert list(back[0]) == list(CSV_COLUMNS) and back[1]['failure'] == 'module 0 stuck at hover'
    summary = summarise_sweep(rows)
    assert summary['success_rate'] == 0.5 and summary['success_rate_intact'] == 1.0
    assert summary['success_rate_failed'] == 0.0 and summary['max_error_max'] == 0.9


def test_sweep_figure_plots_rates_errors_and_gusts() -> None:
    import matplotlib.pyplot as plt

    from modular_vtol_sim.loop.sweep import sweep_figure

    # (failure, success, final error, max error, gust std): 2 of 3 intact runs and 0 of 2 failed succeed
    runs = [
        ('none', True, 0.1, 0.2, 0.0),
        ('none', True, 0.2, 0.4, 0.5),
        ('none', False, 0.3, 1.5, 1.0),
        ('module 0 stuck at hover', False, 0.8, 2.0, 0.5),
        ('module 1 stuck at hover', False, float('nan'), float('inf'), 1.0),
    ]
    rows = [
        {**{k: 0 for k in CSV_COLUMNS}, 'run': i, 'failure': f, 'success': ok, 'diverged': not math.isfinite(e),
         'final_error': e, 'max_error': m, 'gust_std': g}
        for i, (f, ok, e, m, g) in enumerate(runs)
    ]  # fmt: skip
    fig = sweep_figure(rows, title='five runs')
    try:
        rates, errors, gusts = fig.axes
        assert len(fig.axes) == 3 and fig.texts[0].get_text() == 'five runs'
        assert (rates.get_xlabel(), rates.get_ylabel()) == ('', 'success rate')
        assert [tick.get_text() for tick in rates.get_xticklabels()] == ['all', 'intact', 'failed']
        np.testing.assert_allclose([bar.get_height() for bar in rates.patches], [2 / 5, 2 / 3, 0.0])
        assert (errors.get_xlabel(), errors.get_ylabel()) == ('position error (m)', 'runs')
        # two histograms (final, max) over the finite errors: 4 final and 4 max values
        bars = errors.patches
        half = len(bars) // 2
        assert sum(b.get_height() for b in bars[:half]) == 4 and sum(b.get_height() for b in bars[half:]) == 4
        assert (gusts.get_xlabel(), gusts.get_ylabel()) == ('gust force std (N)', 'max position error (m)')
        intact, failed = gusts.collections
        assert (intact.get_label(), failed.get_label()) == ('intact', 'failed')
        np.testing.assert_allclose(intact.get_offsets(), [[0.0, 0.2], [0.5, 0.4], [1.0, 1.5]])
        np.testing.assert_allclose(failed.get_offsets(), [[0.5, 2.0], [1.0, np.inf]])
    finally:
        plt.close(fig)


def test_sweep_command_writes_csv_and_plot(vehicles_dir, tmp_path, capsys) -> None:
    out_csv, out_png = tmp_path / 'sweep.csv', tmp_path / 'sweep.png'
    status = main(
        [
            'sweep',
            str(vehicles_dir / 'planar3.yaml'),
            '--runs',
            '3',
            '--workers',
            '2',
            '--duration',
            '1.5',
            '--seed',
            '4',
            '--csv',
            str(out_csv),
            '--plot',
            str(out_png),
            '--json',
        ]
    )
    summary = json.loads(capsys.readouterr().out)
    assert status == 0 and summary['runs'] == 3
    with open(out_csv, newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert [int(r['run']) for r in rows] == [0, 1, 2]
    assert summary['success_rate'] == sum(r['success'] == 'True' for r in rows) / 3
    assert out_png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert main(['sweep', str(vehicles_dir / 'planar3.yaml'), '--runs', '2', '--workers', '0']) == 2
    assert '--workers must be >= 1' in capsys.readouterr().err
