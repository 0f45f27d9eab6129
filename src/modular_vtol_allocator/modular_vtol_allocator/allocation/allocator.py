"""Constrained control allocation FA-CCAP (eq. 10) and VT-CCAP (eq. 11) with proxsuite.

Given a target body wrench ``w* = [fx, fy, fz, tx, ty, tz]`` (FRD, N and N m), find
stacked module wrenches ``w_bar`` in the box Omega_w_bar (eq. 6) with
``B w_bar = w*`` on the assigned components (B = B_FA, eq. 10, or B_VT, eq. 11).

The answer is defined in two stages:

1. **What is achieved.** The priority levels of :mod:`.priorities` (default torques,
   then lateral force, then thrust) are met in order: level k minimises
   ``||W_v,k (B_k w_bar - w*_k)||^2`` over the box while keeping the levels before it
   exactly (as equality constraints). If ``w*`` is attainable, every level reaches
   zero error and the status is ``exact``; otherwise it is ``saturated``. The first
   level that cannot be met is minimised with the levels below it weighted by
   :data:`LOWER_LEVEL_WEIGHT` and the preferred input by :data:`PREFERENCE_WEIGHT`
   (a regularised QP: its error exceeds the level's optimum by at most what those
   small terms gain), so a shortfall goes where the priorities put it.
2. **How it is achieved.** For an attainable target, among all ``w_bar`` in the box
   with ``B w_bar = w*``, the one closest to the preferred input (hover by default) in
   the weighted norm ``||W_u (u - u_pref)||`` (QCAT's ``Wu``, per unit of the inputs u).

Solution path, cheapest first:

- fast path: the weighted minimum-norm solution about the preferred input (a weighted
  pseudo-inverse, rank-aware, precomputed as ``w = w_0 + P t`` once per weights,
  preferred input and failure set). If it is inside the box and meets ``w*`` it is the
  answer of both stages (the box is inactive); ``at_limit`` is then computed only
  when read. It runs as one compiled call (:func:`.kernels.minimum_norm_allocation`).
  While the box stays active (the last answer was exact with inputs at a bound) the
  active-set step below is tried before it.
- the KKT-certified active-set step of :mod:`.active_set` on stage 2 written as a
  diagonal QP (``min ||W_u (w - w_pref)||^2``, ``B w = t``, box), warm-started from the
  last active set: an answer is returned only with its optimality conditions checked.
- for a target a support-function certificate proves unattainable (or when stage 2
  fails), the same step on the priority level that saturated last time, returned only
  with a certificate, built from the step's multipliers, that this level cannot be met
  while the levels before it are: a smooth path along the boundary costs one step.
- otherwise ProxQP (dense, set up once per structure, warm-started; :mod:`.box_qp`,
  which also lists the proxsuite pitfalls handled): stage 2 directly, then one
  weighted least-squares QP over the box that decides attainability, then the priority
  levels (each "levels 0..k met" test and each saturated level tries the step first,
  with the previous levels' answer as a feasible start).

Before any of the solvers, a target far outside the attainable set (beyond
:data:`FAR_TARGET_FACTOR` times its reach) is pulled in along each priority level's own
direction, which leaves the answer as it is and keeps every solve finite; if a solver
still raises or returns a non-finite point, the clipped minimum-norm solution is
returned, flagged by ``method`` = :data:`FALLBACK_METHOD`. So :meth:`Allocator.allocate`
never raises on finite input and never returns a non-finite command.

Every answer is clipped to the box and each stage's answer is checked against the
previous one (:data:`STAGE_CONSISTENCY_TOLERANCE`); a stage that fails keeps the earlier
answer. The step and ProxQP solve the same strictly convex problems, so either gives
the same optimum (tested against quadprog).

Module inputs: ``u_i = K(T_hov)^-1 w_i = [T, alpha_x, alpha_y, alpha_z]`` (eq. 3).

Call sequence::

    >>> import numpy as np
    >>> from modular_vtol_model.model.module import ModuleParams
    >>> from modular_vtol_model.model.vehicle import Vehicle
    >>> m = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.204, k_lift_yaw=0.082)
    >>> triangle = Vehicle.from_formation(m, psi=[0, -2 * np.pi / 3, 2 * np.pi / 3], r=[0.7] * 3, h=[0] * 3)
    >>> alloc = Allocator(triangle, mode='fa')
    >>> hover = triangle.hover_wrench()                    # [0, 0, -M g, 0, 0, 0]
    >>> res = alloc.allocate(hover + [0.1, 0.0, 0.0, 0.0, 0.05, 0.0])
    >>> str(res.status), bool(res.residual <= EXACT_TOLERANCE), res.commands.shape
    ('exact', True, (3, 4))
    >>> res = alloc.allocate(hover + [0.0, 0.0, -20.0, 0.0, 0.0, 0.0])   # far beyond T_bar
    >>> str(res.status), round(float(res.commands[0, 0] - triangle.hover_thrust), 6)
    ('saturated', 1.2)

Failures: :meth:`Allocator.set_failed_modules` fixes every input of the given
modules, :meth:`Allocator.set_stuck_actuator` one input; the fixed inputs' wrench is
subtracted from the target and the other inputs are allocated, so ``status`` of the
next allocation says whether the target is still attainable.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from modular_vtol_allocator.allocation.active_set import DiagonalQP
from modular_vtol_allocator.allocation.box_qp import BoxQP
from modular_vtol_allocator.allocation.kernels import (
    NOT_FINITE,
    NOT_IN_BOX,
    all_finite,
    beyond_reach,
    minimum_norm_allocation,
)
from modular_vtol_allocator.allocation.priorities import (
    ALLOCATED_COMPONENTS,
    COMPONENT_NAMES,
    AllocationMode,
    levels_for,
    parse_mode,
)
from modular_vtol_allocator.allocation.rate_limits import RateLimits, limited_box
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.effectiveness import RANK_RELATIVE_TOLERANCE
from modular_vtol_model.model.module import stacked_gain
from modular_vtol_model.model.validation import finite_array, finite_number
from modular_vtol_model.model.vehicle import Vehicle

#: Largest residual ||w* - B w_bar|| (N, N m, 2-norm over the assigned components) of
#: an ``exact`` allocation: the requirement "B w = w* within 1e-6". The QPs solve to
#: 1e-9 (box_qp.SOLVER_TOLERANCE), so an attainable target lands far below it and an
#: unattainable one is reported saturated once it is more than 1e-6 outside.
EXACT_TOLERANCE = 1e-6

#: A wrench component within this distance (N or N m) of a bound counts as at its limit
#: in :attr:`AllocationResult.at_limit`; a hundred times the solver tolerance.
ACTIVE_LIMIT_TOLERANCE = 1e-7

#: A later stage must reproduce what earlier stages achieved within this (N, N m, 2-norm),
#: else its answer is discarded for the earlier one: 100 x the solver tolerance, which
#: covers clipping a solution that leaves the box by up to 1e-9 per entry for N <= 32.
STAGE_CONSISTENCY_TOLERANCE = 1e-7

#: Once a priority level cannot be met, the levels below it enter its least-squares
#: problem with this relative weight and the preferred input with PREFERENCE_WEIGHT
#: (both relative to W_v^2, W_u^2). The saturated level's squared error then exceeds
#: its optimum by at most what these terms gain (tested). Measured: with 1e-3 the
#: level drifted by up to 2e-2 N m when the lower levels' errors were large; with
#: PREFERENCE_WEIGHT below 1e-6 ProxQP often stalled at N = 16 (ill-conditioned).
LOWER_LEVEL_WEIGHT = 1e-6
PREFERENCE_WEIGHT = 1e-6

#: Below this largest entry (N, N m) the squares of a 6-vector cannot overflow (sqrt of
#: the largest float over 6, rounded down): the residual is then summed directly.
SQUARE_OVERFLOW = 1e150

#: Iteration cap of the direct stage-2 attempt: attainable targets converge in 3-15
#: iterations (measured at N = 3-16); beyond this the full two-stage path takes over.
DIRECT_ATTEMPT_ITERATIONS = 25

#: Targets far outside the attainable set are pulled in before the solvers see them
#: (:meth:`Allocator._pulled_in`): a priority level with a component farther than this
#: many times the reach (the largest deviation of any one wrench component the box
#: allows about the box centre) from the centre is scaled, along its own direction, until
#: its largest component is that far. Without it a target near the largest float
#: overflowed the active-set step and ProxQP (LinAlgError, or silently wrong answers and
#: 20-200 ms solves beyond ~1e50 N). Inside this bound nothing changes; beyond it the
#: answer is the one the unscaled problem settles on: a saturated level's least-squares
#: answer moves with the magnitude only until the target's direction picks its face of
#: the attainable set (measured, 200 random torque directions on planar3 and stacked2
#: against lsq_linear: 5 % still moved between 30 and 1000 times the reach, none between
#: 300 and 1000 times).
FAR_TARGET_FACTOR = 1e3

#: :attr:`AllocationResult.method` of the last-resort answer: every solver failed or
#: returned a non-finite point, so the weighted minimum-norm solution clipped to the box
#: is returned instead (finite and in the box; its status follows its residual).
FALLBACK_METHOD = 'fallback'

#: Names of a module's four inputs, in the order of ``u`` and of ``module_commands``.
ACTUATOR_NAMES = ('thrust', 'vane_x', 'vane_y', 'vane_z')
ACTUATORS_PER_MODULE = 4


class AllocationStatus(StrEnum):
    """Outcome of one allocation."""

    #: The target is attainable and met within :data:`EXACT_TOLERANCE`.
    EXACT = 'exact'
    #: The target is not attainable; the box holds and the shortfall follows the priorities.
    SATURATED = 'saturated'


@dataclass(eq=False, slots=True)
class AllocationResult:
    """One allocation.

    Attributes:
        status: ``'exact'`` or ``'saturated'`` (:class:`AllocationStatus`, a str).
        commands: (N, 4) module inputs ``[T (N), alpha_x, alpha_y, alpha_z (rad)]``.
        module_wrenches: (4N,) w_bar, each ``[T, Fx, Fy, tau_z]`` in its module frame (N, N m).
        achieved_wrench: (6,) ``B_FA w_bar``, body FRD ``[fx, fy, fz, tx, ty, tz]`` (N, N m).
        target_wrench: (6,) the requested wrench, body FRD (VT mode does not assign fx, fy).
        residual: 2-norm of target - achieved over the assigned components (N, N m);
            the largest float if it would overflow (a target near the largest float).
        solve_time: wall time of :meth:`Allocator.allocate` (s).
        method: ``'pseudo_inverse'`` (fast path, box inactive), ``'qp'``, or
            :data:`FALLBACK_METHOD` when no solver gave a usable answer.
        at_limit: (N, 4) int8, -1 / +1 where an input is at its lower / upper bound
            (the rate-limited box when rate limits apply), 0 elsewhere and for fixed
            inputs; computed on access from ``box`` (the allocation loop does not need it).
        box: (lower, upper, free) the bounds (4N,) the free inputs had (N, N m) and the
            indices of the free entries of w_bar (None: all free); what ``at_limit`` uses.
    """

    status: AllocationStatus
    commands: NDArray[np.float64]
    module_wrenches: NDArray[np.float64]
    achieved_wrench: NDArray[np.float64]
    target_wrench: NDArray[np.float64]
    residual: float
    solve_time: float
    method: str
    box: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int_] | None] = field(repr=False)

    @property
    def at_limit(self) -> NDArray[np.int8]:
        """(N, 4) int8: -1 / +1 at the lower / upper bound, 0 elsewhere (see the class docstring)."""
        lower, upper, free = self.box
        full = self.module_wrenches
        w = full if free is None else full[free]
        free_limit = (w >= upper - ACTIVE_LIMIT_TOLERANCE).astype(np.int8) - (w <= lower + ACTIVE_LIMIT_TOLERANCE)
        at_limit = np.zeros(full.shape[0], dtype=np.int8)
        if free is None:
            at_limit[:] = free_limit
        else:
            at_limit[free] = free_limit
        return at_limit.reshape(self.commands.shape)

    @property
    def attainable(self) -> bool:
        """Whether the target was met (status ``exact``)."""
        return self.status is AllocationStatus.EXACT

    def active_limits(self) -> list[str]:
        """Inputs at a bound, e.g. ``['module 0 thrust upper']``."""
        names = []
        at_limit = self.at_limit
        for i, j in zip(*np.nonzero(at_limit), strict=False):
            side = 'upper' if at_limit[i, j] > 0 else 'lower'
            names.append(f'module {i} {ACTUATOR_NAMES[j]} {side}')
        return names

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready summary (lists and floats)."""
        return {
            'status': str(self.status),
            'commands': self.commands.tolist(),
            'module_wrenches': self.module_wrenches.tolist(),
            'achieved_wrench': self.achieved_wrench.tolist(),
            'target_wrench': self.target_wrench.tolist(),
            'residual': float(self.residual),
            'solve_time': float(self.solve_time),
            'method': self.method,
            'active_limits': self.active_limits(),
        }


