"""Constrained control allocation FA-CCAP (eq. 10) and VT-CCAP (eq. 11).

Given a target body wrench ``w* = [fx, fy, fz, tx, ty, tz]`` (FRD, N and N m), find
stacked module wrenches ``w_bar`` in the box Omega_w_bar (eq. 6) with
``B w_bar = w*`` on the assigned components (B = B_FA, eq. 10, or B_VT, eq. 11).

Specification. The answer is defined in two stages:

1. **What is achieved.** The priority levels of :mod:`.priorities` (default torques,
   then lateral force, then thrust) are met in order, exactly: level k minimises
   ``||W_v,k (B_k w_bar - w*_k)||^2`` over the box while keeping what the levels before
   it achieved (as equality constraints), a lexicographic least-squares problem
   (eqs. 12-13 with priorities). The value ``B_k w_bar`` each level achieves is unique.
2. **How it is achieved.** Among all ``w_bar`` in the box achieving those values, the
   one closest to the preferred input (hover by default) in the weighted norm
   ``||W_u (u - u_pref)||`` (QCAT's ``Wu``, per unit of the inputs u; unique).

Status (:class:`AllocationStatus`): ``exact`` when the assigned components are met
within :data:`EXACT_TOLERANCE`; otherwise ``saturated`` when the limits cost something
(the answer differs from the same cascade without the box), or ``out_of_range`` when
they do not: B (rank-deficient vehicle, failed inputs) cannot make those components at
all. :attr:`AllocationResult.unreachable` names the components of the target that the
cascade without limits cannot make (outside the range of B once the levels before them
are held), :attr:`AllocationResult.dropped` the components the mode does not
assign (VT-CCAP: fx, fy) that the answer does not meet.

One allocation, in order (:meth:`Allocator.allocate`; steps 2-4 are one compiled call,
:func:`.kernels.cascade_allocation`, after an answer of the cascade; after one of the
fast path, step 2 is a call of its own, :func:`.kernels.minimum_norm_allocation`, which
takes fewer arguments, and steps 2-4 follow only if its answer leaves the box):

1. Check the target (6 numbers) and take the box (the rate-limited box when ``dt`` is
   given).
2. **Fast path**: the weighted minimum-norm solution about the preferred input,
   ``w = w_0 + P t`` (precomputed per weights, preferred input and failure set). If it
   lies in the box and meets the target it is the answer of both stages (the box is
   inactive). It buys the median: most targets of a flight are well inside the
   attainable set (about 2.5 us at N = 3). Tried even when the last answer held inputs
   at bounds: skipping it then cost the cascade several times more iterations
   (N = 16: median 7 -> 24) whenever the target moved back inside.
3. A target farther than :data:`FAR_TARGET_FACTOR` times the attainable set's reach is
   pulled in (:func:`.kernels.pull_in`) along each priority level's own direction (the answer stays the same; it
   keeps every number of the solve finite up to the largest float).
4. **The cascade** (:func:`.active_set.solve_cascade`): one primal active-set method
   solves level after level, then stage 2, from the previous allocation's point and
   active bounds (warm start). Every iterate is inside the box and keeps the levels
   already met, so the budget can stop it anywhere: ``max_iterations`` in total, and
   ``max_solve_time`` checked before every iteration (one iteration: about 0.5 us at
   N = 3, 1.5 us at N = 32; one per level and one for stage 2 at the least). A
   cut-short answer is the best feasible point reached, flagged ``cut_short``.
5. Status, the unreachable and dropped components, the commands ``u = K^-1 w`` (eq. 3).

If the compiled solve still returned a non-finite point, the clipped minimum-norm
solution is returned, flagged by ``method`` = :data:`FALLBACK_METHOD`. So
:meth:`Allocator.allocate` never raises on finite input and never returns a non-finite
command.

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
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from modular_vtol_allocator.allocation import kernels
from modular_vtol_allocator.allocation.active_set import FINISHED, solve_cascade
from modular_vtol_allocator.allocation.kernels import NOT_FINITE, NOT_IN_BOX, SOLVE_FAILED, write_answer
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
#: an ``exact`` allocation: the requirement "B w = w* within 1e-6".
EXACT_TOLERANCE = 1e-6

#: A wrench component within this distance (N or N m) of a bound counts as at its limit
#: in :attr:`AllocationResult.at_limit`.
ACTIVE_LIMIT_TOLERANCE = 1e-7

#: Targets far outside the attainable set are pulled in before the solve
#: (:func:`.kernels.pull_in`): a priority level with a component farther than this
#: many times the reach (the largest deviation of any one wrench component the box
#: allows about the box centre) from the centre is scaled, along its own direction, until
#: its largest component is that far. Inside this bound nothing changes; beyond it the
#: answer is the one the unscaled problem settles on: a saturated level's least-squares
#: answer moves with the magnitude only until the target's direction picks its face of
#: the attainable set (measured, 200 random torque directions on planar3 and stacked2
#: against lsq_linear: 5 % still moved between 30 and 1000 times the reach, none between
#: 300 and 1000 times).
FAR_TARGET_FACTOR = 1e3

#: Time budget of one allocation (s) for a flight loop (the allocator node's default
#: ``max_solve_time``), checked before each iteration: with the node's own ~0.1 ms per
#: setpoint it leaves half of a 1 kHz period to the rest of the loop. The library's
#: default is None (no time budget, only :data:`DEFAULT_MAX_ITERATIONS`), which makes
#: every answer independent of the machine's speed, as an offline simulation wants.
DEFAULT_MAX_SOLVE_TIME = 4e-4

#: Default iteration budget of one allocation: every phase of a smooth sequence of
#: targets needs a few; a cold start that saturates many inputs adds one per input.
DEFAULT_MAX_ITERATIONS = 400

#: :attr:`AllocationResult.method` of each route.
FAST_PATH_METHOD = 'pseudo_inverse'
CASCADE_METHOD = 'active_set'
#: The last-resort answer: the solve returned a non-finite point, so the weighted
#: minimum-norm solution clipped to the box is returned instead (finite, in the box).
FALLBACK_METHOD = 'fallback'

#: Names of a module's four inputs, in the order of ``u`` and of ``module_commands``.
ACTUATOR_NAMES = ('thrust', 'vane_x', 'vane_y', 'vane_z')
ACTUATORS_PER_MODULE = 4


#: The two kernels of one allocation, called without numba's dispatch (per call).
minimum_norm_allocation = kernels.entry_point(kernels.minimum_norm_allocation)
cascade_allocation = kernels.entry_point(kernels.cascade_allocation)


class AllocationStatus(StrEnum):
    """Outcome of one allocation."""

    #: The target is met within :data:`EXACT_TOLERANCE`.
    EXACT = 'exact'
    #: A limit binds: the box holds and the shortfall follows the priorities.
    SATURATED = 'saturated'
    #: No limit binds, but B cannot make some components of the target (named in
    #: :attr:`AllocationResult.unreachable`): a rank-deficient vehicle or failure set.
    OUT_OF_RANGE = 'out_of_range'


@dataclass(eq=False, slots=True)
class AllocationResult:
    """One allocation.

    Attributes:
        status: ``'exact'``, ``'saturated'`` or ``'out_of_range'`` (:class:`AllocationStatus`).
        commands: (N, 4) module inputs ``[T (N), alpha_x, alpha_y, alpha_z (rad)]``.
        module_wrenches: (4N,) w_bar, each ``[T, Fx, Fy, tau_z]`` in its module frame (N, N m).
        achieved_wrench: (6,) ``B_FA w_bar``, body FRD ``[fx, fy, fz, tx, ty, tz]`` (N, N m).
        target_wrench: (6,) the requested wrench, body FRD (VT mode does not assign fx, fy).
        residual: 2-norm of target - achieved over the assigned components (N, N m);
            the largest float if it would overflow (a target near the largest float).
        solve_time: wall time of :meth:`Allocator.allocate` (s).
        method: :data:`FAST_PATH_METHOD` (box inactive), :data:`CASCADE_METHOD`, or
            :data:`FALLBACK_METHOD` when the solve gave no usable answer.
        box: (lower, upper, free) the bounds (4N,) the free inputs had (N, N m) and the
            indices of the free entries of w_bar (None: all free); what ``at_limit`` uses.
        cut_short: the budget (iterations or ``max_solve_time``) ended the cascade first:
            the answer is feasible and keeps the levels met so far, but may not be optimal.
        iterations: iterations of the cascade (0 on the fast path).
        unreachable: names of the assigned components outside the range of B.
        unassigned: indices of the components the mode does not assign.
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
    cut_short: bool = False
    iterations: int = 0
    unreachable: tuple[str, ...] = ()
    unassigned: tuple[int, ...] = ()

    @property
    def at_limit(self) -> NDArray[np.int8]:
        """(N, 4) int8: -1 / +1 at the lower / upper bound, 0 elsewhere and for fixed inputs."""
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

    @property
    def dropped(self) -> tuple[str, ...]:
        """Names of the components the mode does not assign whose target the answer
        misses by more than :data:`EXACT_TOLERANCE` (VT-CCAP: fx, fy)."""
        return tuple(
            COMPONENT_NAMES[i]
            for i in self.unassigned
            if not abs(self.target_wrench[i] - self.achieved_wrench[i]) <= EXACT_TOLERANCE
        )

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
            'cut_short': self.cut_short,
            'iterations': self.iterations,
            'unreachable': list(self.unreachable),
            'dropped': list(self.dropped),
            'active_limits': self.active_limits(),
        }


