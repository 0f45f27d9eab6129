"""Hover margins after a failure: a lost module, a stuck actuator, the worst case ("N-1 margin").

A failure fixes some entries of the stacked module wrenches ``w_bar`` (eq. 6). The set
the others can still produce is the zonotope of the remaining columns of B_FA over
their box, shifted by ``B_fixed w_fixed``: exactly ``B_FA`` over the box of eq. (6)
with ``lower = upper = w_fixed`` on the fixed entries (:func:`box_with_fixed`); the
zonotope tools drop the zero-width generators and move the centre. Hover after the
failure is feasible iff the hover wrench of eq. (21) lies in that set (the same
exact test as :func:`modular_vtol_model.analysis.hover.hover_feasibility`), and the margins
are the signed distances of :mod:`modular_vtol_model.analysis.zonotope` (the ACAI of Du et al.).
Rank checks are not enough: a vehicle can keep rank B_FA = 6 after a failure and
still be unable to hover (ACAI's hexacopter); only margins show it.

Failure values (:class:`FailureValue`), in module inputs ``u = [T, alpha_x, alpha_y,
alpha_z]`` (eq. 3):

* ``thrust_lost``: the fan stops, ``T = 0``. The vane forces scale with T (eq. 2),
  so the whole module wrench is zero: ``w_i = 0``. A lost vane produces no force
  (``alpha = 0``). Physically the likeliest failure of a ducted fan. Note that the
  thrust box of eq. (4) is centred at T_hov, so T = 0 lies outside it.
* ``stuck_at_hover``: the input freezes at its hover value, ``u_i = [T_hov, 0, 0, 0]``
  ("zero thrust change"): the module still carries its share of the weight but
  can no longer correct anything.

The allocator's failure mode (``Allocator.set_failed_modules(modules, commands)``,
``set_stuck_actuator``) takes the same fixed inputs (:meth:`Failure.allocator_commands`),
so its ``status`` on the hover wrench agrees with :attr:`FailureMargins.feasible`.

>>> import numpy as np
>>> from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
>>> triangle = ring(PROTOTYPE_MODULE, 3, 0.7)
>>> report = failure_analysis(triangle, FailureValue.STUCK_AT_HOVER)
>>> round(report.intact.wrench_margin, 4), round(report.n_minus_1_margin, 4), report.all_survive
(1.184, 0.0, True)
>>> lost = failure_analysis(triangle, 'thrust_lost')
>>> lost.all_survive, lost.worst.failure.label           # two fans cannot lift 4.5 kg
(False, 'module 0 thrust lost')
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from modular_vtol_model.analysis.zonotope import Zonotope
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.module import stacked_gain
from modular_vtol_model.model.validation import finite_vector
from modular_vtol_model.model.vehicle import Vehicle

#: Inputs (and wrench entries) per module: ``[T, alpha_x, alpha_y, alpha_z]`` / ``[T, Fx, Fy, tau_z]``.
INPUTS_PER_MODULE = 4

#: Margins within this of the smallest (N, N m) count as tied for the worst case, which
#: is then the first listed: symmetric formations tie up to round-off (~1e-14).
TIE_TOLERANCE = 1e-9

#: Names of a module's inputs, in the order of ``u`` (as the allocator names them).
ACTUATOR_NAMES = ('thrust', 'vane_x', 'vane_y', 'vane_z')


class FailureValue(StrEnum):
    """What a failed input does (see the module docstring)."""

    #: T = 0: the module wrench is zero (vane forces scale with T); a lost vane gives alpha = 0.
    THRUST_LOST = 'thrust_lost'
    #: The input freezes at hover: T = T_hov, alpha = 0.
    STUCK_AT_HOVER = 'stuck_at_hover'


def parse_failure_value(value: str | FailureValue) -> FailureValue:
    """A :class:`FailureValue` from its name; ModelError naming the choices otherwise."""
    try:
        return FailureValue(value)
    except ValueError:
        known = ', '.join(v.value for v in FailureValue)
        raise ModelError(f'unknown failure value {value!r} (known: {known})') from None


@dataclass(frozen=True)
class Failure:
    """A set of failed modules and/or one stuck actuator, with the failure value.

    Attributes:
        modules: failed modules (all four inputs fixed).
        actuator: (module, input index 0-3) of a stuck actuator, or None.
        value: what the failed inputs do.
    """

    modules: tuple[int, ...] = ()
    actuator: tuple[int, int] | None = None
    value: FailureValue = FailureValue.THRUST_LOST

    def __post_init__(self) -> None:
        modules = tuple(int(i) for i in self.modules)
        if len(set(modules)) != len(modules):
            raise ModelError(f'a module is listed twice as failed: {modules}')
        object.__setattr__(self, 'modules', modules)
        if self.actuator is not None:
            i, j = self.actuator
            object.__setattr__(self, 'actuator', (int(i), int(j)))
        object.__setattr__(self, 'value', parse_failure_value(self.value))

    @property
    def label(self) -> str:
        """E.g. ``'module 1 thrust lost'``, ``'module 0 vane_y stuck at hover'``."""
        what = 'thrust lost' if self.value is FailureValue.THRUST_LOST else 'stuck at hover'
        parts = []
        if self.modules:
            word = 'module' if len(self.modules) == 1 else 'modules'
            parts.append(f"{word} {'+'.join(str(i) for i in self.modules)}")
        if self.actuator is not None:
            i, j = self.actuator
            name = ACTUATOR_NAMES[j]
            if self.value is FailureValue.THRUST_LOST and j > 0:
                what = 'lost'
            parts.append(f'module {i} {name}')
        return ' and '.join(parts) + f' {what}' if parts else 'intact'

    def fixed_inputs(self, vehicle: Vehicle) -> dict[int, float]:
        """Entry of ``u`` (column 4 i + j of B_FA) -> fixed input value (N or rad).

        A thrust actuator lost at T = 0 also silences its module's vanes (eq. 2).
        """
        n = vehicle.n_modules
        hover = np.array([vehicle.hover_thrust, 0.0, 0.0, 0.0])
        lost = self.value is FailureValue.THRUST_LOST
        fixed: dict[int, float] = {}
        for i in self.modules:
            if not 0 <= i < n:
                raise ModelError(f'module index {i} out of range 0..{n - 1}')
            for j in range(INPUTS_PER_MODULE):
                fixed[INPUTS_PER_MODULE * i + j] = 0.0 if lost else float(hover[j])
        if self.actuator is not None:
            i, j = self.actuator
            if not (0 <= i < n and 0 <= j < INPUTS_PER_MODULE):
                raise ModelError(f'actuator {self.actuator} out of range (module 0..{n - 1}, input 0..3)')
            if lost and j == 0:
                for k in range(INPUTS_PER_MODULE):
                    fixed[INPUTS_PER_MODULE * i + k] = 0.0
            else:
                fixed.setdefault(INPUTS_PER_MODULE * i + j, 0.0 if lost else float(hover[j]))
        return fixed

    def fixed_wrench(self, vehicle: Vehicle) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """(columns (k,), fixed entries of w_bar (k,)): ``w = K(T_hov) u`` (eq. 3)."""
        fixed = self.fixed_inputs(vehicle)
        columns = np.array(sorted(fixed), dtype=np.int64)
        gain = stacked_gain(vehicle.module, vehicle.hover_thrust, vehicle.n_modules)
        values = np.array([fixed[c] for c in columns]) * gain[columns] if columns.size else np.zeros(0)
        return columns, values

    def allocator_commands(
        self, vehicle: Vehicle
    ) -> tuple[tuple[int, ...], NDArray[np.float64], list[tuple[int, int, float]]]:
        """Arguments for the allocator's failure mode: ``(modules, commands (k, 4),
        [(module, actuator, value), ...])`` for ``set_failed_modules(modules, commands)``
        and ``set_stuck_actuator(module, actuator, value)``; inputs in N and rad."""
        fixed = self.fixed_inputs(vehicle)
        per = INPUTS_PER_MODULE
        whole = sorted({c // per for c in fixed if all(per * (c // per) + k in fixed for k in range(per))})
        commands = np.array([[fixed[per * i + k] for k in range(per)] for i in whole]).reshape(len(whole), per)
        stuck = [(c // per, c % per, v) for c, v in sorted(fixed.items()) if c // per not in whole]
        return tuple(whole), commands, stuck


def box_with_fixed(
    lower: ArrayLike, upper: ArrayLike, columns: ArrayLike, values: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The box ``[lower, upper]`` with ``lower = upper = values`` on ``columns`` (copies).

    The fixed value may lie outside the original box (a stopped fan, T = 0 < T_hov - T_bar).
    """
    lo = np.array(lower, dtype=float)
    hi = np.array(upper, dtype=float)
    cols = np.asarray(columns, dtype=np.int64)
    vals = np.asarray(values, dtype=float)
    if cols.shape != vals.shape:
        raise ModelError('one fixed value per fixed column is required')
    if not np.all(np.isfinite(vals)):
        raise ModelError('fixed values must be finite')
    lo[cols] = vals
    hi[cols] = vals
    return lo, hi


