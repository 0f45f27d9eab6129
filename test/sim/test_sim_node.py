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
#: sim_node's default publish period of /clock and odom (s of sim time).
PUBLISH_PERIOD_S = 0.005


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
            '-p',
            'autostart:=true',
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

        # Hover commands at 50 Hz (two bad ones among them) until the sim has run for a
        # while and its diagnostics count both rejections: waiting on those, not a duration.
        def rejected_values() -> list[str]:
            return [kv.value for d in diagnostics for s in d.status for kv in s.values if kv.key == 'rejected_messages']

        k = 0
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (
            k >= 150 and sum(sim > 0 for _, sim in clocks) > 100 and rejected_values()[-1:] == ['2']
        ):
            if k == 50:
                bad = rm.module_commands_to_msg(hover)
                bad.data[0] = float('nan')
                commands.publish(bad)
            elif k == 60:
                commands.publish(Float64MultiArray(data=[1.0, 2.0]))
            else:
                commands.publish(rm.module_commands_to_msg(hover))
            k += 1
            time.sleep(0.02)
    finally:
        executor.shutdown()
        process.send_signal(2)
        output, _ = process.communicate(timeout=20)
    assert process.returncode == 0, output
    moving = [(wall, sim) for wall, sim in clocks if sim > 0]
    assert len(moving) > 100
    # /clock is the plant's time: it only moves forward, by whole publish periods
    # (time_step 1 ms x 5 steps at publish_rate 200 Hz).
    sims = np.array([sim for _, sim in moving])
    steps = np.diff(sims) / PUBLISH_PERIOD_S
    assert np.all(steps >= 0) and np.allclose(steps, np.round(steps), atol=1e-6)
    # Paced at real-time factor 1: never ahead of the wall clock. A loaded machine can only
    # slow the sim down, so only a sim that does not pace (tens of times faster) fails this.
    wall_span = moving[-1][0] - moving[0][0]
    sim_span = moving[-1][1] - moving[0][1]
    assert sim_span / wall_span < 1.3
    heights = [m.pose.pose.position.z for m in odoms]
    assert np.all(np.isfinite(heights)) and max(abs(z - heights[0]) for z in heights) < 1e-3  # hover holds still
    rejected = rejected_values()
    assert rejected and int(rejected[-1]) == 2
