"""The managed nodes: allocator, controller, sim and bridge go through the ROS 2 lifecycle.

Unconfigured nodes have no topics; configure builds them (or refuses, naming why); only
active nodes take input and publish their outputs (the bridge sends nothing to an
autopilot before it is active); deactivate stops the outputs and activate starts them
again; the graph runner drives the transitions of node processes and names a node that
refuses one; diagnostics report each loop's rate against its expected rate.

Transitions are asked through each node's ``change_state`` service, as the runner and
``ros2 lifecycle set`` do, so they run on the node's executor between its callbacks.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent / 'mavlink'))
from harness import COMMAND_ROW, is_release, single_link_data, started_emulators  # noqa: E402
from node_testing import DDS_WAIT_S, spinning, wait_until  # noqa: E402

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
VEHICLE = REPO / 'config' / 'vehicles' / 'planar3.yaml'


class Probe:
    """A spinning test node: lifecycle transitions of other nodes, and what they publish."""

    def __init__(self, node: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.node = node
        #: Diagnostic name -> (stamp (s), status) of every array received.
        self.statuses: dict[str, list[tuple[float, Any]]] = {}
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)

    def _on_diagnostics(self, msg: Any) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        for status in msg.status:
            self.statuses.setdefault(status.name, []).append((stamp, status))

    def collect(self, msg_type: Any, topic: str) -> list[Any]:
        """Every message of ``topic``, in arrival order."""
        received: list[Any] = []
        self.node.create_subscription(msg_type, topic, received.append, 1000)
        return received

    def change_state(self, node_name: str, transition: str) -> bool:
        """Ask ``node_name`` (fully qualified) for ``transition``; whether it succeeded."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        client = self.node.create_client(ChangeState, f'{node_name}/change_state')
        try:
            wait_until(client.service_is_ready)
            answer = client.call_async(ChangeState.Request(transition=Transition(label=transition)))
            wait_until(answer.done)
            return bool(answer.result().success)
        finally:
            self.node.destroy_client(client)

    def reports(self, name: str, message: str, count: int = 1) -> Callable[[], bool]:
        """A condition: ``count`` diagnostics of ``name`` said ``message`` (from now on)."""
        start = len(self.statuses.get(name, []))
        return lambda: sum(s.message == message for _, s in self.statuses.get(name, [])[start:]) >= count


def value_of(status: Any, key: str) -> str:
    return next(v.value for v in status.values if v.key == key)


@contextmanager
def probed(context: Any, namespace: str, *nodes: Any) -> Iterator[Probe]:
    import rclpy

    probe = Probe(rclpy.create_node('lifecycle_probe', namespace=namespace, context=context))
    with spinning(context, probe.node, *nodes):
        yield probe


def test_allocator_takes_and_publishes_only_while_active(ros_context) -> None:
    from geometry_msgs.msg import WrenchStamped
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray

    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_allocator.ros.allocator_node import AllocatorNode
    from modular_vtol_model import load_vehicle

    namespace = '/lifecycle_allocator'
    name = f'{namespace}/allocator_node'
    node = AllocatorNode(
        context=ros_context, namespace=namespace, parameter_overrides=[Parameter('vehicle_file', value=str(VEHICLE))]
    )
    hover = rm.wrench_to_msg(load_vehicle(VEHICLE).hover_wrench(), rm.seconds_to_stamp(0.0), rm.BODY_FRAME + '_frd')
    with probed(ros_context, namespace, node) as probe:
        commands = probe.collect(Float64MultiArray, 'module_commands')
        setpoints = probe.node.create_publisher(WrenchStamped, 'wrench_setpoint', 100)
        assert node.lifecycle_state == 'unconfigured'
        assert probe.node.count_publishers(f'{namespace}/module_commands') == 0
        assert probe.node.count_subscribers(f'{namespace}/wrench_setpoint') == 0

        assert probe.change_state(name, 'configure')
        assert node.lifecycle_state == 'inactive'
        wait_until(lambda: probe.node.count_subscribers(f'{namespace}/wrench_setpoint') == 1)
        for _ in range(10):
            setpoints.publish(hover)
        wait_until(lambda: node.inputs_ignored == 10)
        wait_until(probe.reports('allocator_node: allocation', 'inactive: outputs stopped'))
        assert commands == []

        def answered(count: int) -> None:
            """Send setpoints until ``count`` commands have come back, one answer at a time."""
            while len(commands) < count:
                before = len(commands)
                setpoints.publish(hover)
                wait_until(lambda before=before: len(commands) > before)

        assert probe.change_state(name, 'activate')
        answered(5)
        assert probe.change_state(name, 'deactivate')  # nothing is in flight: every answer is in
        taken = len(commands)
        for _ in range(10):
            setpoints.publish(hover)
        wait_until(lambda: node.inputs_ignored == 20)
        wait_until(probe.reports('allocator_node: allocation', 'inactive: outputs stopped'))
        assert len(commands) == taken

        assert probe.change_state(name, 'activate')  # and once more
        answered(taken + 3)
        assert probe.change_state(name, 'deactivate')
        assert probe.change_state(name, 'cleanup')
        assert node.lifecycle_state == 'unconfigured'
        wait_until(lambda: probe.node.count_subscribers(f'{namespace}/wrench_setpoint') == 0)


