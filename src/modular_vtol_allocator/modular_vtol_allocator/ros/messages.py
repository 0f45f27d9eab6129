"""Message <-> array conversions at the ROS boundary (REP-103 on topics, paper frames inside).

Every node converts through this module: topics carry ENU/FLU (``odom``, ``base_link``)
unless a frame id ends in ``_ned``/``_frd``; the arrays returned are always in the
paper's frames (world NED, body FRD). The math is :mod:`modular_vtol_model.model.frames`.

Invalid messages (NaN/Inf, unknown frame, wrong size) raise :class:`MessageError`
with the reason, for the node to count, log and report on diagnostics.
States are :class:`modular_vtol_model.model.state.RigidBodyState` (re-exported here).
"""

from __future__ import annotations

import array
import math
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry
from numpy.typing import NDArray
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from modular_vtol_model.model import frames
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.validation import finite_array, finite_vector

#: Default REP-103 frame ids.
BODY_FRAME = 'base_link'
WORLD_FRAME = 'odom'

#: Labels of the two dimensions of ``module_commands``.
MODULES_LABEL = 'modules'
ACTUATORS_LABEL = 'thrust,vane_x,vane_y,vane_z'
ACTUATORS_PER_MODULE = 4


__all__ = [
    'RigidBodyState',
    'MessageError',
    'wrench_from_msg',
    'wrench_to_msg',
    'module_commands_to_msg',
    'module_commands_from_msg',
    'odometry_to_msg',
    'odometry_from_msg',
    'pose_from_msg',
    'pose_to_msg',
    'stamp_to_seconds',
    'seconds_to_stamp',
    'body_frame_is_frd',
    'world_frame_is_ned',
]


class MessageError(ValueError):
    """A message that must not reach the core (non-finite, unknown frame, wrong size)."""


