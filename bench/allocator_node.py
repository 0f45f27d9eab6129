"""allocator_node's own overhead: its setpoint -> module_commands latency against a bare echo node.

Usage (from the repository root; DDS runs only in the loopback-only namespace)::

    scripts/netns-run .venv/bin/python bench/allocator_node.py                # 10 s per case
    scripts/netns-run .venv/bin/python bench/allocator_node.py --seconds 5 --executor events

A probe publishes ``wrench_setpoint`` (geometry_msgs/WrenchStamped in ``base_link``,
stamped when published) at 1 kHz, catching up on ticks its executor ran late for, so
exactly ``rate x seconds`` setpoints go out. Latency is the arrival of the answer's
``module_commands`` at the probe minus the setpoint's stamp. ``module_commands`` carries
no stamp: the answer's ``achieved_wrench``, published right after it and carrying the
setpoint's stamp, names the setpoint; both go through one reliable writer-reader pair
each, in order, so the i-th ``module_commands`` is the i-th ``achieved_wrench``'s.

Nodes measured, each with the same probe:

- ``allocator``: :class:`~modular_vtol_allocator.ros.allocator_node.AllocatorNode` with
  ``config/params/allocator.yaml`` on ``config/vehicles/planar3.yaml`` and on a 16-module
  vehicle (the first one of ``config/vehicles``, else a ring the CLI's ``generate``
  writes into a temporary directory);
- ``echo``: a bare rclpy node with the allocator's topics, QoS, message sizes and spin
  loop that answers each setpoint with a prepared ``module_commands`` of the same size
  and an ``achieved_wrench`` carrying the setpoint's header and wrench; no computation.

Placements: ``in-process`` (node and probe on one executor, on this thread) and
``process`` (the node in its own process as the installed entry point runs it, through
:func:`~modular_vtol_allocator.ros.node_main.run_node` and ``allocator_node.spin``; the
echo node the same way). Executors: those ``allocator_node`` supports (``events``,
``single``), for the node; in-process the probe shares it, across processes the probe
uses the EventsExecutor, the cheaper one, so that the figures are the node's rather
than a busy probe's. Per case: setpoints sent, answered, missed (no answer within the
drain time), median / p99 / max latency (us), and across processes the node process's
CPU time per setpoint (us, user + system, from ``/proc``); for the allocator,
``p99 / (1.5 x echo p99 + 100 us)`` of the echo case beside it, PASS when at most 1 with
no setpoint missed.
"""

from __future__ import annotations

import argparse
import array
import gc
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'params' / 'allocator.yaml'
VEHICLES = REPO / 'config' / 'vehicles'
PLANAR3 = VEHICLES / 'planar3.yaml'
EXECUTABLE = REPO / '.venv' / 'lib' / 'modular_vtol_allocator' / 'allocator_node'
CLI = REPO / '.venv' / 'bin' / 'modular-vtol'
#: Modules of the large vehicle.
LARGE = 16
#: Ring radius of a generated large vehicle (m): 16 modules 0.47 m apart, above their 0.4 m diameter.
LARGE_RADIUS = 1.2

#: Setpoint rate (Hz).
RATE_HZ = 1000.0
#: Longest catch-up burst of the probe's send timer (setpoints).
MAX_BURST = 50
#: Setpoints sent before the measurement (s), after the first answer: warm caches and solvers.
WARM_UP_S = 1.0
#: Longest wait for discovery and the first answer (s); a node process also starts within it.
CONNECT_TIMEOUT_S = 60.0
#: Time the last answers get after the last setpoint (s); later ones count as missed.
DRAIN_S = 1.0
#: The target: allocator p99 <= P99_FACTOR x echo p99 + P99_ALLOWANCE_US, no setpoint missed.
P99_FACTOR = 1.5
P99_ALLOWANCE_US = 100.0

EXECUTOR_KINDS = ('events', 'single')
PLACEMENTS = ('in-process', 'process')


