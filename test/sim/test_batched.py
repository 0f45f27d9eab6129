"""Batched closed loop: B runs advanced together give what B single runs of run_closed_loop give."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from modular_vtol_allocator.allocation.allocator import Allocator
from modular_vtol_model import load_vehicle
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.vehicle import Payload
from modular_vtol_sim.loop.batched import BatchRun, run_batch
from modular_vtol_sim.loop.closed_loop import run_closed_loop
from modular_vtol_sim.loop.sweep import batched_throughput, throughput_table
from modular_vtol_sim.plant.disturbances import GustDisturbance
from modular_vtol_sim.plant.scenario import load_scenario, scenario_from_mapping

SCENARIOS = Path(__file__).resolve().parents[2] / 'config' / 'scenarios'
#: What "the same result" means: the single-run path to round-off.
SAME = 1e-9
#: The time series a result holds.
SERIES = (
    'time', 'position', 'velocity', 'rotation', 'attitude_error_deg', 'tilt_deg', 'commands', 'desired_wrench',
    'achieved_wrench', 'true_wrench', 'disturbance',
)  # fmt: skip
#: Summary entries that depend on the physics (not on timing).
OUTCOMES = ('final_position_error', 'max_position_error', 'max_attitude_error_deg', 'saturated_fraction', 'diverged')


def _stuck_vane_allocator(vehicle):
    allocator = Allocator(vehicle, mode='fa')
    allocator.set_stuck_actuator(1, 1, 0.1)  # module 1's vane x held at 0.1 rad
    return allocator


class _OwnAllocator:
    """An allocator that is not the project's (the batch cannot run its fast path): the
    project's answers through allocate() alone."""

    def __init__(self, vehicle) -> None:
        self.inner = Allocator(vehicle, mode='fa')

    def allocate(self, wrench):
        return self.inner.allocate(wrench)


def _assert_same(batched, single):
    for name in SERIES:
        a, b = getattr(batched, name), getattr(single, name)
        assert a.shape == b.shape, name
        np.testing.assert_allclose(a, b, rtol=0, atol=SAME, err_msg=name)
    np.testing.assert_array_equal(batched.saturated, single.saturated)
    for key in OUTCOMES:
        assert batched.summary[key] == pytest.approx(single.summary[key], abs=SAME), key


