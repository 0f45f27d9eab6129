"""Frame conversions FRD/NED <-> FLU/ENU and quaternions."""

from __future__ import annotations

import numpy as np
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
