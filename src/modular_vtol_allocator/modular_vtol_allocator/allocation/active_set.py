"""The one solve routine of the allocator: a primal active-set method for the priority
cascade of FA-/VT-CCAP (eqs. 10-13), compiled with numba.

Variables are the free module wrenches scaled by the input weights, ``x = W_u w``
(so the preferred-input term is a plain Euclidean distance); the box is
``lower <= x <= upper``. ``B`` (m, n) holds the assigned rows of B_FA in the same
scaling, each row belonging to one priority level. Phase ``k < K`` solves level k::

    min_x  || S_k (B_k x - t_k) ||^2   s.t.   B_j x = (what phase j achieved), j < k,   box

(S_k: the wrench weights W_v of the level's rows); phase K solves stage 2::

    min_x  || x - x_pref ||^2          s.t.   B x = (what the levels achieved),        box.

One method solves every phase. The working set is the set of inputs held at a bound
(``state``: -1 lower, +1 upper, 0 free). Each iteration:

1. orthonormalises the rows of the phase (held rows first, then the level's rows)
   over the free inputs (modified Gram-Schmidt, twice; a row with less than
   :data:`DEPENDENT_ROW` of its norm left is dependent and dropped: a rank-deficient B
   or a level that the held rows already fix);
2. computes the step to the phase's minimiser on the free inputs that keeps the held
   rows: for a level, the least-squares step of smallest norm, ``d = Q_k^T beta``; for
   stage 2, ``d = -(I - Q_E^T Q_E)(x - x_pref)``;
3. takes the longest part of the step that stays in the box (ratio test): if a bound
   blocks it, that input joins the working set;
4. after a full step, checks the multipliers of the held inputs (``g + B_E^T mu``, the
   gradient of the phase plus the held rows' multipliers): an input whose multiplier
   says it would improve the phase leaves the working set; if there is none, the point
   is optimal for the phase (KKT) and the next phase starts from it, with the same
   working set.

Every iterate is in the box and keeps what the earlier phases achieved, and each
phase's objective never increases; so when the iteration budget runs out
(``max_iterations``, or the caller's time budget between calls), the current point is
the best feasible point found so far, the earlier levels met as the cascade got them.
Phase k's optimum of ``B_k x`` is unique (its objective is strictly convex in
``B_k x``), which makes the cascade's answer exact and unique: no small weights
approximate the priorities.

The call is bounded: by an iteration count and by a deadline on the monotonic clock,
read before each iteration (the kernel calls the C library's ``clock_gettime``).

Cost of one iteration: O(m^2 n) (m <= 6 rows, n <= 4000 inputs). From the previous
allocation's point and working set, a smooth sequence of targets needs a few
iterations per allocation; a new saturation adds one input per iteration.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic
from numpy.typing import NDArray

#: A row whose part over the free inputs orthogonal to the rows before it is below this
#: fraction of its whole norm (over every input) is dependent on them, or zero on the
#: free inputs (the model's rank tolerance for B, RANK_RELATIVE_TOLERANCE).
DEPENDENT_ROW = 1e-9
#: Step components below this (in units of the scaled inputs, ~fractions of a range) do
#: not take part in the ratio test: rounding must not block a step.
STEP_TOLERANCE = 1e-13
#: Relative tolerance of the multiplier test (to the largest gradient entry, at least 1).
MULTIPLIER_TOLERANCE = 1e-10

#: At the start, an input within this fraction of its range (plus this, absolute)
#: of a bound is held at it: the previous answer's bounds survive the rounding of w -> x.
WARM_START_SNAP = 1e-12

#: The floating-point liberties the kernels take: reassociation and fused multiply-add,
#: which let the compiler vectorise the dot products (about 2x). Not the NaN/Inf
#: assumptions of full fastmath: the callers check the answer for non-finite values.
FAST_MATH = {'reassoc', 'contract'}

#: A level whose every row misses its target by at most this (relative to 1 + |target|,
#: weighted) is met: rounding of B x, not a shortfall.
LEVEL_MET = 1e-13

#: ``progress[0]`` once every phase is done.
FINISHED = -1


#: clockid_t of CLOCK_MONOTONIC on Linux: the clock of time.perf_counter.
CLOCK_MONOTONIC = 1


@intrinsic
def _clock_gettime(typing_context: Any, clock_id: Any, timespec: Any) -> Any:
    """``clock_gettime(clock_id, timespec.data)`` from compiled code: a call to the C
    library's symbol (a ctypes pointer would keep numba from caching the kernel)."""
    signature = types.int32(clock_id, timespec)

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        function_type = ir.FunctionType(ir.IntType(32), [ir.IntType(32), ir.IntType(8).as_pointer()])
        function = cgutils.get_or_insert_function(builder.module, function_type, 'clock_gettime')
        array = context.make_array(sig.args[1])(context, builder, args[1])
        pointer = builder.bitcast(array.data, ir.IntType(8).as_pointer())
        return builder.call(function, [builder.trunc(args[0], ir.IntType(32)), pointer])

    return signature, codegen


