"""Formation updates in flight: missed cycles and swap latency of allocator_node and
controller_node at 1 kHz.

Usage (from the repository root; DDS runs only in the loopback-only namespace)::

    scripts/netns-run .venv/bin/python bench/reconfiguration.py              # 100 updates per node
    scripts/netns-run .venv/bin/python bench/reconfiguration.py --updates 200 --interval 0.05 --nodes allocator
    scripts/netns-run .venv/bin/python bench/reconfiguration.py --realtime-priority 10   # SCHED_FIFO

Each node runs in its own process as installed (``autostart``, planar3): ``allocator_node``
with ``config/params/allocator.yaml`` (``--executor``: the EventsExecutor by default),
``controller_node`` with ``config/params/controller.yaml`` on the EventsExecutor at
``rate`` 2000 Hz (so that its rate limit lets every 1 kHz input through). A probe feeds the node at 1 kHz, catching up
on late ticks and stamping each input with its tick's time: the allocator the nominal
hover wrench as ``wrench_setpoint``, the controller ``odom`` at rest at the origin. Every
``--interval`` seconds the probe publishes a formation update on ``formation_update``: a
0.5 kg payload 5 cm off-axis attached, then detached, alternately (whole-formation
updates, as the suite's estimators publish them). Each output is classified by the model
that made it: ``module_commands`` by the commands of the nominal and of the loaded vehicle
for that wrench, computed here with the library allocator (within 1e-6);
``wrench_setpoint`` by its thrust, the weight of the nominal or of the loaded vehicle
(within 1e-6 N).

Printed per node, over all updates: the control cycles an update took, i.e. the inputs
sent after it that were still answered on the old formation (0: the very next one flew
the new one); inputs sent and answered (``achieved_wrench`` / ``wrench_setpoint`` carries
the input's stamp), missed (no answer); per update, the latency from its publication at
the probe to the first output on the new model arriving at the probe (median, p99, max,
in ms and in control periods of 1 ms), and the node's own figure
(``max_formation_latency_ms`` on ``/diagnostics``: arrival of the update at the node to the
first output made on it). Outputs matching neither model (there should be none) are counted.

Inputs count from the first answered one on (the warm-up waits for the answer path).

``--realtime-priority N`` runs the nodes with ``realtime_priority:=N`` (every thread under
SCHED_FIFO) and the probe under SCHED_FIFO N too, so that a busy machine (e.g. a CPU hog
per core beside the run) delays neither; the node's scheduler is printed from its
diagnostics.

The comparison in the same run: the time one re-plan of the allocator takes when built on
the control thread instead (the update read through the vehicle loader, the node's
allocator of the new formation and its bounds, measured here in this process), i.e. how
long a cycle would stall without the background build.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

sys.path.insert(0, str(Path(__file__).resolve().parent))
from allocator_node import cpu_model, load, require_private_network, start_process, stop_process  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
VEHICLE = REPO / 'config' / 'vehicles' / 'planar3.yaml'
RATE_HZ = 1000.0
PERIOD_NS = 1_000_000
CONTROLLER = REPO / '.venv' / 'lib' / 'modular_vtol_allocator' / 'controller_node'
CONTROLLER_PARAMS = REPO / 'config' / 'params' / 'controller.yaml'
#: Probe subscriptions: reliable, every message kept.
KEEP_ALL = QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
PAYLOAD = {'mass': 0.5, 'position': [0.05, 0.0, 0.0]}


def percentile_row(values: list[float]) -> str:
    if not values:
        return 'none'
    data = np.array(values)
    return f'median {np.median(data):.3f}, p99 {np.percentile(data, 99):.3f}, max {data.max():.3f}'


@dataclass
class Figures:
    """What one node's run measured (see the module docstring)."""

    sent: int
    missed: int
    neither: int
    published: int
    latencies: list[float]  # ms, update publication -> first output on its model, at the probe
    cycles: list[float]  # inputs after the update still answered on the old model
    node_latency: float  # ms, the node's max_formation_latency_ms
    node_status: dict[str, str]


