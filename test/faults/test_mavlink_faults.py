"""The MAVLink side under faults: strangers, bad telemetry, bad requests, stale input, stops.

Bridge: a spoofer with the autopilot's system id on another 127.0.0.1 port is never
answered nor heard; implausible or non-finite telemetry never becomes odometry; the
failsafe reaches the autopilot on stale commands, link loss, SIGINT and SIGTERM.
Simulated vehicle (``mavlink_vehicle``): bad SET_MESSAGE_INTERVAL requests are DENIED
and change no rate, REQUEST_MESSAGE floods are answered within the budget, streams stop
on stale odom, ARMED follows accepted arm commands only, a second ground station is
ignored. Everything on 127.0.0.1; the ROS tests run through scripts/netns-run.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'mavlink'))  # the emulator and harness
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from autopilot_emulator import AutopilotEmulator, TelemetryState  # noqa: E402
from harness import (  # noqa: E402
    COMMAND_ROW,
    FAST_LINK,
    REPO,
    STATE,
    Client,
    GraphProbe,
    drive,
    drive_observed,
    expected_pwm,
    first_change,
    first_release_after,
    is_release,
    make_bridge,
    single_link_data,
    single_link_map,
    started_emulators,
    wait_for,
)
from node_testing import started  # noqa: E402

from modular_vtol_allocator.mavlink.bridge import ERROR, WARN, MavlinkBridge, OutputMode  # noqa: E402
from modular_vtol_model.model import frames  # noqa: E402
from modular_vtol_sim.plant.mavlink_vehicle import (  # noqa: E402
    MIN_MESSAGE_INTERVAL_US,
    STATE_MESSAGES,
    VehicleEndpoint,
)
from modular_vtol_sim.ros.graph import find_executable  # noqa: E402

#: Slack on top of a configured timeout (s): scheduling on 2 shared, loaded cores.
SLACK = 1.0
COMMANDS = np.array([COMMAND_ROW])
#: The spoofed state of the reproduction: 1.1 km away (NED, m).
ABSURD = TelemetryState(position=(1000.0, -500.0, -20.0))
#: How long a spoofer talks while the bridge flies its autopilot (s).
SPOOF_SECONDS = 1.5
#: State stream rate of the simulated vehicle in these tests (Hz) and a measuring window (s).
RATE = 50.0
WINDOW = 1.0


@pytest.fixture
def emulators():
    """Factory of started autopilot emulators, all stopped at the end of the test."""
    with started_emulators() as make:
        yield make


def stream_unasked(emulator: AutopilotEmulator, rate: float = 100.0) -> None:
    """Make ``emulator`` stream its state unasked, as a spoofer would (no SET_MESSAGE_INTERVAL)."""
    with emulator.lock:
        for message_id in (
            mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
            mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
            mavlink2.MAVLINK_MSG_ID_ODOMETRY,
        ):
            emulator.intervals[message_id] = 1.0 / rate


def link_report(bridge: MavlinkBridge) -> Any:
    return {r.name: r for r in bridge.reports()}['mavlink link fc']


# ----- the bridge: its autopilot only ---------------------------------------------------------
def test_spoofer_on_another_port_is_never_answered_nor_heard(emulators):
    bridge = make_bridge(single_link_map('udpin:127.0.0.1:0', 'ardupilot_rc_override'))
    link, output = bridge.link('fc'), bridge.outputs['fc']
    autopilot = emulators(heartbeat_rate=20.0, connect_to=link.local_address[1])
    states = []
    try:
        drive(bridge, 5.0, COMMANDS, until=lambda: bool(autopilot.rc_outputs()))  # locked onto the autopilot
        spoofer = emulators(heartbeat_rate=20.0, connect_to=link.local_address[1], telemetry=ABSURD)
        stream_unasked(spoofer)
        deadline = time.monotonic() + SPOOF_SECONDS
        while time.monotonic() < deadline:
            bridge.submit(COMMANDS)
            if (state := bridge.step().state) is not None:
                states.append(state)
            time.sleep(0.005)
        report = link_report(bridge)
    finally:
        bridge.close()
    assert spoofer.counters.received == 0 and spoofer.counters.overrides == 0  # not one byte went to it
    assert autopilot.rc_outputs() == dict(enumerate(expected_pwm(COMMAND_ROW), 1))
    assert states and all(np.allclose(s.position, autopilot.telemetry.position) for s in states)
    # It spoke (heartbeats at 20 Hz, state at 3 x 100 Hz) and every message was dropped
    # before decoding: its absurd position would otherwise count as rejected telemetry.
    assert link.counters.impostor_messages >= 20 and link.counters.foreign_senders == 1
    assert output.rejected_telemetry == 0
    assert report.level == WARN and 'impostor' in report.message


def test_link_loss_sends_the_failsafe_although_a_spoofer_keeps_talking(emulators):
    bridge = make_bridge(
        single_link_map('udpin:127.0.0.1:0', 'ardupilot_rc_override', failsafe='release'), command_timeout=30.0
    )
    link = bridge.link('fc')
    autopilot = emulators(heartbeat_rate=20.0, connect_to=link.local_address[1], rc_override_time=30.0)
    try:
        drive(bridge, 5.0, COMMANDS, until=lambda: bool(autopilot.rc_outputs()))
        spoofer = emulators(heartbeat_rate=20.0, connect_to=link.local_address[1])
        with autopilot.lock:
            autopilot.silent = True  # the autopilot stops talking; its impostor does not
        lost = time.monotonic()
        observed = drive_observed(
            bridge,
            FAST_LINK.link_timeout + 2 * SLACK,
            lambda: bridge.outputs['fc'].mode,
            COMMANDS,
            until=lambda: autopilot.rc_outputs() == {},
        )
        released = first_release_after(autopilot, lost, 4)
        report = link_report(bridge)
    finally:
        bridge.close()
    assert released is not None, 'no failsafe reached the autopilot'
    assert released - link.last_heartbeat > FAST_LINK.link_timeout  # the spoofer's heartbeats kept nothing up
    # Down on the bridge's first clock reading past the link timeout since the autopilot's
    # last heartbeat, not before.
    before, at = first_change(observed, OutputMode.FAILSAFE)
    assert at - link.last_heartbeat > FAST_LINK.link_timeout
    assert before is None or before - link.last_heartbeat <= FAST_LINK.link_timeout
    assert spoofer.counters.received == 0
    assert report.level == ERROR and 'link down' in report.message


def test_stale_commands_send_the_failsafe(emulators):
    timeout = 0.3
    autopilot = emulators(heartbeat_rate=20.0, rc_override_time=30.0)
    bridge = make_bridge(
        single_link_map(f'udpout:127.0.0.1:{autopilot.port}', 'ardupilot_rc_override', failsafe='release'),
        command_timeout=timeout,
    )
    try:
        drive(
            bridge, 5.0, COMMANDS, until=lambda: autopilot.rc_outputs() == dict(enumerate(expected_pwm(COMMAND_ROW), 1))
        )
        last_command = time.monotonic()
        bridge.submit(COMMANDS, last_command)
        observed = drive_observed(
            bridge, timeout + 2 * SLACK, lambda: bridge.outputs['fc'].mode, until=lambda: autopilot.rc_outputs() == {}
        )
        released = first_release_after(autopilot, last_command, 4)
    finally:
        bridge.close()
    assert released is not None, 'no failsafe reached the autopilot'
    assert released - last_command > timeout
    # The failsafe came on the bridge's first clock reading past the timeout, not before.
    before, at = first_change(observed, OutputMode.FAILSAFE)
    assert at - last_command > timeout
    assert before is None or before - last_command <= timeout


# ----- the bridge: plausible telemetry only ---------------------------------------------------
@pytest.mark.parametrize(
    'telemetry',
    [
        TelemetryState(position=(math.nan, 0.0, -1.0)),
        TelemetryState(position=(1000.0, -500.0, -20.0)),  # 1118 m > max_position 1000 m
        TelemetryState(velocity=(60.0, 0.0, 0.0)),  # > max_speed 50 m/s
        TelemetryState(rates=(0.0, 0.0, 40.0)),  # > max_angular_rate 35 rad/s
        TelemetryState(quaternion=(0.5, 0.5, 0.5, 0.0)),  # norm 0.87
        TelemetryState(quaternion=(math.inf, 0.0, 0.0, 0.0)),
    ],
    ids=['nan-position', 'far-away', 'too-fast', 'spinning', 'non-unit-quaternion', 'inf-quaternion'],
)
def test_implausible_telemetry_of_the_autopilot_is_never_a_state(emulators, telemetry):
    autopilot = emulators(firmware='px4', version=(1, 15), heartbeat_rate=20.0, telemetry=telemetry)
    bridge = make_bridge(single_link_map(f'udpout:127.0.0.1:{autopilot.port}', 'px4_set_actuator'))
    output = bridge.outputs['fc']
    states = []
    try:
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and output.rejected_telemetry < 20:
            if (state := bridge.step().state) is not None:
                states.append(state)
            time.sleep(0.005)
        report = link_report(bridge)
    finally:
        bridge.close()
    assert output.rejected_telemetry >= 20 and states == []
    assert report.level == WARN and 'telemetry rejected' in report.message


@pytest.mark.ros
def test_bridge_node_never_publishes_a_spoofers_odometry(ros_context, emulators, tmp_path):
    import yaml
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_allocator.ros.mavlink_bridge_node import MavlinkBridgeNode

    map_file = tmp_path / 'map.yaml'
    map_file.write_text(yaml.safe_dump(single_link_data('udpin:127.0.0.1:0', 'ardupilot_rc_override')))
    node = started(
        MavlinkBridgeNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('output_map_file', value=str(map_file)),
                Parameter('heartbeat_period', value=0.05),
                Parameter('link_timeout', value=0.5),
                Parameter('diagnostics_period', value=0.1),
            ],
        )
    )
    port = node.bridge.link('fc').local_address[1]
    autopilot = emulators(heartbeat_rate=20.0, connect_to=port)
    probe = GraphProbe(ros_context)
    probe.executor.add_node(node)
    message = rm.module_commands_to_msg(COMMANDS)
    status_name = 'mavlink_bridge: mavlink link fc'
    publish = lambda: probe.commands.publish(message)  # noqa: E731
    try:
        probe.spin(15.0, publish, until=lambda: bool(autopilot.rc_outputs() and probe.odom))
        spoofer = emulators(heartbeat_rate=20.0, connect_to=port, telemetry=ABSURD)
        stream_unasked(spoofer)
        probe.spin(SPOOF_SECONDS, publish)
        probe.spin(2.0, publish, until=lambda: getattr(probe.status.get(status_name), 'level', None) == b'\x01')
        status = probe.status[status_name]
    finally:
        probe.executor.shutdown()
        node.destroy_node()
        probe.node.destroy_node()
    expected = frames.ned_to_enu(autopilot.telemetry.position)
    positions = [(m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z) for m in probe.odom]
    assert positions and all(np.allclose(p, expected, atol=1e-5) for p in positions)
    values = {kv.key: kv.value for kv in status.values}
    assert int(values['foreign_messages']) > 0 and int(values['impostor_messages']) > 0
    assert status.level == b'\x01' and 'impostor' in status.message
    assert spoofer.counters.received == 0 and spoofer.counters.overrides == 0


# ----- the bridge: failsafe on a clean stop ---------------------------------------------------
@pytest.mark.ros
@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_bridge_sends_its_failsafe_when_stopped(ros_context, emulators, tmp_path, signum):
    """The shipped parameter file under ``-r __ns:=/vtol``: the bridge starts, drives all 12
    outputs of the planar3 map, and releases them after the signal, before it exits."""
    from modular_vtol_allocator.ros import messages as rm

    autopilot = emulators(heartbeat_rate=20.0, rc_override_time=30.0)  # far longer than the test
    command = [
        str(find_executable('modular_vtol_allocator', 'mavlink_bridge')),
        '--ros-args',
        '-p',
        'autostart:=true',
        '-r',
        '__ns:=/vtol',
        '--params-file',
        str(REPO / 'config/params/mavlink_bridge.yaml'),
        '-p',
        f"link_urls:=['fc=udpout:127.0.0.1:{autopilot.port}']",
    ]
    log = open(tmp_path / 'bridge.log', 'w', encoding='utf-8')  # noqa: SIM115
    process = subprocess.Popen(command, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    probe = GraphProbe(ros_context, namespace='/vtol')
    message = rm.module_commands_to_msg(np.array([COMMAND_ROW] * 3))
    try:
        driven = wait_for(lambda: len(autopilot.rc_outputs()) == 12, 30.0, lambda: probe.commands.publish(message))
        signalled = time.monotonic()
        process.send_signal(signum)
        wait_for(lambda: process.poll() is not None, 20.0, lambda: probe.commands.publish(message))
        wait_for(lambda: autopilot.rc_outputs() == {}, 2.0)  # the emulator may still be reading
        released = first_release_after(autopilot, signalled, 12)
    finally:
        if process.poll() is None:
            process.kill()
        process.wait()
        log.close()
        probe.executor.shutdown()
        probe.node.destroy_node()
    output = (tmp_path / 'bridge.log').read_text(encoding='utf-8')
    assert driven, f'the bridge never drove the outputs:\n{output}'
    assert process.returncode == 0, output
    assert released is not None, f'no failsafe after {signum!r}:\n{output}'
    assert autopilot.rc_outputs() == {}  # released, not held for RC_OVERRIDE_TIME
    with autopilot.lock:
        assert is_release(autopilot.override_log[-1][1], 12)  # and nothing after the release


# ----- the simulated vehicle ------------------------------------------------------------------
def send_command(client: Client, command: int, *params: float) -> None:
    """A COMMAND_LONG to system 1, component 1 (the vehicle), params padded to 7."""
    padded = list(params) + [0.0] * (7 - len(params))
    client.mav.send(mavlink2.MAVLink_command_long_message(1, 1, command, 0, *padded))


def acks(client: Client, command: int) -> list[int]:
    return [m.result for m in client.messages if m.get_type() == 'COMMAND_ACK' and m.command == command]


def serve(
    endpoint: VehicleEndpoint,
    clients: Iterable[Client],
    seconds: float,
    state: Any = STATE,
    until: Callable[[], bool] | None = None,
) -> None:
    """Service ``endpoint`` for ``seconds`` (fed ``state`` unless None), reading every client."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if state is not None:
            endpoint.update_state(state)
        endpoint.service()
        for client in clients:
            client.drain()
        if until is not None and until():
            return
        time.sleep(0.001)


