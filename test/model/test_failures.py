"""Failure analysis: margins with a lost module or a stuck actuator, against LPs and the allocator."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import linprog

from modular_vtol_allocator.allocation.allocator import Allocator
from modular_vtol_model import load_vehicle
from modular_vtol_model.analysis.failures import (
    Failure,
    FailureValue,
    box_with_fixed,
    failed_box,
    failure_analysis,
    failure_margins,
    n_minus_1_module_margin,
    parse_failure_value,
    single_failures,
)
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring


def attainable_with_failure(vehicle, failure, wrench) -> bool:
    """Brute force: an LP over the free entries of w_bar, fixed entries moved to the right side."""
    lower, upper = vehicle.wrench_box()
    columns, values = failure.fixed_wrench(vehicle)
    free = np.setdiff1d(np.arange(lower.size), columns)
    rhs = wrench - vehicle.fa_matrix[:, columns] @ values
    result = linprog(
        np.zeros(free.size),
        A_eq=vehicle.fa_matrix[:, free],
        b_eq=rhs,
        bounds=list(zip(lower[free], upper[free], strict=False)),
        method='highs',
    )
    return result.status == 0


def allocator_status(vehicle, failure, wrench) -> str:
    modules, commands, stuck = failure.allocator_commands(vehicle)
    allocator = Allocator(vehicle, mode='fa')
    if modules:
        allocator.set_failed_modules(modules, commands=commands)
    for module, actuator, value in stuck:
        allocator.set_stuck_actuator(module, actuator, value)
    return str(allocator.allocate(wrench).status)


def hexagon_with_strong_fans():
    """Six modules on a ring, T_bar = 5 N: full rank after losing a fan, and eq. (22) still
    holds (force and torque margins > 0), yet the hover wrench is not jointly attainable,
    as in the ACAI hexacopter result (Du et al. 2015)."""
    return ring(dataclasses.replace(PROTOTYPE_MODULE, thrust_range=5.0), 6, 0.7)


def test_box_with_fixed_pins_entries_and_keeps_the_rest() -> None:
    lower, upper = box_with_fixed([0.0, -1.0, -2.0], [1.0, 1.0, 2.0], [0, 2], [5.0, 0.5])
    assert lower.tolist() == [5.0, -1.0, 0.5] and upper.tolist() == [5.0, 1.0, 0.5]
    with pytest.raises(ModelError, match='one fixed value per fixed column'):
        box_with_fixed([0.0], [1.0], [0], [1.0, 2.0])


@pytest.mark.parametrize('value', list(FailureValue))
def test_fixed_inputs_follow_the_failure_value(value: FailureValue, vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    lower, upper = failed_box(vehicle, Failure(modules=(1,), value=value))
    expected = [0.0] * 4 if value is FailureValue.THRUST_LOST else [vehicle.hover_thrust, 0.0, 0.0, 0.0]
    assert lower[4:8] == pytest.approx(expected) and upper[4:8] == pytest.approx(expected)
    nominal_lower, nominal_upper = vehicle.wrench_box()
    assert np.array_equal(lower[:4], nominal_lower[:4]) and np.array_equal(upper[8:], nominal_upper[8:])
    # a lost thrust actuator silences the module's vanes (eq. 2); stuck at hover does not
    thrust = Failure(actuator=(2, 0), value=value).fixed_inputs(vehicle)
    assert sorted(thrust) == ([8, 9, 10, 11] if value is FailureValue.THRUST_LOST else [8])


@pytest.mark.parametrize('value', list(FailureValue))
def test_module_failure_on_the_triangle_shrinks_the_margin(value: FailureValue, vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    report = failure_analysis(vehicle, value)
    assert report.intact.wrench_margin == pytest.approx(1.184, abs=1e-3)
    for case in report.cases:
        if case.failure.modules:
            assert case.wrench_margin < report.intact.wrench_margin - 1.0
            assert case.force_margin < report.intact.force_margin
    assert report.n_minus_1_margin == min(c.wrench_margin for c in report.cases)
    assert report.n_minus_1_margin < report.intact.wrench_margin


def test_stuck_at_hover_keeps_the_triangle_hovering_on_a_flat_set(vehicles_dir) -> None:
    """Two free modules of a triangle span only a 5-D set: hover holds (every module at
    hover already), but with no 6-D interior, so the joint margin drops from 1.18 to 0."""
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    case = failure_margins(vehicle, Failure(modules=(0,), value=FailureValue.STUCK_AT_HOVER))
    assert case.feasible and case.wrench_dimension == 5
    assert case.wrench_margin == 0.0 and case.wrench_margin_relative > 0
    # ... so a small pitch torque, which the intact triangle resists, is beyond it
    push = failure_margins(vehicle, case.failure, disturbance_torque=[0.0, 0.1, 0.0])
    assert not push.feasible
    assert not attainable_with_failure(vehicle, case.failure, vehicle.hover_wrench([0, 0, 0], [0, 0.1, 0]))
    assert failure_margins(vehicle, Failure(), disturbance_torque=[0.0, 0.1, 0.0]).feasible


def test_triangle_cannot_lose_a_fan_and_the_allocator_agrees(vehicles_dir) -> None:
    """Two fans give at most 2 (T_hov + T_bar) = 31.8 N against a weight of 44.1 N."""
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    report = failure_analysis(vehicle, FailureValue.THRUST_LOST)
    assert not report.all_survive and report.n_minus_1_margin < 0
    hover = vehicle.hover_wrench()
    for case in report.cases:
        assert case.feasible == attainable_with_failure(vehicle, case.failure, hover)
        assert allocator_status(vehicle, case.failure, hover) == ('exact' if case.feasible else 'saturated')
    lost = [c for c in report.cases if c.failure.modules]
    assert len(lost) == 3 and not any(c.feasible for c in lost)
    assert all(c.feasible for c in report.cases if c.failure.actuator is not None)  # a lost vane is survivable


def test_full_rank_and_eq22_are_not_enough_after_a_lost_fan() -> None:
    """The hexagon keeps rank 6 and passes eq. (22) after losing a fan, but cannot hover."""
    vehicle = hexagon_with_strong_fans()
    failure = Failure(modules=(0,), value=FailureValue.THRUST_LOST)
    case = failure_margins(vehicle, failure)
    assert case.wrench_dimension == 6
    assert case.force_margin > 0 and case.torque_margin > 0
    assert not case.feasible and case.wrench_margin < 0
    assert not attainable_with_failure(vehicle, failure, vehicle.hover_wrench())
    assert allocator_status(vehicle, failure, vehicle.hover_wrench()) == 'saturated'
    assert failure_margins(vehicle, Failure()).feasible


@pytest.mark.parametrize('value', list(FailureValue))
def test_margins_agree_with_lp_membership_under_a_disturbance(value: FailureValue, vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / 'stacked2.yaml')
    rng = np.random.default_rng(3)
    for failure in single_failures(vehicle, value):
        force = rng.normal(scale=0.8, size=3)
        case = failure_margins(vehicle, failure, disturbance_force=force)
        assert case.feasible == attainable_with_failure(vehicle, failure, vehicle.hover_wrench(force))
        assert (case.wrench_margin >= 0) == case.feasible


def test_single_failures_lists_modules_actuators_and_pairs(vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    lost = single_failures(vehicle, 'thrust_lost', pairs=True)
    assert len(lost) == 3 + 3 * 3 + 3  # modules, vanes (a lost thrust is the module), pairs
    stuck = single_failures(vehicle, 'stuck_at_hover')
    assert len(stuck) == 3 + 3 * 4
    report = failure_analysis(vehicle, 'stuck_at_hover', pairs=True)
    assert report.n_minus_2_margin is not None and report.n_minus_2_margin <= report.n_minus_1_margin + 1e-12
    assert [c['label'] for c in report.as_dict()['failures']][:2] == [
        'module 0 stuck at hover',
        'module 1 stuck at hover',
    ]


def test_module_margin_objective_is_the_worst_module_failure(vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    report = failure_analysis(vehicle, 'thrust_lost', actuators=False)
    assert n_minus_1_module_margin(vehicle, 'thrust_lost') == pytest.approx(report.n_minus_1_margin)


def test_bad_failure_arguments_are_refused(vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    with pytest.raises(ModelError, match='unknown failure value'):
        parse_failure_value('melted')
    with pytest.raises(ModelError, match='out of range'):
        Failure(modules=(3,)).fixed_inputs(vehicle)
    with pytest.raises(ModelError, match='out of range'):
        Failure(actuator=(0, 4)).fixed_inputs(vehicle)
    with pytest.raises(ModelError, match='listed twice'):
        Failure(modules=(1, 1))
    with pytest.raises(ModelError, match='unknown failure value'):
        Failure(modules=(1,), value='melted')
    # a value given by name is the same failure as the enum member
    named = Failure(modules=(0,), value='thrust_lost').fixed_inputs(vehicle)
    assert named == Failure(modules=(0,), value=FailureValue.THRUST_LOST).fixed_inputs(vehicle)
    assert set(named.values()) == {0.0}
