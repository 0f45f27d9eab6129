"""What can happen to the simulated vehicle in flight: parts that join or leave the rigid
body, and actuators that fail.

Body events change the vehicle and re-express the state of eq. (9) with linear and
angular momentum conserved (:mod:`modular_vtol_sim.plant.body_change`):

* :class:`AttachPayload`: a payload at rest in the world is picked up (structure frame
  position);
* :class:`DetachPayload`: the payload is let go (it leaves on its rigid motion);
* :class:`DockModule`: a module joins at a structure-frame position and yaw, arriving
  with the structure's own motion at that point;
* :class:`UndockModule`: a module leaves on its rigid motion; the modules after it are
  renumbered.

Failure events hold inputs whatever is commanded
(:meth:`~modular_vtol_sim.plant.actuators.ActuatorModel.fix_inputs`):

* :class:`StopFan`: the fan stops, ``T = 0``; its vanes, in a stream that no longer
  flows, make nothing (eq. 2 with the actual thrust); all four inputs are held at 0, the
  ``thrust_lost`` failure of :mod:`modular_vtol_model.analysis.failures`;
* :class:`StickVane`: one vane holds an angle (rad).

:class:`~modular_vtol_sim.plant.dynamics.Plant` applies them (``Plant.apply_event``, or
at their times, :class:`ScheduledEvent`, inside its stepping); each event also names the
formation update that tells the controller and the allocator
(:attr:`formation_change`, a change of :mod:`modular_vtol_model.model.reconfiguration`).

>>> import numpy as np
>>> from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
>>> from modular_vtol_model.model.state import RigidBodyState
>>> triangle = ring(PROTOTYPE_MODULE, 3, 0.7)
>>> change, modules = UndockModule(1).body_change(RigidBodyState(), triangle)
>>> change.vehicle.n_modules, modules
(2, (0, 2))
>>> StickVane(0, 1, 0.1).held_inputs(triangle), StickVane(0, 1, 0.1).formation_change
({1: 0.1}, {'stick_actuator': {'module': 0, 'actuator': 'vane_x', 'angle': 0.1}})
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from modular_vtol_model.analysis.failures import ACTUATOR_NAMES, INPUTS_PER_MODULE, Failure, FailureValue
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.vehicle import Payload, Vehicle
from modular_vtol_sim.plant.body_change import (
    BodyChange,
    attach_payload,
    detach_payload,
    dock_module,
    undock_module,
)

#: The vanes of a module by name: inputs 1-3 of ``u = [T, alpha_x, alpha_y, alpha_z]``.
VANE_NAMES = ACTUATOR_NAMES[1:]

#: Which module each module of the vehicle after a body change was before it (None: one
#: that joined): the actuator states and failures of the modules that stay go with them.
ModuleMap = tuple[int | None, ...]


def _unchanged(vehicle: Vehicle) -> ModuleMap:
    return tuple(range(vehicle.n_modules))


def _module_index(module: int, vehicle: Vehicle) -> int:
    if not 0 <= module < vehicle.n_modules:
        raise ModelError(f'module {module} out of range 0..{vehicle.n_modules - 1}')
    return module


@dataclass(frozen=True, eq=False)
class AttachPayload:
    """A payload at rest in the world is picked up, at its structure-frame position."""

    #: Its name (the key of a scenario file's event).
    name: ClassVar[str] = 'attach_payload'

    payload: Payload

    def body_change(self, state: RigidBodyState, vehicle: Vehicle) -> tuple[BodyChange, ModuleMap]:
        """The new vehicle and state; the modules stay as they are."""
        return attach_payload(state, vehicle, self.payload, at_rest=True), _unchanged(vehicle)

    @property
    def formation_change(self) -> dict[str, Any]:
        """The change of a formation update."""
        position = [float(c) for c in np.asarray(self.payload.position, dtype=float)]
        return {'attach_payload': {'mass': float(self.payload.mass), 'position': position}}


@dataclass(frozen=True)
class DetachPayload:
    """The payload is let go."""

    #: Its name (the key of a scenario file's event).
    name: ClassVar[str] = 'detach_payload'

    def body_change(self, state: RigidBodyState, vehicle: Vehicle) -> tuple[BodyChange, ModuleMap]:
        """The new vehicle and state; the modules stay as they are."""
        if vehicle.payload is None:
            raise ModelError('the vehicle carries no payload to let go')
        return detach_payload(state, vehicle), _unchanged(vehicle)

    @property
    def formation_change(self) -> dict[str, Any]:
        """The change of a formation update."""
        return {'detach_payload': True}


@dataclass(frozen=True, eq=False)
class DockModule:
    """A module joins at ``position`` (structure frame FRD, m) with ``yaw`` (rad); it
    becomes the last module."""

    #: Its name (the key of a scenario file's event).
    name: ClassVar[str] = 'dock_module'

    position: NDArray[np.float64]
    yaw: float = 0.0

    def body_change(self, state: RigidBodyState, vehicle: Vehicle) -> tuple[BodyChange, ModuleMap]:
        """The new vehicle and state; the new module is the last."""
        change = dock_module(state, vehicle, np.asarray(self.position, dtype=float), float(self.yaw))
        return change, (*_unchanged(vehicle), None)

    @property
    def formation_change(self) -> dict[str, Any]:
        """The change of a formation update."""
        position = [float(c) for c in np.asarray(self.position, dtype=float)]
        return {'add_module': {'position': position, 'yaw': float(self.yaw)}}


@dataclass(frozen=True)
class UndockModule:
    """Module ``module`` leaves; those after it are renumbered."""

    #: Its name (the key of a scenario file's event).
    name: ClassVar[str] = 'undock_module'

    module: int

    def body_change(self, state: RigidBodyState, vehicle: Vehicle) -> tuple[BodyChange, ModuleMap]:
        """The new vehicle and state; the modules without the one that left."""
        index = _module_index(self.module, vehicle)
        if vehicle.n_modules == 1:
            raise ModelError('the last module cannot leave')
        change = undock_module(state, vehicle, index)
        return change, tuple(i for i in range(vehicle.n_modules) if i != index)

    @property
    def formation_change(self) -> dict[str, Any]:
        """The change of a formation update."""
        return {'remove_module': int(self.module)}


@dataclass(frozen=True)
class StopFan:
    """Module ``module``'s fan stops: all four inputs held at 0 (``thrust_lost``)."""

    #: Its name (the key of a scenario file's event).
    name: ClassVar[str] = 'stop_fan'

    module: int

    def held_inputs(self, vehicle: Vehicle) -> dict[int, float]:
        """Entries ``4 i + j`` of the inputs held, and their values."""
        return Failure(modules=(self.module,), value=FailureValue.THRUST_LOST).fixed_inputs(vehicle)

    @property
    def formation_change(self) -> dict[str, Any]:
        """The change of a formation update."""
        return {'fail_module': int(self.module)}


