"""sim_node as a process: /clock with use_sim_time, real-time pacing, bad commands rejected.

Runs only inside scripts/netns-run (loopback-only network namespace)."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
EXECUTABLE = Path(sys.prefix) / 'lib' / 'modular_vtol_sim' / 'sim_node'


@pytest.mark.ros
def test_sim_node_paces_publishes_clock_and_rejects_bad_commands(ros_context):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_model.model.config import load_vehicle

    vehicle = load_vehicle(REPO / 'config' / 'vehicles' / 'planar3.yaml')
    hover = np.tile([vehicle.hover_thrust, 0.0, 0.0, 0.0], (3, 1))
    process = subprocess.Popen(
        [
            str(EXECUTABLE),
            '--ros-args',
            '-r',
            '__ns:=/sim_test',
            '-p',
            f'vehicle_file:={REPO / "config" / "vehicles" / "planar3.yaml"}',
            '-p',
            'use_sim_time:=true',
            '-p',
            'real_time_factor:=1.0',
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    node = rclpy.create_node('sim_probe', namespace='/sim_test', context=ros_context)
    clocks, odoms, diagnostics = [], [], []
    node.create_subscription(
        Clock, '/clock', lambda m: clocks.append((time.monotonic(), rm.stamp_to_seconds(m.clock))), 100
    )
    node.create_subscription(Odometry, 'odom', lambda m: odoms.append(m), 100)
    node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diagnostics.append(m), 10)
    commands = node.create_publisher(Float64MultiArray, 'module_commands', 10)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        deadline = time.monotonic() + 30
        while node.count_subscribers('/sim_test/module_commands') < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert node.count_subscribers('/sim_test/module_commands') == 1
        for k in range(150):  # 3 s of hover commands at 50 Hz, with two bad ones
            if k == 50:
                bad = rm.module_commands_to_msg(hover)
                bad.data[0] = float('nan')
                commands.publish(bad)
            elif k == 60:
                commands.publish(Float64MultiArray(data=[1.0, 2.0]))
            else:
                commands.publish(rm.module_commands_to_msg(hover))
            time.sleep(0.02)
    finally:
        executor.shutdown()
        process.send_signal(2)
        output, _ = process.communicate(timeout=20)
    assert process.returncode == 0, output
    moving = [(wall, sim) for wall, sim in clocks if sim > 0]
    assert len(moving) > 100
    wall_span = moving[-1][0] - moving[0][0]
    sim_span = moving[-1][1] - moving[0][1]
    assert 0.7 < sim_span / wall_span < 1.3  # real-time factor 1 (loose: a shared, loaded machine)
    heights = [m.pose.pose.position.z for m in odoms]
    assert np.all(np.isfinite(heights)) and max(abs(z - heights[0]) for z in heights) < 1e-3  # hover holds still
    rejected = [kv.value for d in diagnostics for s in d.status for kv in s.values if kv.key == 'rejected_messages']
    assert rejected and int(rejected[-1]) == 2
