"""The bridge's state machine on a fake clock and transport: idle, rate limit, rejection, failsafe."""

from __future__ import annotations

import numpy as np
import pytest
from harness import COMMAND_ROW, FakeTransport, expected_pwm, single_link_map
from pymavlink.dialects.v20 import common as mavlink2

from modular_vtol_allocator.mavlink.bridge import BridgeSettings, MavlinkBridge, OutputMode
from modular_vtol_allocator.mavlink.link import LinkSettings

AUTOPILOT = mavlink2.MAVLink(None, 1, 1)
COMMANDS = np.array([COMMAND_ROW])
NEUTRAL = [1100, 1500, 1500, 1500]


def make(**settings):
    transport = FakeTransport()
    bridge = MavlinkBridge(
        single_link_map('udpout:127.0.0.1:9', 'ardupilot_rc_override'),
        BridgeSettings(**settings),
        LinkSettings(link_timeout=3.0),
        now=0.0,
        transports={'fc': transport},
    )
    return bridge, transport


def heartbeat(transport, bridge, now):
    transport.inbox.append((mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3).pack(AUTOPILOT), 'ap'))
    bridge.step(now)


def overrides(transport):
    parser = mavlink2.MAVLink(None)
    found = [
        m for data in transport.sent for m in parser.parse_buffer(data) or [] if m.get_type() == 'RC_CHANNELS_OVERRIDE'
    ]
    return [[m.chan1_raw, m.chan2_raw, m.chan3_raw, m.chan4_raw] for m in found]


def test_nothing_is_sent_before_the_link_is_up_or_a_command_came():
    bridge, transport = make()
    bridge.submit(COMMANDS, now=0.0)  # link still connecting
    bridge.step(0.01)
    assert overrides(transport) == []
    bridge2, transport2 = make()
    heartbeat(transport2, bridge2, 0.0)
    for k in range(100):
        bridge2.step(k * 0.01)
    assert overrides(transport2) == [] and bridge2.outputs['fc'].mode is OutputMode.IDLE


def test_output_rate_is_limited_and_the_newest_command_wins():
    bridge, transport = make(max_output_rate=50.0, command_timeout=1.0)
    heartbeat(transport, bridge, 0.0)
    for k in range(500):  # 500 Hz for 1 s
        now = k * 0.002
        row = [6.0, 0.4 * k / 499, 0.0, 0.0]
        bridge.submit(np.array([row]), now=now)
        bridge.step(now)
    sent = overrides(transport)
    assert len(sent) == 50
    assert sent[-1][1] >= 1890  # within one 20 ms period of the last command's 1900 us


def test_bad_commands_are_rejected_and_counted():
    bridge, transport = make()
    heartbeat(transport, bridge, 0.0)
    assert bridge.submit(np.array([[np.nan, 0, 0, 0]]), now=0.0) is False
    assert bridge.submit(np.zeros((2, 4)), now=0.0) is False
    bridge.reject('wrong layout')
    assert bridge.rejected_commands == 3 and bridge.last_command_error == 'wrong layout'
    assert overrides(transport) == []


def test_failsafe_starts_at_the_timeout_and_repeats():
    bridge, transport = make(command_timeout=0.2, failsafe_repeat_period=0.5)
    heartbeat(transport, bridge, 0.0)
    bridge.submit(COMMANDS, now=0.0)
    bridge.step(0.19)
    assert overrides(transport) == [expected_pwm(COMMAND_ROW)]
    bridge.step(0.21)
    assert overrides(transport)[-1] == NEUTRAL and bridge.outputs['fc'].mode is OutputMode.FAILSAFE
    for k in range(1, 21):
        bridge.step(0.21 + k * 0.1)  # until 2.21 s
    assert overrides(transport)[1:] == [NEUTRAL] * 5  # at 0.21, 0.71, 1.21, 1.71, 2.21
    heartbeat(transport, bridge, 2.3)
    bridge.submit(COMMANDS, now=2.3)
    assert overrides(transport)[-1] == expected_pwm(COMMAND_ROW) and bridge.outputs['fc'].mode is OutputMode.ACTIVE


def test_invalid_settings():
    with pytest.raises(ValueError, match='command_timeout'):
        make(command_timeout=0.0)
    with pytest.raises(ValueError, match='odometry_link'):
        make(odometry_link='nope')
