"""Helpers that build output maps and run a bridge loop against emulators (127.0.0.1 only)."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from autopilot_emulator import UINT16_MAX, AutopilotEmulator
from pymavlink.dialects.v20 import common as mavlink2
from scipy.spatial.transform import Rotation

from modular_vtol_allocator.mavlink.bridge import BridgeSettings, MavlinkBridge
from modular_vtol_allocator.mavlink.link import LinkSettings
from modular_vtol_allocator.mavlink.output_map import OutputMap, output_map_from_mapping
from modular_vtol_model.model.state import RigidBodyState

LOOPBACK = '127.0.0.1'
REPO = Path(__file__).resolve().parents[2]

#: Fast link timing for tests: 20 Hz heartbeats, 0.5 s link timeout.
FAST_LINK = LinkSettings(heartbeat_period=0.05, link_timeout=0.5, ack_timeout=0.1, max_retries=3)
#: One hover-ish command per module: T = 6 N (u = 0.5), vanes 0.2, -0.1, 0.05 rad.
COMMAND_ROW = [6.0, 0.2, -0.1, 0.05]

THRUST = {'curve': [0.0, 0.0, 24.0], 'pwm_min': 1100, 'pwm_max': 1900}
VANE = {'angle_range': 0.4, 'pwm_trim': 1500, 'pwm_range': 400, 'pwm_min': 1000, 'pwm_max': 2000, 'direction': 1}


@contextmanager
def started_emulators() -> Iterator[Callable[..., AutopilotEmulator]]:
    """A factory of started emulators (keyword arguments of :class:`AutopilotEmulator`),
    all stopped on exit."""
    started: list[AutopilotEmulator] = []

    def make(**kwargs: Any) -> AutopilotEmulator:
        emulator = AutopilotEmulator(**kwargs).start()
        started.append(emulator)
        return emulator

    try:
        yield make
    finally:
        for emulator in started:
            emulator.stop()


def is_release(values: tuple[int, ...], channels: int) -> bool:
    """Whether an RC_CHANNELS_OVERRIDE releases channels 1..``channels`` (MAVLink common.xml:
    0 on channels 1-8, UINT16_MAX - 1 on 9-18)."""
    return all(v == (0 if ch <= 8 else UINT16_MAX - 1) for ch, v in enumerate(values[:channels], start=1))


def first_release_after(emulator: AutopilotEmulator, since: float, channels: int) -> float | None:
    """Arrival time at the emulator of the first release override after ``since``."""
    with emulator.lock:
        log = list(emulator.override_log)
    return next((t for t, values in log if t > since and is_release(values, channels)), None)


def wait_for(condition: Callable[[], bool], timeout: float, action: Callable[[], Any] | None = None) -> bool:
    """Poll ``condition`` every 10 ms (doing ``action`` first) for up to ``timeout`` s; its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if action is not None:
            action()
        if condition():
            return True
        time.sleep(0.01)
    return condition()


def free_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (bind 0, read back)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def link_entry(name: str, url: str, backend: str, channels: dict[int, list[int]], **extra: Any) -> dict[str, Any]:
    return {
        'name': name,
        'url': url,
        'backend': backend,
        'target_system': extra.pop('target_system', 1),
        'channels': channels,
        **extra,
    }


def single_link_data(url: str, backend: str, n_modules: int = 1, **extra: Any) -> dict[str, Any]:
    """Output-map data with all modules on one link 'fc', module i on outputs 4i+1 .. 4i+4."""
    channels = {i: [4 * i + k for k in range(1, 5)] for i in range(n_modules)}
    return {
        'modules': n_modules,
        'thrust': THRUST,
        'vane': VANE,
        'links': [link_entry('fc', url, backend, channels, **extra)],
    }


def single_link_map(url: str, backend: str, n_modules: int = 1, **extra: Any) -> OutputMap:
    """The :class:`OutputMap` of :func:`single_link_data`."""
    return output_map_from_mapping(single_link_data(url, backend, n_modules, **extra))


def make_bridge(output_map: OutputMap, link: LinkSettings = FAST_LINK, **settings: Any) -> MavlinkBridge:
    return MavlinkBridge(output_map, BridgeSettings(**settings), link)


def drive(
    bridge: MavlinkBridge,
    seconds: float,
    commands: np.ndarray | None = None,
    until: Callable[[], bool] | None = None,
    rate: float = 200.0,
) -> float:
    """Step (and submit ``commands``) at ``rate`` for ``seconds`` or until ``until()``; elapsed s."""
    start = time.monotonic()
    while (elapsed := time.monotonic() - start) < seconds:
        if commands is not None:
            bridge.submit(commands)
        bridge.step()
        if until is not None and until():
            return elapsed
        time.sleep(1.0 / rate)
    return elapsed


