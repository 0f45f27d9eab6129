"""The allocator's budget (iterations, time) and its honest status: exact, saturated,
out of the range of B, dropped by the mode."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import null_space

sys.path.insert(0, str(Path(__file__).parent))
from allocator_reference import least_squares_error  # noqa: E402

from modular_vtol_allocator.allocation.allocator import (  # noqa: E402
    CASCADE_METHOD,
    EXACT_TOLERANCE,
    AllocationStatus,
    Allocator,
)
from modular_vtol_model import load_vehicle  # noqa: E402
from modular_vtol_model.errors import ModelError  # noqa: E402

VEHICLES = Path(__file__).resolve().parents[2] / 'config' / 'vehicles'
TORQUES = [3, 4, 5]


def _saturating_target(vehicle) -> np.ndarray:  # noqa: ANN001
    """Torques and forces well beyond what the box allows (every level saturates)."""
    return vehicle.hover_wrench() + np.array([30.0, -20.0, -25.0, 4.0, -3.0, 2.0])


def test_every_budget_gives_a_point_in_the_box_and_the_levels_improve_with_it() -> None:
    vehicle = load_vehicle(VEHICLES / 'planar3.yaml')
    lower, upper = vehicle.wrench_box()
    b = vehicle.fa_matrix
    target = _saturating_target(vehicle)
    best_torque = least_squares_error(b[TORQUES], target[TORQUES], lower, upper)
    full = Allocator(vehicle).allocate(target)
    assert not full.cut_short and full.status is AllocationStatus.SATURATED
    torque_errors = []
    for budget in range(1, full.iterations + 1):
        result = Allocator(vehicle, max_iterations=budget).allocate(target)
        w = result.module_wrenches
        assert np.all(w >= lower) and np.all(w <= upper)
        assert np.isfinite(result.commands).all()
        assert result.cut_short == (budget < full.iterations)
        assert result.iterations <= budget
        torque_errors.append(float(np.linalg.norm(result.achieved_wrench[TORQUES] - target[TORQUES])))
    # The top level's error never grows with the budget and ends at lsq_linear's optimum.
    assert all(later <= earlier + 1e-12 for earlier, later in zip(torque_errors, torque_errors[1:], strict=False))
    assert torque_errors[-1] == pytest.approx(best_torque, abs=EXACT_TOLERANCE)
    assert torque_errors[0] > best_torque + 1e-3  # one iteration is not enough here


def test_a_time_budget_already_spent_stops_after_one_iteration() -> None:
    vehicle = load_vehicle(VEHICLES / 'planar3.yaml')
    allocator = Allocator(vehicle, max_solve_time=1e-9)
    lower, upper = vehicle.wrench_box()
    result = allocator.allocate(_saturating_target(vehicle))
    assert result.method == CASCADE_METHOD and result.cut_short and result.iterations == 1
    assert np.all(result.module_wrenches >= lower) and np.all(result.module_wrenches <= upper)
    # The fast path needs no iteration: an attainable target inside the box is still exact.
    assert allocator.allocate(vehicle.hover_wrench()).status is AllocationStatus.EXACT


@pytest.mark.parametrize('bad', [0.0, -1e-3, float('nan'), float('inf')])
def test_budgets_are_validated(bad: float) -> None:
    vehicle = load_vehicle(VEHICLES / 'planar3.yaml')
    with pytest.raises(ModelError, match='max_solve_time'):
        Allocator(vehicle, max_solve_time=bad)
    with pytest.raises(ModelError, match='max_iterations'):
        Allocator(vehicle, max_iterations=0)


def test_a_component_outside_the_range_of_b_is_named_not_called_saturated() -> None:
    """planar2 (two modules on a line): rank B_FA = 5, no input makes fy."""
    vehicle = load_vehicle(VEHICLES / 'planar2.yaml')
    b = vehicle.fa_matrix
    assert np.linalg.matrix_rank(b) == 5
    # With the torques (the first level) held, no input direction moves fy: fy is outside
    # what B can make after the levels before it (scipy's null space of the torque rows).
    assert np.abs(b[1] @ null_space(b[TORQUES])).max() < 1e-12
    result = Allocator(vehicle, 'fa').allocate(vehicle.hover_wrench() + np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]))
    assert result.status is AllocationStatus.OUT_OF_RANGE
    assert result.unreachable == ('fy',)
    assert result.active_limits() == []
    assert result.residual == pytest.approx(1.0, abs=1e-9)
    # With a limit binding as well, it is saturated, and fy is still named.
    beyond = vehicle.hover_wrench() + np.array([0.0, 1.0, -60.0, 0.0, 0.0, 0.0])
    result = Allocator(vehicle, 'fa').allocate(beyond)
    assert result.status is AllocationStatus.SATURATED and result.unreachable == ('fy',)
    assert result.active_limits()
    # A full-rank vehicle never reports unreachable components.
    planar3 = load_vehicle(VEHICLES / 'planar3.yaml')
    assert Allocator(planar3).allocate(_saturating_target(planar3)).unreachable == ()


def test_vt_mode_names_the_components_it_drops() -> None:
    vehicle = load_vehicle(VEHICLES / 'planar2.yaml')
    result = Allocator(vehicle, 'vt').allocate(vehicle.hover_wrench() + np.array([0.0, 2.0, 0.0, 0.0, 0.0, 0.0]))
    assert result.status is AllocationStatus.EXACT  # vt assigns fz and the torques only
    assert result.dropped == ('fy',)
    assert result.as_dict()['dropped'] == ['fy']
    hover = Allocator(vehicle, 'vt').allocate(vehicle.hover_wrench())
    assert hover.dropped == ()
    assert Allocator(vehicle, 'fa').allocate(vehicle.hover_wrench()).dropped == ()


def test_the_node_passes_its_time_budget_and_words_the_status() -> None:
    from modular_vtol_allocator.ros.allocator_node import DEFAULTS, allocation_summary, build_allocator

    vehicle = load_vehicle(VEHICLES / 'planar2.yaml')
    values = dict(DEFAULTS)
    assert build_allocator(vehicle, values).max_solve_time == pytest.approx(4e-4)
    for bad in (0.0, -1.0, float('nan')):
        with pytest.raises(ModelError, match='max_solve_time'):
            build_allocator(vehicle, {**values, 'max_solve_time': bad})
    out_of_range = Allocator(vehicle).allocate(vehicle.hover_wrench() + np.array([0.0, 1.0, 0, 0, 0, 0]))
    assert allocation_summary(out_of_range) == 'out_of_range, residual 1; outside the range of B: fy'
    dropped = Allocator(vehicle, 'vt').allocate(vehicle.hover_wrench() + np.array([0.0, 2.0, 0, 0, 0, 0]))
    assert allocation_summary(dropped).startswith('exact, residual ')
    assert allocation_summary(dropped).endswith('; not allocated in vt mode: fy')
    cut = Allocator(vehicle, max_iterations=1).allocate(_saturating_target(vehicle))
    assert allocation_summary(cut).endswith('cut short after 1 iterations (max_solve_time)')
