"""The node boundary: an exception inside a callback of allocator_node, controller_node
or sim_node is counted and reported as ERROR on /diagnostics, and the node keeps answering.

The exceptions are injected in-process by replacing the core object a callback calls
(the allocator, the pose controller, the plant's command input) with one that raises."""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from node_testing import started  # noqa: E402

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]
PLANAR3 = REPO / 'config' / 'vehicles' / 'planar3.yaml'

#: Longest wait for a DDS condition (s).
WAIT = 20.0


class Injected(RuntimeError):
    """The fault the tests put into a callback."""


def _raise(*args: Any, **kwargs: Any) -> None:
    raise Injected('injected fault')


class Watcher:
    """Records messages of a few topics and the /diagnostics of one node."""

    def __init__(self, context, node_name: str, topics: dict[str, type]) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node

        self.node = Node('boundary_watcher', context=context)
        self.lock = threading.RLock()  # wait_for's conditions call count(), which locks too
        self.received: dict[str, list] = {name: [] for name in topics}
        self.diagnostics: list = []
        for name, kind in topics.items():
            self.node.create_subscription(kind, name, lambda m, n=name: self._add(self.received[n], m), 100)
        self.node.create_subscription(
            DiagnosticArray,
            '/diagnostics',
            lambda m: self._add(self.diagnostics, *[s for s in m.status if s.name.startswith(node_name)]),
            100,
        )

    def _add(self, bucket: list, *items: Any) -> None:
        with self.lock:
            bucket.extend(items)

    def count(self, topic: str) -> int:
        with self.lock:
            return len(self.received[topic])

    def wait_for(self, condition: Callable[[], bool], timeout: float = WAIT) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if condition():
                    return True
            time.sleep(0.01)
        return False

    def reported_failure(self, at_least: int) -> bool:
        """A diagnostics status at ERROR naming the injected fault, with the failures counted."""
        for status in self.diagnostics:
            values = {kv.key: kv.value for kv in status.values}
            if (
                status.level == status.ERROR
                and 'Injected' in values.get('last_callback_failure', '')
                and int(values['callback_failures']) >= at_least
            ):
                return True
        return False


@pytest.fixture
def spin(ros_context) -> Iterator[Callable[..., None]]:
    """Spin nodes on one executor thread until the test ends."""
    from rclpy.executors import SingleThreadedExecutor

    from modular_vtol_allocator.ros.node_main import spin_until_shutdown

    executor = SingleThreadedExecutor(context=ros_context)
    thread = threading.Thread(target=spin_until_shutdown, args=(executor,), daemon=True)  # a test may end the context
    nodes: list = []

    def add(*new: Any) -> None:
        for node in new:
            executor.add_node(node)
            nodes.append(node)
        if not thread.is_alive():
            thread.start()

    try:
        yield add
    finally:
        executor.shutdown()
        thread.join(timeout=5)
        for node in nodes:
            node.destroy_node()


def _wrench_msg(frd: np.ndarray, stamp) -> Any:
    from modular_vtol_allocator.ros.messages import wrench_to_msg

    return wrench_to_msg(frd, stamp, 'base_link')


def test_allocator_node_survives_a_failing_allocation(ros_context, spin, monkeypatch: pytest.MonkeyPatch) -> None:
    from geometry_msgs.msg import WrenchStamped
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray

    from modular_vtol_allocator.ros.allocator_node import AllocatorNode

    node = started(
        AllocatorNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('vehicle_file', Parameter.Type.STRING, str(PLANAR3)),
                Parameter('diagnostics_period', Parameter.Type.DOUBLE, 0.1),
                Parameter('setpoint_timeout', Parameter.Type.DOUBLE, 5.0),
            ],
        )
    )
    watcher = Watcher(ros_context, 'allocator_node', {'module_commands': Float64MultiArray})
    publisher = watcher.node.create_publisher(WrenchStamped, 'wrench_setpoint', 10)
    spin(node, watcher.node)
    target = node.vehicle.hover_wrench()
    monkeypatch.setattr(node.allocator, 'allocate', _raise)
    deadline = time.monotonic() + WAIT
    while node._guard.failures < 2 and time.monotonic() < deadline:
        publisher.publish(_wrench_msg(target, watcher.node.get_clock().now().to_msg()))
        watcher.wait_for(lambda: node._guard.failures >= 2, timeout=0.1)
    assert node._guard.failures >= 2
    assert watcher.wait_for(lambda: watcher.reported_failure(2))
    assert watcher.count('module_commands') == 0
    monkeypatch.undo()  # the node still answers
    deadline = time.monotonic() + WAIT
    while watcher.count('module_commands') == 0 and time.monotonic() < deadline:
        publisher.publish(_wrench_msg(target, watcher.node.get_clock().now().to_msg()))
        watcher.wait_for(lambda: watcher.count('module_commands') > 0, timeout=0.1)
    assert watcher.count('module_commands') > 0


