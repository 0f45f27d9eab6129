"""module_commands -> MAVLink packet latency at 100 Hz and 400 Hz (p50, p99), 127.0.0.1 UDP only.

Paths measured, each at every rate:

* ``core``: ``MavlinkBridge.submit`` -> the output packet's arrival at a UDP socket that
  plays the autopilot (it sends heartbeats so the link is up), for every back-end;
* ``mavproxy``: the same through MAVProxy (``--non-interactive``) as a router, the figure
  of the common peer setup (companion computer -> MAVProxy -> autopilot);
* ``ros`` (with ``--ros``, run through ``scripts/netns-run``): ``module_commands``
  published on DDS -> ``mavlink_bridge`` node -> packet.

Run: ``.venv/bin/python bench/mavlink.py`` or
``scripts/netns-run .venv/bin/python bench/mavlink.py --ros``. With ``--realtime-priority N``
the whole benchmark process (the bridge, its links, the publisher and the socket that plays
the autopilot) runs under SCHED_FIFO N, as the node's ``realtime_priority`` parameter puts
a node process (:func:`~modular_vtol_allocator.ros.node_main.use_realtime_priority`): the
figure beside other load (e.g. a CPU hog per core).
"""

from __future__ import annotations

import argparse
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from modular_vtol_allocator.mavlink.bridge import BridgeSettings, MavlinkBridge
from modular_vtol_allocator.mavlink.link import LinkSettings, LinkState
from modular_vtol_allocator.mavlink.output_map import OutputMap, output_map_from_mapping

LOOPBACK = '127.0.0.1'
RATES = (100.0, 400.0)
#: Seconds measured per (path, back-end, rate).
DURATION = 3.0
#: A packet not seen within this time (s) is counted as lost.
RECEIVE_TIMEOUT = 0.05
COMMANDS = np.array([[6.0, 0.2, -0.1, 0.05]] * 3)
#: What each back-end's output looks like on the wire: (message type, packets per update).
OUTPUT_KIND = {
    'ardupilot_rc_override': ('RC_CHANNELS_OVERRIDE', 1),
    'ardupilot_set_servo': ('COMMAND_LONG', 12),
    'px4_set_actuator': ('COMMAND_LONG', 1),
    'px4_legacy_actuator_control': ('SET_ACTUATOR_CONTROL_TARGET', 1),
}
#: The bridge's output rate limit is set out of the way: the bench paces the commands itself.
UNLIMITED_RATE = 1e6
LINK = LinkSettings(heartbeat_period=1.0, link_timeout=3.0, telemetry_rates={'SYS_STATUS': 1.0})


def output_map(url: str, backend: str) -> OutputMap:
    """ArduPilot: planar3 (12 outputs) on one board; PX4 (6 actuator-set / 8 control outputs):
    one module per board, as in config/mavlink/planar3_px4.yaml."""
    n_modules = 1 if backend.startswith('px4') else 3
    channels = {i: [4 * i + k for k in range(1, 5)] for i in range(n_modules)}
    return output_map_from_mapping(
        {
            'modules': n_modules,
            'thrust': {'curve': [0.0, 0.0, 24.0], 'pwm_min': 1100, 'pwm_max': 1900},
            'vane': {
                'angle_range': 0.4,
                'pwm_trim': 1500,
                'pwm_range': 400,
                'pwm_min': 1000,
                'pwm_max': 2000,
                'direction': 1,
            },
            'links': [{'name': 'fc', 'url': url, 'backend': backend, 'target_system': 1, 'channels': channels}],
        }
    )


class FakeAutopilot:
    """A UDP socket that heartbeats as system 1 and timestamps output packets on arrival."""

    def __init__(self, peer: tuple[str, int] | None = None) -> None:
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind((LOOPBACK, 0))
        self.peer = peer
        self.mav = mavlink2.MAVLink(self, 1, 1)
        self._last_heartbeat = 0.0

    @property
    def port(self) -> int:
        return self.socket.getsockname()[1]

    def write(self, data: bytes) -> None:
        if self.peer is not None:
            self.socket.sendto(data, self.peer)

    def heartbeat(self) -> None:
        now = time.monotonic()
        if now - self._last_heartbeat >= 0.2:
            self._last_heartbeat = now
            self.mav.send(mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3))

    def wait_for(self, kind: str, count: int, timeout: float) -> float | None:
        """perf_counter time when the ``count``-th packet of type ``kind`` arrived, None if lost."""
        deadline = time.perf_counter() + timeout
        seen = 0
        while (left := deadline - time.perf_counter()) > 0:
            self.socket.settimeout(left)
            try:
                data, address = self.socket.recvfrom(65535)
            except TimeoutError:
                return None
            arrived = time.perf_counter()
            if self.peer is None:
                self.peer = address
            for msg in mavlink2.MAVLink(None).parse_buffer(data) or []:
                if msg.get_type() == kind:
                    seen += 1
                    if seen == count:
                        return arrived
        return None

    def drain(self) -> None:
        self.socket.setblocking(False)
        try:
            while True:
                data, address = self.socket.recvfrom(65535)
                if self.peer is None:
                    self.peer = address
        except BlockingIOError:
            pass
        finally:
            self.socket.setblocking(True)

    def close(self) -> None:
        self.socket.close()


