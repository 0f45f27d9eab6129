"""Frames and rotations: paper (body FRD, world NED) <-> REP-103 (FLU, ENU), yaw and ZYX Euler angles.

The core computes in the paper's frames. ROS topics use REP-103 (``base_link`` FLU,
``odom``/``map`` ENU) unless a frame id ends in ``_frd`` or ``_ned``. Every node
converts here and nowhere else. Both maps are proper rotations (det = +1), so
forces, torques, velocities and angular velocities all convert with the same matrix,
and each is its own inverse.

Quaternions follow ROS order ``[x, y, z, w]``.

>>> frd_to_flu([1.0, 2.0, 3.0]).tolist()
[1.0, -2.0, -3.0]
>>> ned_to_enu([1.0, 2.0, 3.0]).tolist()
[2.0, 1.0, -3.0]
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: FRD <-> FLU (rotation by pi about x); symmetric and its own inverse.
FRD_FLU: NDArray[np.float64] = np.diag([1.0, -1.0, -1.0])
FRD_FLU.setflags(write=False)

#: NED <-> ENU (swap x and y, flip z); symmetric and its own inverse.
NED_ENU: NDArray[np.float64] = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
NED_ENU.setflags(write=False)

#: Smallest quaternion norm accepted: below it the direction is round-off, not data.
MIN_QUATERNION_NORM = 1e-12

#: Suffixes that mark a frame id as in the paper's convention.
FRD_SUFFIX = '_frd'
NED_SUFFIX = '_ned'


def frd_to_flu(vector: ArrayLike) -> NDArray[np.float64]:
    """A body vector (force, torque, velocity, rate) from FRD to FLU; also FLU -> FRD."""
    return FRD_FLU @ np.asarray(vector, dtype=np.float64)


flu_to_frd = frd_to_flu


def ned_to_enu(vector: ArrayLike) -> NDArray[np.float64]:
    """A world vector from NED to ENU; also ENU -> NED."""
    return NED_ENU @ np.asarray(vector, dtype=np.float64)


enu_to_ned = ned_to_enu


def attitude_ned_frd_to_enu_flu(rotation: ArrayLike) -> NDArray[np.float64]:
    """R (body FRD -> world NED) to R' (body FLU -> world ENU), (3, 3); its own inverse map."""
    return NED_ENU @ np.asarray(rotation, dtype=np.float64) @ FRD_FLU


attitude_enu_flu_to_ned_frd = attitude_ned_frd_to_enu_flu


def quaternion_to_matrix(quaternion: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix of a quaternion ``[x, y, z, w]`` (normalised first); (4,) -> (3, 3),
    vectorised: (..., 4) -> (..., 3, 3).

    >>> quaternion_to_matrix([0.0, 0.0, 1.0, 1.0]).round(12).tolist()   # 90 deg about z
    [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    >>> quaternion_to_matrix([[0.0, 0.0, 0.0, 1.0]] * 5).shape
    (5, 3, 3)

    Raises:
        ValueError: a quaternion is not finite or has zero norm, or the last axis is not 4 long.
    """
    q = np.asarray(quaternion, dtype=float)
    if q.ndim < 1 or q.shape[-1] != 4:
        raise ValueError('quaternion must be 4 finite numbers with non-zero norm')
    # one quaternion: the 2-norm by a dot product, as before vectorising (bit for bit)
    norm = np.linalg.norm(q, axis=None if q.ndim == 1 else -1, keepdims=True)
    if not (np.all(np.isfinite(norm)) and np.all(norm >= MIN_QUATERNION_NORM)):
        raise ValueError('quaternion must be 4 finite numbers with non-zero norm')
    unit = q / norm
    x, y, z, w = unit[..., 0], unit[..., 1], unit[..., 2], unit[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def matrix_to_quaternion(rotation: ArrayLike) -> NDArray[np.float64]:
    """Quaternion ``[x, y, z, w]`` with w >= 0 of a rotation matrix (Shepperd's method), (4,)."""
    m = np.asarray(rotation, dtype=float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > max(m[0, 0], m[1, 1], m[2, 2]):
        s = 2.0 * np.sqrt(1.0 + trace)
        q = np.array([(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4])
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array([s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s])
    elif m[1, 1] >= m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array([(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array([(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s])
    q = q / np.linalg.norm(q)
    return -q if q[3] < 0 else q


def yaw_rotation(psi: float) -> NDArray[np.float64]:
    """R_psi, rotation by psi (rad) about z (below eq. 5 of the paper), shape (3, 3).

    >>> yaw_rotation(np.pi / 2).round(12).tolist()
    [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    """
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_euler(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (ZYX, body FRD -> world NED), angles in rad, (3, 3).

    >>> rotation_from_euler(0.0, 0.0, np.pi / 2).round(12).tolist()
    [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    """
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]], dtype=np.float64)
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]], dtype=np.float64)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]], dtype=np.float64)
    return rz @ ry @ rx


#: One angle (rad) of :func:`euler_from_rotation`: a float for one rotation, an array of
#: the leading shape for a stack of rotations.
Angle = float | NDArray[np.float64]


def euler_from_rotation(rotation: ArrayLike) -> tuple[Angle, Angle, Angle]:
    """(roll, pitch, yaw) in rad of ZYX rotations ``R = Rz(yaw) Ry(pitch) Rx(roll)``
    (body FRD -> world NED, the convention of MAVLink ``ATTITUDE``).

    Vectorised: (3, 3) gives three floats, (..., 3, 3) three arrays of shape (...).
    Roll and yaw lie in (-pi, pi], pitch in [-pi/2, pi/2]; it inverts
    :func:`rotation_from_euler` for angles in those ranges away from pitch = +-pi/2
    (gimbal lock, where only roll - yaw or roll + yaw is defined).

    >>> [round(a, 12) for a in euler_from_rotation(rotation_from_euler(0.1, -0.2, 3.0))]
    [0.1, -0.2, 3.0]

    Raises:
        ValueError: the last two axes are not (3, 3).
    """
    r = np.asarray(rotation, dtype=float)
    if r.ndim < 2 or r.shape[-2:] != (3, 3):
        raise ValueError(f'rotation must have shape (..., 3, 3), got {r.shape}')
    if r.ndim == 2:
        pitch_one = -math.asin(float(np.clip(r[2, 0], -1.0, 1.0)))
        return math.atan2(r[2, 1], r[2, 2]), pitch_one, math.atan2(r[1, 0], r[0, 0])
    roll = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    pitch = -np.arcsin(np.clip(r[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return roll, pitch, yaw


def is_frd_frame(frame_id: str) -> bool:
    """True when a body frame id is in the paper's FRD convention (ends in ``_frd``)."""
    return frame_id.endswith(FRD_SUFFIX)


def is_ned_frame(frame_id: str) -> bool:
    """True when a world frame id is in the paper's NED convention (ends in ``_ned``)."""
    return frame_id.endswith(NED_SUFFIX)
