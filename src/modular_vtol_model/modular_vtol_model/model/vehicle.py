"""A modular vehicle (Definition 1): modules, payload, centre of mass, inertia, (5), (15), (20).

A :class:`Vehicle` is built from where its modules physically are: module centres of
mass in a structure frame (FRD, any origin) and each module's yaw. Its Definition-1
description ``(N, Psi, R, H)`` is derived about the true centre of mass, payload
included, so adding a payload recomputes r_i, h_i and psi_i as the paper does.

>>> import numpy as np
>>> from modular_vtol_model.model.module import ModuleParams
>>> m = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.204, k_lift_yaw=0.082)
>>> stack = Vehicle.from_formation(m, psi=[0, 0], r=[0, 0], h=[0.7, -0.7])
>>> stack.ranks()
(6, 4)
>>> heavy = stack.with_payload(Payload(mass=3.0, position=np.array([0.0, 0.0, 0.5])))
>>> round(float(heavy.center_of_mass[2]), 4), heavy.formation.h.round(4).tolist()
(0.25, [0.95, -0.45])
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from modular_vtol_model.errors import ModelError
from modular_vtol_model.model import effectiveness
from modular_vtol_model.model.frames import yaw_rotation
from modular_vtol_model.model.module import STANDARD_GRAVITY, ModuleParams

#: Lengths below this (m) count as zero: coincident modules in (5), a module on the
#: formation's z axis (r_i = 0), and the centroid offsets of Assumptions 1-2. A
#: micrometre is far below any build tolerance and far above round-off.
GEOMETRY_TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class Payload:
    """A point-mass payload rigidly attached to the structure.

    Attributes:
        mass: kg, > 0.
        position: (3,) structure frame FRD (m); +z is below the structure origin.
    """

    mass: float
    position: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True, eq=False)
class Formation:
    """Definition 1 about the centre of mass: psi_i, r_i, h_i (each (N,), rad, m, m).

    ``vane_offset`` (N,) is each module's yaw minus psi_i (rad): zero in the paper's
    convention, non-zero when an off-axis payload moved the centre of mass so that a
    module's x axis no longer points at the formation's z axis.
    """

    psi: NDArray[np.float64]
    r: NDArray[np.float64]
    h: NDArray[np.float64]
    vane_offset: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Vehicle:
    """N equal modules rigidly joined, with an optional payload (Definition 1).

    Attributes:
        module: the common module parameters.
        positions: (N, 3) module centres of mass, structure frame FRD (m).
        yaws: (N,) yaw of each module frame relative to the body frame (rad).
        payload: optional payload.
        gravity: g (m/s^2).
        name: a label for reports.
    """

    module: ModuleParams
    positions: NDArray[np.float64]
    yaws: NDArray[np.float64]
    payload: Payload | None = None
    gravity: float = STANDARD_GRAVITY
    name: str = 'vehicle'

    def __post_init__(self) -> None:
        positions = np.asarray(self.positions, dtype=float)
        yaws = np.asarray(self.yaws, dtype=float).reshape(-1)
        if positions.ndim != 2 or positions.shape[1] != 3 or positions.shape[0] < 1:
            raise ModelError('module positions must have shape (N, 3) with N >= 1')
        if yaws.shape != (positions.shape[0],):
            raise ModelError('one yaw per module is required')
        if not (np.isfinite(positions).all() and np.isfinite(yaws).all()):
            raise ModelError('module positions and yaws must be finite')
        object.__setattr__(self, 'positions', positions)
        object.__setattr__(self, 'yaws', yaws)
        pair = closest_pair(positions)
        if pair is not None and pair[2] <= GEOMETRY_TOLERANCE:
            i, j, dist = pair
            raise ModelError(f'modules {i} and {j} coincide (distance {dist:.3g} m), violating constraint (5)')

    # ----- construction -------------------------------------------------------------
    @classmethod
    def from_formation(
        cls,
        module: ModuleParams,
        psi: ArrayLike,
        r: ArrayLike,
        h: ArrayLike,
        payload: Payload | None = None,
        gravity: float = STANDARD_GRAVITY,
        name: str = 'vehicle',
    ) -> Vehicle:
        """Build from Definition 1: module i at ``-R_psi_i [r_i, 0, h_i]`` (below eq. 5)."""
        psi_a = np.asarray(psi, dtype=float).reshape(-1)
        r_a = np.asarray(r, dtype=float).reshape(-1)
        h_a = np.asarray(h, dtype=float).reshape(-1)
        if not (psi_a.shape == r_a.shape == h_a.shape):
            raise ModelError('psi, r and h must have one entry per module')
        if np.any(r_a < 0):
            raise ModelError('r_i must be >= 0 (Definition 1)')
        positions = np.stack(
            [-yaw_rotation(p) @ np.array([ri, 0.0, hi]) for p, ri, hi in zip(psi_a, r_a, h_a, strict=False)]
        )
        return cls(module, positions, psi_a, payload=payload, gravity=gravity, name=name)

    def with_payload(self, payload: Payload | None) -> Vehicle:
        """The same structure carrying ``payload`` (replacing any previous one)."""
        return replace(self, payload=payload)

    # ----- mass properties ------------------------------------------------------------
    @property
    def n_modules(self) -> int:
        """N."""
        return int(self.positions.shape[0])

    @property
    def total_mass(self) -> float:
        """M_m, all modules plus payload (kg)."""
        payload_mass = self.payload.mass if self.payload else 0.0
        return self.n_modules * self.module.mass + payload_mass

    @cached_property
    def module_centroid(self) -> NDArray[np.float64]:
        """Centroid of the module centres of mass, structure frame (3,)."""
        centroid: NDArray[np.float64] = self.positions.mean(axis=0)
        return centroid

    @cached_property
    def center_of_mass(self) -> NDArray[np.float64]:
        """Centre of mass of modules plus payload, structure frame (3,)."""
        weighted: NDArray[np.float64] = self.module.mass * self.positions.sum(axis=0)
        if self.payload:
            weighted = weighted + self.payload.mass * np.asarray(self.payload.position, dtype=float)
        return weighted / self.total_mass

    @cached_property
    def positions_about_com(self) -> NDArray[np.float64]:
        """Module centres of mass relative to the centre of mass, body FRD (N, 3)."""
        return self.positions - self.center_of_mass

    @cached_property
    def inertia(self) -> NDArray[np.float64]:
        """J_m about the centre of mass, body frame (3, 3): modules (own inertia rotated,
        plus parallel axis) and the payload as a point mass (eq. 9)."""
        total = np.zeros((3, 3))
        for p, yaw in zip(self.positions_about_com, self.yaws, strict=False):
            rot = yaw_rotation(yaw)
            total += rot @ self.module.inertia @ rot.T + _point_inertia(self.module.mass, p)
        if self.payload:
            offset = np.asarray(self.payload.position, dtype=float) - self.center_of_mass
            total += _point_inertia(self.payload.mass, offset)
        return total

    @property
    def hover_thrust(self) -> float:
        """T_hov = M_m g / N per module (N); docs/model.md restores the g."""
        return self.total_mass * self.gravity / self.n_modules

    # ----- Definition 1 about the centre of mass --------------------------------------
    @cached_property
    def formation(self) -> Formation:
        """(Psi, R, H) about the centre of mass and each module's vane yaw offset."""
        rel = self.positions_about_com
        r = np.hypot(rel[:, 0], rel[:, 1])
        on_axis = r <= GEOMETRY_TOLERANCE
        # Module at -R_psi [r, 0, h]: its x axis points from the module to the z axis.
        psi = np.where(on_axis, self.yaws, np.arctan2(-rel[:, 1], -rel[:, 0]))
        r = np.where(on_axis, 0.0, r)
        h = -rel[:, 2]
        offset = np.angle(np.exp(1j * (self.yaws - psi)))
        return Formation(psi=psi, r=r, h=h, vane_offset=offset)

    # ----- effectiveness (eqs. 7-8, 10-11) --------------------------------------------
    @cached_property
    def fa_matrix(self) -> NDArray[np.float64]:
        """B_FA (eqs. 7, 8, 10), shape (6, 4N)."""
        return effectiveness.fa_matrix_at(self.positions_about_com, self.yaws, self.module.cop_offset)

    @property
    def force_matrix(self) -> NDArray[np.float64]:
        """B_f (eq. 7), shape (3, 4N)."""
        return effectiveness.force_matrix_from_fa(self.fa_matrix)

    @property
    def torque_matrix(self) -> NDArray[np.float64]:
        """B_tau (eq. 8), shape (3, 4N)."""
        return effectiveness.torque_matrix_from_fa(self.fa_matrix)

    @property
    def vt_matrix(self) -> NDArray[np.float64]:
        """B_VT (eq. 11), shape (4, 4N)."""
        return effectiveness.vt_matrix_from_fa(self.fa_matrix)

    def ranks(self) -> tuple[int, int]:
        """(rank B_FA, rank B_VT), conditions (12) and (13)."""
        return effectiveness.matrix_rank(self.fa_matrix), effectiveness.matrix_rank(self.vt_matrix)

    # ----- limits (eqs. 4, 6) -----------------------------------------------------------
    def module_input_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Bounds of one module's u at this vehicle's T_hov (eq. 4), each (4,)."""
        return self.module.input_box(self.hover_thrust)

    def wrench_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Omega_w_bar, bounds of the stacked module wrenches (eq. 6), each (4N,)."""
        lower, upper = self.module.wrench_box(self.hover_thrust)
        return np.tile(lower, self.n_modules), np.tile(upper, self.n_modules)

    def hover_module_wrench(self) -> NDArray[np.float64]:
        """w_bar with every module at T_hov and vanes centred, (4N,)."""
        return np.tile([self.hover_thrust, 0.0, 0.0, 0.0], self.n_modules)

    def hover_wrench(
        self, disturbance_force: ArrayLike = (0.0, 0.0, 0.0), disturbance_torque: ArrayLike = (0.0, 0.0, 0.0)
    ) -> NDArray[np.float64]:
        """[f_c*; tau_c*] of eq. (21) at level attitude (R = I), body FRD, (6,)."""
        f_d = np.asarray(disturbance_force, dtype=float)
        tau_d = np.asarray(disturbance_torque, dtype=float)
        force = -self.total_mass * self.gravity * np.array([0.0, 0.0, 1.0]) - f_d
        return np.concatenate([force, -tau_d])

    # ----- assumptions ------------------------------------------------------------------
    @property
    def centroid_offset(self) -> NDArray[np.float64]:
        """sum_i R_psi_i l_i / N: the module centroid relative to the centre of mass, negated
        (eqs. 15, 20), (3,)."""
        centroid: NDArray[np.float64] = self.positions_about_com.mean(axis=0)
        return -centroid

    def assumption1(self) -> bool:
        """Assumption 1 (eq. 15): the centre of mass is the module centroid."""
        return bool(np.linalg.norm(self.centroid_offset) <= GEOMETRY_TOLERANCE)

    def assumption2(self) -> bool:
        """Assumption 2 (eq. 20, balanced payload): the body z axis passes through the centroid."""
        return bool(np.linalg.norm(self.centroid_offset[:2]) <= GEOMETRY_TOLERANCE)

    def min_module_spacing(self) -> float:
        """Smallest centre-to-centre distance between modules (m); inf for N = 1."""
        pair = closest_pair(self.positions)
        return float('inf') if pair is None else pair[2]