def ask_and_measure(endpoint: VehicleEndpoint, client: Client, interval_us: float) -> tuple[list[int], int]:
    """Ask for ``interval_us`` on ATTITUDE_QUATERNION; (ACK results, messages in the next :data:`WINDOW`)."""
    send_command(
        client, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, interval_us
    )
    serve(endpoint, [client], 2.0, until=lambda: bool(acks(client, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL)))
    results = acks(client, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL)
    client.messages.clear()
    serve(endpoint, [client], WINDOW)
    return results, client.kinds().get('ATTITUDE_QUATERNION', 0)


def rate_bounds(rate: float) -> tuple[float, float]:
    """Message counts a stream of ``rate`` Hz may show in :data:`WINDOW`: a loaded machine
    delays sends (never more than one per period: the schedule never bursts)."""
    return 0.5 * rate * WINDOW, 1.1 * rate * WINDOW + 1


def interval_outcome(interval_us: float) -> tuple[list[int], int]:
    """A fresh endpoint streaming at :data:`RATE`, asked for ``interval_us``: the acks
    and the count of the stream's messages in :data:`WINDOW` afterwards."""
    client = Client()
    endpoint = VehicleEndpoint(f'udpout:127.0.0.1:{client.port}', state_rate=RATE)
    try:
        serve(endpoint, [client], 0.2)
        return ask_and_measure(endpoint, client, interval_us)
    finally:
        endpoint.close()
        client.close()