class NodeUnderTest:
    """How the probe feeds one kind of node and tells its outputs' models apart."""

    name = ''
    input_topic = ''
    #: Further parameters of the node, ``NAME:=VALUE``.
    parameters: tuple[str, ...] = ()

    def start(self) -> subprocess.Popen[bytes]:
        raise NotImplementedError

    def subscribe(self, node: Any, record: Callable[[int, int], None]) -> None:
        """Subscribe to the outputs; call ``record(input stamp ns or -1, model)`` per output
        (model 0 nominal, 1 loaded, -1 neither; stamp -1: the output names no input)."""
        raise NotImplementedError

    def input_publisher(self, node: Any) -> Callable[[Any], None]:
        """A function publishing one input stamped ``stamp`` (builtin_interfaces Time)."""
        raise NotImplementedError


class AllocatorUnderTest(NodeUnderTest):
    name = 'allocator_node'
    input_topic = 'wrench_setpoint'

    def __init__(self, executor: str, nominal: np.ndarray, loaded: np.ndarray, wrench: np.ndarray) -> None:
        self.executor, self.nominal, self.loaded, self.wrench = executor, nominal, loaded, wrench

    def start(self) -> subprocess.Popen[bytes]:
        return start_process('allocator', self.executor, VEHICLE, 3, self.parameters)

    def subscribe(self, node: Any, record: Callable[[int, int], None]) -> None:
        from geometry_msgs.msg import WrenchStamped
        from std_msgs.msg import Float64MultiArray

        models: list[int] = []  # module_commands and achieved_wrench come in the same order

        def on_commands(msg: Any) -> None:
            data = np.array(msg.data).reshape(-1, 4)
            models.append(_model(data, self.nominal, self.loaded))

        def on_achieved(msg: Any) -> None:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            record(stamp, models.pop(0) if models else -1)

        node.create_subscription(Float64MultiArray, 'module_commands', on_commands, KEEP_ALL)
        node.create_subscription(WrenchStamped, 'achieved_wrench', on_achieved, KEEP_ALL)

    def input_publisher(self, node: Any) -> Callable[[Any], None]:
        from geometry_msgs.msg import WrenchStamped

        from modular_vtol_allocator.ros import messages as rm

        publisher = node.create_publisher(WrenchStamped, self.input_topic, 100)
        message = rm.wrench_to_msg(self.wrench, rm.seconds_to_stamp(0.0), rm.BODY_FRAME + '_frd')

        def publish(stamp: Any) -> None:
            message.header.stamp = stamp
            publisher.publish(message)

        return publish


class ControllerUnderTest(NodeUnderTest):
    name = 'controller_node'
    input_topic = 'odom'

    def __init__(self, nominal_thrust: float, loaded_thrust: float) -> None:
        self.thrusts = np.array([[nominal_thrust], [loaded_thrust]])

    def start(self) -> subprocess.Popen[bytes]:
        command = [str(CONTROLLER), '--ros-args', '-p', 'autostart:=true', '--params-file', str(CONTROLLER_PARAMS)]
        command += ['-p', f'vehicle_file:={VEHICLE}', '-p', f'rate:={2 * RATE_HZ}', '-p', 'executor:=events']
        for parameter in self.parameters:
            command += ['-p', parameter]
        return subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)

    def subscribe(self, node: Any, record: Callable[[int, int], None]) -> None:
        from geometry_msgs.msg import WrenchStamped

        def on_setpoint(msg: Any) -> None:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            record(stamp, _model(np.array([[msg.wrench.force.z]]), self.thrusts[0], self.thrusts[1]))

        node.create_subscription(WrenchStamped, 'wrench_setpoint', on_setpoint, KEEP_ALL)

    def input_publisher(self, node: Any) -> Callable[[Any], None]:
        from nav_msgs.msg import Odometry

        from modular_vtol_allocator.ros import messages as rm
        from modular_vtol_model.model.state import RigidBodyState

        publisher = node.create_publisher(Odometry, self.input_topic, 100)
        message = rm.odometry_to_msg(RigidBodyState(), rm.seconds_to_stamp(0.0))

        def publish(stamp: Any) -> None:
            message.header.stamp = stamp
            publisher.publish(message)

        return publish


def _model(output: np.ndarray, nominal: np.ndarray, loaded: np.ndarray) -> int:
    """0 if ``output`` is the nominal model's, 1 the loaded one's, -1 neither's (1e-6)."""
    if np.allclose(output, nominal, rtol=0.0, atol=1e-6):
        return 0
    return 1 if np.allclose(output, loaded, rtol=0.0, atol=1e-6) else -1


