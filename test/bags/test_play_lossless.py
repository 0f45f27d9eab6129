"""``modular-vtol play`` loses nothing by default (through scripts/netns-run): a bag
written with BagWriter, played at --rate 4 into a recorder that is already running,
arrives whole, topic by topic; the player's acknowledgement pacing; --start-offset past
the end of the bag is a user error."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from collections import Counter
from pathlib import Path
from types import SimpleNamespace

import pytest
from bags_support import python_command, sample_messages
from rclpy.serialization import serialize_message

from modular_vtol_sim.bags.reader import iter_messages
from modular_vtol_sim.bags.writer import BagWriter

PROCESS_TIMEOUT_S = 60.0
POLL_S = 0.02
START_NS = 1_700_000_000_000_000_000
#: Recorded at 1 kHz (odom) and 250 Hz (commands) for 1.5 s: 1500 + 375 messages.
ODOM_PERIOD_NS = 1_000_000
COMMANDS_EVERY = 4
N_ODOM = 1500
TOPICS = {'/v/odom': 'nav_msgs/msg/Odometry', '/v/module_commands': 'std_msgs/msg/Float64MultiArray'}
RECEIVED = re.compile(r'recorder: received (\d+) messages, wrote (\d+) to ')


@pytest.fixture
def dense_bag(tmp_path: Path) -> Path:
    path = tmp_path / 'dense'
    with BagWriter(path) as bag:
        handles = {name: bag.add_topic(name, msgtype) for name, msgtype in TOPICS.items()}
        for i in range(N_ODOM):
            messages = sample_messages(i)
            stamp = START_NS + i * ODOM_PERIOD_NS
            bag.write(handles['/v/odom'], stamp, serialize_message(messages['/v/odom']))
            if i % COMMANDS_EVERY == 0:
                bag.write(handles['/v/module_commands'], stamp, serialize_message(messages['/v/module_commands']))
    return path


def topic_counts(bag: Path) -> Counter[str]:
    return Counter(m.topic for m in iter_messages(bag))


def wait_until(condition, describe) -> None:  # noqa: ANN001
    deadline = time.monotonic() + PROCESS_TIMEOUT_S
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f'{describe()} after {PROCESS_TIMEOUT_S:g} s')
        time.sleep(POLL_S)


@pytest.mark.ros
def test_rate_4_into_a_running_recorder_loses_nothing(ros_context, dense_bag: Path, tmp_path: Path) -> None:  # noqa: ANN001
    import rclpy

    played = topic_counts(dense_bag)
    assert played == {'/v/odom': N_ODOM, '/v/module_commands': N_ODOM // COMMANDS_EVERY}
    recorded = tmp_path / 'recorded'
    recorder = subprocess.Popen(
        python_command('-m', 'modular_vtol_sim.cli.main', 'record', '-o', str(recorded), *TOPICS),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ.copy(),
    )
    probe = rclpy.create_node('lossless_probe', context=ros_context)
    try:
        # The recorder runs (its node is on the graph); it subscribes a topic only once a
        # publisher of it appears, i.e. once the player has started.
        wait_until(lambda: 'recorder' in probe.get_node_names(), lambda: 'no recorder node on the graph')
        player = subprocess.run(
            python_command('-m', 'modular_vtol_sim.cli.main', 'play', str(dense_bag), '--rate', '4'),
            capture_output=True,
            text=True,
            env=os.environ.copy(),
            timeout=PROCESS_TIMEOUT_S,
            check=False,
        )
        assert player.returncode == 0, player.stderr
        assert f'player: published {sum(played.values())} messages' in player.stdout
        recorder.send_signal(signal.SIGINT)
        out, err = recorder.communicate(timeout=PROCESS_TIMEOUT_S)
    finally:
        probe.destroy_node()
        recorder.kill()
    assert recorder.returncode == 0, err
    received, wrote = map(int, RECEIVED.search(out).groups())
    assert received == wrote == sum(played.values())
    assert topic_counts(recorded) == played


def test_publish_waits_for_acks_every_window() -> None:
    from modular_vtol_sim.ros import player_node

    window = player_node.ACK_WINDOW
    assert 0 < window < player_node.PUBLISHER_DEPTH
    events: list[str] = []

    class FakePublisher:
        def publish(self, data: bytes) -> None:
            events.append('publish')

        def wait_for_all_acked(self, timeout) -> bool:  # noqa: ANN001
            events.append('wait')
            return True

    node = SimpleNamespace(
        publishers_by_topic={'/a': FakePublisher()}, unacknowledged={'/a': 0}, ack_timeouts=0, published=0
    )
    n = 2 * window + 3
    for _ in range(n):
        player_node.PlayerNode.publish(node, '/a', b'')
    # a wait before message window + 1 and 2 window + 1, never more than window unacknowledged
    expected = ['publish'] * window + ['wait'] + ['publish'] * window + ['wait'] + ['publish'] * 3
    assert events == expected
    assert node.published == n


def play_command(bag: Path, *options: str) -> subprocess.CompletedProcess[str]:
    """``modular-vtol play BAG OPTIONS`` run to its end (no subscriber needed)."""
    return subprocess.run(
        python_command('-m', 'modular_vtol_sim.cli.main', 'play', str(bag), *options),
        capture_output=True,
        text=True,
        env=os.environ.copy(),
        timeout=PROCESS_TIMEOUT_S,
        check=False,
    )


def test_start_offset_past_the_end_is_a_user_error(dense_bag: Path) -> None:
    duration_s = (N_ODOM - 1) * ODOM_PERIOD_NS / 1e9
    result = play_command(dense_bag, '--start-offset', f'{duration_s + 0.5:g}')
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
    assert 'past the end of the bag' in result.stderr
    assert 'Traceback' not in result.stderr


def test_no_wait_and_wait_for_subscribers_exclude_each_other(dense_bag: Path) -> None:
    result = play_command(dense_bag, '--no-wait', '--wait-for-subscribers')
    assert result.returncode == 2
    assert result.stderr.startswith('usage: modular-vtol play ')