#: Most modules whose pairwise distances :func:`closest_pair` compares directly.
DIRECT_PAIR_LIMIT = 64


def closest_pair(positions: NDArray[np.float64]) -> tuple[int, int, float] | None:
    """The two closest module centres (i < j, distance), None for a single module; checks (5).

    Up to :data:`DIRECT_PAIR_LIMIT` modules the N x N distances are compared directly (a
    formation update re-checks this, so it stays within a control period); beyond, a k-d
    tree finds every module's nearest neighbour in O(N log N) time and O(N) memory (the
    distance matrix of a 1000-module vehicle would be 24 MB per call). Of equally close
    pairs the one with the smallest i is reported.
    """
    n = positions.shape[0]
    if n < 2:
        return None
    if n <= DIRECT_PAIR_LIMIT:
        gaps = np.sqrt(((positions[:, None, :] - positions[None, :, :]) ** 2).sum(axis=2))
        np.fill_diagonal(gaps, np.inf)
        i = int(np.argmin(gaps.min(axis=1)))
        j = int(np.argmin(gaps[i]))
        return min(i, j), max(i, j), float(gaps[i, j])
    distances, neighbours = cKDTree(positions).query(positions, k=2)
    i = int(np.argmin(distances[:, 1]))
    # a module coincident with another may be returned as its own second neighbour
    j = int(neighbours[i, 1]) if int(neighbours[i, 1]) != i else int(neighbours[i, 0])
    return min(i, j), max(i, j), float(distances[i, 1])


def _point_inertia(mass: float, offset: NDArray[np.float64]) -> NDArray[np.float64]:
    """Parallel-axis term m (|p|^2 I - p p^T), (3, 3)."""
    return mass * (float(offset @ offset) * np.eye(3) - np.outer(offset, offset))