def measure(send, step, autopilot: FakeAutopilot, kind: str, count: int, rate: float) -> tuple[list[float], int]:
    """Latencies (s) of ``DURATION * rate`` sends paced at ``rate``, and the number lost."""
    latencies, lost = [], 0
    period = 1.0 / rate
    next_tick = time.perf_counter()
    for _ in range(int(DURATION * rate)):
        autopilot.heartbeat()
        step()
        autopilot.drain()
        while time.perf_counter() < next_tick:
            pass  # spin the last part: sleep() granularity would skew the 400 Hz pacing
        next_tick = max(next_tick + period, time.perf_counter())  # late: do not catch up in a burst
        start = time.perf_counter()
        send()
        arrived = autopilot.wait_for(kind, count, RECEIVE_TIMEOUT)
        if arrived is None:
            lost += 1
        else:
            latencies.append(arrived - start)
        if (sleep := next_tick - time.perf_counter() - 0.001) > 0:
            time.sleep(sleep)
    return latencies, lost


def wait_up(bridge: MavlinkBridge, autopilot: FakeAutopilot, seconds: float = 20.0) -> None:
    deadline = time.monotonic() + seconds
    while bridge.link('fc').state is not LinkState.UP:
        if time.monotonic() > deadline:
            raise RuntimeError('link did not come up')
        autopilot.heartbeat()
        bridge.step()
        autopilot.drain()
        time.sleep(0.005)


def bench_core(backend: str, rate: float) -> tuple[list[float], int]:
    autopilot = FakeAutopilot()
    bridge = MavlinkBridge(
        output_map(f'udpout:127.0.0.1:{autopilot.port}', backend),
        BridgeSettings(max_output_rate=UNLIMITED_RATE, command_timeout=1.0),
        LINK,
    )
    autopilot.peer = bridge.link('fc').local_address
    try:
        wait_up(bridge, autopilot)
        kind, count = OUTPUT_KIND[backend]
        return measure(
            lambda: bridge.submit(COMMANDS[: bridge.map.n_modules]), bridge.step, autopilot, kind, count, rate
        )
    finally:
        bridge.close()
        autopilot.close()


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def bench_mavproxy(rate: float) -> tuple[list[float], int]:
    """bridge (udpin) <- MAVProxy --out udpout ... --master udpin <- fake autopilot."""
    mavproxy = Path(sys.executable).with_name('mavproxy.py')
    bridge = MavlinkBridge(
        output_map('udpin:127.0.0.1:0', 'ardupilot_rc_override'),
        BridgeSettings(max_output_rate=UNLIMITED_RATE, command_timeout=1.0),
        LINK,
    )
    master = free_port()
    workdir = tempfile.mkdtemp(prefix='bench-mavproxy-')
    process = subprocess.Popen(
        [
            sys.executable,
            str(mavproxy),
            '--non-interactive',
            '--master',
            f'udpin:127.0.0.1:{master}',
            '--out',
            f'udpout:127.0.0.1:{bridge.link("fc").local_address[1]}',
            '--state-basedir',
            workdir,
            '--default-modules',
            'link',
        ],
        cwd=workdir,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL,
    )
    autopilot = FakeAutopilot((LOOPBACK, master))
    try:
        wait_up(bridge, autopilot)
        return measure(lambda: bridge.submit(COMMANDS), bridge.step, autopilot, 'RC_CHANNELS_OVERRIDE', 1, rate)
    finally:
        process.terminate()
        process.wait(timeout=10)
        bridge.close()
        autopilot.close()
        shutil.rmtree(workdir, ignore_errors=True)