def test_configure_refuses_a_bad_vehicle_file_and_names_it(ros_context, tmp_path) -> None:
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros.controller_node import ControllerNode
    from modular_vtol_model.errors import ConfigError

    missing = tmp_path / 'missing.yaml'
    namespace = '/lifecycle_refusal'
    node = ControllerNode(
        context=ros_context, namespace=namespace, parameter_overrides=[Parameter('vehicle_file', value=str(missing))]
    )
    with probed(ros_context, namespace, node) as probe:
        assert not probe.change_state(f'{namespace}/controller_node', 'configure')
        assert node.lifecycle_state == 'unconfigured'
        assert isinstance(node.refusal, ConfigError) and str(missing) in str(node.refusal)
        assert not probe.change_state(f'{namespace}/controller_node', 'activate')  # not from unconfigured
        assert probe.node.count_publishers(f'{namespace}/wrench_setpoint') == 0


def test_sim_and_controller_run_only_while_active(ros_context) -> None:
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros.allocator_node import AllocatorNode
    from modular_vtol_allocator.ros.controller_node import ControllerNode
    from modular_vtol_sim.ros.sim_node import SimNode

    namespace = '/lifecycle_loop'
    vehicle = [Parameter('vehicle_file', value=str(VEHICLE))]
    sim = SimNode(context=ros_context, namespace=namespace, parameter_overrides=vehicle)
    controller = ControllerNode(context=ros_context, namespace=namespace, parameter_overrides=vehicle)
    allocator = AllocatorNode(context=ros_context, namespace=namespace, parameter_overrides=vehicle)
    loop = threading.Thread(target=sim.run, daemon=True)
    with probed(ros_context, namespace, sim, controller, allocator) as probe:
        odom = probe.collect(Odometry, 'odom')
        wrenches = probe.collect(WrenchStamped, 'wrench_setpoint')
        loop.start()
        names = [f'{namespace}/{n}' for n in ('sim_node', 'controller_node', 'allocator_node')]
        for name in names:
            assert probe.change_state(name, 'configure')
        wait_until(probe.reports('sim_node: plant', 'inactive: outputs stopped'))
        assert odom == [] and sim.plant.steps == 0
        for name in names:
            assert probe.change_state(name, 'activate')
        wait_until(lambda: len(wrenches) > 5 and sim.plant.steps > 0)  # the loop is closed and flying

        assert probe.change_state(names[0], 'deactivate')
        wait_until(probe.reports('sim_node: plant', 'inactive: outputs stopped'))
        held = (len(odom), sim.plant.steps, sim.plant.time)
        wait_until(probe.reports('sim_node: plant', 'inactive: outputs stopped'))  # one more second
        assert (len(odom), sim.plant.steps, sim.plant.time) == held

        assert probe.change_state(names[0], 'activate')  # flies on from the held state
        wait_until(lambda: sim.plant.time > held[2] and len(odom) > held[0])
        for name in names:
            assert probe.change_state(name, 'deactivate')
    loop.join(timeout=DDS_WAIT_S)


