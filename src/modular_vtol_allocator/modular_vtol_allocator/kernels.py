"""Compiled inner loops of the allocator (numba): the fast path of eqs. 10-11.

At N <= 8 an allocation is a few dozen numpy calls on arrays of 12-32 entries, each
costing ~0.5-1 us of interpreter and dispatch overhead here, more than the arithmetic.
:func:`minimum_norm_allocation` does the whole fast path in one compiled call (measured
at N = 3: 1.6 us against 7 us as numpy calls). The functions are compiled on first use
and cached next to this file (``cache=True``; ~1 s once per machine and version).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

#: Return codes of :func:`minimum_norm_allocation` besides a residual (>= 0).
NOT_IN_BOX = -1.0
NOT_FINITE = -2.0


@njit(cache=True)
def minimum_norm_allocation(  # noqa: PLR0913 - the arrays of one allocation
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
    its norm must stay within ``tolerance`` (``range_gap`` has 0 rows for full row rank). ``full`` (4N) enters holding the fixed inputs' wrenches and leaves
    with w in its ``free`` entries; ``commands`` (4N) gets ``full / gain`` (the caller
    restores the fixed inputs' exact values), ``achieved`` (6) ``B_FA full``.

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
    for c in range(full.shape[0]):
        commands[c] = full[c] / gain[c]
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
