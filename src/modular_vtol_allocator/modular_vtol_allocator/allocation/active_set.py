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

1. orthonormalises the rows of the phase over the free inputs, level by level in
   priority order (the held rows, then the level's rows: modified Gram-Schmidt, twice;
   a row with less than :data:`DEPENDENT_ROW` of its norm left is dependent and
   dropped: a rank-deficient B, a level that the held rows already fix, or fewer free
   inputs than rows). Only rows not yet orthonormalised over the same free inputs are:
   when a phase ends without a change of the working set, the next phase adds its
   level's rows to the ones it has;
2. computes the step to the phase's minimiser on the free inputs that keeps the held
   rows: for a level, the least-squares step of smallest norm, ``d = Q_k^T beta``; for
   stage 2, ``d = -(I - Q_E^T Q_E)(x - x_pref)``;
3. takes the longest part of the step that stays in the box (ratio test): if a bound
   blocks it, that input joins the working set;
4. after a full step, checks the multipliers of the held inputs (``g + B_E^T mu``, the
   gradient of the phase plus the held rows' multipliers): an input whose multiplier
   says it would improve the phase leaves the working set; if there is none, the point
   is optimal for the phase (KKT) and the next phase starts from it, with the same
   working set. With dependent held rows the multipliers are not unique: the point is
   optimal if any of them passes (:func:`_leaving_input`, for up to two dependent
   rows), which saves the iterations that would release inputs one by one only to
   pick other multipliers (steps of length 0).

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
iterations per allocation (one per phase at the least: 4 for the default FA levels);
a new saturation adds one input per iteration.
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

#: The array types of the compiled signatures (here and in :mod:`.kernels`):
#: C-contiguous, as every array the allocator passes is, so that the loops vectorise.
VECTOR = types.float64[::1]
MATRIX = types.float64[:, ::1]
INDICES = types.int64[::1]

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
def _row_dot(u: NDArray[np.float64], a: int, v: NDArray[np.float64], k: int, n: int) -> float:
    """``u[a, :n] . v[k, :n]`` in four interleaved sums."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    c = 0
    while c + 4 <= n:
        s0 += u[a, c] * v[k, c]
        s1 += u[a, c + 1] * v[k, c + 1]
        s2 += u[a, c + 2] * v[k, c + 2]
        s3 += u[a, c + 3] * v[k, c + 3]
        c += 4
    while c < n:
        s0 += u[a, c] * v[k, c]
        c += 1
    return (s0 + s1) + (s2 + s3)


@njit(cache=True, error_model='numpy', fastmath=FAST_MATH, inline='always')
def _orthonormalise(
    b: NDArray[np.float64],
    row_norms: NDArray[np.float64],
    order: NDArray[np.int64],
    first: int,
    n_rows: int,
    free: NDArray[np.int64],
    n_free: int,
    q: NDArray[np.float64],
    coefficients: NDArray[np.float64],
    kept: NDArray[np.bool_],
) -> None:
    """Rows ``order[first:n_rows]`` of B over the free inputs as ``row_a = sum_c
    coefficients[a, c] q_c`` with orthonormal ``q_c`` (kept rows only), the rows before
    ``first`` already done for these free inputs. Gram-Schmidt twice, for
    orthogonality to rounding whatever the conditioning."""
    m = coefficients.shape[0]
    for a in range(first, n_rows):
        j = order[a]
        for c in range(n_free):
            q[a, c] = b[j, free[c]]
        for k in range(m):
            coefficients[a, k] = 0.0
        left = math.sqrt(_row_dot(q, a, q, a, n_free))
        for _ in range(2):  # a second pass only if the first cancelled much ("twice is enough")
            for k in range(a):
                if not kept[k]:
                    continue
                along = _row_dot(q, k, q, a, n_free)
                coefficients[a, k] += along
                for c in range(n_free):
                    q[a, c] -= along * q[k, c]
            previous = left
            left = math.sqrt(_row_dot(q, a, q, a, n_free))
            if a == 0 or left > 0.5 * previous:
                break
        kept[a] = left > DEPENDENT_ROW * row_norms[j] and left > 0.0  # relative to the whole row, all inputs
        coefficients[a, a] = left  # of a dependent row: what is left of it, for _leaving_input
        if kept[a]:
            for c in range(n_free):
                q[a, c] /= left


@njit(cache=True, error_model='numpy', fastmath=FAST_MATH, inline='always')
def _least_squares_coefficients(
    coefficients: NDArray[np.float64],
    weights: NDArray[np.float64],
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
    ``C[a, c] = weights[a] coefficients[a, c]`` for level rows a and kept level rows c
    (lower trapezoidal with a non-zero diagonal: full column rank). Normal equations,
    Cholesky."""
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
                total += weights[a] * weights[a] * coefficients[a, columns[u]] * coefficients[a, columns[v]]
            normal[u, v] = total
        total = 0.0
        for a in range(n_held, n_rows):
            total -= weights[a] * coefficients[a, columns[u]] * residual[a]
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
def _smallest_shift(
    coupling: NDArray[np.float64], room: NDArray[np.float64], state: NDArray[np.int8], shift: NDArray[np.float64]
) -> bool:
    """The shortest ``shift`` (2,) with ``coupling[:, i] . shift <= room[i]`` for every
    held input i, if there is one (returns whether there is): Seidel's incremental
    method in the plane. When a constraint cuts off the best point so far, the new best
    point lies on its line, and the constraints before it leave an interval of that line."""
    shift[0] = 0.0
    shift[1] = 0.0
    for k in range(state.shape[0]):
        if state[k] == 0 or coupling[0, k] * shift[0] + coupling[1, k] * shift[1] <= room[k]:
            continue
        size = coupling[0, k] * coupling[0, k] + coupling[1, k] * coupling[1, k]
        if size == 0.0:
            return False
        foot_0, foot_1 = room[k] * coupling[0, k] / size, room[k] * coupling[1, k] / size  # nearest to 0
        along_0, along_1 = -coupling[1, k], coupling[0, k]  # the line's direction
        lowest, highest = -math.inf, math.inf
        for j in range(k):
            if state[j] == 0:
                continue
            slope = coupling[0, j] * along_0 + coupling[1, j] * along_1
            left = room[j] - coupling[0, j] * foot_0 - coupling[1, j] * foot_1
            if slope > 0.0:
                highest = min(highest, left / slope)
            elif slope < 0.0:
                lowest = max(lowest, left / slope)
            elif left < 0.0:
                return False
        if lowest > highest:
            return False
        position = min(max(0.0, lowest), highest)
        shift[0] = foot_0 + position * along_0
        shift[1] = foot_1 + position * along_1
    return True


@njit(cache=True, error_model='numpy', fastmath=FAST_MATH, inline='always')
def _leaving_input(
    b: NDArray[np.float64],
    row_norms: NDArray[np.float64],
    order: NDArray[np.int64],
    n_held: int,
    coefficients: NDArray[np.float64],
    kept: NDArray[np.bool_],
    state: NDArray[np.int8],
    gradient: NDArray[np.float64],
    mu: NDArray[np.float64],
    tolerance: float,
    wrong: NDArray[np.float64],
    coupling: NDArray[np.float64],
    room: NDArray[np.float64],
    dependency: NDArray[np.float64],
    shift: NDArray[np.float64],
    leaving: NDArray[np.int64],
) -> int:
    """The held inputs to release after a full step, ``leaving[:count]``; count 0 when
    the point is optimal for the phase (KKT).

    A held input's multiplier is ``g_i + (B_E^T mu)_i``; ``wrong_i`` (its sign turned
    so that > 0 means moving inwards improves the phase) above ``tolerance`` lets it
    go. When held rows depend on the others over the free inputs (dropped by
    :func:`_orthonormalise`), the multipliers are not unique: with the dependencies
    ``n_d`` (``row_d = sum_k dependency[d, k] row_k``) they are ``mu + sum_d s_d n_d``,
    ``mu`` the one with s = 0. Releasing an input that a dependency couples would only
    pick another s (a step of length 0, an iteration lost), so for one or two dependent
    rows the point is optimal if some s within rounding of the dependencies makes every
    ``wrong_i <= tolerance`` (:func:`_smallest_shift`); otherwise an input that no
    dependency couples goes first. With one dependency and only coupled inputs to
    release, the worst one i goes with the input the next test would release: once i
    is free the multipliers are the ones with ``wrong_i = 0`` (its step is 0), so that
    test is known now."""
    n = state.shape[0]
    for i in range(n):
        wrong[i] = gradient[i]
    for a in range(n_held):  # row by row: contiguous, vectorised
        if kept[a]:
            along, j = mu[a], order[a]  # locals: the work arrays share one buffer (possible aliases)
            for i in range(n):
                wrong[i] += along * b[j, i]
    for i in range(n):
        if state[i] < 0:
            wrong[i] = -wrong[i]
    n_dropped = 0
    for a in range(n_held):
        if not kept[a]:
            n_dropped += 1
    coupled = 0 < n_dropped <= 2
    if coupled:
        leftover = 0.0  # what the dependencies leave on the free inputs, per unit of shift
        d = 0
        for dropped in range(n_held):
            if kept[dropped]:
                continue
            size = row_norms[order[dropped]]
            for k in range(dropped - 1, -1, -1):
                dependency[d, k] = 0.0
                if kept[k]:
                    value = coefficients[dropped, k]
                    for later in range(k + 1, dropped):
                        if kept[later]:
                            value -= coefficients[later, k] * dependency[d, later]
                    dependency[d, k] = value / coefficients[k, k]
                    size += abs(dependency[d, k]) * row_norms[order[k]]
            leftover = max(leftover, coefficients[dropped, dropped])
            for i in range(n):
                coupling[d, i] = b[order[dropped], i]
            for k in range(dropped):
                if kept[k]:
                    along, j = dependency[d, k], order[k]
                    for i in range(n):
                        coupling[d, i] -= along * b[j, i]
            for i in range(n):
                if abs(coupling[d, i]) <= DEPENDENT_ROW * size:
                    coupling[d, i] = 0.0
                elif state[i] < 0:
                    coupling[d, i] = -coupling[d, i]
            d += 1
        for i in range(n):
            if state[i] != 0:
                if n_dropped == 1:
                    coupling[1, i] = 0.0
                room[i] = 0.5 * tolerance - wrong[i]  # half: rounding must not tip it over
        if _smallest_shift(coupling, room, state, shift) and (abs(shift[0]) + abs(shift[1])) * leftover <= tolerance:
            return 0
    worst = tolerance
    leaving[0] = -1
    for i in range(n):
        if state[i] != 0 and wrong[i] > worst and not (coupled and (coupling[0, i] != 0.0 or coupling[1, i] != 0.0)):
            worst, leaving[0] = wrong[i], i
    if leaving[0] >= 0:
        return 1
    for i in range(n):
        if state[i] != 0 and wrong[i] > worst:
            worst, leaving[0] = wrong[i], i
    if leaving[0] < 0:
        return 0
    if n_dropped != 1:
        return 1
    first = leaving[0]
    along = -wrong[first] / coupling[0, first]  # the shift at which its multiplier is 0
    if abs(along) * leftover > tolerance:
        return 1
    worst = tolerance
    leaving[1] = -1
    for i in range(n):
        if state[i] != 0 and i != first and wrong[i] + along * coupling[0, i] > worst:
            worst, leaving[1] = wrong[i] + along * coupling[0, i], i
    return 1 if leaving[1] < 0 else 2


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
    types.int64(
        MATRIX,
        VECTOR,
        INDICES,
        types.int64,
        VECTOR,
        VECTOR,
        VECTOR,
        VECTOR,
        VECTOR,
        VECTOR,
        VECTOR,
        types.int8[::1],
        INDICES,
        types.int64,
        types.float64,
    ),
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
    real = np.empty(m * n + 3 * m * m + 10 * m + 9 * n + 2)
    whole = np.empty(2 * n + 3 * m + 4, dtype=np.int64)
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
    weights = real[used + 7 * m : used + 8 * m]  # row_weights in the order of ``order``
    dependency = real[used + 8 * m : used + 10 * m].reshape((2, m))
    used += 10 * m
    step = real[used : used + n]
    gradient = real[used + n : used + 2 * n]
    x = real[used + 2 * n : used + 3 * n]
    x_lower = real[used + 3 * n : used + 4 * n]
    x_upper = real[used + 4 * n : used + 5 * n]
    wrong = real[used + 5 * n : used + 6 * n]  # of the held inputs' multipliers, by input
    room = real[used + 6 * n : used + 7 * n]
    coupling = real[used + 7 * n : used + 9 * n].reshape((2, n))
    shift = real[used + 9 * n : used + 9 * n + 2]
    free = whole[:n]
    released = whole[n : 2 * n]  # 1: released by the last iteration
    order = whole[2 * n : 2 * n + m]
    columns = whole[2 * n + m : 2 * n + 2 * m]
    level_end = whole[2 * n + 2 * m : 2 * n + 3 * m]  # order[:level_end[k]]: the rows of levels <= k
    leaving = whole[2 * n + 3 * m : 2 * n + 3 * m + 2]  # the inputs to release
    clock = whole[2 * n + 3 * m + 2 :]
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
    n_ordered = 0
    for level in range(n_levels):  # the rows by level, the most important first
        for j in range(m):
            if row_levels[j] == level:
                order[n_ordered] = j
                weights[n_ordered] = row_weights[j]
                n_ordered += 1
        level_end[level] = n_ordered
    n_factored = 0  # rows order[:n_factored] are orthonormalised over the current free inputs
    n_free = 0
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
        if n_factored == 0:
            n_free = 0
            for i in range(n):
                if state[i] == 0:
                    free[n_free] = i
                    n_free += 1
        n_held = 0 if phase == 0 else level_end[phase - 1]
        n_rows = level_end[phase] if phase < n_levels else n_held
        if n_rows > n_factored:
            _orthonormalise(b, row_norms, order, n_factored, n_rows, free, n_free, q, coefficients, kept)
            n_factored = n_rows
        # The step towards the phase's minimiser over the free inputs.
        for c in range(n_free):
            step[c] = 0.0
        if phase < n_levels:
            for a in range(n_held, n_rows):
                residual[a] = errors[order[a]]
            _least_squares_coefficients(
                coefficients, weights, kept, n_held, n_rows, residual, beta, columns, normal, rhs, solution, factor
            )
            for a in range(n_held, n_rows):
                if kept[a]:
                    along = beta[a]
                    for c in range(n_free):
                        step[c] += along * q[a, c]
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
            n_factored = 0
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
            n_factored = 0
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
        n_released = _leaving_input(
            b,
            row_norms,
            order,
            n_held,
            coefficients,
            kept,
            state,
            gradient,
            mu,
            MULTIPLIER_TOLERANCE * largest,
            wrong,
            coupling,
            room,
            dependency,
            shift,
            leaving,
        )
        for k in range(n_released):
            state[leaving[k]] = np.int8(0)
            released[leaving[k]] = 1
            n_factored = 0
        if n_released == 0:
            phase = _next_phase(phase, n_levels)
    for i in range(n):
        w[i] = min(max(x[i] / scale[i], w_lower[i]), w_upper[i])
    progress[0] = phase
    progress[1] = iterations
    return phase
