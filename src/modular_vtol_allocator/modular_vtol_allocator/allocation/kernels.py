"""Compiled inner loops of the allocator (numba) besides the cascade of :mod:`.active_set`.

At N <= 8 an allocation is a few dozen numpy calls on arrays of 12-32 entries, each
costing ~0.5-1 us of interpreter and dispatch overhead here, more than the arithmetic.
An allocation is one compiled call, two at most: the fast path
(:func:`minimum_norm_allocation`, measured at N = 3: 2.5 us per allocation against 7 us
as numpy calls), or :func:`cascade_allocation`: the fast path again, then, if its answer
leaves the box, the pull-in of far targets (:func:`pull_in`), the cascade of
:mod:`.active_set` and the writing of the answer (:func:`write_answer`). The allocator
calls the first while its answers stay inside the box and the second after an answer
of the cascade (both after a fast path's answer leaves the box): each array argument
costs ~50 ns to pass, so the fast path alone is the cheaper call (15 arguments against
29: 1.0 against 1.8 us at N = 3), and one call instead of two saves ~1 us per
allocation on a saturated sequence of targets.

They are compiled when this module is imported (explicit signatures) and cached next
to it (``cache=True``): a few seconds once per machine and version, then ~0.1 s.
``scripts/setup-venv`` imports the allocator once so that no node pays the compilation
on start. numba keys the cache on this file only: :func:`cascade_allocation` compiled
in :func:`.active_set.solve_cascade`, so after a change to ``active_set.py`` delete
``__pycache__/kernels.*.nb[ic]`` beside them, or the old cascade stays in use.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np
from numba import njit, types
from numpy.typing import NDArray

from modular_vtol_allocator.allocation.active_set import FINISHED, INDICES, MATRIX, VECTOR, solve_cascade

#: Below this largest entry (N, N m) the squares of a 6-vector cannot overflow (sqrt of
#: the largest float over 6, rounded down): the residual is then summed directly.
SQUARE_OVERFLOW = 1e150
LARGEST_FLOAT = sys.float_info.max

#: Return codes of :func:`minimum_norm_allocation` and :func:`cascade_allocation` besides
#: a residual (>= 0): the fast path's answer is outside the box; the target is not
#: finite; the cascade returned a non-finite point.
NOT_IN_BOX = -1.0
NOT_FINITE = -2.0
SOLVE_FAILED = -3.0


#: numba options of a kernel on the control path that allocates nothing: compiled
#: without numba's runtime (NRT), so no array it touches is reference counted. Each
#: view or array argument otherwise costs an atomic increment and decrement (a locked
#: instruction each); in the batched closed loop those were a third of its time.
#: numba then refuses, at compile time, any allocation in the kernel and in what it inlines.
ALLOCATION_FREE: dict[str, Any] = {'_nrt': False}


@njit(
    types.float64(VECTOR, VECTOR, MATRIX, VECTOR, INDICES, MATRIX, VECTOR),
    cache=True,
    **ALLOCATION_FREE,
    inline='always',
)
def write_outputs(
    full: NDArray[np.float64],
    gain: NDArray[np.float64],
    effectiveness: NDArray[np.float64],
    target: NDArray[np.float64],
    rows: NDArray[np.int64],
    commands: NDArray[np.float64],
    achieved: NDArray[np.float64],
) -> float:
    """From the inputs' wrenches ``full`` (4N): the inputs ``full / gain`` into
    ``commands`` (N, 4, eq. 3) and ``B_FA full`` into ``achieved`` (6); returns the
    residual ``||target - achieved||`` over the assigned ``rows`` (the largest float if
    it would overflow)."""
    per_module = commands.shape[1]
    for c in range(full.shape[0]):
        commands[c // per_module, c % per_module] = full[c] / gain[c]
    for r in range(achieved.shape[0]):
        total = 0.0
        for c in range(full.shape[0]):
            total += effectiveness[r, c] * full[c]
        achieved[r] = total
    largest = 0.0
    for k in range(rows.shape[0]):
        largest = max(largest, abs(target[rows[k]] - achieved[rows[k]]))
    scale = 1.0 if largest < SQUARE_OVERFLOW else largest
    squared = 0.0
    for k in range(rows.shape[0]):
        error = (target[rows[k]] - achieved[rows[k]]) / scale
        squared += error * error
    return min(scale * math.sqrt(squared), LARGEST_FLOAT)


@njit(
    types.float64(VECTOR, INDICES, VECTOR, MATRIX, VECTOR, INDICES, VECTOR, MATRIX, VECTOR),
    cache=True,
    **ALLOCATION_FREE,
    inline='always',
)
def write_answer(
    w: NDArray[np.float64],
    free: NDArray[np.int64],
    gain: NDArray[np.float64],
    effectiveness: NDArray[np.float64],
    target: NDArray[np.float64],
    rows: NDArray[np.int64],
    full: NDArray[np.float64],
    commands: NDArray[np.float64],
    achieved: NDArray[np.float64],
) -> float:
    """Write the free inputs' wrenches ``w`` into their ``free`` entries of ``full``
    (4N; the fixed entries hold the fixed inputs' wrenches), then :func:`write_outputs`."""
    for i in range(free.shape[0]):
        full[free[i]] = w[i]
    return write_outputs(full, gain, effectiveness, target, rows, commands, achieved)


@njit(
    types.float64(
        VECTOR, INDICES, VECTOR, MATRIX, MATRIX, VECTOR, VECTOR, VECTOR, INDICES, VECTOR, MATRIX, types.float64,
        VECTOR, MATRIX, VECTOR,
    ),
    cache=True,
    **ALLOCATION_FREE,
    inline='always',
)  # fmt: skip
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

    Returns the residual ``||t - achieved[rows]||``, or NOT_IN_BOX (``full``'s free
    entries then hold part of an answer outside the box: every caller writes them all
    before it reads them), or NOT_FINITE when the target has NaN or Inf (nothing written).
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
    for i in range(free.shape[0]):  # written straight into full: the kernel allocates nothing
        value = w0[i]
        for k in range(m):
            value += pinv[i, k] * target[rows[k]]
        if not (lower[i] <= value <= upper[i]):  # also rejects NaN
            return NOT_IN_BOX
        full[free[i]] = value
    return write_outputs(full, gain, effectiveness, target, rows, commands, achieved)


@njit(types.void(VECTOR, VECTOR, types.float64, INDICES, types.int64), cache=True)
def pull_in(
    t: NDArray[np.float64],
    centre: NDArray[np.float64],
    reach: float,
    row_levels: NDArray[np.int64],
    n_levels: int,
) -> None:
    """Pull a target far outside the attainable set in, in place: each priority level
    whose largest component of ``t - centre`` exceeds ``reach`` is scaled about
    ``centre``, along its own direction, until that component equals ``reach`` (level by
    level, so a huge force never hides a small torque request of a more important level).
    Divides before multiplying: nothing overflows at any finite magnitude."""
    for level in range(n_levels):
        largest = 0.0
        for k in range(t.shape[0]):
            if row_levels[k] == level:
                largest = max(largest, abs(t[k] - centre[k]))
        if largest > reach:
            for k in range(t.shape[0]):
                if row_levels[k] == level:
                    t[k] = centre[k] + (t[k] - centre[k]) / largest * reach


def entry_point(kernel: Any) -> Any:
    """The compiled function of a kernel with one explicit signature, to call without
    numba's type dispatch: about 30 % less call overhead (0.3 us of the fast path's
    1.3 us at N = 3). An argument of another type still raises TypeError."""
    return kernel.overloads[kernel.signatures[0]].entry_point


@njit(types.boolean(VECTOR), cache=True)
def all_finite(values: NDArray[np.float64]) -> bool:
    """Whether every entry is finite (neither NaN nor +-Inf); 0.2 us, np.isfinite(x).all() 1 us."""
    for value in values:
        if not math.isfinite(value):
            return False
    return True


@njit(
    types.float64(
        VECTOR, INDICES, VECTOR, MATRIX, MATRIX, VECTOR, VECTOR, VECTOR, INDICES, VECTOR, MATRIX, types.float64,
        VECTOR, types.float64, VECTOR, MATRIX, VECTOR, INDICES, types.int64, VECTOR, VECTOR, VECTOR, types.int64,
        types.float64, VECTOR, MATRIX, VECTOR, VECTOR, INDICES,
    ),
    cache=True,
)  # fmt: skip
def cascade_allocation(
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
    centre: NDArray[np.float64],
    reach: float,
    fixed_wrench: NDArray[np.float64],
    cascade_b: NDArray[np.float64],
    row_weights: NDArray[np.float64],
    row_levels: NDArray[np.int64],
    n_levels: int,
    preferred: NDArray[np.float64],
    scale: NDArray[np.float64],
    previous: NDArray[np.float64],
    max_iterations: int,
    deadline: float,
    full: NDArray[np.float64],
    commands: NDArray[np.float64],
    achieved: NDArray[np.float64],
    free_target: NDArray[np.float64],
    progress: NDArray[np.int64],
) -> float:
    """Steps 2-4 of the allocator's docstring in one compiled call: the fast path
    (:func:`minimum_norm_allocation`, its arguments first), then, if its answer leaves
    the box, the cascade.

    The assigned components of ``target`` (``rows``), pulled in (:func:`pull_in`:
    ``centre``, ``reach``) and minus the fixed inputs' wrench, go into ``free_target``;
    the cascade (:func:`.active_set.solve_cascade`: ``cascade_b`` .. ``deadline``)
    solves it, warm-started from the free entries of ``previous`` (4N, the last
    answer). ``full`` enters holding the fixed inputs' wrenches; it, ``commands`` and
    ``achieved`` get the answer (:func:`write_answer`), ``progress`` (2,) [phase
    reached, iterations]: [FINISHED, 0] for the fast path's answer.

    Returns the residual, NOT_FINITE (the target has NaN or Inf; nothing written), or
    SOLVE_FAILED (the cascade's point is not finite; nothing written but
    ``free_target`` and ``progress``).
    """
    m = rows.shape[0]
    for k in range(m):
        free_target[k] = target[rows[k]]
    pull_in(free_target, centre, reach, row_levels, n_levels)
    for k in range(m):
        free_target[k] -= fixed_wrench[k]
    progress[0] = FINISHED
    progress[1] = 0
    residual = minimum_norm_allocation(
        target, rows, w0, pinv, range_gap, r0, lower, upper, free, gain, effectiveness, tolerance, full, commands,
        achieved,
    )  # fmt: skip
    if residual != NOT_IN_BOX:
        return residual
    n_free = free.shape[0]
    start = np.empty(n_free)
    for i in range(n_free):
        start[i] = previous[free[i]]
    w = np.empty(n_free)
    state = np.empty(n_free, dtype=np.int8)
    solve_cascade(
        cascade_b,
        row_weights,
        row_levels,
        n_levels,
        free_target,
        lower,
        upper,
        preferred,
        scale,
        start,
        w,
        state,
        progress,
        max_iterations,
        deadline,
    )
    if not all_finite(w):
        return SOLVE_FAILED
    return write_answer(w, free, gain, effectiveness, target, rows, full, commands, achieved)
