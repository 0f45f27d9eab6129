"""The rigid-body state of eq. (9) in the paper's frames, shared by the core and the nodes."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True, eq=False)
class RigidBodyState:
    """Pose and twist of the centre of mass in the paper's frames (eq. 9).

    Attributes:
        position: p, (3,) world NED (m).
        velocity: v = p_dot, (3,) world NED (m/s).
        rotation: R, (3, 3) body FRD -> world NED.
        angular_velocity: omega, (3,) body FRD (rad/s).
    """

    position: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    rotation: NDArray[np.float64] = field(default_factory=lambda: np.eye(3))
    angular_velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def at_rest(cls, position: ArrayLike = (0.0, 0.0, 0.0), yaw: float = 0.0) -> RigidBodyState:
        """Level (R e3 = e3), yawed by ``yaw`` (rad), at ``position`` (world NED, m), not moving."""
        c, s = math.cos(yaw), math.sin(yaw)
        rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return cls(position=np.asarray(position, dtype=float).copy(), rotation=rotation)

    def body_velocity(self) -> NDArray[np.float64]:
        """v expressed in the body frame, R^T v (FRD, m/s), (3,)."""
        return np.asarray(self.rotation, dtype=np.float64).T @ np.asarray(self.velocity, dtype=np.float64)
