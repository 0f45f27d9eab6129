"""Actuator model: module commands -> actual inputs -> the body wrench through eq. (2).

Per module the command is ``u = [T, alpha_x, alpha_y, alpha_z]`` (N, rad). The model

1. clips the command to the input box of eq. (4) (``|T - T_hov| <= T_bar``,
   ``|alpha_j| <= alpha_bar``, at the vehicle's T_hov, payload included);
2. lets the thrust follow it with an optional first-order lag
   ``T_dot = (T_cmd - T) / tau`` (discretised exactly: ``T += (T_cmd - T)(1 - e^{-dt/tau})``);
3. moves the vanes towards their command at most ``vane_rate_limit * dt`` per step;
4. evaluates eq. (2) with the **actual** thrust, ``w_i = [T, kL alpha_x T, kL alpha_y T,
   kL' alpha_z T]`` (:func:`~modular_vtol_model.model.module.module_wrench`, not the
   linearised ``K(T_hov) u`` the allocator uses), and maps ``w_bar`` through B_FA
   (eqs. 7-8, 10) to ``[f_c; tau_c]``, body FRD.

The wrench over a plant step is that of the inputs at the end of the step (zero-order
hold; exact for an instantaneous actuator, an O(dt) lag otherwise).

>>> from modular_vtol_model.model.module import ModuleParams
>>> from modular_vtol_model.model.vehicle import Vehicle
>>> m = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.204, k_lift_yaw=0.082)
>>> v = Vehicle.from_formation(m, psi=[0.0], r=[0.0], h=[0.0])
>>> act = ActuatorModel(v)
>>> act.set_commands([[v.hover_thrust + 5.0, 0.0, 0.0, 0.0]])     # beyond T_bar
>>> act.clipped, round(act.advance(1e-3)[2], 4) == round(-(v.hover_thrust + 1.2), 4)
(True, True)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from modular_vtol_model.model.module import module_wrench
from modular_vtol_model.model.vehicle import Vehicle

#: Inputs per module: [T, alpha_x, alpha_y, alpha_z].
INPUTS_PER_MODULE = 4

#: A lagged thrust closer than this to its command (N) is set equal to it, so the
#: wrench stops changing and need not be recomputed: 1e-12 N is far below any
#: force the model resolves and far above round-off on thrusts of ~10 N.
SETTLED_THRUST = 1e-12


@dataclass(frozen=True)
class ActuatorOptions:
    """Optional actuator dynamics.

    Attributes:
        thrust_time_constant: tau of the first-order thrust lag (s); 0 = instantaneous.
        vane_rate_limit: largest vane speed (rad/s); ``inf`` = instantaneous.
    """

    thrust_time_constant: float = 0.0
    vane_rate_limit: float = math.inf

    def __post_init__(self) -> None:
        if not (self.thrust_time_constant >= 0 and math.isfinite(self.thrust_time_constant)):
            raise ValueError(f'thrust_time_constant must be finite and >= 0, got {self.thrust_time_constant}')
        if not self.vane_rate_limit > 0:
            raise ValueError(f'vane_rate_limit must be > 0, got {self.vane_rate_limit}')


class ActuatorModel:
    """Commands -> actual module inputs -> body wrench (see the module docstring).

    The lag and rate limit work on Python floats (a dozen inputs: faster than NumPy
    calls); eq. (2) and the product with B_FA are NumPy.

    Args:
        vehicle: gives N, the input box at T_hov, kL, kL' and B_FA.
        options: lag and rate limit.
        initial_inputs: (N, 4) actual inputs at start; hover (T_hov, vanes centred) by default.
    """

    def __init__(
        self, vehicle: Vehicle, options: ActuatorOptions | None = None, initial_inputs: ArrayLike | None = None
    ) -> None:
        self.vehicle = vehicle
        self.options = options or ActuatorOptions()
        self.n_modules = vehicle.n_modules
        lower, upper = vehicle.module_input_box()
        self.lower = np.tile(lower, (self.n_modules, 1))  # (N, 4)
        self.upper = np.tile(upper, (self.n_modules, 1))  # (N, 4)
        self._fa = np.array(vehicle.fa_matrix)  # B_FA, (6, 4N)
        self._initial = None if initial_inputs is None else self._checked(initial_inputs)
        self._lag_dt = math.nan
        self._lag_gain = 1.0
        self._fixed: dict[int, float] = {}
        self.reset()

    def reset(self) -> None:
        """Actual inputs and commands back to the initial inputs (hover by default)."""
        if self._initial is None:
            hover = np.zeros((self.n_modules, INPUTS_PER_MODULE))
            hover[:, 0] = self.vehicle.hover_thrust
        else:
            hover = self._initial
        self._u = np.clip(hover, self.lower, self.upper).reshape(-1).tolist()  # 4N actual inputs
        self._target = list(self._u)  # 4N clipped commands
        self.clipped = False
        self._settled = True
        self._wrench = self._evaluate()

    @property
    def inputs(self) -> NDArray[np.float64]:
        """Actual inputs after lag and rate limit, (N, 4) [T (N), alpha_x, alpha_y, alpha_z (rad)] (copy)."""
        return np.array(self._u).reshape(self.n_modules, INPUTS_PER_MODULE)

    @property
    def target(self) -> NDArray[np.float64]:
        """The held commands after clipping, (N, 4) (copy)."""
        return np.array(self._target).reshape(self.n_modules, INPUTS_PER_MODULE)

    def _checked(self, commands: ArrayLike) -> NDArray[np.float64]:
        u = np.asarray(commands, dtype=float)
        if u.shape != (self.n_modules, INPUTS_PER_MODULE):
            raise ValueError(f'commands must have shape ({self.n_modules}, {INPUTS_PER_MODULE}), got {u.shape}')
        if not np.all(np.isfinite(u)):
            raise ValueError('commands contain NaN or Inf')
        return u

    def set_commands(self, commands: ArrayLike) -> None:
        """Hold new commands (N, 4), clipped to the input box (eq. 4).

        Raises:
            ValueError: wrong shape or non-finite; the previous commands are kept.
        """
        u = self._checked(commands)
        target = np.clip(u, self.lower, self.upper)
        self.clipped = bool(np.any(target != u))
        self._target = target.reshape(-1).tolist()
        for index, value in self._fixed.items():
            self._target[index] = value
        self._settled = self._target == self._u

    def fix_inputs(self, fixed: Mapping[int, float]) -> None:
        """Failed actuators: entry ``4 i + j`` of u (module i, input j) stays at its value
        whatever is commanded, at once and outside the box if need be (a stopped fan has
        T = 0, and then its vanes give no force either: eq. 2 with the actual thrust).
        Replaces any previous set; ``{}`` repairs everything.

        Raises:
            ValueError: an index outside 0..4N-1 or a non-finite value.
        """
        checked = {}
        for index, value in fixed.items():
            if not (0 <= int(index) < INPUTS_PER_MODULE * self.n_modules) or not math.isfinite(value):
                raise ValueError(
                    f'fixed input {index}: {value} is not a finite value of an input 0..{4 * self.n_modules - 1}'
                )
            checked[int(index)] = float(value)
        self._fixed = checked
        for index, value in checked.items():
            self._u[index] = value
            self._target[index] = value
        self._settled = self._target == self._u
        self._wrench = self._evaluate()

    def advance(self, dt: float) -> tuple[float, ...]:
        """Move the actual inputs over ``dt`` (s); return ``[f_c; tau_c]`` body FRD (N, N m), 6 floats."""
        if self._settled:
            return self._wrench
        opts = self.options
        u, target = self._u, self._target
        tau = opts.thrust_time_constant
        if tau > 0.0 and dt != self._lag_dt:
            self._lag_dt, self._lag_gain = dt, -math.expm1(-dt / tau)
        lag = self._lag_gain if tau > 0.0 else 1.0
        step = opts.vane_rate_limit * dt
        settled = True
        for i in range(0, len(u), INPUTS_PER_MODULE):
            gap = target[i] - u[i]
            if abs(gap) <= SETTLED_THRUST or lag == 1.0:
                u[i] = target[i]
            else:
                u[i] += gap * lag
                settled = False
            for j in range(i + 1, i + INPUTS_PER_MODULE):
                gap = target[j] - u[j]
                if gap > step:
                    u[j] += step
                    settled = False
                elif gap < -step:
                    u[j] -= step
                    settled = False
                else:
                    u[j] = target[j]
        self._settled = settled
        self._wrench = self._evaluate()
        return self._wrench

    def module_wrenches(self) -> NDArray[np.float64]:
        """w_bar from eq. (2) with the actual thrust, (4N,) [T, F_x, F_y, tau_z] per module frame."""
        return module_wrench(self.vehicle.module, self.inputs).reshape(-1)

    def body_wrench(self) -> tuple[float, ...]:
        """[f_c; tau_c] = B_FA w_bar (eqs. 7-8), body FRD (N, N m), 6 floats."""
        return self._wrench

    def _evaluate(self) -> tuple[float, ...]:
        return tuple(np.dot(self._fa, self.module_wrenches()).tolist())
