"""What each back-end puts on the wire, checked field by field after a pack/parse round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest
from harness import COMMAND_ROW, expected_pwm, single_link_map
from pymavlink.dialects.v20 import common as mavlink2

from modular_vtol_allocator.mavlink.backends import RC_RELEASE_HIGH, RC_RELEASE_LOW, RC_UNCHANGED, make_backend

URL = 'udpout:127.0.0.1:9'


def wire(messages):
    """Pack with a MAVLink 2 sender (system 255, component 191) and parse back."""
    sender = mavlink2.MAVLink(None, 255, 191)
    parser = mavlink2.MAVLink(None)
    out = []
    for message in messages:
        out += parser.parse_buffer(message.pack(sender)) or []
    assert len(out) == len(messages)
    return out


def test_rc_override_sets_mapped_channels_and_leaves_others():
    spec = single_link_map(URL, 'ardupilot_rc_override', n_modules=3, target_system=7).links[0]
    backend = make_backend(spec)
    commands = np.array([COMMAND_ROW, [24.0, 0.0, 0.0, 0.0], [0.0, -0.4, 0.4, 0.0]])
    (msg,) = wire(backend.command_messages(spec.pwm(commands)))
    channels = [getattr(msg, f'chan{k}_raw') for k in range(1, 19)]
    assert msg.target_system == 7 and msg.get_srcSystem() == 255
    assert channels[:4] == expected_pwm(COMMAND_ROW)
    assert channels[4:12] == [1900, 1500, 1500, 1500, 1100, 1100, 1900, 1500]
    assert channels[12:] == [RC_UNCHANGED] * 6


def test_rc_override_release_uses_0_low_and_65534_high():
    spec = single_link_map(URL, 'ardupilot_rc_override', n_modules=3, failsafe='release').links[0]
    (msg,) = wire(make_backend(spec).failsafe_messages())
    channels = [getattr(msg, f'chan{k}_raw') for k in range(1, 19)]
    assert channels[:8] == [RC_RELEASE_LOW] * 8
    assert channels[8:12] == [RC_RELEASE_HIGH] * 4
    assert channels[12:] == [RC_UNCHANGED] * 6


def test_rc_override_neutral_failsafe():
    spec = single_link_map(URL, 'ardupilot_rc_override').links[0]
    (msg,) = wire(make_backend(spec).failsafe_messages())
    assert [msg.chan1_raw, msg.chan2_raw, msg.chan3_raw, msg.chan4_raw] == [1100, 1500, 1500, 1500]


def test_set_servo_sends_one_command_per_output():
    spec = single_link_map(URL, 'ardupilot_set_servo').links[0]
    messages = wire(make_backend(spec).command_messages(spec.pwm(np.array([COMMAND_ROW]))))
    assert [m.command for m in messages] == [mavlink2.MAV_CMD_DO_SET_SERVO] * 4
    assert [(m.param1, m.param2) for m in messages] == list(
        zip([1.0, 2.0, 3.0, 4.0], map(float, expected_pwm(COMMAND_ROW)), strict=False)
    )


def test_px4_set_actuator_normalises_and_leaves_unused_nan():
    spec = single_link_map(URL, 'px4_set_actuator').links[0]
    (msg,) = wire(make_backend(spec).command_messages(spec.pwm(np.array([COMMAND_ROW]))))
    assert msg.command == mavlink2.MAV_CMD_DO_SET_ACTUATOR and msg.param7 == 0.0
    # thrust u = 0.5 -> 0; vanes 0.2/-0.1/0.05 rad -> 1700/1400/1550 us over [1000, 2000] -> 0.4/-0.2/0.1
    assert [msg.param1, msg.param2, msg.param3, msg.param4] == pytest.approx([0.0, 0.4, -0.2, 0.1], abs=1e-6)
    assert math.isnan(msg.param5) and math.isnan(msg.param6)
    (neutral,) = wire(make_backend(spec).failsafe_messages())
    assert [neutral.param1, neutral.param2] == pytest.approx([-1.0, 0.0])


def test_px4_legacy_actuator_control_uses_the_group():
    spec = single_link_map(URL, 'px4_legacy_actuator_control', group=3).links[0]
    (msg,) = wire(make_backend(spec).command_messages(spec.pwm(np.array([COMMAND_ROW]))))
    assert msg.get_type() == 'SET_ACTUATOR_CONTROL_TARGET' and msg.group_mlx == 3
    assert list(msg.controls) == pytest.approx([0.0, 0.4, -0.2, 0.1, 0.0, 0.0, 0.0, 0.0], abs=1e-6)
