"""The proxsuite wrapper against quadprog on warm-started sequences (the measured pitfall)."""

from __future__ import annotations

import numpy as np
import quadprog

from modular_vtol_allocator.allocation.box_qp import BoxQP


def test_warm_started_sequence_matches_quadprog() -> None:
    """300 solves of one structure with changing g, b and box: each equal to quadprog's
    optimum to 1e-7 (with proxsuite's defaults this was off by up to 4e-2)."""
    rng = np.random.default_rng(7)
    n, m = 12, 6
    a = rng.normal(size=(m, n))
    factor = rng.normal(size=(n, n))
    hessian = factor @ factor.T + 0.1 * np.eye(n)
    qp = BoxQP(hessian, a)
    worst = 0.0
    for _ in range(300):
        centre = rng.uniform(-1, 1, n)
        lower, upper = centre - rng.uniform(0.2, 1.0, n), centre + rng.uniform(0.2, 1.0, n)
        feasible = rng.uniform(lower, upper)
        b = a @ feasible
        g = rng.normal(size=n) * 3
        x, solved = qp.solve(g, b, lower, upper)
        reference = quadprog.solve_qp(
            hessian, -g, np.hstack([a.T, np.eye(n), -np.eye(n)]), np.concatenate([b, lower, -upper]), meq=m
        )[0]
        assert solved
        worst = max(worst, float(np.abs(x - reference).max()))
    assert worst <= 1e-7


def test_least_squares_form_matches_quadprog_on_its_error() -> None:
    """Singular Hessian B^T B (least squares over a box): the error equals the reference's."""
    from scipy.optimize import lsq_linear

    rng = np.random.default_rng(3)
    b = rng.normal(size=(3, 10))
    qp = BoxQP(b.T @ b)
    lower, upper = -np.ones(10), np.ones(10)
    for _ in range(200):
        target = rng.normal(size=3) * 6
        x, _ = qp.solve(-(b.T @ target), None, lower, upper)
        x = np.clip(x, lower, upper)
        reference = lsq_linear(b, target, bounds=(lower, upper), method='bvls', tol=1e-13).x
        assert abs(np.linalg.norm(b @ x - target) - np.linalg.norm(b @ reference - target)) <= 1e-7
