"""The player over DDS (run through scripts/netns-run): recorded timing kept within
5 % at rate 1 and 2; --fast, --topics, --start-offset, --loop and --clock."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from bags_support import python_command, sample_messages
from rclpy.serialization import serialize_message

from modular_vtol_sim.bags.writer import BagWriter

pytestmark = pytest.mark.ros

#: The issue's criterion: played duration within 5 % of recorded duration / rate.
TIMING_TOLERANCE = 0.05
N_MESSAGES = 40
START_NS = 1_700_000_000_000_000_000
PROCESS_TIMEOUT_S = 30.0


def recorded_gaps_ns() -> list[int]:
    """Irregular gaps: 10, 20, 30, 40 ms repeating (total 0.97 s for 40 messages)."""
    return [10_000_000 * (1 + k % 4) for k in range(N_MESSAGES - 1)]


@pytest.fixture
def timed_bag(tmp_path: Path) -> tuple[Path, np.ndarray]:
    """A bag of N_MESSAGES odom messages (stamp sec = index) and /clock, with irregular gaps."""
    path = tmp_path / 'timed'
    stamps = START_NS + np.concatenate([[0], np.cumsum(recorded_gaps_ns())])
    with BagWriter(path) as bag:
        odom = bag.add_topic('/v/odom', 'nav_msgs/msg/Odometry')
        clock = bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        for i, stamp in enumerate(stamps):
            messages = sample_messages(i)
            bag.write(odom, int(stamp), serialize_message(messages['/v/odom']))
            bag.write(clock, int(stamp), serialize_message(messages['/clock']))
    return path, stamps


class Listener:
    """Write times (the publisher's source timestamps, s) and indices of odom, and /clock values (ns)."""

    def __init__(self, context) -> None:  # noqa: ANN001
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile
        from rosgraph_msgs.msg import Clock

        self.node = Node('listener', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.odom: list[tuple[float, int]] = []
        self.clock: list[int] = []
        self.node.create_subscription(
            Odometry,
            '/v/odom',
            # the time the player wrote it (DDS source timestamp): the player's timing,
            # without this listener's scheduling delays on a loaded machine
            lambda m, info: self.odom.append((info['source_timestamp'] * 1e-9, m.header.stamp.sec)),
            QoSProfile(depth=1000),
        )
        self.node.create_subscription(
            Clock,
            '/clock',
            lambda m: self.clock.append(m.clock.sec * 10**9 + m.clock.nanosec),
            100,
        )

    def spin_while(self, process: subprocess.Popen[str], until=None) -> None:  # noqa: ANN001
        deadline = time.monotonic() + PROCESS_TIMEOUT_S
        while process.poll() is None and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)
            if until is not None and until():
                return
        for _ in range(20):
            self.executor.spin_once(timeout_sec=0.005)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def play(bag: Path, *options: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        python_command('-m', 'modular_vtol_sim.cli.main', 'play', str(bag), '--wait-for-subscribers', *options),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ.copy(),
    )


@pytest.mark.parametrize('rate', [1.0, 2.0])
def test_playback_keeps_recorded_timing(ros_context, timed_bag, rate: float) -> None:  # noqa: ANN001
    bag, stamps = timed_bag
    listener = Listener(ros_context)
    try:
        player = play(bag, '--rate', str(rate), '--topics', '/v/odom')
        listener.spin_while(player)
        out, err = player.communicate(timeout=PROCESS_TIMEOUT_S)
    finally:
        listener.close()
    assert player.returncode == 0, err
    assert f'player: published {N_MESSAGES}' in out
    assert [i for _, i in listener.odom] == list(range(N_MESSAGES))
    received = np.array([t for t, _ in listener.odom])
    expected_gaps = np.diff(stamps) / 1e9 / rate
    played_gaps = np.diff(received)
    ratio = (received[-1] - received[0]) / ((stamps[-1] - stamps[0]) / 1e9 / rate)
    assert abs(ratio - 1.0) < TIMING_TOLERANCE, (
        f'played/recorded duration {ratio:.4f}; largest gap error '
        f'{np.max(np.abs(played_gaps - expected_gaps)) * 1e3:.2f} ms'
    )


def test_fast_start_offset_and_topic_selection(ros_context, timed_bag) -> None:  # noqa: ANN001
    bag, stamps = timed_bag
    offset_s = 0.5
    first = int(np.searchsorted(stamps - stamps[0], offset_s * 1e9))
    listener = Listener(ros_context)
    try:
        player = play(bag, '--fast', '--topics', '/v/odom', '--start-offset', str(offset_s))
        listener.spin_while(player)
        out, err = player.communicate(timeout=PROCESS_TIMEOUT_S)
    finally:
        listener.close()
    assert player.returncode == 0, err
    assert [i for _, i in listener.odom] == list(range(first, N_MESSAGES))
    assert listener.clock == []


def test_loop_with_clock_replaces_the_recorded_clock(ros_context, timed_bag) -> None:  # noqa: ANN001
    bag, stamps = timed_bag
    listener = Listener(ros_context)
    try:
        player = play(bag, '--loop', '--clock', '100', '--rate', '4')
        listener.spin_while(player, until=lambda: len(listener.odom) >= N_MESSAGES + 10)
        player.send_signal(signal.SIGTERM)
        out, err = player.communicate(timeout=PROCESS_TIMEOUT_S)
    finally:
        listener.close()
    assert player.returncode == 0, err
    indices = [i for _, i in listener.odom]
    assert indices[: N_MESSAGES + 10] == list(range(N_MESSAGES)) + list(range(10))
    # /clock is the player's bag time (between the first and last stamp), not the
    # recorded /clock messages (whose nanosec is 999999999).
    clock = np.array(listener.clock)
    assert len(clock) > 5
    assert np.all((clock >= stamps[0]) & (clock <= stamps[-1] + 10**8))
    assert not np.any(clock % 10**9 == 999_999_999)
