"""Attainable sets of a vehicle (eq. 14) and hover under disturbances and payload (eqs. 21-24).

All sets are zonotopes (:mod:`modular_vtol_model.analysis.zonotope`): images of the box
``Omega_w_bar`` (eq. 6), which depends on ``T_hov = M_m g / N`` and hence on the
payload. Frames are the paper's (body FRD; the disturbance force is inertial NED, equal
to body at the level hover attitude R = I).

Hover (eq. 21) needs the wrench ``[f_c*; tau_c*] = [-M_m g e3 - f_d; -tau_d]`` to be
attainable. Exact test (docs/model.md): it lies in the 6-D set ``B_FA(Omega_w_bar)``,
equivalently ``f_c* in Phi_f(tau_c*)`` (eq. 23). Eq. (22), ``f_c* in Phi_f and
tau_c* in Phi_tau``, is only necessary, even when rank B_FA = 6.

>>> import numpy as np
>>> from modular_vtol_model.model.module import ModuleParams
>>> from modular_vtol_model.model.vehicle import Vehicle
>>> m = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.204, k_lift_yaw=0.082)
>>> stack = Vehicle.from_formation(m, psi=[0, 0], r=[0, 0], h=[0.7, -0.7])
>>> report = hover_feasibility(stack, disturbance_force=[2.2, 0.0, 0.0])
>>> report.necessary_condition, report.feasible    # eq. (22) holds, yet it cannot hover
(True, False)
>>> round(report.force_margin, 4), round(report.torque_margin, 4)
(0.2007, 0.965)
>>> round(max_disturbance_force(stack, [1.0, 0.0, 0.0]), 4)    # N, along +x (NED)
2.1006
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linprog

from modular_vtol_model.analysis.zonotope import Zonotope
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.validation import finite_number, finite_vector
from modular_vtol_model.model.vehicle import Payload, Vehicle

#: Relative resolution of the payload bisection (fraction of the search limit): far
#: below any payload mass tolerance anybody builds to.
PAYLOAD_RESOLUTION = 1e-6

#: Coarse masses tried before bisecting, to bracket the first loss of feasibility
#: (feasibility need not be monotonic in the payload mass: the centre of mass moves).
PAYLOAD_SCAN_POINTS = 64

#: Default payload search limit, in multiples of the modules' own mass.
PAYLOAD_LIMIT_FACTOR = 10.0

#: The box centre (every module at T_hov, vanes centred) produces the hover wrench when
#: B_FA w_bar equals it to this fraction of the weight: round-off of a 4N-term sum is
#: ~1e-16 N per term, and the LP it replaces is feasible to ~1e-9 of the weight.
CENTRE_HOVER_TOLERANCE = 1e-12


def force_set(vehicle: Vehicle) -> Zonotope:
    """Phi_f = B_f(Omega_w_bar) (eq. 14): attainable forces, body FRD (N)."""
    lower, upper = vehicle.wrench_box()
    return Zonotope.from_box(vehicle.force_matrix, lower, upper)


def torque_set(vehicle: Vehicle) -> Zonotope:
    """Phi_tau = B_tau(Omega_w_bar) (eq. 14): attainable torques about the centre of mass,
    body FRD (N m)."""
    lower, upper = vehicle.wrench_box()
    return Zonotope.from_box(vehicle.torque_matrix, lower, upper)


def wrench_set(vehicle: Vehicle) -> Zonotope:
    """B_FA(Omega_w_bar): jointly attainable [force; torque] (6-D, N and N m)."""
    lower, upper = vehicle.wrench_box()
    return Zonotope.from_box(vehicle.fa_matrix, lower, upper)


def vt_set(vehicle: Vehicle) -> Zonotope:
    """B_VT(Omega_w_bar): jointly attainable [f_z; torque] (4-D, N and N m), VT-CCAP (11)."""
    lower, upper = vehicle.wrench_box()
    return Zonotope.from_box(vehicle.vt_matrix, lower, upper)


# ----- eq. (23): the forces attainable while producing a given torque ----------------------
def _box_lp(
    vehicle: Vehicle, rows: list[NDArray[np.float64]], rhs: list[NDArray[np.float64]], cost: NDArray[np.float64]
) -> tuple[bool, float]:
    """LP over w_bar in Omega_w_bar (eq. 6) with ``rows[k] @ w = rhs[k]``: (feasible, min cost.w)."""
    lower, upper = vehicle.wrench_box()
    result = linprog(
        cost, A_eq=np.vstack(rows), b_eq=np.concatenate(rhs), bounds=np.column_stack([lower, upper]), method='highs-ds'
    )
    if result.status == 2:
        return False, math.nan
    if result.status != 0:
        raise ModelError(f'attainability LP failed: {result.message}')
    return True, float(result.fun)


def _slice_lp(
    vehicle: Vehicle, torque: NDArray[np.float64], cost: NDArray[np.float64], force: NDArray[np.float64] | None
) -> tuple[bool, float]:
    """LP over w_bar in Omega_w_bar with B_tau w = torque (and B_f w = force if given):
    (feasible, min cost.w)."""
    rows = [vehicle.torque_matrix] + ([] if force is None else [vehicle.force_matrix])
    rhs = [torque] + ([] if force is None else [force])
    return _box_lp(vehicle, rows, rhs, cost)


def force_attainable(vehicle: Vehicle, force: ArrayLike) -> bool:
    """Whether ``force`` is in Phi_f (eq. 14), by one LP: no facets, so it suits vehicles
    of any size (:meth:`Zonotope.contains` enumerates generator pairs first)."""
    f = finite_vector(force, 3, 'force')
    return _box_lp(vehicle, [vehicle.force_matrix], [f], np.zeros(4 * vehicle.n_modules))[0]


def torque_attainable(vehicle: Vehicle, torque: ArrayLike) -> bool:
    """Whether ``torque`` is in Phi_tau (eq. 14), by one LP (see :func:`force_attainable`)."""
    tau = finite_vector(torque, 3, 'torque')
    return _box_lp(vehicle, [vehicle.torque_matrix], [tau], np.zeros(4 * vehicle.n_modules))[0]


def force_slice_contains(vehicle: Vehicle, torque: ArrayLike, force: ArrayLike) -> bool:
    """Whether ``force`` is in Phi_f(tau*) (eq. 23): producible together with ``torque``.

    Decided by an LP on w_bar; equivalent to ``[force; torque]`` in :func:`wrench_set`.
    """
    tau = finite_vector(torque, 3, 'torque')
    f = finite_vector(force, 3, 'force')
    return _slice_lp(vehicle, tau, np.zeros(4 * vehicle.n_modules), f)[0]


def force_slice_support(vehicle: Vehicle, torque: ArrayLike, direction: ArrayLike) -> float | None:
    """Support function of Phi_f(tau*) (eq. 23) in ``direction`` (N per unit of direction);
    None when ``torque`` is not attainable at all."""
    tau = finite_vector(torque, 3, 'torque')
    d = finite_vector(direction, 3, 'direction')
    feasible, value = _slice_lp(vehicle, tau, -(d @ vehicle.force_matrix), None)
    return -value if feasible else None


# ----- hover (eqs. 21-24) ---------------------------------------------------------------------
@dataclass(frozen=True)
class HoverFeasibility:
    """Hover of eq. (21) under a disturbance, at level attitude.

    Attributes:
        feasible: the exact answer: the hover wrench is jointly attainable (eq. 23).
        force_in_set: f_c* in Phi_f.
        torque_in_set: tau_c* in Phi_tau.
        necessary_condition: eq. (22), both of the above; necessary, not sufficient.
        hover_wrench: (6,) [f_c* (N); tau_c* (N m)], body FRD (eq. 21).
        force_margin: signed distance of f_c* to the boundary of Phi_f (N).
        torque_margin: signed distance of tau_c* to the boundary of Phi_tau (N m).
        wrench_margin: signed distance in the 6-D set (mixed N / N m; 0 for an attainable
            wrench of a vehicle with rank B_FA < 6, which has no 6-D interior).
        wrench_margin_relative: the same inside the set's affine hull.
        wrench_dimension: dimension of the 6-D set's affine hull (rank B_FA).
        vt_margin: signed distance of [f_z*; tau_c*] in the 4-D set of B_VT (mixed units).
    """

    feasible: bool
    force_in_set: bool
    torque_in_set: bool
    necessary_condition: bool
    hover_wrench: NDArray[np.float64]
    force_margin: float
    torque_margin: float
    wrench_margin: float
    wrench_margin_relative: float
    wrench_dimension: int
    vt_margin: float


def hover_feasibility(
    vehicle: Vehicle,
    disturbance_force: ArrayLike = (0.0, 0.0, 0.0),
    disturbance_torque: ArrayLike = (0.0, 0.0, 0.0),
) -> HoverFeasibility:
    """Hover feasibility and margins under (f_d, tau_d) (eqs. 21-23); payload via
    ``vehicle.with_payload``. f_d is inertial NED (N), tau_d body FRD (N m)."""
    f_d = finite_vector(disturbance_force, 3, 'disturbance force')
    tau_d = finite_vector(disturbance_torque, 3, 'disturbance torque')
    wrench = vehicle.hover_wrench(f_d, tau_d)
    forces, torques, joint = force_set(vehicle), torque_set(vehicle), wrench_set(vehicle)
    force_in, torque_in = forces.contains(wrench[:3]), torques.contains(wrench[3:])
    relative = joint.signed_distance(wrench, relative=True)
    return HoverFeasibility(
        feasible=joint.contains(wrench),
        force_in_set=force_in,
        torque_in_set=torque_in,
        necessary_condition=force_in and torque_in,
        hover_wrench=wrench,
        force_margin=forces.signed_distance(wrench[:3]),
        torque_margin=torques.signed_distance(wrench[3:]),
        wrench_margin=joint.signed_distance(wrench),
        wrench_margin_relative=relative,
        wrench_dimension=joint.dimension,
        vt_margin=vt_set(vehicle).signed_distance(wrench[2:]),
    )


def hover_feasible(
    vehicle: Vehicle,
    disturbance_force: ArrayLike = (0.0, 0.0, 0.0),
    disturbance_torque: ArrayLike = (0.0, 0.0, 0.0),
) -> bool:
    """Only the exact answer of :func:`hover_feasibility` (one LP, no facets).

    The box centre is tried first: with no disturbance and the centre of mass on the
    module centroid's vertical (Assumption 2, e.g. the balanced payloads of
    :func:`max_balanced_payload`), every module at T_hov with centred vanes hovers, and
    no LP is needed.
    """
    wrench = vehicle.hover_wrench(
        finite_vector(disturbance_force, 3, 'disturbance force'),
        finite_vector(disturbance_torque, 3, 'disturbance torque'),
    )
    if _centre_hovers(vehicle, wrench):
        return True
    return _slice_lp(vehicle, wrench[3:], np.zeros(4 * vehicle.n_modules), wrench[:3])[0]


def _centre_hovers(vehicle: Vehicle, wrench: NDArray[np.float64]) -> bool:
    """Whether w_bar (every module at T_hov, vanes centred) is in Omega_w_bar and
    B_FA w_bar = ``wrench`` (eq. 21) to :data:`CENTRE_HOVER_TOLERANCE` of the weight."""
    centre = vehicle.hover_module_wrench()
    lower, upper = vehicle.wrench_box()
    if not (np.all(lower <= centre) and np.all(centre <= upper)):
        return False
    weight = vehicle.total_mass * vehicle.gravity
    return bool(np.max(np.abs(vehicle.fa_matrix @ centre - wrench)) <= CENTRE_HOVER_TOLERANCE * weight)


def max_disturbance_force(
    vehicle: Vehicle, direction: ArrayLike, disturbance_torque: ArrayLike = (0.0, 0.0, 0.0)
) -> float | None:
    """Largest s >= 0 (N) such that hover stays feasible with f_d = s u, u = direction / |direction|
    (inertial NED), under ``disturbance_torque``. None if hover is infeasible already at s = 0.

    The feasible s form an interval (the set is convex), so this is one LP:
    max s subject to ``B_f w + s u = -M_m g e3``, ``B_tau w = -tau_d``, w in Omega_w_bar.
    """
    u = finite_vector(direction, 3, 'direction')
    norm = float(np.linalg.norm(u))
    if norm == 0.0:
        raise ModelError('the disturbance direction must be non-zero')
    u = u / norm
    tau_d = finite_vector(disturbance_torque, 3, 'disturbance torque')
    if not hover_feasible(vehicle, np.zeros(3), tau_d):
        return None
    lower, upper = vehicle.wrench_box()
    n = 4 * vehicle.n_modules
    equality = np.zeros((6, n + 1))
    equality[:3, :n] = vehicle.force_matrix
    equality[:3, n] = u
    equality[3:, :n] = vehicle.torque_matrix
    rhs = np.concatenate([-vehicle.total_mass * vehicle.gravity * np.array([0.0, 0.0, 1.0]), -tau_d])
    cost = np.zeros(n + 1)
    cost[n] = -1.0
    result = linprog(
        cost, A_eq=equality, b_eq=rhs, bounds=list(zip(lower, upper, strict=False)) + [(0.0, None)], method='highs-ds'
    )
    if result.status != 0:
        raise ModelError(f'disturbance LP failed: {result.message}')
    return float(result.x[n])


@dataclass(frozen=True)
class PayloadLimit:
    """Result of :func:`max_balanced_payload`.

    Attributes:
        mass: largest payload (kg) for which hover stays feasible for every mass in
            [0, mass]; None if it is feasible up to ``search_limit``.
        search_limit: the largest mass tried (kg).
        position: (3,) payload position used, structure frame FRD (m).
    """

    mass: float | None
    search_limit: float
    position: NDArray[np.float64]


def max_balanced_payload(
    vehicle: Vehicle,
    offset_z: float = 0.0,
    disturbance_force: ArrayLike = (0.0, 0.0, 0.0),
    disturbance_torque: ArrayLike = (0.0, 0.0, 0.0),
    search_limit: float | None = None,
) -> PayloadLimit:
    """Largest balanced payload (Assumption 2) that still allows hover under (f_d, tau_d).

    The payload is a point mass on the body z axis through the module centroid,
    ``offset_z`` (m, FRD: + is down) from the centroid; it replaces any payload of
    ``vehicle``. Each mass changes T_hov, the box Omega_w_bar and the centre of mass
    (hence r_i, h_i), so feasibility is re-evaluated exactly (one LP per mass). The
    masses are scanned on a grid of :data:`PAYLOAD_SCAN_POINTS` up to ``search_limit``
    (default :data:`PAYLOAD_LIMIT_FACTOR` times the modules' mass), then the first loss
    of feasibility is bisected to :data:`PAYLOAD_RESOLUTION` of the limit.

    Note that with no disturbance a balanced payload never prevents hover in this model
    (the box is centred at T_hov), so the answer is None unless (f_d, tau_d) is given.
    """
    finite_number(offset_z, 'payload offset')
    limit = PAYLOAD_LIMIT_FACTOR * vehicle.n_modules * vehicle.module.mass if search_limit is None else search_limit
    if not (math.isfinite(limit) and limit > 0):
        raise ModelError(f'payload search limit must be > 0, got {limit:g}')
    position = vehicle.module_centroid + np.array([0.0, 0.0, offset_z])
    bare = vehicle.with_payload(None)

    def feasible(mass: float) -> bool:
        loaded = bare if mass <= 0.0 else bare.with_payload(Payload(mass=mass, position=position))
        return hover_feasible(loaded, disturbance_force, disturbance_torque)

    if not feasible(0.0):
        return PayloadLimit(mass=0.0, search_limit=limit, position=position)
    good = 0.0
    for mass in np.linspace(0.0, limit, PAYLOAD_SCAN_POINTS + 1)[1:]:
        if not feasible(float(mass)):
            bad = float(mass)
            break
        good = float(mass)
    else:
        return PayloadLimit(mass=None, search_limit=limit, position=position)
    while bad - good > PAYLOAD_RESOLUTION * limit:
        middle = 0.5 * (good + bad)
        good, bad = (middle, bad) if feasible(middle) else (good, middle)
    return PayloadLimit(mass=good, search_limit=limit, position=position)


__all__ = [
    'HoverFeasibility',
    'PayloadLimit',
    'force_set',
    'force_attainable',
    'force_slice_contains',
    'force_slice_support',
    'hover_feasibility',
    'hover_feasible',
    'max_balanced_payload',
    'max_disturbance_force',
    'torque_attainable',
    'torque_set',
    'vt_set',
    'wrench_set',
]
