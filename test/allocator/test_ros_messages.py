"""Message conversions at the ROS boundary: REP-103 on topics, paper frames inside."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from scipy.spatial.transform import Rotation

from modular_vtol_allocator.ros import messages as rm
from modular_vtol_model.model.state import RigidBodyState

STAMP = rm.seconds_to_stamp(12.25)
ATTITUDE = Rotation.from_euler('xyz', [0.3, -0.2, 1.1]).as_matrix()
STATE = RigidBodyState(
    position=np.array([1.0, 2.0, -3.0]),  # 3 m up in NED
    velocity=np.array([0.5, -0.2, 0.1]),
    rotation=ATTITUDE,
    angular_velocity=np.array([0.1, 0.2, 0.3]),
)


@pytest.mark.parametrize(
    ('world', 'body'),
    [('odom', 'base_link'), ('odom_ned', 'base_link_frd'), ('odom', 'base_link_frd'), ('odom_ned', 'base_link')],
)
def test_odometry_round_trip_in_every_convention(world, body):
    msg = rm.odometry_to_msg(STATE, STAMP, world, body)
    back = rm.odometry_from_msg(msg, 'odom', 'base_link')
    np.testing.assert_allclose(back.position, STATE.position, atol=1e-12)
    np.testing.assert_allclose(back.velocity, STATE.velocity, atol=1e-12)
    np.testing.assert_allclose(back.rotation, STATE.rotation, atol=1e-12)
    np.testing.assert_allclose(back.angular_velocity, STATE.angular_velocity, atol=1e-12)


def test_odometry_is_rep103_enu_flu():
    level = RigidBodyState.at_rest(np.array([1.0, 2.0, -3.0]))
    msg = rm.odometry_to_msg(level, STAMP)
    p = msg.pose.pose.position
    assert (p.x, p.y, p.z) == (2.0, 1.0, 3.0)  # east, north, up
    # Level with the nose north: FLU in ENU is a +90 deg yaw.
    q = msg.pose.pose.orientation
    assert q.z == pytest.approx(math.sin(math.pi / 4)) and q.w == pytest.approx(math.cos(math.pi / 4))
    assert msg.header.frame_id == 'odom' and msg.child_frame_id == 'base_link'
    assert rm.stamp_to_seconds(msg.header.stamp) == pytest.approx(12.25)


def test_wrench_frames_and_rejections():
    frd = np.array([1.0, 2.0, -30.0, 0.1, 0.2, 0.3])
    msg = rm.wrench_to_msg(frd, STAMP, 'base_link')
    assert msg.wrench.force.z == 30.0 and msg.wrench.force.y == -2.0  # FLU: thrust up is +z
    np.testing.assert_allclose(rm.wrench_from_msg(msg), frd)
    np.testing.assert_allclose(rm.wrench_from_msg(rm.wrench_to_msg(frd, STAMP, 'base_link_frd')), frd)
    other = rm.wrench_to_msg(frd, STAMP, 'map')
    with pytest.raises(rm.MessageError, match="frame 'map'"):
        rm.wrench_from_msg(other)
    bad = WrenchStamped()
    bad.header.frame_id = 'base_link'
    bad.wrench.torque.y = math.nan
    with pytest.raises(rm.MessageError, match='NaN'):
        rm.wrench_from_msg(bad)
    with pytest.raises(rm.MessageError, match='NaN'):
        rm.wrench_to_msg(np.array([0, 0, math.inf, 0, 0, 0]), STAMP)


def test_module_commands_layout_and_checks():
    commands = np.arange(12.0).reshape(3, 4)
    msg = rm.module_commands_to_msg(commands)
    assert [d.label for d in msg.layout.dim] == ['modules', 'thrust,vane_x,vane_y,vane_z']
    assert [d.size for d in msg.layout.dim] == [3, 4] and [d.stride for d in msg.layout.dim] == [12, 4]
    np.testing.assert_array_equal(rm.module_commands_from_msg(msg, 3), commands)
    with pytest.raises(rm.MessageError, match='expected 2 x 4'):
        rm.module_commands_from_msg(msg, 2)
    with pytest.raises(rm.MessageError, match='NaN'):
        rm.module_commands_to_msg(np.full((1, 4), np.nan))


def test_pose_round_trip_and_zero_quaternion():
    msg = rm.pose_to_msg(STATE.position, ATTITUDE, STAMP)
    position, rotation = rm.pose_from_msg(msg)
    np.testing.assert_allclose(position, STATE.position, atol=1e-12)
    np.testing.assert_allclose(rotation, ATTITUDE, atol=1e-12)
    msg.pose.orientation.w = 0.0
    msg.pose.orientation.x = msg.pose.orientation.y = msg.pose.orientation.z = 0.0
    with pytest.raises(rm.MessageError, match='quaternion'):
        rm.pose_from_msg(msg)


def test_messages_filled_in_place_match_new_ones():
    """A node reuses one message per topic: filling ``out`` gives what a new message has,
    including a layout that follows a change of N."""
    reused = rm.module_commands_to_msg(np.zeros((2, 4)))
    for n in (3, 3, 1):
        commands = np.arange(4.0 * n).reshape(n, 4) - 1.5
        filled = rm.module_commands_to_msg(commands, out=reused)
        assert filled is reused
        fresh = rm.module_commands_to_msg(commands)
        assert list(filled.data) == list(fresh.data) == commands.reshape(-1).tolist()
        assert [(d.label, d.size, d.stride) for d in filled.layout.dim] == [
            (d.label, d.size, d.stride) for d in fresh.layout.dim
        ]
    wrench_msg = rm.wrench_to_msg(np.zeros(6), STAMP, 'base_link')
    frd = np.array([1.0, -2.0, 3.0, 0.1, -0.2, 0.3])
    filled = rm.wrench_to_msg(frd, STAMP, 'base_link', out=wrench_msg)
    assert filled is wrench_msg and filled == rm.wrench_to_msg(frd, STAMP, 'base_link')


def _wrench_msg(values, frame: str) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.frame_id = frame
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = (float(v) for v in values)
    return msg


#: FLU <-> FRD of a body wrench, written out: y and z of force and torque change sign.
FLIP = np.array([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])


def test_wrench_conversions_match_the_frame_flip_on_many_wrenches():
    rng = np.random.default_rng(7)
    for values in rng.normal(scale=[5, 5, 50, 1, 1, 1], size=(200, 6)):
        np.testing.assert_array_equal(rm.wrench_from_msg(_wrench_msg(values, 'base_link')), FLIP * values)
        np.testing.assert_array_equal(rm.wrench_from_msg(_wrench_msg(values, 'base_link_frd')), values)
        msg = rm.wrench_to_msg(values, STAMP, 'base_link')
        f, t = msg.wrench.force, msg.wrench.torque
        assert [f.x, f.y, f.z, t.x, t.y, t.z] == (FLIP * values).tolist()
    # lists, integers and float32 take the general path and give the same message
    assert rm.wrench_to_msg([1, 2, 3, 4, 5, 6], STAMP) == rm.wrench_to_msg(np.arange(1.0, 7.0), STAMP)
    assert rm.wrench_to_msg(np.arange(1, 7, dtype=np.float32), STAMP) == rm.wrench_to_msg(np.arange(1.0, 7.0), STAMP)
    near_max = [1.7e308, -1.7e308, 0.0, 0.0, 0.0, 1e-300]
    np.testing.assert_array_equal(rm.wrench_from_msg(_wrench_msg(near_max, 'base_link')), FLIP * near_max)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize('index', range(6))
def test_every_non_finite_wrench_field_is_refused_with_its_values(bad, index):
    values = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    values[index] = bad
    with pytest.raises(rm.MessageError) as refused:
        rm.wrench_from_msg(_wrench_msg(values, 'base_link'))
    assert str(refused.value) == f'wrench must be 6 finite numbers, got {values} (NaN and Inf are refused)'
    with pytest.raises(rm.MessageError, match=r'wrench must be finite with shape \(6,\).*NaN and Inf are refused'):
        rm.wrench_to_msg(np.array(values), STAMP)
    with pytest.raises(rm.MessageError, match='NaN and Inf are refused'):
        rm.wrench_to_msg(values, STAMP, 'base_link_frd')


def test_wrench_of_the_wrong_shape_is_refused():
    for wrong in (np.zeros(5), np.zeros((2, 3)), [0.0] * 7):
        with pytest.raises(rm.MessageError, match=r'shape \(6,\)'):
            rm.wrench_to_msg(wrong, STAMP)


def test_module_commands_finite_check_and_row_major_data():
    # finite commands whose sum overflows are still published as they are
    huge = np.array([[1.7e308, 1.7e308, 1.0, 0.0]])
    assert list(rm.module_commands_to_msg(huge).data) == huge.reshape(-1).tolist()
    for bad in (math.nan, math.inf, -math.inf):
        commands = np.ones((3, 4))
        commands[2, 1] = bad
        with pytest.raises(rm.MessageError, match='module commands must be finite.*NaN and Inf are refused'):
            rm.module_commands_to_msg(commands)
    # a column-major or strided array is still sent row by row
    commands = np.arange(12.0).reshape(3, 4)
    expected = [float(v) for v in range(12)]
    assert list(rm.module_commands_to_msg(np.asfortranarray(commands)).data) == expected
    assert list(rm.module_commands_to_msg(np.arange(24.0).reshape(3, 8)[:, ::2]).data) == list(range(0, 24, 2))
    assert list(rm.module_commands_to_msg(commands.tolist()).data) == expected
