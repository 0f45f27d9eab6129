"""Parts joining and leaving the rigid body of eq. (9): linear and angular momentum of
everything involved are conserved to round-off, computed here from the point masses and
module inertias one by one (not from the vehicle's lumped mass properties)."""

from __future__ import annotations

import numpy as np
import pytest

from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.frames import yaw_rotation
from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.vehicle import Payload, Vehicle
from modular_vtol_sim.plant.body_change import attach_payload, detach_payload, dock_module, undock_module


def rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    cx, sx, cy, sy = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry)
    about_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    about_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    return yaw_rotation(rz) @ about_y @ about_x


def tumbling() -> RigidBodyState:
    return RigidBodyState(
        position=np.array([1.0, -2.0, -3.0]),
        velocity=np.array([0.7, -0.4, 0.2]),
        rotation=rotation(0.2, -0.3, 1.1),
        angular_velocity=np.array([0.5, -0.8, 0.3]),
    )


def momentum(state: RigidBodyState, vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """(linear, angular about the world origin) of the vehicle, part by part."""
    rot, omega_world = state.rotation, state.rotation @ state.angular_velocity
    linear, angular = np.zeros(3), np.zeros(3)
    parts = [
        (vehicle.module.mass, p, vehicle.module.inertia, y)
        for p, y in zip(vehicle.positions, vehicle.yaws, strict=False)
    ]
    if vehicle.payload is not None:
        parts.append((vehicle.payload.mass, np.asarray(vehicle.payload.position), np.zeros((3, 3)), 0.0))
    for mass, point, inertia, yaw in parts:
        offset = rot @ (point - vehicle.center_of_mass)
        x, v = state.position + offset, state.velocity + np.cross(omega_world, offset)
        own = rot @ yaw_rotation(yaw) @ inertia @ yaw_rotation(yaw).T @ rot.T
        linear += mass * v
        angular += mass * np.cross(x, v) + own @ omega_world
    return linear, angular


def assert_conserved(before: tuple[np.ndarray, np.ndarray], after: tuple[np.ndarray, np.ndarray]) -> None:
    np.testing.assert_allclose(after[0], before[0], rtol=0, atol=1e-12 * max(1.0, np.abs(before[0]).max()))
    np.testing.assert_allclose(after[1], before[1], rtol=0, atol=1e-12 * max(1.0, np.abs(before[1]).max()))


def test_picking_up_a_payload_at_rest_conserves_momentum_and_moves_the_reference_point() -> None:
    vehicle, state = ring(PROTOTYPE_MODULE, 3, 0.7), tumbling()
    payload = Payload(0.5, np.array([0.05, 0.0, 0.2]))
    change = attach_payload(state, vehicle, payload, at_rest=True)
    # the payload at rest carries no momentum: the union has the body's
    assert_conserved(momentum(state, vehicle), momentum(change.state, change.vehicle))
    # the odometry point jumps to the new centre of mass, the structure stays put
    expected_shift = state.rotation @ (change.vehicle.center_of_mass - vehicle.center_of_mass)
    np.testing.assert_allclose(change.com_shift, expected_shift, atol=1e-15)
    np.testing.assert_allclose(change.state.rotation, state.rotation)
    with pytest.raises(ModelError, match='payload already'):
        attach_payload(change.state, change.vehicle, payload)


def test_letting_go_conserves_momentum_with_the_payload_leaving_on_its_rigid_motion() -> None:
    vehicle = ring(PROTOTYPE_MODULE, 3, 0.7).with_payload(Payload(0.8, np.array([0.1, -0.05, 0.3])))
    state = tumbling()
    change = detach_payload(state, vehicle)
    payload = vehicle.payload
    offset = state.rotation @ (np.asarray(payload.position) - vehicle.center_of_mass)
    v_payload = state.velocity + np.cross(state.rotation @ state.angular_velocity, offset)
    x_payload = state.position + offset
    linear, angular = momentum(change.state, change.vehicle)
    linear, angular = linear + payload.mass * v_payload, angular + payload.mass * np.cross(x_payload, v_payload)
    assert_conserved(momentum(state, vehicle), (linear, angular))
    np.testing.assert_allclose(change.state.angular_velocity, state.angular_velocity)


def test_docking_and_undocking_a_module_conserve_momentum() -> None:
    vehicle, state = ring(PROTOTYPE_MODULE, 3, 0.7), tumbling()
    docked = dock_module(state, vehicle, np.array([0.0, -1.4, 0.0]), 0.4)
    assert docked.vehicle.n_modules == 4
    # the module arrives moving with the structure: the union moves on rigidly, momentum of both kept
    new = docked.vehicle
    module_only = Vehicle(vehicle.module, new.positions[3:], new.yaws[3:], gravity=vehicle.gravity)
    part_state = RigidBodyState(
        position=state.position + state.rotation @ (new.positions[3] - vehicle.center_of_mass),
        velocity=state.velocity
        + np.cross(
            state.rotation @ state.angular_velocity, state.rotation @ (new.positions[3] - vehicle.center_of_mass)
        ),
        rotation=state.rotation,
        angular_velocity=state.angular_velocity,
    )
    before = tuple(a + b for a, b in zip(momentum(state, vehicle), momentum(part_state, module_only), strict=False))
    assert_conserved(before, momentum(docked.state, docked.vehicle))
    np.testing.assert_allclose(docked.state.angular_velocity, state.angular_velocity, atol=1e-12)

    undocked = undock_module(docked.state, docked.vehicle, 1)
    leaving = Vehicle(vehicle.module, new.positions[1:2], new.yaws[1:2], gravity=vehicle.gravity)
    leaving_state = RigidBodyState(
        position=docked.state.position + docked.state.rotation @ (new.positions[1] - new.center_of_mass),
        velocity=docked.state.velocity
        + np.cross(
            docked.state.rotation @ docked.state.angular_velocity,
            docked.state.rotation @ (new.positions[1] - new.center_of_mass),
        ),
        rotation=docked.state.rotation,
        angular_velocity=docked.state.angular_velocity,
    )
    after = tuple(
        a + b
        for a, b in zip(momentum(undocked.state, undocked.vehicle), momentum(leaving_state, leaving), strict=False)
    )
    assert_conserved(momentum(docked.state, docked.vehicle), after)
    assert undocked.vehicle.n_modules == 3
