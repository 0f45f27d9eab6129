"""Effectiveness matrices of a formation: G_f, G_tau, B_f, B_tau, B_FA, B_VT (eqs. 7-8, 10-13).

Every matrix maps the stacked module wrenches ``w_bar = [w_1; ...; w_N]`` (eq. 6),
``w_i = [T_i, F_x,i, F_y,i, tau_z,i]`` in module i's frame, to the resultant force
``f_c = B_f w_bar`` and torque ``tau_c = B_tau w_bar`` (eqs. 7-8) about the formation's
centre of mass, in the body FRD frame. ``G_tau`` is the restored form of
docs/model.md (the text of the paper shows two stray rows).

Module i of Definition 1 sits at ``-R_psi_i [r_i, 0, h_i]`` from the centre of mass,
with its x axis pointing at the formation's z axis (:func:`fa_matrix`). A vehicle
builds its matrix from the module positions and yaws (:func:`fa_matrix_at`), which
is the same matrix and also holds when a payload moves the centre of mass sideways.

>>> import numpy as np
>>> B = fa_matrix(psi=[0.0, -2 * np.pi / 3, 2 * np.pi / 3], r=[0.7] * 3, h=[0.0] * 3, d=0.1)
>>> B.shape, matrix_rank(B), matrix_rank(vt_matrix_from_fa(B))
((6, 12), 6, 4)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from modular_vtol_model.model.frames import yaw_rotation

#: Relative tolerance on singular values for the ranks of (12)-(13). Entries of B are
#: lengths of order 0.1-10 m and ones; a structural rank loss leaves singular values
#: at round-off (1e-16 of the largest) while genuine ones of a module set closer than
#: a micrometre to a singular geometry stay above 1e-9 of the largest.
RANK_RELATIVE_TOLERANCE = 1e-9

#: G_f (eq. 7): module wrench [T, Fx, Fy, tau_z] -> force in the module frame.
FORCE_MAP = np.array(
    [
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [-1.0, 0.0, 0.0, 0.0],
    ]
)
FORCE_MAP.setflags(write=False)


def torque_map(r: float, h: float, d: float) -> NDArray[np.float64]:
    """G_tau(r, h) (eq. 8, restored in docs/model.md), shape (3, 4).

    Thrust acts at the module's centre of mass ``q = [-r, 0, -h]`` (module frame,
    relative to the formation's centre of mass); the vane forces at the centre of
    pressure ``q + [0, 0, d]``; tau_z is a pure torque.

    >>> torque_map(0.7, 0.0, 0.1).tolist()
    [[0.0, 0.0, -0.1, 0.0], [-0.7, 0.1, 0.0, 0.0], [0.0, 0.0, -0.7, 1.0]]
    """
    return np.array(
        [
            [0.0, 0.0, h - d, 0.0],
            [-r, d - h, 0.0, 0.0],
            [0.0, 0.0, -r, 1.0],
        ]
    )


def torque_map_at(q: ArrayLike, d: float) -> NDArray[np.float64]:
    """G_tau for a module whose centre of mass is at ``q`` (module frame, relative to the
    formation's centre of mass), shape (3, 4). ``torque_map(r, h, d)`` is the case
    ``q = [-r, 0, -h]`` of Definition 1; this form also covers a module whose x axis does
    not point at the formation's z axis (an off-axis payload moved the centre of mass).

    Columns: thrust ``-T e3`` at q, vane forces ``[Fx, Fy, 0]`` at ``q + d e3``, ``tau_z e3``.
    """
    x, y, z = (float(c) for c in np.asarray(q, dtype=float))
    zp = z + d
    return np.array(
        [
            [-y, 0.0, -zp, 0.0],
            [x, zp, 0.0, 0.0],
            [0.0, -y, x, 1.0],
        ]
    )


def fa_matrix(psi: ArrayLike, r: ArrayLike, h: ArrayLike, d: float) -> NDArray[np.float64]:
    """B_FA = [B_f; B_tau] of Definition 1 (eqs. 7, 8, 10), shape (6, 4N)."""
    psi_a, r_a, h_a = (np.atleast_1d(np.asarray(x, dtype=float)) for x in (psi, r, h))
    if not (psi_a.shape == r_a.shape == h_a.shape) or psi_a.ndim != 1:
        raise ValueError('psi, r and h must be 1-D sequences of the same length')
    blocks = [
        np.vstack([yaw_rotation(p) @ FORCE_MAP, yaw_rotation(p) @ torque_map(ri, hi, d)])
        for p, ri, hi in zip(psi_a, r_a, h_a, strict=False)
    ]
    return np.hstack(blocks)


def fa_matrix_at(positions: ArrayLike, yaws: ArrayLike, d: float) -> NDArray[np.float64]:
    """B_FA from module positions about the centre of mass (N, 3, body FRD) and module yaws
    (N,), shape (6, 4N). Equal to :func:`fa_matrix` when the modules follow Definition 1.

    Block i is ``[R_i G_f; R_i G_tau(q_i)]`` with ``q_i = R_i^T p_i`` (:func:`torque_map_at`),
    all modules at once (a formation update rebuilds it).
    """
    positions_a = np.asarray(positions, dtype=float).reshape(-1, 3)
    yaws_a = np.asarray(yaws, dtype=float).reshape(-1)
    n = positions_a.shape[0]
    c, s = np.cos(yaws_a), np.sin(yaws_a)
    rotations = np.zeros((n, 3, 3))
    rotations[:, 0, 0], rotations[:, 0, 1], rotations[:, 1, 0], rotations[:, 1, 1] = c, -s, s, c
    rotations[:, 2, 2] = 1.0
    x, y, z = np.matmul(positions_a[:, None, :], rotations)[:, 0].T  # q_i = R_i^T p_i
    zp = z + d
    torque = np.zeros((n, 3, 4))  # G_tau(q_i), the layout of torque_map_at
    torque[:, 0, 0], torque[:, 0, 2] = -y, -zp
    torque[:, 1, 0], torque[:, 1, 1] = x, zp
    torque[:, 2, 1], torque[:, 2, 2], torque[:, 2, 3] = -y, x, 1.0
    blocks = np.concatenate([np.matmul(rotations, FORCE_MAP), np.matmul(rotations, torque)], axis=1)
    return blocks.transpose(1, 0, 2).reshape(6, 4 * n)


def force_matrix_from_fa(b_fa: NDArray[np.float64]) -> NDArray[np.float64]:
    """B_f, the first three rows of B_FA (eq. 7), shape (3, 4N)."""
    return b_fa[:3]


def torque_matrix_from_fa(b_fa: NDArray[np.float64]) -> NDArray[np.float64]:
    """B_tau, the last three rows of B_FA (eq. 8), shape (3, 4N)."""
    return b_fa[3:]


def vt_matrix_from_fa(b_fa: NDArray[np.float64]) -> NDArray[np.float64]:
    """B_VT, the last four rows of B_FA: [f_z; tau] (eq. 11), shape (4, 4N)."""
    return b_fa[2:]


def matrix_rank(matrix: NDArray[np.float64] | Sequence[Sequence[float]]) -> int:
    """Numerical rank with :data:`RANK_RELATIVE_TOLERANCE` (used for (12) and (13))."""
    singular = np.linalg.svd(np.asarray(matrix, dtype=float), compute_uv=False)
    if singular.size == 0 or singular[0] == 0.0:
        return 0
    return int(np.sum(singular > RANK_RELATIVE_TOLERANCE * singular[0]))
