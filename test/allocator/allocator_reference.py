"""Independent reference solutions for the allocator tests (scipy HiGHS LP, quadprog, lsq_linear),
including the exact prioritised (lexicographic) allocation."""

from __future__ import annotations

import math
from collections.abc import Sequence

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


#: Relative size of the proximal term of a level's iterations (times the largest diagonal
#: entry of the level's Hessian): small enough that a level converges in a few
#: iterations, large enough that the Hessian quadprog factorises stays well conditioned.
PROXIMAL_WEIGHT = 1e-6

#: When an iteration moves r by more than this fraction of the previous move, the
#: proximal weight is divided by 10 (the iterates drift along a nearly flat direction at
#: a speed ~ 1 / rho), down to SMALLEST_PROXIMAL_WEIGHT.
PROXIMAL_SLOW_RATE = 0.5
SMALLEST_PROXIMAL_WEIGHT = 1e-8

#: Moves of r below this (N, N m) do not count as drift: they may be rounding, which a
#: smaller proximal weight (a worse conditioned Hessian) would only amplify.
DRIFT_STEP = 1e-10

#: A level's iterations stop once its wrench B_k w moves by less than this (N, N m, max
#: norm; relative to max |B_k w| above 1) in one iteration...
LEVEL_STEP_TOLERANCE = 1e-12

#: ... or after this many, which raises: the reference never returns an unconverged level.
LEVEL_ITERATION_CAP = 5000

#: A bound whose multiplier exceeds this fraction of the level's gradient scale, and
#: MULTIPLIER_NOISE times its Hessian scale (rounding and the proximal term leave
#: multipliers of ~1e-13 on bounds that are not forced), is taken as active at every
#: minimiser of the level (see :func:`lexicographic_solution`). Too high a threshold only
#: costs time: a forced bound left free is found by :func:`_forced_inputs`.
MULTIPLIER_TOLERANCE = 1e-6
MULTIPLIER_NOISE = 1e-10

#: An input whose range on a level's feasible set is below this (relative to its box
#: width) is pinned when quadprog rejects the set as inconsistent.
FORCED_INPUT_RANGE = 1e-9


def lexicographic_solution(
    b: NDArray[np.float64],
    target: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    levels: Sequence[Sequence[int]],
    wrench_weights: NDArray[np.float64],
    input_weights_w: NDArray[np.float64],
    preferred_w: NDArray[np.float64],
) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
    """The prioritised (lexicographic) allocation, solved level by level with quadprog.

    Args:
        b: (m, n) the assigned rows of B; target (m,) their target.
        lower, upper: (n,) the box; an entry with ``lower == upper`` is a fixed input
            (failed or stuck), kept out of the QPs.
        levels: row indices of ``b`` per priority level, most important first.
        wrench_weights: (m,) W_v per row of ``b``.
        input_weights_w: (n,) W_u per unit of w; preferred_w: (n,) w_pref.

    Returns:
        (w*, [r_0*, ..., r_{K-1}*]): r_k* = B_{L_k} w_k, where w_k minimises
        ``||W_v,L_k (B_{L_k} w - t_{L_k})||^2`` over the box with ``B_{L_j} w = r_j*`` for
        j < k; w* = argmin ``||W_u (w - w_pref)||^2`` over the box with every level at
        r_k* (strictly convex: unique). Each r_k* is unique too (the objective is strictly
        convex in B_{L_k} w), although w_k is not.

    A level's objective is only positive semi-definite in w, which quadprog refuses.
    It is solved by the proximal-point method: w_{j+1} = argmin f(w) + rho ||w - w_j||^2
    over the level's feasible set C (box and earlier levels' equalities), each step a
    strictly convex QP. This is not a small-weight approximation of the level: the
    proximal term is re-centred at every iterate, and w is a fixed point of the map iff
    ``0 in grad f(w) + N_C(w)``, i.e. iff w minimises f over C exactly. For a convex f
    with a minimiser on C the iterates converge to one (Rockafellar 1976), and for a
    convex quadratic over a polyhedron the convergence is linear (the Luo-Tseng error
    bound holds), so r = B_{L_k} w_j converges to r_k* and the step size bounds the
    remaining distance: |r_j - r_k*| <= q / (1 - q) |r_j - r_{j-1}| for the rate q < 1.
    Iterations stop when r moves by less than :data:`LEVEL_STEP_TOLERANCE`. The
    proximal weight rho may shrink between iterations (where the iterates drift along a
    nearly flat direction); the argument holds for any rho_j bounded away from infinity.

    Between levels, a bound whose multiplier is clearly nonzero is pinned: complementary
    slackness holds between any minimiser and any multiplier, so every minimiser of the
    level has that input at that bound, and the next levels' feasible set (the optimal
    face) is unchanged. Without it quadprog meets that face as a degenerate constraint
    set (bounds dependent on the held rows) and reports it inconsistent. The earlier
    levels' r_j* are held at their recorded values, not re-read from each iterate (which
    let quadprog's 1e-11 equality error accumulate). Dependent equality rows
    (rank-deficient B, or after pinning) are reduced to an orthonormal basis of their row
    space first, as in :func:`preferred_solution`; r_j* lies in their range by
    construction (it is B_{L_j} of a point in the box).
    """
    b = np.asarray(b, dtype=float)
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    w = np.clip(np.asarray(preferred_w, dtype=float), lower, upper)
    movable = lower < upper  # inputs not yet pinned to a bound (or fixed)
    met_rows: list[int] = []
    achieved: list[NDArray[np.float64]] = []
    for level in levels:
        rows = list(level)
        weighted = np.asarray(wrench_weights)[rows][:, None] * b[rows]
        goal = np.asarray(wrench_weights)[rows] * target[rows]
        hessian = weighted.T @ weighted
        top = max(float(np.max(np.diag(hessian))), 1e-300)
        rho = PROXIMAL_WEIGHT * top
        held = b[met_rows]
        held_at = w.copy()  # the earlier levels' r_j* are held @ held_at throughout
        r = b[rows] @ w
        last_step = math.inf
        for _ in range(LEVEL_ITERATION_CAP):
            proximal = (hessian + rho * np.eye(w.shape[0]), weighted.T @ goal + rho * w)
            try:
                w, bound_multipliers = _box_qp(*proximal, held, held_at, w, movable, lower, upper)
            except ValueError:  # a degenerate face quadprog rejects: pin what it forces, once
                movable &= ~_forced_inputs(held, held_at, movable, lower, upper)
                w, bound_multipliers = _box_qp(*proximal, held, held_at, w, movable, lower, upper)
            r_next = b[rows] @ w
            step = float(np.max(np.abs(r_next - r)))
            r = r_next
            if step < LEVEL_STEP_TOLERANCE * max(1.0, float(np.max(np.abs(r)))):
                break
            if (
                step > PROXIMAL_SLOW_RATE * last_step and step > DRIFT_STEP
            ):  # drifting along a flat direction: longer steps
                rho = max(rho / 10, SMALLEST_PROXIMAL_WEIGHT * top)
            last_step = step
        else:
            raise RuntimeError(f'level {rows} did not converge in {LEVEL_ITERATION_CAP} proximal iterations')
        # A bound with a nonzero multiplier is active at every minimiser of the level
        # (complementarity holds between any primal and any dual optimum): pin it, so
        # that later QPs do not see the degenerate face (quadprog's failure mode).
        scale = float(np.abs(weighted).max() * max(np.abs(weighted @ w - goal).max(), 0.0))
        noise = MULTIPLIER_NOISE * top * (1.0 + float(np.max(np.abs(w))))
        movable &= ~(bound_multipliers > max(MULTIPLIER_TOLERANCE * scale, noise))
        met_rows += rows
        achieved.append(r)
    # Stage 2: closest to the preferred input with every level at its r_k*.
    hessian = np.diag(np.asarray(input_weights_w, dtype=float) ** 2)
    w, _ = _box_qp(hessian, hessian @ preferred_w, b[met_rows], w, w, movable, lower, upper)
    return w, achieved


