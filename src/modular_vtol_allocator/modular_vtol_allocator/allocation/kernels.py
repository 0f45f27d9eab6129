"""Compiled inner loops of the allocator (numba) besides the cascade of :mod:`.active_set`.

At N <= 8 an allocation is a few dozen numpy calls on arrays of 12-32 entries, each
costing ~0.5-1 us of interpreter and dispatch overhead here, more than the arithmetic.
An allocation is at most two compiled calls: the fast path
(:func:`minimum_norm_allocation`, measured at N = 3: 2.5 us per allocation against 7 us
as numpy calls), then, if its answer leaves the box, :func:`cascade_allocation`: the
pull-in of far targets (:func:`pull_in`), the cascade of :mod:`.active_set` and the
writing of the answer (:func:`write_answer`). One call there instead of four saves
about 1 us of dispatch and interpreter work (N = 3); one call for both routes cost the
fast path 1-2 us more (its arguments are few, the merged call's many).

They are compiled when this module is imported (explicit signatures) and cached next
to it (``cache=True``): a few seconds once per machine and version, then ~0.1 s.
``scripts/setup-venv`` imports the allocator once so that no node pays the compilation
on start.
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from modular_vtol_allocator.allocation.active_set import solve_cascade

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


@njit(
    'float64(float64[:], int64[:], float64[:], float64[:, :], float64[:], int64[:], float64[:], float64[:, :],'
    ' float64[:])',
    cache=True,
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
    (4N; the fixed entries hold the fixed inputs' wrenches), the inputs ``full / gain``
    into ``commands`` (N, 4, eq. 3) and ``B_FA full`` into ``achieved`` (6); returns the
    residual ``||target - achieved||`` over the assigned ``rows`` (the largest float if
    it would overflow)."""
    for i in range(free.shape[0]):
        full[free[i]] = w[i]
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
    return write_answer(w, free, gain, effectiveness, target, rows, full, commands, achieved)


@njit('void(float64[:], float64[:], float64, int64[:], int64)', cache=True)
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


@njit('boolean(float64[:])', cache=True)
def all_finite(values: NDArray[np.float64]) -> bool:
    """Whether every entry is finite (neither NaN nor +-Inf); 0.2 us, np.isfinite(x).all() 1 us."""
    for value in values:
        if not math.isfinite(value):
            return False
    return True


@njit(
    'float64(float64[:], int64[:], float64[:], float64[:], int64[:], float64[:], float64[:, :], float64[:], float64,'
    ' float64[:], float64[:, :], float64[:], int64[:], int64, float64[:], float64[:], float64[:], int64, float64,'
    ' float64[:], float64[:, :], float64[:], float64[:], int64[:])',
    cache=True,
)
def cascade_allocation(
    target: NDArray[np.float64],
    rows: NDArray[np.int64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    free: NDArray[np.int64],
    gain: NDArray[np.float64],
    effectiveness: NDArray[np.float64],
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
    """Steps 3-4 of the allocator's docstring in one compiled call, for a finite target
    whose fast-path answer left the box.

    The assigned components of ``target`` (``rows``), pulled in (:func:`pull_in`:
    ``centre``, ``reach``) and minus the fixed inputs' wrench, go into ``free_target``;
    the cascade (:func:`.active_set.solve_cascade`: ``cascade_b`` .. ``deadline``)
    solves it, warm-started from the free entries of ``previous`` (4N, the last
    answer). ``full`` enters holding the fixed inputs' wrenches; it, ``commands`` and
    ``achieved`` get the answer (:func:`write_answer`), ``progress`` (2,) [phase
    reached, iterations].

    Returns the residual, or SOLVE_FAILED (the cascade's point is not finite; nothing
    written but ``free_target`` and ``progress``).
    """
    m = rows.shape[0]
    for k in range(m):
        free_target[k] = target[rows[k]]
    pull_in(free_target, centre, reach, row_levels, n_levels)
    for k in range(m):
        free_target[k] -= fixed_wrench[k]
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
