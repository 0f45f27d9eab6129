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

Active-set step (speed): for a diagonal positive Hessian with equalities (the stage-2
QP of the allocator) each solve first tries :meth:`BoxQP._active_set_step`: starting
from the bounds that were active at the previous solution, it solves the equality
problem with those variables fixed (an m x m Schur system) and moves wrongly fixed or
violating variables between the sets, at most :data:`ACTIVE_SET_ITERATIONS` times. Its
answer is returned only when it satisfies the KKT conditions of the QP to
:data:`SOLVER_TOLERANCE` (stationarity holds by construction; the equalities, the box
and the multiplier signs are checked), which for a strictly convex QP identifies the
unique optimum; otherwise ProxQP solves the problem as above. On a smooth sequence of
targets the active set rarely changes, so most solves need one or two Schur solves
(measured 5-15 us at N = 3-16, against 30-70 us for a warm-started ProxQP solve).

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

#: Largest number of active-set changes the step tries before ProxQP takes over. On the
#: allocator's smooth target paths one or two suffice (measured: >99 % within 3); a
#: step that has not converged by then is usually cycling on a degenerate active set.
ACTIVE_SET_ITERATIONS = 6

#: Active sets whose KKT map (:meth:`BoxQP._kkt_map`, (2n, m + 2n)) is kept; the oldest
#: is dropped first. A smooth target path mostly revisits a few recent ones; at N = 32
#: (n = 128) a map takes 0.5 MB.
KKT_MAP_CACHE_ENTRIES = 16

#: Largest condition number of the Schur matrix A_S H_S^-1 A_S^T the active-set step
#: accepts: beyond it (an active set leaving the equalities nearly dependent) the
#: step's x would be inaccurate at the SOLVER_TOLERANCE scale, and ProxQP solves.
SCHUR_CONDITION_LIMIT = 1e8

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
        self.equality = None if equality is None or equality.shape[0] == 0 else np.ascontiguousarray(equality, dtype=float)
        n_eq = 0 if self.equality is None else self.equality.shape[0]
        self._n_eq = n_eq
        self._max_iterations = max_iterations
        self._retry = retry
        self._qp = self._new_qp()
        self._initialised = False
        self._warm = False
        diagonal = np.diag(self.hessian)
        is_diagonal = not np.any(self.hessian - np.diag(diagonal)) and bool(np.all(diagonal > 0))
        #: H^-1 as a vector when the active-set step applies (diagonal H > 0, equalities), else None.
        self._inverse_diagonal = 1.0 / diagonal if is_diagonal and self.equality is not None else None
        self._diagonal = diagonal
        #: (n,) int8 bounds active at the last solution: -1 lower, +1 upper, 0 free.
        self._active = np.zeros(n, dtype=np.int8)
        self._kkt_maps: dict[bytes, NDArray[np.float64] | None] = {}  # active set -> _kkt_map
        self._sign_limits = np.full(n, SOLVER_TOLERANCE)
        #: how many solves the active-set step answered and how many ProxQP did (diagnostics, bench).
        self.step_solves = 0
        self.proxqp_solves = 0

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
        z = results.z[-self.n_variables:]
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
        if self._inverse_diagonal is not None and rhs is not None:
            stepped = self._active_set_step(linear, rhs, lower, upper)
            if stepped is not None:
                self.step_solves += 1
                return stepped, True
        self.proxqp_solves += 1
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
        if solved:
            self._active = (x >= upper - ACTIVE_BOUND_TOLERANCE).astype(np.int8) - (x <= lower + ACTIVE_BOUND_TOLERANCE)
        return x, solved

    def _active_set_step(
        self, linear: NDArray[np.float64], rhs: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]
    ) -> NDArray[np.float64] | None:
        """The KKT point from the last solution's active set, refined; None if not found.

        With the variables at a bound (F) fixed and the others (S) free, the KKT
        conditions ``H x + g + A^T y + z = 0, A x = b`` give ``x_S = -H_S^-1 (g_S + A_S^T y)``
        with ``(A_S H_S^-1 A_S^T) y = A_F x_F - b - A_S H_S^-1 g_S``. The point is optimal
        when every free variable is inside the box and every fixed one has a multiplier
        of the right sign (``(H x + g + A^T y)_i <= 0`` at an upper bound, ``>= 0`` at a
        lower one), each to :data:`SOLVER_TOLERANCE`, and ``A x = b`` holds to it.
        Otherwise violating free variables are fixed at the bound they cross and wrongly
        signed fixed ones are freed. Each active set's map is :meth:`_kkt_map`.
        """
        n = self.n_variables
        m = rhs.shape[0]
        data = np.concatenate((rhs, linear, lower))  # the last n entries become x_F below
        limits = np.concatenate((upper + SOLVER_TOLERANCE, self._sign_limits))
        floor = lower - SOLVER_TOLERANCE
        state = self._active.copy()
        for _ in range(ACTIVE_SET_ITERATIONS):
            kkt_map = self._kkt_map(state)
            if kkt_map is None:
                return None
            data[m + n:] = np.where(state > 0, upper, lower)  # the fixed values (free entries unused)
            excess = kkt_map @ data - limits  # [x - u, s] - tolerance
            x = excess[:n] + limits[:n]
            shortfall = floor - x
            worst = max(excess.max(), shortfall.max())
            if worst <= 0:
                if np.abs(self.equality @ x - rhs).max() > SOLVER_TOLERANCE:
                    return None
                self._active = state
                return x
            if not np.isfinite(worst):
                return None
            state[excess[:n] > 0] = 1
            state[shortfall > 0] = -1
            state[excess[n:] > 0] = 0
        return None

    def _kkt_map(self, state: NDArray[np.int8]) -> NDArray[np.float64] | None:
        """(2n, m + 2n) matrix M(state) with ``M [b, g, v] = [x, s]`` (cached).

        ``x`` is the KKT point of the active set ``state`` (-1 lower, +1 upper, 0 free)
        with the fixed variables at ``v`` (entries of free ones are ignored);
        ``s_i = state_i (H x + g + A^T y)_i`` is positive exactly where a fixed variable's
        multiplier has the wrong sign. None when ``A_S H_S^-1 A_S^T`` is ill-conditioned.
        """
        key = state.tobytes()
        if key in self._kkt_maps:
            return self._kkt_maps[key]
        a = self.equality
        m, n = a.shape
        free = state == 0
        at_bound = np.diag((~free).astype(float))
        inverse = self._inverse_diagonal * free
        scaled = a * inverse
        schur = scaled @ a.T
        kkt_map = None
        if np.linalg.cond(schur) <= SCHUR_CONDITION_LIMIT:
            fixed = np.hstack((np.zeros((n, m + n)), at_bound))  # x_F, as a map of the data
            residual = np.hstack((-np.eye(m), -scaled, a @ at_bound))  # A_F x_F - b - A_S H_S^-1 g_S
            multiplier = np.linalg.solve(schur, residual)  # y
            gradient = np.hstack((np.zeros((n, m)), np.eye(n), np.zeros((n, n)))) + a.T @ multiplier  # g + A^T y
            x = fixed - inverse[:, None] * gradient
            gradient += self._diagonal[:, None] * x  # H x + g + A^T y
            kkt_map = np.vstack((x, state[:, None] * gradient))
        if len(self._kkt_maps) >= KKT_MAP_CACHE_ENTRIES:
            del self._kkt_maps[next(iter(self._kkt_maps))]
        self._kkt_maps[key] = kkt_map
        return kkt_map