@njit(cache=True)
def _monotonic(timespec: NDArray[np.int64]) -> float:
    """CLOCK_MONOTONIC in s (``timespec``: an int64 pair to write it into; ~20 ns)."""
    _clock_gettime(CLOCK_MONOTONIC, timespec)  # type: ignore[call-arg]  # numba passes the typing context
    return timespec[0] + 1e-9 * timespec[1]


@njit(cache=True, error_model='numpy', fastmath=FAST_MATH, inline='always')
def _warm_start(
    x: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64], state: NDArray[np.int8]
) -> None:
    """Clip x into the box and hold at its bound every input within WARM_START_SNAP of
    it (relative to its range): the previous answer's active bounds, through rounding."""
    for i in range(x.shape[0]):
        snap = WARM_START_SNAP * (1.0 + (upper[i] - lower[i]))
        if x[i] <= lower[i] + snap:
            x[i], state[i] = lower[i], -1
        elif x[i] >= upper[i] - snap:
            x[i], state[i] = upper[i], 1
        else:
            state[i] = 0


@njit(cache=True, error_model='numpy', fastmath=FAST_MATH, inline='always')
def _level_errors(
    b: NDArray[np.float64],
    row_weights: NDArray[np.float64],
    row_levels: NDArray[np.int64],
    level: int,
    target: NDArray[np.float64],
    x: NDArray[np.float64],
    errors: NDArray[np.float64],
) -> bool:
    """The weighted errors ``S_j (B_j x - t_j)`` of the level's rows j into ``errors[j]``;
    returns whether every one is within :data:`LEVEL_MET` (the level is met)."""
    met = True
    for j in range(b.shape[0]):
        if row_levels[j] != level:
            continue
        value = -target[j]
        for i in range(b.shape[1]):
            value += b[j, i] * x[i]
        errors[j] = row_weights[j] * value
        met = met and abs(errors[j]) <= LEVEL_MET * (1.0 + abs(row_weights[j] * target[j]))
    return met


@njit(cache=True, error_model='numpy', fastmath=FAST_MATH, inline='always')
def _next_phase(phase: int, n_levels: int) -> int:
    return FINISHED if phase >= n_levels else phase + 1


@njit(cache=True, error_model='numpy', fastmath=FAST_MATH, inline='always')
def _orthonormalise(
    b: NDArray[np.float64],
    row_weights: NDArray[np.float64],
    row_norms: NDArray[np.float64],
    order: NDArray[np.int64],
    n_held: int,
    n_rows: int,
    free: NDArray[np.int64],
    n_free: int,
    q: NDArray[np.float64],
    coefficients: NDArray[np.float64],
    kept: NDArray[np.bool_],
) -> None:
    """Rows ``order[:n_rows]`` of B over the free inputs (held rows as they are, level
    rows times their weights) as ``row_a = sum_c coefficients[a, c] q_c`` with
    orthonormal ``q_c`` (kept rows only). Gram-Schmidt twice, for orthogonality to
    rounding whatever the conditioning."""
    for a in range(n_rows):
        j = order[a]
        weight = 1.0 if a < n_held else row_weights[j]
        size = weight * row_norms[j]  # of the whole row, all inputs: what "dependent" is relative to
        for c in range(n_free):
            q[a, c] = weight * b[j, free[c]]
        for k in range(n_rows):
            coefficients[a, k] = 0.0
        left = 0.0
        for c in range(n_free):
            left += q[a, c] * q[a, c]
        left = math.sqrt(left)
        for _ in range(2):  # a second pass only if the first cancelled much ("twice is enough")
            for k in range(a):
                if not kept[k]:
                    continue
                along = 0.0
                for c in range(n_free):
                    along += q[k, c] * q[a, c]
                coefficients[a, k] += along
                for c in range(n_free):
                    q[a, c] -= along * q[k, c]
            previous = left
            left = 0.0
            for c in range(n_free):
                left += q[a, c] * q[a, c]
            left = math.sqrt(left)
            if a == 0 or left > 0.5 * previous:
                break
        kept[a] = left > DEPENDENT_ROW * size and left > 0.0
        if kept[a]:
            coefficients[a, a] = left
            for c in range(n_free):
                q[a, c] /= left


