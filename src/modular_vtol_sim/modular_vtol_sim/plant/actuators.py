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

Steps 1-4 are numba kernels on flat (4N,) arrays, :func:`hold_commands` and
:func:`actuator_step`: :class:`ActuatorModel` calls them, and so does the plant's
compiled step (:func:`~modular_vtol_sim.plant.dynamics.advance_plant`), so the model
has one home.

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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from modular_vtol_allocator.allocation.kernels import ALLOCATION_FREE, entry_point
from modular_vtol_model.model.module import module_wrench
from modular_vtol_model.model.vehicle import Vehicle

#: Inputs per module: [T, alpha_x, alpha_y, alpha_z].
INPUTS_PER_MODULE = 4

#: A lagged thrust closer than this to its command (N) is set equal to it, so the
#: wrench stops changing and need not be recomputed: 1e-12 N is far below any
#: force the model resolves and far above round-off on thrusts of ~10 N.
SETTLED_THRUST = 1e-12

#: What a ValueError says of commands with a NaN or Inf.
NOT_FINITE_COMMANDS = 'commands contain NaN or Inf'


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


@njit(
    'UniTuple(boolean, 3)(float64[::1], float64[::1], float64[::1], int64[::1], float64[::1], float64[::1],'
    ' float64[::1])',
    cache=True,
    **ALLOCATION_FREE,
    inline='always',
)
def hold_commands(
    commands: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    fixed_index: NDArray[np.int64],
    fixed_value: NDArray[np.float64],
    target: NDArray[np.float64],
    inputs: NDArray[np.float64],
) -> tuple[bool, bool, bool]:
    """Step 1: ``target`` (4N,) becomes ``commands`` (4N,) clipped to ``[lower, upper]``
    (eq. 4), then entries ``fixed_index`` set to ``fixed_value`` (failed inputs).

    Returns ``(finite, clipped, settled)``: whether every command is finite (if not,
    nothing is written), whether clipping changed one, whether ``target`` equals the
    actual ``inputs`` (4N,).
    """
    for c in range(commands.shape[0]):
        if not math.isfinite(commands[c]):
            return False, False, False
    clipped = False
    for c in range(commands.shape[0]):
        value = commands[c]
        if value < lower[c]:
            value = lower[c]
        elif value > upper[c]:
            value = upper[c]
        clipped = clipped or value != commands[c]
        target[c] = value
    for k in range(fixed_index.shape[0]):
        target[fixed_index[k]] = fixed_value[k]
    settled = True
    for c in range(target.shape[0]):
        settled = settled and target[c] == inputs[c]
    return True, clipped, settled


@njit('void(float64[::1], float64[::1], float64[:, ::1], float64[::1])', cache=True, **ALLOCATION_FREE, inline='always')
def inputs_wrench(
    inputs: NDArray[np.float64], lift: NDArray[np.float64], fa: NDArray[np.float64], wrench: NDArray[np.float64]
) -> None:
    """Step 4: ``wrench`` (6,) = ``B_FA w_bar`` (eqs. 7-8), body FRD (N, N m), with ``w_bar``
    from eq. (2) at the actual thrust: ``w = [T, (alpha_x kL) T, (alpha_y kL) T, (alpha_z kL') T]``
    per module of ``inputs`` (4N,), ``lift = [1, kL, kL, kL']``; the compiled form of
    :func:`~modular_vtol_model.model.module.module_wrench`."""
    for r in range(6):
        wrench[r] = 0.0
    for c in range(0, inputs.shape[0], INPUTS_PER_MODULE):
        thrust = inputs[c]
        for j in range(INPUTS_PER_MODULE):
            w = thrust * lift[0] if j == 0 else inputs[c + j] * lift[j] * thrust
            for r in range(6):
                wrench[r] += fa[r, c + j] * w


@njit(
    'boolean(float64[::1], float64[::1], float64, float64, float64[::1], float64[:, ::1], float64[::1], boolean)',
    cache=True,
    **ALLOCATION_FREE,
    inline='always',
)
def actuator_step(
    inputs: NDArray[np.float64],
    target: NDArray[np.float64],
    lag: float,
    vane_step: float,
    lift: NDArray[np.float64],
    fa: NDArray[np.float64],
    wrench: NDArray[np.float64],
    settled: bool,
) -> bool:
    """Steps 2-4 over one plant step, in place: the actual ``inputs`` (4N,) move towards
    ``target`` (4N,), the thrust by the fraction ``lag`` of its gap (1 - e^{-dt/tau}, or
    1 without lag), a vane by at most ``vane_step`` (rad), and ``wrench`` (6,) is
    re-evaluated (:func:`inputs_wrench`). Returns whether the inputs now equal the target;
    with ``settled`` already True nothing changes."""
    if settled:
        return True
    settled = True
    for i in range(0, inputs.shape[0], INPUTS_PER_MODULE):
        gap = target[i] - inputs[i]
        if abs(gap) <= SETTLED_THRUST or lag == 1.0:
            inputs[i] = target[i]
        else:
            inputs[i] += gap * lag
            settled = False
        for j in range(i + 1, i + INPUTS_PER_MODULE):
            gap = target[j] - inputs[j]
            if gap > vane_step:
                inputs[j] += vane_step
                settled = False
            elif gap < -vane_step:
                inputs[j] -= vane_step
                settled = False
            else:
                inputs[j] = target[j]
    inputs_wrench(inputs, lift, fa, wrench)
    return settled