def require_private_network() -> None:
    """Refuse to start DDS outside scripts/netns-run's loopback-only namespace."""
    if os.environ.get('MODULAR_VTOL_NETNS') != '1':
        raise SystemExit('allocator_node bench: run through scripts/netns-run (loopback-only namespace)')


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), or what :mod:`platform` knows."""
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def load() -> str:
    one, five, fifteen = os.getloadavg()
    return f'load average {one:.2f} {five:.2f} {fifteen:.2f} (1, 5, 15 min)'


# ----- the echo node ------------------------------------------------------------------
def make_echo_node(n_modules: int, **kwargs: Any) -> Any:
    """A node with the allocator's topics, QoS and message sizes that computes nothing
    (see the module docstring); its read-only ``executor`` parameter is the allocator's."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from modular_vtol_allocator.ros.allocator_node import SETPOINT_QOS
    from modular_vtol_allocator.ros.messages import module_commands_to_msg
    from modular_vtol_allocator.ros.node_main import PUBLISHER_DEPTH

    class EchoNode(Node):
        def __init__(self) -> None:
            super().__init__('echo_node', **kwargs)
            self.declare_parameter('executor', 'events')
            self._commands = module_commands_to_msg(np.zeros((n_modules, 4)))
            self._achieved = WrenchStamped()
            self._commands_pub = self.create_publisher(Float64MultiArray, 'module_commands', PUBLISHER_DEPTH)
            self._achieved_pub = self.create_publisher(WrenchStamped, 'achieved_wrench', PUBLISHER_DEPTH)
            self.create_subscription(WrenchStamped, 'wrench_setpoint', self._on_setpoint, SETPOINT_QOS)

        def _on_setpoint(self, msg: WrenchStamped) -> None:
            self._commands_pub.publish(self._commands)
            achieved = self._achieved
            achieved.header = msg.header
            achieved.wrench = msg.wrench
            self._achieved_pub.publish(achieved)

    return EchoNode()


def echo_main(n_modules: int, ros_args: list[str]) -> int:
    """The echo node as its own process, started and spun like ``allocator_node``."""
    from modular_vtol_allocator.ros.allocator_node import spin
    from modular_vtol_allocator.ros.node_main import run_node

    return run_node(lambda: make_echo_node(n_modules), 'echo_node', ['echo_node', *ros_args], spin=spin)


# ----- the probe ----------------------------------------------------------------------
class Probe:
    """Publishes setpoints at :data:`RATE_HZ` and records the answers (see the module docstring)."""

    def __init__(self, context: Any, hover_frd: np.ndarray) -> None:
        from geometry_msgs.msg import WrenchStamped
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray

        from modular_vtol_allocator.ros.node_main import PUBLISHER_DEPTH

        self.node = Node('latency_probe', context=context)
        self._clock = self.node.get_clock()
        keep_all = QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
        self.publisher = self.node.create_publisher(WrenchStamped, 'wrench_setpoint', PUBLISHER_DEPTH)
        self.node.create_subscription(Float64MultiArray, 'module_commands', self._on_commands, keep_all)
        self.node.create_subscription(WrenchStamped, 'achieved_wrench', self._on_achieved, keep_all)
        self._msg = WrenchStamped()
        self._msg.header.frame_id = 'base_link'
        self._hover_up = float(-hover_frd[2])  # FLU: thrust up is +z
        #: Arrival times (ns) of module_commands; stamps and arrival times (ns) of achieved_wrench.
        self.command_arrivals = array.array('q')
        self.achieved_stamps = array.array('q')
        self.achieved_arrivals = array.array('q')
        #: Stamps (ns) of the measured setpoints.
        self.measured: set[int] = set()
        self.recording = False
        self.sent = 0
        self._start = 0.0
        self._timer: Any = None

    def _now_ns(self) -> int:
        return self._clock.now().nanoseconds

    def _on_commands(self, msg: Any) -> None:
        self.command_arrivals.append(self._now_ns())

    def _on_achieved(self, msg: Any) -> None:
        arrival = self._now_ns()
        stamp = msg.header.stamp
        self.achieved_stamps.append(stamp.sec * 1_000_000_000 + stamp.nanosec)
        self.achieved_arrivals.append(arrival)

    def _send(self) -> None:
        due = int((time.perf_counter() - self._start) * RATE_HZ) + 1
        for _ in range(min(due - self.sent, MAX_BURST)):
            k = self.sent
            msg = self._msg
            msg.wrench.force.x = 0.3 * np.sin(k * 2e-3)
            msg.wrench.force.z = self._hover_up + 0.5 * np.cos(k * 1e-3)
            msg.wrench.torque.y = 0.05 * np.sin(k * 3e-3)
            now = self._clock.now()
            msg.header.stamp = now.to_msg()
            self.publisher.publish(msg)
            if self.recording:
                self.measured.add(now.nanoseconds)
            self.sent += 1

    def start(self) -> None:
        self._start = time.perf_counter()
        self.sent = 0
        self._timer = self.node.create_timer(1.0 / RATE_HZ, self._send)

    def stop(self) -> None:
        self._timer.cancel()
        self.node.destroy_timer(self._timer)

    def answered(self) -> int:
        return sum(1 for s in self.achieved_stamps if s in self.measured)

    def latencies_us(self) -> tuple[np.ndarray, bool]:
        """(setpoint -> module_commands latencies of the measured setpoints (us), whether the
        two answer streams lined up: as many module_commands as achieved_wrench)."""
        aligned = len(self.command_arrivals) == len(self.achieved_stamps)
        pairs = zip(self.command_arrivals, self.achieved_stamps, strict=False)
        latencies = [arrival - stamp for arrival, stamp in pairs if stamp in self.measured]
        return np.array(latencies, dtype=float) * 1e-3, aligned


