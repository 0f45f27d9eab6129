"""Formation updates in flight: missed setpoints and swap latency of allocator_node at 1 kHz.

Usage (from the repository root; DDS runs only in the loopback-only namespace)::

    scripts/netns-run .venv/bin/python bench/reconfiguration.py              # 100 updates
    scripts/netns-run .venv/bin/python bench/reconfiguration.py --updates 200 --interval 0.05

``allocator_node`` runs in its own process as installed (``autostart``, the EventsExecutor,
``config/params/allocator.yaml``, planar3). A probe publishes the nominal hover wrench as
``wrench_setpoint`` at 1 kHz (catching up on late ticks) and, every ``--interval``
seconds, a formation update on ``formation_update``: a 0.5 kg payload 5 cm off-axis
attached, then detached, alternately (whole-formation updates, as the suite's estimators
publish them). Each ``module_commands`` is classified by the model
that made it: the commands of the nominal and of the loaded vehicle for that wrench are
computed here with the library allocator, and a command is the one it is within 1e-6 of.

Printed, over all updates: the control cycles an update took, i.e. the setpoints sent after
it that were still answered on the old formation (0: the very next setpoint flew the new
one); setpoints sent and answered (``achieved_wrench`` carries the
setpoint's stamp), missed (no answer); per update, the latency from its publication at the
probe to the first command on the new model arriving at the probe (median, p99, max, in
ms and in control periods of 1 ms), and the node's own figure (``max_formation_latency_ms``
on ``/diagnostics``: arrival of the update at the node to the first command published on
it). Commands matching neither model (there should be none) are counted.

Setpoints count from the first answered one on (the warm-up waits for the answer path).

The comparison in the same run: the time one re-plan takes when built on the control
thread instead (the update read through the vehicle loader, the node's allocator of the
new formation and its bounds, measured here in this process), i.e. how long a cycle
would stall without the background build.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from allocator_node import cpu_model, load, require_private_network, start_process, stop_process  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
VEHICLE = REPO / 'config' / 'vehicles' / 'planar3.yaml'
RATE_HZ = 1000.0
PAYLOAD = {'mass': 0.5, 'position': [0.05, 0.0, 0.0]}


def percentile_row(values: list[float]) -> str:
    if not values:
        return 'none'
    data = np.array(values)
    return f'median {np.median(data):.3f}, p99 {np.percentile(data, 99):.3f}, max {data.max():.3f}'


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n', 1)[0])
    parser.add_argument('--updates', type=int, default=100)
    parser.add_argument('--executor', choices=('events', 'single'), default='events', help="allocator_node's executor")
    parser.add_argument('--interval', type=float, default=0.05, help='seconds between updates (default 0.05)')
    args = parser.parse_args()
    require_private_network()

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray, String

    from modular_vtol_allocator.allocation.allocator import Allocator
    from modular_vtol_allocator.ros import allocator_node
    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_allocator.ros.formation import FORMATION_QOS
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
    nominal = Allocator(vehicle, 'fa').allocate(wrench).commands
    loaded = Allocator(formations[1].vehicle, 'fa').allocate(wrench).commands
    builds = []  # the node's whole re-plan: the update read by the loader, the allocator and its bounds
    values = dict(allocator_node.DEFAULTS)
    for k in range(min(args.updates, 40)):
        start = time.perf_counter()
        formation = apply_update(formations[k], formation_message(formations[k + 1]))
        allocator_node.build_allocator(formation.vehicle, values, formation).attainable_magnitude_bounds()
        builds.append((time.perf_counter() - start) * 1e3)

    process = start_process('allocator', args.executor, VEHICLE, vehicle.n_modules)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('reconfiguration_probe', context=context)
    keep_all = QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    commands: list[tuple[float, int]] = []  # (arrival, model: 0 nominal, 1 loaded, -1 neither)
    answered: set[int] = set()
    answer_stamps: list[int] = []  # setpoint stamps of the answers, in order: the i-th is commands[i]'s
    node_latency = [0.0]
    node_status: dict[str, str] = {}

    def on_commands(msg: Any) -> None:
        data = np.array(msg.data).reshape(-1, 4)
        model = 0 if np.allclose(data, nominal, atol=1e-6) else 1 if np.allclose(data, loaded, atol=1e-6) else -1
        commands.append((time.monotonic(), model))

    def on_achieved(msg: Any) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        answered.add(stamp)
        answer_stamps.append(stamp)

    def on_diagnostics(msg: Any) -> None:
        for status in msg.status:
            for value in status.values:
                node_status[value.key] = value.value
                if value.key == 'max_formation_latency_ms':
                    node_latency[0] = float(value.value)

    node.create_subscription(Float64MultiArray, 'module_commands', on_commands, keep_all)
    node.create_subscription(WrenchStamped, 'achieved_wrench', on_achieved, keep_all)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    setpoints = node.create_publisher(WrenchStamped, 'wrench_setpoint', 100)
    updates = node.create_publisher(String, 'formation_update', FORMATION_QOS)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    message = rm.wrench_to_msg(wrench, rm.seconds_to_stamp(0.0), rm.BODY_FRAME + '_frd')
    clock = node.get_clock()
    sent: list[int] = []
    published: list[float] = []
    published_stamps: list[int] = []  # node-clock stamps of the updates, to compare with setpoint stamps
    try:
        end = time.monotonic() + 30.0
        while node.count_subscribers('wrench_setpoint') < 1 or node.count_subscribers('formation_update') < 1:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > end:
                raise SystemExit('allocator_node did not come up')
        while not answered:  # both directions matched: an answer came back
            setpoints.publish(message)
            executor.spin_once(timeout_sec=0.01)
            if time.monotonic() > end:
                raise SystemExit('allocator_node did not answer')
        answered.clear()
        answer_stamps.clear()
        commands.clear()
        start = time.perf_counter()
        duration = (args.updates + 1) * args.interval
        next_update = args.interval
        while (elapsed := time.perf_counter() - start) < duration:
            due = int(elapsed * RATE_HZ) + 1
            while len(sent) < due:
                now = clock.now()
                message.header.stamp = now.to_msg()
                setpoints.publish(message)
                sent.append(now.nanoseconds)
            if elapsed >= next_update and len(published) < args.updates:
                k = len(published)
                updates.publish(String(data=formation_message(formations[k + 1])))
                published.append(time.monotonic())
                published_stamps.append(clock.now().nanoseconds)
                next_update += args.interval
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
        first = next((t for t, model in commands if t >= at and model == target), None)
        if first is not None:
            latencies.append((first - at) * 1e3)
    # control cycles: setpoints sent after the update that were still answered on the old model
    cycles = []
    pairs = list(zip(answer_stamps, (model for _, model in commands), strict=False))
    for k, at in enumerate(published_stamps):
        target = 1 if k % 2 == 0 else 0
        old = 0
        for stamp, model in pairs:
            if stamp <= at:
                continue
            if model == target:
                cycles.append(float(old))
                break
            old += 1
    missed = sum(1 for stamp in sent if stamp not in answered)
    neither = sum(1 for _, model in commands if model == -1)
    print(f'machine: {cpu_model()}, {load()}')
    print(
        f'allocator_node (planar3, own process, {args.executor} executor), '
        f'setpoints at {RATE_HZ:g} Hz, {len(published)} updates'
    )
    print(
        f'setpoints sent {len(sent)}, answered {len(sent) - missed}, missed {missed}; '
        f'commands of neither model {neither}'
    )
    print(f'updates followed {len(latencies)} of {len(published)}')
    print(f'update -> first command on it, at the probe (ms = control periods): {percentile_row(latencies)}')
    print(f'setpoints sent after an update and still answered on the old formation: {percentile_row(cycles)}')
    print(f'node: update arrival -> first command published on it, max {node_latency[0]:.3f} ms')
    applied, refused = node_status.get('formation_updates_applied'), node_status.get('formation_updates_refused')
    print(f"node: updates applied {applied}, refused {refused} ({node_status.get('last_formation_refusal')})")
    print(f'the same re-plan on the control thread would stall one cycle by (ms): {percentile_row(builds)}')
    return 0


def _change(k: int) -> dict[str, Any]:
    """Update k: the payload attached (even k) or detached (odd k)."""
    return {'attach_payload': PAYLOAD} if k % 2 == 0 else {'detach_payload': True}


if __name__ == '__main__':
    raise SystemExit(main())
