"""The rigid-body state of eq. (9) in the paper's frames, shared by the core and the nodes."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True, eq=False)
class RigidBodyState:
    """A pose and twist in the paper's frames (eq. 9).

    Attributes:
        position: (3,) p, world NED (m).
        velocity: (3,) v = p_dot, world NED (m/s).
        rotation: (3, 3) R, body FRD -> world NED.
        angular_velocity: (3,) omega, body FRD (rad/s).
    """

    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    rotation: NDArray[np.float64]
    angular_velocity: NDArray[np.float64]

    @classmethod
    def at_rest(cls, position: NDArray[np.float64] | None = None) -> RigidBodyState:
        """Level, not moving, at ``position`` (default the origin)."""
        p = np.zeros(3) if position is None else np.asarray(position, dtype=float)
        return cls(position=p, velocity=np.zeros(3), rotation=np.eye(3), angular_velocity=np.zeros(3))

    def body_velocity(self) -> NDArray[np.float64]:
        """v expressed in the body frame, R^T v (FRD, m/s), (3,)."""
        return np.asarray(self.rotation, dtype=float).T @ np.asarray(self.velocity, dtype=float)