@pytest.mark.parametrize('interval_us', [math.nan, math.inf, -math.inf, -2.0, -1e6, 1.0, MIN_MESSAGE_INTERVAL_US - 1])
def test_bad_message_intervals_are_denied_and_change_no_rate(interval_us):
    results, count = interval_outcome(interval_us)
    low, high = rate_bounds(RATE)
    assert results == [mavlink2.MAV_RESULT_DENIED]
    assert low <= count <= high


@pytest.mark.parametrize(
    ('interval_us', 'rate'), [(-1.0, 0.0), (0.0, RATE), (MIN_MESSAGE_INTERVAL_US, 100.0), (1e5, 10.0)]
)
def test_valid_message_intervals_are_accepted(interval_us, rate):
    results, count = interval_outcome(interval_us)
    low, high = rate_bounds(rate)
    assert results == [mavlink2.MAV_RESULT_ACCEPTED]
    assert low <= count <= high


def test_request_message_flood_is_answered_within_the_budget():
    budget, flood_seconds = 10.0, 1.0
    client = Client()
    endpoint = VehicleEndpoint(f'udpout:127.0.0.1:{client.port}', state_rate=RATE, request_budget=budget)
    odometry = mavlink2.MAVLINK_MSG_ID_ODOMETRY
    try:
        serve(endpoint, [client], 0.2)
        send_command(client, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, odometry, -1.0)  # only answers carry ODOMETRY now
        serve(endpoint, [client], 2.0, until=lambda: bool(acks(client, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL)))
        client.messages.clear()
        sent, start = 0, time.monotonic()
        while time.monotonic() - start < flood_seconds:  # ~1000 requests/s, serviced in between
            for _ in range(2):
                send_command(client, mavlink2.MAV_CMD_REQUEST_MESSAGE, odometry)
                sent += 1
            endpoint.update_state(STATE)
            endpoint.service()
            client.drain()
        flood = time.monotonic() - start
        serve(endpoint, [client], 2.0, until=lambda: len(acks(client, mavlink2.MAV_CMD_REQUEST_MESSAGE)) >= sent)
    finally:
        endpoint.close()
        client.close()
    results = acks(client, mavlink2.MAV_CMD_REQUEST_MESSAGE)
    accepted = results.count(mavlink2.MAV_RESULT_ACCEPTED)
    assert len(results) == sent and sent >= 100
    assert results.count(mavlink2.MAV_RESULT_TEMPORARILY_REJECTED) == sent - accepted
    assert budget <= accepted <= budget * flood + budget  # one second's budget may be saved up
    assert client.kinds().get('ODOMETRY', 0) == accepted
    assert endpoint.counters.rejected_requests == sent - accepted


