"""The compiled pose controller against the laws of controller.py's docstring written in numpy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from modular_vtol_allocator.control.controller import (
    DEFAULT_GAINS,
    ControlMode,
    PoseController,
    PoseSetpoint,
    attitude_error,
    thrust_attitude,
)
from modular_vtol_model import load_vehicle

#: Round-off on wrenches of ~50 N and on unit vectors.
WRENCH_TOLERANCE = 1e-11
UNIT_TOLERANCE = 1e-14


def _reference_step(vehicle, mode, gains, integral, p, v, rot, w, setpoint, dt, saturated):
    """(wrench, integral, R_d) of one step of the documented laws."""
    e3 = np.array([0.0, 0.0, 1.0])
    error = p - setpoint.position
    if not saturated:
        bound = np.where(gains.position_ki > 0, gains.integral_limit / np.maximum(gains.position_ki, 1e-300), 0.0)
        integral = np.clip(integral + error * dt, -bound, bound)
    accel = -gains.position_kp * error - gains.position_kd * v - gains.position_ki * integral
    force_world = vehicle.total_mass * (accel - vehicle.gravity * e3)
    if mode is ControlMode.FULLY_ACTUATED:
        desired = setpoint.rotation
        force_body = rot.T @ force_world
    else:
        yaw = math.atan2(setpoint.rotation[1, 0], setpoint.rotation[0, 0])
        b3 = -force_world / np.linalg.norm(force_world)
        if b3[2] < math.cos(gains.max_tilt):
            horizontal = -force_world[:2] / np.linalg.norm(force_world[:2])
            b3 = np.array([*(math.sin(gains.max_tilt) * horizontal), math.cos(gains.max_tilt)])
        b2 = np.cross(b3, [math.cos(yaw), math.sin(yaw), 0.0])
        b2 /= np.linalg.norm(b2)
        desired = np.column_stack([np.cross(b2, b3), b2, b3])
        force_body = np.array([0.0, 0.0, force_world @ rot[:, 2]])
    m = desired.T @ rot - rot.T @ desired
    e_r = 0.5 * np.array([m[2, 1], m[0, 2], m[1, 0]])
    j = vehicle.inertia
    torque = j @ (-gains.attitude_kp * e_r - gains.attitude_kd * w) + np.cross(w, j @ w)
    return np.concatenate([force_body, torque]), integral, desired


@pytest.mark.parametrize(('name', 'mode'), [('planar3', 'fa'), ('planar3', 'vt'), ('planar2', 'vt')])
def test_compiled_step_follows_the_documented_laws(vehicles_dir, name, mode):
    vehicle = load_vehicle(vehicles_dir / f'{name}.yaml')
    mode = ControlMode(mode)
    controller = PoseController(vehicle, mode, DEFAULT_GAINS)
    integral = np.zeros(3)
    rng = np.random.default_rng(11)
    tilted = bounded = 0
    bound = DEFAULT_GAINS.integral_limit / DEFAULT_GAINS.position_ki
    for k in range(300):
        p, v, w = rng.normal(0.0, 0.5, 3), rng.normal(0.0, 1.0, 3), rng.normal(0.0, 1.0, 3)
        if k % 3 == 0:
            p = p * 40.0  # far off: the vt tilt limit and the integral bound act
        rot = Rotation.random(random_state=k).as_matrix()
        setpoint = PoseSetpoint.level(rng.normal(0.0, 1.0, 3), yaw=rng.uniform(-math.pi, math.pi))
        dt, saturated = rng.uniform(0.002, 0.02), bool(rng.uniform() < 0.2)
        expected, integral, desired = _reference_step(
            vehicle, mode, DEFAULT_GAINS, integral, p, v, rot, w, setpoint, dt, saturated
        )
        wrench = controller.update(p, v, rot, w, setpoint, dt, saturated)
        np.testing.assert_allclose(wrench, expected, rtol=0, atol=WRENCH_TOLERANCE)
        np.testing.assert_allclose(controller.integral, integral, rtol=0, atol=UNIT_TOLERANCE)
        np.testing.assert_allclose(controller.desired_rotation, desired, rtol=0, atol=UNIT_TOLERANCE)
        tilted += mode is ControlMode.VECTORED_THRUST and desired[2, 2] < math.cos(DEFAULT_GAINS.max_tilt) + 1e-9
        bounded += bool(np.any(np.abs(integral) == bound))
    assert bounded > 10  # the anti-windup bound acted
    assert mode is ControlMode.FULLY_ACTUATED or tilted > 10  # the tilt limit was reached


def test_update_state_is_update_on_the_state_vector(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    by_parts, by_vector = PoseController(vehicle, 'fa'), PoseController(vehicle, 'fa')
    setpoint = PoseSetpoint.level([0.2, -0.1, -1.0], yaw=0.4)
    p, v, w = np.array([0.1, 0.3, -0.8]), np.array([0.2, -0.1, 0.05]), np.array([0.3, -0.2, 0.1])
    rot = Rotation.from_euler('ZYX', [0.3, 0.1, -0.2]).as_matrix()
    for _ in range(3):
        a = by_parts.update(p, v, rot, w, setpoint, 0.005)
        b = by_vector.update_state(np.concatenate([p, v, rot.ravel(), w]), setpoint, 0.005)
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(by_parts.integral, by_vector.integral)
    with pytest.raises(ValueError, match='NaN or Inf'):
        by_vector.update_state(np.full(18, math.nan), setpoint, 0.005)
    with pytest.raises(ValueError, match='shape'):
        by_vector.update_state(np.zeros(12), setpoint, 0.005)
    np.testing.assert_array_equal(by_parts.integral, by_vector.integral)  # the rejected steps left no trace


def test_the_public_parts_are_the_kernel_s():
    rot = Rotation.from_rotvec([0.2, -0.1, 0.3]).as_matrix()
    desired = Rotation.from_rotvec([0.0, 0.1, -0.2]).as_matrix()
    m = desired.T @ rot - rot.T @ desired
    np.testing.assert_allclose(attitude_error(rot, desired), 0.5 * np.array([m[2, 1], m[0, 2], m[1, 0]]), atol=1e-15)
    rd = thrust_attitude([0.0, 0.0, 0.0], yaw=0.5, max_tilt=0.3)  # free fall asked: stay level, keep the yaw
    np.testing.assert_allclose(rd, Rotation.from_euler('z', 0.5).as_matrix(), atol=1e-15)
