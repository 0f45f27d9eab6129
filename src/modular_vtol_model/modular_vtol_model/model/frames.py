"""Frame conventions at the ROS boundary: paper (body FRD, world NED) <-> REP-103 (FLU, ENU).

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

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: FRD <-> FLU (rotation by pi about x); symmetric and its own inverse.
FRD_FLU = np.diag([1.0, -1.0, -1.0])
FRD_FLU.setflags(write=False)

#: NED <-> ENU (swap x and y, flip z); symmetric and its own inverse.
NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
NED_ENU.setflags(write=False)

#: Suffixes that mark a frame id as in the paper's convention.
FRD_SUFFIX = '_frd'
NED_SUFFIX = '_ned'


def frd_to_flu(vector: ArrayLike) -> NDArray[np.float64]:
    """A body vector (force, torque, velocity, rate) from FRD to FLU; also FLU -> FRD."""
    return FRD_FLU @ np.asarray(vector, dtype=float)


flu_to_frd = frd_to_flu


def ned_to_enu(vector: ArrayLike) -> NDArray[np.float64]:
    """A world vector from NED to ENU; also ENU -> NED."""
    return NED_ENU @ np.asarray(vector, dtype=float)


enu_to_ned = ned_to_enu


def attitude_ned_frd_to_enu_flu(rotation: ArrayLike) -> NDArray[np.float64]:
    """R (body FRD -> world NED) to R' (body FLU -> world ENU), (3, 3); its own inverse map."""
    return NED_ENU @ np.asarray(rotation, dtype=float) @ FRD_FLU


attitude_enu_flu_to_ned_frd = attitude_ned_frd_to_enu_flu


def quaternion_to_matrix(quaternion: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix of a quaternion ``[x, y, z, w]`` (normalised first), (3, 3).

    Raises:
        ValueError: the quaternion is not finite or has zero norm.
    """
    q = np.asarray(quaternion, dtype=float)
    norm = float(np.linalg.norm(q))
    if q.shape != (4,) or not np.isfinite(norm) or norm < 1e-12:
        raise ValueError('quaternion must be 4 finite numbers with non-zero norm')
    x, y, z, w = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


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


def is_frd_frame(frame_id: str) -> bool:
    """True when a body frame id is in the paper's FRD convention (ends in ``_frd``)."""
    return frame_id.endswith(FRD_SUFFIX)


def is_ned_frame(frame_id: str) -> bool:
    """True when a world frame id is in the paper's NED convention (ends in ``_ned``)."""
    return frame_id.endswith(NED_SUFFIX)
