"""What the actuators make of the module commands, for an estimator that sees only the commands.

The fans and vanes do not follow a command at once: a ducted fan's thrust lags it, a
vane servo moves at a bounded rate, and a command outside the input box of eq. (4) is
clipped. An estimator comparing the commanded wrench with the motion must compare the
motion with what the actuators made, or every fast command change (a recovery after a
failure, a saturated manoeuvre) shows as a residual. :class:`ActuatorPrediction` runs
the model the plant runs (``modular_vtol_sim.plant.actuators``, which this package may
not import) forward from the commands, per module ``[T, alpha_x, alpha_y, alpha_z]``:

1. the command is clipped to the input box of eq. (4) at the vehicle's ``T_hov``;
2. inputs known to be held (a stopped fan's four at 0, a stuck vane at its angle) take
   their held value whatever is commanded, at once;
3. the thrust follows ``T_dot = (T_cmd - T) / tau`` (first order, ``tau`` >= 0);
4. each vane moves towards its command at most at ``vane_rate_limit`` (rad/s).

Over an interval ``dt`` with the command held (zero-order hold), steps 3-4 are solved
exactly, and :meth:`ActuatorPrediction.advance` returns the inputs' **mean** over the
interval, the quantity the finite differences of odometry measure (:mod:`.motion`):
from ``T_0`` towards ``T_c``, ``T(dt) = T_c + (T_0 - T_c) e^{-dt/tau}`` and the mean
``T_c + (T_0 - T_c) (tau / dt) (1 - e^{-dt/tau})``; a vane ``g = alpha_c - alpha_0`` away
moves for ``t* = |g| / rate``, its mean ``alpha_c - g t* / (2 dt)`` if ``t* <= dt`` and
``alpha_0 + sign(g) rate dt / 2`` otherwise. The wrench of eq. (2) is bilinear in T and
alpha; evaluating it at the mean inputs is exact to first order in their change over dt.

>>> from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
>>> triangle = ring(PROTOTYPE_MODULE, 3, 0.7)
>>> hover = np.tile([triangle.hover_thrust, 0.0, 0.0, 0.0], (3, 1))
>>> fans = ActuatorPrediction(triangle, thrust_time_constant=0.02, vane_rate_limit=10.0)
>>> bool(np.all(fans.advance(hover, 0.005) == hover))        # the first command: taken as reached
True
>>> step = hover.copy()
>>> step[0, :2] += [1.0, 0.1]                                 # +1 N and 0.1 rad on module 0
>>> (fans.advance(step, 0.005)[0] - hover[0]).round(4).tolist()   # mean: 1 - 4 (1 - e^-0.25) N, 0.025 rad
[0.1152, 0.025, 0.0, 0.0]
>>> (fans.inputs[0] - hover[0]).round(4).tolist()             # at the end: 1 - e^-0.25 N, 10 rad/s x 5 ms
[0.2212, 0.05, 0.0, 0.0]
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from modular_vtol_model.analysis.failures import INPUTS_PER_MODULE
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.vehicle import Vehicle


class ActuatorPrediction:
    """The actual module inputs predicted from the commands (the module docstring).

    Args:
        vehicle: N, the input box of eq. (4) at its ``T_hov``.
        thrust_time_constant: tau of the thrust lag (s), >= 0; 0 = the thrust follows at once.
        vane_rate_limit: largest vane speed (rad/s), > 0; ``inf`` = the vanes follow at once.
        held: entries ``4 i + j`` held at a value whatever is commanded (N or rad).
    """

    def __init__(
        self,
        vehicle: Vehicle,
        thrust_time_constant: float = 0.0,
        vane_rate_limit: float = math.inf,
        held: Mapping[int, float] | None = None,
    ) -> None:
        if not (math.isfinite(thrust_time_constant) and thrust_time_constant >= 0.0):
            raise ModelError(f'thrust_time_constant must be finite and >= 0, got {thrust_time_constant!r}')
        if not vane_rate_limit > 0.0:
            raise ModelError(f'vane_rate_limit must be > 0, got {vane_rate_limit!r}')
        self.thrust_time_constant = float(thrust_time_constant)
        self.vane_rate_limit = float(vane_rate_limit)
        self._n = vehicle.n_modules
        lower, upper = vehicle.module.input_box(vehicle.hover_thrust)
        self._lower, self._upper = np.tile(lower, (self._n, 1)), np.tile(upper, (self._n, 1))
        self.held: dict[int, float] = {}
        for index, value in (held or {}).items():
            if not 0 <= index < INPUTS_PER_MODULE * self._n or not math.isfinite(value):
                raise ModelError(f'held input {index!r}: {value!r} is not an input of {vehicle.name} at a finite value')
            self.held[int(index)] = float(value)
        self._held_index = np.array(sorted(self.held), dtype=np.int64)
        self._held_value = np.array([self.held[i] for i in sorted(self.held)])
        #: The predicted inputs at the end of the last interval, (N, 4); None before the first.
        self.inputs: NDArray[np.float64] | None = None

    def reset(self) -> None:
        """Forget the actuators' state: the next command is taken as reached."""
        self.inputs = None

    def take_over(self, other: ActuatorPrediction) -> None:
        """Continue from ``other``'s state (same module count), with this one's held inputs."""
        if other.inputs is None:
            self.inputs = None
            return
        if other.inputs.shape != (self._n, INPUTS_PER_MODULE):
            raise ModelError(f'cannot continue the actuators of {other.inputs.shape[0]} modules with {self._n}')
        self.inputs = other.inputs.copy()
        self.inputs.reshape(-1)[self._held_index] = self._held_value

    def target(self, commands: NDArray[np.float64]) -> NDArray[np.float64]:
        """Steps 1-2: ``commands`` (N, 4) clipped to the box, held inputs at their value, (N, 4)."""
        target = np.clip(commands, self._lower, self._upper)
        target.reshape(-1)[self._held_index] = self._held_value
        return target

    def advance(self, commands: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
        """The mean inputs (N, 4) over ``dt`` (s, > 0) with ``commands`` (N, 4) held; the
        state moves to the interval's end."""
        mean, self.inputs = self.interval(commands, dt)
        return mean

    def interval(self, commands: NDArray[np.float64], dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The mean inputs over ``dt`` (s, > 0) with ``commands`` held and the inputs at its
        end, each (N, 4), from the present state (which does not change)."""
        target = self.target(commands)
        start = self.inputs
        if start is None:
            return target, target.copy()
        mean, end = np.empty_like(target), np.empty_like(target)
        tau = self.thrust_time_constant
        if tau > 0.0:
            decay = math.exp(-dt / tau)
            gap = start[:, 0] - target[:, 0]
            end[:, 0] = target[:, 0] + gap * decay
            mean[:, 0] = target[:, 0] + gap * (tau / dt) * (1.0 - decay)
        else:
            end[:, 0] = mean[:, 0] = target[:, 0]
        if math.isinf(self.vane_rate_limit):
            end[:, 1:] = mean[:, 1:] = target[:, 1:]
        else:
            gap = target[:, 1:] - start[:, 1:]
            reach = np.abs(gap) / self.vane_rate_limit  # s each vane needs to get there
            travel = np.sign(gap) * self.vane_rate_limit * dt  # how far it gets if it does not
            arrives = reach <= dt
            end[:, 1:] = np.where(arrives, target[:, 1:], start[:, 1:] + travel)
            mean[:, 1:] = np.where(arrives, target[:, 1:] - gap * reach / (2.0 * dt), start[:, 1:] + 0.5 * travel)
        for out in (mean, end):  # a held input is at its value at once
            out.reshape(-1)[self._held_index] = self._held_value
        return mean, end


__all__ = ['ActuatorPrediction']
