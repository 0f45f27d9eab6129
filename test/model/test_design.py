"""Design search: constraint (5) and the spacing always hold, the ring is never beaten by less,
the result is deterministic, the cache works, and the objectives match the analysis."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from modular_vtol_model import load_vehicle
from modular_vtol_model.analysis.design import (
    INFEASIBLE_PENALTY,
    PAYLOAD_RESOLUTION,
    CachedObjective,
    DesignSpace,
    Objective,
    design_search,
    max_payload_at,
    objective_value,
)
from modular_vtol_model.analysis.failures import failure_analysis
from modular_vtol_model.analysis.hover import hover_feasibility, max_balanced_payload
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
from modular_vtol_model.model.vehicle import Payload

#: Small budgets: the properties hold for any budget, and the suite stays fast.
SMALL = {'population': 10, 'generations': 4}


def assert_in_space(space: DesignSpace, vehicle) -> None:
    pos = vehicle.positions
    gaps = np.linalg.norm(pos[:, None] - pos[None], axis=2)[np.triu_indices(len(pos), 1)]
    assert gaps.min() >= space.min_spacing - 1e-9  # (5) and the minimum spacing
    assert np.hypot(pos[:, 0], pos[:, 1]).max() <= space.radius + 1e-9
    assert np.abs(pos[:, 2]).max() <= (0.0 if space.keep_planar else space.height) + 1e-9


@pytest.mark.parametrize(
    ('n', 'planar', 'spacing', 'seed'),
    [
        (3, True, None, 0),
        (3, True, 1.1, 1),
        (4, False, None, 2),
        (5, True, 0.5, 3),
        (2, False, 0.9, 4),
    ],
)
def test_search_never_violates_the_spacing_or_the_space(n, planar, spacing, seed) -> None:
    space = DesignSpace(PROTOTYPE_MODULE, n, keep_planar=planar, min_spacing=spacing)
    result = design_search(space, Objective.WRENCH_MARGIN, seed=seed, **SMALL)
    assert_in_space(space, result.vehicle)
    assert result.vehicle.min_module_spacing() >= (spacing or PROTOTYPE_MODULE.diameter) - 1e-9


def test_planar_triangle_margin_is_matched_or_beaten() -> None:
    space = DesignSpace(PROTOTYPE_MODULE, 3, keep_planar=True)
    triangle = ring(PROTOTYPE_MODULE, 3, 0.7)
    triangle_margin = hover_feasibility(triangle).wrench_margin
    assert triangle_margin == pytest.approx(1.184, abs=1e-3)
    result = design_search(space, Objective.WRENCH_MARGIN, population=12, generations=8, seed=5)
    assert result.ring_value == pytest.approx(triangle_margin)
    assert result.value >= triangle_margin - 1e-12
    assert hover_feasibility(result.vehicle).wrench_margin == pytest.approx(result.value)
    assert result.stack_value is None  # the stack is not planar


@pytest.mark.parametrize('seed', range(6))
@pytest.mark.parametrize('objective', [Objective.WRENCH_MARGIN, Objective.N_MINUS_1_MARGIN])
def test_the_result_is_never_below_the_ring_or_the_stack_even_by_round_off(seed, objective) -> None:
    """Too short a search to beat its seeds ends on one of them, exactly: its value is the
    seed's own, not that of the cache cell around it."""
    space = DesignSpace(PROTOTYPE_MODULE, 3, keep_planar=seed % 2 == 0)
    result = design_search(space, objective, population=6, generations=1, seed=seed)
    for seed_value in (result.ring_value, result.stack_value):
        if seed_value is not None:
            assert result.value >= seed_value
    assert result.value == objective_value(space, result.vehicle, objective)


def test_three_dimensional_search_beats_ring_and_stack_for_four_modules() -> None:
    space = DesignSpace(PROTOTYPE_MODULE, 4)
    result = design_search(space, Objective.WRENCH_MARGIN, population=16, generations=10, seed=0)
    assert result.stack_value is not None and result.ring_value is not None
    assert result.value > max(result.ring_value, result.stack_value)


