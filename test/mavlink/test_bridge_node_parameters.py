"""mavlink_bridge describes its parameters over DDS (description, unit, range,
read-only) and refuses out-of-range values. Runs only inside scripts/netns-run."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import yaml
from harness import single_link_data

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from node_testing import spinning, started  # noqa: E402
from parameter_testing import RemoteParameters  # noqa: E402

pytestmark = pytest.mark.ros

#: Largest finite double, computed apart from the code.
LARGEST_DOUBLE = (2.0 - 2.0**-52) * 2.0**1023


def _map_file(tmp_path: Path, emulators) -> Path:
    emulator = emulators(heartbeat_rate=20.0)
    path = tmp_path / 'map.yaml'
    path.write_text(yaml.safe_dump(single_link_data(f'udpout:127.0.0.1:{emulator.port}', 'ardupilot_rc_override')))
    return path


def test_bridge_parameters_are_described_and_checked_over_dds(ros_context, tmp_path, emulators) -> None:
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros.mavlink_bridge_node import MavlinkBridgeNode

    map_file = _map_file(tmp_path, emulators)
    node = started(
        MavlinkBridgeNode(context=ros_context, parameter_overrides=[Parameter('output_map_file', value=str(map_file))])
    )
    remote = RemoteParameters(ros_context, node.get_fully_qualified_name())
    with spinning(ros_context, node, remote.node):
        assert remote.ready()
        names = [n for n in remote.list_names() if n != 'use_sim_time']
        described = remote.describe(names)
        result = remote.set('command_timeout', 1.0)
        assert not result.successful  # read at start-up only
    assert {'command_timeout', 'max_retries', 'source_system', 'strict_parameters'} <= set(described)
    for name, descriptor in described.items():
        assert descriptor.description.strip() and descriptor.read_only, name
    (timeout,) = described['command_timeout'].floating_point_range
    assert 0.0 < timeout.from_value < 1e-300 and timeout.to_value == LARGEST_DOUBLE
    (retries,) = described['max_retries'].integer_range
    assert retries.from_value == 0 and retries.to_value == 2**63 - 1
    (system,) = described['source_system'].integer_range
    assert (system.from_value, system.to_value) == (1, 255)
    assert '(s)' in described['command_timeout'].description


def test_bridge_refuses_a_negative_timeout_in_its_own_words(ros_context, tmp_path, emulators) -> None:
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros.mavlink_bridge_node import MavlinkBridgeNode

    overrides = [
        Parameter('output_map_file', value=str(_map_file(tmp_path, emulators))),
        Parameter('link_timeout', value=-3.0),
    ]
    with pytest.raises(ValueError, match=r'link_timeout must be finite and > 0, got -3\.0'):
        started(MavlinkBridgeNode(context=ros_context, parameter_overrides=overrides))
