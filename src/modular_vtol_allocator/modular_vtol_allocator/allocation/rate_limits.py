"""Actuator rate limits as time-varying bounds on the module wrenches.

A rate limit turns into a box around the previous command: over a step ``dt`` the
thrust may move by ``thrust_rate * dt`` (N) and each vane by ``vane_rate * dt`` (rad),
i.e. the vane wrench components by ``kL T_hov vane_rate dt`` (K(T_hov), eq. 3). The
allocator intersects that box with Omega_w_bar (eq. 6).

>>> import numpy as np
>>> limits = RateLimits(thrust=10.0, vane=2.0)
>>> limits.max_input_step(0.01).tolist()
[0.1, 0.02, 0.02, 0.02]
>>> lower, upper = limited_box(np.zeros(2), np.ones(2), previous=np.array([0.5, 0.99]), max_step=np.array([0.1, 0.1]))
>>> lower.round(6).tolist(), upper.round(6).tolist()
([0.4, 0.89], [0.6, 1.0])
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from modular_vtol_model.errors import ModelError


@dataclass(frozen=True)
class RateLimits:
    """Largest rates of a module's inputs; None means unlimited.

    Attributes:
        thrust: |dT/dt| (N/s), > 0 or None.
        vane: |d alpha_j/dt| for each of the three vanes (rad/s), > 0 or None.
    """

    thrust: float | None = None
    vane: float | None = None

    def __post_init__(self) -> None:
        for name in ('thrust', 'vane'):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ModelError(f'{name} rate limit must be a finite number > 0 or unset, got {value!r}')

    @property
    def active(self) -> bool:
        """Whether any limit is set."""
        return self.thrust is not None or self.vane is not None

    def max_input_step(self, dt: float) -> NDArray[np.float64]:
        """Largest change of ``[T, alpha_x, alpha_y, alpha_z]`` over ``dt`` seconds, (4,) (N, rad)."""
        thrust = math.inf if self.thrust is None else self.thrust * dt
        vane = math.inf if self.vane is None else self.vane * dt
        return np.array([thrust, vane, vane, vane])


def limited_box(
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    previous: NDArray[np.float64],
    max_step: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The box ``[lower, upper]`` intersected with ``previous +- max_step``, each like ``lower``.

    ``previous`` is first clipped into the box, so the result is never empty (a
    command outside the box, e.g. after the limits change, is brought back at the
    limited rate from the nearest point of the box).
    """
    start = np.clip(previous, lower, upper)
    return np.maximum(lower, start - max_step), np.minimum(upper, start + max_step)
