"""One autopilot link: heartbeat, liveness, message-interval requests, rates, COMMAND_ACK retries.

No ROS here; time is passed in (seconds on a monotonic clock), so tests drive it.
Call sequence::

    link = AutopilotLink(spec, LinkSettings())
    while running:
        for msg in link.poll(now):      # accepted messages of the target autopilot
            ...
        link.service(now)               # heartbeat, state, interval requests, retries
        link.send(message, now, ack_key=...)   # outputs (the bridge decides which)

Liveness: CONNECTING until the first heartbeat of ``target_system``/``target_component``;
UP while one came within ``link_timeout``; DOWN after that (and UP again on the next).
On every transition to UP the link asks for its telemetry with
MAV_CMD_SET_MESSAGE_INTERVAL (acknowledged, retried).

Filtering: every datagram is parsed on its own (robust parsing); one with bad CRC,
truncated or unknown bytes counts once as ``malformed``. The link talks to one
autopilot: the configured ``target_system``/``target_component`` of its spec (component
0: any component of that system) at one address (the udpout destination, or the first
address a udpin link heard it from, then locked; see :mod:`.transport`). Every other
message counts as ``foreign_messages`` (``foreign_senders``: distinct (address, system,
component) sources) and is dropped before anything reads it: its heartbeat keeps no
link up, its telemetry becomes no state, its COMMAND_ACK confirms nothing. A message
that claims the autopilot's ids from another address also counts as
``impostor_messages`` (:attr:`AutopilotLink.last_impostor` is its time): a spoofer or a
second autopilot with the same id. Nothing raises out of :meth:`poll`.
"""

from __future__ import annotations

import time
from collections import defaultdict, deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from modular_vtol_allocator.mavlink.output_map import LinkSpec
from modular_vtol_allocator.mavlink.transport import LinkError, Transport, UdpTransport, open_transport

#: MAVROS-like identity: an onboard controller, component 191 (MAV_COMP_ID_ONBOARD_COMPUTER).
ONBOARD_COMPONENT = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER
#: ArduPilot's MAV_GCS_SYSID default; overrides from any other system id are ignored.
DEFAULT_SOURCE_SYSTEM = 255

#: Distinct foreign senders remembered for ``foreign_senders``: a flood of forged source
#: ids cannot grow memory past this (the count then stays at the cap).
MAX_TRACKED_SENDERS = 1024

#: Telemetry asked for on link-up (Hz).
DEFAULT_TELEMETRY_RATES: Mapping[str, float] = {
    'ATTITUDE_QUATERNION': 50.0,
    'LOCAL_POSITION_NED': 50.0,
    'ODOMETRY': 50.0,
    'SERVO_OUTPUT_RAW': 10.0,
    'ACTUATOR_OUTPUT_STATUS': 10.0,
    'SYS_STATUS': 1.0,
}


class LinkState(str, Enum):
    CONNECTING = 'connecting'
    UP = 'up'
    DOWN = 'down'


@dataclass(frozen=True)
class LinkSettings:
    """Identity and timing of every link (s, Hz)."""

    source_system: int = DEFAULT_SOURCE_SYSTEM
    source_component: int = ONBOARD_COMPONENT
    heartbeat_period: float = 1.0
    link_timeout: float = 3.0  # s without an autopilot heartbeat -> DOWN (3 missed 1 Hz beats)
    ack_timeout: float = 0.25  # s before a COMMAND_LONG is sent again
    max_retries: int = 3
    telemetry_rates: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_TELEMETRY_RATES))


@dataclass
class LinkCounters:
    datagrams: int = 0
    accepted: int = 0
    malformed: int = 0
    foreign_messages: int = 0
    foreign_senders: int = 0
    impostor_messages: int = 0
    sent: int = 0
    send_errors: int = 0
    acks_accepted: int = 0
    acks_rejected: int = 0
    retries: int = 0
    ack_timeouts: int = 0
    superseded: int = 0


@dataclass
class PendingCommand:
    """A COMMAND_LONG awaiting its COMMAND_ACK."""

    key: tuple[int, ...]
    message: Any
    sent_at: float
    attempts: int = 1


