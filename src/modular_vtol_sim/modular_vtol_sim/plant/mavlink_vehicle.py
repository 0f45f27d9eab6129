"""The simulated vehicle as a MAVLink vehicle, so a ground station can watch a simulated flight.

Pure (no rclpy). The endpoint speaks MAVLink 2 as system ``system_id``, component 1
(MAV_COMP_ID_AUTOPILOT1), on a ``udpout:HOST:PORT`` URL (default 127.0.0.1:14550, where
ground stations listen) or ``udpin:HOST:PORT``.

Its ground station: the first sender (of system ``gcs_system_id``, or of any system when
that is 0) heard at an acceptable address (udpout: the configured one; udpin: any).
From then on the endpoint is locked to that system id and address (ip, port): only its
commands are obeyed and only it is answered. Everything else is dropped and counted
(``foreign_messages``, ``foreign_senders``).

Sent: HEARTBEAT and SYS_STATUS at 1 Hz; ATTITUDE_QUATERNION, ATTITUDE, LOCAL_POSITION_NED
and ODOMETRY at ``state_rate`` while the state is fresh, i.e. updated within
``state_timeout`` (all in NED/FRD, quaternion w first). A stale state is never
streamed: the simulation has stopped and the last attitude is no longer the vehicle's.
The heartbeat says ARMED only after an accepted arm command (below) and until a disarm;
its system status is STANDBY disarmed, ACTIVE armed, CRITICAL armed with a stale state.

Commands (COMMAND_LONG, each acknowledged):

* MAV_CMD_SET_MESSAGE_INTERVAL for a state message: param2 -1 disables the stream, 0
  restores ``state_rate``, a finite interval of at least :data:`MIN_MESSAGE_INTERVAL_US`
  sets it (ACCEPTED); NaN, Inf, any other negative value or a shorter interval is
  DENIED and the stream keeps its rate.
* MAV_CMD_REQUEST_MESSAGE for a state message: the message is sent once (ACCEPTED).
  At most ``request_budget`` per second are answered (a token bucket holding one
  second's budget); the excess is answered MAV_RESULT_TEMPORARILY_REJECTED rather than
  dropped, so a ground station learns to retry later instead of taking a lost ACK and
  resending at once; the ACK is a few bytes, the reply traffic is thus bounded by the
  request traffic and the state messages by the budget. Without a fresh state:
  TEMPORARILY_REJECTED.
* MAV_CMD_COMPONENT_ARM_DISARM: param1 1 arms (only with a fresh state, as an autopilot's
  pre-arm check needs an estimate: else TEMPORARILY_REJECTED), 0 disarms (ACCEPTED);
  other values are DENIED. Arming only changes the heartbeat: the simulation does not
  take commands from here.
* anything else: UNSUPPORTED.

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

from modular_vtol_allocator.mavlink.link import MAX_TRACKED_SENDERS
from modular_vtol_allocator.mavlink.telemetry import odometry_message, wxyz_from_rotation
from modular_vtol_allocator.mavlink.transport import UdpTransport, open_transport
from modular_vtol_model.model.frames import euler_from_rotation
from modular_vtol_model.model.state import RigidBodyState

DEFAULT_URL = 'udpout:127.0.0.1:14550'
HEARTBEAT_PERIOD = 1.0  # s
STATE_MESSAGES = ('ATTITUDE_QUATERNION', 'ATTITUDE', 'LOCAL_POSITION_NED', 'ODOMETRY')
#: Default of ``state_timeout`` (s): five periods of a 10 Hz odom, twenty of the sim's 200 Hz.
DEFAULT_STATE_TIMEOUT = 0.5
#: Default of ``request_budget``: REQUEST_MESSAGE answers per second, far above what a
#: ground station asks at start-up (a handful) and far below a flood.
DEFAULT_REQUEST_BUDGET = 10.0
#: Shortest stream interval a ground station may set (us): 100 Hz, above any telemetry
#: rate a ground station needs and low enough that four streams cannot flood the link.
MIN_MESSAGE_INTERVAL_US = 10_000.0
#: MAV_CMD_SET_MESSAGE_INTERVAL param2 values with a meaning of their own (MAVLink common.xml).
DISABLE_INTERVAL_US = -1.0
DEFAULT_INTERVAL_US = 0.0


def state_messages(state: RigidBodyState, time_boot_ms: int, kinds: tuple[str, ...] = STATE_MESSAGES) -> list:
    """The MAVLink messages of one state (NED/FRD), in the order of ``kinds``."""
    rates = [float(v) for v in state.angular_velocity]
    builders = {
        'ATTITUDE_QUATERNION': lambda: mavlink2.MAVLink_attitude_quaternion_message(
            time_boot_ms, *wxyz_from_rotation(state.rotation), *rates, [0.0] * 4
        ),
        'ATTITUDE': lambda: mavlink2.MAVLink_attitude_message(
            time_boot_ms, *(float(a) for a in euler_from_rotation(state.rotation)), *rates
        ),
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
    foreign_messages: int = 0
    foreign_senders: int = 0
    commands: int = 0
    denied_commands: int = 0
    rejected_requests: int = 0
    rejected_states: int = 0


@dataclass
class TokenBucket:
    """``rate`` tokens per second, at most ``rate`` saved up (one second's worth)."""

    rate: float
    now: float
    tokens: float = field(init=False)

    def __post_init__(self) -> None:
        self.tokens = self.rate

    def take(self, now: float) -> bool:
        """Spend one token if there is one."""
        self.tokens = min(self.rate, self.tokens + max(now - self.now, 0.0) * self.rate)
        self.now = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


@dataclass
class VehicleEndpoint:
    """See the module docstring."""

    url: str = DEFAULT_URL
    system_id: int = 1
    component_id: int = mavlink2.MAV_COMP_ID_AUTOPILOT1
    state_rate: float = 30.0  # Hz of each state message
    gcs_system_id: int = 0  # the ground station's system id; 0: the first that speaks
    state_timeout: float = DEFAULT_STATE_TIMEOUT  # s: an older state is stale, not streamed
    request_budget: float = DEFAULT_REQUEST_BUDGET  # REQUEST_MESSAGE answers per second
    now: float | None = None
    counters: EndpointCounters = field(default_factory=EndpointCounters)

    def __post_init__(self) -> None:
        start = time.monotonic() if self.now is None else self.now
        if not self.url.startswith(('udpin:', 'udpout:')):
            raise ValueError(f'vehicle endpoint URL must be udpin:/udpout:HOST:PORT, got {self.url!r}')
        if not 0 <= self.gcs_system_id <= 255:
            raise ValueError(f'gcs_system_id must be in [0, 255], got {self.gcs_system_id}')
        for name in ('state_rate', 'state_timeout', 'request_budget'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be finite and > 0, got {value}')
        self.transport = open_transport(self.url, time.monotonic)
        self._mav = mavlink2.MAVLink(self.transport, self.system_id, self.component_id)
        self._start = start
        self._state: RigidBodyState | None = None
        self._state_time = -math.inf
        self.periods = {kind: 1.0 / self.state_rate for kind in STATE_MESSAGES}
        self._next = {kind: start for kind in STATE_MESSAGES}
        self._next_heartbeat = start
        self._requests = TokenBucket(self.request_budget, start)
        self.armed = False
        self.ground_station: tuple[object, int] | None = None  # locked (address, system id)
        self.ground_stations: set[tuple[int, int]] = set()  # (system, component) of its heartbeats
        self._foreign_senders: set[tuple[object, int, int]] = set()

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

    def fresh(self, now: float) -> bool:
        """Whether the state was updated within ``state_timeout``."""
        return now - self._state_time <= self.state_timeout

    def service(self, now: float | None = None) -> None:
        """Answer requests, send what is due."""
        now = time.monotonic() if now is None else now
        self._receive(now)
        fresh = self.fresh(now)
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_PERIOD
            mode = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
            )
            if not self.armed:
                status = mavlink2.MAV_STATE_STANDBY
            else:
                status = mavlink2.MAV_STATE_ACTIVE if fresh else mavlink2.MAV_STATE_CRITICAL
            self._send(
                mavlink2.MAVLink_heartbeat_message(
                    mavlink2.MAV_TYPE_GENERIC_MULTIROTOR, mavlink2.MAV_AUTOPILOT_GENERIC, mode, 0, status, 3
                )
            )
            self._send(mavlink2.MAVLink_sys_status_message(0, 0, 0, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0))
        if self._state is None or not fresh:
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
                if not self._from_ground_station(msg, address):
                    self._count_foreign(msg, address)
                    continue
                self.transport.adopt_peer(address)
                if msg.get_type() == 'HEARTBEAT':
                    self.ground_stations.add((msg.get_srcSystem(), msg.get_srcComponent()))
                elif msg.get_type() == 'COMMAND_LONG' and msg.target_system in (0, self.system_id):
                    self._command(msg, now)

    def _from_ground_station(self, msg: mavlink2.MAVLink_message, address: object) -> bool:
        """Whether ``msg`` comes from the locked ground station (locking onto the first fit)."""
        system = msg.get_srcSystem()
        if self.ground_station is None:
            if self.gcs_system_id not in (0, system) or not self.transport.accepts_peer(address):
                return False
            self.ground_station = (address, system)
        return self.ground_station == (address, system)

    def _count_foreign(self, msg: mavlink2.MAVLink_message, address: object) -> None:
        self.counters.foreign_messages += 1
        if len(self._foreign_senders) < MAX_TRACKED_SENDERS:
            self._foreign_senders.add((address, msg.get_srcSystem(), msg.get_srcComponent()))
            self.counters.foreign_senders = len(self._foreign_senders)

    def _command(self, msg: mavlink2.MAVLink_message, now: float) -> None:
        self.counters.commands += 1
        names = {getattr(mavlink2, f'MAVLINK_MSG_ID_{kind}'): kind for kind in STATE_MESSAGES}
        kind = names.get(int(msg.param1)) if math.isfinite(msg.param1) else None
        if msg.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL and kind is not None:
            result = self._set_interval(kind, msg.param2, now)
        elif msg.command == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            result = self._request_message(kind, now)
        elif msg.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm_disarm(msg.param1, now)
        else:
            result = mavlink2.MAV_RESULT_UNSUPPORTED
        self.counters.denied_commands += int(result == mavlink2.MAV_RESULT_DENIED)
        self._send(
            mavlink2.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        )

    def _set_interval(self, kind: str, interval_us: float, now: float) -> int:
        if interval_us == DISABLE_INTERVAL_US:
            self.periods[kind] = 0.0
        elif interval_us == DEFAULT_INTERVAL_US:
            self.periods[kind] = 1.0 / self.state_rate
        elif math.isfinite(interval_us) and interval_us >= MIN_MESSAGE_INTERVAL_US:
            self.periods[kind] = interval_us * 1e-6
        else:  # NaN, Inf, another negative, or faster than the minimum interval
            return mavlink2.MAV_RESULT_DENIED
        self._next[kind] = now
        return mavlink2.MAV_RESULT_ACCEPTED

    def _request_message(self, kind: str | None, now: float) -> int:
        if not self._requests.take(now):
            self.counters.rejected_requests += 1
            return mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
        if kind is None:
            return mavlink2.MAV_RESULT_UNSUPPORTED
        if self._state is None or not self.fresh(now):
            return mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
        for message in state_messages(self._state, self._boot_ms(now), (kind,)):
            self._send(message)
        return mavlink2.MAV_RESULT_ACCEPTED

    def _arm_disarm(self, param1: float, now: float) -> int:
        if param1 not in (0.0, 1.0):
            return mavlink2.MAV_RESULT_DENIED
        if param1 == 1.0 and not (self._state is not None and self.fresh(now)):
            return mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
        if self.armed != (param1 == 1.0):
            self.armed = param1 == 1.0
            self._next_heartbeat = now  # tell the ground station at once
        return mavlink2.MAV_RESULT_ACCEPTED

    def close(self) -> None:
        self.transport.close()