class Allocator:
    """FA-CCAP / VT-CCAP allocator of one vehicle (see the module docstring).

    Args:
        vehicle: the vehicle (B_FA, Omega_w_bar, K(T_hov) come from it).
        mode: ``'fa'`` (eq. 10) or ``'vt'`` (eq. 11).
        priorities: priority levels (names ``'fx'``..``'tz'``), most important first;
            default :data:`.priorities.DEFAULT_LEVELS`.
        wrench_weights: (6,) W_v, weight of each wrench component's error inside its
            level (1/N, 1/(N m)), > 0; default ones.
        input_weights: (4,) or (N, 4) W_u per unit of ``[T, alpha_x, alpha_y, alpha_z]``
            (1/N, 1/rad), > 0; default ``1 / [T_bar, alpha_bar, alpha_bar, alpha_bar]``
            (every input measured as a fraction of its range).
        preferred: (4,) or (N, 4) preferred inputs u_pref (N, rad); default hover
            ``[T_hov, 0, 0, 0]``.
        rate_limits: thrust / vane rate limits, applied when :meth:`allocate` gets ``dt``.

    Raises:
        ModelError: a weight not finite and > 0, a preferred input not finite, bad mode
            or priorities.
    """

    #: The normal of a face of B(box) that the last target lay beyond, if one was found.
    _separating: NDArray[np.float64] | None
    #: The priority level the last allocation saturated at, if any (tried first on the next).
    _last_saturated_level: int | None

    def __init__(
        self,
        vehicle: Vehicle,
        mode: str | AllocationMode = AllocationMode.FA,
        *,
        priorities: Sequence[Sequence[str | int]] | None = None,
        wrench_weights: ArrayLike | None = None,
        input_weights: ArrayLike | None = None,
        preferred: ArrayLike | None = None,
        rate_limits: RateLimits | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.mode = parse_mode(mode)
        self.levels = levels_for(self.mode, priorities)
        n = vehicle.n_modules
        self.n_modules = n
        module = vehicle.module
        self._gain = stacked_gain(module, vehicle.hover_thrust, n)  # (4N,) diag of K(T_hov)
        self._lower, self._upper = vehicle.wrench_box()
        self._fa = np.ascontiguousarray(vehicle.fa_matrix)
        self._rows = np.array(ALLOCATED_COMPONENTS[self.mode])
        self._b = self._fa[self._rows]  # (m, 4N)
        first, last = int(self._rows[0]), int(self._rows[-1])
        contiguous = np.array_equal(self._rows, np.arange(first, last + 1))
        self._target_index = slice(first, last + 1) if contiguous else self._rows  # a view, not a copy
        self._assigns_all = self._rows.shape[0] == 6
        self.wrench_weights = _positive(wrench_weights, np.ones(6), (6,), 'wrench_weights')
        input_default = 1.0 / np.array([module.thrust_range, module.vane_limit, module.vane_limit, module.vane_limit])
        self.input_weights = _per_module(input_weights, input_default, n, 'input_weights', positive=True)
        hover = self.hover_commands()
        self.preferred = _per_module(preferred, hover[0], n, 'preferred', positive=False)
        self.rate_limits = rate_limits if rate_limits is not None else RateLimits()
        self._fixed: dict[int, float] = {}  # column of w_bar -> fixed wrench value
        self._failed_modules: tuple[int, ...] = ()
        self._failed_commands = np.zeros((0, ACTUATORS_PER_MODULE))
        self._stuck: dict[tuple[int, int], float] = {}
        self._previous = vehicle.hover_module_wrench()
        self._build()

    # ----- public API -----------------------------------------------------------------
    @property
    def allocated_components(self) -> tuple[str, ...]:
        """Names of the wrench components this mode assigns."""
        return tuple(COMPONENT_NAMES[i] for i in self._rows)

    @property
    def failed_modules(self) -> tuple[int, ...]:
        """Modules whose inputs are all fixed."""
        return self._failed_modules

    @property
    def stuck_actuators(self) -> dict[tuple[int, int], float]:
        """(module, actuator index) -> fixed input value (N or rad), stuck actuators only."""
        return dict(self._stuck)

    def fixed_mask(self) -> NDArray[np.bool_]:
        """(N, 4) True for the inputs the allocator does not move (failed or stuck)."""
        mask = np.zeros(ACTUATORS_PER_MODULE * self.n_modules, dtype=bool)
        mask[list(self._fixed)] = True
        return mask.reshape(self.n_modules, ACTUATORS_PER_MODULE)

    def hover_commands(self) -> NDArray[np.float64]:
        """(N, 4): every module at ``[T_hov, 0, 0, 0]`` (N, rad)."""
        commands = np.zeros((self.n_modules, ACTUATORS_PER_MODULE))
        commands[:, 0] = self.vehicle.hover_thrust
        return commands

    def last_commands(self) -> NDArray[np.float64]:
        """(N, 4) the inputs of the last allocation (hover before the first one)."""
        return (self._previous / self._gain).reshape(self.n_modules, ACTUATORS_PER_MODULE)

    def reset(self, commands: ArrayLike | None = None) -> None:
        """Forget the last allocation: rate limits start again from ``commands`` (N, 4), default hover."""
        start = self.hover_commands() if commands is None else finite_array(commands, (self.n_modules, 4), 'commands')
        self._previous = start.reshape(-1) * self._gain

    def set_failed_modules(self, modules: Iterable[int], commands: ArrayLike | None = None) -> None:
        """Declare the set of failed modules (replacing the previous set; empty to clear).

        Each failed module keeps fixed inputs: row k of ``commands`` ((len(modules), 4),
        N and rad) if given, otherwise its inputs of the last allocation. Stuck
        actuators set separately stay in force. The next :meth:`allocate` uses the
        remaining inputs; its ``status`` tells whether the target is still attainable.

        Raises:
            ModelError: unknown module index, non-finite command, or no free input left.
        """
        indices = tuple(int(i) for i in modules)
        for i in indices:
            if not 0 <= i < self.n_modules:
                raise ModelError(f'module index {i} out of range 0..{self.n_modules - 1}')
        if len(set(indices)) != len(indices):
            raise ModelError('a module is listed twice as failed')
        last = self.last_commands()
        if commands is None:
            held = np.array([last[i] for i in indices]).reshape(len(indices), ACTUATORS_PER_MODULE)
        else:
            held = finite_array(commands, (len(indices), ACTUATORS_PER_MODULE), 'failed module commands')
        self._failed_modules = indices
        self._failed_commands = held
        self._rebuild_fixed()

    def set_stuck_actuator(self, module: int, actuator: int | str, value: float | None = None) -> None:
        """Fix one input of one module (``actuator`` 0-3 or a name of :data:`ACTUATOR_NAMES`)
        at ``value`` (N or rad; default its input of the last allocation)."""
        i = int(module)
        if not 0 <= i < self.n_modules:
            raise ModelError(f'module index {i} out of range 0..{self.n_modules - 1}')
        j = _actuator_index(actuator)
        held = finite_number(self.last_commands()[i, j] if value is None else value, 'stuck actuator value')
        self._stuck[(i, j)] = held
        self._rebuild_fixed()

    def clear_failures(self) -> None:
        """No failed modules and no stuck actuators."""
        self._failed_modules = ()
        self._stuck.clear()
        self._rebuild_fixed()

    def allocate(self, wrench: ArrayLike, dt: float | None = None) -> AllocationResult:
        """Allocate a body wrench (6,) FRD ``[fx, fy, fz, tx, ty, tz]`` (N, N m).

        Args:
            wrench: the target; VT mode ignores fx and fy.
            dt: time since the previous allocation (s); with rate limits set, the inputs
                move at most ``rate * dt`` from the previous ones. None: no rate limit.

        Raises:
            ModelError: wrench not 6 finite numbers, dt not finite and > 0.
        """
        start = time.perf_counter()
        target = np.array(wrench, dtype=float)
        if target.shape != (6,):
            raise ModelError(f'wrench must be 6 finite numbers, got {np.asarray(wrench).tolist()!r}')
        if dt is None or not self.rate_limits.active:
            if dt is not None:
                _check_dt(dt)
            lower, upper = self._free_lower, self._free_upper
        else:
            lower, upper = self._bounds(dt)
        full = self._fixed_template.copy()
        commands = np.empty((self.n_modules, ACTUATORS_PER_MODULE))
        achieved = np.empty(6)
        w = None
        stage_two_tried = self._box_was_active
        method = 'qp'
        if stage_two_tried:  # the box stayed active: the step first, skipping the fast path
            if not np.isfinite(target).all():
                raise ModelError(f'wrench must be 6 finite numbers, got {target.tolist()!r}')
            w, method = self._guarded(self._stage_two_step, self._free_target(target), lower, upper)
        residual = NOT_IN_BOX
        if w is None and method != FALLBACK_METHOD:
            # Fast path, eq. 10/11 without the box: w = w_0 + P t (fixed inputs folded into w_0).
            residual = minimum_norm_allocation(
                target,
                self._rows,
                self._w0,
                self._pinv,
                self._range_gap,
                self._r0,
                lower,
                upper,
                self._free_index,
                self._gain,
                self._fa,
                EXACT_TOLERANCE,
                full,
                commands,
                achieved,
            )
            if residual == NOT_FINITE:
                raise ModelError(f'wrench must be 6 finite numbers, got {target.tolist()!r}')
        if residual >= 0:
            method = 'pseudo_inverse'
        else:
            t = self._free_target(target)
            if w is None and method != FALLBACK_METHOD:
                w, method = self._guarded(self._solve, t, lower, upper, stage_two_tried)
            if w is None:
                w = self._fallback(t, lower, upper)
            residual = self._finish(w, target, full, commands, achieved)
        if self._free is not None:
            commands.reshape(-1)[self._fixed_columns] = self._fixed_inputs  # exactly as set, no round trip through K
        self._previous = full
        return AllocationResult(
            status=AllocationStatus.EXACT if residual <= EXACT_TOLERANCE else AllocationStatus.SATURATED,
            commands=commands,
            module_wrenches=full,
            achieved_wrench=achieved,
            target_wrench=target,
            residual=residual,
            solve_time=time.perf_counter() - start,
            method=method,
            box=(lower, upper, self._free),
        )

    def attainable_magnitude_bounds(self) -> tuple[float, float]:
        """(force (N), torque (N m)): upper bounds of ``||f||`` and ``||tau||`` over the
        attainable wrenches B_FA(Omega_w_bar) of eq. (14), every input free: the box
        centre's wrench plus the lengths of the zonotope's generators (column i of B_FA
        times the half-width of input i), so no attainable wrench is larger."""
        centre_wrench = self._fa @ ((self._lower + self._upper) / 2)
        generators = self._fa * ((self._upper - self._lower) / 2)
        force = _norm(centre_wrench[:3]) + float(np.linalg.norm(generators[:3], axis=0).sum())
        torque = _norm(centre_wrench[3:]) + float(np.linalg.norm(generators[3:], axis=0).sum())
        return force, torque

    # ----- internals ------------------------------------------------------------------
    def _free_target(self, target: NDArray[np.float64]) -> NDArray[np.float64]:
        """t (m,): the assigned components of ``target`` the free inputs must make (the
        fixed inputs' wrench taken off), pulled in first if it is far outside the
        attainable set (:data:`FAR_TARGET_FACTOR`)."""
        t = target if self._assigns_all else target[self._target_index]
        if beyond_reach(t, self._target_centre, self._far_reach):
            t = self._pulled_in(t - self._target_centre)
        return t if self._free is None else t - self._fixed_wrench

    def _pulled_in(self, excess: NDArray[np.float64]) -> NDArray[np.float64]:
        """The assigned target ``centre + excess`` with each priority level whose largest
        component of ``excess`` exceeds the far reach scaled along its own direction until
        that component equals it (see :data:`FAR_TARGET_FACTOR`). Level by level, so a
        huge force never hides a small torque request of a more important level. Divides
        before multiplying: nothing overflows at any finite magnitude."""
        pulled = excess.copy()
        for rows in self._level_rows:
            largest = float(np.abs(excess[rows]).max())
            if largest > self._far_reach:
                pulled[rows] = excess[rows] / largest * self._far_reach
        return self._target_centre + pulled

    def _guarded(self, solver: Any, *args: Any) -> tuple[NDArray[np.float64] | None, str]:
        """(w, 'qp') from ``solver(*args)``, or (None, :data:`FALLBACK_METHOD`) if it
        raised a numerical error or returned a non-finite point. The warm starts, which a
        failed solve may have left anywhere, start cold again."""
        try:
            w = solver(*args)
        except (ArithmeticError, ValueError, RuntimeError, np.linalg.LinAlgError):
            w = np.array([math.nan])
        if w is None or all_finite(w):
            return w, 'qp'
        self._box_was_active = False
        self._last_saturated_level = None
        self._separating = None
        return None, FALLBACK_METHOD

    def _fallback(
        self, t: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The last-resort answer: the weighted minimum-norm solution (the fast path's w)
        clipped to the box, finite because ``t`` was pulled in; the preferred input
        clipped if even that is not finite."""
        w = self._w0 + self._pinv @ (t + self._fixed_wrench)
        if not np.isfinite(w).all():
            w = self._preferred_free.copy()
        return _clip(w, lower, upper)

    def _finish(
        self,
        w: NDArray[np.float64],
        target: NDArray[np.float64],
        full: NDArray[np.float64],
        commands: NDArray[np.float64],
        achieved: NDArray[np.float64],
    ) -> float:
        """Write the free inputs ``w`` into ``full`` and the commands (N, 4) and achieved
        wrench they give; returns the residual on the assigned components."""
        if self._free is None:
            full[:] = w
        else:
            full[self._free] = w
        np.divide(full, self._gain, out=commands.reshape(-1))
        np.matmul(self._fa, full, out=achieved)
        error = target[self._target_index] - achieved[self._target_index]
        largest = float(np.abs(error).max())
        if largest < SQUARE_OVERFLOW:
            return math.sqrt(error @ error)
        return min(largest * _norm(error / largest), sys.float_info.max)

    def _bounds(self, dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Box on the free wrench components, limited by the rates over ``dt``."""
        _check_dt(dt)
        step = np.tile(self.rate_limits.max_input_step(float(dt)), self.n_modules) * self._gain
        previous = self._previous if self._free is None else self._previous[self._free]
        if self._free is not None:
            step = step[self._free]
        return limited_box(self._free_lower, self._free_upper, previous, step)

    def _stage_two_step(
        self, t: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]
    ) -> NDArray[np.float64] | None:
        """Stage 2 by the active-set step: the exact answer closest to the preferred input,
        or None. The step's certificate holds the rows of B to 1e-9, which makes the answer
        exact; only a rank-deficient B needs the check that t lies in its range. Records
        whether the box is active, so that the next allocation tries this first."""
        w = self._prefix_step(len(self._level_rows) - 1, t, lower, upper)
        if w is not None and self._prefix_rows[-1] is not None and _norm(self._b_free @ w - t) > EXACT_TOLERANCE:
            w = None
        last_step = self._prefix_steps[-1]
        self._box_was_active = w is not None and last_step is not None and bool(last_step.active_bounds())
        return w

    def _solve(
        self,
        t: NDArray[np.float64],
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
        stage_two_tried: bool = False,
    ) -> NDArray[np.float64]:
        """Stages 1 and 2 for the free inputs and the target ``t`` (m,) they must make.

        Cheapest first: the active-set step on stage 2 (attainable targets; skipped if
        ``stage_two_tried``, from the same warm start it would fail again), the certified
        saturated step of the level that saturated last time (a smooth path of
        unattainable targets), then ProxQP's stage 2 and stage 1, then the levels.
        """
        b = self._b_free
        box = self._box_geometry(lower, upper)
        unattainable = self._surely_unattainable(t, box)
        if not (unattainable or stage_two_tried):
            stepped = self._stage_two_step(t, lower, upper)
            if stepped is not None:
                return stepped
        if self._last_saturated_level is not None:
            saturated = self._certified_saturated_step(self._last_saturated_level, t, lower, upper, box)
            if saturated is not None:
                return saturated
        if not unattainable:
            # Stage 2 directly (one QP): it succeeds exactly when t is attainable.
            direct, solved = self._direct_qp.solve(self._preference_gradient, t, lower, upper)
            direct = _clip(direct, lower, upper)
            if solved and _norm(b @ direct - t) <= EXACT_TOLERANCE:
                self._seed_prefix_step(direct, lower, upper)
                return direct
            # Stage 1, all levels at once: is the target attainable at all?
            x, _ = self._attainability_qp.solve(-(self._attainability_gradient @ t), None, lower, upper)
            x = _clip(x, lower, upper)
            gap = t - b @ x
            if _norm(gap) <= EXACT_TOLERANCE:
                # Stage 2: closest to the preferred input among the exact solutions.
                refined, _ = self._preference_qp.solve(self._preference_gradient, t, lower, upper)
                refined = _clip(refined, lower, upper)
                if _norm(b @ refined - t) > EXACT_TOLERANCE:
                    return x
                self._seed_prefix_step(refined, lower, upper)
                return refined
            self._separating = gap  # normal of a face of B(box) that t lies beyond
        else:
            x = _clip(self._w0 + self._pinv @ (t + self._fixed_wrench), lower, upper)  # the fast path's w, clipped
        return self._meet_levels(t, lower, upper, box, x)

    def _meet_levels(
        self,
        t: NDArray[np.float64],
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
        box: tuple[NDArray[np.float64], NDArray[np.float64]],
        x: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """Saturated ``t``: meet the levels in order; the first one that cannot be met is
        minimised, with the levels below it and the preferred input as small terms.
        ``x`` is returned if no stage gives a consistent answer."""
        b = self._b_free
        for k, rows in enumerate(self._level_rows):
            met = self._met_rows[k]
            rhs = t[met] if met.size else None
            if k + 1 < len(self._level_rows):
                candidate = self._prefix_step(k, t, lower, upper)
                if (
                    candidate is not None
                    and _norm(b[rows] @ candidate - t[rows]) <= EXACT_TOLERANCE
                    and self._keeps(candidate, met, t)
                ):
                    x = candidate
                    continue
                saturated = self._certified_saturated_step(k, t, lower, upper, box, feasible=x)
                if saturated is not None:
                    return saturated
                candidate = self._level_solution(k, t, rhs, lower, upper)
                if _norm(b[rows] @ candidate - t[rows]) <= EXACT_TOLERANCE and self._keeps(candidate, met, t):
                    x = candidate
                    continue
            self._last_saturated_level = k
            stepped = self._saturated_step(k, t, lower, upper, feasible=x)
            if stepped is not None and self._keeps(stepped[0], met, t):
                return stepped[0]
            final, solved = self._saturated_qps[k].solve(
                -(self._saturated_gradients[k] @ t) + self._saturated_preference[k], rhs, lower, upper
            )
            final = _clip(final, lower, upper)
            if solved and self._keeps(final, met, t):
                self._saturated_steps[k].seed(final, lower, upper)  # the step's next warm start
                return final
            # The regularised QP did not finish: level k alone (any of its minimisers).
            fallback = self._level_solution(k, t, rhs, lower, upper)
            return fallback if self._keeps(fallback, met, t) else x
        return x

    def _prefix_step(
        self, k: int, t: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]
    ) -> NDArray[np.float64] | None:
        """Active-set step on ``min ||W_u (w - w_pref)||^2`` with levels 0..k as equalities
        (k = last: stage 2); None if it certifies no optimum (e.g. the levels cannot be met)."""
        step = self._prefix_steps[k]
        if step is None:
            return None
        rows = self._prefix_rows[k]
        rhs = t if rows is None else self._prefix_bases[k] @ t[rows]
        solved = step.solve(rhs, lower, upper)
        return None if solved is None else _clip(solved[0], lower, upper)

    def _seed_prefix_step(self, x: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]) -> None:
        """Warm-start stage 2's active-set step from ProxQP's answer ``x``."""
        step = self._prefix_steps[-1]
        if step is not None:
            step.seed(x, lower, upper)

    def _saturated_step(
        self,
        k: int,
        t: NDArray[np.float64],
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
        feasible: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """Active-set step on level k's regularised QP (soft rows, see :meth:`_build_steps`):
        (w, row multipliers) or None. ``feasible``: a point in the box meeting levels 0..k-1."""
        met = self._met_rows[k]
        soft = self._rest_root_weights[k] * t[self._rest_rows[k]]
        rhs = np.concatenate((self._prefix_bases[k - 1] @ t[met], soft)) if met.size else soft
        step = self._saturated_steps[k]
        solved = step.solve(rhs, lower, upper, feasible)
        if solved is None:
            return None
        return _clip(solved[0], lower, upper), solved[1]

    def _certified_saturated_step(
        self,
        k: int,
        t: NDArray[np.float64],
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
        box: tuple[NDArray[np.float64], NDArray[np.float64]],
        feasible: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64] | None:
        """Level k's saturated answer, returned only with a certificate that level k cannot
        be met while the levels before it are (so the cascade would end at level k too).

        The certificate is the direction eta = -[basis^T y_met, S_k^1/2 y_k] of the step's
        multipliers on the met and level-k rows (:meth:`_proves_unattainable`): at level
        k's optimum ``B_J^T eta`` is the box multiplier up to the small terms, so t_J lies
        beyond the zonotope by about ``||S_k^1/2 (t_k - B_k w)||^2 / PREFERENCE_WEIGHT``.
        """
        stepped = self._saturated_step(k, t, lower, upper, feasible)
        if stepped is None:
            return None
        x, multipliers = stepped
        met, rows = self._met_rows[k], self._level_rows[k]
        if not self._keeps(x, met, t):
            return None
        eta = np.zeros(t.shape[0])
        hard = 0
        if met.size:
            basis = self._prefix_bases[k - 1]
            hard = basis.shape[0]
            eta[met] = -(basis.T @ multipliers[:hard])
        eta[rows] = -self._rest_root_weights[k][: rows.shape[0]] * multipliers[hard : hard + rows.shape[0]]
        if not self._proves_unattainable(eta, t, box):
            return None
        self._separating = eta
        self._last_saturated_level = k
        return x

    def _level_solution(
        self,
        k: int,
        t: NDArray[np.float64],
        rhs: NDArray[np.float64] | None,
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """A minimiser of level k's error over the box, earlier levels held (clipped)."""
        candidate, _ = self._level_qps[k].solve(-(self._level_gradients[k] @ t), rhs, lower, upper)
        return _clip(candidate, lower, upper)

    def _box_geometry(
        self, lower: NDArray[np.float64], upper: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(B c, h): the wrench of the box centre c and the box half-widths h."""
        if lower is self._free_lower and upper is self._free_upper:
            return self._box_centre_wrench, self._box_half
        return self._b_free @ ((lower + upper) / 2), (upper - lower) / 2

    def _surely_unattainable(
        self, t: NDArray[np.float64], box: tuple[NDArray[np.float64], NDArray[np.float64]]
    ) -> bool:
        """A cheap certificate that ``t`` is outside the zonotope B(box) (eq. 14), tried
        with eta = t - B c and with the last certificate found (on a smooth trajectory the
        next target is usually beyond the same face)."""
        if self._proves_unattainable(t - box[0], t, box):
            return True
        return self._separating is not None and self._proves_unattainable(self._separating, t, box)

    def _proves_unattainable(
        self, eta: NDArray[np.float64], t: NDArray[np.float64], box: tuple[NDArray[np.float64], NDArray[np.float64]]
    ) -> bool:
        """Whether direction eta separates ``t`` from B(box): every attainable v has
        ``eta^T (v - B c) <= sum_i |(B^T eta)_i| h_i``; t must exceed that by EXACT_TOLERANCE |eta|."""
        size = math.sqrt(eta @ eta)
        centre_wrench, half = box
        return size > 0 and eta @ (t - centre_wrench) > np.abs(eta @ self._b_free) @ half + EXACT_TOLERANCE * size

    def _keeps(self, x: NDArray[np.float64], rows: NDArray[np.int_], t: NDArray[np.float64]) -> bool:
        """Whether ``x`` still meets the already met components ``rows`` of ``t``."""
        return rows.size == 0 or bool(_norm(self._b_free[rows] @ x - t[rows]) <= STAGE_CONSISTENCY_TOLERANCE)

    def _rebuild_fixed(self) -> None:
        fixed: dict[int, float] = {}
        for k, i in enumerate(self._failed_modules):
            for j in range(ACTUATORS_PER_MODULE):
                fixed[ACTUATORS_PER_MODULE * i + j] = float(self._failed_commands[k, j])
        for (i, j), value in self._stuck.items():
            fixed.setdefault(ACTUATORS_PER_MODULE * i + j, value)
        if len(fixed) == self._gain.shape[0]:
            raise ModelError('every input is failed or stuck: nothing left to allocate')
        self._fixed = {c: v * self._gain[c] for c, v in fixed.items()}
        self._fixed_columns = np.array(sorted(fixed), dtype=int)
        self._fixed_inputs = np.array([fixed[c] for c in self._fixed_columns])
        self._build()

    def _build(self) -> None:
        """Set up everything that depends on the weights, preferred input and failures."""
        n_cols = self._gain.shape[0]
        fixed_cols = np.array(sorted(self._fixed), dtype=int)
        template = self._previous.copy()
        template[fixed_cols] = [self._fixed[c] for c in fixed_cols]
        self._fixed_template = template
        self._previous = template.copy()
        if fixed_cols.size:
            free = np.setdiff1d(np.arange(n_cols), fixed_cols)
            self._free: NDArray[np.int_] | None = free
            self._fixed_wrench = self._b[:, fixed_cols] @ template[fixed_cols]
        else:
            free = np.arange(n_cols)
            self._free = None
            self._fixed_wrench = np.zeros(self._b.shape[0])
        b = np.ascontiguousarray(self._b[:, free])
        self._b_free = b
        self._free_lower = self._lower[free].copy()
        self._free_upper = self._upper[free].copy()
        self._box_half = (self._free_upper - self._free_lower) / 2  # of the box without rate limits
        self._box_centre_wrench = b @ ((self._free_lower + self._free_upper) / 2)
        self._target_centre = self._box_centre_wrench + self._fixed_wrench  # in target coordinates
        self._far_reach = FAR_TARGET_FACTOR * float((np.abs(b) @ self._box_half).max())
        weights = (self.input_weights.reshape(-1) / self._gain)[free]  # W_u per unit of w (eq. 3)
        preferred = (self.preferred.reshape(-1) * self._gain)[free]
        self._preferred_free = preferred
        m = b.shape[0]
        # Fast path: w = w_pref + D (B D)^+ (t - B w_pref), D = W_u^-1 (weighted minimum norm).
        scale = 1.0 / weights
        scaled_pinv = np.linalg.pinv(b * scale, rcond=RANK_RELATIVE_TOLERANCE)
        # Precomputed once per weights / preferred input / failure set, as maps of the
        # assigned target t itself: w = w_0 + P t with w_0 = w_pref - P (B w_pref + fixed wrench).
        self._pinv = scale[:, None] * scaled_pinv
        self._w0 = preferred - self._pinv @ (b @ preferred + self._fixed_wrench)
        rank = int(np.linalg.matrix_rank(b * scale, tol=None))
        # B w - t = r_0 + range_gap t; the fast path checks it only when B lacks full row
        # rank (0 rows: no check).
        self._range_gap = b @ self._pinv - np.eye(m) if rank < m else np.zeros((0, m))
        self._free_index = free.astype(np.int64)
        self._r0 = b @ self._w0 + self._fixed_wrench
        # Stage 2: min ||W_u (w - w_pref)||^2  s.t.  B w = achieved, box.
        hessian = np.diag(weights**2)
        self._preference_qp = BoxQP(hessian, b)
        self._separating = None
        # The same problem tried before stage 1 on targets that may be attainable: few
        # iterations and no retry, since on an unattainable target it cannot finish.
        self._direct_qp = BoxQP(hessian, b, max_iterations=DIRECT_ATTEMPT_ITERATIONS, retry=False)
        self._preference_gradient = -(hessian @ preferred)
        # Stage 1: weighted least squares over the box; all levels at once, then per level.
        position = {int(c): k for k, c in enumerate(self._rows)}  # wrench component -> row of b
        level_rows = [np.array([position[c] for c in level]) for level in self.levels]
        squared = self.wrench_weights[self._rows] ** 2  # W_v^2 on the assigned components (m,)
        self._level_rows = level_rows
        self._attainability_qp = BoxQP(b.T @ (squared[:, None] * b))
        self._attainability_gradient = b.T * squared  # g = -B^T W_v^2 t, as a map of t
        self._met_rows = []
        self._level_qps = []
        self._level_gradients = []
        self._saturated_qps = []
        self._saturated_gradients = []
        self._saturated_preference = []
        for k, rows in enumerate(level_rows):
            met = np.sort(np.concatenate(level_rows[:k])) if k else np.array([], dtype=int)
            below = np.concatenate(level_rows[k + 1 :]) if k + 1 < len(level_rows) else np.array([], dtype=int)
            self._met_rows.append(met)
            equality = b[met] if k else None
            # Level k alone (met levels as equalities).
            level_weight = np.zeros(m)
            level_weight[rows] = squared[rows]
            self._level_qps.append(BoxQP(b.T @ (level_weight[:, None] * b), equality))
            self._level_gradients.append(b.T * level_weight)
            # Level k saturated: + LOWER_LEVEL_WEIGHT (levels below) + PREFERENCE_WEIGHT (W_u).
            saturated_weight = level_weight.copy()
            saturated_weight[below] = LOWER_LEVEL_WEIGHT * squared[below]
            preference = PREFERENCE_WEIGHT * weights**2
            self._saturated_qps.append(BoxQP(b.T @ (saturated_weight[:, None] * b) + np.diag(preference), equality))
            self._saturated_gradients.append(b.T * saturated_weight)
            self._saturated_preference.append(-(preference * preferred))
        self._build_steps(b, weights, preferred, level_rows, squared)

    def _build_steps(
        self,
        b: NDArray[np.float64],
        weights: NDArray[np.float64],
        preferred: NDArray[np.float64],
        level_rows: list[NDArray[np.int_]],
        squared: NDArray[np.float64],
    ) -> None:
        """The diagonal QPs of the active-set step (:mod:`.active_set`), all with
        ``D = W_u^2`` and ``p = w_pref``.

        Prefix k: ``min ||W_u (w - w_pref)||^2`` s.t. levels 0..k met, the rows of
        B_{0..k} reduced to an orthonormal basis of their span (rank-deficient B at
        N <= 2). Saturated level k: the regularised QP above divided by
        PREFERENCE_WEIGHT, the met levels as equalities and level k and the levels
        below as soft rows ``S^1/2 (B_rest w - t_rest)`` of softness PREFERENCE_WEIGHT.
        """
        self._squared_weights = squared
        self._last_saturated_level = None
        self._box_was_active = False
        diagonal = weights**2
        self._prefix_rows, self._prefix_bases, self._prefix_steps = [], [], []
        for k in range(len(level_rows)):
            rows = np.sort(np.concatenate(level_rows[: k + 1]))
            basis = _row_basis(b[rows])
            everything = rows.shape[0] == b.shape[0] and basis.shape[0] == rows.shape[0]  # b = t itself
            self._prefix_rows.append(None if everything else rows)
            self._prefix_bases.append(basis)
            self._prefix_steps.append(DiagonalQP(diagonal, preferred, basis @ b[rows]) if basis.shape[0] else None)
        self._rest_rows, self._rest_root_weights, self._saturated_steps = [], [], []
        for k in range(len(level_rows)):
            rest = np.concatenate(level_rows[k:])
            root = np.sqrt(
                np.concatenate(
                    [squared[level_rows[k]]] + [LOWER_LEVEL_WEIGHT * squared[r] for r in level_rows[k + 1 :]]
                )
            )
            met_rows = self._prefix_bases[k - 1] @ b[self._met_rows[k]] if k else np.zeros((0, b.shape[1]))
            softness = np.concatenate((np.zeros(met_rows.shape[0]), np.full(rest.shape[0], PREFERENCE_WEIGHT)))
            self._rest_rows.append(rest)
            self._rest_root_weights.append(root)
            self._saturated_steps.append(
                DiagonalQP(diagonal, preferred, np.vstack((met_rows, root[:, None] * b[rest])), softness)
            )


def _check_dt(dt: float) -> None:
    if not (math.isfinite(dt) and dt > 0):
        raise ModelError(f'dt must be a finite number > 0, got {dt!r}')


def _row_basis(matrix: NDArray[np.float64]) -> NDArray[np.float64]:
    """(r, rows) Q with ``Q matrix`` of independent rows spanning ``matrix``'s (r = its
    rank), so ``Q matrix w = Q t`` keeps the equations' content: the identity when the rows
    are independent, else an orthonormal basis of their span (from the SVD)."""
    u, singular, _ = np.linalg.svd(matrix, full_matrices=False)
    rank = int(np.sum(singular > RANK_RELATIVE_TOLERANCE * singular[0])) if singular.size and singular[0] > 0 else 0
    if rank == matrix.shape[0]:
        return np.eye(rank)
    return np.ascontiguousarray(u[:, :rank].T)


def _clip(x: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]) -> NDArray[np.float64]:
    """``x`` clipped into ``[lower, upper]`` in place (np.clip costs 3 us on these sizes, this 1 us)."""
    np.maximum(x, lower, out=x)
    return np.minimum(x, upper, out=x)


def _norm(v: NDArray[np.float64]) -> float:
    """Euclidean norm of a vector (np.linalg.norm has 2 us of overhead on 6 entries)."""
    return math.sqrt(v @ v)


def _positive(
    value: ArrayLike | None, default: NDArray[np.float64], shape: tuple[int, ...], name: str
) -> NDArray[np.float64]:
    array = finite_array(default if value is None else value, shape, name)
    if not (array > 0).all():
        raise ModelError(f'{name} must be finite and > 0, got {array.tolist()}')
    return array


def _per_module(
    value: ArrayLike | None, default: NDArray[np.float64], n: int, name: str, *, positive: bool
) -> NDArray[np.float64]:
    """A (4,) or (N, 4) per-input array broadcast to (N, 4)."""
    array = np.asarray(default if value is None else value, dtype=float)
    if array.shape == (ACTUATORS_PER_MODULE,):
        array = np.tile(array, (n, 1))
    if array.shape != (n, ACTUATORS_PER_MODULE):
        raise ModelError(f'{name} must have shape (4,) or ({n}, 4), got {array.shape}')
    array = finite_array(array, (n, ACTUATORS_PER_MODULE), name)
    if positive and not (array > 0).all():
        raise ModelError(f'{name} must be finite and > 0, got {array.tolist()}')
    return array


def _actuator_index(actuator: int | str) -> int:
    if isinstance(actuator, str):
        if actuator not in ACTUATOR_NAMES:
            raise ModelError(f'unknown actuator {actuator!r} (known: {", ".join(ACTUATOR_NAMES)})')
        return ACTUATOR_NAMES.index(actuator)
    index = int(actuator)
    if not 0 <= index < ACTUATORS_PER_MODULE:
        raise ModelError(f'actuator index must be 0-3, got {actuator!r}')
    return index
