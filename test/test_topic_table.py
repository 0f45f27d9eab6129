"""The QoS table of docs/architecture.md against the running nodes: every row's
publisher and subscriber QoS as the nodes create them (in-process; discovery does not
carry history depth, so the endpoints' own profiles are compared)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from node_testing import spinning, started  # noqa: E402

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
TABLE_DOC = REPO / 'docs' / 'architecture.md'
VEHICLE = REPO / 'config' / 'vehicles' / 'planar3.yaml'
NAMESPACE = '/qos_table'
#: The nodes this test starts (the table's other endpoints are tools and users).
STARTED = ('sim_node', 'controller_node', 'allocator_node')


def documented_rows() -> list[dict[str, str]]:
    """Rows of the table whose header starts ``| topic | publisher | publisher QoS``."""
    lines = TABLE_DOC.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith('| topic | publisher | publisher QoS'))
    header = [cell.strip() for cell in lines[start].strip('|').split('|')]
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith('|'):
            break
        rows.append(dict(zip(header, (cell.strip() for cell in line.strip('|').split('|')), strict=True)))
    return rows


def parsed_qos(text: str) -> tuple[str, str, int | None, str] | None:
    """``reliable, keep last 100, volatile`` -> (reliability, history, depth, durability);
    None for a cell that names no QoS (e.g. "the publishers'")."""
    match = re.match(r'(reliable|best effort), keep (last (\d+)|all)[^,]*, (volatile|transient local)', text)
    if match is None:
        return None
    depth = int(match.group(3)) if match.group(3) else None
    return match.group(1), 'keep all' if depth is None else 'keep last', depth, match.group(4)


def reported_qos(profile) -> tuple[str, str, int | None, str]:  # noqa: ANN001
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    reliability = 'reliable' if profile.reliability == ReliabilityPolicy.RELIABLE else 'best effort'
    history = 'keep all' if profile.history == HistoryPolicy.KEEP_ALL else 'keep last'
    durability = 'transient local' if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL else 'volatile'
    return reliability, history, None if history == 'keep all' else profile.depth, durability


def test_documented_qos_is_what_the_nodes_offer_and_request(ros_context) -> None:  # noqa: ANN001
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros.allocator_node import AllocatorNode
    from modular_vtol_allocator.ros.controller_node import ControllerNode
    from modular_vtol_sim.ros.sim_node import SimNode

    vehicle = [Parameter('vehicle_file', Parameter.Type.STRING, str(VEHICLE))]
    clock = [Parameter('use_sim_time', Parameter.Type.BOOL, True)]  # the sim then publishes /clock too
    nodes = [
        started(SimNode(context=ros_context, namespace=NAMESPACE, parameter_overrides=vehicle + clock)),
        started(ControllerNode(context=ros_context, namespace=NAMESPACE, parameter_overrides=vehicle)),
        started(AllocatorNode(context=ros_context, namespace=NAMESPACE, parameter_overrides=vehicle)),
    ]
    by_name = {node.get_name(): node for node in nodes}
    checked = 0
    with spinning(ros_context, *nodes):
        for row in documented_rows():
            topics = re.findall(r'`([^`]+)`', row['topic'])
            for side, cell_node, cell_qos in (
                ('publisher', row['publisher'], row['publisher QoS']),
                ('subscriber', row['subscriber'], row['subscriber QoS']),
            ):
                expected = parsed_qos(cell_qos)
                ours = [name for name in STARTED if f'`{name}`' in cell_node or cell_node == 'every node']
                if expected is None or not ours:
                    continue
                for topic in topics:
                    name = topic if topic.startswith('/') else f'{NAMESPACE}/{topic}'
                    for node_name in ours:
                        node = by_name[node_name]
                        endpoints = node.publishers if side == 'publisher' else node.subscriptions
                        found = [e for e in endpoints if e.topic_name == name]
                        assert found, f'{node_name} has no {side} on {name}'
                        assert reported_qos(found[0].qos_profile) == expected, (name, side, node_name)
                        checked += 1
    assert checked >= 8  # the table was read
