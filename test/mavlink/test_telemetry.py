"""Telemetry decoding: MAVLink NED/FRD with w-first quaternions -> paper-frame states -> ENU/FLU Odometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2
from scipy.spatial.transform import Rotation

from modular_vtol_allocator.mavlink.telemetry import (
    TelemetryDecoder,
    TelemetryError,
    odometry_message,
    rotation_from_wxyz,
    wxyz_from_rotation,
)
from modular_vtol_allocator.ros import messages as ros_messages
from modular_vtol_model.model.state import RigidBodyState

UNKNOWN = [math.nan] + [0.0] * 20
ROTATION = Rotation.from_euler('ZYX', [0.6, 0.1, -0.2]).as_matrix()  # yaw, pitch, roll of FRD in NED


def test_quaternion_is_w_first():
    yaw90 = rotation_from_wxyz([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    # Body x (forward) points east (NED y) after a +90 deg yaw.
    np.testing.assert_allclose(yaw90 @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(rotation_from_wxyz(wxyz_from_rotation(ROTATION)), ROTATION, atol=1e-12)


@pytest.mark.parametrize('child', [mavlink2.MAV_FRAME_BODY_FRD, mavlink2.MAV_FRAME_LOCAL_NED])
def test_odometry_velocity_frame_follows_child_frame_id(child):
    velocity_world = np.array([1.0, -0.5, 0.2])
    sent = velocity_world if child == mavlink2.MAV_FRAME_LOCAL_NED else ROTATION.T @ velocity_world
    msg = mavlink2.MAVLink_odometry_message(
        0,
        mavlink2.MAV_FRAME_LOCAL_NED,
        child,
        1.0,
        2.0,
        -3.0,
        wxyz_from_rotation(ROTATION),
        *sent,
        0.1,
        0.2,
        0.3,
        UNKNOWN,
        UNKNOWN,
    )
    state = TelemetryDecoder().decode(msg, now=0.0)
    np.testing.assert_allclose(state.velocity, velocity_world, atol=1e-6)
    np.testing.assert_allclose(state.rotation, ROTATION, atol=1e-6)
    np.testing.assert_allclose(state.angular_velocity, [0.1, 0.2, 0.3], atol=1e-6)


def test_attitude_pairs_with_a_recent_position_only():
    decoder = TelemetryDecoder()
    attitude = mavlink2.MAVLink_attitude_quaternion_message(0, *wxyz_from_rotation(ROTATION), 0.1, 0.2, 0.3, [0.0] * 4)
    assert decoder.decode(attitude, now=0.0) is None  # no position yet
    position = mavlink2.MAVLink_local_position_ned_message(0, 1.0, 2.0, -3.0, 0.5, 0.0, -0.1)
    assert decoder.decode(position, now=0.0) is None
    state = decoder.decode(attitude, now=0.1)
    np.testing.assert_allclose(state.position, [1.0, 2.0, -3.0])
    np.testing.assert_allclose(state.velocity, [0.5, 0.0, -0.1])
    assert decoder.decode(attitude, now=1.0) is None  # position too old


def test_decoded_state_becomes_enu_flu_odometry():
    msg = mavlink2.MAVLink_odometry_message(
        0,
        mavlink2.MAV_FRAME_LOCAL_NED,
        mavlink2.MAV_FRAME_LOCAL_NED,
        1.0,
        2.0,
        -3.0,
        [1.0, 0.0, 0.0, 0.0],
        0.5,
        0.0,
        0.0,
        0.0,
        0.0,
        0.1,
        UNKNOWN,
        UNKNOWN,
    )
    odom = ros_messages.odometry_to_msg(TelemetryDecoder().decode(msg, 0.0), ros_messages.seconds_to_stamp(0.0))
    p = odom.pose.pose.position
    assert (p.x, p.y, p.z) == pytest.approx((2.0, 1.0, 3.0))  # NED (1, 2, -3) is ENU (2, 1, 3)
    # Level, facing north: FLU in ENU is a +90 deg yaw; yaw rate 0.1 about down is -0.1 about up.
    q = odom.pose.pose.orientation
    assert (q.x, q.y, q.z, q.w) == pytest.approx((0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)), abs=1e-7)
    assert odom.twist.twist.angular.z == pytest.approx(-0.1, abs=1e-7)
    assert odom.twist.twist.linear.x == pytest.approx(0.5, abs=1e-7)


@pytest.mark.parametrize(
    'msg',
    [
        mavlink2.MAVLink_odometry_message(
            0,
            mavlink2.MAV_FRAME_BODY_FRD,
            mavlink2.MAV_FRAME_BODY_FRD,
            0,
            0,
            0,
            [1, 0, 0, 0],
            0,
            0,
            0,
            0,
            0,
            0,
            UNKNOWN,
            UNKNOWN,
        ),
        mavlink2.MAVLink_odometry_message(
            0,
            mavlink2.MAV_FRAME_LOCAL_NED,
            mavlink2.MAV_FRAME_GLOBAL,
            0,
            0,
            0,
            [1, 0, 0, 0],
            0,
            0,
            0,
            0,
            0,
            0,
            UNKNOWN,
            UNKNOWN,
        ),
        mavlink2.MAVLink_odometry_message(
            0,
            mavlink2.MAV_FRAME_LOCAL_NED,
            mavlink2.MAV_FRAME_BODY_FRD,
            0,
            0,
            0,
            [math.nan, 0, 0, 0],
            0,
            0,
            0,
            0,
            0,
            0,
            UNKNOWN,
            UNKNOWN,
        ),
        mavlink2.MAVLink_odometry_message(
            0,
            mavlink2.MAV_FRAME_LOCAL_NED,
            mavlink2.MAV_FRAME_BODY_FRD,
            0,
            0,
            0,
            [0, 0, 0, 0],
            0,
            0,
            0,
            0,
            0,
            0,
            UNKNOWN,
            UNKNOWN,
        ),
        mavlink2.MAVLink_local_position_ned_message(0, math.inf, 0, 0, 0, 0, 0),
        mavlink2.MAVLink_attitude_quaternion_message(0, 1, 0, 0, 0, math.nan, 0, 0, [0.0] * 4),
    ],
    ids=[
        'pose-in-body-frame',
        'twist-in-global-frame',
        'nan-quaternion',
        'zero-quaternion',
        'inf-position',
        'nan-rate',
    ],
)
def test_bad_telemetry_is_rejected(msg):
    with pytest.raises(TelemetryError):
        TelemetryDecoder().decode(msg, now=0.0)


def test_odometry_message_round_trip():
    state = RigidBodyState(np.array([1.0, 2.0, -3.0]), np.array([0.3, -0.2, 0.1]), ROTATION, np.array([0.1, 0.0, -0.2]))
    back = TelemetryDecoder().decode(odometry_message(state, 0), now=0.0)
    for name in ('position', 'velocity', 'rotation', 'angular_velocity'):
        np.testing.assert_allclose(getattr(back, name), getattr(state, name), atol=1e-12)


@pytest.mark.parametrize(
    ('field', 'inside', 'beyond'),
    [
        ('position', [999.0, 0.0, 0.0], [600.0, 600.0, 600.0]),  # |p| 999 m vs 1039 m; limit 1000 m
        ('velocity', [0.0, 49.0, 0.0], [30.0, 30.0, 30.0]),  # |v| 49 m/s vs 52 m/s; limit 50 m/s
        ('rates', [0.0, 0.0, 34.0], [21.0, 21.0, 21.0]),  # |w| 34 rad/s vs 36.4 rad/s; limit 35 rad/s
    ],
)
def test_plausibility_limits_of_the_documented_defaults(field, inside, beyond):
    """Default limits 1000 m, 50 m/s, 35 rad/s (norms): a state just inside becomes a state, one beyond does not."""

    def odometry(values):
        parts = {'position': [1.0, 2.0, -3.0], 'velocity': [0.0, 0.0, 0.0], 'rates': [0.0, 0.0, 0.0], field: values}
        return mavlink2.MAVLink_odometry_message(
            0,
            mavlink2.MAV_FRAME_LOCAL_NED,
            mavlink2.MAV_FRAME_LOCAL_NED,
            *parts['position'],
            [1.0, 0.0, 0.0, 0.0],
            *parts['velocity'],
            *parts['rates'],
            UNKNOWN,
            UNKNOWN,
        )

    assert TelemetryDecoder().decode(odometry(inside), now=0.0) is not None
    with pytest.raises(TelemetryError, match='beyond the plausible'):
        TelemetryDecoder().decode(odometry(beyond), now=0.0)


@pytest.mark.parametrize(
    ('q', 'plausible'),
    [
        ([0.995, 0.0, 0.0, 0.0], True),  # norm 0.995: float rounding of a unit quaternion is far smaller
        ([0.98, 0.0, 0.0, 0.0], False),  # norm 0.98: 2 % off
        ([0.0, 0.0, 0.0, 0.0], False),
    ],
)
def test_quaternions_must_have_unit_norm(q, plausible):
    attitude = mavlink2.MAVLink_attitude_quaternion_message(0, *q, 0.0, 0.0, 0.0, [0.0] * 4)
    decoder = TelemetryDecoder()
    if plausible:
        assert decoder.decode(attitude, now=0.0) is None  # accepted (no position yet, so no state)
    else:
        with pytest.raises(TelemetryError, match='norm'):
            decoder.decode(attitude, now=0.0)
