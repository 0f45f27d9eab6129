"""Compiled inner loops of the allocator (numba): the fast path of eqs. 10-11.

At N <= 8 an allocation is a few dozen numpy calls on arrays of 12-32 entries, each
costing ~0.5-1 us of interpreter and dispatch overhead here, more than the arithmetic.
The kernels do the allocator's inner loops in one compiled call each:
:func:`minimum_norm_allocation` the fast path (measured at N = 3: 2.5 us per allocation
against 7 us as numpy calls), :func:`face_optimum` and :func:`batch_phase` the
active-set step of :mod:`.active_set` (its iteration is ~1 us instead of ~20 us).

They are compiled when this module is imported (explicit signatures) and cached next
to it (``cache=True``): ~7 s once per machine and version, then ~0.1 s.
``scripts/setup-venv`` imports it once so that no node pays the compilation on start.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

#: :func:`face_optimum` checks the hard rows on x itself to this many times its
#: tolerance (1e-7 for the allocator: 10 times below its 1e-6 exactness bound).
ROW_CHECK_ALLOWANCE = 100.0

#: Return codes of :func:`minimum_norm_allocation` besides a residual (>= 0).
NOT_IN_BOX = -1.0
NOT_FINITE = -2.0


@njit(
    'float64(float64[:], int64[:], float64[:], float64[:, :], float64[:, :], float64[:], float64[:], float64[:],'
    ' int64[:], float64[:], float64[:, :], float64, float64[:], float64[:, :], float64[:])',
    cache=True,
)
def minimum_norm_allocation(
    target: NDArray[np.float64],
    rows: NDArray[np.int64],
    w0: NDArray[np.float64],
    pinv: NDArray[np.float64],
    range_gap: NDArray[np.float64],
    r0: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    free: NDArray[np.int64],
    gain: NDArray[np.float64],
    effectiveness: NDArray[np.float64],
    tolerance: float,
    full: NDArray[np.float64],
    commands: NDArray[np.float64],
    achieved: NDArray[np.float64],
) -> float:
    """The fast path: ``w = w_0 + P t`` for the free inputs, if it is inside the box.

    ``target`` (6,) is the body wrench, ``rows`` the components the mode assigns (t =
    target[rows]); for a rank-deficient B, ``r0 + range_gap t`` (m,) is ``B w - t`` and
    its norm must stay within ``tolerance`` (``range_gap`` has 0 rows for full row rank).
    ``full`` (4N) enters holding the fixed inputs' wrenches and leaves with w in its
    ``free`` entries; ``commands`` (N, 4) gets ``full / gain`` row by row
    (the caller restores the fixed inputs' exact values), ``achieved`` (6) ``B_FA full``.

    Returns the residual ``||t - achieved[rows]||``, or NOT_IN_BOX (nothing is written
    to ``full``), or NOT_FINITE when the target has NaN or Inf.
    """
    for j in range(target.shape[0]):
        if not math.isfinite(target[j]):
            return NOT_FINITE
    m = rows.shape[0]
    gap_squared = 0.0
    for i in range(range_gap.shape[0]):
        gap = r0[i]
        for k in range(m):
            gap += range_gap[i, k] * target[rows[k]]
        gap_squared += gap * gap
    if gap_squared > tolerance * tolerance:
        return NOT_IN_BOX
    n_free = free.shape[0]
    w = np.empty(n_free)
    for i in range(n_free):
        value = w0[i]
        for k in range(m):
            value += pinv[i, k] * target[rows[k]]
        if not (lower[i] <= value <= upper[i]):  # also rejects NaN
            return NOT_IN_BOX
        w[i] = value
    for i in range(n_free):
        full[free[i]] = w[i]
    per_module = commands.shape[1]
    for c in range(full.shape[0]):
        commands[c // per_module, c % per_module] = full[c] / gain[c]
    for r in range(achieved.shape[0]):
        total = 0.0
        for c in range(full.shape[0]):
            total += effectiveness[r, c] * full[c]
        achieved[r] = total
    squared = 0.0
    for k in range(m):
        error = target[rows[k]] - achieved[rows[k]]
        squared += error * error
    return math.sqrt(squared)


@njit('boolean(float64[:, :], float64[:], float64[:])', cache=True)
def _cholesky_solve(matrix: NDArray[np.float64], rhs: NDArray[np.float64], out: NDArray[np.float64]) -> bool:
    """Solve ``matrix out = rhs`` for a small symmetric positive definite matrix; False if it is not."""
    m = matrix.shape[0]
    factor = np.zeros((m, m))
    for j in range(m):
        pivot = matrix[j, j]
        for k in range(j):
            pivot -= factor[j, k] * factor[j, k]
        if not pivot > 0.0:  # also NaN
            return False
        factor[j, j] = math.sqrt(pivot)
        for i in range(j + 1, m):
            value = matrix[i, j]
            for k in range(j):
                value -= factor[i, k] * factor[j, k]
            factor[i, j] = value / factor[j, j]
    forward = np.empty(m)
    for i in range(m):
        value = rhs[i]
        for k in range(i):
            value -= factor[i, k] * forward[k]
        forward[i] = value / factor[i, i]
    for i in range(m - 1, -1, -1):
        value = forward[i]
        for k in range(i + 1, m):
            value -= factor[k, i] * out[k]
        out[i] = value / factor[i, i]
    return True


@njit('boolean(float64[:])', cache=True)
def all_finite(values: NDArray[np.float64]) -> bool:
    """Whether every entry is finite (neither NaN nor +-Inf); 0.2 us, np.isfinite(x).all() 1 us."""
    for value in values:
        if not math.isfinite(value):
            return False
    return True


@njit('boolean(float64[:], float64[:], float64)', cache=True)
def beyond_reach(target: NDArray[np.float64], centre: NDArray[np.float64], reach: float) -> bool:
    """Whether some ``|target_i - centre_i|`` exceeds ``reach`` (no overflow at any finite value)."""
    for i in range(target.shape[0]):
        if abs(target[i] - centre[i]) > reach:
            return True
    return False


@njit('float64[:](float64[:, :], float64[:], float64[:])', cache=True)
def _row_gap(schur: NDArray[np.float64], y: NDArray[np.float64], residual: NDArray[np.float64]) -> NDArray[np.float64]:
    """``residual - schur y`` = b - (A x - C y): how far the rows are from holding."""
    m = residual.shape[0]
    gap = np.empty(m)
    for r in range(m):
        value = residual[r]
        for s in range(m):
            value -= schur[r, s] * y[s]
        gap[r] = value
    return gap


@njit(
    'boolean(int8[:], float64[:], float64[:], float64[:, :], float64[:], float64[:], float64[:], float64[:],'
    ' float64, float64, float64[:], float64[:], float64[:])',
    cache=True,
)
def face_optimum(
    state: NDArray[np.int8],
    point: NDArray[np.float64],
    inverse_diagonal: NDArray[np.float64],
    rows: NDArray[np.float64],
    softness: NDArray[np.float64],
    rhs: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    refine_above: float,
    tolerance: float,
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    pull: NDArray[np.float64],
) -> bool:
    """The optimum of :class:`.active_set.DiagonalQP`'s problem on one face (the variables
    with ``state`` != 0 fixed at their bounds, the box otherwise ignored), into x, y and
    ``pull = A^T y``: ``(A_S D_S^-1 A_S^T + C) y = A v - b``, ``x = v - D_S^-1 A^T y``.

    A singular system (the fixed variables leave the hard rows dependent) is solved in
    the least-squares sense; if the rows' residual exceeds ``refine_above``, y is refined
    once. False if it still exceeds ``tolerance``, or if ``A x = b`` computed on x misses
    a hard row by more than ROW_CHECK_ALLOWANCE times that (the rows cannot hold on this
    face).
    """
    m, n = rows.shape
    start = np.empty(n)
    inverse = np.empty(n)
    for i in range(n):
        if state[i] == 0:
            start[i] = point[i]
            inverse[i] = inverse_diagonal[i]
        else:
            start[i] = upper[i] if state[i] > 0 else lower[i]
            inverse[i] = 0.0
    residual = np.empty(m)
    schur = np.empty((m, m))
    for r in range(m):
        value = -rhs[r]
        for i in range(n):
            value += rows[r, i] * start[i]
        residual[r] = value
        for s in range(r + 1):
            total = 0.0
            for i in range(n):
                total += rows[r, i] * inverse[i] * rows[s, i]
            schur[r, s] = total
            schur[s, r] = total
        schur[r, r] += softness[r]
    # Non-finite values (a right-hand side near the largest float overflows the residual
    # or y) would make lstsq raise (LinAlgError): no optimum of this face is certified.
    if not (all_finite(residual) and all_finite(schur.ravel())):
        return False
    if not _cholesky_solve(schur, residual, y):
        y[:] = np.linalg.lstsq(schur, residual)[0]
    gap = _row_gap(schur, y, residual)
    if not all_finite(gap):
        return False
    if np.abs(gap).max() > refine_above:
        y += np.linalg.lstsq(schur, gap)[0]
        if not np.abs(_row_gap(schur, y, residual)).max() <= tolerance:  # also NaN
            return False
    for i in range(n):
        total = 0.0
        for r in range(m):
            total += rows[r, i] * y[r]
        pull[i] = total
        x[i] = start[i] - inverse[i] * total
    # The hard rows checked on x itself: with an ill-conditioned face the identity above
    # holds while A x, computed, misses b (measured: by 1e-2 for a single module in vt
    # mode). The allowance covers the round-off of x when y is large (the soft rows' y is
    # ~1/c times their error: ~1e-9 in A x).
    for r in range(m):
        if softness[r] > 0.0:
            continue
        value = -rhs[r]
        for i in range(n):
            value += rows[r, i] * x[i]
        if not abs(value) <= ROW_CHECK_ALLOWANCE * tolerance:  # also NaN
            return False
    return True


@njit(
    'boolean(int8[:], float64[:], float64[:], float64[:], float64[:, :], float64[:], float64[:], float64[:],'
    ' float64[:], float64, int64, float64[:], float64[:])',
    cache=True,
)
def batch_phase(
    state: NDArray[np.int8],
    point: NDArray[np.float64],
    diagonal: NDArray[np.float64],
    inverse_diagonal: NDArray[np.float64],
    rows: NDArray[np.float64],
    softness: NDArray[np.float64],
    rhs: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    tolerance: float,
    iterations: int,
    x: NDArray[np.float64],
    y: NDArray[np.float64],
) -> bool:
    """The batch phase of :class:`.active_set.DiagonalQP` from the active set ``state``:
    every free variable that crosses a bound is fixed there and every wrongly signed fixed
    one freed at once; if a face cannot hold the rows, the previous face with only its
    largest violation changed (or, first, everything free). True with the optimum in x, y
    and its active set in ``state``; False (``state`` unchanged) if none is certified."""
    n = state.shape[0]
    current = state.copy()
    single = np.empty(n, dtype=np.int8)
    have_single = False
    pull = np.empty(n)
    for _ in range(iterations):
        if not face_optimum(
            current, point, inverse_diagonal, rows, softness, rhs, lower, upper, tolerance, tolerance, x, y, pull
        ):
            if have_single:
                current[:] = single
                have_single = False
                continue
            if np.any(current != 0):
                current[:] = 0  # the last active set does not fit this b: start cold
                continue
            return False
        worst, worst_kind, worst_index = -np.inf, 0, 0
        for i in range(n):
            if not math.isfinite(x[i]):
                return False
            violations = (x[i] - upper[i], lower[i] - x[i], current[i] * (diagonal[i] * (x[i] - point[i]) + pull[i]))
            for kind in range(3):
                if violations[kind] > worst:
                    worst, worst_kind, worst_index = violations[kind], kind, i
        if worst <= tolerance:
            state[:] = current
            return True
        single[:] = current
        single[worst_index] = (1, -1, 0)[worst_kind]
        have_single = True
        for i in range(n):
            if x[i] - upper[i] > tolerance:
                current[i] = 1
            elif lower[i] - x[i] > tolerance:
                current[i] = -1
            elif current[i] * (diagonal[i] * (x[i] - point[i]) + pull[i]) > tolerance:
                current[i] = 0
    return False