def test_controller_node_survives_a_failing_control_step(ros_context, spin, monkeypatch: pytest.MonkeyPatch) -> None:
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_allocator.ros.controller_node import ControllerNode
    from modular_vtol_model.model.state import RigidBodyState

    node = started(
        ControllerNode(
            context=ros_context, parameter_overrides=[Parameter('vehicle_file', Parameter.Type.STRING, str(PLANAR3))]
        )
    )
    watcher = Watcher(ros_context, 'controller_node', {'wrench_setpoint': WrenchStamped})
    odom = watcher.node.create_publisher(Odometry, 'odom', 10)
    spin(node, watcher.node)
    state = RigidBodyState(position=np.zeros(3), velocity=np.zeros(3), rotation=np.eye(3), angular_velocity=np.zeros(3))
    stamp_s = [1.0]

    def send() -> None:
        stamp_s[0] += 0.01  # a new instant each time, so every message is a control step
        odom.publish(rm.odometry_to_msg(state, rm.seconds_to_stamp(stamp_s[0])))

    monkeypatch.setattr(node.controller, 'update', _raise)
    deadline = time.monotonic() + WAIT
    while node.guard.failures < 2 and time.monotonic() < deadline:
        send()
        watcher.wait_for(lambda: node.guard.failures >= 2, timeout=0.1)
    assert node.guard.failures >= 2 and watcher.count('wrench_setpoint') == 0
    assert watcher.wait_for(lambda: watcher.reported_failure(2), timeout=WAIT)  # diagnostics every second
    monkeypatch.undo()
    deadline = time.monotonic() + WAIT
    while watcher.count('wrench_setpoint') == 0 and time.monotonic() < deadline:
        send()
        watcher.wait_for(lambda: watcher.count('wrench_setpoint') > 0, timeout=0.1)
    with watcher.lock:
        assert watcher.received['wrench_setpoint'], 'controller_node stopped answering'
        assert all(np.isfinite(rm.wrench_from_msg(m)).all() for m in watcher.received['wrench_setpoint'])


def test_controller_node_never_publishes_non_finite_for_huge_odometry(ros_context, spin) -> None:
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_allocator.ros.controller_node import ControllerNode
    from modular_vtol_model.model.state import RigidBodyState

    node = started(
        ControllerNode(
            context=ros_context, parameter_overrides=[Parameter('vehicle_file', Parameter.Type.STRING, str(PLANAR3))]
        )
    )
    watcher = Watcher(ros_context, 'controller_node', {'wrench_setpoint': WrenchStamped})
    odom = watcher.node.create_publisher(Odometry, 'odom', 100)
    spin(node, watcher.node)
    level = RigidBodyState(position=np.zeros(3), velocity=np.zeros(3), rotation=np.eye(3), angular_velocity=np.zeros(3))
    deadline = time.monotonic() + WAIT
    k = 0
    while watcher.count('wrench_setpoint') == 0 and time.monotonic() < deadline:
        k += 1
        odom.publish(rm.odometry_to_msg(level, rm.seconds_to_stamp(1.0 + 0.01 * k)))
        watcher.wait_for(lambda: watcher.count('wrench_setpoint') > 0, timeout=0.1)
    assert watcher.count('wrench_setpoint') > 0
    integral = node.controller.integral.copy()
    huge = 1.7976931348623157e308
    for position, velocity in (
        ([huge, 0, 0], [0, 0, 0]),
        ([0, 0, 0], [-huge, huge, 0]),
        ([huge, -huge, huge], [huge, 0, 0]),
    ):
        k += 1
        state = RigidBodyState(
            position=np.array(position, float),
            velocity=np.array(velocity, float),
            rotation=np.eye(3),
            angular_velocity=np.zeros(3),
        )
        msg = rm.odometry_to_msg(level, rm.seconds_to_stamp(1.0 + 0.01 * k))
        p, v = msg.pose.pose.position, msg.twist.twist.linear
        p.x, p.y, p.z = (float(x) for x in state.position)
        v.x, v.y, v.z = (float(x) for x in state.velocity)
        odom.publish(msg)
    assert watcher.wait_for(lambda: node.rejected >= 3)
    np.testing.assert_array_equal(node.controller.integral, integral)
    with watcher.lock:
        assert all(np.isfinite(rm.wrench_from_msg(m)).all() for m in watcher.received['wrench_setpoint'])


def test_sim_node_survives_a_failing_command_input(ros_context, spin, monkeypatch: pytest.MonkeyPatch) -> None:
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray

    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_sim.ros.sim_node import SimNode

    node = started(
        SimNode(
            context=ros_context, parameter_overrides=[Parameter('vehicle_file', Parameter.Type.STRING, str(PLANAR3))]
        )
    )
    watcher = Watcher(ros_context, 'sim_node', {'odom': Odometry})
    commands = watcher.node.create_publisher(Float64MultiArray, 'module_commands', 10)
    spin(node, watcher.node)
    loop = threading.Thread(target=node.run, daemon=True)
    loop.start()
    try:
        hover = np.tile([node.vehicle.hover_thrust, 0.0, 0.0, 0.0], (node.vehicle.n_modules, 1))
        monkeypatch.setattr(node.plant, 'set_commands', _raise)
        deadline = time.monotonic() + WAIT
        while node.guard.failures < 2 and time.monotonic() < deadline:
            commands.publish(rm.module_commands_to_msg(hover))
            watcher.wait_for(lambda: node.guard.failures >= 2, timeout=0.1)
        assert node.guard.failures >= 2 and not node._started
        assert watcher.wait_for(lambda: watcher.reported_failure(2))
        monkeypatch.undo()
        deadline = time.monotonic() + WAIT
        while not node._started and time.monotonic() < deadline:
            commands.publish(rm.module_commands_to_msg(hover))
            watcher.wait_for(lambda: node._started, timeout=0.1)
        seen = watcher.count('odom')
        assert node._started and watcher.wait_for(
            lambda: watcher.count('odom') > seen + 10
        ), 'sim_node stopped publishing'
        with watcher.lock:
            assert all(np.isfinite(m.pose.pose.position.z) for m in watcher.received['odom'])
    finally:
        ros_context.try_shutdown()  # ends the plant loop
        loop.join(timeout=5)
