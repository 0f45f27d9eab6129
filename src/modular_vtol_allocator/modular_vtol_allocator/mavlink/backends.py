"""The four output back-ends: (N, 4) module commands -> pymavlink messages for one link.

Each back-end turns the link's output values (us, from :class:`LinkSpec.pwm`) into the
messages its autopilot acts on, and builds the failsafe messages:

===============================  ==========================================================
``ardupilot_rc_override``        one RC_CHANNELS_OVERRIDE (#70); mapped channels carry PWM,
                                 others UINT16_MAX (unchanged). Release: 0 on channels 1-8,
                                 UINT16_MAX - 1 on 9-18. Outputs must be RC pass-through
                                 (SERVOn_FUNCTION = RCINn) and the sender's system id must be
                                 MAV_GCS_SYSID; ArduPilot drops overrides after
                                 RC_OVERRIDE_TIME (3 s default).
``ardupilot_set_servo``          one COMMAND_LONG MAV_CMD_DO_SET_SERVO (#183) per output:
                                 param1 servo number, param2 PWM (us).
``px4_set_actuator``             one COMMAND_LONG MAV_CMD_DO_SET_ACTUATOR (#187): param1-6
                                 "Peripheral via Actuator Set 1-6" in [-1, 1], NaN for
                                 outputs not on this link (unchanged), param7 = 0 (set index).
``px4_legacy_actuator_control``  one SET_ACTUATOR_CONTROL_TARGET (#139) for control group
                                 ``group``: controls[channel - 1] in [-1, 1]. PX4 >= 1.14
                                 ignores it.
===============================  ==========================================================

Example::

    backend = make_backend(spec)
    for message in backend.command_messages(spec.pwm(commands)):
        link.send(message, track_ack=backend.acknowledged)
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from modular_vtol_allocator.mavlink.output_map import Backend, FailsafeAction, LinkSpec

#: RC_CHANNELS_OVERRIDE field values (MAVLink common.xml).
RC_UNCHANGED = 65535  # UINT16_MAX: ignore this field (all channels)
RC_RELEASE_LOW = 0  # channels 1-8: hand back to the RC radio
RC_RELEASE_HIGH = 65534  # channels 9-18: UINT16_MAX - 1 hands back to the RC radio
RC_CHANNELS = 18
RC_LOW_CHANNELS = 8

#: PX4 DO_SET_ACTUATOR carries 6 actuator values; param7 selects the set (0: 1-6).
ACTUATOR_SET_SIZE = 6
#: SET_ACTUATOR_CONTROL_TARGET carries 8 controls per group.
LEGACY_CONTROLS = 8


def _pwm_field(pwm: float) -> int:
    return int(round(pwm))


class RcOverrideBackend:
    """ArduPilot, RC_CHANNELS_OVERRIDE on RC pass-through outputs."""

    acknowledged = False

    def __init__(self, spec: LinkSpec) -> None:
        self.spec = spec

    def _message(self, channel_values: dict[int, int]) -> mavlink2.MAVLink_message:
        fields = [channel_values.get(channel, RC_UNCHANGED) for channel in range(1, RC_CHANNELS + 1)]
        return mavlink2.MAVLink_rc_channels_override_message(
            self.spec.target_system, self.spec.target_component, *fields
        )

    def command_messages(self, pwm: NDArray[np.float64]) -> list[mavlink2.MAVLink_message]:
        return [self._message({o.channel: _pwm_field(v) for o, v in zip(self.spec.outputs, pwm, strict=False)})]

    def failsafe_messages(self) -> list[mavlink2.MAVLink_message]:
        if self.spec.failsafe is FailsafeAction.RELEASE:
            release = {
                o.channel: RC_RELEASE_LOW if o.channel <= RC_LOW_CHANNELS else RC_RELEASE_HIGH
                for o in self.spec.outputs
            }
            return [self._message(release)]
        return self.command_messages(self.spec.neutral_pwm())


class SetServoBackend:
    """ArduPilot, one MAV_CMD_DO_SET_SERVO per output (acknowledged)."""

    acknowledged = True

    def __init__(self, spec: LinkSpec) -> None:
        self.spec = spec

    def command_messages(self, pwm: NDArray[np.float64]) -> list[mavlink2.MAVLink_message]:
        return [
            mavlink2.MAVLink_command_long_message(
                self.spec.target_system,
                self.spec.target_component,
                mavlink2.MAV_CMD_DO_SET_SERVO,
                0,
                float(o.channel),
                float(_pwm_field(v)),
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            )
            for o, v in zip(self.spec.outputs, pwm, strict=False)
        ]

    def failsafe_messages(self) -> list[mavlink2.MAVLink_message]:
        return self.command_messages(self.spec.neutral_pwm())


class SetActuatorBackend:
    """PX4 >= 1.14, MAV_CMD_DO_SET_ACTUATOR on "Peripheral via Actuator Set 1-6" (acknowledged)."""

    acknowledged = True

    def __init__(self, spec: LinkSpec) -> None:
        self.spec = spec

    def command_messages(self, pwm: NDArray[np.float64]) -> list[mavlink2.MAVLink_message]:
        params = [math.nan] * ACTUATOR_SET_SIZE
        for o, v in zip(self.spec.outputs, pwm, strict=False):
            params[o.channel - 1] = o.normalised(v)
        return [
            mavlink2.MAVLink_command_long_message(
                self.spec.target_system,
                self.spec.target_component,
                mavlink2.MAV_CMD_DO_SET_ACTUATOR,
                0,
                *params,
                0.0,
            )
        ]

    def failsafe_messages(self) -> list[mavlink2.MAVLink_message]:
        return self.command_messages(self.spec.neutral_pwm())


class LegacyActuatorControlBackend:
    """PX4 < 1.14, SET_ACTUATOR_CONTROL_TARGET for one control group."""

    acknowledged = False

    def __init__(self, spec: LinkSpec) -> None:
        self.spec = spec

    def command_messages(self, pwm: NDArray[np.float64], time_usec: int = 0) -> list[mavlink2.MAVLink_message]:
        controls = [0.0] * LEGACY_CONTROLS
        for o, v in zip(self.spec.outputs, pwm, strict=False):
            controls[o.channel - 1] = o.normalised(v)
        return [
            mavlink2.MAVLink_set_actuator_control_target_message(
                time_usec, self.spec.group, self.spec.target_system, self.spec.target_component, controls
            )
        ]

    def failsafe_messages(self) -> list[mavlink2.MAVLink_message]:
        return self.command_messages(self.spec.neutral_pwm())


OutputBackend = RcOverrideBackend | SetServoBackend | SetActuatorBackend | LegacyActuatorControlBackend

_BACKENDS: dict[Backend, type[OutputBackend]] = {
    Backend.ARDUPILOT_RC_OVERRIDE: RcOverrideBackend,
    Backend.ARDUPILOT_SET_SERVO: SetServoBackend,
    Backend.PX4_SET_ACTUATOR: SetActuatorBackend,
    Backend.PX4_LEGACY_ACTUATOR_CONTROL: LegacyActuatorControlBackend,
}


def make_backend(spec: LinkSpec) -> OutputBackend:
    """The back-end object of a link."""
    return _BACKENDS[spec.backend](spec)
