"""An autopilot emulator on 127.0.0.1 UDP that follows ArduPilot's and PX4's MAVLink output rules.

Independent of the code under test (raw socket + pymavlink parser). Rules emulated:

ArduPilot (``firmware='ardupilot'``)
  * RC_CHANNELS_OVERRIDE only from system ``gcs_sysid`` (MAV_GCS_SYSID, 255) and addressed
    to us; channels 1-8: 0 releases, UINT16_MAX leaves unchanged; channels 9-18: 0 and
    UINT16_MAX leave unchanged, UINT16_MAX - 1 releases; each override expires
    ``rc_override_time`` s (RC_OVERRIDE_TIME, 3 s) after it was last set.
  * MAV_CMD_DO_SET_SERVO (servo, PWM) sets a servo and is acknowledged.
PX4 (``firmware='px4'``, ``version``)
  * MAV_CMD_DO_SET_ACTUATOR: params 1-6 -> actuator set 1-6 in [-1, 1], NaN unchanged,
    param7 must be 0; acknowledged (the first ``drop_acks`` ACKs are dropped, to test retries).
  * SET_ACTUATOR_CONTROL_TARGET is ignored (and counted) for version >= (1, 14).
Both: MAV_CMD_SET_MESSAGE_INTERVAL (acknowledged; telemetry only flows once asked for),
MAV_CMD_COMPONENT_ARM_DISARM (counted), HEARTBEAT at ``heartbeat_rate``.
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

UINT16_MAX = 65535
LOOPBACK = '127.0.0.1'


@dataclass
class EmulatorCounters:
    received: int = 0
    override_wrong_sysid: int = 0
    overrides: int = 0
    set_servo: int = 0
    set_actuator: int = 0
    legacy_ignored: int = 0
    legacy_accepted: int = 0
    acks_sent: int = 0
    acks_dropped: int = 0
    arm_requests: int = 0
    gcs_heartbeats: int = 0
    interval_requests: int = 0


@dataclass
class TelemetryState:
    """What the emulator reports (NED/FRD; quaternion w, x, y, z)."""

    position: tuple[float, float, float] = (1.0, -2.0, -3.0)
    velocity: tuple[float, float, float] = (0.5, 0.25, -0.1)
    quaternion: tuple[float, float, float, float] = (math.cos(0.3), 0.0, 0.0, math.sin(0.3))  # yaw 0.6 rad
    rates: tuple[float, float, float] = (0.01, -0.02, 0.03)
    odometry_child_frame: int = mavlink2.MAV_FRAME_BODY_FRD


@dataclass
class AutopilotEmulator:
    """Start with :meth:`start`, stop with :meth:`stop`; state is read under :attr:`lock`."""

    firmware: str = 'ardupilot'
    version: tuple[int, int] = (4, 5)
    system_id: int = 1
    component_id: int = 1
    gcs_sysid: int = 255
    rc_override_time: float = 3.0
    heartbeat_rate: float = 1.0
    drop_acks: int = 0
    connect_to: int | None = None  # udpout to this 127.0.0.1 port; None: bind (udpin) and learn the peer
    telemetry: TelemetryState = field(default_factory=TelemetryState)
    counters: EmulatorCounters = field(default_factory=EmulatorCounters)

    def __post_init__(self) -> None:
        self.lock = threading.Lock()
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind((LOOPBACK, 0))
        self.peer = (LOOPBACK, self.connect_to) if self.connect_to else None
        self.mav = mavlink2.MAVLink(self, self.system_id, self.component_id)
        self.overrides: dict[int, tuple[int, float]] = {}  # channel -> (PWM, time set)
        self.servos: dict[int, int] = {}
        self.actuators = [math.nan] * 6
        self.legacy_controls: dict[int, list[float]] = {}
        self.intervals: dict[int, float] = {}  # message id -> period s
        self.command_log: list[tuple[float, int, tuple[float, ...]]] = []
        self.override_log: list[tuple[float, tuple[int, ...]]] = []
        self.armed = False
        self.silent = False
        self._next_send: dict[int, float] = {}
        self._running = False
        self._thread = threading.Thread(target=self._run, daemon=True)

    @property
    def port(self) -> int:
        return self.socket.getsockname()[1]

    # pymavlink writes through this
    def write(self, data: bytes) -> None:
        if self.peer is not None and not self.silent:
            self.socket.sendto(data, self.peer)

    def start(self) -> AutopilotEmulator:
        self._running = True
        self._thread.start()
        return self

    def stop(self) -> None:
        self._running = False
        self._thread.join(timeout=2.0)
        self.socket.close()

    # ----- views for tests ----------------------------------------------------------------
    def rc_outputs(self, now: float | None = None) -> dict[int, int]:
        """Channels with a live override (ArduPilot drops them after RC_OVERRIDE_TIME)."""
        now = time.monotonic() if now is None else now
        with self.lock:
            return {ch: pwm for ch, (pwm, t) in self.overrides.items() if now - t < self.rc_override_time}

    # ----- loop ---------------------------------------------------------------------------
    def _run(self) -> None:
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        while self._running:
            ready, _, _ = select.select([self.socket], [], [], 0.002)
            if ready:
                try:
                    data, address = self.socket.recvfrom(65535)
                except OSError:
                    continue
                parser = mavlink2.MAVLink(None)
                parser.robust_parsing = True
                for msg in parser.parse_buffer(data) or []:
                    if msg.get_type() == 'BAD_DATA':
                        continue
                    with self.lock:
                        if self.connect_to is None:
                            self.peer = address  # answer whoever spoke last, as ArduPilot does on UDP
                        self._handle(msg, time.monotonic())
            self._periodic(time.monotonic())

    def _ack(self, msg, result: int = mavlink2.MAV_RESULT_ACCEPTED) -> None:
        if self.drop_acks > 0 and msg.command == mavlink2.MAV_CMD_DO_SET_ACTUATOR:
            self.drop_acks -= 1
            self.counters.acks_dropped += 1
            return
        self.counters.acks_sent += 1
        self.mav.send(
            mavlink2.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        )

    def _handle(self, msg, now: float) -> None:
        self.counters.received += 1
        kind = msg.get_type()
        if kind == 'HEARTBEAT':
            self.counters.gcs_heartbeats += 1
            return
        if getattr(msg, 'target_system', self.system_id) not in (0, self.system_id):
            return
        if kind == 'RC_CHANNELS_OVERRIDE' and self.firmware == 'ardupilot':
            self._override(msg, now)
        elif kind == 'SET_ACTUATOR_CONTROL_TARGET':
            if self.firmware != 'px4' or self.version >= (1, 14):
                self.counters.legacy_ignored += 1
            else:
                self.counters.legacy_accepted += 1
                self.legacy_controls[msg.group_mlx] = list(msg.controls)
        elif kind == 'COMMAND_LONG':
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            self.command_log.append((now, msg.command, params))
            self._command(msg, now)

    def _override(self, msg, now: float) -> None:
        if msg.get_srcSystem() != self.gcs_sysid:
            self.counters.override_wrong_sysid += 1
            return
        self.counters.overrides += 1
        values = tuple(getattr(msg, f'chan{k}_raw') for k in range(1, 19))
        self.override_log.append((now, values))
        for channel, value in enumerate(values, start=1):
            if channel <= 8:
                release, unchanged = value == 0, value == UINT16_MAX
            else:
                release, unchanged = value == UINT16_MAX - 1, value in (0, UINT16_MAX)
            if release:
                self.overrides.pop(channel, None)
            elif not unchanged:
                self.overrides[channel] = (value, now)

    def _command(self, msg, now: float) -> None:
        command = msg.command
        if command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.counters.interval_requests += 1
            self.intervals[int(msg.param1)] = msg.param2 * 1e-6
            self._next_send.setdefault(int(msg.param1), now)
            self._ack(msg)
        elif command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            self.counters.arm_requests += 1
            self.armed = msg.param1 == 1.0
            self._ack(msg)
        elif command == mavlink2.MAV_CMD_DO_SET_SERVO and self.firmware == 'ardupilot':
            self.counters.set_servo += 1
            self.servos[int(msg.param1)] = int(msg.param2)
            self._ack(msg)
        elif command == mavlink2.MAV_CMD_DO_SET_ACTUATOR and self.firmware == 'px4' and self.version >= (1, 14):
            if msg.param7 != 0:
                self._ack(msg, mavlink2.MAV_RESULT_DENIED)
                return
            self.counters.set_actuator += 1
            for k, value in enumerate((msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6)):
                if not math.isnan(value):
                    self.actuators[k] = value
            self._ack(msg)
        else:
            self._ack(msg, mavlink2.MAV_RESULT_UNSUPPORTED)

    # ----- sending ------------------------------------------------------------------------
    def _periodic(self, now: float) -> None:
        with self.lock:
            if self.silent:
                return
            if now >= self._next_send.get(0, 0.0):
                self._next_send[0] = now + 1.0 / self.heartbeat_rate
                autopilot = (
                    mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA if self.firmware == 'ardupilot' else mavlink2.MAV_AUTOPILOT_PX4
                )
                mode = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
                self.mav.send(
                    mavlink2.MAVLink_heartbeat_message(
                        mavlink2.MAV_TYPE_QUADROTOR, autopilot, mode, 0, mavlink2.MAV_STATE_STANDBY, 3
                    )
                )
            for message_id, period in self.intervals.items():
                if period > 0 and now >= self._next_send.get(message_id, 0.0):
                    self._next_send[message_id] = now + period
                    message = self._telemetry(message_id, now)
                    if message is not None:
                        self.mav.send(message)

    def _telemetry(self, message_id: int, now: float):
        t = self.telemetry
        boot_ms = int(now * 1e3) % (2**32)
        if message_id == mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            return mavlink2.MAVLink_attitude_quaternion_message(boot_ms, *t.quaternion, *t.rates, [0.0] * 4)
        if message_id == mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return mavlink2.MAVLink_local_position_ned_message(boot_ms, *t.position, *t.velocity)
        if message_id == mavlink2.MAVLINK_MSG_ID_ODOMETRY and self.firmware == 'px4':
            w, x, y, z = t.quaternion
            velocity = t.velocity
            if t.odometry_child_frame == mavlink2.MAV_FRAME_BODY_FRD:  # PX4 sends body-frame velocity
                velocity = _rotate_to_body((w, x, y, z), t.velocity)
            unknown = [math.nan] + [0.0] * 20
            return mavlink2.MAVLink_odometry_message(
                int(now * 1e6),
                mavlink2.MAV_FRAME_LOCAL_NED,
                t.odometry_child_frame,
                *t.position,
                list(t.quaternion),
                *velocity,
                *t.rates,
                unknown,
                unknown,
                0,
                mavlink2.MAV_ESTIMATOR_TYPE_AUTOPILOT,
                100,
            )
        if message_id == mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW and self.firmware == 'ardupilot':
            live = {ch: pwm for ch, (pwm, ts) in self.overrides.items() if now - ts < self.rc_override_time}
            servos = [live.get(k, self.servos.get(k, 0)) for k in range(1, 17)]
            return mavlink2.MAVLink_servo_output_raw_message(int(now * 1e6) % (2**32), 0, *servos)
        if message_id == mavlink2.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS and self.firmware == 'px4':
            values = [0.0 if math.isnan(v) else v for v in self.actuators] + [0.0] * 26
            active = sum(1 << k for k, v in enumerate(self.actuators) if not math.isnan(v))
            return mavlink2.MAVLink_actuator_output_status_message(int(now * 1e6), active, values)
        return None


def _rotate_to_body(q_wxyz, vector):
    """R^T v for the body FRD -> world NED rotation of ``q_wxyz``."""
    w, x, y, z = q_wxyz
    r = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return tuple(sum(r[i][j] * vector[i] for i in range(3)) for j in range(3))
