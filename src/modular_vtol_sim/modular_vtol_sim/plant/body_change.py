"""The rigid body of eq. (9) when its parts change in flight: a payload picked up or let
go, a module docked or undocked.

The state of eq. (9) is that of the vehicle's centre of mass (position and velocity,
world NED) with the attitude R and body rate omega (body FRD) of the rigid structure.
When a part joins or leaves, the centre of mass jumps (the structure does not move in
that instant) and the state is re-expressed so that the linear momentum and the angular
momentum of everything involved are conserved:

* **joining** (an inelastic, instantaneous rigid union): the part, of mass m_b at
  world position p_b with velocity v_b (a payload at rest on the ground: 0; a docking
  module: the structure's own velocity at that point), joins the body of mass m_a at
  p_a with v_a. The union has mass m = m_a + m_b, centre of mass p = (m_a p_a + m_b
  p_b) / m, velocity v = (m_a v_a + m_b v_b) / m, and body rate omega = J^-1 R^T L, where
  L is the angular momentum of both about p (each body's own R J omega plus m (p_i - p)
  x v_i) and J the union's inertia about p (body frame);
* **leaving**: the part leaves with the rigid motion it had (v_b = v + omega x (p_b -
  p), the same omega); what remains keeps the rigid motion too: its centre of mass p_a =
  (m p - m_b p_b) / m_a moves at v + omega x (p_a - p), omega unchanged. No impulse acts,
  so momentum is conserved exactly.

The odometry reference point is the centre of mass, so it jumps by ``p_new - p_old``
(the structure frame origin does not): :attr:`BodyChange.com_shift` reports it in the
world frame, and the positions published after the event are those of the new centre
of mass.

>>> import numpy as np
>>> from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
>>> from modular_vtol_model.model.state import RigidBodyState
>>> from modular_vtol_model.model.vehicle import Payload
>>> triangle = ring(PROTOTYPE_MODULE, 3, 0.7)
>>> hovering = RigidBodyState(velocity=np.array([1.0, 0.0, 0.0]))
>>> picked = attach_payload(hovering, triangle, Payload(0.5, np.array([0.0, 0.0, 0.0])), at_rest=True)
>>> round(float(picked.state.velocity[0]), 6)   # 4.5 kg at 1 m/s picks up 0.5 kg at rest
0.9
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.frames import yaw_rotation
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.vehicle import Payload, Vehicle


@dataclass(frozen=True)
class BodyChange:
    """The vehicle and state after a part joined or left.

    Attributes:
        vehicle: the new vehicle (modules and payload).
        state: the new state of its centre of mass (eq. 9).
        com_shift: how far the centre of mass (the odometry reference point) jumped,
            world NED (m).
    """

    vehicle: Vehicle
    state: RigidBodyState
    com_shift: NDArray[np.float64]


def world_point(state: RigidBodyState, vehicle: Vehicle, structure_point: NDArray[np.float64]) -> NDArray[np.float64]:
    """A point fixed to the structure (structure frame FRD, m) in the world NED frame."""
    return np.asarray(state.position + state.rotation @ (structure_point - vehicle.center_of_mass), dtype=float)


def point_velocity(
    state: RigidBodyState, vehicle: Vehicle, structure_point: NDArray[np.float64]
) -> NDArray[np.float64]:
    """World velocity of a point fixed to the structure: v + R (omega x r)."""
    offset = structure_point - vehicle.center_of_mass
    return np.asarray(state.velocity + state.rotation @ np.cross(state.angular_velocity, offset), dtype=float)


def join(
    state: RigidBodyState,
    vehicle: Vehicle,
    joined: Vehicle,
    part_mass: float,
    part_position: NDArray[np.float64],
    part_velocity: NDArray[np.float64],
    part_angular_momentum: NDArray[np.float64] | None = None,
) -> BodyChange:
    """The union of the body (``vehicle`` in ``state``) with a part of ``part_mass`` at
    world ``part_position`` moving at ``part_velocity`` (world NED), carrying its own
    ``part_angular_momentum`` about its centre of mass (world; 0 by default); ``joined``
    is the vehicle of the union (see the module docstring)."""
    mass = vehicle.total_mass + part_mass
    position = (vehicle.total_mass * state.position + part_mass * part_position) / mass
    velocity = (vehicle.total_mass * state.velocity + part_mass * part_velocity) / mass
    rotation = state.rotation
    momentum = rotation @ vehicle.inertia @ state.angular_velocity
    momentum = momentum + vehicle.total_mass * np.cross(state.position - position, state.velocity)
    momentum = momentum + part_mass * np.cross(part_position - position, part_velocity)
    if part_angular_momentum is not None:
        momentum = momentum + part_angular_momentum
    omega = np.asarray(np.linalg.solve(joined.inertia, rotation.T @ momentum), dtype=np.float64)
    new_state = RigidBodyState(position=position, velocity=velocity, rotation=rotation, angular_velocity=omega)
    return BodyChange(joined, new_state, position - state.position)


def split(state: RigidBodyState, vehicle: Vehicle, remaining: Vehicle) -> BodyChange:
    """What remains of the body (``remaining``, the same structure frame) when a part
    leaves with its rigid motion (see the module docstring)."""
    position = world_point(state, vehicle, remaining.center_of_mass)
    velocity = point_velocity(state, vehicle, remaining.center_of_mass)
    new_state = RigidBodyState(
        position=position, velocity=velocity, rotation=state.rotation, angular_velocity=state.angular_velocity.copy()
    )
    return BodyChange(remaining, new_state, position - state.position)


def attach_payload(state: RigidBodyState, vehicle: Vehicle, payload: Payload, at_rest: bool = True) -> BodyChange:
    """Pick up ``payload`` (structure frame position): at rest in the world (``at_rest``,
    a pick-up from the ground) or moving with the structure (a load already carried)."""
    if vehicle.payload is not None:
        raise ModelError('the vehicle carries a payload already (the model holds one): detach it first')
    point = np.asarray(payload.position, dtype=float)
    where = world_point(state, vehicle, point)
    speed = np.zeros(3) if at_rest else point_velocity(state, vehicle, point)
    joined = vehicle.with_payload(payload)
    return join(state, vehicle, joined, payload.mass, where, speed)


def detach_payload(state: RigidBodyState, vehicle: Vehicle) -> BodyChange:
    """Let the payload go (it leaves with its rigid motion)."""
    return split(state, vehicle, vehicle.with_payload(None))


def dock_module(state: RigidBodyState, vehicle: Vehicle, position: NDArray[np.float64], yaw: float) -> BodyChange:
    """A module joins rigidly at ``position`` (structure frame) with ``yaw``, arriving with
    the structure's own velocity at that point and its rate (a docking manoeuvre's end)."""
    joined = Vehicle(
        vehicle.module,
        np.vstack([vehicle.positions, position]),
        np.append(vehicle.yaws, yaw),
        payload=vehicle.payload,
        gravity=vehicle.gravity,
        name=vehicle.name,
    )
    point = np.asarray(position, dtype=float)
    own = state.rotation @ _module_inertia(vehicle, yaw) @ state.angular_velocity
    return join(
        state,
        vehicle,
        joined,
        vehicle.module.mass,
        world_point(state, vehicle, point),
        point_velocity(state, vehicle, point),
        own,
    )


def undock_module(state: RigidBodyState, vehicle: Vehicle, index: int) -> BodyChange:
    """Module ``index`` leaves with its rigid motion; the others are renumbered."""
    keep = [i for i in range(vehicle.n_modules) if i != index]
    remaining = Vehicle(
        vehicle.module,
        vehicle.positions[keep],
        vehicle.yaws[keep],
        payload=vehicle.payload,
        gravity=vehicle.gravity,
        name=vehicle.name,
    )
    return split(state, vehicle, remaining)


def _module_inertia(vehicle: Vehicle, yaw: float) -> NDArray[np.float64]:
    """One module's inertia about its own centre of mass, structure frame."""
    rot = yaw_rotation(yaw)
    return np.asarray(rot @ vehicle.module.inertia @ rot.T, dtype=float)