@dataclass
class Case:
    executor: str
    placement: str
    vehicle: str
    node: str  # 'echo' or 'allocator'
    sent: int = 0
    answered: int = 0
    median_us: float = float('nan')
    p99_us: float = float('nan')
    max_us: float = float('nan')
    aligned: bool = True
    cpu_us: float = float('nan')  # CPU time of the node's process per setpoint

    @property
    def missed(self) -> int:
        return self.sent - self.answered


def spin_until(executor: Any, condition: Callable[[], bool], timeout: float) -> bool:
    """Spin ``executor`` until ``condition()`` holds or ``timeout`` (s) passes."""
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() >= end:
            return False
        executor.spin_once(timeout_sec=0.01)
    return True


def spin_for(executor: Any, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)


def start_process(
    node: str, kind: str, vehicle_file: Path, n_modules: int, parameters: Sequence[str] = ()
) -> subprocess.Popen[bytes]:
    """Start the allocator node (with the further ``parameters``, ``NAME:=VALUE``) or the echo node."""
    if node == 'allocator':
        command = [str(EXECUTABLE), '--ros-args', '-p', 'autostart:=true', '--params-file', str(PARAMS)]
        command += ['-p', f'vehicle_file:={vehicle_file}', '-p', f'executor:={kind}']
        for parameter in parameters:
            command += ['-p', parameter]
    else:
        command = [sys.executable, str(Path(__file__).resolve()), '--echo-node', str(n_modules)]
        command += ['--ros-args', '-p', f'executor:={kind}']
    return subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def process_cpu_s(process: subprocess.Popen[bytes] | None) -> float:
    """User + system CPU time of a running child (s; 0 without one)."""
    if process is None:
        return 0.0
    fields = Path(f'/proc/{process.pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')  # utime, stime


def stop_process(process: subprocess.Popen[bytes]) -> None:
    process.send_signal(signal.SIGINT)
    try:
        process.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        process.communicate()


def run_case(case: Case, vehicle_file: Path, seconds: float) -> Case:
    import rclpy
    from rclpy.parameter import Parameter

    from modular_vtol_allocator.ros.allocator_node import AllocatorNode, make_executor
    from modular_vtol_model.model.config import load_vehicle

    vehicle = load_vehicle(vehicle_file)
    context = rclpy.Context()
    rclpy.init(args=['bench', '--ros-args', '--params-file', str(PARAMS)], context=context)
    executor = make_executor(case.executor if case.placement == 'in-process' else 'events', context)
    process = None
    node: Any = None
    probe: Probe | None = None
    try:
        if case.placement == 'process':
            process = start_process(case.node, case.executor, vehicle_file, vehicle.n_modules)
        elif case.node == 'allocator':
            overrides = [
                Parameter('vehicle_file', Parameter.Type.STRING, str(vehicle_file)),
                Parameter('executor', Parameter.Type.STRING, case.executor),
            ]
            node = AllocatorNode(context=context, parameter_overrides=overrides)
            node.start()
        else:
            node = make_echo_node(vehicle.n_modules, context=context)
        if node is not None:
            executor.add_node(node)
        probe = Probe(context, vehicle.hover_wrench())
        executor.add_node(probe.node)
        # as run_node does: start-up objects frozen, so full collections scan only the run's
        gc.collect()
        gc.freeze()
        p = probe

        def connected() -> bool:
            return (
                p.publisher.get_subscription_count() >= 1
                and p.node.count_publishers('module_commands') >= 1
                and p.node.count_publishers('achieved_wrench') >= 1
            )

        if not spin_until(executor, connected, CONNECT_TIMEOUT_S):
            raise RuntimeError(f'{case.node} ({case.placement}): no connection within {CONNECT_TIMEOUT_S:g} s')
        probe.start()
        if not spin_until(executor, lambda: len(p.achieved_stamps) > 0, CONNECT_TIMEOUT_S):
            raise RuntimeError(f'{case.node} ({case.placement}): no answer within {CONNECT_TIMEOUT_S:g} s')
        spin_for(executor, WARM_UP_S)
        probe.recording = True
        first = probe.sent
        cpu = process_cpu_s(process)
        spin_for(executor, seconds)
        probe.recording = False
        probe.stop()
        case.sent = probe.sent - first
        if process is not None and case.sent:
            case.cpu_us = (process_cpu_s(process) - cpu) / case.sent * 1e6
        spin_until(executor, lambda: p.answered() >= case.sent, DRAIN_S)
        case.answered = probe.answered()
        latencies, case.aligned = probe.latencies_us()
        if latencies.size:
            case.median_us = float(np.median(latencies))
            case.p99_us = float(np.percentile(latencies, 99))
            case.max_us = float(latencies.max())
    finally:
        gc.unfreeze()
        executor.shutdown()
        if process is not None:
            stop_process(process)
        for n in (node, probe.node if probe is not None else None):
            if n is not None:
                n.destroy_node()
        context.try_shutdown()
        gc.collect()
    return case


