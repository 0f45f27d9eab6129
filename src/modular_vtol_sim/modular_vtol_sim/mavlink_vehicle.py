"""The simulated vehicle as a MAVLink vehicle, so a ground station can watch a simulated flight.

Pure (no rclpy). The endpoint speaks MAVLink 2 as system ``system_id``, component 1
(MAV_COMP_ID_AUTOPILOT1), on a ``udpout:HOST:PORT`` URL (default 127.0.0.1:14550, where
ground stations listen) or ``udpin:HOST:PORT`` (it answers whoever spoke last).

Sent: HEARTBEAT and SYS_STATUS at 1 Hz; ATTITUDE_QUATERNION, ATTITUDE, LOCAL_POSITION_NED
and ODOMETRY at ``state_rate`` once a state is known (all in NED/FRD, quaternion w first).
Answered: MAV_CMD_SET_MESSAGE_INTERVAL for those state messages (the rate changes, ACK
ACCEPTED), MAV_CMD_REQUEST_MESSAGE (the message is sent, ACK ACCEPTED); any other
COMMAND_LONG gets ACK UNSUPPORTED: the simulated vehicle takes no commands.

Call sequence (times in s)::

    endpoint = VehicleEndpoint('udpout:127.0.0.1:14550')
    endpoint.update_state(state, now)   # RigidBodyState, world NED / body FRD
    endpoint.service(now)               # call at >= 2 x state_rate
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from modular_vtol_allocator.mavlink.telemetry import odometry_message, wxyz_from_rotation
from modular_vtol_allocator.mavlink.transport import UdpTransport, open_transport
from modular_vtol_model.state import RigidBodyState

DEFAULT_URL = 'udpout:127.0.0.1:14550'
#: A state older than this (s) means the simulation stopped: STANDBY, not ACTIVE.
STATE_MAX_AGE = 1.0
HEARTBEAT_PERIOD = 1.0  # s
STATE_MESSAGES = ('ATTITUDE_QUATERNION', 'ATTITUDE', 'LOCAL_POSITION_NED', 'ODOMETRY')


def euler_zyx(rotation: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad of a body FRD -> world NED rotation (ZYX convention of ATTITUDE)."""
    r = np.asarray(rotation, dtype=float)
    pitch = -math.asin(float(np.clip(r[2, 0], -1.0, 1.0)))
    return math.atan2(r[2, 1], r[2, 2]), pitch, math.atan2(r[1, 0], r[0, 0])


def state_messages(state: RigidBodyState, time_boot_ms: int, kinds: tuple[str, ...] = STATE_MESSAGES) -> list:
    """The MAVLink messages of one state (NED/FRD), in the order of ``kinds``."""
    rates = [float(v) for v in state.angular_velocity]
    builders = {
        'ATTITUDE_QUATERNION': lambda: mavlink2.MAVLink_attitude_quaternion_message(
            time_boot_ms, *wxyz_from_rotation(state.rotation), *rates, [0.0] * 4
        ),
        'ATTITUDE': lambda: mavlink2.MAVLink_attitude_message(time_boot_ms, *euler_zyx(state.rotation), *rates),
        'LOCAL_POSITION_NED': lambda: mavlink2.MAVLink_local_position_ned_message(
            time_boot_ms, *(float(v) for v in state.position), *(float(v) for v in state.velocity)
        ),
        'ODOMETRY': lambda: odometry_message(state, time_boot_ms * 1000),
    }
    return [builders[kind]() for kind in kinds]


@dataclass
class EndpointCounters:
    sent: int = 0
    received: int = 0
    malformed: int = 0
    commands: int = 0
    rejected_states: int = 0


