"""Autopilot telemetry -> :class:`RigidBodyState` in the paper's frames (world NED, body FRD).

MAVLink already speaks NED/FRD, so no axis change happens here (the ROS node converts
to ENU/FLU through ``ros_messages.odometry_to_msg``). What does change:

* quaternion order: MAVLink ``q = [w, x, y, z]`` (ODOMETRY.q, ATTITUDE_QUATERNION.q1..q4,
  body FRD -> world), :mod:`modular_vtol_model.frames` takes ``[x, y, z, w]``;
* ODOMETRY's frames are fields: pose ``frame_id`` must be MAV_FRAME_LOCAL_NED or
  MAV_FRAME_LOCAL_FRD (a local frame with arbitrary heading, taken as the world frame);
  the twist frame ``child_frame_id`` MAV_FRAME_BODY_FRD (velocity in the body, as PX4
  sends it) or a local frame (velocity in the world). Others are rejected.
* ATTITUDE_QUATERNION + LOCAL_POSITION_NED: a state is made on each attitude message
  once a position younger than :data:`POSITION_MAX_AGE` has arrived.
  ``repr_offset_q`` is a display rotation and is ignored.

Rejected messages (NaN, zero quaternion, unknown frame) raise :class:`TelemetryError`.

>>> decoder = TelemetryDecoder()
>>> msg = mavlink2.MAVLink_odometry_message(0, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD,
...     1.0, 2.0, -3.0, [1.0, 0.0, 0.0, 0.0], 0.5, 0.0, 0.0, 0.0, 0.0, 0.1, [math.nan] * 21, [math.nan] * 21)
>>> state = decoder.decode(msg, now=0.0)
>>> state.position.tolist(), state.velocity.tolist(), state.angular_velocity.round(3).tolist()
([1.0, 2.0, -3.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.1])
"""
from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from modular_vtol_model.state import RigidBodyState
from modular_vtol_model import frames

#: Oldest LOCAL_POSITION_NED paired with an attitude (s): two periods of a 10 Hz stream.
POSITION_MAX_AGE = 0.2

WORLD_FRAMES = (mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_LOCAL_FRD)
BODY_FRAMES = (mavlink2.MAV_FRAME_BODY_FRD,)

#: Message types the decoder reads.
STATE_MESSAGES = ('ODOMETRY', 'ATTITUDE_QUATERNION', 'LOCAL_POSITION_NED')


class TelemetryError(ValueError):
    """A telemetry message that must not become a state."""


def rotation_from_wxyz(q: list[float] | tuple[float, ...]) -> np.ndarray:
    """(3, 3) body FRD -> world NED of a MAVLink quaternion ``[w, x, y, z]``."""
    w, x, y, z = (float(v) for v in q)
    try:
        return frames.quaternion_to_matrix([x, y, z, w])
    except ValueError as exc:
        raise TelemetryError(str(exc)) from None


def wxyz_from_rotation(rotation: np.ndarray) -> list[float]:
    """MAVLink quaternion ``[w, x, y, z]`` of a (3, 3) body FRD -> world NED rotation."""
    x, y, z, w = frames.matrix_to_quaternion(rotation)
    return [float(w), float(x), float(y), float(z)]


def _finite(values: list[float], what: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(array)):
        raise TelemetryError(f'{what} is not finite')
    return array


class TelemetryDecoder:
    """Turns one autopilot's state messages into states; keeps the last position."""

    def __init__(self) -> None:
        self._position: tuple[float, np.ndarray, np.ndarray] | None = None  # (time s, p (3,), v (3,))

    def decode(self, msg: mavlink2.MAVLink_message, now: float) -> RigidBodyState | None:
        """A state from ``msg``, or None when the message only updates the position.

        Raises:
            TelemetryError: the message is not finite or in an unknown frame.
        """
        kind = msg.get_type()
        if kind == 'ODOMETRY':
            return self._odometry(msg)
        if kind == 'LOCAL_POSITION_NED':
            position = _finite([msg.x, msg.y, msg.z], 'LOCAL_POSITION_NED position')
            velocity = _finite([msg.vx, msg.vy, msg.vz], 'LOCAL_POSITION_NED velocity')
            self._position = (now, position, velocity)
            return None
        if kind == 'ATTITUDE_QUATERNION':
            rotation = rotation_from_wxyz(_finite([msg.q1, msg.q2, msg.q3, msg.q4], 'ATTITUDE_QUATERNION q'))
            rates = _finite([msg.rollspeed, msg.pitchspeed, msg.yawspeed], 'ATTITUDE_QUATERNION rates')
            if self._position is None or now - self._position[0] > POSITION_MAX_AGE:
                return None
            _, position, velocity = self._position
            return RigidBodyState(position=position, velocity=velocity, rotation=rotation, angular_velocity=rates)
        return None

    @staticmethod
    def _odometry(msg: mavlink2.MAVLink_message) -> RigidBodyState:
        if msg.frame_id not in WORLD_FRAMES:
            raise TelemetryError(f'ODOMETRY frame_id {msg.frame_id} is not MAV_FRAME_LOCAL_NED/LOCAL_FRD')
        if msg.child_frame_id not in BODY_FRAMES + WORLD_FRAMES:
            raise TelemetryError(f'ODOMETRY child_frame_id {msg.child_frame_id} is not BODY_FRD or a local frame')
        rotation = rotation_from_wxyz(_finite(list(msg.q), 'ODOMETRY q'))
        position = _finite([msg.x, msg.y, msg.z], 'ODOMETRY position')
        velocity = _finite([msg.vx, msg.vy, msg.vz], 'ODOMETRY velocity')
        rates = _finite([msg.rollspeed, msg.pitchspeed, msg.yawspeed], 'ODOMETRY rates')
        if msg.child_frame_id in BODY_FRAMES:
            velocity = rotation @ velocity
        return RigidBodyState(position=position, velocity=velocity, rotation=rotation, angular_velocity=rates)


def odometry_message(state: RigidBodyState, time_usec: int) -> mavlink2.MAVLink_odometry_message:
    """ODOMETRY (LOCAL_NED pose, BODY_FRD twist) of a paper-frame state; covariances unknown (NaN)."""
    velocity_body = np.asarray(state.rotation).T @ np.asarray(state.velocity)
    unknown = [math.nan] + [0.0] * 20
    return mavlink2.MAVLink_odometry_message(
        time_usec, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD,
        *(float(v) for v in state.position), wxyz_from_rotation(state.rotation),
        *(float(v) for v in velocity_body), *(float(v) for v in state.angular_velocity),
        unknown, unknown, 0, mavlink2.MAV_ESTIMATOR_TYPE_UNKNOWN, 100,
    )
