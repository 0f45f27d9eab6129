"""The failsafe chain end to end: a dead controller ends in released outputs at the autopilot.

Real node processes (the project's graph runner) in the loopback-only namespace:
sim_node -> odom -> controller_node -> wrench_setpoint -> allocator_node ->
module_commands -> mavlink_bridge -> RC_CHANNELS_OVERRIDE -> an emulated ArduPilot on
127.0.0.1. The controller is killed with SIGKILL (no goodbye on any topic). Then:

1. the allocator sees no setpoint for ``setpoint_timeout`` and holds hover for at most
   ``failsafe_hold``, then stops publishing module_commands;
2. the bridge finds its commands older than ``command_timeout`` and sends the failsafe
   (the planar3 map releases all 12 channels back to the RC radio).

So the release must reach the autopilot within the sum of the three, plus
:data:`TOLERANCE_S` for detection periods (the allocator's 10 ms watchdog, the bridge's
10 ms loop), DDS delivery and scheduling on a loaded 2-core machine.
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'mavlink'))  # the emulator and harness

from harness import REPO, is_release, started_emulators, wait_for  # noqa: E402

from modular_vtol_sim.ros.graph import Graph, NodeSpec  # noqa: E402
from modular_vtol_sim.ros.runner import load_node_parameters  # noqa: E402

pytestmark = pytest.mark.ros

PARAMS = REPO / 'config' / 'params'
VEHICLE = str(REPO / 'config' / 'vehicles' / 'planar3.yaml')
OUTPUT_MAP = str(REPO / 'config' / 'mavlink' / 'planar3_ardupilot.yaml')
#: Outputs of the planar3 map (3 modules x [thrust, vane_x, vane_y, vane_z]).
CHANNELS = 12
#: The allocator's hover hold after losing its setpoints (s), passed explicitly.
FAILSAFE_HOLD = 0.5
#: Detection periods, DDS delivery and scheduling on a loaded 2-core machine (s).
TOLERANCE_S = 0.5
#: Wall seconds for the four processes to start, discover each other and fly.
START_TIMEOUT = 60.0


def chain_specs(autopilot_port: int) -> list[NodeSpec]:
    """The four nodes with the shipped parameter files (paths made absolute), each
    configuring and activating itself."""
    sim = load_node_parameters(PARAMS / 'sim.yaml') | {'vehicle_file': VEHICLE, 'autostart': True}
    controller = load_node_parameters(PARAMS / 'controller.yaml') | {
        'vehicle_file': VEHICLE,
        'mode': 'fa',
        'autostart': True,
    }
    allocator = load_node_parameters(PARAMS / 'allocator.yaml') | {
        'autostart': True,
        'vehicle_file': VEHICLE,
        'mode': 'fa',
        'failsafe_hold': FAILSAFE_HOLD,
    }
    bridge = load_node_parameters(PARAMS / 'mavlink_bridge.yaml') | {
        'output_map_file': OUTPUT_MAP,
        'vehicle_file': VEHICLE,
        'link_urls': [f'fc=udpout:127.0.0.1:{autopilot_port}'],
        'autostart': True,
    }
    return [
        NodeSpec('modular_vtol_sim', 'sim_node', 'sim_node', sim),
        NodeSpec('modular_vtol_allocator', 'controller_node', 'controller_node', controller),
        NodeSpec('modular_vtol_allocator', 'allocator_node', 'allocator_node', allocator),
        # The bridge's odom is the autopilot's estimate: keep it off the sim's topic.
        NodeSpec('modular_vtol_allocator', 'mavlink_bridge', 'mavlink_bridge', bridge, (('odom', 'autopilot_odom'),)),
    ]


def test_killed_controller_ends_in_the_bridge_failsafe(ros_context, tmp_path):
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from modular_vtol_allocator.ros import messages as rm

    probe = Node('chain_probe', namespace='/vtol', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(probe)
    setpoint_pub = probe.create_publisher(PoseStamped, 'pose_setpoint', 10)
    last_wrench = [-1.0]  # monotonic time of the controller's latest wrench_setpoint
    probe.create_subscription(
        WrenchStamped, 'wrench_setpoint', lambda _: last_wrench.__setitem__(0, time.monotonic()), 10
    )
    hover_1m = rm.pose_to_msg(np.array([0.0, 0.0, -1.0]), np.eye(3), rm.seconds_to_stamp(0.0))

    def tick() -> None:
        setpoint_pub.publish(hover_1m)
        executor.spin_once(timeout_sec=0.0)

    log_path = tmp_path / 'graph.log'
    with started_emulators() as emulators, open(log_path, 'w', encoding='utf-8') as log:
        autopilot = emulators(heartbeat_rate=20.0, rc_override_time=30.0)  # only the bridge may release
        specs = chain_specs(autopilot.port)
        parameters = {spec.name: spec.parameters for spec in specs}
        command_timeout = float(parameters['mavlink_bridge']['command_timeout'])
        repeat_period = float(parameters['mavlink_bridge']['failsafe_repeat_period'])
        bound = float(parameters['allocator_node']['setpoint_timeout']) + FAILSAFE_HOLD + command_timeout + TOLERANCE_S
        graph = Graph(specs, '/vtol', tmp_path / 'graph', log=log)
        try:
            graph.start()

            def controlled_flight() -> bool:
                """All outputs driven by fresh commands while the controller publishes."""
                graph.check_running()
                now = time.monotonic()
                with autopilot.lock:
                    latest = autopilot.override_log[-1] if autopilot.override_log else None
                return (
                    len(autopilot.rc_outputs()) == CHANNELS
                    and now - last_wrench[0] < command_timeout
                    and latest is not None
                    and now - latest[0] < command_timeout
                    and not is_release(latest[1], CHANNELS)
                )

            flying = wait_for(controlled_flight, START_TIMEOUT, tick)
            controller = next(n for n in graph.nodes if n.spec.name == 'controller_node')
            killed = time.monotonic()
            controller.signal(signal.SIGKILL)

            def final_failsafe() -> float | None:
                """Arrival of the release after which only releases came, once the bridge has
                repeated it twice (the allocator has stayed silent that long); else None.
                A DDS stall longer than command_timeout during the hover hold may cause an
                earlier failsafe that fresh hover commands end again: that one is not final."""
                with autopilot.lock:
                    overrides = [(t, v) for t, v in autopilot.override_log if t > killed]
                active = [k for k, (_, values) in enumerate(overrides) if not is_release(values, CHANNELS)]
                tail = overrides[active[-1] + 1 :] if active else overrides
                return tail[0][0] if len(tail) >= 3 else None

            wait_for(lambda: final_failsafe() is not None, bound + 3 * repeat_period + 5.0, tick)
            released = final_failsafe()
        finally:
            graph.stop()
            executor.shutdown()
            probe.destroy_node()
    output = log_path.read_text(encoding='utf-8')[-4000:]
    assert flying, f'the controller never drove the {CHANNELS} outputs:\n{output}'
    assert released is not None, f'no lasting failsafe reached the autopilot:\n{output}'
    latency = released - killed
    print(f'controller SIGKILL -> failsafe at the autopilot: {latency:.3f} s (bound {bound:.3f} s)')
    assert latency <= bound