def test_streams_stop_when_odom_goes_stale():
    timeout = 0.3
    client = Client()
    endpoint = VehicleEndpoint(f'udpout:127.0.0.1:{client.port}', state_rate=RATE, state_timeout=timeout)
    try:
        serve(endpoint, [client], 0.5)
        flowing = client.kinds()
        endpoint.update_state(STATE)  # the last odom
        serve(endpoint, [client], timeout + 0.2, state=None)
        client.messages.clear()
        serve(endpoint, [client], 1.5, state=None)  # stale
        stale = client.kinds()
        send_command(client, mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_ODOMETRY)
        serve(endpoint, [client], 2.0, state=None, until=lambda: bool(acks(client, mavlink2.MAV_CMD_REQUEST_MESSAGE)))
        request = acks(client, mavlink2.MAV_CMD_REQUEST_MESSAGE)
        client.messages.clear()
        serve(endpoint, [client], 0.5)  # odom again
        resumed = client.kinds()
    finally:
        endpoint.close()
        client.close()
    assert all(flowing.get(kind, 0) >= 10 for kind in STATE_MESSAGES)
    assert not set(STATE_MESSAGES) & set(stale) and stale.get('HEARTBEAT', 0) >= 1  # alive, silent on state
    assert request == [mavlink2.MAV_RESULT_TEMPORARILY_REJECTED]
    assert all(resumed.get(kind, 0) >= 10 for kind in STATE_MESSAGES)


