"""Autopilot telemetry -> :class:`RigidBodyState` in the paper's frames (world NED, body FRD).

MAVLink already speaks NED/FRD, so no axis change happens here (the ROS node converts
to ENU/FLU through ``ros_messages.odometry_to_msg``). What does change:

* quaternion order: MAVLink ``q = [w, x, y, z]`` (ODOMETRY.q, ATTITUDE_QUATERNION.q1..q4,
  body FRD -> world), :mod:`modular_vtol_model.model.frames` takes ``[x, y, z, w]``;
* ODOMETRY's frames are fields: pose ``frame_id`` must be MAV_FRAME_LOCAL_NED or
  MAV_FRAME_LOCAL_FRD (a local frame with arbitrary heading, taken as the world frame);
  the twist frame ``child_frame_id`` MAV_FRAME_BODY_FRD (velocity in the body, as PX4
  sends it) or a local frame (velocity in the world). Others are rejected.
* ATTITUDE_QUATERNION + LOCAL_POSITION_NED: a state is made on each attitude message
  once a position younger than :data:`POSITION_MAX_AGE` has arrived.
  ``repr_offset_q`` is a display rotation and is ignored.

Rejected messages (NaN, zero quaternion, unknown frame) raise :class:`TelemetryError`,
and so do implausible ones (:class:`TelemetryLimits`): a position farther than
``max_position`` from the local origin, a speed above ``max_speed``, an angular rate
above ``max_angular_rate``, or a quaternion whose norm is off 1 by more than
:data:`QUATERNION_NORM_TOLERANCE` (an estimator sends unit quaternions; a far-off norm
is corruption or forgery, not rounding). Such a message never becomes a state.

>>> decoder = TelemetryDecoder()
>>> msg = mavlink2.MAVLink_odometry_message(0, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD,
...     1.0, 2.0, -3.0, [1.0, 0.0, 0.0, 0.0], 0.5, 0.0, 0.0, 0.0, 0.0, 0.1, [math.nan] * 21, [math.nan] * 21)
>>> state = decoder.decode(msg, now=0.0)
>>> state.position.tolist(), state.velocity.tolist(), state.angular_velocity.round(3).tolist()
([1.0, 2.0, -3.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.1])
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from modular_vtol_model.model import frames
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.validation import finite_vector

#: Oldest LOCAL_POSITION_NED paired with an attitude (s): two periods of a 10 Hz stream.
POSITION_MAX_AGE = 0.2

WORLD_FRAMES = (mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_LOCAL_FRD)
BODY_FRAMES = (mavlink2.MAV_FRAME_BODY_FRD,)

#: Largest | |q| - 1 | of a plausible quaternion: float32 transport rounds a unit
#: quaternion's norm to ~1e-7 and estimators renormalise every step, so 1 % is only
#: ever exceeded by a broken or forged message.
QUATERNION_NORM_TOLERANCE = 0.01

#: Message types the decoder reads.
STATE_MESSAGES = ('ODOMETRY', 'ATTITUDE_QUATERNION', 'LOCAL_POSITION_NED')


class TelemetryError(ValueError):
    """A telemetry message that must not become a state."""


@dataclass(frozen=True)
class TelemetryLimits:
    """Bounds of a plausible autopilot state (world NED / body FRD, SI units).

    The defaults are far outside any flight of a ducted-fan module formation and far
    inside what a failed or forged estimate reports (kilometres away, supersonic).
    """

    max_position: float = 1000.0  # m: |p| from the estimator's local origin
    max_speed: float = 50.0  # m/s: |v|
    max_angular_rate: float = 35.0  # rad/s: |omega| (2000 deg/s, a gyro's full scale)

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'telemetry limit {name} must be finite and > 0, got {value}')


def _bounded(vector: np.ndarray, limit: float, what: str) -> np.ndarray:
    norm = float(np.linalg.norm(vector))
    if norm > limit:
        raise TelemetryError(f'{what} {norm:.3g} is beyond the plausible {limit:g}')
    return vector


def _unit_quaternion(values: list[float], what: str) -> np.ndarray:
    q = finite_vector(values, 4, what, error=TelemetryError)
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise TelemetryError(f'{what} has norm {norm:.3g}, not 1')
    return q


def rotation_from_wxyz(q: Sequence[float] | np.ndarray) -> np.ndarray:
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


class TelemetryDecoder:
    """Turns one autopilot's state messages into states; keeps the last position."""

    def __init__(self, limits: TelemetryLimits | None = None) -> None:
        self.limits = limits or TelemetryLimits()
        self._position: tuple[float, np.ndarray, np.ndarray] | None = None  # (time s, p (3,), v (3,))

    def decode(self, msg: mavlink2.MAVLink_message, now: float) -> RigidBodyState | None:
        """A state from ``msg``, or None when the message only updates the position.

        Raises:
            TelemetryError: the message is not finite, implausible or in an unknown frame.
        """
        kind = msg.get_type()
        if kind == 'ODOMETRY':
            return self._odometry(msg)
        if kind == 'LOCAL_POSITION_NED':
            position = self._position_of([msg.x, msg.y, msg.z], kind)
            velocity = self._velocity_of([msg.vx, msg.vy, msg.vz], kind)
            self._position = (now, position, velocity)
            return None
        if kind == 'ATTITUDE_QUATERNION':
            rotation = rotation_from_wxyz(_unit_quaternion([msg.q1, msg.q2, msg.q3, msg.q4], f'{kind} q'))
            rates = self._rates_of([msg.rollspeed, msg.pitchspeed, msg.yawspeed], kind)
            if self._position is None or now - self._position[0] > POSITION_MAX_AGE:
                return None
            _, position, velocity = self._position
            return RigidBodyState(position=position, velocity=velocity, rotation=rotation, angular_velocity=rates)
        return None

    def _position_of(self, values: list[float], kind: str) -> np.ndarray:
        return _bounded(
            finite_vector(values, 3, f'{kind} position', error=TelemetryError),
            self.limits.max_position,
            f'{kind} distance (m)',
        )

    def _velocity_of(self, values: list[float], kind: str) -> np.ndarray:
        return _bounded(
            finite_vector(values, 3, f'{kind} velocity', error=TelemetryError),
            self.limits.max_speed,
            f'{kind} speed (m/s)',
        )

    def _rates_of(self, values: list[float], kind: str) -> np.ndarray:
        return _bounded(
            finite_vector(values, 3, f'{kind} rates', error=TelemetryError),
            self.limits.max_angular_rate,
            f'{kind} angular rate (rad/s)',
        )

    def _odometry(self, msg: mavlink2.MAVLink_message) -> RigidBodyState:
        if msg.frame_id not in WORLD_FRAMES:
            raise TelemetryError(f'ODOMETRY frame_id {msg.frame_id} is not MAV_FRAME_LOCAL_NED/LOCAL_FRD')
        if msg.child_frame_id not in BODY_FRAMES + WORLD_FRAMES:
            raise TelemetryError(f'ODOMETRY child_frame_id {msg.child_frame_id} is not BODY_FRD or a local frame')
        rotation = rotation_from_wxyz(_unit_quaternion(list(msg.q), 'ODOMETRY q'))
        position = self._position_of([msg.x, msg.y, msg.z], 'ODOMETRY')
        velocity = self._velocity_of([msg.vx, msg.vy, msg.vz], 'ODOMETRY')  # |v| is the same in either frame
        rates = self._rates_of([msg.rollspeed, msg.pitchspeed, msg.yawspeed], 'ODOMETRY')
        if msg.child_frame_id in BODY_FRAMES:
            velocity = rotation @ velocity
        return RigidBodyState(position=position, velocity=velocity, rotation=rotation, angular_velocity=rates)


def odometry_message(state: RigidBodyState, time_usec: int) -> mavlink2.MAVLink_odometry_message:
    """ODOMETRY (LOCAL_NED pose, BODY_FRD twist) of a paper-frame state; covariances unknown (NaN)."""
    velocity_body = np.asarray(state.rotation).T @ np.asarray(state.velocity)
    unknown = [math.nan] + [0.0] * 20
    return mavlink2.MAVLink_odometry_message(
        time_usec,
        mavlink2.MAV_FRAME_LOCAL_NED,
        mavlink2.MAV_FRAME_BODY_FRD,
        *(float(v) for v in state.position),
        wxyz_from_rotation(state.rotation),
        *(float(v) for v in velocity_body),
        *(float(v) for v in state.angular_velocity),
        unknown,
        unknown,
        0,
        mavlink2.MAV_ESTIMATOR_TYPE_UNKNOWN,
        100,
    )