class AckTracker:
    """COMMAND_ACK bookkeeping: FIFO per command id, retries, give-up.

    A command sent again under the same key (e.g. the next actuator set) supersedes the
    older one instead of queueing behind it: retrying an old setpoint is pointless.
    """

    def __init__(self, timeout: float, max_retries: int, counters: LinkCounters) -> None:
        self.timeout = timeout
        self.max_retries = max_retries
        self.counters = counters
        self.pending: deque[PendingCommand] = deque()

    def sent(self, key: tuple[int, ...], message: Any, now: float) -> None:
        for item in list(self.pending):
            if item.key == key:
                self.pending.remove(item)
                self.counters.superseded += 1
        self.pending.append(PendingCommand(key=key, message=message, sent_at=now))

    def acknowledge(self, command: int, result: int) -> PendingCommand | None:
        """Match an ACK to the oldest pending command with that id; None if unsolicited."""
        if result == mavlink2.MAV_RESULT_IN_PROGRESS:
            return None
        for item in self.pending:
            if item.key[0] == command:
                self.pending.remove(item)
                if result == mavlink2.MAV_RESULT_ACCEPTED:
                    self.counters.acks_accepted += 1
                else:
                    self.counters.acks_rejected += 1
                return item
        return None

    def due(self, now: float) -> list[PendingCommand]:
        """Commands to send again now; those out of retries are dropped and counted."""
        resend = []
        for item in list(self.pending):
            if now - item.sent_at < self.timeout:
                continue
            if item.attempts > self.max_retries:
                self.pending.remove(item)
                self.counters.ack_timeouts += 1
                continue
            item.attempts += 1
            item.sent_at = now
            item.message.confirmation = min(item.attempts - 1, 255)
            self.counters.retries += 1
            resend.append(item)
        return resend


class RateMeter:
    """Message counts per type, turned into rates (Hz) between two reads."""

    def __init__(self, now: float) -> None:
        self.counts: dict[str, int] = defaultdict(int)
        self._last_counts: dict[str, int] = {}
        self._last_time = now
        self.rates: dict[str, float] = {}

    def count(self, kind: str) -> None:
        self.counts[kind] += 1

    def update(self, now: float) -> dict[str, float]:
        elapsed = now - self._last_time
        if elapsed > 0:
            self.rates = {k: (n - self._last_counts.get(k, 0)) / elapsed for k, n in self.counts.items()}
            self._last_counts = dict(self.counts)
            self._last_time = now
        return self.rates


def _new_parser() -> mavlink2.MAVLink:
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    return parser


