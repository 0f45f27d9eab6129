"""The bridge against emulated ArduPilot and PX4 autopilots over 127.0.0.1 UDP."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from harness import (
    COMMAND_ROW,
    FAST_LINK,
    REPO,
    drive,
    drive_observed,
    expected_pwm,
    first_change,
    is_release,
    make_bridge,
    single_link_map,
    wait_for,
)
from pymavlink.dialects.v20 import common as mavlink2

from modular_vtol_allocator.mavlink.bridge import ERROR, OK, OutputMode
from modular_vtol_allocator.mavlink.link import DEFAULT_TELEMETRY_RATES, LinkSettings, LinkState
from modular_vtol_allocator.mavlink.output_map import load_output_map
from modular_vtol_allocator.mavlink.telemetry import rotation_from_wxyz

#: Generous slack on top of a configured timeout (s): scheduling on 2 shared cores.
SLACK = 1.0
#: Extra time allowed for a wait on a loaded machine (s): only a deadline, never asserted.
PROCESS_SLACK = 10.0
COMMANDS = np.array([COMMAND_ROW])


def test_ardupilot_rc_override_drives_all_twelve_channels(emulators):
    emulator = emulators(heartbeat_rate=20.0)
    output_map = load_output_map(REPO / 'config/mavlink/planar3_ardupilot.yaml', 3)
    output_map = output_map.with_urls({'fc': f'udpout:127.0.0.1:{emulator.port}'})
    bridge = make_bridge(output_map)
    commands = np.array([COMMAND_ROW, [24.0, 0.4, 0.1, 0.0], [0.0, 0.0, 0.0, -0.4]])
    try:
        drive(bridge, 3.0, commands, until=lambda: len(emulator.rc_outputs()) == 12)
        outputs = emulator.rc_outputs()
    finally:
        bridge.close()
    # module 1 vane_y is mirrored in the example map: 0.1 rad -> 1400 us.
    assert [outputs[ch] for ch in range(1, 13)] == expected_pwm(COMMAND_ROW) + [
        1900,
        1900,
        1400,
        1500,
        1100,
        1500,
        1500,
        1100,
    ]
    assert emulator.counters.override_wrong_sysid == 0


def test_ardupilot_ignores_overrides_from_another_system_id(emulators):
    emulator = emulators(heartbeat_rate=20.0)
    bridge = make_bridge(
        single_link_map(f'udpout:127.0.0.1:{emulator.port}', 'ardupilot_rc_override'),
        link=LinkSettings(source_system=42, heartbeat_period=0.05, link_timeout=0.5),
    )
    try:
        drive(bridge, 3.0, COMMANDS, until=lambda: emulator.counters.override_wrong_sysid >= 20)
    finally:
        bridge.close()
    assert emulator.counters.override_wrong_sysid >= 20
    assert emulator.rc_outputs() == {}


def test_ardupilot_set_servo_is_acknowledged(emulators):
    emulator = emulators(heartbeat_rate=20.0)
    bridge = make_bridge(
        single_link_map(f'udpout:127.0.0.1:{emulator.port}', 'ardupilot_set_servo'), max_output_rate=20.0
    )
    try:
        drive(bridge, 3.0, COMMANDS, until=lambda: bridge.link('fc').counters.acks_accepted >= 20)
        counters = bridge.link('fc').counters
    finally:
        bridge.close()
    assert [emulator.servos[k] for k in range(1, 5)] == expected_pwm(COMMAND_ROW)
    assert counters.acks_accepted >= 20 and counters.acks_rejected == 0


def test_px4_set_actuator_retries_dropped_acks(emulators):
    emulator = emulators(firmware='px4', version=(1, 15), heartbeat_rate=20.0, drop_acks=2)
    # One command at start, then only the retries run: the rate limit holds later ones back.
    slow_acks = LinkSettings(heartbeat_period=0.05, link_timeout=2.0, ack_timeout=0.3, max_retries=3)
    bridge = make_bridge(
        single_link_map(f'udpout:127.0.0.1:{emulator.port}', 'px4_set_actuator'),
        link=slow_acks,
        max_output_rate=0.1,
        command_timeout=30.0,
    )
    link = bridge.link('fc')
    try:
        drive(bridge, 2.0, until=lambda: link.state is LinkState.UP)
        bridge.submit(COMMANDS)
        drive(bridge, 3.0, until=lambda: link.counters.acks_accepted >= 1 + 6)  # + 6 interval requests
    finally:
        bridge.close()
    assert emulator.counters.acks_dropped == 2
    assert link.counters.retries == 2
    sends = [params for _, command, params in emulator.command_log if command == 187]
    assert len(sends) == 3 and emulator.counters.set_actuator == 3
    assert emulator.actuators[:4] == pytest.approx([0.0, 0.4, -0.2, 0.1], abs=1e-6)
    assert all(math.isnan(v) for v in emulator.actuators[4:])


@pytest.mark.parametrize(('version', 'accepted'), [((1, 13), True), ((1, 14), False)])
def test_px4_legacy_actuator_control_only_before_1_14(emulators, version, accepted):
    emulator = emulators(firmware='px4', version=version, heartbeat_rate=20.0)
    bridge = make_bridge(single_link_map(f'udpout:127.0.0.1:{emulator.port}', 'px4_legacy_actuator_control', group=2))
    counters = emulator.counters
    try:
        drive(bridge, 3.0, COMMANDS, until=lambda: counters.legacy_accepted + counters.legacy_ignored >= 10)
    finally:
        bridge.close()
    assert (counters.legacy_accepted >= 10) is accepted and (counters.legacy_ignored >= 10) is not accepted
    if accepted:
        assert emulator.legacy_controls[2][:4] == pytest.approx([0.0, 0.4, -0.2, 0.1], abs=1e-6)


@pytest.mark.parametrize('failsafe', ['neutral', 'release'])
def test_stale_commands_reach_the_failsafe_within_the_timeout(emulators, failsafe):
    emulator = emulators(heartbeat_rate=20.0)
    timeout = 0.3
    bridge = make_bridge(
        single_link_map(f'udpout:127.0.0.1:{emulator.port}', 'ardupilot_rc_override', failsafe=failsafe),
        command_timeout=timeout,
    )
    expected = {} if failsafe == 'release' else {1: 1100, 2: 1500, 3: 1500, 4: 1500}
    try:
        drive(
            bridge, 3.0, COMMANDS, until=lambda: emulator.rc_outputs() == dict(enumerate(expected_pwm(COMMAND_ROW), 1))
        )
        drive(bridge, 0.2, COMMANDS)
        last_command = bridge.last_command_time
        observed = drive_observed(
            bridge,
            timeout + 2 * SLACK + PROCESS_SLACK,
            lambda: bridge.outputs['fc'].mode,
            until=lambda: bridge.outputs['fc'].mode is OutputMode.FAILSAFE and emulator.rc_outputs() == expected,
        )
        reports = {r.name: r for r in bridge.reports()}
    finally:
        bridge.close()
    assert emulator.rc_outputs() == expected
    # The failsafe came on the bridge's first clock reading past the timeout, not before.
    before, at = first_change(observed, OutputMode.FAILSAFE)
    assert at - last_command > timeout
    assert before is None or before - last_command <= timeout
    link_report = reports['mavlink link fc']
    assert link_report.level == ERROR and 'stale commands' in link_report.message
    assert reports['mavlink module_commands'].level == ERROR
    assert bridge.outputs['fc'].mode is OutputMode.FAILSAFE


def test_fresh_commands_leave_the_failsafe(emulators):
    emulator = emulators(heartbeat_rate=20.0)
    bridge = make_bridge(
        single_link_map(f'udpout:127.0.0.1:{emulator.port}', 'ardupilot_rc_override'), command_timeout=0.2
    )
    try:
        drive(bridge, 3.0, COMMANDS, until=lambda: bool(emulator.rc_outputs()))
        drive(bridge, 1.0, until=lambda: bridge.outputs['fc'].mode is OutputMode.FAILSAFE)
        drive(bridge, 2.0, COMMANDS, until=lambda: emulator.rc_outputs().get(1) == expected_pwm(COMMAND_ROW)[0])
        mode = bridge.outputs['fc'].mode
    finally:
        bridge.close()
    assert mode is OutputMode.ACTIVE and emulator.rc_outputs()[1] == 1500


def test_link_loss_reaches_the_failsafe_within_the_link_timeout(emulators):
    emulator = emulators(heartbeat_rate=20.0)
    bridge = make_bridge(
        single_link_map(f'udpout:127.0.0.1:{emulator.port}', 'ardupilot_rc_override'), command_timeout=5.0
    )
    output = bridge.outputs['fc']
    try:
        drive(bridge, 3.0, COMMANDS, until=lambda: bool(emulator.rc_outputs()))
        with emulator.lock:
            emulator.silent = True  # the autopilot stops talking (cable, radio, crash)
        observed = drive_observed(
            bridge,
            FAST_LINK.link_timeout + 2 * SLACK + PROCESS_SLACK,
            lambda: output.mode,
            COMMANDS,
            until=lambda: output.mode is OutputMode.FAILSAFE,
        )
        last_heartbeat = bridge.link('fc').last_heartbeat
        report = {r.name: r for r in bridge.reports()}['mavlink link fc']
        with emulator.lock:
            emulator.silent = False
        drive(bridge, 2.0, COMMANDS, until=lambda: output.mode is OutputMode.ACTIVE)
        recovered = output.mode
    finally:
        bridge.close()
    # Down on the bridge's first clock reading past the link timeout since the last
    # heartbeat heard, not before.
    before, at = first_change(observed, OutputMode.FAILSAFE)
    assert at - last_heartbeat > FAST_LINK.link_timeout
    assert before is None or before - last_heartbeat <= FAST_LINK.link_timeout
    assert report.level == ERROR and 'link down' in report.message
    assert recovered is OutputMode.ACTIVE


def test_autopilot_drops_overrides_after_rc_override_time_when_the_bridge_dies(emulators):
    emulator = emulators(heartbeat_rate=20.0, rc_override_time=0.5)
    bridge = make_bridge(single_link_map(f'udpout:127.0.0.1:{emulator.port}', 'ardupilot_rc_override'))
    drive(bridge, 3.0, COMMANDS, until=lambda: bool(emulator.rc_outputs()))
    bridge.close()  # no failsafe message at all: the autopilot's own timeout must act
    assert emulator.rc_outputs() != {}
    assert wait_for(lambda: emulator.rc_outputs() == {}, 0.5 + SLACK + PROCESS_SLACK)
    with emulator.lock:
        last_set = max(t for _, t in emulator.overrides.values())
        releases = [values for _, values in emulator.override_log if is_release(values, 4)]
    assert releases == []  # dropped by the autopilot's timeout, not released by the bridge
    # ... and exactly rc_override_time after the last override, on the emulator's clock.
    assert emulator.rc_outputs(now=last_set + 0.5 - 1e-3) != {}
    assert emulator.rc_outputs(now=last_set + 0.5 + 1e-3) == {}


@pytest.mark.parametrize('allow', [False, True])
def test_arming_only_when_allowed(emulators, allow):
    emulator = emulators(heartbeat_rate=20.0)
    bridge = make_bridge(
        single_link_map(f'udpout:127.0.0.1:{emulator.port}', 'ardupilot_rc_override'), allow_arming=allow
    )
    try:
        drive(bridge, 1.5, COMMANDS, until=lambda: bridge.link('fc').autopilot_armed)
        armed = bridge.link('fc').autopilot_armed
    finally:
        bridge.close()
    assert emulator.counters.arm_requests == (1 if allow else 0)
    assert armed is allow


@pytest.mark.parametrize('firmware', ['ardupilot', 'px4'])
def test_telemetry_becomes_the_emulated_state(emulators, firmware):
    emulator = emulators(firmware=firmware, version=(1, 15), heartbeat_rate=20.0)
    backend = 'ardupilot_rc_override' if firmware == 'ardupilot' else 'px4_set_actuator'
    bridge = make_bridge(single_link_map(f'udpout:127.0.0.1:{emulator.port}', backend))
    states = []
    try:
        start = time.monotonic()
        while time.monotonic() - start < 3.0 and len(states) < 20:
            result = bridge.step()
            if result.state is not None:
                states.append(result.state)
            time.sleep(0.005)
        report = {r.name: r for r in bridge.reports()}['mavlink link fc']
    finally:
        bridge.close()
    t = emulator.telemetry
    asked = {getattr(mavlink2, f'MAVLINK_MSG_ID_{name}') for name in DEFAULT_TELEMETRY_RATES}
    assert len(states) >= 20 and set(emulator.intervals) == asked
    state = states[-1]
    np.testing.assert_allclose(state.position, t.position, atol=1e-6)
    np.testing.assert_allclose(state.velocity, t.velocity, atol=1e-5)
    np.testing.assert_allclose(state.rotation, rotation_from_wxyz(t.quaternion), atol=1e-6)
    np.testing.assert_allclose(state.angular_velocity, t.rates, atol=1e-6)
    assert report.level == OK
    rates = {k: float(v) for k, v in report.values if k.startswith('rate ')}
    assert rates['rate HEARTBEAT (Hz)'] > 5.0


def test_servo_output_feedback_maps_back_to_actuator_values(emulators):
    emulator = emulators(heartbeat_rate=20.0)
    bridge = make_bridge(single_link_map(f'udpout:127.0.0.1:{emulator.port}', 'ardupilot_rc_override'))
    feedback = []
    try:
        start = time.monotonic()
        while time.monotonic() - start < 3.0 and not any(len(f.actuators) == 4 for f in feedback):
            bridge.submit(COMMANDS)
            feedback += bridge.step().feedback
            time.sleep(0.005)
    finally:
        bridge.close()
    last = [f for f in feedback if len(f.actuators) == 4][-1]
    assert last.kind == 'SERVO_OUTPUT_RAW' and last.first_output == 1
    values = [last.actuators[(0, k)] for k in range(4)]
    assert values == pytest.approx(COMMAND_ROW, abs=2e-3)  # 1 us of rounding ~ 1e-3 rad


def test_px4_board_per_module(emulators):
    boards = [emulators(firmware='px4', version=(1, 15), system_id=k + 1, heartbeat_rate=20.0) for k in range(3)]
    output_map = load_output_map(REPO / 'config/mavlink/planar3_px4.yaml', 3)
    output_map = output_map.with_urls({f'module{k}': f'udpout:127.0.0.1:{b.port}' for k, b in enumerate(boards)})
    bridge = make_bridge(output_map)
    commands = np.array([[6.0, 0.0, 0.0, 0.0], [6.0, 0.2, 0.0, 0.0], [6.0, 0.0, 0.0, -0.2]])
    try:
        drive(bridge, 3.0, commands, until=lambda: all(b.counters.set_actuator >= 5 for b in boards))
    finally:
        bridge.close()
    assert [b.actuators[:4] for b in boards] == [
        pytest.approx([0.0, 0.0, 0.0, 0.0]),
        pytest.approx([0.0, 0.4, 0.0, 0.0]),
        pytest.approx([0.0, 0.0, 0.0, -0.4]),
    ]