def heartbeats_after_last_ack(client: Client, command: int) -> list[Any]:
    indices = [i for i, m in enumerate(client.messages) if m.get_type() == 'COMMAND_ACK' and m.command == command]
    return [m for m in client.messages[indices[-1] + 1 :] if m.get_type() == 'HEARTBEAT']


def armed(heartbeat: Any) -> bool:
    return bool(heartbeat.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)


def test_armed_only_after_an_accepted_arm_command():
    arm = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
    client = Client()
    endpoint = VehicleEndpoint(f'udpout:127.0.0.1:{client.port}', state_rate=RATE)
    outcomes = []
    try:
        serve(endpoint, [client], 1.2)  # two heartbeats
        before = [armed(m) for m in client.messages if m.get_type() == 'HEARTBEAT']
        for param1 in (math.nan, 2.0, 1.0, 0.0):  # invalid, invalid, arm, disarm
            client.messages.clear()
            send_command(client, arm, param1)
            serve(
                endpoint,
                [client],
                3.0,
                until=lambda: bool(acks(client, arm) and heartbeats_after_last_ack(client, arm)),
            )
            outcomes.append((acks(client, arm), [armed(m) for m in heartbeats_after_last_ack(client, arm)][:1]))
    finally:
        endpoint.close()
        client.close()
    denied, accepted = mavlink2.MAV_RESULT_DENIED, mavlink2.MAV_RESULT_ACCEPTED
    assert before and not any(before)
    assert outcomes == [([denied], [False]), ([denied], [False]), ([accepted], [True]), ([accepted], [False])]


