"""The allocator and controller nodes follow ``formation_update`` in flight: the next
outputs are those of the new formation, computed here independently; a bad update
changes nothing and is reported on /diagnostics."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from node_testing import spinning, started, wait_until  # noqa: E402

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]
VEHICLE = REPO / 'config' / 'vehicles' / 'planar3.yaml'


def latest(statuses: list[Any], key: str) -> str:
    return next(v.value for v in statuses[-1].values if v.key == key)


@dataclass
class AllocatorUnderTest:
    """An allocator node on planar3 and a probe node that feeds it setpoints and formation
    updates and keeps its ``module_commands`` and allocator statuses."""

    node: Any
    probe: Any
    setpoints: Any
    updates: Any
    commands: list[Any] = field(default_factory=list)
    statuses: list[Any] = field(default_factory=list)


def allocator_under_test(context: Any, namespace: str, diagnostics_period: float) -> AllocatorUnderTest:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray, String

    from modular_vtol_allocator.ros.allocator_node import AllocatorNode
    from modular_vtol_allocator.ros.formation import FORMATION_QOS

    node = started(
        AllocatorNode(
            context=context,
            namespace=namespace,
            parameter_overrides=[
                Parameter('vehicle_file', value=str(VEHICLE)),
                Parameter('diagnostics_period', value=diagnostics_period),
            ],
        )
    )
    probe = rclpy.create_node('formation_probe', namespace=namespace, context=context)
    setup = AllocatorUnderTest(
        node,
        probe,
        probe.create_publisher(WrenchStamped, 'wrench_setpoint', 100),
        probe.create_publisher(String, 'formation_update', FORMATION_QOS),
    )
    probe.create_subscription(Float64MultiArray, 'module_commands', setup.commands.append, 100)
    probe.create_subscription(
        DiagnosticArray,
        '/diagnostics',
        lambda m: setup.statuses.extend(s for s in m.status if s.name == 'allocator_node: allocation'),
        100,
    )
    return setup


def test_allocator_flies_the_new_formation_from_the_next_setpoint(ros_context) -> None:
    from std_msgs.msg import String

    from modular_vtol_allocator.allocation.allocator import Allocator
    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_model import load_vehicle
    from modular_vtol_model.model.reconfiguration import FlightFormation, apply_update, change_message

    namespace = '/formation_allocator'
    setup = allocator_under_test(ros_context, namespace, diagnostics_period=0.05)
    node, probe, setpoints, updates = setup.node, setup.probe, setup.setpoints, setup.updates
    commands, statuses = setup.commands, setup.statuses
    vehicle = load_vehicle(VEHICLE)
    wrench = vehicle.hover_wrench()  # the nominal hover wrench, sent before and after
    message = rm.wrench_to_msg(wrench, rm.seconds_to_stamp(0.0), rm.BODY_FRAME + '_frd')

    def answer() -> np.ndarray:
        before = len(commands)
        setpoints.publish(message)
        wait_until(lambda: len(commands) > before)
        return np.array(commands[-1].data).reshape(-1, 4)

    def expected(formation: FlightFormation) -> np.ndarray:
        allocator = Allocator(formation.vehicle, 'fa', preferred=[formation.vehicle.hover_thrust, 0, 0, 0])
        if formation.failed_modules:
            allocator.set_failed_modules(
                formation.failed_modules, commands=np.zeros((len(formation.failed_modules), 4))
            )
        return allocator.allocate(wrench).commands

    start = FlightFormation(vehicle)
    with spinning(ros_context, node, probe):
        wait_until(lambda: probe.count_subscribers(f'{namespace}/wrench_setpoint') == 1)
        np.testing.assert_allclose(answer(), expected(start), atol=1e-9)

        loaded = apply_update(
            start, change_message(start, [{'attach_payload': {'mass': 0.5, 'position': [0.05, 0, 0]}}])
        )
        updates.publish(
            String(data=change_message(start, [{'attach_payload': {'mass': 0.5, 'position': [0.05, 0, 0]}}]))
        )
        wait_until(lambda: statuses and latest(statuses, 'formation_version') == '1', action=lambda: answer())
        np.testing.assert_allclose(answer(), expected(loaded), atol=1e-9)
        assert not np.allclose(expected(loaded), expected(start), atol=1e-3)  # the update made a difference

        # a bad update (module 9 does not exist) changes nothing, and says why
        updates.publish(String(data=change_message(loaded, [{'detach_payload': True}, {'fail_module': 9}])))
        wait_until(lambda: statuses and latest(statuses, 'formation_updates_refused') == '1')
        assert 'changes[1].fail_module' in latest(statuses, 'last_formation_refusal')
        np.testing.assert_allclose(answer(), expected(loaded), atol=1e-9)

        stopped = apply_update(loaded, change_message(loaded, [{'fail_module': 1}]))
        updates.publish(String(data=change_message(loaded, [{'fail_module': 1}])))
        wait_until(lambda: statuses and latest(statuses, 'formation_version') == '2', action=lambda: answer())
        after = answer()
        assert after[1].tolist() == [0.0, 0.0, 0.0, 0.0]  # the stopped fan is commanded nothing
        np.testing.assert_allclose(after, expected(stopped), atol=1e-9)
        assert float(latest(statuses, 'max_formation_latency_ms')) > 0.0


def test_the_first_command_on_a_new_formation_is_reported_at_once(ros_context) -> None:
    """With a diagnostics period far beyond the test, the only status the allocator can
    publish is the one its first command on the new formation makes."""
    from std_msgs.msg import String

    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_model import load_vehicle
    from modular_vtol_model.model.reconfiguration import FlightFormation, change_message

    namespace = '/formation_report'
    setup = allocator_under_test(ros_context, namespace, diagnostics_period=1.0e4)
    node, probe, setpoints, updates = setup.node, setup.probe, setup.setpoints, setup.updates
    commands, statuses = setup.commands, setup.statuses
    vehicle = load_vehicle(VEHICLE)
    message = rm.wrench_to_msg(vehicle.hover_wrench(), rm.seconds_to_stamp(0.0), rm.BODY_FRAME + '_frd')

    def answer() -> None:
        before = len(commands)
        setpoints.publish(message)
        wait_until(lambda: len(commands) > before)

    with spinning(ros_context, node, probe):
        wait_until(lambda: probe.count_subscribers(f'{namespace}/wrench_setpoint') == 1)
        wait_until(lambda: node.count_subscribers('/diagnostics') >= 1)
        answer()
        answer()
        assert statuses == []  # nothing periodic within the test, nothing on plain commands
        start = FlightFormation(vehicle)
        updates.publish(String(data=change_message(start, [{'attach_payload': {'mass': 0.5}}])))
        wait_until(lambda: bool(statuses), action=answer)
        assert len(statuses) == 1
        assert latest(statuses, 'formation_version') == '1'
        assert latest(statuses, 'formation_updates_applied') == '1'
        assert float(latest(statuses, 'formation_latency_ms')) > 0.0
        answer()
        answer()
        assert len(statuses) == 1  # once per formation, not per command


def test_controller_follows_the_new_mass(ros_context) -> None:
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_allocator.ros.controller_node import ControllerNode
    from modular_vtol_allocator.ros.formation import FORMATION_QOS
    from modular_vtol_model import load_vehicle
    from modular_vtol_model.model.reconfiguration import FlightFormation, change_message
    from modular_vtol_model.model.state import RigidBodyState

    namespace = '/formation_controller'
    node = started(
        ControllerNode(
            context=ros_context,
            namespace=namespace,
            parameter_overrides=[Parameter('vehicle_file', value=str(VEHICLE))],
        )
    )
    probe = rclpy.create_node('formation_probe', namespace=namespace, context=ros_context)
    wrenches: list[Any] = []
    probe.create_subscription(WrenchStamped, 'wrench_setpoint', wrenches.append, 100)
    odom = probe.create_publisher(Odometry, 'odom', 100)
    updates = probe.create_publisher(String, 'formation_update', FORMATION_QOS)
    vehicle = load_vehicle(VEHICLE)
    hovering = RigidBodyState(
        position=np.zeros(3), velocity=np.zeros(3), rotation=np.eye(3), angular_velocity=np.zeros(3)
    )
    t = [0.0]

    def lift() -> float:
        """The controller's thrust (N, FLU z) answering the next odometry at rest on the setpoint."""
        t[0] += 0.005
        before = len(wrenches)
        odom.publish(rm.odometry_to_msg(hovering, rm.seconds_to_stamp(t[0]), rm.WORLD_FRAME, rm.BODY_FRAME))
        wait_until(lambda: len(wrenches) > before)
        return float(wrenches[-1].wrench.force.z)

    with spinning(ros_context, node, probe):
        wait_until(lambda: probe.count_subscribers(f'{namespace}/odom') == 1)
        assert lift() == pytest.approx(vehicle.total_mass * vehicle.gravity, rel=1e-9)
        start = FlightFormation(vehicle)
        updates.publish(String(data=change_message(start, [{'attach_payload': {'mass': 0.5}}])))
        expected = (vehicle.total_mass + 0.5) * vehicle.gravity  # at rest: the weight, whatever the gains
        wait_until(lambda: abs(lift() - expected) < 1e-6)
