"""Hostile input to the allocator: the core at every finite magnitude, the CLI, and the
node's plausibility bound, rejection counting in bursts and output failsafe over DDS."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / 'allocator'))
sys.path.insert(0, str(Path(__file__).parents[1]))
from allocator_reference import least_squares_solution  # noqa: E402
from node_testing import interrupt, spinning, started  # noqa: E402

from modular_vtol_allocator.allocation import allocator as allocator_module  # noqa: E402
from modular_vtol_allocator.allocation.allocator import (  # noqa: E402
    CASCADE_METHOD,
    FALLBACK_METHOD,
    AllocationMode,
    AllocationStatus,
    Allocator,
)
from modular_vtol_allocator.allocation.kernels import SOLVE_FAILED  # noqa: E402
from modular_vtol_allocator.allocation.priorities import ALLOCATED_COMPONENTS  # noqa: E402
from modular_vtol_model import load_vehicle  # noqa: E402
from modular_vtol_model.errors import ModelError  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
VEHICLES = REPO / 'config' / 'vehicles'
PLANAR3 = VEHICLES / 'planar3.yaml'
CLI = REPO / '.venv' / 'bin' / 'modular-vtol'
LARGEST = sys.float_info.max
SUBNORMAL = 5e-324

#: Longest wait for a DDS condition (s): discovery takes ~0.1-1 s, a loaded machine more.
WAIT = 20.0

#: Slack on the failsafe's timing (s): the watchdog fires every 10 ms, DDS delivery and a
#: loaded 2-core machine add scheduling delays of tens of milliseconds.
TIMING_TOLERANCE = 0.3


def _hostile_wrenches(hover: np.ndarray, rng: np.random.Generator, random_count: int) -> list[np.ndarray]:
    """The largest float in each component and sign, everything at once, huge mixed with
    tiny, subnormals, -0.0, and random log-uniform magnitudes 1e-300..1e308."""
    wrenches = []
    for i, sign in itertools.product(range(6), (1.0, -1.0)):
        w = hover.copy()
        w[i] = sign * LARGEST
        wrenches.append(w)
    for signs in itertools.product((1.0, -1.0), repeat=3):
        wrenches.append(np.concatenate([np.array(signs) * LARGEST, np.array(signs[::-1]) * LARGEST]))
    wrenches.append(np.array([LARGEST, SUBNORMAL, -0.0, 1e-300, -LARGEST, 0.0]))
    wrenches.append(np.array([-0.0, -0.0, -0.0, -0.0, -0.0, -0.0]))
    wrenches.append(np.array([SUBNORMAL, -SUBNORMAL, hover[2], SUBNORMAL, 0.0, -0.0]))
    wrenches.append(np.array([1e-300, 1e300, -1e-300, 1e150, -1e308, 1e-10]))
    for _ in range(random_count):
        magnitude = 10.0 ** rng.uniform(-300.0, 308.0, 6)
        wrenches.append(rng.choice([-1.0, 1.0], 6) * magnitude)
    return wrenches


@pytest.mark.parametrize('name', ['single', 'stacked2', 'planar2', 'planar3'])
@pytest.mark.parametrize('mode', list(AllocationMode))
def test_core_never_raises_and_stays_finite_in_the_box(name: str, mode: AllocationMode) -> None:
    vehicle = load_vehicle(VEHICLES / f'{name}.yaml')
    allocator = Allocator(vehicle, mode)
    lower, upper = vehicle.wrench_box()
    rows = list(ALLOCATED_COMPONENTS[mode])
    for target in _hostile_wrenches(vehicle.hover_wrench(), np.random.default_rng(7), 60):
        result = allocator.allocate(target)
        w = result.module_wrenches
        assert np.isfinite(result.commands).all() and np.isfinite(result.achieved_wrench).all(), target
        assert np.all(w >= lower) and np.all(w <= upper), target
        np.testing.assert_allclose(result.achieved_wrench, vehicle.fa_matrix @ w, atol=1e-9)
        assert math.isfinite(result.residual) and result.residual >= 0
        if np.abs(target[rows]).max() > 1e6:  # far beyond any prototype's reach
            # out_of_range when the huge components are ones B cannot make at all
            assert result.status is AllocationStatus.SATURATED or (
                result.status is AllocationStatus.OUT_OF_RANGE and result.unreachable
            )


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_core_rejects_non_finite_input(bad: float) -> None:
    vehicle = load_vehicle(PLANAR3)
    allocator = Allocator(vehicle)
    for i in (0, 5):
        target = vehicle.hover_wrench()
        target[i] = bad
        with pytest.raises(ModelError, match='finite'):
            allocator.allocate(target)
    assert allocator.allocate(vehicle.hover_wrench()).status is AllocationStatus.EXACT


def _reach(vehicle) -> float:
    """Largest deviation of one wrench component about the box centre (N or N m)."""
    lower, upper = vehicle.wrench_box()
    return float((np.abs(vehicle.fa_matrix) @ ((upper - lower) / 2)).max())


@pytest.mark.parametrize('name', ['stacked2', 'planar3'])
def test_huge_targets_answer_like_the_unscaled_reference(name: str) -> None:
    """Saturated torque level: lsq_linear's optimum of the unscaled target at 3 x the
    pull-in bound (3000 x the reach, still well conditioned) is what the allocator answers
    there and at every larger magnitude up to the largest float; inside the bound (30 x
    the reach) it agrees with lsq_linear too."""
    vehicle = load_vehicle(VEHICLES / f'{name}.yaml')
    lower, upper = vehicle.wrench_box()
    b = vehicle.fa_matrix
    torque_rows = [3, 4, 5]
    centre = b @ ((lower + upper) / 2)
    reach = _reach(vehicle)
    rng = np.random.default_rng(11)
    for _ in range(20):
        direction = rng.normal(size=6)
        direction /= np.abs(direction).max()
        for inside in (30.0 * reach, 900.0 * reach):
            target = centre + inside * direction
            reference = b[torque_rows] @ least_squares_solution(b[torque_rows], target[torque_rows], lower, upper)
            np.testing.assert_allclose(
                Allocator(vehicle).allocate(target).achieved_wrench[torque_rows], reference, atol=2e-3
            )
        beyond = centre + 3000.0 * reach * direction
        reference = b[torque_rows] @ least_squares_solution(b[torque_rows], beyond[torque_rows], lower, upper)
        for magnitude in (3000.0 * reach, 1e30, 1e200, LARGEST):
            allocator = Allocator(vehicle)
            result = allocator.allocate(centre + magnitude * direction if magnitude < 1e300 else magnitude * direction)
            assert result.status is AllocationStatus.SATURATED
            np.testing.assert_allclose(
                result.achieved_wrench[torque_rows], reference, atol=2e-3, err_msg=str(magnitude)
            )


def test_a_huge_force_keeps_an_attainable_torque_exact() -> None:
    """Priorities survive the pull-in: a force near the largest float does not make the
    allocator give up a small torque of the more important level."""
    vehicle = load_vehicle(PLANAR3)
    target = vehicle.hover_wrench() + np.array([LARGEST, -1e300, 0.0, 0.05, -0.03, 0.02])
    result = Allocator(vehicle).allocate(target)
    np.testing.assert_allclose(result.achieved_wrench[3:], target[3:], atol=1e-6)
    assert result.achieved_wrench[0] > 0  # lateral force saturated towards +x


def test_fallback_when_every_solver_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    vehicle = load_vehicle(PLANAR3)
    allocator = Allocator(vehicle)
    lower, upper = vehicle.wrench_box()

    real = allocator_module.cascade_allocation

    def broken(*args):  # the compiled solve gives a non-finite point
        real(*args)
        return SOLVE_FAILED

    monkeypatch.setattr(allocator_module, 'cascade_allocation', broken)
    result = allocator.allocate(vehicle.hover_wrench() + np.array([50.0, 0, 0, 0, 0, 0]))
    assert result.method == FALLBACK_METHOD and result.status is AllocationStatus.SATURATED
    assert np.isfinite(result.commands).all()
    assert np.all(result.module_wrenches >= lower) and np.all(result.module_wrenches <= upper)
    monkeypatch.undo()
    again = allocator.allocate(vehicle.hover_wrench() + np.array([50.0, 0, 0, 0, 0, 0]))
    assert again.method == CASCADE_METHOD and again.achieved_wrench[0] > result.achieved_wrench[0] - 1e-9


# ----- the CLI ------------------------------------------------------------------------------
def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(CLI), 'allocate', str(PLANAR3), *args], capture_output=True, text=True, timeout=120)


def test_cli_answers_the_largest_float_saturated() -> None:
    done = _cli('--json', '--wrench', repr(LARGEST), '0', '-44.13', '0', '0', '0')
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report['status'] == 'saturated'
    assert all(math.isfinite(v) for row in report['commands'] for v in row)


@pytest.mark.parametrize('value', ['nan', 'inf', '-inf'])
def test_cli_rejects_non_finite_with_one_line(value: str) -> None:
    done = _cli('--wrench', value, '0', '-44.13', '0', '0', '0')
    assert done.returncode == 2
    assert 'Traceback' not in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_cli_batch_with_huge_and_non_finite_rows(tmp_path: Path) -> None:
    huge = tmp_path / 'huge.csv'
    huge.write_text(
        f'fx,fy,fz,tx,ty,tz\n{LARGEST},0,-44,0,0,0\n{-LARGEST},{-LARGEST},0,0,0,-1e308\n1e308,1e308,1e308,1e308,1e308,1e308\n'
    )
    done = _cli('--batch', str(huge), '--out', str(tmp_path / 'out.csv'))
    assert done.returncode == 0, done.stderr
    rows = (tmp_path / 'out.csv').read_text().splitlines()[1:]
    assert len(rows) == 3 and all(row.split(',')[6] == 'saturated' for row in rows)
    for bad in ('nan', 'inf'):
        source = tmp_path / f'{bad}.csv'
        source.write_text(f'fx,fy,fz,tx,ty,tz\n0,0,-44,{bad},0,0\n')
        done = _cli('--batch', str(source), '--out', str(tmp_path / 'bad.csv'))
        assert done.returncode == 2 and 'Traceback' not in done.stderr and len(done.stderr.strip().splitlines()) == 1


# ----- the node over DDS ----------------------------------------------------------------------
class Probe:
    """Publishes setpoints (reliable, deep enough for a burst); records module_commands
    and achieved_wrench with their arrival time, and /diagnostics."""

    def __init__(self, context, depth: int = 10000) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray

        self.node = Node('fault_probe', context=context)
        self.lock = threading.Lock()
        self.commands: list[tuple[float, np.ndarray]] = []
        self.achieved: list[float] = []
        self.diagnostics: list = []
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL)
        self.setpoints = self.node.create_publisher(WrenchStamped, 'wrench_setpoint', qos)
        self.node.create_subscription(Float64MultiArray, 'module_commands', self._on_commands, 1000)
        self.node.create_subscription(WrenchStamped, 'achieved_wrench', self._on_achieved, 1000)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)

    def _on_commands(self, msg) -> None:
        with self.lock:
            self.commands.append((time.monotonic(), np.asarray(msg.data).reshape(-1, 4)))

    def _on_achieved(self, msg) -> None:
        with self.lock:
            self.achieved.append(time.monotonic())

    def _on_diagnostics(self, msg) -> None:
        with self.lock:
            self.diagnostics.extend(s for s in msg.status if s.name.startswith('allocator_node'))

    def message(self, wrench_flu) -> object:
        from geometry_msgs.msg import WrenchStamped

        msg = WrenchStamped()
        msg.header.frame_id = 'base_link'
        msg.header.stamp = self.node.get_clock().now().to_msg()
        f, t = msg.wrench.force, msg.wrench.torque
        f.x, f.y, f.z, t.x, t.y, t.z = (float(v) for v in wrench_flu)
        return msg

    def send(self, wrench_flu) -> float:
        """Publish one setpoint; returns the monotonic time it was sent."""
        self.setpoints.publish(self.message(wrench_flu))
        return time.monotonic()

    def wait_for(self, condition: Callable[[], bool], timeout: float = WAIT) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if condition():
                    return True
            time.sleep(0.005)
        with self.lock:
            return condition()

    def values(self, status) -> dict[str, str]:
        return {kv.key: kv.value for kv in status.values}


def _flu(frd: np.ndarray) -> np.ndarray:
    return np.array([frd[0], -frd[1], -frd[2], frd[3], -frd[4], -frd[5]])


@pytest.fixture
def allocator_node(ros_context) -> Iterator[tuple]:
    """allocator_node in-process (default failsafe parameters, diagnostics every 0.1 s)
    and a probe, spun by one executor thread."""
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros.allocator_node import AllocatorNode

    node = started(
        AllocatorNode(
            context=ros_context,
            parameter_overrides=[
                Parameter('vehicle_file', Parameter.Type.STRING, str(PLANAR3)),
                Parameter('diagnostics_period', Parameter.Type.DOUBLE, 0.1),
            ],
        )
    )
    probe = Probe(ros_context)
    with spinning(ros_context, node, probe.node):
        yield node, probe


def _connect(node, probe) -> None:
    assert probe.wait_for(
        lambda: probe.setpoints.get_subscription_count() >= 1 and node.count_publishers('wrench_setpoint') >= 1
    )


def _send_until_answered(probe, wrench_frd: np.ndarray, expected: np.ndarray) -> float:
    """Send the setpoint until commands equal to ``expected`` arrive; the last send time."""
    deadline = time.monotonic() + WAIT
    sent = probe.send(_flu(wrench_frd))
    while not probe.wait_for(lambda: any(np.allclose(c, expected, atol=1e-6) for _, c in probe.commands), timeout=0.05):
        assert time.monotonic() < deadline, 'no answer from allocator_node'
        sent = probe.send(_flu(wrench_frd))
    return sent


@pytest.mark.ros
def test_nothing_published_before_the_first_setpoint(allocator_node) -> None:
    node, probe = allocator_node
    timeout = node.get_parameter('setpoint_timeout').value
    period = node.get_parameter('diagnostics_period').value
    needed = int(math.ceil(2 * timeout / period)) + 1  # diagnostics spanning twice the timeout
    assert probe.wait_for(lambda: sum(probe.values(s).get('output') == 'waiting' for s in probe.diagnostics) >= needed)
    with probe.lock:
        assert probe.commands == [] and probe.achieved == []
        assert all('waiting' in s.message for s in probe.diagnostics)


@pytest.mark.ros
def test_huge_setpoint_rejected_as_implausible_and_the_next_allocated(allocator_node) -> None:
    node, probe = allocator_node
    vehicle = node.vehicle
    _connect(node, probe)
    probe.send(_flu(np.array([LARGEST, 0.0, -44.13, 0.0, 0.0, 0.0])))
    assert probe.wait_for(lambda: node._implausible == 1)
    assert probe.wait_for(
        lambda: any(
            probe.values(s).get('implausible_setpoints') == '1'
            and 'implausible force' in probe.values(s)['last_rejection']
            for s in probe.diagnostics
        )
    )
    with probe.lock:
        assert probe.commands == []
    target = vehicle.hover_wrench() + np.array([0.3, -0.2, -0.5, 0.02, 0.01, 0.0])
    _send_until_answered(probe, target, Allocator(vehicle).allocate(target).commands)


def test_plausibility_bound_covers_the_attainable_set() -> None:
    """The attainable-magnitude bounds are at least the true maxima (every box corner, the
    zonotope's vertices among them) and not absurdly above them."""
    vehicle = load_vehicle(PLANAR3)
    lower, upper = vehicle.wrench_box()
    corners = np.array(list(itertools.product(*zip(lower, upper, strict=False))))
    wrenches = corners @ vehicle.fa_matrix.T
    true_force = np.linalg.norm(wrenches[:, :3], axis=1).max()
    true_torque = np.linalg.norm(wrenches[:, 3:], axis=1).max()
    force, torque = Allocator(vehicle).attainable_magnitude_bounds()
    assert true_force <= force <= 3 * true_force
    assert true_torque <= torque <= 3 * true_torque


@pytest.mark.ros
def test_a_10_khz_burst_of_invalid_setpoints_is_counted_in_full(ros_context) -> None:
    """The allocator_node executable (its own process and executor, as deployed) counts
    every one of 6001 invalid setpoints sent at 10 kHz: rejected + lost at the middleware."""
    import os

    executable = REPO / '.venv' / 'lib' / 'modular_vtol_allocator' / 'allocator_node'
    process = subprocess.Popen(
        [
            str(executable),
            '--ros-args',
            '-p',
            'autostart:=true',
            '--params-file',
            str(REPO / 'config' / 'params' / 'allocator.yaml'),
            '-p',
            f'vehicle_file:={PLANAR3}',
            '-p',
            'diagnostics_period:=0.1',
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=os.environ.copy(),
    )
    probe = Probe(ros_context)
    burst = 6001

    def counted() -> int | None:
        if not probe.diagnostics:
            return None
        values = probe.values(probe.diagnostics[-1])
        return int(values['rejected_setpoints']) + int(values['setpoints_lost'])

    try:
        with spinning(ros_context, probe.node):
            assert probe.wait_for(
                lambda: probe.setpoints.get_subscription_count() >= 1 and counted() == 0, timeout=3 * WAIT
            )
            bad = probe.message([math.nan, 0.0, 0.0, 0.0, 0.0, 0.0])
            start = time.perf_counter()
            for k in range(burst):
                while time.perf_counter() < start + k * 1e-4:  # paced at 10 kHz
                    pass
                probe.setpoints.publish(bad)
            assert probe.wait_for(lambda: counted() == burst, timeout=60.0), counted()
            with probe.lock:
                assert probe.commands == []
    finally:
        output = interrupt(process)
    assert process.returncode == 0, output[-2000:]


@pytest.mark.ros
def test_failsafe_holds_hover_then_stops(allocator_node) -> None:
    node, probe = allocator_node
    vehicle = node.vehicle
    timeout = node.get_parameter('setpoint_timeout').value
    hold = node.get_parameter('failsafe_hold').value
    _connect(node, probe)
    target = vehicle.hover_wrench() + np.array([0.5, 0.0, -1.0, 0.0, 0.02, 0.0])
    last_setpoint = _send_until_answered(probe, target, Allocator(vehicle).allocate(target).commands)

    def stopped() -> bool:
        return any(
            s.level == s.ERROR and 'output stopped, downstream failsafe expected' in s.message
            for s in probe.diagnostics
        )

    assert probe.wait_for(stopped, timeout=timeout + hold + WAIT)
    with probe.lock:
        count = len(probe.commands)
    # no command after the stop, over three diagnostics periods (30 watchdog periods)
    assert not probe.wait_for(
        lambda: len(probe.commands) > count, timeout=3 * node.get_parameter('diagnostics_period').value
    )
    hover = Allocator(vehicle).allocate(vehicle.hover_wrench()).commands
    with probe.lock:
        after = [(t, c) for t, c in probe.commands if t > last_setpoint + timeout / 2]
        assert any(s.level == s.WARN and 'holding hover' in s.message for s in probe.diagnostics)
    assert after and all(np.allclose(c, hover, atol=1e-6) for _, c in after)
    silent = after[-1][0] - last_setpoint
    assert timeout + hold - TIMING_TOLERANCE <= silent <= timeout + hold + TIMING_TOLERANCE, silent
    # a valid setpoint restarts the output
    _send_until_answered(probe, target, Allocator(vehicle).allocate(target).commands)


@pytest.mark.ros
def test_failsafe_parameters_are_validated(allocator_node) -> None:
    from rclpy.parameter import Parameter

    node, _ = allocator_node
    for name, value in (
        ('failsafe_hold', -0.1),
        ('failsafe_hold', math.nan),
        ('max_setpoint_scale', 0.0),
        ('max_setpoint_scale', math.inf),
    ):
        result = node.set_parameters([Parameter(name, Parameter.Type.DOUBLE, value)])[0]
        assert not result.successful and name in result.reason
    assert node.set_parameters([Parameter('failsafe_hold', Parameter.Type.DOUBLE, 0.0)])[0].successful