def test_bridge_sends_nothing_until_active_and_releases_on_deactivate(ros_context, tmp_path) -> None:
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray

    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_allocator.ros.mavlink_bridge_node import MavlinkBridgeNode

    namespace = '/lifecycle_bridge'
    name = f'{namespace}/mavlink_bridge'
    with started_emulators() as emulators:
        autopilot = emulators(heartbeat_rate=20.0, rc_override_time=30.0)
        map_file = tmp_path / 'map.yaml'
        link = single_link_data(f'udpout:127.0.0.1:{autopilot.port}', 'ardupilot_rc_override', failsafe='release')
        map_file.write_text(yaml.safe_dump(link))
        node = MavlinkBridgeNode(
            context=ros_context,
            namespace=namespace,
            parameter_overrides=[
                Parameter('output_map_file', value=str(map_file)),
                Parameter('heartbeat_period', value=0.05),
                Parameter('diagnostics_period', value=0.1),
                Parameter('command_timeout', value=5.0),
            ],
        )
        status = 'mavlink_bridge: callbacks'
        with probed(ros_context, namespace, node) as probe:
            commands = probe.node.create_publisher(Float64MultiArray, 'module_commands', 10)
            assert probe.change_state(name, 'configure')
            # ten diagnostics periods = twenty heartbeat periods: not one message left
            wait_until(probe.reports(status, 'inactive: nothing sent to the autopilots', count=10))
            assert autopilot.counters.received == 0

            assert probe.change_state(name, 'activate')
            wait_until(lambda: autopilot.counters.gcs_heartbeats > 0)
            message = rm.module_commands_to_msg(np.array([COMMAND_ROW]))
            wait_until(lambda: autopilot.counters.overrides > 0, action=lambda: commands.publish(message))
            with autopilot.lock:
                assert not is_release(autopilot.override_log[-1][1], 4)

            assert probe.change_state(name, 'deactivate')

            def released() -> bool:
                with autopilot.lock:
                    return is_release(autopilot.override_log[-1][1], 4)

            wait_until(released)  # the failsafe went out last
            received = autopilot.counters.received
            wait_until(probe.reports(status, 'inactive: nothing sent to the autopilots', count=10))
            assert autopilot.counters.received == received

            assert probe.change_state(name, 'activate')  # the links open again
            wait_until(lambda: autopilot.counters.received > received)


def test_runner_brings_managed_processes_up_and_names_a_refusal(ros_context, tmp_path) -> None:
    import rclpy

    from modular_vtol_sim.ros.graph import Graph, GraphError, NodeSpec

    good = NodeSpec(
        'modular_vtol_allocator', 'allocator_node', 'allocator_node', {'vehicle_file': str(VEHICLE)}, managed=True
    )
    bad = NodeSpec(
        'modular_vtol_allocator',
        'controller_node',
        'controller_node',
        {'vehicle_file': str(tmp_path / 'nowhere.yaml')},
        managed=True,
    )
    log = tmp_path / 'graph.log'
    probe = rclpy.create_node('runner_probe', context=ros_context)
    with spinning(ros_context, probe), open(log, 'w', encoding='utf-8') as stream:
        with Graph([good], '/lifecycle_runner_good', tmp_path / 'good', log=stream) as graph:
            assert probe.count_publishers('/lifecycle_runner_good/module_commands') == 0
            graph.bring_up(probe, DDS_WAIT_S)
            wait_until(lambda: probe.count_publishers('/lifecycle_runner_good/module_commands') == 1)
        with Graph([good, bad], '/lifecycle_runner_bad', tmp_path / 'bad', log=stream) as graph:
            with pytest.raises(GraphError) as refused:
                graph.bring_up(probe, DDS_WAIT_S)
            assert graph.exited() == []  # refused, not crashed
    text = str(refused.value)
    assert text.startswith('controller_node refused to configure: ') and 'nowhere.yaml' in text, text
    assert 'allocator_node' not in text


