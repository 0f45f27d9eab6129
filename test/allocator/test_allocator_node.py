"""allocator_node over DDS (loopback-only namespace): setpoints in, commands and diagnostics out."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from node_testing import interrupt, spinning, started  # noqa: E402

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]
PARAMS = REPO / 'config' / 'params' / 'allocator.yaml'
VEHICLE = REPO / 'config' / 'vehicles' / 'planar3.yaml'
EXECUTABLE = REPO / '.venv' / 'lib' / 'modular_vtol_allocator' / 'allocator_node'

#: Longest wait for a message over loopback DDS (s): discovery takes ~0.1-1 s.
WAIT = 10.0


class Probe:
    """A test node: publishes wrench setpoints, records module_commands, achieved_wrench, /diagnostics."""

    def __init__(self, context) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rclpy.node import Node
        from std_msgs.msg import Float64MultiArray

        self.node = Node('allocator_probe', context=context)
        self.commands: list = []
        self.achieved: list = []
        self.diagnostics: list = []
        self.lock = threading.Lock()
        self.setpoints = self.node.create_publisher(WrenchStamped, 'wrench_setpoint', 10)
        self.node.create_subscription(Float64MultiArray, 'module_commands', lambda m: self._add(self.commands, m), 10)
        self.node.create_subscription(WrenchStamped, 'achieved_wrench', lambda m: self._add(self.achieved, m), 10)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: self._add(self.diagnostics, m), 10)

    def _add(self, bucket: list, msg) -> None:
        with self.lock:
            bucket.append(msg)

    def send(self, wrench, frame: str = 'base_link') -> None:
        from geometry_msgs.msg import WrenchStamped

        msg = WrenchStamped()
        msg.header.frame_id = frame
        msg.header.stamp = self.node.get_clock().now().to_msg()
        f, t = msg.wrench.force, msg.wrench.torque
        f.x, f.y, f.z, t.x, t.y, t.z = (float(v) for v in wrench)
        self.setpoints.publish(msg)

    def wait_for(self, condition: Callable[[], bool], timeout: float = WAIT) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                if condition():
                    return True
            time.sleep(0.01)
        return False

    def last_diagnostic_values(self) -> dict[str, str]:
        with self.lock:
            status = self.diagnostics[-1].status[0]
        return {kv.key: kv.value for kv in status.values} | {'_level': status.level, '_message': status.message}


def _flu(wrench_frd: np.ndarray) -> np.ndarray:
    return np.array([wrench_frd[0], -wrench_frd[1], -wrench_frd[2], wrench_frd[3], -wrench_frd[4], -wrench_frd[5]])


def _commands(msg) -> np.ndarray:
    return np.asarray(msg.data).reshape(msg.layout.dim[0].size, msg.layout.dim[1].size)


@pytest.fixture
def running(ros_context) -> Iterator[tuple]:
    """The node in-process with a probe, both spun by one executor thread."""
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros.allocator_node import AllocatorNode

    node = started(
        AllocatorNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('vehicle_file', Parameter.Type.STRING, str(VEHICLE)),
                Parameter('setpoint_timeout', Parameter.Type.DOUBLE, 0.3),
                Parameter('diagnostics_period', Parameter.Type.DOUBLE, 0.1),
            ],
        )
    )
    probe = Probe(ros_context)
    with spinning(ros_context, node, probe.node):
        yield node, probe


def test_setpoints_give_commands_and_diagnostics(running) -> None:
    from modular_vtol_allocator.allocation.allocator import Allocator
    from modular_vtol_model import load_vehicle

    node, probe = running
    vehicle = load_vehicle(VEHICLE)
    target = vehicle.hover_wrench() + np.array([0.4, -0.2, -1.0, 0.05, 0.02, -0.01])
    expected = Allocator(vehicle, 'fa').allocate(target)

    def got_match() -> bool:
        return any(np.allclose(_commands(m), expected.commands, atol=1e-6) for m in probe.commands)

    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline and not probe.wait_for(got_match, timeout=0.05):
        probe.send(_flu(target))
    assert probe.wait_for(got_match)
    msg = next(m for m in probe.commands if np.allclose(_commands(m), expected.commands, atol=1e-6))
    assert [d.label for d in msg.layout.dim] == ['modules', 'thrust,vane_x,vane_y,vane_z']
    assert [d.size for d in msg.layout.dim] == [3, 4]
    assert probe.wait_for(lambda: any(np.isclose(m.wrench.force.z, -target[2], atol=1e-6) for m in probe.achieved))
    assert probe.wait_for(
        lambda: any(
            s.values and any(kv.key == 'solve_time_us' for kv in s.values) for d in probe.diagnostics for s in d.status
        )
    )
    values = probe.last_diagnostic_values()
    assert {'status', 'residual', 'solve_time_us', 'active_limits', 'rejected_setpoints'} <= set(values)

    # the _frd twin of the body frame is accepted as is
    probe.send(target, frame='base_link_frd')
    assert probe.wait_for(
        lambda: sum(np.allclose(_commands(m), expected.commands, atol=1e-6) for m in probe.commands) >= 2
    )


def test_watchdog_publishes_hover_and_warns(running) -> None:
    from diagnostic_msgs.msg import DiagnosticStatus

    node, probe = running
    hover = node.allocator.hover_commands()
    target = node.vehicle.hover_wrench() + np.array([0.0, 0.0, -0.5, 0.0, 0.0, 0.0])
    from modular_vtol_allocator.allocation.allocator import Allocator

    expected = Allocator(node.vehicle).allocate(target).commands  # a setpoint first: nothing is published before one
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline and not probe.wait_for(
        lambda: any(np.allclose(_commands(m), expected, atol=1e-6) for m in probe.commands), timeout=0.05
    ):
        probe.send(_flu(target))
    assert probe.wait_for(lambda: any(np.allclose(_commands(m), hover, atol=1e-9) for m in probe.commands))
    assert probe.wait_for(
        lambda: any(
            s.level == DiagnosticStatus.WARN and 'no valid setpoint' in s.message
            for d in probe.diagnostics
            for s in d.status
        )
    )
    values = probe.last_diagnostic_values()
    assert int(values['watchdog_timeouts']) >= 1


def test_nan_and_wrong_frame_are_rejected_and_last_output_held(running) -> None:
    node, probe = running
    vehicle = node.vehicle
    target = vehicle.hover_wrench() + np.array([0.0, 0.0, -0.5, 0.0, 0.05, 0.0])
    node.set_parameters([__import__('rclpy').parameter.Parameter('setpoint_timeout', value=5.0)])
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline and not probe.commands:
        probe.send(_flu(target))
        time.sleep(0.05)
    assert probe.wait_for(lambda: len(probe.commands) > 0)
    # One marker setpoint, then wait for its commands: setpoints and commands each go
    # through one reliable writer-reader pair, in order, so every earlier answer is in.
    from modular_vtol_allocator.allocation.allocator import Allocator

    marker = target + np.array([0.0, 0.0, -0.2, 0.0, 0.0, 0.0])
    expected = Allocator(vehicle).allocate(marker).commands
    probe.send(_flu(marker))
    assert probe.wait_for(lambda: np.allclose(_commands(probe.commands[-1]), expected, atol=1e-6))
    with probe.lock:
        before = len(probe.commands)
        good = _commands(probe.commands[-1])
    probe.send([math.nan, 0, 0, 0, 0, 0])
    probe.send([0, 0, math.inf, 0, 0, 0])
    probe.send(_flu(target), frame='odom')
    assert probe.wait_for(lambda: node._rejected >= 3)
    assert probe.wait_for(
        lambda: any(
            s.values and dict((kv.key, kv.value) for kv in s.values).get('rejected_setpoints') == '3'
            for d in probe.diagnostics
            for s in d.status
        )
    )
    with probe.lock:
        assert len(probe.commands) == before
        assert all(np.all(np.isfinite(m.data)) for m in probe.commands)
    np.testing.assert_allclose(_commands(probe.commands[-1]), good)
    assert "frame 'odom'" in probe.last_diagnostic_values()['last_rejection']


def test_parameters_validated_and_failed_modules_change_at_run_time(running) -> None:
    from rclpy.parameter import Parameter

    node, probe = running
    result = node.set_parameters([Parameter('mode', Parameter.Type.STRING, 'xy')])[0]
    assert not result.successful and "mode must be 'fa' or 'vt'" in result.reason
    result = node.set_parameters([Parameter('failed_modules', Parameter.Type.INTEGER_ARRAY, [7])])[0]
    assert not result.successful and 'out of range' in result.reason
    assert node.set_parameters([Parameter('failed_modules', Parameter.Type.INTEGER_ARRAY, [1])])[0].successful
    assert node.allocator.failed_modules == (1,)
    assert node.set_parameters([Parameter('mode', Parameter.Type.STRING, 'vt')])[0].successful
    assert str(node.allocator.mode) == 'vt' and node.allocator.failed_modules == (1,)


def test_executable_runs_as_a_separate_process(ros_context) -> None:
    from modular_vtol_model import load_vehicle

    assert EXECUTABLE.exists(), 'run scripts/setup-venv first'
    process = subprocess.Popen(
        [
            str(EXECUTABLE),
            '--ros-args',
            '-p',
            'autostart:=true',
            '--params-file',
            str(PARAMS),
            '-p',
            f'vehicle_file:={VEHICLE}',
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=os.environ.copy(),
    )
    probe = Probe(ros_context)
    try:
        with spinning(ros_context, probe.node):
            vehicle = load_vehicle(VEHICLE)
            target = vehicle.hover_wrench() + np.array([0.0, 0.0, -0.8, 0.02, 0.0, 0.0])
            thrust = (-target[2]) / 3

            def got() -> bool:
                return any(abs(_commands(m)[:, 0].mean() - thrust) < 1e-6 for m in probe.commands)

            deadline = time.monotonic() + 3 * WAIT
            while time.monotonic() < deadline and not probe.wait_for(got, timeout=0.05):
                probe.send(_flu(target))
            assert probe.wait_for(got), 'no commands from the allocator_node process'
    finally:
        output = interrupt(process)
    assert process.returncode == 0, output[-2000:]


def test_unknown_executor_is_a_configuration_error(ros_context) -> None:
    """The read-only ``executor`` parameter is checked at start-up: exit status 2, one FATAL line."""
    process = subprocess.run(
        [
            str(EXECUTABLE),
            '--ros-args',
            '-p',
            'autostart:=true',
            '--params-file',
            str(PARAMS),
            '-p',
            f'vehicle_file:={VEHICLE}',
            '-p',
            'executor:=multi',
        ],
        cwd=REPO,
        capture_output=True,
        env=os.environ.copy(),
        timeout=3 * WAIT,
    )
    output = (process.stdout + process.stderr).decode(errors='replace')
    assert process.returncode == 2, output[-2000:]
    assert 'executor must be one of events, single' in output


def test_implausibility_bounds_force_and_torque_magnitudes() -> None:
    from modular_vtol_allocator.ros.allocator_node import implausibility

    assert implausibility(np.array([3.0, 4.0, 0.0, 0.0, 0.0, 0.0]), 5.0, 1.0) == ''  # |f| = 5 exactly
    assert 'implausible force' in implausibility(np.array([3.0, 4.0, 0.1, 0.0, 0.0, 0.0]), 5.0, 1.0)
    assert 'implausible torque' in implausibility([0.0, 0.0, 0.0, 0.6, 0.0, 0.8001], 5.0, 1.0)
    # the largest float alone: no overflow, its magnitude is reported as the lower bound
    reason = implausibility(np.array([-1.7e308, 1.7e308, 1.7e308, 0.0, 0.0, 0.0]), 1e3, 1e3)
    assert reason.startswith('implausible force: |force| >= 1.7e+308 N')
    # huge limits: the norm of large components must not overflow into a rejection
    assert implausibility(np.array([1e200, 1e200, 1e200, 0.0, 0.0, 0.0]), 1e201, 1.0) == ''
    rng = np.random.default_rng(3)
    for wrench in rng.normal(scale=20.0, size=(200, 6)):
        force, torque = np.linalg.norm(wrench[:3]), np.linalg.norm(wrench[3:])
        assert (implausibility(wrench, 25.0, 30.0) == '') == (force <= 25.0 and torque <= 30.0)


def test_setpoint_path_follows_parameter_changes(ros_context) -> None:
    """The frame and plausibility limit the setpoint path reads per message follow a
    parameter change (the callback called directly, no DDS traffic needed)."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros.allocator_node import AllocatorNode

    node = started(
        AllocatorNode(
            context=ros_context, parameter_overrides=[Parameter('vehicle_file', Parameter.Type.STRING, str(VEHICLE))]
        )
    )
    try:
        force_bound, _ = node.allocator.attainable_magnitude_bounds()

        def setpoint(frame: str, fz_up: float) -> WrenchStamped:
            msg = WrenchStamped()
            msg.header.frame_id = frame
            msg.wrench.force.z = fz_up
            return msg

        hover_up = float(-node.vehicle.hover_wrench()[2])
        node._on_setpoint(setpoint('base_link', hover_up))
        assert node._rejected == 0 and node._last_result is not None
        node._on_setpoint(setpoint('body', hover_up))
        assert node._rejected == 1
        assert node.set_parameters([Parameter('body_frame', Parameter.Type.STRING, 'body')])[0].successful
        node._on_setpoint(setpoint('body', hover_up))
        node._on_setpoint(setpoint('body_frd', -hover_up))
        assert node._rejected == 1
        node._on_setpoint(setpoint('base_link', hover_up))
        assert node._rejected == 2 and "frame 'base_link'" in node._last_rejection
        # twice the force bound: plausible at scale 10, implausible at scale 1
        node._on_setpoint(setpoint('body', 2 * force_bound))
        assert node._implausible == 0
        assert node.set_parameters([Parameter('max_setpoint_scale', Parameter.Type.DOUBLE, 1.0)])[0].successful
        node._on_setpoint(setpoint('body', 2 * force_bound))
        assert node._implausible == 1 and 'implausible force' in node._last_rejection
        assert not node.set_parameters([Parameter('max_setpoint_scale', Parameter.Type.DOUBLE, -1.0)])[0].successful
        node._on_setpoint(setpoint('body', 2 * force_bound))
        assert node._implausible == 2
    finally:
        node.destroy_node()