def test_a_batch_is_its_runs_one_by_one(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    lateral = load_scenario(SCENARIOS / 'lateral_step.yaml')
    gusts = load_scenario(SCENARIOS / 'gusts.yaml')
    carried = dataclasses.replace(
        gusts,
        payload=Payload(mass=0.7, position=np.array([0.12, -0.08, 0.15])),  # off-axis: J_m not diagonal
        disturbances=(GustDisturbance(force_std=(0.4, 0.4, 0.2), seed=11),),
    )
    blown = scenario_from_mapping(
        {'duration': 3.0, 'divergence_threshold': 0.5,
         'disturbances': [{'type': 'step', 'force': [0.0, 8.0, 0.0], 'start': 0.5}]}
    )  # fmt: skip
    landed = scenario_from_mapping(
        {'duration': 3.0, 'setpoint': {'position': [0.0, 0.0, 0.4]}, 'initial': {'position': [0.0, 0.0, -0.3]},
         'ground': {'height': 0.0}}
    )  # fmt: skip
    cases = [  # (scenario, allocator factory, failed plant inputs)
        (lateral, None, None),
        (gusts, None, None),
        (carried, None, None),
        (blown, None, None),  # saturates, then is blown away: stops early
        (landed, None, None),  # asked below the ground: saturates, rests on it
        (lateral, _stuck_vane_allocator, {5: 0.1}),  # a failure: the fast path, its stuck input as set
        (gusts, _OwnAllocator, None),  # not the project's allocator: every tick by its allocate()
    ]
    duration = 3.0
    batch = run_batch(
        [BatchRun(vehicle, s, f(vehicle) if f else None, fixed) for s, f, fixed in cases], duration=duration
    )
    singles = [
        run_closed_loop(vehicle, s, allocator=f(vehicle) if f else None, duration=duration, failed_inputs=fixed)
        for s, f, fixed in cases
    ]
    for batched, single in zip(batch, singles, strict=True):
        _assert_same(batched, single)
    # every route was taken: a run stopped early, runs saturated, a run flew the whole time unsaturated
    outcomes = [s.summary for s in singles]
    assert outcomes[3]['diverged'] and len(singles[3].time) < len(singles[0].time)
    assert outcomes[3]['saturated_fraction'] > 0 and outcomes[4]['saturated_fraction'] > 0
    assert not outcomes[0]['diverged'] and outcomes[0]['saturated_fraction'] == 0.0
    assert singles[2].summary['max_disturbance_force'] > 0.3


def test_disturbances_the_runs_share_are_evaluated_once_and_exactly(vehicles_dir):
    """A sweep's runs share the scenario's gusts: the batch evaluates them once and holds
    the samples in each run's ring, which gives every run bit for bit what it gives in a
    batch of its own (where it evaluates them itself), and run_closed_loop to round-off."""
    from modular_vtol_sim.loop.batched import _Plants
    from modular_vtol_sim.loop.closed_loop import prepare_run
    from modular_vtol_sim.loop.sweep import SweepSpec, make_tasks

    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    spec = SweepSpec(runs=4, seed=9, duration=1.0, failure_fraction=0.0)
    tasks = make_tasks(vehicle, load_scenario(SCENARIOS / 'gusts.yaml'), spec)
    runs = [BatchRun(task.vehicle, task.scenario) for task in tasks]
    prepared = [prepare_run(run.vehicle, run.scenario, duration=1.0) for run in runs]
    series, rows = _Plants(prepared).shared_disturbances(2001)
    assert series.shape == (1, 2001, 6) and rows[:, 0].tolist() == [1, 1, 1, 1]  # the scenario's gust, row 1
    assert np.all(np.abs(series[0, :, :3]).max(axis=0) > 0.05)  # its force sums move
    together = run_batch(runs, duration=1.0)
    for run, batched in zip(runs, together, strict=True):
        (alone,) = run_batch([run], duration=1.0)
        for name in SERIES:
            np.testing.assert_array_equal(getattr(batched, name), getattr(alone, name), err_msg=name)
        _assert_same(batched, run_closed_loop(run.vehicle, run.scenario, duration=1.0))


def test_a_vectored_thrust_batch_is_its_runs_one_by_one(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'planar2.yaml')
    scenarios = [
        scenario_from_mapping({'duration': 2.0, 'disturbances': [{'type': 'step', 'force': [1.0, 0.0, 0.0]}]}),
        scenario_from_mapping(
            {'duration': 2.0, 'disturbances': [{'type': 'gust', 'force_std': [0.3, 0.3, 0.1], 'seed': 3}]}
        ),
    ]
    batch = run_batch([BatchRun(vehicle, s) for s in scenarios])
    for batched, scenario in zip(batch, scenarios, strict=True):
        assert batched.summary['mode'] == 'vt'
        _assert_same(batched, run_closed_loop(vehicle, scenario))


def test_each_allocator_is_left_as_its_single_run_leaves_it(vehicles_dir):
    """The batch makes the fast-path answers itself; an allocator it hands a saturated tick,
    and every allocator at the end, first gets the last of them as its warm start."""
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    scenarios = [  # saturates for a while, then holds again with the fast path; never saturates
        scenario_from_mapping(
            {'duration': 3.0, 'disturbances': [{'type': 'step', 'force': [0.0, 8.0, 0.0], 'start': 0.5, 'end': 1.0}]}
        ),
        load_scenario(SCENARIOS / 'lateral_step.yaml'),
    ]
    batched = [Allocator(vehicle, mode='fa') for _ in scenarios]
    results = run_batch([BatchRun(vehicle, s, a) for s, a in zip(scenarios, batched, strict=True)], duration=3.0)
    assert results[0].saturated.any() and not results[0].saturated[-100:].any()
    for scenario, allocator in zip(scenarios, batched, strict=True):
        single = Allocator(vehicle, mode='fa')
        run_closed_loop(vehicle, scenario, allocator=single, duration=3.0)
        np.testing.assert_allclose(allocator.last_commands(), single.last_commands(), rtol=0, atol=SAME)
        assert not np.allclose(single.last_commands(), single.hover_commands(), rtol=0, atol=1e-6)  # it moved


def test_runs_that_cannot_share_a_batch_are_refused(vehicles_dir):
    planar3, planar2 = load_vehicle(vehicles_dir / 'planar3.yaml'), load_vehicle(vehicles_dir / 'planar2.yaml')
    hover = scenario_from_mapping({'duration': 1.0})
    with pytest.raises(ModelError, match='module count'):
        run_batch([BatchRun(planar3, hover), BatchRun(planar2, hover)])
    with pytest.raises(ModelError, match='duration'):
        run_batch([BatchRun(planar3, hover), BatchRun(planar3, dataclasses.replace(hover, duration=2.0))])
    with pytest.raises(ModelError, match='at least one'):
        run_batch([])


def test_throughput_rows_describe_the_batches_run(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    rows = batched_throughput(vehicle, load_scenario(SCENARIOS / 'gusts.yaml'), sizes=(1, 3), duration=0.2)
    assert [row['runs'] for row in rows] == [1.0, 3.0] and all(row['diverged'] == 0.0 for row in rows)
    for row in rows:
        assert row['us_per_vehicle_step'] >= row['loop_us_per_vehicle_step'] > 0.0
        assert row['allocate_us_per_vehicle_step'] == 0.0  # no failure: the fast path answers every tick
        assert row['cpu_us_per_vehicle_step'] > 0.0
        assert row['real_time_factor'] == pytest.approx(1e3 / row['us_per_vehicle_step'], rel=1e-9)
    table = throughput_table(rows).splitlines()
    assert len(table) == 3 and table[0].split()[0] == 'B' and table[2].split()[0] == '3'


def test_throughput_with_failures_counts_the_allocators_own_ticks(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    (row,) = batched_throughput(
        vehicle, load_scenario(SCENARIOS / 'gusts.yaml'), sizes=(8,), duration=0.5, failure_fraction=1.0
    )
    # every run flies a failure (seeded draws): where the fast path leaves the box, the run's own
    # allocate() answers, inside the loop's time
    assert row['loop_us_per_vehicle_step'] >= row['allocate_us_per_vehicle_step'] > 0.0