def test_same_seed_same_design_other_seed_other_path() -> None:
    space = DesignSpace(PROTOTYPE_MODULE, 4)
    first = design_search(space, Objective.WRENCH_MARGIN, seed=7, **SMALL)
    again = design_search(space, Objective.WRENCH_MARGIN, seed=7, **SMALL)
    other = design_search(space, Objective.WRENCH_MARGIN, seed=8, **SMALL)
    assert np.array_equal(first.vehicle.positions, again.vehicle.positions)
    assert np.array_equal(first.vehicle.yaws, again.vehicle.yaws) and first.value == again.value
    assert not np.array_equal(first.vehicle.positions, other.vehicle.positions)


def test_cache_and_penalty() -> None:
    space = DesignSpace(PROTOTYPE_MODULE, 3, keep_planar=True)
    cost = CachedObjective(space, Objective.WRENCH_MARGIN)
    params = space.parameters_of(space.ring())
    assert cost(params) == cost(params.copy()) == pytest.approx(-1.184, abs=1e-3)
    assert (cost.calls, cost.evaluations) == (2, 1)
    crowded = params.copy()
    crowded[3:6] = crowded[0:3] + [0.0, 0.1, 0.0]  # module 1 next to module 0
    assert cost(crowded) >= INFEASIBLE_PENALTY


def test_no_feasible_design_is_a_model_error() -> None:
    space = DesignSpace(PROTOTYPE_MODULE, 12, radius=0.3, keep_planar=True)
    with pytest.raises(ModelError, match='no design keeps the minimum spacing'):
        design_search(space, Objective.WRENCH_MARGIN, population=6, generations=1)


def test_objectives_match_the_analysis(vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    space = DesignSpace(vehicle.module, 3, keep_planar=True, failure_value='stuck_at_hover')
    assert objective_value(space, vehicle, 'wrench_margin') == pytest.approx(hover_feasibility(vehicle).wrench_margin)
    modules_only = failure_analysis(vehicle, 'stuck_at_hover', actuators=False).n_minus_1_margin
    assert objective_value(space, vehicle, 'n_minus_1_margin') == pytest.approx(modules_only)


def test_max_payload_matches_the_balanced_payload_search(vehicles_dir) -> None:
    """stacked2, 1.8 N gust, payload 2 m above the centroid: 0.520 kg (docs/attainable.md)."""
    vehicle = load_vehicle(vehicles_dir / 'stacked2.yaml')
    force = [1.8, 0.0, 0.0]
    expected = max_balanced_payload(vehicle, offset_z=-2.0, disturbance_force=force).mass
    position = vehicle.module_centroid + [0.0, 0.0, -2.0]
    found = max_payload_at(vehicle, position, disturbance_force=force)
    limit = 10 * vehicle.n_modules * vehicle.module.mass
    assert found == pytest.approx(expected, abs=2 * PAYLOAD_RESOLUTION * limit)
    space = DesignSpace(vehicle.module, 2, payload_position=position, disturbance_force=force)
    assert objective_value(space, vehicle, 'max_payload') == pytest.approx(found)
    heavy = vehicle.with_payload(Payload(mass=found + 0.05, position=position))
    assert not hover_feasibility(heavy, force).feasible


def test_bad_spaces_are_refused() -> None:
    with pytest.raises(ModelError, match='integer >= 1'):
        DesignSpace(PROTOTYPE_MODULE, 0)
    with pytest.raises(ModelError, match='minimum spacing'):
        DesignSpace(PROTOTYPE_MODULE, 3, min_spacing=0.0)
    with pytest.raises(ModelError, match='population'):
        design_search(DesignSpace(PROTOTYPE_MODULE, 3), population=2)
    with pytest.raises(ModelError, match='unknown failure value'):
        DesignSpace(dataclasses.replace(PROTOTYPE_MODULE), 3, failure_value='melted')
