"""Helpers of the bag tests: sample messages of every project topic and decoders of
each reader into plain Python values (dicts, lists, floats, ints, strings), so that
values are compared, never bytes (rclpy leaves CDR alignment padding uninitialised).
"""

from __future__ import annotations

import array
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
PUBLISHER_SCRIPT = Path(__file__).resolve().parent / 'project_publisher.py'


def plain_rclpy(msg: Any) -> Any:
    """An rclpy message as plain values (``byte`` fields as ints)."""
    if hasattr(msg, 'get_fields_and_field_types'):
        return {name: plain_rclpy(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, bytes) and len(msg) == 1:
        return msg[0]
    if isinstance(msg, (list, tuple, array.array, np.ndarray)):
        return [plain_rclpy(v) for v in msg]
    return msg


def plain_rosbags(msg: Any, typestore: Any) -> Any:
    """A rosbags message as plain values (fields only, no constants)."""
    msgtype = getattr(msg, '__msgtype__', None)
    if msgtype is not None:
        _, fields = typestore.fielddefs[msgtype]
        return {name: plain_rosbags(getattr(msg, name), typestore) for name, _ in fields}
    if isinstance(msg, (list, tuple, np.ndarray)):
        return [plain_rosbags(v, typestore) for v in msg]
    if isinstance(msg, np.generic):
        return msg.item()
    return msg


def plain_mcap(msg: Any) -> Any:
    """A message decoded by mcap-ros2-support as plain values."""
    slots = getattr(type(msg), '__slots__', None)
    if slots is not None and not isinstance(msg, (list, tuple)):
        return {name: plain_mcap(getattr(msg, name)) for name in slots}
    if isinstance(msg, (list, tuple, np.ndarray, array.array)):
        return [plain_mcap(v) for v in msg]
    if isinstance(msg, bytes):
        return list(msg)
    return msg


def sample_messages(i: int) -> dict[str, Any]:
    """Round ``i`` of rclpy messages, one per project topic type (values depend on ``i``)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    a = 0.1 * i + 1e-7
    odom = Odometry()
    odom.header.stamp.sec, odom.header.stamp.nanosec, odom.header.frame_id = i, 7 * i, 'odom'
    odom.child_frame_id = 'base_link'
    odom.pose.pose.position.x, odom.pose.pose.position.y, odom.pose.pose.position.z = a, -a, 2 * a
    odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = math.sin(a / 2), math.cos(a / 2)
    odom.pose.covariance = [float(k) * a for k in range(36)]
    odom.twist.twist.angular.x = -a
    pose = PoseStamped()
    pose.header.frame_id = 'odom'
    pose.pose.position.x = math.pi * i
    wrench = WrenchStamped()
    wrench.header.frame_id = 'base_link_frd'
    wrench.wrench.force.z, wrench.wrench.torque.x = -9.81 * a, 1e-12 * i
    commands = Float64MultiArray(data=[a * k for k in range(16)])
    commands.layout.dim = [
        MultiArrayDimension(label='modules', size=4, stride=16),
        MultiArrayDimension(label='thrust,vane_x,vane_y,vane_z', size=4, stride=4),
    ]
    status = DiagnosticStatus(
        level=bytes([i % 3]),
        name='allocator',
        message=f'm{i}',
        hardware_id='hw',
        values=[KeyValue(key='status', value='saturated' if i % 2 else 'ok')],
    )
    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = i, 999_999_999
    return {
        '/v/odom': odom,
        '/v/pose_setpoint': pose,
        '/v/wrench_setpoint': wrench,
        '/v/module_commands': commands,
        '/diagnostics': DiagnosticArray(status=[status]),
        '/clock': clock,
    }


def msgtype_of(msg: Any) -> str:
    """``pkg/msg/Type`` of an rclpy message."""
    module = type(msg).__module__.split('.')
    return f'{module[0]}/msg/{type(msg).__name__}'


def python_command(*args: str) -> list[str]:
    """A command line of this interpreter."""
    return [sys.executable, *args]


def run_cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    """``modular-vtol ARGS`` in a subprocess."""
    return subprocess.run(
        python_command('-m', 'modular_vtol_sim.cli.main', *args),
        capture_output=True,
        text=True,
        timeout=timeout,
        env=os.environ.copy(),
        check=False,
    )
