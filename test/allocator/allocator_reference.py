"""Independent reference solutions for the allocator tests (scipy HiGHS LP, quadprog, lsq_linear)."""

from __future__ import annotations

import numpy as np
import quadprog
from numpy.typing import NDArray
from scipy.optimize import linprog, lsq_linear


def attainable_scale(
    b: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    centre: NDArray[np.float64],
    target: NDArray[np.float64],
) -> float:
    """max lambda >= 0 with ``centre + lambda (target - centre)`` in B(box) (LP, HiGHS).

    The target is attainable iff the result is >= 1. ``centre`` must be attainable.
    """
    n = b.shape[1]
    direction = target - centre
    a_eq = np.hstack([b, -direction[:, None]])
    cost = np.zeros(n + 1)
    cost[-1] = -1.0
    bounds = list(zip(lower, upper, strict=False)) + [(0.0, None)]
    res = linprog(cost, A_eq=a_eq, b_eq=centre, bounds=bounds, method='highs')
    if res.status == 3:  # unbounded: the direction is in the null space of B
        return np.inf
    if res.status != 0:
        raise RuntimeError(f'reference LP failed: {res.message}')
    return float(res.x[-1])


def preferred_solution(
    b: NDArray[np.float64],
    target: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    weights: NDArray[np.float64],
    preferred: NDArray[np.float64],
) -> NDArray[np.float64]:
    """argmin ||diag(weights) (w - preferred)||^2 s.t. B w = target, box (quadprog).

    Rank-deficient B is first reduced to independent rows (quadprog rejects dependent
    equalities); ``target`` must be in the range of B.
    """
    u, singular, _ = np.linalg.svd(b, full_matrices=False)
    rank = int(np.sum(singular > 1e-9 * singular[0]))
    b, target = u[:, :rank].T @ b, u[:, :rank].T @ target
    n = b.shape[1]
    hessian = np.diag(weights**2)
    constraints = np.hstack([b.T, np.eye(n), -np.eye(n)])
    rhs = np.concatenate([target, lower, -upper])
    return quadprog.solve_qp(hessian, hessian @ preferred, constraints, rhs, meq=b.shape[0])[0]


def least_squares_error(
    b: NDArray[np.float64], target: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]
) -> float:
    """min ||B w - target|| over the box (scipy lsq_linear, BVLS)."""
    return float(np.linalg.norm(b @ least_squares_solution(b, target, lower, upper) - target))


def least_squares_solution(
    b: NDArray[np.float64], target: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]
) -> NDArray[np.float64]:
    """A minimiser of ||B w - target|| over the box (scipy lsq_linear, BVLS)."""
    return lsq_linear(b, target, bounds=(lower, upper), method='bvls', tol=1e-13).x
