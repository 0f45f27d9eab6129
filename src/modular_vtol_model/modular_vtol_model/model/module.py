"""One ducted-fan module: parameters, the gain K(T_hov) and the box Omega_w (eqs. 1-4).

A module's input is ``u = [T, alpha_x, alpha_y, alpha_z]`` (thrust in N, vane angles in
rad) and its wrench, in its own FRD frame, is ``w = [T, F_x, F_y, tau_z] = K(T) u``
with ``K(T) = diag(1, kL T, kL T, kL' T)`` (eqs. 2-3), linearised at ``T_hov``
(:func:`stacked_gain` for a formation). :func:`module_wrench` evaluates eq. (2) at
the actual thrust instead, as the plant does.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Default vertical distance (m) from a module's centre of mass down to the vanes'
#: centre of pressure. The paper gives no value; 0.1 m suits the prototype of [12].
DEFAULT_COP_OFFSET = 0.1

#: Default module diameter (m): the shroud's outer size, used as minimum spacing.
DEFAULT_DIAMETER = 0.4

#: Standard gravity (m/s^2).
STANDARD_GRAVITY = 9.80665


def _default_inertia() -> NDArray[np.float64]:
    return np.diag([0.03, 0.03, 0.02])


@dataclass(frozen=True)
class ModuleParams:
    """Physical parameters of one module (Section II-A and V-A of the paper).

    Attributes:
        mass: module mass M (kg).
        thrust_range: T_bar (N), so that ``|T - T_hov| <= T_bar``.
        vane_limit: alpha_bar (rad), so that ``|alpha_j| <= alpha_bar``.
        k_lift: kL (1/rad), lateral force per unit thrust and vane angle (eq. 2).
        k_lift_yaw: kL' (m/rad), yaw torque per unit thrust and vane angle (eq. 2).
        cop_offset: d (m), centre of pressure below the module's centre of mass.
        inertia: (3, 3) inertia about the module's centre of mass, module frame (kg m^2).
        diameter: outer diameter (m), the minimum centre-to-centre spacing of modules.
        max_thrust: optional absolute thrust limit of the fan (N). The paper's box is
            centred at the loaded T_hov, so a payload's weight never uses up thrust; a
            real fan saturates, and with ``max_thrust`` the thrust range becomes
            ``[T_hov - T_bar, min(T_hov + T_bar, max_thrust)]``; when T_hov exceeds
            ``max_thrust`` the whole range lies below T_hov and hover is infeasible.
    """

    mass: float
    thrust_range: float
    vane_limit: float
    k_lift: float
    k_lift_yaw: float
    cop_offset: float = DEFAULT_COP_OFFSET
    inertia: NDArray[np.float64] = field(default_factory=_default_inertia)
    diameter: float = DEFAULT_DIAMETER
    max_thrust: float | None = None

    def gain(self, thrust: float) -> NDArray[np.float64]:
        """K(T) = diag(1, kL T, kL T, kL' T), the map from u to w (eq. 3), shape (4, 4)."""
        return np.diag(self.gain_diagonal(thrust))

    def gain_diagonal(self, thrust: float) -> NDArray[np.float64]:
        """The diagonal of K(T) (eq. 3), shape (4,)."""
        return np.array([1.0, self.k_lift * thrust, self.k_lift * thrust, self.k_lift_yaw * thrust])

    def input_box(self, hover_thrust: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Bounds of u: Omega_T_bar x Omega_alpha_bar^3 around ``T_hov`` (eq. 4), thrust
        capped at ``max_thrust`` when given, each (4,).

        >>> m = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.204,
        ...                  k_lift_yaw=0.082, max_thrust=15.0)
        >>> [float(b[0]) for b in m.input_box(14.5)], [float(b[0]) for b in m.input_box(16.0)]
        ([13.3, 15.0], [14.8, 15.0])
        """
        half = np.array([self.thrust_range, self.vane_limit, self.vane_limit, self.vane_limit])
        centre = np.array([hover_thrust, 0.0, 0.0, 0.0])
        lower, upper = centre - half, centre + half
        if self.max_thrust is not None:
            upper[0] = min(upper[0], self.max_thrust)
            lower[0] = min(lower[0], upper[0])
        return lower, upper

    def wrench_box(self, hover_thrust: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Omega_w, the image of the input box through K(T_hov) (eq. 4), each (4,).

        K is diagonal and positive for ``T_hov > 0``, so the image is again a box.

        >>> m = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4,
        ...                  k_lift=0.204, k_lift_yaw=0.082)
        >>> lower, upper = m.wrench_box(10.0)
        >>> upper.round(4).tolist()
        [11.2, 0.816, 0.816, 0.328]
        """
        lower, upper = self.input_box(hover_thrust)
        gain = self.gain_diagonal(hover_thrust)
        return gain * lower, gain * upper


def module_wrench(params: ModuleParams, inputs: ArrayLike) -> NDArray[np.float64]:
    """Module wrenches of eq. (2) at the actual thrust, ``w = [T, kL T alpha_x, kL T alpha_y,
    kL' T alpha_z]`` (N, N, N, N m; each in its module's FRD frame), for inputs (N, 4) of
    rows ``[T, alpha_x, alpha_y, alpha_z]`` (N, rad); returns (N, 4). Unlike ``K(T_hov) u``
    it is not linearised: the lateral forces scale with the thrust actually produced.

    >>> m = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.2, k_lift_yaw=0.1)
    >>> module_wrench(m, [[10.0, 0.1, -0.2, 0.3]]).round(12).tolist()
    [[10.0, 0.2, -0.4, 0.3]]
    """
    u = np.asarray(inputs, dtype=np.float64)
    wrench: NDArray[np.float64] = u * (1.0, params.k_lift, params.k_lift, params.k_lift_yaw)
    wrench[..., 1:] *= u[..., :1]  # the vane terms scale with the thrust (eq. 2)
    return wrench


def stacked_gain(params: ModuleParams, thrust: float, n_modules: int) -> NDArray[np.float64]:
    """Diagonal of blockdiag(K(T), ..., K(T)) for ``n_modules`` modules at thrust T (eq. 3),
    shape (4 n_modules,): the map from stacked inputs u_bar to w_bar (eq. 6).

    >>> m = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.2, k_lift_yaw=0.1)
    >>> stacked_gain(m, 10.0, 2).tolist()
    [1.0, 2.0, 2.0, 1.0, 1.0, 2.0, 2.0, 1.0]
    """
    return np.tile(params.gain_diagonal(thrust), n_modules)