@pytest.mark.parametrize('gcs_system_id', [0, 200], ids=['first-speaker', 'configured-id'])
def test_commands_of_a_second_ground_station_are_ignored(gcs_system_id):
    """udpin: the ground station is the first sender (of ``gcs_system_id`` if set); a second
    one on another port, here with the same system id 255, is neither obeyed nor answered."""
    endpoint = VehicleEndpoint('udpin:127.0.0.1:0', state_rate=RATE, gcs_system_id=gcs_system_id)
    gcs = Client(system_id=gcs_system_id or 255)
    stranger = Client(system_id=255)
    for client in (gcs, stranger):
        client.peer = endpoint.local_address
    heartbeat = mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    try:
        if gcs_system_id:
            stranger.mav.send(heartbeat)  # speaks first, but is not the configured system
            serve(endpoint, [gcs, stranger], 0.1)
        gcs.mav.send(heartbeat)
        serve(endpoint, [gcs, stranger], 2.0, until=lambda: gcs.kinds().get('ATTITUDE_QUATERNION', 0) >= 5)
        send_command(stranger, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, -1.0)
        send_command(stranger, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        for _ in range(20):
            send_command(stranger, mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_ODOMETRY)
        stranger_sent = 22 + int(bool(gcs_system_id))
        serve(endpoint, [gcs, stranger], 0.2)
        gcs.messages.clear()
        serve(endpoint, [gcs, stranger], WINDOW)
    finally:
        endpoint.close()
        gcs.close()
        stranger.close()
    low, high = rate_bounds(RATE)
    assert stranger.messages == []
    assert low <= gcs.kinds().get('ATTITUDE_QUATERNION', 0) <= high and 'COMMAND_ACK' not in gcs.kinds()
    assert not endpoint.armed
    assert endpoint.counters.foreign_messages == stranger_sent and endpoint.counters.foreign_senders == 1
    assert endpoint.ground_station is not None and endpoint.ground_station[1] == (gcs_system_id or 255)


# ----- the node boundary ----------------------------------------------------------------------
@pytest.mark.ros
def test_failing_callbacks_are_caught_and_reported(ros_context, emulators, tmp_path):
    """A callback that raises leaves both nodes running, with ERROR and the failure on /diagnostics."""
    import yaml
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_allocator.ros.mavlink_bridge_node import MavlinkBridgeNode
    from modular_vtol_sim.ros.mavlink_vehicle_node import MavlinkVehicleNode

    autopilot = emulators(heartbeat_rate=20.0)
    map_file = tmp_path / 'map.yaml'
    map_file.write_text(yaml.safe_dump(single_link_data(f'udpout:127.0.0.1:{autopilot.port}', 'ardupilot_rc_override')))
    bridge = started(
        MavlinkBridgeNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('output_map_file', value=str(map_file)),
                Parameter('diagnostics_period', value=0.1),
            ],
        )
    )
    client = Client()
    vehicle = MavlinkVehicleNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('url', value=f'udpout:127.0.0.1:{client.port}'),
            Parameter('diagnostics_period', value=0.1),
        ],
        cli_args=['--ros-args', '-r', 'odom:=odom_in'],
    )

    def broken(*args: Any) -> None:
        raise RuntimeError('injected fault')

    bridge.bridge.submit = broken  # type: ignore[method-assign]
    vehicle.endpoint.update_state = broken  # type: ignore[method-assign]
    probe = GraphProbe(ros_context)
    for node in (bridge, vehicle):
        probe.executor.add_node(node)
    names = ('mavlink_bridge: callbacks', 'mavlink_vehicle: endpoint')
    commands, odom = rm.module_commands_to_msg(COMMANDS), rm.odometry_to_msg(STATE, rm.seconds_to_stamp(0.0))

    def publish() -> None:
        probe.commands.publish(commands)
        probe.odom_out.publish(odom)

    try:
        probe.spin(
            15.0, publish, until=lambda: all(getattr(probe.status.get(n), 'level', None) == b'\x02' for n in names)
        )
        statuses = [probe.status.get(n) for n in names]
        alive = probe.spin(0.5, publish)  # still spinning: no exception escaped
    finally:
        probe.executor.shutdown()
        for node in (bridge, vehicle):
            node.destroy_node()
        probe.node.destroy_node()
        client.close()
    assert alive >= 0.5
    for status in statuses:
        assert status is not None and status.level == b'\x02'
        values = {kv.key: kv.value for kv in status.values}
        assert int(values['callback_failures']) >= 1 and 'injected fault' in values['last_callback_failure']
