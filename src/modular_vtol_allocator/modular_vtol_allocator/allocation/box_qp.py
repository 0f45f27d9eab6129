"""A dense, box-constrained QP with a fixed Hessian, set up once and warm-started (proxsuite).

Solves ``min 1/2 x^T H x + g^T x  s.t.  A x = b,  l_box <= x <= u_box`` with
proxsuite's dense ProxQP. ``H`` and ``A`` are fixed at construction; every
:meth:`BoxQP.solve` changes only ``g``, ``b`` and the box, and starts from the
previous solution when that one was solved.

Accuracy settings (the measured pitfall): with proxsuite's defaults (``eps_abs =
1e-5``, no duality-gap check) and a warm start, ProxQP reported ``PROXQP_SOLVED`` for
points off by up to 4e-2 in x (and up to 1.0 on a least-squares form), because its
stopping test looks only at scaled primal and dual residuals. Here the residuals are
absolute (``eps_rel = 0``) at :data:`SOLVER_TOLERANCE` and the duality gap is checked
as well, which makes the tests against quadprog/daqp agree to 1e-7 or better.

Two more proxsuite 0.8 behaviours handled here:

- Setting ``initial_guess = WARM_START_WITH_PREVIOUS_RESULT`` before the first solve
  crashes the interpreter (segmentation fault; no previous result exists). The first
  solve runs with ``NO_INITIAL_GUESS``; the warm start is set explicitly afterwards.
- A reused solver can stall (measured: a few in a hundred allocations hit the
  iteration cap, warm or cold) on problems a freshly initialised one solves in ten
  iterations: ``update()`` keeps the penalty parameters (mu) and the multipliers of
  earlier solves. A solve that does not finish is repeated once with a new solver
  object, and the solve after an unfinished one starts cold.

Speed: the allocator first tries the KKT-certified active-set step of
:mod:`.active_set` on every QP it can write with a diagonal Hessian; ProxQP solves
what that step cannot certify.

>>> import numpy as np
>>> qp = BoxQP(hessian=np.eye(2), equality=np.array([[1.0, 1.0]]))
>>> x, solved = qp.solve(np.zeros(2), np.array([1.0]), np.zeros(2), np.array([0.3, 1.0]))
>>> solved, x.round(6).tolist()
(True, [0.3, 0.7])
"""

from __future__ import annotations

import numpy as np
import proxsuite
from numpy.typing import NDArray

#: Absolute primal/dual residual and duality-gap tolerance of every solve. Wrench
#: entries are O(1-100) N and N m, so 1e-9 leaves three orders of magnitude below the
#: 1e-6 exactness bound of the allocator while staying well above round-off (1e-13).
SOLVER_TOLERANCE = 1e-9

#: Iteration cap. Feasible allocation QPs converge in a few to a few tens of
#: iterations; the cap bounds the time of a degenerate or infeasible problem (the
#: caller then checks the answer itself, it does not trust the status).
MAX_ITERATIONS = 100

#: Infeasibility certificates are accepted only below this. Every QP the allocator
#: builds is feasible by construction (the previous stage's point satisfies it), and
#: with the default 1e-4 ProxQP declared PROXQP_PRIMAL_INFEASIBLE after 1-3 warm-started
#: iterations on such problems (measured: 8 of 400 attainable wrenches at N = 3).
INFEASIBILITY_TOLERANCE = 1e-14

#: A box multiplier larger than this (same units as g) must belong to an active bound;
#: 100 x the solver tolerance, far below the multipliers of real active bounds (>1e-3).
MULTIPLIER_SIGN_TOLERANCE = 1e-7

#: A variable within this of a bound counts as at the bound when checking multipliers.
ACTIVE_BOUND_TOLERANCE = 1e-7

#: Inner (semi-smooth Newton) iterations per outer iteration. ProxQP's default 1500
#: let one ill-conditioned solve run for 2 s (measured, N = 16); converged solves use
#: 1-3 per outer iteration.
MAX_INNER_ITERATIONS = 20

_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
_WARM = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
_COLD = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS


class BoxQP:
    """One QP structure (n variables, n_eq equalities, a box on x) solved many times.

    Args:
        hessian: (n, n) symmetric positive semi-definite H.
        equality: (n_eq, n) A, or None for no equality constraints.
        max_iterations: ProxQP's iteration cap.
        retry: repeat an unfinished solve once with a fresh solver object.
    """

    def __init__(
        self,
        hessian: NDArray[np.float64],
        equality: NDArray[np.float64] | None = None,
        *,
        max_iterations: int = MAX_ITERATIONS,
        retry: bool = True,
    ) -> None:
        self.hessian = np.ascontiguousarray(hessian, dtype=float)
        n = self.hessian.shape[0]
        self.n_variables = n
        self.equality = (
            None if equality is None or equality.shape[0] == 0 else np.ascontiguousarray(equality, dtype=float)
        )
        n_eq = 0 if self.equality is None else self.equality.shape[0]
        self._n_eq = n_eq
        self._max_iterations = max_iterations
        self._retry = retry
        self._qp = self._new_qp()
        self._initialised = False
        self._warm = False

    def _new_qp(self) -> proxsuite.proxqp.dense.QP:
        qp = proxsuite.proxqp.dense.QP(self.n_variables, self._n_eq, 0, True)
        settings = qp.settings
        settings.eps_abs = SOLVER_TOLERANCE
        settings.eps_rel = 0.0
        settings.check_duality_gap = True
        settings.eps_duality_gap_abs = SOLVER_TOLERANCE
        settings.eps_duality_gap_rel = 0.0
        settings.max_iter = self._max_iterations
        settings.max_iter_in = MAX_INNER_ITERATIONS
        settings.eps_primal_inf = INFEASIBILITY_TOLERANCE
        settings.eps_dual_inf = INFEASIBILITY_TOLERANCE
        settings.verbose = False
        settings.initial_guess = _COLD
        return qp

    def _optimal(self, lower: NDArray[np.float64], upper: NDArray[np.float64]) -> bool:
        """ProxQP says solved and the box multipliers have the right signs.

        ProxQP's test (residuals, duality gap) does not check the signs: warm-started, it
        reported PROXQP_SOLVED with a negative multiplier on an upper bound (measured:
        1 in 300 random QPs, x off by 4e-3).
        """
        results = self._qp.results
        if results.info.status != _SOLVED:
            return False
        z = results.z[-self.n_variables :]
        x = results.x
        pushes_up = (z > MULTIPLIER_SIGN_TOLERANCE) & (x < upper - ACTIVE_BOUND_TOLERANCE)
        pushes_down = (z < -MULTIPLIER_SIGN_TOLERANCE) & (x > lower + ACTIVE_BOUND_TOLERANCE)
        return not bool(np.any(pushes_up | pushes_down))

    def solve(
        self,
        linear: NDArray[np.float64],
        rhs: NDArray[np.float64] | None,
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], bool]:
        """Solve with linear term g (n,), equality right-hand side b (n_eq,) and box bounds (n,).

        Returns:
            (x (n,), solved): the solution, and whether ProxQP reported it solved to
            :data:`SOLVER_TOLERANCE` with consistent multiplier signs. x is always a finite copy (zeros if ProxQP
            returned anything else); the caller clips it and checks what it achieves.
        """
        qp = self._qp
        b = rhs if self.equality is not None else None
        if not self._initialised:
            qp.init(self.hessian, linear, self.equality, b, None, None, None, lower, upper)
            self._initialised = True
        else:
            qp.settings.initial_guess = _WARM if self._warm else _COLD
            qp.update(g=linear, b=b, l_box=lower, u_box=upper, update_preconditioner=False)
        qp.solve()
        solved = self._optimal(lower, upper)
        if not solved and self._retry:
            # A fresh solver: update() keeps the penalty parameters of earlier solves.
            qp = self._qp = self._new_qp()
            qp.init(self.hessian, linear, self.equality, b, None, None, None, lower, upper)
            qp.solve()
            solved = self._optimal(lower, upper)
        self._warm = solved
        x = np.array(qp.results.x, dtype=float)
        if not np.all(np.isfinite(x)):
            return np.zeros(self.n_variables), False
        return x, solved
