"""The mavlink_bridge and mavlink_vehicle nodes over DDS (run through scripts/netns-run)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from harness import COMMAND_ROW, STATE, Client, GraphProbe, expected_pwm, single_link_data

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from node_testing import interrupt, may_use_fifo, started, thread_policies  # noqa: E402

from modular_vtol_model.model import frames

pytestmark = pytest.mark.ros

SLACK = 1.0  # s on top of a configured timeout: scheduling on 2 shared cores
BRIDGE_SCRIPT = Path(sys.prefix) / 'lib' / 'modular_vtol_allocator' / 'mavlink_bridge'


def test_bridge_node_end_to_end(ros_context, emulators, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_allocator.ros.mavlink_bridge_node import MavlinkBridgeNode

    emulator = emulators(heartbeat_rate=20.0)
    map_file = tmp_path / 'map.yaml'
    map_file.write_text(yaml.safe_dump(single_link_data(f'udpout:127.0.0.1:{emulator.port}', 'ardupilot_rc_override')))
    timeout = 0.3
    node = started(
        MavlinkBridgeNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('output_map_file', value=str(map_file)),
                Parameter('heartbeat_period', value=0.05),
                Parameter('link_timeout', value=0.5),
                Parameter('command_timeout', value=timeout),
                Parameter('diagnostics_period', value=0.1),
            ],
        )
    )
    tester = GraphProbe(ros_context)
    tester.executor.add_node(node)
    message = rm.module_commands_to_msg(np.array([COMMAND_ROW]))
    link_status = 'mavlink_bridge: mavlink link fc'
    # the node's clock (its diagnostics stamps) when each good command left, and the
    # stamp and link level of every diagnostics array
    sent: list[int] = []
    reported: list[tuple[int, bytes]] = []

    def send() -> None:
        tester.commands.publish(message)
        sent.append(node.get_clock().now().nanoseconds)

    def on_diagnostics(msg) -> None:  # noqa: ANN001
        level = next((s.level for s in msg.status if s.name == link_status), None)
        if level is not None:
            reported.append((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, level))

    tester.node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    try:
        tester.spin(
            15.0,
            send,
            until=lambda: bool(
                emulator.rc_outputs()
                and tester.odom
                and tester.outputs
                and getattr(tester.status.get(link_status), 'level', None) == b'\x00'
            ),
        )
        outputs = emulator.rc_outputs()
        active_feedback = tester.outputs[-1]  # before the failsafe below changes the outputs
        ok_status = tester.status.get(link_status)
        bad = rm.module_commands_to_msg(np.zeros((2, 4)))  # 2 modules for a 1-module map
        tester.commands.publish(bad)
        tester.spin(
            timeout + 2 * SLACK,
            until=lambda: emulator.rc_outputs() == {1: 1100, 2: 1500, 3: 1500, 4: 1500}
            and tester.status[link_status].level == b'\x02'
            and any(level == b'\x02' for _, level in reported),
        )
        error_status = tester.status[link_status]
        commands_status = {kv.key: kv.value for kv in tester.status['mavlink_bridge: mavlink module_commands'].values}
    finally:
        tester.executor.shutdown()
        node.destroy_node()
        tester.node.destroy_node()
    assert outputs == dict(enumerate(expected_pwm(COMMAND_ROW), 1))
    assert ok_status is not None and ok_status.message == 'up, outputs active'
    odom = tester.odom[-1]
    assert (odom.header.frame_id, odom.child_frame_id) == ('odom', 'base_link')
    p = odom.pose.pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], frames.ned_to_enu(emulator.telemetry.position), atol=1e-6)
    np.testing.assert_allclose(rm.module_commands_from_msg(active_feedback, 1)[0], COMMAND_ROW, atol=2e-3)
    assert emulator.rc_outputs() == {1: 1100, 2: 1500, 3: 1500, 4: 1500}
    # Never before the timeout since the last good command left (on the node's clock); that
    # the failsafe starts on the bridge's first step past it is checked on the bridge core,
    # with its own clock, in test_bridge_emulator.py.
    first_error = next(stamp for stamp, level in reported if level == b'\x02')
    assert first_error - sent[-1] >= timeout * 1e9
    assert 'stale commands' in error_status.message
    assert commands_status['rejected'] == '1'


def test_vehicle_node_serves_odom(ros_context):
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.mavlink.telemetry import TelemetryDecoder
    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_sim.ros.mavlink_vehicle_node import MavlinkVehicleNode

    client = Client()
    node = MavlinkVehicleNode(
        context=ros_context,
        parameter_overrides=[
            Parameter('url', value=f'udpout:127.0.0.1:{client.port}'),
            Parameter('state_rate', value=50.0),
        ],
        cli_args=['--ros-args', '-r', 'odom:=odom_in'],
    )
    tester = GraphProbe(ros_context)
    tester.executor.add_node(node)
    odom = rm.odometry_to_msg(STATE, rm.seconds_to_stamp(0.0))  # ENU/FLU on the topic
    try:
        tester.spin(
            10.0,
            lambda: (tester.odom_out.publish(odom), client.receive()),
            until=lambda: sum(m.get_type() == 'ODOMETRY' for m in client.messages) >= 5,
        )
    finally:
        tester.executor.shutdown()
        node.destroy_node()
        tester.node.destroy_node()
        client.close()
    decoded = TelemetryDecoder().decode([m for m in client.messages if m.get_type() == 'ODOMETRY'][-1], 0.0)
    np.testing.assert_allclose(decoded.position, STATE.position, atol=1e-6)  # NED again on the MAVLink side
    np.testing.assert_allclose(decoded.rotation, STATE.rotation, atol=1e-6)
    np.testing.assert_allclose(decoded.velocity, STATE.velocity, atol=1e-6)


def test_bridge_entry_point_rejects_a_bad_map(tmp_path):
    result = subprocess.run(
        [
            str(BRIDGE_SCRIPT),
            '--ros-args',
            '-p',
            'autostart:=true',
            '-p',
            f'output_map_file:={tmp_path / "missing.yaml"}',
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert 'missing.yaml: <file>: no such file' in result.stderr


def test_bridge_process_runs_at_its_realtime_priority(ros_context, emulators, tmp_path):
    """``realtime_priority``: every thread of the bridge process, its MAVLink links' too,
    under SCHED_FIFO at that priority, seen from outside and on its diagnostics."""
    if not may_use_fifo():
        pytest.skip('this user may not use SCHED_FIFO here (no CAP_SYS_NICE, rtprio limit 0)')
    emulator = emulators(heartbeat_rate=20.0)
    map_file = tmp_path / 'map.yaml'
    map_file.write_text(yaml.safe_dump(single_link_data(f'udpout:127.0.0.1:{emulator.port}', 'ardupilot_rc_override')))
    command = [str(BRIDGE_SCRIPT), '--ros-args', '-p', 'autostart:=true', '-p', f'output_map_file:={map_file}']
    command += ['-p', 'realtime_priority:=3', '-p', 'diagnostics_period:=0.2']
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    tester = GraphProbe(ros_context)
    callbacks = 'mavlink_bridge: callbacks'
    try:
        tester.spin(30.0, until=lambda: callbacks in tester.status or process.poll() is not None)
        assert callbacks in tester.status, 'no diagnostics from the bridge process'
        values = {kv.key: kv.value for kv in tester.status[callbacks].values}
        policies = thread_policies(process.pid)
    finally:
        tester.executor.shutdown()
        tester.node.destroy_node()
        output = interrupt(process)
    assert process.returncode == 0, output[-2000:]
    assert values['scheduling'] == 'SCHED_FIFO 3'
    assert policies == {(os.SCHED_FIFO, 3)}
