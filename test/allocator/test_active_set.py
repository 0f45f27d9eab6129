"""The KKT-certified active-set step against quadprog, and the allocator with and without it."""

from __future__ import annotations

import numpy as np
import pytest
import quadprog

from modular_vtol_allocator.allocation import active_set
from modular_vtol_allocator.allocation.active_set import DiagonalQP
from modular_vtol_allocator.allocation.allocator import (
    EXACT_TOLERANCE,
    LOWER_LEVEL_WEIGHT,
    PREFERENCE_WEIGHT,
    Allocator,
)
from modular_vtol_allocator.allocation.box_qp import SOLVER_TOLERANCE
from modular_vtol_model.model.module import ModuleParams
from modular_vtol_model.model.vehicle import Vehicle

PROTOTYPE = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.204, k_lift_yaw=0.082)


def _reference(diagonal, point, rows, softness, rhs, lower, upper):
    """The same QP for quadprog: soft rows folded into the Hessian, hard rows as equalities."""
    hard, soft = softness == 0, softness > 0
    hessian = np.diag(diagonal) + rows[soft].T @ (rows[soft] / softness[soft, None])
    linear = diagonal * point + rows[soft].T @ (rhs[soft] / softness[soft])
    n = diagonal.shape[0]
    constraints = np.hstack([rows[hard].T, np.eye(n), -np.eye(n)])
    bounds = np.concatenate([rhs[hard], lower, -upper])
    return quadprog.solve_qp(hessian, linear, constraints, bounds, meq=int(hard.sum()))[0]


def _problem(rng: np.random.Generator, n: int, hard: int, soft: int):
    diagonal = rng.uniform(0.5, 3.0, n)
    point = rng.uniform(-0.3, 0.3, n)
    rows = rng.normal(size=(hard + soft, n))
    softness = np.concatenate([np.zeros(hard), rng.uniform(1e-3, 1.0, soft)])
    lower, upper = -np.ones(n), np.ones(n)
    return diagonal, point, rows, softness, lower, upper


@pytest.mark.parametrize(('n', 'hard', 'soft'), [(12, 6, 0), (40, 6, 0), (12, 3, 3), (24, 2, 4), (16, 0, 6)])
def test_certified_answers_are_quadprog_optima_on_a_smooth_sequence(n: int, hard: int, soft: int) -> None:
    """300 right-hand sides along a smooth path, the box active in most: every answer
    the step certifies equals quadprog's optimum, and it certifies most of them."""
    rng = np.random.default_rng(n + 10 * hard + soft)
    diagonal, point, rows, softness, lower, upper = _problem(rng, n, hard, soft)
    qp = DiagonalQP(diagonal, point, rows, softness)
    phases = rng.uniform(0, 2 * np.pi, n)
    certified, worst = 0, 0.0
    for k in range(300):
        inside = np.clip(1.6 * np.sin(phases + 0.02 * k), -1, 1)  # a feasible point, mostly at a bound
        rhs = rows @ inside + np.concatenate([np.zeros(hard), rng.normal(size=soft)])
        found = qp.solve(rhs, lower, upper)
        if found is None:
            continue
        certified += 1
        x, y = found
        worst = max(worst, float(np.abs(x - _reference(diagonal, point, rows, softness, rhs, lower, upper)).max()))
        assert np.all(x >= lower - 1e-9) and np.all(x <= upper + 1e-9)
        np.testing.assert_allclose(rows @ x - softness * y, rhs, atol=1e-8)
    assert worst <= 1e-7
    assert certified >= 240, certified


def test_infeasible_rows_give_none_never_a_point() -> None:
    """Hard rows no point of the box meets: the step says so (None) every time."""
    rng = np.random.default_rng(5)
    diagonal, point, rows, softness, lower, upper = _problem(rng, 10, 4, 0)
    qp = DiagonalQP(diagonal, point, rows, softness)
    for _ in range(50):
        direction = rng.normal(size=4)
        rhs = direction / np.linalg.norm(direction) * (np.abs(rows).sum(axis=1).max() * 3)
        assert qp.solve(rhs, lower, upper) is None