def measure(under_test: NodeUnderTest, messages: list[str], updates: int, interval: float) -> Figures:
    """Run ``under_test`` with the probe of the module docstring: ``messages[k]`` is update k."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.experimental import EventsExecutor
    from rclpy.time import Time
    from std_msgs.msg import String

    from modular_vtol_allocator.ros.formation import FORMATION_QOS

    process = under_test.start()
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('reconfiguration_probe', context=context)
    answers: list[tuple[float, int, int]] = []  # (arrival, input stamp ns, model)
    node_latency = [0.0]
    node_status: dict[str, str] = {}

    def record(stamp: int, model: int) -> None:
        answers.append((time.monotonic(), stamp, model))

    def on_diagnostics(msg: Any) -> None:
        for status in msg.status:
            if not status.name.startswith(under_test.name):
                continue
            for value in status.values:
                node_status[value.key] = value.value
                if value.key == 'max_formation_latency_ms':
                    node_latency[0] = float(value.value)

    under_test.subscribe(node, record)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    publish_input = under_test.input_publisher(node)
    update_publisher = node.create_publisher(String, 'formation_update', FORMATION_QOS)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    clock = node.get_clock()
    sent: list[int] = []
    published: list[float] = []
    published_stamps: list[int] = []  # node-clock stamps of the updates, to compare with input stamps
    try:
        end = time.monotonic() + 30.0
        while node.count_subscribers(under_test.input_topic) < 1 or node.count_subscribers('formation_update') < 1:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > end:
                raise SystemExit(f'{under_test.name} did not come up')
        while not answers:  # both directions matched: an answer came back
            publish_input(clock.now().to_msg())
            executor.spin_once(timeout_sec=0.01)
            if time.monotonic() > end:
                raise SystemExit(f'{under_test.name} did not answer')
        answers.clear()
        start, base = time.perf_counter(), clock.now().nanoseconds
        duration = (updates + 1) * interval
        next_update = interval
        while (elapsed := time.perf_counter() - start) < duration:
            due = int(elapsed * RATE_HZ) + 1
            while len(sent) < due:  # stamped with the tick's time: a late tick is not a faster rate
                stamp = base + len(sent) * PERIOD_NS
                publish_input(Time(nanoseconds=stamp).to_msg())
                sent.append(stamp)
            if elapsed >= next_update and len(published) < updates:
                update_publisher.publish(String(data=messages[len(published)]))
                published.append(time.monotonic())
                published_stamps.append(clock.now().nanoseconds)
                next_update += interval
            executor.spin_once(timeout_sec=0.0002)
        drain = time.monotonic() + 2.0
        while time.monotonic() < drain:
            executor.spin_once(timeout_sec=0.01)
    finally:
        stop_process(process)
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()

    latencies = []
    for k, at in enumerate(published):
        target = 1 if k % 2 == 0 else 0
        first = next((t for t, _, model in answers if t >= at and model == target), None)
        if first is not None:
            latencies.append((first - at) * 1e3)
    cycles = []  # inputs sent after the update that were still answered on the old model
    for k, at in enumerate(published_stamps):
        target = 1 if k % 2 == 0 else 0
        old = 0
        for _, stamp, model in answers:
            if stamp <= at:
                continue
            if model == target:
                cycles.append(float(old))
                break
            old += 1
    answered = {stamp for _, stamp, _ in answers}
    return Figures(
        sent=len(sent),
        missed=sum(1 for stamp in sent if stamp not in answered),
        neither=sum(1 for _, _, model in answers if model == -1),
        published=len(published),
        latencies=latencies,
        cycles=cycles,
        node_latency=node_latency[0],
        node_status=node_status,
    )


def report(name: str, inputs: str, outputs: str, figures: Figures) -> None:
    print(f'{name} (planar3, own process), {inputs} at {RATE_HZ:g} Hz, {figures.published} updates')
    print(
        f'  {inputs} sent {figures.sent}, answered {figures.sent - figures.missed}, missed {figures.missed}; '
        f'{outputs} of neither model {figures.neither}'
    )
    print(f'  updates followed {len(figures.latencies)} of {figures.published}')
    print(
        f'  update -> first {outputs} on it, at the probe (ms = control periods): {percentile_row(figures.latencies)}'
    )
    print(f'  {inputs} sent after an update and still answered on the old formation: {percentile_row(figures.cycles)}')
    print(f'  node: update arrival -> first {outputs} published on it, max {figures.node_latency:.3f} ms')
    status = figures.node_status
    applied, refused = status.get('formation_updates_applied'), status.get('formation_updates_refused')
    print(f"  node: updates applied {applied}, refused {refused} ({status.get('last_formation_refusal')})")
    print(f"  node: scheduling {status.get('scheduling')}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n', 1)[0])
    parser.add_argument('--updates', type=int, default=100)
    parser.add_argument('--executor', choices=('events', 'single'), default='events', help="allocator_node's executor")
    parser.add_argument('--interval', type=float, default=0.05, help='seconds between updates (default 0.05)')
    parser.add_argument('--nodes', choices=('both', 'allocator', 'controller'), default='both')
    parser.add_argument(
        '--realtime-priority',
        type=int,
        default=0,
        help="the nodes' realtime_priority, and the probe's own SCHED_FIFO priority (default 0: normal scheduler)",
    )
    args = parser.parse_args()
    require_private_network()
    parameters: tuple[str, ...] = ()
    if args.realtime_priority:
        from modular_vtol_allocator.ros.node_main import use_realtime_priority

        # the probe first: the threads rclpy starts later inherit the policy
        refused = use_realtime_priority(args.realtime_priority)
        if refused:
            raise SystemExit(f'--realtime-priority {args.realtime_priority} refused: {refused}')
        parameters = (f'realtime_priority:={args.realtime_priority}',)

    from modular_vtol_allocator.allocation.allocator import Allocator
    from modular_vtol_allocator.ros import allocator_node
    from modular_vtol_model import load_vehicle
    from modular_vtol_model.model.reconfiguration import (
        FlightFormation,
        apply_update,
        change_message,
        formation_message,
    )

    vehicle = load_vehicle(VEHICLE)
    wrench = vehicle.hover_wrench()
    formations = [FlightFormation(vehicle)]
    for k in range(args.updates):
        formations.append(apply_update(formations[-1], change_message(formations[-1], [_change(k)])))
    messages = [formation_message(f) for f in formations[1:]]
    loaded_vehicle = formations[1].vehicle
    builds = []  # the node's whole re-plan: the update read by the loader, the allocator and its bounds
    values = dict(allocator_node.DEFAULTS)
    for k in range(min(args.updates, 40)):
        start = time.perf_counter()
        formation = apply_update(formations[k], messages[k])
        allocator_node.build_allocator(formation.vehicle, values, formation).attainable_magnitude_bounds()
        builds.append((time.perf_counter() - start) * 1e3)

    print(f'machine: {cpu_model()}, {load()}')
    if args.nodes in ('both', 'allocator'):
        nominal = Allocator(vehicle, 'fa').allocate(wrench).commands
        loaded = Allocator(loaded_vehicle, 'fa').allocate(wrench).commands
        allocator = AllocatorUnderTest(args.executor, nominal, loaded, wrench)
        allocator.parameters = parameters
        figures = measure(allocator, messages, args.updates, args.interval)
        report(f'allocator_node ({args.executor} executor)', 'setpoints', 'commands', figures)
        print(f'  the same re-plan on the control thread would stall one cycle by (ms): {percentile_row(builds)}')
    if args.nodes in ('both', 'controller'):
        weight = vehicle.total_mass * vehicle.gravity
        loaded_weight = loaded_vehicle.total_mass * loaded_vehicle.gravity
        controller = ControllerUnderTest(weight, loaded_weight)
        controller.parameters = parameters
        figures = measure(controller, messages, args.updates, args.interval)
        report('controller_node (events executor)', 'odometry', 'wrench setpoints', figures)
    print(f'machine at the end: {load()}')
    return 0


def _change(k: int) -> dict[str, Any]:
    """Update k: the payload attached (even k) or detached (odd k)."""
    return {'attach_payload': PAYLOAD} if k % 2 == 0 else {'detach_payload': True}


if __name__ == '__main__':
    raise SystemExit(main())
