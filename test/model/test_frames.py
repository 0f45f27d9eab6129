"""Frame conversions FRD/NED <-> FLU/ENU and quaternions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from modular_vtol_model.model import frames

unit = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.tuples(unit, unit, unit, unit).filter(lambda q: np.linalg.norm(q) > 0.1))
def test_quaternion_matrix_round_trip_and_scipy_agreement(q):
    q = np.array(q) / np.linalg.norm(q)
    matrix = frames.quaternion_to_matrix(q)
    np.testing.assert_allclose(matrix, Rotation.from_quat(q).as_matrix(), atol=1e-12)
    back = frames.matrix_to_quaternion(matrix)
    assert back[3] >= 0
    # q and -q are the same rotation; at w = 0 either sign is canonical.
    assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-9


def test_conversions_are_proper_rotations_and_involutions():
    for matrix in (frames.FRD_FLU, frames.NED_ENU):
        assert np.linalg.det(matrix) == 1.0
        np.testing.assert_array_equal(matrix @ matrix, np.eye(3))


def test_level_hover_in_both_conventions():
    # Level, nose north: identity in NED/FRD; in ENU/FLU the body x axis points north (= ENU y).
    rotation = frames.attitude_ned_frd_to_enu_flu(np.eye(3))
    np.testing.assert_allclose(rotation @ [1, 0, 0], [0, 1, 0])
    np.testing.assert_allclose(rotation @ [0, 0, 1], [0, 0, 1])  # FLU up is ENU up
    # Thrust along FRD -z is upward in ENU.
    up = frames.ned_to_enu(np.eye(3) @ np.array([0.0, 0.0, -1.0]))
    np.testing.assert_allclose(up, [0, 0, 1])


def test_frame_suffixes():
    assert frames.is_frd_frame('base_link_frd') and not frames.is_frd_frame('base_link')
    assert frames.is_ned_frame('odom_ned') and not frames.is_ned_frame('odom')


angle = st.floats(-np.pi, np.pi, allow_nan=False)
# away from gimbal lock (|pitch| = pi/2), where roll and yaw are not separable
pitch_angle = st.floats(-1.5, 1.5, allow_nan=False)


def test_yaw_rotation_matches_scipy():
    for psi in (0.0, 0.3, -2.0, np.pi):
        expected = Rotation.from_euler('z', psi).as_matrix()
        np.testing.assert_allclose(frames.yaw_rotation(psi), expected, atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(angle, pitch_angle, angle)
def test_rotation_from_euler_matches_scipy_and_inverts(roll, pitch, yaw):
    rotation = frames.rotation_from_euler(roll, pitch, yaw)
    # scipy's intrinsic 'ZYX' is Rz(yaw) Ry(pitch) Rx(roll)
    np.testing.assert_allclose(rotation, Rotation.from_euler('ZYX', [yaw, pitch, roll]).as_matrix(), atol=1e-12)
    back = frames.euler_from_rotation(rotation)
    assert all(isinstance(a, float) for a in back)
    np.testing.assert_allclose(frames.rotation_from_euler(*back), rotation, atol=1e-12)
    # angles themselves come back (modulo 2 pi for roll and yaw at +-pi)
    wrapped = np.angle(np.exp(1j * (np.array(back) - [roll, pitch, yaw])))
    np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)


def test_euler_from_rotation_is_vectorised():
    rng = np.random.default_rng(3)
    angles = np.column_stack([rng.uniform(-3, 3, 12), rng.uniform(-1.5, 1.5, 12), rng.uniform(-3, 3, 12)])
    stack = Rotation.from_euler('ZYX', angles[:, ::-1]).as_matrix().reshape(3, 4, 3, 3)
    roll, pitch, yaw = frames.euler_from_rotation(stack)
    assert roll.shape == pitch.shape == yaw.shape == (3, 4)
    np.testing.assert_allclose(np.stack([roll, pitch, yaw], axis=-1).reshape(-1, 3), angles, atol=1e-12)
    single = frames.euler_from_rotation(stack[1, 2])
    assert all(isinstance(a, float) for a in single)
    np.testing.assert_allclose(single, angles[6], atol=1e-12)


def test_euler_from_rotation_refuses_non_matrices():
    with pytest.raises(ValueError, match=r'shape \(\.\.\., 3, 3\)'):
        frames.euler_from_rotation(np.eye(4))


def test_quaternion_to_matrix_is_vectorised():
    rng = np.random.default_rng(5)
    quaternions = rng.normal(size=(2, 5, 4))  # not normalised: the function normalises
    matrices = frames.quaternion_to_matrix(quaternions)
    assert matrices.shape == (2, 5, 3, 3)
    expected = Rotation.from_quat(quaternions.reshape(-1, 4)).as_matrix().reshape(2, 5, 3, 3)
    np.testing.assert_allclose(matrices, expected, atol=1e-12)
    for index in np.ndindex(2, 5):
        np.testing.assert_allclose(matrices[index], frames.quaternion_to_matrix(quaternions[index]), atol=1e-15)


def test_quaternion_to_matrix_refuses_bad_quaternions():
    for bad in ([0.0, 0.0, 0.0, 0.0], [np.nan, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [[0.0, 0.0, 0.0, 1.0], [0.0] * 4]):
        with pytest.raises(ValueError, match='quaternion must be 4 finite numbers'):
            frames.quaternion_to_matrix(bad)