def _forced_inputs(
    held: NDArray[np.float64],
    held_at: NDArray[np.float64],
    movable: NDArray[np.bool_],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Movable inputs that ``held w = held held_at`` over the box pins to one value (two
    LPs per input, HiGHS): what is left has room to move, which quadprog needs."""
    forced = np.zeros(movable.shape[0], dtype=bool)
    bounds = [(lo, hi) if m else (x, x) for lo, hi, m, x in zip(lower, upper, movable, held_at, strict=True)]
    for i in np.flatnonzero(movable):
        cost = np.zeros(movable.shape[0])
        cost[i] = 1.0
        extremes = []
        for sign in (1.0, -1.0):
            res = linprog(sign * cost, A_eq=held, b_eq=held @ held_at, bounds=bounds, method='highs')
            extremes.append(res.x[i] if res.status == 0 else held_at[i])
        forced[i] = abs(extremes[0] - extremes[1]) <= FORCED_INPUT_RANGE * max(1.0, upper[i] - lower[i])
    return forced


def _independent_rows(
    rows: NDArray[np.float64], rhs: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(E, e) with orthonormal independent rows spanning the row space of ``rows``; same
    solution set as ``rows w = rhs`` for ``rhs`` in the range of ``rows``."""
    if rows.shape[0] == 0 or rows.shape[1] == 0:
        return rows[:0], rhs[:0]
    u, singular, _ = np.linalg.svd(rows, full_matrices=False)
    rank = int(np.sum(singular > 1e-9 * singular[0])) if singular[0] > 0 else 0
    return u[:, :rank].T @ rows, u[:, :rank].T @ rhs


def _box_qp(
    hessian: NDArray[np.float64],
    linear: NDArray[np.float64],
    held: NDArray[np.float64],
    held_at: NDArray[np.float64],
    start: NDArray[np.float64],
    movable: NDArray[np.bool_],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """argmin 1/2 w^T H w - linear^T w over the box with ``held w = held held_at`` and the
    entries outside ``movable`` kept at ``start`` (as in ``held_at``): quadprog on the movable
    entries, with ``held`` reduced to independent rows. Returns (w clipped into the box, (n,) the
    multipliers of the bounds, lower or upper, of the movable entries; 0 elsewhere)."""
    x = movable
    if not x.any():
        return start.copy(), np.zeros(start.shape[0])
    fixed_part = start[~x]
    reduced_hessian = hessian[np.ix_(x, x)]
    reduced_linear = linear[x] - hessian[np.ix_(x, ~x)] @ fixed_part
    equality, rhs = _independent_rows(held[:, x], held @ held_at - held[:, ~x] @ fixed_part)
    n = int(x.sum())
    constraints = np.hstack([equality.T, np.eye(n), -np.eye(n)])
    bounds = np.concatenate([rhs, lower[x], -upper[x]])
    meq = equality.shape[0]
    solution, _, _, _, multipliers, _ = quadprog.solve_qp(reduced_hessian, reduced_linear, constraints, bounds, meq=meq)
    w = start.copy()
    w[x] = np.clip(solution, lower[x], upper[x])
    bound_multipliers = np.zeros(start.shape[0])
    bound_multipliers[x] = multipliers[meq : meq + n] + multipliers[meq + n :]
    return w, bound_multipliers