@njit(cache=True, error_model='numpy', fastmath=FAST_MATH, inline='always')
def _least_squares_coefficients(
    coefficients: NDArray[np.float64],
    kept: NDArray[np.bool_],
    n_held: int,
    n_rows: int,
    residual: NDArray[np.float64],
    beta: NDArray[np.float64],
    columns: NDArray[np.int64],
    normal: NDArray[np.float64],
    rhs: NDArray[np.float64],
    solution: NDArray[np.float64],
    factor: NDArray[np.float64],
) -> None:
    """beta on the kept level rows minimising ``|| residual + C beta ||``, where
    ``C[a, c] = coefficients[a, c]`` for level rows a and kept level rows c (lower
    trapezoidal with a non-zero diagonal: full column rank). Normal equations, Cholesky."""
    n_columns = 0
    for a in range(n_held, n_rows):
        beta[a] = 0.0
        if kept[a]:
            columns[n_columns] = a
            n_columns += 1
    if n_columns == 0:
        return
    for u in range(n_columns):
        for v in range(n_columns):
            total = 0.0
            for a in range(n_held, n_rows):
                total += coefficients[a, columns[u]] * coefficients[a, columns[v]]
            normal[u, v] = total
        total = 0.0
        for a in range(n_held, n_rows):
            total -= coefficients[a, columns[u]] * residual[a]
        rhs[u] = total
    _cholesky_solve(normal, rhs, solution, factor, n_columns)
    for u in range(n_columns):
        beta[columns[u]] = solution[u]


@njit(cache=True, error_model='numpy', fastmath=FAST_MATH, inline='always')
def _held_row_multipliers(
    b: NDArray[np.float64],
    order: NDArray[np.int64],
    n_held: int,
    free: NDArray[np.int64],
    n_free: int,
    q: NDArray[np.float64],
    coefficients: NDArray[np.float64],
    kept: NDArray[np.bool_],
    gradient: NDArray[np.float64],
    mu: NDArray[np.float64],
    projection: NDArray[np.float64],
) -> None:
    """mu on the kept held rows with ``B_E,F^T mu = -(the part of g_F in their span)``:
    ``B_E,F = L Q_E`` (L the held rows' lower-triangular coefficients), so
    ``L^T mu = -Q_E g_F`` by back substitution; dependent rows get 0."""
    for a in range(n_held):
        mu[a] = 0.0
        if kept[a]:
            total = 0.0
            for c in range(n_free):
                total += q[a, c] * gradient[free[c]]
            projection[a] = -total
    for a in range(n_held - 1, -1, -1):
        if not kept[a]:
            continue
        value = projection[a]
        for k in range(a + 1, n_held):
            if kept[k]:
                value -= coefficients[k, a] * mu[k]
        mu[a] = value / coefficients[a, a]


@njit(cache=True, error_model='numpy', fastmath=FAST_MATH, inline='always')
def _cholesky_solve(
    matrix: NDArray[np.float64],
    rhs: NDArray[np.float64],
    out: NDArray[np.float64],
    factor: NDArray[np.float64],
    m: int,
) -> None:
    """Solve ``matrix out = rhs`` on the leading m x m block of a small symmetric
    positive definite matrix (``out`` also serves as the forward solve's workspace)."""
    for j in range(m):
        pivot = matrix[j, j]
        for k in range(j):
            pivot -= factor[j, k] * factor[j, k]
        factor[j, j] = math.sqrt(max(pivot, 1e-300))
        for i in range(j + 1, m):
            value = matrix[i, j]
            for k in range(j):
                value -= factor[i, k] * factor[j, k]
            factor[i, j] = value / factor[j, j]
    for i in range(m):
        value = rhs[i]
        for k in range(i):
            value -= factor[i, k] * out[k]
        out[i] = value / factor[i, i]
    for i in range(m - 1, -1, -1):
        value = out[i]
        for k in range(i + 1, m):
            value -= factor[k, i] * out[k]
        out[i] = value / factor[i, i]


