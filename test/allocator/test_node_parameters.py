"""The allocator and controller nodes describe their parameters (description, unit,
range, read-only) over DDS, refuse out-of-range values, warn about unknown keys of a
parameter file (or stop with ``strict_parameters``), and refuse a missing parameter
file with one line. Runs only inside scripts/netns-run."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from node_testing import spinning, started  # noqa: E402
from parameter_testing import RemoteParameters, executable, node_process  # noqa: E402

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]
VEHICLE = REPO / 'config' / 'vehicles' / 'planar3.yaml'
ALLOCATOR = executable('modular_vtol_allocator', 'allocator_node')

#: Largest finite double: the upper end of a "finite" range, computed apart from the code.
LARGEST_DOUBLE = (2.0 - 2.0**-52) * 2.0**1023


def _allocator(context):
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros.allocator_node import AllocatorNode

    return started(AllocatorNode(context=context, parameter_overrides=[Parameter('vehicle_file', value=str(VEHICLE))]))


def test_allocator_parameters_are_described_over_dds(ros_context) -> None:
    node = _allocator(ros_context)
    remote = RemoteParameters(ros_context, node.get_fully_qualified_name())
    with spinning(ros_context, node, remote.node):
        assert remote.ready()
        names = [n for n in remote.list_names() if n != 'use_sim_time']
        assert {'vehicle_file', 'setpoint_timeout', 'failsafe_hold', 'strict_parameters'} <= set(names)
        described = remote.describe(names)
    for name, descriptor in described.items():
        assert descriptor.description.strip(), name
    timeout = described['setpoint_timeout']
    assert '(s)' in timeout.description
    (bounds,) = timeout.floating_point_range
    assert 0.0 < bounds.from_value < 1e-300 and bounds.to_value == LARGEST_DOUBLE  # finite and > 0
    (hold,) = described['failsafe_hold'].floating_point_range
    assert hold.from_value == 0.0 and hold.to_value == LARGEST_DOUBLE  # finite and >= 0
    assert described['vehicle_file'].read_only and described['executor'].read_only
    assert not described['setpoint_timeout'].read_only


def test_allocator_refuses_values_outside_the_range_over_dds(ros_context) -> None:
    node = _allocator(ros_context)
    remote = RemoteParameters(ros_context, node.get_fully_qualified_name())
    with spinning(ros_context, node, remote.node):
        assert remote.ready()
        for name, value in (('setpoint_timeout', -0.1), ('failsafe_hold', -1.0), ('vane_rate_limit', math.inf)):
            result = remote.set(name, value)
            assert not result.successful and name in result.reason, (name, result.reason)
        assert not remote.set('vehicle_file', str(VEHICLE)).successful  # read-only
        assert not remote.set('strict_parameters', True).successful
        assert not remote.set('setpoint_timeout', 0.0).successful  # not > 0
        result = remote.set('mode', 'xy')  # no range: the node's own validation answers
        assert not result.successful and 'xy' in result.reason
        assert remote.set('setpoint_timeout', 0.25).successful
    assert node.get_parameter('setpoint_timeout').value == 0.25
    assert node.get_parameter('failsafe_hold').value == 0.5


def test_controller_parameters_are_described_and_fixed(ros_context) -> None:
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros.controller_node import ControllerNode

    node = started(
        ControllerNode(context=ros_context, parameter_overrides=[Parameter('vehicle_file', value=str(VEHICLE))])
    )
    remote = RemoteParameters(ros_context, node.get_fully_qualified_name())
    with spinning(ros_context, node, remote.node):
        assert remote.ready()
        names = [n for n in remote.list_names() if n != 'use_sim_time']
        described = remote.describe(names)
        assert not remote.set('rate', 100.0).successful  # read at start-up only
    assert {'rate', 'position.kp', 'max_tilt'} <= set(described)
    for name, descriptor in described.items():
        assert descriptor.description.strip() and descriptor.read_only, name
    (tilt,) = described['max_tilt'].floating_point_range
    assert 0.0 < tilt.from_value < 1e-300 and tilt.to_value < math.pi / 2 and math.isclose(tilt.to_value, math.pi / 2)
    assert '(Hz)' in described['rate'].description


def test_unknown_key_of_a_parameter_file_is_named_in_a_warning(ros_context, tmp_path) -> None:
    params = tmp_path / 'allocator.yaml'
    params.write_text(f'/**:\n  ros__parameters:\n    vehicle_file: {VEHICLE}\n    mdoe: vt\n')
    with node_process([ALLOCATOR, '--ros-args', '-p', 'autostart:=true', '--params-file', str(params)]) as (
        process,
        watch,
    ):
        line = watch.wait_for('[WARN]', "'mdoe'", str(params))
        assert line is not None, '\n'.join(watch.lines)
        assert watch.wait_for('allocating for') is not None  # it runs on
        assert process.poll() is None


def test_unknown_key_stops_the_node_when_strict(ros_context, tmp_path) -> None:
    params = tmp_path / 'allocator.yaml'
    params.write_text(
        f'/**:\n  ros__parameters:\n    vehicle_file: {VEHICLE}\n    strict_parameters: true\n    mdoe: vt\n'
    )
    with node_process([ALLOCATOR, '--ros-args', '-p', 'autostart:=true', '--params-file', str(params)]) as (
        process,
        watch,
    ):
        assert process.wait(timeout=60) == 2
        watch.thread.join(timeout=10)
    output = '\n'.join(watch.lines)
    assert 'Traceback' not in output
    assert len([line for line in watch.lines if '[FATAL]' in line and "'mdoe'" in line and str(params) in line]) == 1


def test_known_keys_give_no_warning(ros_context, tmp_path) -> None:
    params = tmp_path / 'allocator.yaml'
    params.write_text(f'/**:\n  ros__parameters:\n    vehicle_file: {VEHICLE}\n    mode: vt\n')
    with node_process([ALLOCATOR, '--ros-args', '-p', 'autostart:=true', '--params-file', str(params)]) as (_, watch):
        assert watch.wait_for('allocating for', 'mode vt') is not None, '\n'.join(watch.lines)
        assert not [line for line in watch.lines if 'unknown parameter' in line]


@pytest.mark.parametrize('path', ['/nonexistent.yaml', 'DIRECTORY'])
def test_missing_parameter_file_gives_one_fatal_line_and_exit_2(ros_context, tmp_path, path) -> None:
    path = str(tmp_path) if path == 'DIRECTORY' else path
    with node_process([ALLOCATOR, '--ros-args', '-p', 'autostart:=true', '--params-file', path]) as (process, watch):
        assert process.wait(timeout=60) == 2
        watch.thread.join(timeout=10)
    lines = [line for line in watch.lines if line.strip()]
    assert len(lines) == 1, lines
    assert '[FATAL]' in lines[0] and path in lines[0]