def stamp_to_seconds(stamp: Time) -> float:
    """builtin_interfaces/Time -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def seconds_to_stamp(seconds: float) -> Time:
    """Seconds -> builtin_interfaces/Time."""
    sec = math.floor(seconds)
    nanosec = min(int(round((seconds - sec) * 1e9)), 999_999_999)
    return Time(sec=int(sec), nanosec=nanosec)


def _refused(problem: str) -> MessageError:
    """The error of a field the model's finite checks refused (NaN, Inf or the wrong size),
    naming NaN and Inf as the diagnostics of every node do."""
    return MessageError(f'{problem} (NaN and Inf are refused)')


def _all_finite(values: Sequence[object]) -> bool:
    """Whether every value is a finite number (False for anything ``math.isfinite`` refuses)."""
    try:
        return all(map(math.isfinite, values))  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        return False


def body_frame_is_frd(frame_id: str, body_frame: str) -> bool:
    """Whether ``frame_id`` is the body frame in FRD; raises for any other frame.

    Accepted: ``body_frame`` (FLU, REP-103) and ``body_frame + '_frd'``.
    """
    if frame_id == body_frame:
        return False
    if frame_id == body_frame + frames.FRD_SUFFIX:
        return True
    raise MessageError(f"frame '{frame_id}' is neither '{body_frame}' nor '{body_frame}{frames.FRD_SUFFIX}'")


def world_frame_is_ned(frame_id: str, world_frame: str) -> bool:
    """Whether ``frame_id`` is the world frame in NED; raises for any other frame."""
    if frame_id == world_frame:
        return False
    if frame_id == world_frame + frames.NED_SUFFIX:
        return True
    raise MessageError(f"frame '{frame_id}' is neither '{world_frame}' nor '{world_frame}{frames.NED_SUFFIX}'")


# ----- wrenches ---------------------------------------------------------------------------
def wrench_from_msg(msg: WrenchStamped, body_frame: str = BODY_FRAME) -> NDArray[np.float64]:
    """A body wrench ``[fx, fy, fz, tx, ty, tz]`` in FRD (N, N m), (6,)."""
    frd = body_frame_is_frd(msg.header.frame_id, body_frame)
    f, t = msg.wrench.force, msg.wrench.torque
    values = (f.x, f.y, f.z, t.x, t.y, t.z)
    # The allocator takes one of these per setpoint: plain float checks cost a tenth of
    # the array ones, which stay the source of the refusal's message.
    if not _all_finite(values):
        values = tuple(finite_vector(list(values), 6, 'wrench', error=_refused).tolist())
    fx, fy, fz, tx, ty, tz = values
    if frd:
        return np.array((fx, fy, fz, tx, ty, tz), dtype=np.float64)
    return np.array((fx, -fy, -fz, tx, -ty, -tz), dtype=np.float64)  # FLU -> FRD: y and z flip


def wrench_to_msg(
    wrench_frd: NDArray[np.float64], stamp: Time, frame_id: str = BODY_FRAME, out: WrenchStamped | None = None
) -> WrenchStamped:
    """WrenchStamped in ``frame_id`` (FLU unless it ends in ``_frd``) from an FRD wrench.

    ``out``: a message to fill and return instead of a new one (a node publishing at
    1 kHz reuses one; publishing copies it, and building a message costs ~30 us).
    """
    if isinstance(wrench_frd, np.ndarray) and wrench_frd.dtype == np.float64 and wrench_frd.shape == (6,):
        values = wrench_frd.tolist()
    else:
        values = finite_array(wrench_frd, (6,), 'wrench', error=_refused).tolist()
    if not _all_finite(values):
        finite_array(wrench_frd, (6,), 'wrench', error=_refused)  # raises, naming the values
    fx, fy, fz, tx, ty, tz = values
    if not frames.is_frd_frame(frame_id):
        fy, fz, ty, tz = -fy, -fz, -ty, -tz  # FRD -> FLU
    msg = WrenchStamped() if out is None else out
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    force, torque = msg.wrench.force, msg.wrench.torque
    force.x, force.y, force.z, torque.x, torque.y, torque.z = fx, fy, fz, tx, ty, tz
    return msg


# ----- module commands --------------------------------------------------------------------
def module_commands_to_msg(commands: NDArray[np.float64], out: Float64MultiArray | None = None) -> Float64MultiArray:
    """``module_commands``: (N, 4) rows [T (N), alpha_x, alpha_y, alpha_z (rad)], row-major,
    layout dims [modules N][thrust, vane_x, vane_y, vane_z]; ``out``: a message to fill
    (as in :func:`wrench_to_msg`)."""
    c = np.asarray(commands, dtype=float)
    if c.ndim != 2 or c.shape[1] != ACTUATORS_PER_MODULE:
        raise MessageError(f'module commands must have shape (N, 4), got {c.shape}')
    # A finite sum has finite terms (NaN and Inf propagate); only an overflowing sum of
    # finite commands needs the element-wise check.
    if not (math.isfinite(c.sum()) or np.isfinite(c).all()):
        finite_array(c, c.shape, 'module commands', error=_refused)  # raises, naming the values
    msg = Float64MultiArray() if out is None else out
    n = c.shape[0]
    dims = msg.layout.dim
    if len(dims) != 2 or dims[0].size != n:
        msg.layout.dim = [
            MultiArrayDimension(label=MODULES_LABEL, size=n, stride=n * ACTUATORS_PER_MODULE),
            MultiArrayDimension(label=ACTUATORS_LABEL, size=ACTUATORS_PER_MODULE, stride=ACTUATORS_PER_MODULE),
        ]
    msg.data = array.array('d', c.tobytes())  # row-major (C order) whatever the layout of ``commands``
    return msg


def module_commands_from_msg(msg: Float64MultiArray, n_modules: int) -> NDArray[np.float64]:
    """(N, 4) commands from ``module_commands``; checks the size and finiteness."""
    data = np.asarray(msg.data, dtype=float)
    if data.size != n_modules * ACTUATORS_PER_MODULE:
        raise MessageError(f'module commands have {data.size} values, expected {n_modules} x 4')
    return finite_vector(data, None, 'module commands', error=_refused).reshape(n_modules, ACTUATORS_PER_MODULE)


# ----- odometry and poses -----------------------------------------------------------------
def odometry_to_msg(
    state: RigidBodyState,
    stamp: Time,
    world_frame: str = WORLD_FRAME,
    body_frame: str = BODY_FRAME,
) -> Odometry:
    """nav_msgs/Odometry: pose in ``world_frame`` (ENU unless ``_ned``), twist in
    ``body_frame`` (FLU unless ``_frd``), as the message defines."""
    ned = frames.is_ned_frame(world_frame)
    frd = frames.is_frd_frame(body_frame)
    position = state.position if ned else frames.ned_to_enu(state.position)
    rotation = np.asarray(state.rotation, dtype=float)
    if not ned:
        rotation = frames.NED_ENU @ rotation
    if not frd:
        rotation = rotation @ frames.FRD_FLU
    body_velocity = state.body_velocity()
    linear = body_velocity if frd else frames.frd_to_flu(body_velocity)
    angular = state.angular_velocity if frd else frames.frd_to_flu(state.angular_velocity)
    position = finite_vector(position, 3, 'position', error=_refused)
    linear = finite_vector(linear, 3, 'velocity', error=_refused)
    angular = finite_vector(angular, 3, 'rate', error=_refused)
    rotation = finite_array(rotation, (3, 3), 'attitude', error=_refused)
    q = frames.matrix_to_quaternion(rotation)
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = world_frame
    msg.child_frame_id = body_frame
    p = msg.pose.pose
    p.position.x, p.position.y, p.position.z = (float(v) for v in position)
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = (float(v) for v in q)
    tw = msg.twist.twist
    tw.linear.x, tw.linear.y, tw.linear.z = (float(v) for v in linear)
    tw.angular.x, tw.angular.y, tw.angular.z = (float(v) for v in angular)
    return msg


def odometry_from_msg(msg: Odometry, world_frame: str = WORLD_FRAME, body_frame: str = BODY_FRAME) -> RigidBodyState:
    """The paper-frame state of an Odometry message (inverse of :func:`odometry_to_msg`)."""
    ned = world_frame_is_ned(msg.header.frame_id, world_frame)
    frd = body_frame_is_frd(msg.child_frame_id, body_frame)
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    position = finite_vector([p.x, p.y, p.z], 3, 'position', error=_refused)
    try:
        rotation = frames.quaternion_to_matrix([o.x, o.y, o.z, o.w])
    except ValueError as exc:
        raise MessageError(str(exc)) from None
    tw = msg.twist.twist
    linear = finite_vector([tw.linear.x, tw.linear.y, tw.linear.z], 3, 'velocity', error=_refused)
    angular = finite_vector([tw.angular.x, tw.angular.y, tw.angular.z], 3, 'rate', error=_refused)
    if not frd:
        rotation = rotation @ frames.FRD_FLU
        linear, angular = frames.flu_to_frd(linear), frames.flu_to_frd(angular)
    if not ned:
        rotation = frames.NED_ENU @ rotation
        position = frames.enu_to_ned(position)
    return RigidBodyState(position=position, velocity=rotation @ linear, rotation=rotation, angular_velocity=angular)


def pose_from_msg(msg: PoseStamped, world_frame: str = WORLD_FRAME) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(position NED (3,), rotation body FRD -> NED (3, 3)) of a pose setpoint in the world frame.

    The orientation is of the FLU body in ENU unless the frame id ends in ``_ned``, in
    which case it is of the FRD body in NED.
    """
    ned = world_frame_is_ned(msg.header.frame_id, world_frame)
    p, o = msg.pose.position, msg.pose.orientation
    position = finite_vector([p.x, p.y, p.z], 3, 'position', error=_refused)
    try:
        rotation = frames.quaternion_to_matrix([o.x, o.y, o.z, o.w])
    except ValueError as exc:
        raise MessageError(str(exc)) from None
    if ned:
        return position, rotation
    return frames.enu_to_ned(position), frames.attitude_enu_flu_to_ned_frd(rotation)


def pose_to_msg(
    position_ned: NDArray[np.float64],
    rotation_ned_frd: NDArray[np.float64],
    stamp: Time,
    world_frame: str = WORLD_FRAME,
) -> PoseStamped:
    """PoseStamped in ``world_frame`` (ENU/FLU unless ``_ned``) from paper-frame values."""
    ned = frames.is_ned_frame(world_frame)
    position = np.asarray(position_ned, dtype=float) if ned else frames.ned_to_enu(position_ned)
    rotation = np.asarray(rotation_ned_frd, dtype=float)
    if not ned:
        rotation = frames.attitude_ned_frd_to_enu_flu(rotation)
    q = frames.matrix_to_quaternion(finite_array(rotation, (3, 3), 'attitude', error=_refused))
    msg = PoseStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = world_frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (
        float(v) for v in finite_vector(position, 3, 'position', error=_refused)
    )
    msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = (
        float(v) for v in q
    )
    return msg