_hold_commands = entry_point(hold_commands)
_actuator_step = entry_point(actuator_step)


class ActuatorModel:
    """Commands -> actual module inputs -> body wrench (see the module docstring).

    The state is flat (4N,) arrays (``4 i + j``: module i, input j) that the kernels
    update in place.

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
        self._lower_flat, self._upper_flat = self.lower.reshape(-1), self.upper.reshape(-1)
        module = vehicle.module
        #: ``[1, kL, kL, kL']``: eq. (2)'s factors of the inputs (:func:`inputs_wrench`).
        self.lift = np.array([1.0, module.k_lift, module.k_lift, module.k_lift_yaw])
        #: B_FA, (6, 4N).
        self.fa = np.ascontiguousarray(vehicle.fa_matrix, dtype=np.float64)
        self._initial = None if initial_inputs is None else self._checked(initial_inputs)
        self._fixed_index = np.zeros(0, dtype=np.int64)
        self._fixed_value = np.zeros(0)
        #: The actual inputs (4N,) and the held, clipped commands (4N,), flat.
        self.flat_inputs = np.zeros(INPUTS_PER_MODULE * self.n_modules)
        self.flat_target = np.zeros(INPUTS_PER_MODULE * self.n_modules)
        #: ``[f_c; tau_c]`` (6,) body FRD (N, N m) of :attr:`flat_inputs`.
        self.wrench = np.zeros(6)
        self.settled = True
        self.reset()

    def reset(self) -> None:
        """Actual inputs and commands back to the initial inputs (hover by default)."""
        if self._initial is None:
            hover = np.zeros((self.n_modules, INPUTS_PER_MODULE))
            hover[:, 0] = self.vehicle.hover_thrust
        else:
            hover = self._initial
        self.flat_inputs[:] = np.clip(hover, self.lower, self.upper).reshape(-1)
        self.flat_target[:] = self.flat_inputs
        self.clipped = False
        self.settled = True
        inputs_wrench(self.flat_inputs, self.lift, self.fa, self.wrench)

    @property
    def inputs(self) -> NDArray[np.float64]:
        """Actual inputs after lag and rate limit, (N, 4) [T (N), alpha_x, alpha_y, alpha_z (rad)] (copy)."""
        return self.flat_inputs.reshape(self.n_modules, INPUTS_PER_MODULE).copy()

    @property
    def target(self) -> NDArray[np.float64]:
        """The held commands after clipping, (N, 4) (copy)."""
        return self.flat_target.reshape(self.n_modules, INPUTS_PER_MODULE).copy()

    def _shaped(self, commands: ArrayLike) -> NDArray[np.float64]:
        """``commands`` as a C-ordered (N, 4) float array. Raises ValueError: another shape."""
        u = np.ascontiguousarray(commands, dtype=np.float64)
        if u.shape != (self.n_modules, INPUTS_PER_MODULE):
            raise ValueError(f'commands must have shape ({self.n_modules}, {INPUTS_PER_MODULE}), got {u.shape}')
        return u

    def _checked(self, commands: ArrayLike) -> NDArray[np.float64]:
        u = self._shaped(commands)
        if not np.all(np.isfinite(u)):
            raise ValueError(NOT_FINITE_COMMANDS)
        return u

    def set_commands(self, commands: ArrayLike) -> None:
        """Hold new commands (N, 4), clipped to the input box (eq. 4).

        Raises:
            ValueError: wrong shape or non-finite; the previous commands are kept.
        """
        finite, clipped, settled = _hold_commands(
            self._shaped(commands).reshape(-1), self._lower_flat, self._upper_flat, self._fixed_index,
            self._fixed_value, self.flat_target, self.flat_inputs,
        )  # fmt: skip
        if not finite:
            raise ValueError(NOT_FINITE_COMMANDS)
        self.clipped, self.settled = clipped, settled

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
        self._fixed_index = np.array(list(checked), dtype=np.int64)
        self._fixed_value = np.array(list(checked.values()), dtype=np.float64)
        self.flat_inputs[self._fixed_index] = self._fixed_value
        self.flat_target[self._fixed_index] = self._fixed_value
        self.settled = bool(np.array_equal(self.flat_target, self.flat_inputs))
        inputs_wrench(self.flat_inputs, self.lift, self.fa, self.wrench)

    @property
    def fixed_inputs(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """The failed inputs of :meth:`fix_inputs`: their flat indices ``4 i + j`` and values (copies)."""
        return self._fixed_index.copy(), self._fixed_value.copy()

    @property
    def fixed_mapping(self) -> dict[int, float]:
        """The failed inputs of :meth:`fix_inputs` as ``{4 i + j: value}``."""
        return dict(zip(self._fixed_index.tolist(), self._fixed_value.tolist(), strict=True))

    def for_changed_body(self, vehicle: Vehicle, previous: Sequence[int | None]) -> ActuatorModel:
        """The actuators of ``vehicle``, the body after a part joined or left, whose module
        k was module ``previous[k]`` of this model (None: a module that docked).

        A module that stays keeps its state: its actual inputs (the lagged thrust, the
        vane angles) as they are, its held command re-clipped to ``vehicle``'s input box
        (eq. 4 moves with T_hov), its failed inputs. A docked module arrives with the
        thrust that held it up alone, ``T = M g`` (the new T_hov when there is no
        payload), vanes centred, and holds that until commanded.
        """
        if len(previous) != vehicle.n_modules:
            raise ValueError(f'{len(previous)} previous modules given for {vehicle.n_modules} modules')
        model = ActuatorModel(vehicle, self.options)
        arriving = np.array([vehicle.module.mass * vehicle.gravity, 0.0, 0.0, 0.0])
        inputs = self.flat_inputs.reshape(self.n_modules, INPUTS_PER_MODULE)
        target = self.flat_target.reshape(self.n_modules, INPUTS_PER_MODULE)
        new_inputs = model.flat_inputs.reshape(model.n_modules, INPUTS_PER_MODULE)  # views
        new_target = model.flat_target.reshape(model.n_modules, INPUTS_PER_MODULE)
        failed = self.fixed_mapping
        fixed: dict[int, float] = {}
        commanded = np.zeros(model.flat_target.shape, dtype=bool)  # held commands carried over, not failed
        for k, i in enumerate(previous):
            if i is None:
                new_inputs[k], new_target[k] = arriving, arriving
                continue
            new_inputs[k], new_target[k] = inputs[i], target[i]
            for j in range(INPUTS_PER_MODULE):
                old, new = INPUTS_PER_MODULE * i + j, INPUTS_PER_MODULE * k + j
                if old in failed:
                    fixed[new] = failed[old]
                else:
                    commanded[new] = True
        held = model.flat_target.copy()
        np.clip(held, model._lower_flat, model._upper_flat, out=model.flat_target)
        model.clipped = self.clipped or bool(np.any(model.flat_target[commanded] != held[commanded]))
        model.fix_inputs(fixed)  # failed values back (outside the box if need be), the wrench, settled
        return model

    @property
    def flat_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The input box of eq. (4) as flat (4N,) lower and upper bounds (views, read only by callers)."""
        return self._lower_flat, self._upper_flat

    def step_constants(self, dt: float) -> tuple[float, float]:
        """``(lag, vane_step)`` of :func:`actuator_step` for a step ``dt`` (s): the thrust's
        fraction of its gap closed per step (1 without lag) and the largest vane move (rad)."""
        tau = self.options.thrust_time_constant
        return (-math.expm1(-dt / tau) if tau > 0.0 else 1.0), self.options.vane_rate_limit * dt

    def advance(self, dt: float) -> tuple[float, ...]:
        """Move the actual inputs over ``dt`` (s); return ``[f_c; tau_c]`` body FRD (N, N m), 6 floats."""
        lag, vane_step = self.step_constants(dt)
        self.settled = _actuator_step(
            self.flat_inputs, self.flat_target, lag, vane_step, self.lift, self.fa, self.wrench, self.settled
        )
        return self.body_wrench()

    def module_wrenches(self) -> NDArray[np.float64]:
        """w_bar from eq. (2) with the actual thrust, (4N,) [T, F_x, F_y, tau_z] per module frame."""
        return module_wrench(self.vehicle.module, self.inputs).reshape(-1)

    def body_wrench(self) -> tuple[float, ...]:
        """[f_c; tau_c] = B_FA w_bar (eqs. 7-8), body FRD (N, N m), 6 floats."""
        return tuple(self.wrench.tolist())
