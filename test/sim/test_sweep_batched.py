"""Sweeps in batches (the batched closed loop, the default) and run by run: the same
rows, to round-off; batches cover every run once; a row does not depend on its batch;
what falls back to run by run, and how ``modular-vtol sweep`` says so."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from modular_vtol_allocator.control.controller import DEFAULT_GAINS
from modular_vtol_model import load_vehicle
from modular_vtol_sim.cli.main import main
from modular_vtol_sim.loop.sweep import (
    BATCHES_PER_WORKER,
    CSV_COLUMNS,
    MAX_BATCH_RUNS,
    SweepBatch,
    SweepSpec,
    batch_runs,
    make_tasks,
    project_allocator,
    run_by_run_reason,
    run_sweep,
    run_sweep_batch,
    run_task,
)
from modular_vtol_sim.plant.scenario import Scenario, load_scenario, scenario_from_mapping

#: Float columns that come out of a simulation; the rest are drawn or flags.
SIMULATED = ('final_error', 'max_error', 'max_attitude_deg', 'saturated_fraction')
#: Round-off between the two loops (their allocations of a tick may take other routes).
SAME = 1e-9

#: A fan stopped at 0.2 s: the batched loop does not change bodies.
WITH_EVENT = {'name': 'fan-stop', 'duration': 0.5, 'events': [{'time': 0.2, 'stop_fan': 1}]}


@pytest.fixture
def planar3(vehicles_dir):
    return load_vehicle(vehicles_dir / 'planar3.yaml')


def _assert_same_rows(batched, one_by_one):
    assert [row['run'] for row in batched] == [row['run'] for row in one_by_one]
    for a, b in zip(batched, one_by_one, strict=True):
        assert sorted(a) == sorted(CSV_COLUMNS)
        for column in CSV_COLUMNS:
            if column in SIMULATED:
                assert a[column] == pytest.approx(b[column], rel=0, abs=SAME), (a['run'], column)
            else:
                assert a[column] == b[column], (a['run'], column)


def test_batched_rows_are_the_run_by_run_rows(planar3, vehicles_dir):
    """Gusts (the scenario's, shared, and each run's), payloads, failures (half the runs):
    the rows of the batched loop are run_closed_loop's, to round-off."""
    gusts = load_scenario(vehicles_dir.parent / 'scenarios' / 'gusts.yaml')
    spec = SweepSpec(runs=10, seed=17, duration=1.5, gust_std=(0.1, 0.8), failure_fraction=0.5)
    batched = run_sweep(planar3, gusts, spec, executor=_Inline())
    one_by_one = run_sweep(planar3, gusts, spec, executor=_Inline(), batched=False)
    _assert_same_rows(batched, one_by_one)
    assert {row['failure'] for row in batched} != {'none'} and any(row['failure'] == 'none' for row in batched)
    assert len({row['max_error'] for row in batched}) == spec.runs


def test_a_row_does_not_depend_on_its_batch(planar3):
    """The same run alone, in a pair, in the whole sweep (its task drawn where it runs):
    the same row, every column; and run_task's to round-off."""
    hover, spec = Scenario(name='hover'), SweepSpec(runs=6, seed=4, duration=0.5)

    def batch(runs: range) -> list[dict]:
        return run_sweep_batch(SweepBatch(planar3, hover, spec, DEFAULT_GAINS, None, runs, batched=True))

    whole = batch(range(6))
    pieces = [row for k in range(0, 6, 2) for row in batch(range(k, k + 2))]
    alone = [batch(range(k, k + 1))[0] for k in reversed(range(6))][::-1]
    assert whole == pieces == alone
    assert [row['run'] for row in whole] == list(range(6))
    _assert_same_rows(whole, [run_task(task) for task in make_tasks(planar3, hover, spec)])
    assert (
        make_tasks(planar3, hover, spec, runs=range(2, 4))[1].gust_seed == make_tasks(planar3, hover, spec)[3].gust_seed
    )