@dataclass(frozen=True)
class StickVane:
    """Vane ``vane`` (1-3: x, y, z, :data:`VANE_NAMES`) of module ``module`` holds ``angle`` (rad)."""

    #: Its name (the key of a scenario file's event).
    name: ClassVar[str] = 'stick_vane'

    module: int
    vane: int
    angle: float

    def __post_init__(self) -> None:
        if not 1 <= self.vane < INPUTS_PER_MODULE:
            raise ModelError(f'vane {self.vane} is not one of 1..{INPUTS_PER_MODULE - 1} ({", ".join(VANE_NAMES)})')

    def held_inputs(self, vehicle: Vehicle) -> dict[int, float]:
        """Entries ``4 i + j`` of the inputs held, and their values."""
        return {INPUTS_PER_MODULE * _module_index(self.module, vehicle) + self.vane: float(self.angle)}

    @property
    def formation_change(self) -> dict[str, Any]:
        """The change of a formation update."""
        stuck = {'module': int(self.module), 'actuator': ACTUATOR_NAMES[self.vane], 'angle': float(self.angle)}
        return {'stick_actuator': stuck}


#: Events that change the rigid body.
BodyEvent = AttachPayload | DetachPayload | DockModule | UndockModule
#: Events that hold inputs.
FailureEvent = StopFan | StickVane
#: Anything :meth:`Plant.apply_event <modular_vtol_sim.plant.dynamics.Plant.apply_event>` takes.
PlantEvent = BodyEvent | FailureEvent
#: The names of the events (:attr:`AttachPayload.name`, ...).
EVENT_NAMES = tuple(kind.name for kind in (AttachPayload, DetachPayload, DockModule, UndockModule, StopFan, StickVane))


@dataclass(frozen=True)
class ScheduledEvent:
    """``event`` at ``time`` (s of plant time): applied at the first step boundary at or after it."""

    time: float
    event: PlantEvent


@dataclass(frozen=True, eq=False)
class AppliedEvent:
    """An event as the plant applied it.

    Attributes:
        time: plant time it was applied at (s), a step boundary.
        event: the event.
        com_shift: how far the centre of mass, the odometry reference point, jumped,
            world NED (m); zero for a failure.
    """

    time: float
    event: PlantEvent
    com_shift: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