def test_diagnostics_report_the_loop_rate_against_the_expected_rate(ros_context) -> None:
    from geometry_msgs.msg import WrenchStamped
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_allocator.ros.allocator_node import AllocatorNode
    from modular_vtol_model import load_vehicle

    namespace = '/lifecycle_rate'
    node = AllocatorNode(
        context=ros_context,
        namespace=namespace,
        parameter_overrides=[
            Parameter('vehicle_file', value=str(VEHICLE)),
            Parameter('use_sim_time', value=True),
            Parameter('expected_rate', value=200.0),
            Parameter('diagnostics_period', value=0.25),
        ],
    )
    wrench = load_vehicle(VEHICLE).hover_wrench()
    with probed(ros_context, namespace, node) as probe:
        commands = probe.collect(Float64MultiArray, 'module_commands')
        setpoints = probe.node.create_publisher(WrenchStamped, 'wrench_setpoint', 100)
        clock = probe.node.create_publisher(Clock, '/clock', 100)
        assert probe.change_state(f'{namespace}/allocator_node', 'configure')
        assert probe.change_state(f'{namespace}/allocator_node', 'activate')
        wait_until(lambda: probe.node.count_subscribers('/clock') >= 1)
        status_name = 'allocator_node: allocation'
        start = [0.0]

        def fly(rate: float, seconds: float) -> Any:
            """Setpoints at ``rate`` Hz of sim time for ``seconds``, each answered before the
            next; the diagnostics the node stamped at the end of the flight."""
            steps = round(rate * seconds)
            for k in range(1, steps + 1):
                now = start[0] + k / rate
                stamp = rm.seconds_to_stamp(now)
                clock.publish(Clock(clock=stamp))
                wait_until(lambda now=now: abs(node.get_clock().now().nanoseconds * 1e-9 - now) < 1e-6)
                before = len(commands)
                setpoints.publish(rm.wrench_to_msg(wrench, stamp, rm.BODY_FRAME + '_frd'))
                wait_until(lambda before=before: len(commands) > before)
            start[0] += steps / rate
            end = start[0]
            wait_until(lambda: any(abs(t - end) < 1e-6 for t, _ in probe.statuses.get(status_name, [])))
            return next(s for t, s in reversed(probe.statuses[status_name]) if abs(t - end) < 1e-6)

        slow = fly(50.0, 1.5)  # diagnostics every 0.25 s of sim time, one at 1.5 s
        assert float(value_of(slow, 'loop_rate_hz')) == pytest.approx(50.0, abs=1.0)
        assert float(value_of(slow, 'expected_rate_hz')) == 200.0
        assert slow.level == slow.WARN and 'expected 200 Hz' in slow.message, slow.message
        fast = fly(200.0, 1.5)
        assert float(value_of(fast, 'loop_rate_hz')) == pytest.approx(200.0, abs=1.0)
        assert fast.level == fast.OK, fast.message


def test_run_stops_and_names_a_node_that_refuses_to_configure(tmp_path) -> None:
    """`modular-vtol run` with a controller gain file the controller refuses: exit 2, one
    line naming the node, the transition and the controller's reason; no node left."""
    import shutil
    import subprocess

    params = tmp_path / 'params'
    shutil.copytree(REPO / 'config' / 'params', params)
    gains = yaml.safe_load((params / 'controller.yaml').read_text())
    gains['/**']['ros__parameters']['position']['kp'] = [-1.0, 2.0, 2.0]
    (params / 'controller.yaml').write_text(yaml.safe_dump(gains))
    result = subprocess.run(
        [
            str(Path(sys.prefix) / 'bin' / 'modular-vtol'),
            'run',
            str(VEHICLE),
            '--duration',
            '1',
            '--params-dir',
            str(params),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2, result.stderr
    assert result.stdout == ''
    lines = [line for line in result.stderr.splitlines() if 'refused to configure' in line]
    assert len(lines) == 1 and 'controller_node refused to configure:' in lines[0] and '>= 0' in lines[0], result.stderr
    assert 'Traceback' not in result.stderr