def bench_ros(rate: float) -> tuple[list[float], int]:
    """module_commands on DDS -> mavlink_bridge node (spinning in a thread) -> packet."""
    import rclpy
    import yaml
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray

    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_allocator.ros.mavlink_bridge_node import MavlinkBridgeNode

    autopilot = FakeAutopilot()
    workdir = Path(tempfile.mkdtemp(prefix='bench-ros-'))
    map_file = workdir / 'map.yaml'
    data = {
        'modules': 3,
        'thrust': {'curve': [0.0, 0.0, 24.0], 'pwm_min': 1100, 'pwm_max': 1900},
        'vane': {
            'angle_range': 0.4,
            'pwm_trim': 1500,
            'pwm_range': 400,
            'pwm_min': 1000,
            'pwm_max': 2000,
            'direction': 1,
        },
        'links': [
            {
                'name': 'fc',
                'url': f'udpout:127.0.0.1:{autopilot.port}',
                'backend': 'ardupilot_rc_override',
                'target_system': 1,
                'channels': {i: [4 * i + k for k in range(1, 5)] for i in range(3)},
            }
        ],
    }
    map_file.write_text(yaml.safe_dump(data))
    context = rclpy.Context()
    rclpy.init(context=context)
    node = MavlinkBridgeNode(
        context=context,
        parameter_overrides=[
            Parameter('output_map_file', value=str(map_file)),
            Parameter('max_output_rate', value=UNLIMITED_RATE),
            Parameter('command_timeout', value=1.0),
            Parameter('telemetry_rates', value=['SYS_STATUS=1']),
        ],
    )
    node.start()
    publisher_node = Node('bench_publisher', context=context)
    publisher = publisher_node.create_publisher(Float64MultiArray, 'module_commands', 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    autopilot.peer = node.bridge.link('fc').local_address
    message = rm.module_commands_to_msg(COMMANDS)
    try:
        deadline = time.monotonic() + 20.0
        while node.bridge.link('fc').state is not LinkState.UP or publisher.get_subscription_count() == 0:
            if time.monotonic() > deadline:
                raise RuntimeError('bridge node did not come up')
            autopilot.heartbeat()
            autopilot.drain()
            time.sleep(0.01)
        return measure(lambda: publisher.publish(message), lambda: None, autopilot, 'RC_CHANNELS_OVERRIDE', 1, rate)
    finally:
        executor.shutdown()
        node.destroy_node()
        publisher_node.destroy_node()
        context.try_shutdown()
        autopilot.close()
        shutil.rmtree(workdir, ignore_errors=True)


def row(path: str, backend: str, rate: float, latencies: list[float], lost: int) -> str:
    us = np.array(latencies) * 1e6
    p50, p99 = np.percentile(us, [50, 99]) if us.size else (float('nan'), float('nan'))
    return f'| {path:<9} | {backend:<27} | {rate:>5.0f} | {us.size + lost:>7} | {lost:>4} | {p50:>8.0f} | {p99:>8.0f} |'


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--ros', action='store_true', help='also the DDS path (run through scripts/netns-run)')
    parser.add_argument('--no-mavproxy', action='store_true', help='skip the MAVProxy peer figure')
    parser.add_argument('--realtime-priority', type=int, default=0, help='SCHED_FIFO priority (0: none)')
    args = parser.parse_args()
    if args.realtime_priority:
        from modular_vtol_allocator.ros.node_main import thread_scheduling, use_realtime_priority

        refused = use_realtime_priority(args.realtime_priority)
        if refused:
            raise SystemExit(f'--realtime-priority {args.realtime_priority} refused: {refused}')
        print(f'scheduling: {thread_scheduling()}')
    print(f'MAVLink output latency, {DURATION:g} s per row, 127.0.0.1 UDP, latency = send call -> packet arrival')
    print('| path      | backend                     |    Hz | samples | lost | p50 (us) | p99 (us) |')
    print('|-----------|-----------------------------|-------|---------|------|----------|----------|')
    for rate in RATES:
        for backend in OUTPUT_KIND:
            print(row('core', backend, rate, *bench_core(backend, rate)), flush=True)
        if not args.no_mavproxy:
            print(row('mavproxy', 'ardupilot_rc_override', rate, *bench_mavproxy(rate)), flush=True)
        if args.ros:
            print(row('ros', 'ardupilot_rc_override', rate, *bench_ros(rate)), flush=True)
    print('set_servo: latency to the 12th DO_SET_SERVO of an update (one per output).')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
