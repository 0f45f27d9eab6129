"""The MAVLink bridge core: module commands -> autopilot outputs, telemetry -> states.

No ROS: the node (``bridge_node.py``) only converts messages and calls this. Call
sequence (times in s on a monotonic clock; tests pass their own)::

    bridge = MavlinkBridge(load_output_map(path, n_modules), BridgeSettings(), LinkSettings())
    bridge.submit(commands, now)        # (N, 4) [T (N), alpha_x, alpha_y, alpha_z (rad)]
    result = bridge.step(now)           # call at >= 50 Hz: receive, heartbeat, failsafe, outputs
    result.state, result.feedback       # latest RigidBodyState (NED/FRD) and output feedback
    bridge.reports(now)                 # per-link diagnostics

Output modes per link:

* ``idle``: no valid command yet (or the link never came up): nothing is sent, the
  autopilot's outputs are untouched.
* ``active``: the newest command is sent at once, at most ``max_output_rate`` per second
  (a command arriving sooner is held and sent by :meth:`step` when allowed).
* ``failsafe``: the newest command is older than ``command_timeout`` or the link is down:
  the back-end's failsafe messages (neutral or released outputs) are sent at the first
  :meth:`step` past the timeout, so within ``command_timeout`` plus one step period, and
  repeated every ``failsafe_repeat_period``; the link reports ERROR. A fresh command on an
  up link returns to ``active``.

Stopping: :meth:`MavlinkBridge.shutdown` sends the failsafe messages on every link that
was ever driven (not idle), then closes the links, so a clean stop never leaves the
autopilot holding the last outputs (ArduPilot would keep an override for
RC_OVERRIDE_TIME). :meth:`close` alone closes without a word (a crash, as tests need).

Trust: each link listens only to its autopilot (ids and address, see :mod:`.link`);
telemetry outside :class:`TelemetryLimits` or not finite never becomes a state. Either
kind of anomaly keeps the link's report at WARN for :data:`ANOMALY_HOLD_S`.

Arming: the bridge never sends MAV_CMD_COMPONENT_ARM_DISARM unless ``allow_arming`` is
set; then it asks once per link-up, when the link first goes active.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from modular_vtol_allocator.mavlink.backends import OutputBackend, make_backend
from modular_vtol_allocator.mavlink.link import AutopilotLink, LinkSettings, LinkState
from modular_vtol_allocator.mavlink.output_map import ACTUATORS, Backend, OutputMap
from modular_vtol_allocator.mavlink.telemetry import TelemetryDecoder, TelemetryError, TelemetryLimits
from modular_vtol_allocator.mavlink.transport import Transport
from modular_vtol_model.model.state import RigidBodyState

#: diagnostic_msgs/DiagnosticStatus levels.
OK, WARN, ERROR = 0, 1, 2
#: Clock readings are float seconds: 1 us absorbs their rounding in the rate limit and repeats.
CLOCK_ROUNDING = 1e-6
#: A rejected telemetry message or an impostor of the autopilot keeps the link at WARN
#: this long (s): long enough for a 1 Hz diagnostics reader to see a single event.
ANOMALY_HOLD_S = 5.0


class OutputMode(str, Enum):
    IDLE = 'idle'
    ACTIVE = 'active'
    FAILSAFE = 'failsafe'


@dataclass(frozen=True)
class BridgeSettings:
    """Safety and rate settings (s, Hz)."""

    command_timeout: float = 0.2  # s: older module commands are stale
    max_output_rate: float = 200.0  # Hz per link: above the command rate, it only stops floods
    failsafe_repeat_period: float = 0.5  # s between repeated failsafe messages
    allow_arming: bool = False
    odometry_link: str = ''  # link whose estimate becomes the odometry ('' = the first)
    telemetry_limits: TelemetryLimits = field(default_factory=TelemetryLimits)


@dataclass(frozen=True)
class Feedback:
    """Output feedback of one link.

    Attributes:
        link: link name.
        kind: 'SERVO_OUTPUT_RAW' or 'ACTUATOR_OUTPUT_STATUS'.
        first_output: number of the first value (SERVO_OUTPUT_RAW: 16 port + 1; else 1).
        values: (K,) raw output values (us for SERVO_OUTPUT_RAW).
        actuators: {(module, actuator): thrust N or angle rad} for outputs of an ArduPilot
            link found in ``values`` (servo numbers are output numbers there).
    """

    link: str
    kind: str
    first_output: int
    values: tuple[float, ...]
    actuators: dict[tuple[int, int], float] = field(default_factory=dict)


@dataclass(frozen=True)
class StepResult:
    state: RigidBodyState | None
    feedback: list[Feedback]


@dataclass(frozen=True)
class LinkReport:
    """A diagnostic of one link: level OK/WARN/ERROR, a one-line message, key/values."""

    name: str
    level: int
    message: str
    values: list[tuple[str, str]]


@dataclass
class _Output:
    link: AutopilotLink
    backend: OutputBackend
    mode: OutputMode = OutputMode.IDLE
    pending: bool = False
    last_output: float = -np.inf
    last_failsafe: float = -np.inf
    failsafe_reason: str = ''
    failsafe_count: int = 0
    arm_requested: bool = False
    decoder: TelemetryDecoder = field(default_factory=TelemetryDecoder)
    rejected_telemetry: int = 0
    last_rejected_telemetry: float | None = None
    last_telemetry_error: str = ''


class MavlinkBridge:
    """Links, back-ends and the staleness/failsafe state machine (see the module docstring)."""

    def __init__(
        self,
        output_map: OutputMap,
        settings: BridgeSettings | None = None,
        link_settings: LinkSettings | None = None,
        now: float | None = None,
        transports: Mapping[str, Transport] | None = None,
    ) -> None:
        """``transports`` replace the URLs' sockets of the named links (tests, other I/O)."""
        start = time.monotonic() if now is None else now
        self.map = output_map
        self.settings = settings or BridgeSettings()
        if self.settings.command_timeout <= 0 or self.settings.max_output_rate <= 0:
            raise ValueError('command_timeout and max_output_rate must be > 0')
        link_settings = link_settings or LinkSettings()
        self.outputs: dict[str, _Output] = {}
        try:
            for spec in output_map.links:
                transport = (transports or {}).get(spec.name)
                link = AutopilotLink(spec, link_settings, start, transport=transport)
                decoder = TelemetryDecoder(self.settings.telemetry_limits)
                self.outputs[spec.name] = _Output(link, make_backend(spec), decoder=decoder)
        except Exception:
            self.close()
            raise
        odometry = self.settings.odometry_link or output_map.links[0].name
        if odometry not in self.outputs:
            raise ValueError(f'odometry_link {odometry!r} is not a link of the output map')
        self.odometry_link = odometry
        self.commands: NDArray[np.float64] | None = None
        self.last_command_time: float | None = None
        self.rejected_commands = 0
        self.last_command_error = ''
        self._closed = False

    def link(self, name: str) -> AutopilotLink:
        return self.outputs[name].link

    # ----- commands ---------------------------------------------------------------------
    def submit(self, commands: Any, now: float | None = None) -> bool:
        """Take new (N, 4) module commands; send them at once where the rate limit allows.

        Returns False (and counts it) for a wrong shape or non-finite values; the previous
        command then ages towards the failsafe.
        """
        now = time.monotonic() if now is None else now
        c = np.asarray(commands, dtype=float)
        if c.shape != (self.map.n_modules, len(ACTUATORS)) or not np.all(np.isfinite(c)):
            self.rejected_commands += 1
            self.last_command_error = (
                f'rejected module commands of shape {c.shape} (finite: {bool(np.all(np.isfinite(c)))})'
            )
            return False
        self.commands = c
        self.last_command_time = now
        for output in self.outputs.values():
            output.pending = True
            if output.link.state is LinkState.UP:
                self._update_output(output, now)
        return True

    def reject(self, reason: str) -> None:
        """Count a command message that never became an array (the node's conversion failed)."""
        self.rejected_commands += 1
        self.last_command_error = reason

    def _stale(self, now: float) -> bool:
        return self.last_command_time is None or now - self.last_command_time > self.settings.command_timeout

    def _update_output(self, output: _Output, now: float) -> None:
        link = output.link
        if self.last_command_time is None:
            return  # idle: no command ever, the autopilot's outputs are left alone
        stale = self._stale(now)
        if link.state is not LinkState.UP or stale:
            if output.mode is OutputMode.ACTIVE or (
                output.mode is OutputMode.IDLE and stale and link.state is LinkState.UP
            ):
                self._enter_failsafe(output, now, 'stale commands' if stale else f'link {link.state.value}')
            elif (
                output.mode is OutputMode.FAILSAFE
                and now - output.last_failsafe >= self.settings.failsafe_repeat_period - CLOCK_ROUNDING
            ):
                self._send_failsafe(output, now)
            return
        output.mode = OutputMode.ACTIVE
        if self.settings.allow_arming and not output.arm_requested:
            self._request_arm(output, now)
        if output.pending and now - output.last_output >= 1.0 / self.settings.max_output_rate - CLOCK_ROUNDING:
            self._send_command(output, now)

    def _send_command(self, output: _Output, now: float) -> None:
        if self.commands is None:
            return
        values = output.link.spec.pwm(self.commands)
        self._send(output, output.backend.command_messages(values), now)
        output.pending = False
        output.last_output = now

    def _send(self, output: _Output, messages: list[Any], now: float) -> None:
        for message in messages:
            key = None
            if output.backend.acknowledged:
                # DO_SET_SERVO: one per servo; DO_SET_ACTUATOR: one per actuator set.
                key = (message.command, int(message.param1) if message.command == mavlink2.MAV_CMD_DO_SET_SERVO else 0)
            output.link.send(message, now, ack_key=key)

    def _enter_failsafe(self, output: _Output, now: float, reason: str) -> None:
        output.mode = OutputMode.FAILSAFE
        output.failsafe_reason = reason
        output.failsafe_count += 1
        self._send_failsafe(output, now)

    def _send_failsafe(self, output: _Output, now: float) -> None:
        self._send(output, output.backend.failsafe_messages(), now)
        output.last_failsafe = now

    def _request_arm(self, output: _Output, now: float) -> None:
        spec = output.link.spec
        arm = mavlink2.MAVLink_command_long_message(
            spec.target_system,
            spec.target_component,
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
            0,
            1.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        )
        output.link.send(arm, now, ack_key=(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,))
        output.arm_requested = True

    # ----- the loop ---------------------------------------------------------------------
    def step(self, now: float | None = None) -> StepResult:
        """Receive, service every link, run the failsafe logic, send held outputs."""
        now = time.monotonic() if now is None else now
        state: RigidBodyState | None = None
        feedback: list[Feedback] = []
        for name, output in self.outputs.items():
            link = output.link
            for msg in link.poll(now):
                kind = msg.get_type()
                if kind in ('SERVO_OUTPUT_RAW', 'ACTUATOR_OUTPUT_STATUS'):
                    feedback.append(self._feedback(output, msg))
                    continue
                try:
                    decoded = output.decoder.decode(msg, now)
                except TelemetryError as exc:
                    output.rejected_telemetry += 1
                    output.last_rejected_telemetry = now
                    output.last_telemetry_error = f'{kind}: {exc}'
                    continue
                if decoded is not None and name == self.odometry_link:
                    state = decoded
            was_up = link.state is LinkState.UP
            link.service(now)
            if was_up and link.state is not LinkState.UP:
                output.arm_requested = False
            self._update_output(output, now)
        return StepResult(state=state, feedback=feedback)

    def _feedback(self, output: _Output, msg: Any) -> Feedback:
        spec = output.link.spec
        if msg.get_type() == 'SERVO_OUTPUT_RAW':
            values = tuple(float(getattr(msg, f'servo{k}_raw')) for k in range(1, 17))
            first = 16 * msg.port + 1
        else:
            # Outputs 1 .. highest active bit (inactive ones in between read as sent).
            values = tuple(float(v) for v in msg.actuator[: int(msg.active).bit_length()])
            first = 1
        actuators: dict[tuple[int, int], float] = {}
        if msg.get_type() == 'SERVO_OUTPUT_RAW' and spec.backend in (
            Backend.ARDUPILOT_RC_OVERRIDE,
            Backend.ARDUPILOT_SET_SERVO,
        ):
            for o in spec.outputs:
                index = o.channel - first
                if 0 <= index < len(values) and values[index] > 0:
                    actuators[(o.module, o.actuator)] = o.value(values[index])
        return Feedback(link=spec.name, kind=msg.get_type(), first_output=first, values=values, actuators=actuators)

    # ----- diagnostics ------------------------------------------------------------------
    def reports(self, now: float | None = None) -> list[LinkReport]:
        """One report per link and one for the command stream."""
        now = time.monotonic() if now is None else now
        reports = []
        for name, output in self.outputs.items():
            link = output.link
            rates = link.rates.update(now)
            if link.state is LinkState.CONNECTING:
                level, message = WARN, 'waiting for the autopilot heartbeat'
            elif link.state is LinkState.DOWN:
                level, message = ERROR, f'link down: {link.last_error}'
            elif output.mode is OutputMode.FAILSAFE:
                level, message = ERROR, f'failsafe ({link.spec.failsafe.value} outputs): {output.failsafe_reason}'
            elif anomalies := self._recent_anomalies(output, now):
                level, message = WARN, f'up, outputs {output.mode.value}; {anomalies}'
            else:
                level, message = OK, f'up, outputs {output.mode.value}'
            values = [
                ('state', link.state.value),
                ('outputs', output.mode.value),
                ('url', link.spec.url),
                ('backend', link.spec.backend.value),
                ('target', f'{link.spec.target_system}/{link.spec.target_component}'),
                ('autopilot armed', str(link.autopilot_armed)),
                ('failsafe entries', str(output.failsafe_count)),
                ('rejected telemetry', str(output.rejected_telemetry)),
                ('last rejected telemetry', output.last_telemetry_error or '-'),
                ('pending acks', str(len(link.acks.pending))),
                ('last error', link.last_error or '-'),
            ]
            values += [(key, str(value)) for key, value in vars(link.counters).items()]
            values += [(f'rate {kind} (Hz)', f'{rate:.1f}') for kind, rate in sorted(rates.items())]
            reports.append(LinkReport(name=f'mavlink link {name}', level=level, message=message, values=values))
        stale = self._stale(now)
        age = '-' if self.last_command_time is None else f'{now - self.last_command_time:.3f}'
        level = WARN if self.last_command_time is None else (ERROR if stale else OK)
        message = 'no module commands yet' if self.last_command_time is None else ('stale' if stale else 'fresh')
        reports.append(
            LinkReport(
                name='mavlink module_commands',
                level=level,
                message=message,
                values=[
                    ('age (s)', age),
                    ('rejected', str(self.rejected_commands)),
                    ('last error', self.last_command_error or '-'),
                ],
            )
        )
        return reports

    @staticmethod
    def _recent_anomalies(output: _Output, now: float) -> str:
        """'' or what made the link suspicious within :data:`ANOMALY_HOLD_S`."""
        recent = lambda t: t is not None and now - t <= ANOMALY_HOLD_S  # noqa: E731
        found = []
        if recent(output.last_rejected_telemetry):
            found.append(f'telemetry rejected ({output.last_telemetry_error})')
        if recent(output.link.last_impostor):
            found.append(f'{output.link.counters.impostor_messages} messages of an impostor ignored')
        return '; '.join(found)

    def shutdown(self, now: float | None = None) -> list[str]:
        """Send the failsafe on every link that was driven, then close all links.

        Returns the names of the links told. Safe to call twice (the second does nothing).
        """
        now = time.monotonic() if now is None else now
        told = []
        if not self._closed:
            for name, output in self.outputs.items():
                if output.mode is not OutputMode.IDLE:
                    self._send_failsafe(output, now)
                    told.append(name)
        self.close()
        return told

    def close(self) -> None:
        """Close the links without sending anything."""
        self._closed = True
        for output in self.outputs.values():
            output.link.close()