def test_primal_phase_finishes_from_a_feasible_point() -> None:
    """A warm start far from the optimum (every variable at its upper bound) with a
    feasible point given: the answer is the optimum."""
    rng = np.random.default_rng(11)
    diagonal, point, rows, softness, lower, upper = _problem(rng, 30, 4, 2)
    feasible = rng.uniform(-0.9, 0.9, 30)
    rhs = rows @ feasible
    qp = DiagonalQP(diagonal, point, rows, softness)
    qp.seed(upper.copy(), lower, upper)
    found = qp.solve(rhs, lower, upper, feasible=feasible)
    assert found is not None
    np.testing.assert_allclose(found[0], _reference(diagonal, point, rows, softness, rhs, lower, upper), atol=1e-7)


def _ring(n: int) -> Vehicle:
    psi = np.arange(n) * 2 * np.pi / n
    return Vehicle.from_formation(
        PROTOTYPE, psi=psi, r=[max(0.7, 0.45 * n / np.pi)] * n, h=[0.1 * (-1) ** i for i in range(n)]
    )


@pytest.mark.parametrize('n', [3, 8])
def test_the_step_changes_the_speed_not_the_answer(n: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Along a smooth path in and out of the attainable set, the allocator with the
    active-set step answers as the ProxQP-only allocator does (to solver tolerance)."""
    vehicle = _ring(n)
    b = vehicle.fa_matrix
    lower, upper = vehicle.wrench_box()
    centre = b @ vehicle.hover_module_wrench()
    half = (upper - lower) / 2
    rng = np.random.default_rng(n)
    phases = rng.uniform(0, 2 * np.pi, (2, b.shape[1]))
    # In the box direction d_k, B (half d_k) scaled by 0.5-3.5: in and out of B(box).
    directions = [np.sin(np.array([[1.0], [2.3]]) * 0.01 * k + phases).sum(axis=0) / 2 for k in range(300)]
    targets = [centre + (2.0 + 1.5 * np.sin(0.05 * k)) * (b @ (half * d)) for k, d in enumerate(directions)]
    alloc = Allocator(vehicle, 'fa')
    with_step = [alloc.allocate(t) for t in targets]
    monkeypatch.setattr(active_set.DiagonalQP, 'solve', lambda self, *args, **kwargs: None)
    reference = Allocator(vehicle, 'fa')
    without = [reference.allocate(t) for t in targets]
    statuses = {str(r.status) for r in with_step}
    assert statuses == {'exact', 'saturated'}
    for ours, theirs in zip(with_step, without, strict=False):
        assert ours.status == theirs.status
        if ours.status == 'exact':  # stage 2 has one optimum, well conditioned
            np.testing.assert_allclose(ours.module_wrenches, theirs.module_wrenches, atol=1e-6)
        else:
            # The met levels and the saturated one agree; the levels below weigh 1e-6 and
            # w is flat up to the 1e-6 terms: there, not worse than ProxQP's tolerance.
            k, _ = _saturated_level(alloc, theirs)
            kept = np.concatenate([np.array(level) for level in alloc.levels[: k + 1]])
            np.testing.assert_allclose(ours.achieved_wrench[kept], theirs.achieved_wrench[kept], atol=1e-6)
            assert (
                _saturated_objective(alloc, ours, k)
                <= _saturated_objective(alloc, theirs, k) * (1 + 1e-8) + SOLVER_TOLERANCE
            )


def _saturated_level(alloc: Allocator, result) -> tuple[int, np.ndarray]:
    """(index of the first level ``result`` does not meet, weighted wrench error)."""
    error = alloc.wrench_weights * (result.achieved_wrench - result.target_wrench)
    k = next(
        (i for i, level in enumerate(alloc.levels) if np.linalg.norm(error[list(level)]) > EXACT_TOLERANCE),
        len(alloc.levels) - 1,
    )
    return k, error


def _saturated_objective(alloc: Allocator, result, k: int) -> float:
    """The objective of level k's regularised QP at ``result``."""
    _, error = _saturated_level(alloc, result)
    levels = [list(level) for level in alloc.levels]
    below = [c for level in levels[k + 1 :] for c in level]
    preference = np.sum((alloc.input_weights * (result.commands - alloc.preferred)) ** 2)
    return float(
        np.sum(error[levels[k]] ** 2) + LOWER_LEVEL_WEIGHT * np.sum(error[below] ** 2) + PREFERENCE_WEIGHT * preference
    )