@njit(
    'int64(float64[:, :], float64[:], int64[:], int64, float64[:], float64[:], float64[:], float64[:],'
    ' float64[:], float64[:], float64[:], int8[:], int64[:], int64, float64)',
    cache=True,
    error_model='numpy',
    fastmath=FAST_MATH,
)
def solve_cascade(
    b: NDArray[np.float64],
    row_weights: NDArray[np.float64],
    row_levels: NDArray[np.int64],
    n_levels: int,
    target: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    preferred: NDArray[np.float64],
    scale: NDArray[np.float64],
    start: NDArray[np.float64],
    w: NDArray[np.float64],
    state: NDArray[np.int8],
    progress: NDArray[np.int64],
    max_iterations: int,
    deadline: float,
) -> int:
    """Solve the cascade from the unscaled inputs ``start`` (the previous answer;
    ``x = scale * start``, clipped into the box ``scale * [lower, upper]``, its bounds
    held: :func:`_warm_start`) for at most ``max_iterations`` iterations and until
    ``deadline``; the answer goes into ``w`` unscaled (``x / scale``, inside ``[lower,
    upper]``) and ``state`` (-1 / +1 held at the lower / upper bound, 0 free).
    ``b`` and ``preferred`` are in the scaled coordinates x.

    ``progress`` (2,) gets [phase reached, iterations]; phase 0 .. n_levels - 1 are the
    levels, n_levels is stage 2, :data:`FINISHED` means done. Returns the phase reached.
    """
    m, n = b.shape
    # Work arrays as views of two allocations (one per type): about 20 small arrays
    # allocated one by one cost ~1 us per call, a tenth of an allocation at N = 3.
    real = np.empty(m * n + 3 * m * m + 7 * m + 5 * n)
    whole = np.empty(2 * n + 2 * m + 2, dtype=np.int64)
    q = real[: m * n].reshape((m, n))  # orthonormal rows over the free inputs (compacted)
    used = m * n
    coefficients = real[used : used + m * m].reshape((m, m))  # row a = sum_c coefficients[a, c] q_c
    normal = real[used + m * m : used + 2 * m * m].reshape((m, m))
    factor = real[used + 2 * m * m : used + 3 * m * m].reshape((m, m))
    used += 3 * m * m
    residual = real[used : used + m]
    errors = real[used + m : used + 2 * m]  # weighted row errors S_j (B_j x - t_j), by row
    beta = real[used + 2 * m : used + 3 * m]
    mu = real[used + 3 * m : used + 4 * m]
    rhs = real[used + 4 * m : used + 5 * m]
    solution = real[used + 5 * m : used + 6 * m]
    row_norms = real[used + 6 * m : used + 7 * m]  # |B_j| over every input
    used += 7 * m
    step = real[used : used + n]
    gradient = real[used + n : used + 2 * n]
    x = real[used + 2 * n : used + 3 * n]
    x_lower = real[used + 3 * n : used + 4 * n]
    x_upper = real[used + 4 * n : used + 5 * n]
    free = whole[:n]
    released = whole[n : 2 * n]  # 1: released by the last iteration
    order = whole[2 * n : 2 * n + m]
    columns = whole[2 * n + m : 2 * n + 2 * m]
    clock = whole[2 * n + 2 * m :]
    kept = np.zeros(m, dtype=np.bool_)
    for j in range(m):
        total = 0.0
        for i in range(n):
            total += b[j, i] * b[j, i]
        row_norms[j] = math.sqrt(total)
    for i in range(n):
        x[i] = scale[i] * start[i]
        x_lower[i] = scale[i] * lower[i]
        x_upper[i] = scale[i] * upper[i]
    w_lower, w_upper = lower, upper
    lower, upper = x_lower, x_upper
    _warm_start(x, lower, upper, state)
    phase = 0
    iterations = 0
    released.fill(0)
    n_released = 0
    while phase != FINISHED and iterations < max_iterations:
        if iterations > 0 and deadline < math.inf and _monotonic(clock) >= deadline:
            break
        if phase < n_levels and _level_errors(b, row_weights, row_levels, phase, target, x, errors):
            phase += 1  # its objective is 0 already: optimal, nothing to iterate
            continue
        iterations += 1
        n_free = 0
        for i in range(n):
            if state[i] == 0:
                free[n_free] = i
                n_free += 1
        n_held = 0
        for j in range(m):
            if row_levels[j] < phase:
                order[n_held] = j
                n_held += 1
        n_rows = n_held
        if phase < n_levels:
            for j in range(m):
                if row_levels[j] == phase:
                    order[n_rows] = j
                    n_rows += 1
        _orthonormalise(b, row_weights, row_norms, order, n_held, n_rows, free, n_free, q, coefficients, kept)
        # The step towards the phase's minimiser over the free inputs.
        for c in range(n_free):
            step[c] = 0.0
        if phase < n_levels:
            for a in range(n_held, n_rows):
                residual[a] = errors[order[a]]
            _least_squares_coefficients(
                coefficients, kept, n_held, n_rows, residual, beta, columns, normal, rhs, solution, factor
            )
            for a in range(n_held, n_rows):
                if kept[a]:
                    for c in range(n_free):
                        step[c] += beta[a] * q[a, c]
        else:
            for c in range(n_free):
                step[c] = preferred[free[c]] - x[free[c]]
            for a in range(n_held):
                if kept[a]:
                    along = 0.0
                    for c in range(n_free):
                        along += q[a, c] * step[c]
                    for c in range(n_free):
                        step[c] -= along * q[a, c]
        # Ratio test: the longest part of the step inside the box.
        fraction = 1.0
        blocking = -1
        blocking_side = 0
        for c in range(n_free):
            i = free[c]
            if step[c] < -STEP_TOLERANCE:
                limit = (lower[i] - x[i]) / step[c]
                if limit < fraction:
                    fraction, blocking, blocking_side = max(limit, 0.0), c, -1
            elif step[c] > STEP_TOLERANCE:
                limit = (upper[i] - x[i]) / step[c]
                if limit < fraction:
                    fraction, blocking, blocking_side = max(limit, 0.0), c, 1
        if blocking >= 0 and fraction == 0.0 and released[free[blocking]]:
            # An input just released is blocked at once: it returns to its bound. If it
            # was the only one released, its multiplier was rounding noise and the
            # point is optimal for this phase.
            state[free[blocking]] = np.int8(blocking_side)
            released[free[blocking]] = 0
            if n_released == 1:
                phase = _next_phase(phase, n_levels)
                released.fill(0)
            n_released -= 1
            continue
        released.fill(0)
        n_released = 0
        for c in range(n_free):
            i = free[c]
            x[i] = min(max(x[i] + fraction * step[c], lower[i]), upper[i])
        if blocking >= 0:
            i = free[blocking]
            x[i] = lower[i] if blocking_side < 0 else upper[i]
            state[i] = np.int8(blocking_side)
            continue
        # A full step: the KKT test on the held inputs.
        largest = 1.0
        if phase < n_levels:
            _level_errors(b, row_weights, row_levels, phase, target, x, errors)
            for i in range(n):
                gradient[i] = 0.0
            for a in range(n_held, n_rows):
                j = order[a]
                weight = row_weights[j] * errors[j]
                for i in range(n):
                    gradient[i] += weight * b[j, i]
        else:
            for i in range(n):
                gradient[i] = x[i] - preferred[i]
        for i in range(n):
            largest = max(largest, abs(gradient[i]))
        _held_row_multipliers(b, order, n_held, free, n_free, q, coefficients, kept, gradient, mu, rhs)
        worst = MULTIPLIER_TOLERANCE * largest
        leaving = -1
        for i in range(n):
            if state[i] == 0:
                continue
            multiplier = gradient[i]
            for a in range(n_held):
                if kept[a]:
                    multiplier += mu[a] * b[order[a], i]
            wrong = -multiplier if state[i] < 0 else multiplier  # > 0: moving inwards improves
            if wrong > worst:
                worst, leaving = wrong, i
        if leaving >= 0:
            state[leaving] = np.int8(0)
            released[leaving] = 1
            n_released = 1
        else:
            phase = _next_phase(phase, n_levels)
    for i in range(n):
        w[i] = min(max(x[i] / scale[i], w_lower[i]), w_upper[i])
    progress[0] = phase
    progress[1] = iterations
    return phase