@pytest.mark.parametrize('runs', [1, 5, 8, 9, 100, 1001])
@pytest.mark.parametrize('workers', [1, 2, 3])
def test_batches_cover_every_run_once_in_order(runs: int, workers: int) -> None:
    work = batch_runs(runs, workers)
    assert [run for batch in work for run in batch] == list(range(runs))
    sizes = [len(batch) for batch in work]
    assert max(sizes) <= MAX_BATCH_RUNS and min(sizes) >= 1 and max(sizes) - min(sizes) <= 1
    assert len(work) >= min(runs, BATCHES_PER_WORKER * workers)  # the workers stay busy to the end
    assert [len(batch) for batch in batch_runs(runs, workers, batched=False)] == [1] * runs


def test_what_falls_back_to_run_by_run(planar3) -> None:
    events = scenario_from_mapping(WITH_EVENT)
    assert run_by_run_reason(Scenario(name='hover')) is None
    assert run_by_run_reason(Scenario(name='hover'), project_allocator) is None
    assert 'events' in run_by_run_reason(events) and 'fan-stop' in run_by_run_reason(events)
    assert 'not the project' in run_by_run_reason(Scenario(name='hover'), _stand_in_allocator)
    spec = SweepSpec(runs=3, seed=2, duration=0.5, failure_fraction=0.0)
    rows = run_sweep(planar3, events, spec, executor=_Inline())  # run by run: the event happens in the plant
    assert rows == [run_task(task) for task in make_tasks(planar3, events, spec)]  # each run on its own
    assert [row['run'] for row in rows] == [0, 1, 2]


def test_sweep_command_batches_by_default_and_says_when_it_does_not(vehicles_dir, tmp_path, capsys) -> None:
    vehicle = str(vehicles_dir / 'planar3.yaml')
    common = ['--runs', '3', '--duration', '0.5', '--seed', '6', '--failure-fraction', '0.5', '--no-plot', '--json']
    batched_csv, alone_csv = tmp_path / 'batched.csv', tmp_path / 'alone.csv'
    assert main(['sweep', vehicle, *common, '--csv', str(batched_csv)]) == 0
    out, err = capsys.readouterr()
    summary = json.loads(out)
    assert (summary['batched'], summary['run_by_run_reason'], err) == (True, None, '')
    assert main(['sweep', vehicle, *common, '--csv', str(alone_csv), '--no-batch']) == 0
    out, err = capsys.readouterr()
    summary = json.loads(out)
    assert (summary['batched'], summary['run_by_run_reason'], err) == (False, 'asked for (--no-batch)', '')
    _assert_same_rows(_read(batched_csv), _read(alone_csv))
    scenario = tmp_path / 'pick_up.yaml'
    scenario.write_text(json.dumps(WITH_EVENT))  # JSON is YAML
    assert main(['sweep', vehicle, *common, '--scenario', str(scenario), '--csv', str(tmp_path / 'e.csv')]) == 0
    out, err = capsys.readouterr()
    summary = json.loads(out)
    assert summary['batched'] is False and 'events' in summary['run_by_run_reason']
    assert err.count('\n') == 1 and err.startswith('sweep: running each run on its own: ') and 'events' in err
    assert (
        main(['sweep', vehicle, '--runs', '2', '--duration', '0.2', '--no-plot', '--csv', str(tmp_path / 'h.csv')]) == 0
    )
    assert 'loop                                  batched' in capsys.readouterr().out


class _Inline:
    """Runs each task at once in this process (``submit`` and ``result()`` only)."""

    class _Done:
        def __init__(self, value) -> None:
            self.value = value

        def result(self):
            return self.value

    def submit(self, fn, *args):
        return self._Done(fn(*args))


def _stand_in_allocator(vehicle, mode, failure):
    return project_allocator(vehicle, mode, failure)


def _read(path):
    """A sweep CSV's rows with the types of run_sweep's."""
    with open(path, newline='', encoding='utf-8') as stream:
        rows = list(csv.DictReader(stream))
    typed = []
    for row in rows:
        typed.append(
            {
                key: value if key == 'failure' else value == 'True' if key in ('diverged', 'success') else float(value)
                for key, value in row.items()
            }
        )
    for row in typed:
        row['run'] = int(row['run'])
        assert np.isfinite(row['final_error'])
    return typed