def failed_box(vehicle: Vehicle, failure: Failure) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Omega_w_bar (eq. 6) with the failure's entries fixed, each (4N,)."""
    lower, upper = vehicle.wrench_box()
    return box_with_fixed(lower, upper, *failure.fixed_wrench(vehicle))


@dataclass(frozen=True)
class FailureMargins:
    """Hover of eq. (21) after a failure, at level attitude.

    Attributes:
        failure: what failed (``Failure()`` for the intact vehicle).
        feasible: the hover wrench is still jointly attainable (exact, eq. 23).
        force_margin: signed distance of f_c* to the boundary of the remaining Phi_f (N).
        torque_margin: the same for tau_c* in Phi_tau (N m).
        wrench_margin: signed distance in the 6-D set (mixed N / N m); 0 for an
            attainable wrench when the remaining set has no 6-D interior.
        wrench_margin_relative: the same inside the set's affine hull.
        wrench_dimension: dimension of the remaining 6-D set (rank of the free columns).
        wrench_margin_exact: False when the 6-D inside distance is an upper bound
            (too many facets, see :attr:`Zonotope.exact_margin`).
    """

    failure: Failure
    feasible: bool
    force_margin: float
    torque_margin: float
    wrench_margin: float
    wrench_margin_relative: float
    wrench_dimension: int
    wrench_margin_exact: bool

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready entry."""
        f = self.failure
        return {
            'label': f.label,
            'modules': list(f.modules),
            'actuator': (
                None if f.actuator is None else {'module': f.actuator[0], 'input': ACTUATOR_NAMES[f.actuator[1]]}
            ),
            'value': str(f.value),
            'can_hover': self.feasible,
            'force_margin': self.force_margin + 0.0,
            'torque_margin': self.torque_margin + 0.0,
            'wrench_margin': self.wrench_margin + 0.0,
            'wrench_margin_relative': self.wrench_margin_relative + 0.0,
            'wrench_set_dimension': self.wrench_dimension,
            'wrench_margin_exact': self.wrench_margin_exact,
        }


def failure_margins(
    vehicle: Vehicle,
    failure: Failure,
    disturbance_force: ArrayLike = (0.0, 0.0, 0.0),
    disturbance_torque: ArrayLike = (0.0, 0.0, 0.0),
) -> FailureMargins:
    """Hover feasibility and margins of ``vehicle`` (payload via ``with_payload``) after
    ``failure``, under f_d (inertial NED, N) and tau_d (body FRD, N m)."""
    wrench = vehicle.hover_wrench(
        finite_vector(disturbance_force, 3, 'disturbance force'),
        finite_vector(disturbance_torque, 3, 'disturbance torque'),
    )
    lower, upper = failed_box(vehicle, failure)
    joint = Zonotope.from_box(vehicle.fa_matrix, lower, upper)
    forces = Zonotope.from_box(vehicle.force_matrix, lower, upper)
    torques = Zonotope.from_box(vehicle.torque_matrix, lower, upper)
    return FailureMargins(
        failure=failure,
        feasible=joint.contains(wrench),
        force_margin=forces.signed_distance(wrench[:3]),
        torque_margin=torques.signed_distance(wrench[3:]),
        wrench_margin=joint.signed_distance(wrench),
        wrench_margin_relative=joint.signed_distance(wrench, relative=True),
        wrench_dimension=joint.dimension,
        wrench_margin_exact=joint.exact_margin,
    )


def single_failures(
    vehicle: Vehicle, value: str | FailureValue, actuators: bool = True, pairs: bool = False
) -> list[Failure]:
    """Every single module failure, then (``actuators``) every single stuck actuator,
    then (``pairs``) every pair of failed modules, all with ``value``.

    Under ``thrust_lost`` a lost thrust actuator is the lost module, so only the vanes
    are listed as single actuators.
    """
    kind = parse_failure_value(value)
    n = vehicle.n_modules
    cases = [Failure(modules=(i,), value=kind) for i in range(n)]
    if actuators:
        first = 1 if kind is FailureValue.THRUST_LOST else 0
        cases += [Failure(actuator=(i, j), value=kind) for i in range(n) for j in range(first, INPUTS_PER_MODULE)]
    if pairs:
        cases += [Failure(modules=pair, value=kind) for pair in itertools.combinations(range(n), 2)]
    return cases


@dataclass(frozen=True)
class FailureAnalysis:
    """Margins of the intact vehicle and of each failure.

    Attributes:
        value: the failure value used.
        intact: margins without failure.
        cases: one entry per failure of :func:`single_failures`.
        n_minus_1_margin: smallest ``wrench_margin`` over the single failures (modules
            and actuators; mixed N / N m). Negative: some single failure loses hover.
        worst: the single failure attaining it.
        n_minus_2_margin: the same over module pairs, None unless pairs were analysed.
    """

    value: FailureValue
    intact: FailureMargins
    cases: list[FailureMargins]
    n_minus_1_margin: float
    worst: FailureMargins
    n_minus_2_margin: float | None

    @property
    def single(self) -> list[FailureMargins]:
        """The single failures (one module or one actuator)."""
        return [c for c in self.cases if len(c.failure.modules) <= 1]

    @property
    def all_survive(self) -> bool:
        """Whether the vehicle can hover after every single failure."""
        return all(c.feasible for c in self.single)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: ``failure_value``, ``n_minus_1_margin``, ``n_minus_1_worst``,
        ``survives_every_single_failure``, ``n_minus_2_margin``, ``intact``, ``failures``."""
        return {
            'failure_value': str(self.value),
            'n_minus_1_margin': self.n_minus_1_margin + 0.0,
            'n_minus_1_worst': self.worst.failure.label,
            'survives_every_single_failure': self.all_survive,
            'n_minus_2_margin': None if self.n_minus_2_margin is None else self.n_minus_2_margin + 0.0,
            'intact': self.intact.as_dict(),
            'failures': [c.as_dict() for c in self.cases],
        }


