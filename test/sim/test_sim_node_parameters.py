"""sim_node and mavlink_vehicle describe their parameters over DDS (description, unit,
range, read-only) and refuse out-of-range values. Runs only inside scripts/netns-run."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from node_testing import spinning, started  # noqa: E402
from parameter_testing import RemoteParameters  # noqa: E402

pytestmark = pytest.mark.ros

VEHICLE = Path(__file__).resolve().parents[2] / 'config' / 'vehicles' / 'planar3.yaml'

#: Largest finite double, computed apart from the code.
LARGEST_DOUBLE = (2.0 - 2.0**-52) * 2.0**1023


def test_sim_node_parameters_are_described_and_checked_over_dds(ros_context) -> None:
    from rclpy.parameter import Parameter

    from modular_vtol_sim.ros.sim_node import SimNode

    node = started(SimNode(context=ros_context, parameter_overrides=[Parameter('vehicle_file', value=str(VEHICLE))]))
    remote = RemoteParameters(ros_context, node.get_fully_qualified_name())
    with spinning(ros_context, node, remote.node):
        assert remote.ready()
        names = [n for n in remote.list_names() if n != 'use_sim_time']
        described = remote.describe(names)
        assert not remote.set('time_step', 0.002).successful  # read at start-up only
        assert remote.set('paused', True).successful
    assert {'time_step', 'real_time_factor', 'paused', 'strict_parameters'} <= set(described)
    for name, descriptor in described.items():
        assert descriptor.description.strip(), name
        assert descriptor.read_only == (name != 'paused'), name
    (step,) = described['time_step'].floating_point_range
    assert 0.0 < step.from_value < 1e-300 and step.to_value == LARGEST_DOUBLE
    (factor,) = described['real_time_factor'].floating_point_range
    assert factor.from_value == 0.0 and factor.to_value == LARGEST_DOUBLE
    assert '(s)' in described['time_step'].description and '(Hz)' in described['publish_rate'].description
    assert node.get_parameter('paused').value is True


def test_sim_node_refuses_an_out_of_range_start_value_in_its_own_words(ros_context) -> None:
    from rclpy.parameter import Parameter

    from modular_vtol_sim.ros.sim_node import SimNode

    overrides = [Parameter('vehicle_file', value=str(VEHICLE)), Parameter('real_time_factor', value=-1.0)]
    with pytest.raises(ValueError, match=r'real_time_factor must be finite and >= 0, got -1\.0'):
        started(SimNode(context=ros_context, parameter_overrides=overrides))


def test_mavlink_vehicle_parameters_are_described_and_checked_over_dds(ros_context) -> None:
    from rclpy.parameter import Parameter

    from modular_vtol_sim.ros.mavlink_vehicle_node import MavlinkVehicleNode

    node = MavlinkVehicleNode(context=ros_context, parameter_overrides=[Parameter('url', value='udpin:127.0.0.1:0')])
    remote = RemoteParameters(ros_context, node.get_fully_qualified_name())
    with spinning(ros_context, node, remote.node):
        assert remote.ready()
        names = [n for n in remote.list_names() if n != 'use_sim_time']
        described = remote.describe(names)
        assert not remote.set('state_rate', 10.0).successful
    for name, descriptor in described.items():
        assert descriptor.description.strip() and descriptor.read_only, name
    (system,) = described['system_id'].integer_range
    assert (system.from_value, system.to_value) == (1, 255)
    (gcs,) = described['gcs_system_id'].integer_range
    assert (gcs.from_value, gcs.to_value) == (0, 255)
    assert '(Hz)' in described['state_rate'].description


def test_mavlink_vehicle_refuses_a_system_id_outside_the_range(ros_context) -> None:
    from rclpy.parameter import Parameter

    from modular_vtol_sim.ros.mavlink_vehicle_node import MavlinkVehicleNode

    overrides = [Parameter('url', value='udpin:127.0.0.1:0'), Parameter('system_id', value=0)]
    with pytest.raises(ValueError, match=r'system_id must be in \[1, 255\], got 0'):
        MavlinkVehicleNode(context=ros_context, parameter_overrides=overrides)