def _pseudo_inverse_and_rank(matrix: NDArray[np.float64]) -> tuple[NDArray[np.float64], int]:
    """``np.linalg.pinv(matrix, rcond=RANK_RELATIVE_TOLERANCE)`` and
    ``np.linalg.matrix_rank(matrix)``, to the bit, from one SVD instead of two."""
    u, singular, vt = np.linalg.svd(matrix, full_matrices=False)
    largest = singular.max(initial=0.0)
    rank = int(np.count_nonzero(singular > largest * max(matrix.shape) * np.finfo(matrix.dtype).eps))
    kept = singular > RANK_RELATIVE_TOLERANCE * largest
    inverse = np.divide(1.0, singular, where=kept, out=np.zeros_like(singular))
    return np.matmul(vt.T, inverse[:, None] * u.T), rank


class FastPathArrays(NamedTuple):
    """What :meth:`Allocator.allocate` passes to :func:`.kernels.minimum_norm_allocation`
    (its fast path, without rate limits) and the fixed inputs it writes into the commands
    after it: the allocator's own arrays, not to be written to.

    Attributes:
        rows, w0, pinv, range_gap, r0, lower, upper, free, gain, effectiveness: the
            kernel's arguments of those names (``lower``, ``upper`` the free inputs' box).
        template: (4N,) the ``full`` the kernel starts from (the fixed inputs' wrenches).
        fixed_columns: (F,) the fixed (failed or stuck) entries ``4 i + j`` of the commands.
        fixed_inputs: (F,) their values (N or rad).
    """

    rows: NDArray[np.int64]
    w0: NDArray[np.float64]
    pinv: NDArray[np.float64]
    range_gap: NDArray[np.float64]
    r0: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    free: NDArray[np.int64]
    gain: NDArray[np.float64]
    effectiveness: NDArray[np.float64]
    template: NDArray[np.float64]
    fixed_columns: NDArray[np.int64]
    fixed_inputs: NDArray[np.float64]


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
        max_solve_time: time budget of one allocation (s, > 0), or None for none
            (a flight loop wants one: :data:`DEFAULT_MAX_SOLVE_TIME`).
        max_iterations: iteration budget of one allocation's cascade (>= 1).

    Raises:
        ModelError: a weight not finite and > 0, a preferred input not finite, a budget
            not > 0, bad mode or priorities.
    """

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
        max_solve_time: float | None = None,
        max_iterations: int = DEFAULT_MAX_ITERATIONS,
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
        self._unassigned = tuple(i for i in range(6) if i not in ALLOCATED_COMPONENTS[self.mode])
        self.wrench_weights = _positive(wrench_weights, np.ones(6), (6,), 'wrench_weights')
        input_default = 1.0 / np.array([module.thrust_range, module.vane_limit, module.vane_limit, module.vane_limit])
        self.input_weights = _per_module(input_weights, input_default, n, 'input_weights', positive=True)
        hover = self.hover_commands()
        self.preferred = _per_module(preferred, hover[0], n, 'preferred', positive=False)
        self.rate_limits = rate_limits if rate_limits is not None else RateLimits()
        if max_solve_time is not None:
            max_solve_time = finite_number(max_solve_time, 'max_solve_time')
            if not max_solve_time > 0:
                raise ModelError(f'max_solve_time must be > 0 s (or None), got {max_solve_time!r}')
        if isinstance(max_iterations, bool) or not isinstance(max_iterations, int) or max_iterations < 1:
            raise ModelError(f'max_iterations must be an integer >= 1, got {max_iterations!r}')
        self.max_solve_time = max_solve_time
        self.max_iterations = max_iterations
        self._fixed: dict[int, float] = {}  # column of w_bar -> fixed wrench value
        self._failed_modules: tuple[int, ...] = ()
        self._failed_commands = np.zeros((0, ACTUATORS_PER_MODULE))
        self._stuck: dict[tuple[int, int], float] = {}
        self._previous = vehicle.hover_module_wrench()
        self._n_levels = len(self.levels)
        #: Whether the last answer was the fast path's: then the next allocation tries
        #: it alone first (:func:`.kernels.minimum_norm_allocation`, the cheaper call).
        self._inside = True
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

    def fast_path_arrays(self) -> FastPathArrays:
        """The arrays of the fast path as :meth:`allocate` uses them (see :class:`FastPathArrays`)."""
        if self._free is None:  # nothing fixed (the fixed columns are only built with a failure)
            columns, inputs = np.zeros(0, dtype=np.int64), np.zeros(0)
        else:
            columns, inputs = self._fixed_columns.astype(np.int64, copy=False), self._fixed_inputs
        return FastPathArrays(
            self._rows, self._w0, self._pinv, self._range_gap, self._r0, self._free_lower, self._free_upper,
            self._free_index, self._gain, self._fa, self._fixed_template, columns, inputs,
        )  # fmt: skip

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
        """Allocate a body wrench (6,) FRD ``[fx, fy, fz, tx, ty, tz]`` (N, N m): the
        steps of the module docstring, in order.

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
        residual, method, phase, iterations, free_target = NOT_IN_BOX, FAST_PATH_METHOD, FINISHED, 0, None
        if self._inside:
            residual = minimum_norm_allocation(
                target, *self._fast_head, lower, upper, *self._fast_tail, full, commands, achieved
            )
        if residual == NOT_IN_BOX:
            free_target, progress = self._free_target, self._progress
            residual = cascade_allocation(
                target,
                *self._fast_head,
                lower,
                upper,
                *self._fast_tail,
                self._target_centre,
                self._far_reach,
                self._fixed_wrench,
                self._scaled_b,
                self._row_weights,
                self._row_levels,
                self._n_levels,
                self._x_preferred,
                self._scale,
                self._previous,
                self.max_iterations,
                math.inf if self.max_solve_time is None else start + self.max_solve_time,
                full,
                commands,
                achieved,
                free_target,
                progress,
            )
            phase, iterations = progress.tolist()
            if iterations > 0:
                method = CASCADE_METHOD
            if residual == SOLVE_FAILED:
                method, phase = FALLBACK_METHOD, FINISHED
                w = self._fallback(free_target, lower, upper)
                residual = write_answer(
                    w, self._free_index, self._gain, self._fa, target, self._rows, full, commands, achieved
                )
        if residual == NOT_FINITE:
            raise ModelError(f'wrench must be 6 finite numbers, got {target.tolist()!r}')
        self._inside = method == FAST_PATH_METHOD
        status = AllocationStatus.EXACT
        unreachable: tuple[str, ...] = ()
        if residual > EXACT_TOLERANCE:
            if free_target is None:  # the fast path's answer, within rounding of the tolerance
                free_target = target[self._target_index] - self._fixed_wrench
            status, unreachable = self._shortfall(free_target, achieved)
        if self._free is not None:
            commands.reshape(-1)[self._fixed_columns] = self._fixed_inputs  # exactly as set, no round trip through K
        self._previous = full
        # Positional: keyword arguments cost 0.5 us more per allocation (N = 3: a tenth).
        return AllocationResult(
            status,
            commands,
            full,
            achieved,
            target,
            residual,
            time.perf_counter() - start,
            method,
            (lower, upper, self._free),
            phase != FINISHED,
            iterations,
            unreachable,
            self._unassigned,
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
    def _shortfall(
        self, t: NDArray[np.float64], achieved: NDArray[np.float64]
    ) -> tuple[AllocationStatus, tuple[str, ...]]:
        """(status, unreachable components) of an answer that misses the target ``t``
        (free-input coordinates): ``out_of_range`` if the same cascade without the box
        achieves what the answer achieves, else ``saturated``."""
        if self._out_of_range is None:
            return AllocationStatus.SATURATED, ()
        gap = self._out_of_range @ t
        unreachable = tuple(
            COMPONENT_NAMES[int(self._rows[k])] for k in range(gap.shape[0]) if abs(gap[k]) > EXACT_TOLERANCE
        )
        made = achieved[self._target_index] - self._fixed_wrench
        if _norm(made - (t - gap)) <= EXACT_TOLERANCE:
            return AllocationStatus.OUT_OF_RANGE, unreachable
        return AllocationStatus.SATURATED, unreachable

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

    def _bounds(self, dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Box on the free wrench components, limited by the rates over ``dt``."""
        _check_dt(dt)
        step = np.tile(self.rate_limits.max_input_step(float(dt)), self.n_modules) * self._gain
        previous = self._previous if self._free is None else self._previous[self._free]
        if self._free is not None:
            step = step[self._free]
        return limited_box(self._free_lower, self._free_upper, previous, step)

    def _rebuild_fixed(self) -> None:
        fixed: dict[int, float] = {}
        for k, i in enumerate(self._failed_modules):
            for j in range(ACTUATORS_PER_MODULE):
                fixed[ACTUATORS_PER_MODULE * i + j] = float(self._failed_commands[k, j])
        for (i, j), value in self._stuck.items():
            fixed.setdefault(ACTUATORS_PER_MODULE * i + j, value)
        if len(fixed) == self._gain.shape[0]:
            raise ModelError('every input is failed or stuck: nothing left to allocate')
        scaled = {c: v * self._gain[c] for c, v in fixed.items()}
        if scaled == self._fixed:  # the same inputs at the same values: nothing to set up again
            return
        self._fixed = scaled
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
        m, n = b.shape
        self._free_lower = self._lower[free].copy()
        self._free_upper = self._upper[free].copy()
        box_half = (self._free_upper - self._free_lower) / 2
        self._target_centre = b @ ((self._free_lower + self._free_upper) / 2) + self._fixed_wrench
        self._far_reach = FAR_TARGET_FACTOR * float((np.abs(b) @ box_half).max())
        weights = (self.input_weights.reshape(-1) / self._gain)[free]  # W_u per unit of w (eq. 3)
        preferred = (self.preferred.reshape(-1) * self._gain)[free]
        self._preferred_free = preferred
        # Fast path: w = w_pref + D (B D)^+ (t - B w_pref), D = W_u^-1 (weighted minimum
        # norm), precomputed as w = w_0 + P t with w_0 = w_pref - P (B w_pref + fixed wrench).
        scale = 1.0 / weights
        pinv, rank = _pseudo_inverse_and_rank(b * scale)
        self._pinv = scale[:, None] * pinv
        self._w0 = preferred - self._pinv @ (b @ preferred + self._fixed_wrench)
        # B w - t = r_0 + range_gap t; checked only when B lacks full row rank (0 rows: no check).
        self._range_gap = b @ self._pinv - np.eye(m) if rank < m else np.zeros((0, m))
        self._free_index = free.astype(np.int64)
        self._r0 = b @ self._w0 + self._fixed_wrench
        # The cascade works on x = W_u w: B_x = B W_u^-1, the box and w_pref scaled alike.
        position = {int(c): k for k, c in enumerate(self._rows)}  # wrench component -> row of b
        self._row_levels = np.empty(m, dtype=np.int64)  # the priority level of each row
        for k, level in enumerate(self.levels):
            self._row_levels[[position[c] for c in level]] = k
        self._row_weights = np.ascontiguousarray(self.wrench_weights[self._rows])
        self._scale = weights
        self._scaled_b = np.ascontiguousarray(b * scale)
        self._x_preferred = preferred * weights
        self._free_target = np.empty(m)  # work arrays of the cascade route, read right after
        self._progress = np.zeros(2, dtype=np.int64)
        self._out_of_range = None if rank == m else np.eye(m) - self._unbounded_cascade_map()
        # The fast path's arguments both kernels take, before and after the box (lower, upper).
        self._fast_head = (self._rows, self._w0, self._pinv, self._range_gap, self._r0)
        self._fast_tail = (self._free_index, self._gain, self._fa, EXACT_TOLERANCE)

    def _unbounded_cascade_map(self) -> NDArray[np.float64]:
        """(m, m) the map t -> B w of the cascade without the box (linear in t): column j
        is what the cascade achieves for the unit target e_j."""
        m, n = self._scaled_b.shape
        infinite = np.full(n, math.inf)
        ones, zeros = np.ones(n), np.zeros(n)
        levels = (self._row_weights, self._row_levels, len(self.levels))
        achieved = np.empty((m, m))
        for j in range(m):
            x = np.empty(n)
            unit = np.zeros(m)
            unit[j] = 1.0
            progress = np.zeros(2, dtype=np.int64)
            state = np.empty(n, np.int8)
            solve_cascade(
                self._scaled_b,
                *levels,
                unit,
                -infinite,
                infinite,
                zeros,
                ones,
                zeros,
                x,
                state,
                progress,
                100,
                math.inf,
            )
            achieved[:, j] = self._scaled_b @ x
        return achieved


def _check_dt(dt: float) -> None:
    if not (math.isfinite(dt) and dt > 0):
        raise ModelError(f'dt must be a finite number > 0, got {dt!r}')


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