def failure_analysis(
    vehicle: Vehicle,
    value: str | FailureValue = FailureValue.THRUST_LOST,
    disturbance_force: ArrayLike = (0.0, 0.0, 0.0),
    disturbance_torque: ArrayLike = (0.0, 0.0, 0.0),
    actuators: bool = True,
    pairs: bool = False,
) -> FailureAnalysis:
    """Hover margins of ``vehicle`` intact and after each failure of :func:`single_failures`."""
    kind = parse_failure_value(value)
    intact = failure_margins(vehicle, Failure(value=kind), disturbance_force, disturbance_torque)
    cases = [
        failure_margins(vehicle, f, disturbance_force, disturbance_torque)
        for f in single_failures(vehicle, kind, actuators, pairs)
    ]
    single = [c for c in cases if len(c.failure.modules) <= 1]
    smallest = min(c.wrench_margin for c in single)
    worst = next(c for c in single if c.wrench_margin <= smallest + TIE_TOLERANCE)
    double = [c.wrench_margin for c in cases if len(c.failure.modules) == 2]
    return FailureAnalysis(
        value=kind,
        intact=intact,
        cases=cases,
        n_minus_1_margin=smallest,
        worst=worst,
        n_minus_2_margin=min(double) if double else None,
    )


def n_minus_1_module_margin(
    vehicle: Vehicle,
    value: str | FailureValue = FailureValue.THRUST_LOST,
    disturbance_force: ArrayLike = (0.0, 0.0, 0.0),
    disturbance_torque: ArrayLike = (0.0, 0.0, 0.0),
) -> float:
    """Smallest 6-D hover margin over the single *module* failures only (no stuck
    actuators): the design search's ``n_minus_1_margin`` objective, N zonotopes."""
    cases = single_failures(vehicle, value, actuators=False)
    return min(failure_margins(vehicle, f, disturbance_force, disturbance_torque).wrench_margin for f in cases)


__all__ = [
    'ACTUATOR_NAMES',
    'Failure',
    'FailureAnalysis',
    'FailureMargins',
    'FailureValue',
    'box_with_fixed',
    'failed_box',
    'failure_analysis',
    'failure_margins',
    'n_minus_1_module_margin',
    'parse_failure_value',
    'single_failures',
]