@dataclass
class VehicleEndpoint:
    """See the module docstring."""

    url: str = DEFAULT_URL
    system_id: int = 1
    component_id: int = mavlink2.MAV_COMP_ID_AUTOPILOT1
    state_rate: float = 30.0  # Hz of each state message
    now: float | None = None
    counters: EndpointCounters = field(default_factory=EndpointCounters)

    def __post_init__(self) -> None:
        start = time.monotonic() if self.now is None else self.now
        if not self.url.startswith(('udpin:', 'udpout:')):
            raise ValueError(f'vehicle endpoint URL must be udpin:/udpout:HOST:PORT, got {self.url!r}')
        self.transport = open_transport(self.url, time.monotonic)
        self._mav = mavlink2.MAVLink(self.transport, self.system_id, self.component_id)
        self._start = start
        self._state: RigidBodyState | None = None
        self._state_time = -math.inf
        self.periods = {kind: 1.0 / self.state_rate for kind in STATE_MESSAGES}
        self._next = {kind: start for kind in STATE_MESSAGES}
        self._next_heartbeat = start
        self.ground_stations: set[tuple[int, int]] = set()

    @property
    def local_address(self) -> tuple[str, int]:
        """The bound (host, port): the port an ``udpin:...:0`` URL got."""
        if not isinstance(self.transport, UdpTransport):
            raise TypeError('not a UDP endpoint')
        return self.transport.local_address

    def update_state(self, state: RigidBodyState, now: float | None = None) -> bool:
        """Serve ``state`` from now on; a non-finite one is counted and ignored."""
        values = (state.position, state.velocity, state.rotation, state.angular_velocity)
        if not all(np.all(np.isfinite(np.asarray(v, dtype=float))) for v in values):
            self.counters.rejected_states += 1
            return False
        self._state = state
        self._state_time = time.monotonic() if now is None else now
        return True

    def _boot_ms(self, now: float) -> int:
        return int((now - self._start) * 1e3) % (2**32)

    def _send(self, message) -> None:
        self._mav.send(message)
        self.counters.sent += 1

    def service(self, now: float | None = None) -> None:
        """Answer requests, send what is due."""
        now = time.monotonic() if now is None else now
        self._receive(now)
        active = now - self._state_time <= STATE_MAX_AGE
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_PERIOD
            mode = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if active else 0)
            status = mavlink2.MAV_STATE_ACTIVE if active else mavlink2.MAV_STATE_STANDBY
            self._send(mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_GENERIC_MULTIROTOR, mavlink2.MAV_AUTOPILOT_GENERIC, mode, 0, status, 3
            ))
            self._send(mavlink2.MAVLink_sys_status_message(0, 0, 0, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0))
        if self._state is None:
            return
        due = tuple(kind for kind in STATE_MESSAGES if self.periods[kind] > 0 and now >= self._next[kind])
        for kind in due:
            # Keep the schedule, but never queue a burst after a pause.
            self._next[kind] = max(self._next[kind] + self.periods[kind], now)
        for message in state_messages(self._state, self._boot_ms(now), due):
            self._send(message)

    def _receive(self, now: float) -> None:
        for data, address in self.transport.read():
            parser = mavlink2.MAVLink(None)
            parser.robust_parsing = True
            try:
                messages = parser.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - malformed input of any kind is counted
                self.counters.malformed += 1
                continue
            for msg in messages:
                if msg.get_type() == 'BAD_DATA' or msg.get_type().startswith('UNKNOWN'):
                    self.counters.malformed += 1
                    continue
                self.counters.received += 1
                self.transport.adopt_peer(address)
                if msg.get_type() == 'HEARTBEAT':
                    self.ground_stations.add((msg.get_srcSystem(), msg.get_srcComponent()))
                elif msg.get_type() == 'COMMAND_LONG' and msg.target_system in (0, self.system_id):
                    self._command(msg, now)

    def _command(self, msg, now: float) -> None:
        self.counters.commands += 1
        result = mavlink2.MAV_RESULT_UNSUPPORTED
        names = {getattr(mavlink2, f'MAVLINK_MSG_ID_{kind}'): kind for kind in STATE_MESSAGES}
        kind = names.get(int(msg.param1)) if math.isfinite(msg.param1) else None
        if msg.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL and kind is not None:
            interval = msg.param2  # us; -1 disables, 0 means the default rate
            if interval < 0:
                self.periods[kind] = 0.0
            else:
                self.periods[kind] = 1.0 / self.state_rate if interval == 0 else max(interval * 1e-6, 1e-3)
            self._next[kind] = now
            result = mavlink2.MAV_RESULT_ACCEPTED
        elif msg.command == mavlink2.MAV_CMD_REQUEST_MESSAGE and kind is not None and self._state is not None:
            for message in state_messages(self._state, self._boot_ms(now), (kind,)):
                self._send(message)
            result = mavlink2.MAV_RESULT_ACCEPTED
        self._send(mavlink2.MAVLink_command_ack_message(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        ))

    def close(self) -> None:
        self.transport.close()
