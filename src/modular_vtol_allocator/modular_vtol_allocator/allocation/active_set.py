"""KKT-certified active-set solves of diagonal QPs with equalities and a box (the allocator's fast path).

Problem, for a diagonal ``D > 0``, a point ``p``, rows ``A`` and softness ``c >= 0``
fixed at construction::

    min 1/2 (x - p)^T D (x - p) + sum_{c_i > 0} (a_i x - b_i)^2 / (2 c_i)
    s.t. a_i x = b_i where c_i = 0,   l <= x <= u

The QPs whose answers the allocator returns have this form: stage 2 and the "levels
0..k are met" tests are ``min ||W_u (w - w_pref)||^2`` with the met rows as equalities
(c = 0), and a saturated level's regularised least-squares problem is the same with the
saturated level and the levels below it as soft rows
(:meth:`modular_vtol_allocator.allocation.allocator.Allocator._build_steps`). Only the singular
least-squares QPs of stage 1 (any minimiser will do) are left to ProxQP alone.

:meth:`DiagonalQP.solve` starts from the bounds that were active at the previous
solution. With the variables at a bound (F) fixed and the rest (S) free, the KKT
conditions ``D (x - p) + A^T y + z = 0``, ``A x - C y = b`` (C = diag(c)) give::

    (A_S D_S^-1 A_S^T + C) y = A v - b,   v = [p_S, x_F],   x = v - D_S^-1 A_S^T y

an m x m positive definite system (m <= 6 here). The point is the optimum when every
free variable is inside the box and every fixed one has a multiplier of the right sign
(``(D (x - p) + A^T y)_i <= 0`` at an upper bound, ``>= 0`` at a lower one).

Two phases find the active set. The batch phase (a primal-dual active-set iteration)
fixes every free variable that crosses a bound and frees every wrongly signed one at
once, at most :data:`BATCH_ITERATIONS` times: on a smooth sequence of targets the
active set changes little and this takes one or two solves. When it does not settle
and the caller has a feasible point, the primal phase (the classical primal active-set
method) walks from it, one bound at a time, every iterate feasible.
The face solve and the batch phase are compiled (:mod:`.kernels`); the primal phase,
rarely needed, loops in Python over the compiled face solve.
An answer is returned only when it passes the tests above and ``A x - C y = b`` to
:data:`KKT_TOLERANCE`; stationarity holds by construction for whatever ``y`` the
solve gave, so an ill-conditioned active set can make the step fail but not return a
wrong point. For a strictly convex QP the KKT point is the unique optimum, the same
point ProxQP converges to; a step that certifies none returns None and the caller
solves with ProxQP (:mod:`.box_qp`).

>>> import numpy as np
>>> qp = DiagonalQP(np.ones(2), np.zeros(2), np.array([[1.0, 1.0]]))
>>> x, y = qp.solve(np.array([1.0]), np.zeros(2), np.array([0.3, 1.0]))
>>> x.round(6).tolist(), y.round(6).tolist()
([0.3, 0.7], [-0.7])
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from modular_vtol_allocator.allocation.box_qp import SOLVER_TOLERANCE
from modular_vtol_allocator.allocation.kernels import batch_phase, face_optimum

#: Largest violation of a bound, of a multiplier sign and of the rows a certified answer
#: may have: the ProxQP solves' tolerance, so both paths answer alike.
KKT_TOLERANCE = SOLVER_TOLERANCE

#: Iterations of the batch phase before giving up. On the allocator's smooth target
#: paths of attainable wrenches one or two suffice (measured: 99 % within 3 at N = 16);
#: a batch phase still changing after this is usually cycling (20 gave the same
#: medians and p99 at N = 3-32).
BATCH_ITERATIONS = 6

#: The primal phase accepts a face as consistent to this many times the hard-row
#: residual of its starting point (which the caller computed to its own tolerance).
CONSISTENCY_MARGIN = 10.0

#: Iterations of the primal phase (each adds or frees one bound). From a point with few
#: active bounds to a saturated optimum with most inputs at a bound it would need about
#: one per input (measured at N = 16 with 24: it finished 4 of 153 times): the phase is
#: for finishing what the batch phase nearly found, as at N <= 8.
PRIMAL_ITERATIONS = 8


class DiagonalQP:
    """One diagonal QP structure solved many times, warm-started by its last active set.

    Args:
        diagonal: (n,) the diagonal of D, finite and > 0.
        point: (n,) p, the unconstrained minimiser of the diagonal term.
        rows: (m, n) A; the hard rows (c = 0) must be independent.
        softness: (m,) c >= 0 (default all 0: every row an equality).
    """

    def __init__(
        self,
        diagonal: NDArray[np.float64],
        point: NDArray[np.float64],
        rows: NDArray[np.float64],
        softness: NDArray[np.float64] | None = None,
    ) -> None:
        diagonal = np.asarray(diagonal, dtype=float)
        if not (np.isfinite(diagonal).all() and (diagonal > 0).all()):
            raise ValueError('the diagonal of D must be finite and > 0')
        self._diagonal = diagonal
        self._inverse = 1.0 / diagonal
        self._point = np.asarray(point, dtype=float)
        self._rows = np.ascontiguousarray(rows, dtype=float)
        m = self._rows.shape[0]
        self._softness = np.zeros(m) if softness is None else np.ascontiguousarray(softness, dtype=float)
        self._hard = self._softness == 0
        #: (n,) int8 bounds active at the last certified solution: -1 lower, +1 upper, 0 free.
        self._active = np.zeros(diagonal.shape[0], dtype=np.int8)

    def solve(
        self,
        rhs: NDArray[np.float64],
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
        feasible: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The optimum x (n,) and row multipliers y (m,) for b = ``rhs`` and the box; None if not certified.

        ``feasible``: a point in the box meeting the hard rows, if the caller has one;
        it lets the primal phase finish what the batch phase could not.
        """
        found = self._batch_phase(rhs, lower, upper)
        if found is None and feasible is not None:
            found = self._primal_phase(feasible, rhs, lower, upper)
        return found

    def active_bounds(self) -> int:
        """How many variables were at a bound in the last certified solution."""
        return int(np.count_nonzero(self._active))

    def seed(self, x: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]) -> None:
        """Start the next batch phase from the bounds active at ``x`` (a solution another
        solver found for this problem), instead of from this step's own last success."""
        self._active = (x >= upper - KKT_TOLERANCE).astype(np.int8) - (x <= lower + KKT_TOLERANCE)

    def _face(
        self,
        state: NDArray[np.int8],
        rhs: NDArray[np.float64],
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
        tolerance: float = KKT_TOLERANCE,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
        """(x, y, A^T y): the optimum with the variables of ``state`` fixed at their bounds
        and the rest free (box ignored); None if the rows cannot hold to ``tolerance`` with
        them fixed (:func:`.kernels.face_optimum`)."""
        n, m = self._diagonal.shape[0], self._rows.shape[0]
        x, y, pull = np.empty(n), np.empty(m), np.empty(n)
        if not face_optimum(
            state,
            self._point,
            self._inverse,
            self._rows,
            self._softness,
            rhs,
            lower,
            upper,
            KKT_TOLERANCE,
            tolerance,
            x,
            y,
            pull,
        ):
            return None
        return x, y, pull

    def _wrong_signs(
        self, state: NDArray[np.int8], x: NDArray[np.float64], pull: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """> 0 where a fixed variable's multiplier has the wrong sign (0 on free ones)."""
        return state * (self._diagonal * (x - self._point) + pull)

    def _batch_phase(
        self, rhs: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """From the last active set, move every violating variable at once (a primal-dual
        active-set iteration, :func:`.kernels.batch_phase`)."""
        state = self._active.copy()
        x, y = np.empty(self._diagonal.shape[0]), np.empty(self._rows.shape[0])
        if not batch_phase(
            state,
            self._point,
            self._diagonal,
            self._inverse,
            self._rows,
            self._softness,
            rhs,
            lower,
            upper,
            KKT_TOLERANCE,
            BATCH_ITERATIONS,
            x,
            y,
        ):
            return None
        return self._accept(state, x, y)

    def _primal_phase(
        self,
        feasible: NDArray[np.float64],
        rhs: NDArray[np.float64],
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The primal active-set method from a feasible point: step towards the face's
        optimum until a bound blocks (then fix it) or the optimum is reached (then free the
        most wrongly signed fixed variable, if any). Every iterate stays feasible."""
        x = np.clip(feasible, lower, upper)
        state = (x >= upper - KKT_TOLERANCE).astype(np.int8) - (x <= lower + KKT_TOLERANCE)
        x = np.where(state > 0, upper, np.where(state < 0, lower, x))
        # A face that leaves the hard rows dependent is consistent in exact arithmetic
        # (x lies on it); numerically only to about how well x meets them.
        hard = self._hard
        tolerance = max(
            KKT_TOLERANCE, CONSISTENCY_MARGIN * float(np.abs(self._rows[hard] @ x - rhs[hard]).max(initial=0.0))
        )
        for _ in range(PRIMAL_ITERATIONS):
            face = self._face(state, rhs, lower, upper, tolerance)
            if face is None:
                return None
            target, y, pull = face
            step = target - x
            with np.errstate(divide='ignore', invalid='ignore'):
                room = np.where(step > 0, (upper - x) / step, np.where(step < 0, (lower - x) / step, np.inf))
            blocking = int(np.argmin(room))
            if room[blocking] < 1.0 and abs(step[blocking]) > KKT_TOLERANCE:
                x = x + room[blocking] * step
                state[blocking] = 1 if step[blocking] > 0 else -1
                x[blocking] = upper[blocking] if step[blocking] > 0 else lower[blocking]
                continue
            x = target
            wrong_sign = self._wrong_signs(state, x, pull)
            worst = int(np.argmax(wrong_sign))
            if wrong_sign[worst] <= KKT_TOLERANCE:
                if not np.isfinite(x).all() or max((x - upper).max(), (lower - x).max()) > KKT_TOLERANCE:
                    return None
                return self._accept(state, x, y)
            state[worst] = 0
        return None

    def _accept(
        self, state: NDArray[np.int8], x: NDArray[np.float64], y: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        self._active = state
        return x, y