def large_vehicle(directory: Path) -> Path:
    """A vehicle of :data:`LARGE` modules: the first in config/vehicles, else a generated ring."""
    from modular_vtol_model.model.config import load_vehicle

    for path in sorted(VEHICLES.glob('*.yaml')):
        if load_vehicle(path).n_modules == LARGE:
            return path
    path = directory / f'ring{LARGE}.yaml'
    command = [str(CLI), 'generate', 'ring', '--modules', str(LARGE), '--radius', str(LARGE_RADIUS), '-o', str(path)]
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    return path


def ratio(allocator: Case, echo: Case) -> float:
    return allocator.p99_us / (P99_FACTOR * echo.p99_us + P99_ALLOWANCE_US)


def passed(allocator: Case, echo: Case) -> bool:
    return ratio(allocator, echo) <= 1.0 and allocator.missed == 0 and allocator.sent > 0 and allocator.aligned


def print_row(case: Case, seconds: float, echo: Case | None = None) -> None:
    cpu = '-' if np.isnan(case.cpu_us) else f'{case.cpu_us:.0f}'
    verdict = ''
    if echo is not None:
        verdict = f' {ratio(case, echo):6.2f} {"PASS" if passed(case, echo) else "FAIL"}'
    if not case.aligned:
        verdict += ' (answer streams misaligned)'
    print(
        f'{case.executor:<8} {case.placement:<10} {case.vehicle:<8} {case.node:<9} '
        f'{case.sent:>6} {case.sent / seconds:>6.0f} {case.answered:>8} {case.missed:>6} '
        f'{case.median_us:>8.0f} {case.p99_us:>7.0f} {case.max_us:>7.0f} {cpu:>6}{verdict}',
        flush=True,
    )


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[str] = []
    if '--ros-args' in argv:
        at = argv.index('--ros-args')
        argv, ros_args = argv[:at], argv[at:]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0, help='measured seconds per case (default 10)')
    parser.add_argument('--executor', nargs='+', default=list(EXECUTOR_KINDS), choices=EXECUTOR_KINDS)
    parser.add_argument('--placement', nargs='+', default=list(PLACEMENTS), choices=PLACEMENTS)
    parser.add_argument(
        '--vehicle', nargs='+', type=Path, help=f'vehicle files (default: planar3 and a {LARGE}-module vehicle)'
    )
    parser.add_argument('--echo-node', type=int, metavar='N', help=argparse.SUPPRESS)  # the echo node's process
    args = parser.parse_args(argv)
    require_private_network()
    if args.echo_node is not None:
        return echo_main(args.echo_node, ros_args)
    if args.seconds <= 0:
        parser.error('--seconds must be > 0')
    from modular_vtol_model.model.config import load_vehicle

    with tempfile.TemporaryDirectory(prefix='allocator_node_bench_') as tmp:
        vehicles = args.vehicle or [PLANAR3, large_vehicle(Path(tmp))]
        print(f'CPU: {cpu_model()}, {os.cpu_count()} logical CPUs; Python {platform.python_version()}')
        print(f'start: {load()}')
        print(
            f'setpoint -> module_commands latency, {RATE_HZ:g} Hz for {args.seconds:g} s per case '
            f'(after {WARM_UP_S:g} s of warm-up); ratio = allocator p99 / '
            f'({P99_FACTOR:g} x echo p99 + {P99_ALLOWANCE_US:g} us), PASS: <= 1 and none missed'
        )
        print(
            f'{"executor":<8} {"placement":<10} {"vehicle":<8} {"node":<9} {"sent":>6} {"Hz":>6} '
            f'{"answered":>8} {"missed":>6} {"median":>8} {"p99":>7} {"max":>7} {"cpu/sp":>6} (us) ratio'
        )
        verdicts = []
        for kind in args.executor:
            for placement in args.placement:
                for path in vehicles:
                    name = load_vehicle(path).name
                    echo = run_case(Case(kind, placement, name, 'echo'), path, args.seconds)
                    print_row(echo, args.seconds)
                    allocator = run_case(Case(kind, placement, name, 'allocator'), path, args.seconds)
                    print_row(allocator, args.seconds, echo)
                    verdicts.append(passed(allocator, echo))
        print(f'end: {load()}')
        print(f'{sum(verdicts)} of {len(verdicts)} cases PASS')
    return 0 if all(verdicts) else 1


if __name__ == '__main__':
    sys.exit(main())