def drive_observed(
    bridge: MavlinkBridge,
    seconds: float,
    observe: Callable[[], Any],
    commands: np.ndarray | None = None,
    until: Callable[[], bool] | None = None,
    rate: float = 200.0,
) -> list[tuple[float, Any]]:
    """:func:`drive` with the clock handed to the bridge: ``(now, observe())`` after each
    step, so a test can check on which of the bridge's own clock readings a change came."""
    observed: list[tuple[float, Any]] = []
    deadline = time.monotonic() + seconds
    while (now := time.monotonic()) < deadline:
        if commands is not None:
            bridge.submit(commands, now)
        bridge.step(now)
        observed.append((now, observe()))
        if until is not None and until():
            break
        time.sleep(1.0 / rate)
    return observed


def first_change(observed: list[tuple[float, Any]], value: Any) -> tuple[float | None, float]:
    """The clock readings of the last step before ``observe()`` first gave ``value`` (None
    if that was the first step) and of that step; fails if it never did."""
    index = next((i for i, (_, v) in enumerate(observed) if v == value), None)
    assert index is not None, f'never observed {value!r}'
    return (observed[index - 1][0] if index > 0 else None), observed[index][0]


def expected_pwm(row: list[float]) -> list[int]:
    """PWM of one module row under THRUST/VANE (direction +1)."""
    thrust, *vanes = row
    u = np.sqrt(thrust / THRUST['curve'][2])
    pwm = [THRUST['pwm_min'] + u * (THRUST['pwm_max'] - THRUST['pwm_min'])]
    pwm += [VANE['pwm_trim'] + VANE['pwm_range'] * a / VANE['angle_range'] for a in vanes]
    return [int(round(p)) for p in pwm]


class FakeTransport:
    """Datagrams in, bytes out, no socket."""

    datagram = True

    def __init__(self) -> None:
        self.inbox: list[tuple[bytes, object]] = []
        self.sent: list[bytes] = []

    def read(self):
        chunks, self.inbox = self.inbox, []
        return chunks

    def write(self, data: bytes) -> None:
        self.sent.append(data)

    def accepts_peer(self, address) -> bool:
        return True

    def adopt_peer(self, address) -> None:
        return None

    def close(self) -> None:
        return None


STATE = RigidBodyState(
    position=np.array([1.0, -2.0, -3.0]),
    velocity=np.array([0.4, 0.1, -0.2]),
    rotation=Rotation.from_euler('ZYX', [0.7, 0.05, -0.1]).as_matrix(),
    angular_velocity=np.array([0.01, 0.02, -0.03]),
)


class Client:
    """A bare ground station: a UDP socket on 127.0.0.1 and a MAVLink parser.

    It answers whoever sent to it last; set :attr:`peer` to speak first.
    """

    def __init__(self, port: int = 0, system_id: int = 255) -> None:
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind((LOOPBACK, port))
        self.socket.settimeout(0.005)
        self.mav = mavlink2.MAVLink(self, system_id, 190)
        self.peer: tuple[str, int] | None = None
        self.messages: list = []

    @property
    def port(self) -> int:
        return self.socket.getsockname()[1]

    def write(self, data: bytes) -> None:
        self.socket.sendto(data, self.peer)

    def receive(self) -> None:
        try:
            data, self.peer = self.socket.recvfrom(65535)
        except (TimeoutError, BlockingIOError):
            return
        self.messages += mavlink2.MAVLink(None).parse_buffer(data) or []

    def drain(self) -> None:
        """Read every datagram waiting, without blocking."""
        self.socket.setblocking(False)
        try:
            while True:
                try:
                    data, self.peer = self.socket.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    return
                self.messages += mavlink2.MAVLink(None).parse_buffer(data) or []
        finally:
            self.socket.settimeout(0.005)

    def kinds(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for m in self.messages:
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
        return counts

    def close(self) -> None:
        self.socket.close()


class GraphProbe:
    """A ROS node (in ``namespace``) that publishes module_commands / odom and keeps
    what comes back: odom, module_outputs and the latest status of each diagnostic name."""

    def __init__(self, context, namespace: str | None = None) -> None:  # noqa: ANN001
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from std_msgs.msg import Float64MultiArray

        self.node = Node('tester', namespace=namespace, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.commands = self.node.create_publisher(Float64MultiArray, 'module_commands', 10)
        self.odom_out = self.node.create_publisher(Odometry, 'odom_in', 10)
        self.odom: list = []
        self.outputs: list = []
        self.status: dict[str, object] = {}
        self.node.create_subscription(Odometry, 'odom', self.odom.append, 10)
        self.node.create_subscription(Float64MultiArray, 'module_outputs', self.outputs.append, 10)
        self.node.create_subscription(
            DiagnosticArray, '/diagnostics', lambda m: self.status.update({s.name: s for s in m.status}), 10
        )

    def spin(self, seconds: float, publish=None, until=None) -> float:  # noqa: ANN001
        start = time.monotonic()
        while (elapsed := time.monotonic() - start) < seconds:
            if publish is not None:
                publish()
            self.executor.spin_once(timeout_sec=0.005)
            if until is not None and until():
                return elapsed
        return elapsed