class AutopilotLink:
    """A link to one autopilot (see the module docstring)."""

    def __init__(
        self,
        spec: LinkSpec,
        settings: LinkSettings,
        now: float | None = None,
        transport: Transport | None = None,
    ) -> None:
        start = time.monotonic() if now is None else now
        self.spec = spec
        self.settings = settings
        self.counters = LinkCounters()
        self.transport = transport if transport is not None else open_transport(spec.url, time.monotonic)
        self._sender = mavlink2.MAVLink(self.transport, settings.source_system, settings.source_component)
        self._stream_parser = _new_parser()
        self.acks = AckTracker(settings.ack_timeout, settings.max_retries, self.counters)
        self.rates = RateMeter(start)
        self.state = LinkState.CONNECTING
        self.last_heartbeat: float | None = None
        self.autopilot_armed = False
        self.last_error = ''
        self.last_impostor: float | None = None
        self._foreign_senders: set[tuple[Any, int, int]] = set()
        self._next_heartbeat = start
        self._interval_ids = self._message_ids(settings.telemetry_rates)

    def _message_ids(self, rates: Mapping[str, float]) -> list[tuple[int, float]]:
        ids = []
        for name, rate in rates.items():
            message_id = getattr(mavlink2, f'MAVLINK_MSG_ID_{name}', None)
            if message_id is None or rate <= 0:
                raise ValueError(f'telemetry rate: unknown message {name!r} or rate {rate} <= 0')
            ids.append((message_id, rate))
        return ids

    @property
    def local_address(self) -> tuple[str, int] | None:
        """The bound (host, port) of a UDP link (port 0 in the URL is resolved here)."""
        return self.transport.local_address if isinstance(self.transport, UdpTransport) else None

    # ----- receiving ----------------------------------------------------------------------
    def poll(self, now: float) -> list[Any]:
        """Read everything waiting; return the accepted messages of the target autopilot."""
        accepted: list[Any] = []
        try:
            chunks = self.transport.read()
        except (OSError, LinkError) as exc:
            self.last_error = f'read: {exc}'
            return accepted
        for data, address in chunks:
            self.counters.datagrams += 1
            parser = _new_parser() if self.transport.datagram else self._stream_parser
            try:
                messages = parser.parse_buffer(data) or []
            except Exception as exc:  # noqa: BLE001 - any parser failure is malformed input
                self.counters.malformed += 1
                self.last_error = f'parse: {type(exc).__name__}'
                continue
            # A datagram is malformed once if it holds bad bytes, a truncated frame or no frame.
            malformed = self.transport.datagram and (not messages or parser.buf_len() > 0)
            for msg in messages:
                kind = msg.get_type()
                if kind == 'BAD_DATA' or kind.startswith('UNKNOWN'):
                    malformed = True
                elif self._accept(msg, address, now):
                    accepted.append(msg)
            self.counters.malformed += int(malformed)
        return accepted

    def _accept(self, msg: Any, address: Any, now: float) -> bool:
        kind = msg.get_type()
        system, component = msg.get_srcSystem(), msg.get_srcComponent()
        target_component = self.spec.target_component
        claims_autopilot = system == self.spec.target_system and target_component in (0, component)
        if not claims_autopilot or not self.transport.accepts_peer(address):
            self._count_foreign(address, system, component, claims_autopilot, now)
            return False
        self.transport.adopt_peer(address)
        self.counters.accepted += 1
        self.rates.count(kind)
        if kind == 'HEARTBEAT':
            self.last_heartbeat = now
            self.autopilot_armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == 'COMMAND_ACK' and msg.target_system in (0, self.settings.source_system):
            self.acks.acknowledge(msg.command, msg.result)
        return True

    def _count_foreign(self, address: Any, system: int, component: int, claims_autopilot: bool, now: float) -> None:
        self.counters.foreign_messages += 1
        if len(self._foreign_senders) < MAX_TRACKED_SENDERS:
            self._foreign_senders.add((address, system, component))
            self.counters.foreign_senders = len(self._foreign_senders)
        if claims_autopilot:
            self.counters.impostor_messages += 1
            self.last_impostor = now
            self.last_error = f'ignored {system}/{component} at {address}: not the locked autopilot address'

    # ----- sending ------------------------------------------------------------------------
    def send(self, message: Any, now: float, ack_key: tuple[int, ...] | None = None) -> bool:
        """Send one message; with ``ack_key`` it is tracked until its COMMAND_ACK."""
        try:
            self._sender.send(message)
        except (LinkError, OSError) as exc:
            self.counters.send_errors += 1
            self.last_error = f'send {message.get_type()}: {exc}'
            return False
        self.counters.sent += 1
        if ack_key is not None:
            self.acks.sent(ack_key, message, now)
        return True

    def service(self, now: float) -> None:
        """Heartbeat, liveness, interval requests on link-up, ACK retries."""
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + self.settings.heartbeat_period
            self.send(
                mavlink2.MAVLink_heartbeat_message(
                    mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
                    mavlink2.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    mavlink2.MAV_STATE_ACTIVE,
                    3,
                ),
                now,
            )
        previous = self.state
        if self.last_heartbeat is not None:
            silent_for = now - self.last_heartbeat
            self.state = LinkState.UP if silent_for <= self.settings.link_timeout else LinkState.DOWN
            if self.state is LinkState.DOWN and previous is not LinkState.DOWN:
                self.last_error = f'no heartbeat for {silent_for:.1f} s'
        if self.state is LinkState.UP and previous is not LinkState.UP:
            self._request_intervals(now)
        for item in self.acks.due(now):
            self.send(item.message, now)

    def _request_intervals(self, now: float) -> None:
        for message_id, rate in self._interval_ids:
            request = mavlink2.MAVLink_command_long_message(
                self.spec.target_system,
                self.spec.target_component,
                mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                0,
                float(message_id),
                1e6 / rate,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            )
            self.send(request, now, ack_key=(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, message_id))

    def close(self) -> None:
        self.transport.close()
