"""The recorder over DDS (run through scripts/netns-run): bags it writes read back
with the published values by rosbags and by mcap + mcap-ros2-support; offered QoS
and discovered types in the metadata; SIGTERM mid-recording leaves a readable bag
holding exactly the messages received."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from bags_support import PUBLISHER_SCRIPT, REPO, plain_mcap, plain_rosbags, python_command
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from project_publisher import N_MODULES, expected_values
from rosbags.typesys import Stores, get_typestore

from modular_vtol_sim.bags.reader import iter_decoded, read_summary

pytestmark = pytest.mark.ros

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
NAMESPACE = '/v'
#: Topics the test publisher offers, and their types as the graph reports them.
PUBLISHED = {
    '/v/odom': 'nav_msgs/msg/Odometry',
    '/v/module_commands': 'std_msgs/msg/Float64MultiArray',
    '/v/disturbance_wrench': 'geometry_msgs/msg/WrenchStamped',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
RELIABLE_TOPICS = ('/v/odom', '/v/module_commands', '/diagnostics')
RECORDER_EXE = REPO / '.venv' / 'lib' / 'modular_vtol_sim' / 'recorder_node'
RECEIVED = re.compile(r'recorder: received (\d+) messages, wrote (\d+) to ')
PROCESS_TIMEOUT_S = 30.0


@pytest.fixture(autouse=True)
def _private_network(ros_context):  # noqa: ANN001 - only checks the namespace and gives a context
    """DDS tests run only in the loopback-only namespace."""
    return ros_context


def start_publisher(count: int, rate_hz: float, *wait_for: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        python_command(
            str(PUBLISHER_SCRIPT),
            '--namespace',
            NAMESPACE,
            '--count',
            str(count),
            '--rate-hz',
            str(rate_hz),
            *(['--wait-for', *wait_for] if wait_for else []),
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ.copy(),
    )


def wait_subscribed(recorder: subprocess.Popen[str], n_topics: int) -> list[str]:
    """Lines of the recorder up to its ``n_topics``-th ``subscribed`` line."""
    lines: list[str] = []
    while sum('recorder: subscribed' in line for line in lines) < n_topics:
        line = recorder.stdout.readline()
        if not line:
            raise AssertionError(f'recorder ended early: {lines} {recorder.stderr.read()}')
        lines.append(line)
    return lines


def stop(process: subprocess.Popen[str], sig: int) -> tuple[str, str]:
    process.send_signal(sig)
    out, err = process.communicate(timeout=PROCESS_TIMEOUT_S)
    assert process.returncode == 0, err
    return out, err


def closed_split_messages(bag: Path) -> int:
    """Messages in the split files the recorder has closed (all but the newest); 0 while
    one of them cannot be read yet."""
    files = sorted(bag.glob('*.mcap'), key=lambda f: int(re.search(r'(\d+)\.mcap$', f.name).group(1)))
    total = 0
    for file in files[:-1]:
        try:
            with file.open('rb') as stream:
                summary = make_reader(stream).get_summary()
        except Exception:  # still being finalised: not closed yet
            return 0
        if summary is None or summary.statistics is None:
            return 0
        total += summary.statistics.message_count
    return total


def wait_until(condition, what: str, timeout: float = PROCESS_TIMEOUT_S) -> None:  # noqa: ANN001
    """Poll ``condition`` every 20 ms for up to ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f'no {what} after {timeout:g} s')
        time.sleep(0.02)


def mcap_messages(bag: Path) -> list[tuple[str, int, dict]]:
    values = []
    for file in sorted(bag.glob('*.mcap')):
        with file.open('rb') as stream:
            for _, channel, message, decoded in make_reader(
                stream, decoder_factories=[DecoderFactory()]
            ).iter_decoded_messages(log_time_order=True):
                values.append((channel.topic, message.log_time, plain_mcap(decoded)))
    return values


def check_published_values(topic: str, msg: dict) -> None:
    """``msg`` (plain) is round i of the test publisher, i from its stamp or first value."""
    if topic == '/v/odom':
        i = msg['header']['stamp']['sec']
        p, o = msg['pose']['pose']['position'], msg['pose']['pose']['orientation']
        assert [p['x'], p['y'], p['z'], o['x'], o['y'], o['z'], o['w']] == expected_values(i)['odom']
    elif topic == '/v/module_commands':
        i = int(msg['data'][0])
        assert msg['data'] == expected_values(i)['module_commands']
        assert len(msg['data']) == N_MODULES * 4
    elif topic == '/v/disturbance_wrench':
        i = msg['header']['stamp']['sec']
        f, t = msg['wrench']['force'], msg['wrench']['torque']
        assert [f['x'], f['y'], f['z'], t['x'], t['y'], t['z']] == expected_values(i)['disturbance_wrench']
    else:
        (status,) = msg['status']
        i = int(status['values'][0]['value'])
        assert status['name'] == 'allocator' and status['level'] == i % 2 and status['message'] == f'round {i}'


@pytest.mark.parametrize(('storage', 'compress'), [('mcap', True), ('mcap', False), ('sqlite3', False)])
def test_recorded_values_types_and_qos(tmp_path: Path, storage: str, compress: bool) -> None:
    rounds = 60
    bag = tmp_path / 'bag'
    recorder = subprocess.Popen(
        python_command(
            '-m',
            'modular_vtol_sim.cli.main',
            'record',
            '-o',
            str(bag),
            '--namespace',
            NAMESPACE,
            '-s',
            storage,
            *(['--compress'] if compress else []),
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ.copy(),
    )
    publisher = start_publisher(rounds, rate_hz=200.0)
    try:
        publisher_out, _ = publisher.communicate(timeout=PROCESS_TIMEOUT_S)
        assert f'publisher: published {rounds}' in publisher_out
        out, _ = stop(recorder, signal.SIGINT)
    finally:
        for process in (publisher, recorder):
            process.kill()
    received, written = map(int, RECEIVED.search(out).groups())

    summary = read_summary(bag)
    counts = {t.name: t.count for t in summary.topics}
    assert {t.name: t.msgtype for t in summary.topics} == PUBLISHED
    assert all(counts[t] == rounds for t in RELIABLE_TOPICS), counts
    assert 0 < counts['/v/disturbance_wrench'] <= rounds
    assert received == written == summary.message_count == sum(counts.values())

    by_rosbags = [(t, s, plain_rosbags(m, TYPESTORE)) for t, s, m in iter_decoded(bag)]
    assert len(by_rosbags) == received
    for topic, _, msg in by_rosbags:
        check_published_values(topic, msg)
    if storage == 'mcap':
        assert sorted(mcap_messages(bag), key=lambda m: (m[1], m[0])) == sorted(by_rosbags, key=lambda m: (m[1], m[0]))

    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == storage
    offered = {
        t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
        for t in info['topics_with_message_count']
    }
    assert [q['durability'] for q in offered['/v/module_commands']] == ['transient_local']
    assert [q['reliability'] for q in offered['/v/disturbance_wrench']] == ['best_effort']
    assert [q['reliability'] for q in offered['/v/odom']] == ['reliable']


def test_sigterm_mid_recording_leaves_a_readable_bag_of_every_received_message(tmp_path: Path) -> None:
    bag = tmp_path / 'bag'
    # As `modular-vtol run --record` starts it: the ros2 run entry point, node name and
    # namespace by remapping, settings in a parameter file (a key without namespace
    # would match /recorder_node only).
    params = tmp_path / 'recorder.yaml'
    params.write_text(
        yaml.safe_dump(
            {
                '/**/recorder_node': {
                    'ros__parameters': {
                        'output': str(bag),
                        'topics': ['odom', 'module_commands'],
                        'split_duration_s': 0.5,
                        'use_sim_time': True,
                    }
                }
            }
        )
    )
    recorder = subprocess.Popen(
        [
            str(RECORDER_EXE),
            '--ros-args',
            '-r',
            '__node:=recorder_node',
            '-r',
            f'__ns:={NAMESPACE}',
            '--params-file',
            str(params),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ.copy(),
    )
    publisher = start_publisher(0, 500.0, 'odom', 'module_commands')
    try:
        wait_subscribed(recorder, 2)
        wait_until(lambda: closed_split_messages(bag) > 500, 'two split files holding over 500 messages')
        assert publisher.poll() is None, 'the publisher must still be publishing'
        out, _ = stop(recorder, signal.SIGTERM)
        publisher.send_signal(signal.SIGTERM)
        publisher.communicate(timeout=PROCESS_TIMEOUT_S)
    finally:
        for process in (publisher, recorder):
            process.kill()
    received, written = map(int, RECEIVED.search(out).groups())
    assert received > 500

    summary = read_summary(bag)
    assert received == written == summary.message_count
    assert len(summary.files) >= 2
    messages = [(t, plain_rosbags(m, TYPESTORE)) for t, _, m in iter_decoded(bag)]
    assert len(messages) == received
    assert len(mcap_messages(bag)) == received
    for topic, msg in messages:
        check_published_values(topic, msg)
    # Reliable and a deep queue: the received odom rounds are consecutive.
    rounds = [m['header']['stamp']['sec'] for t, m in messages if t == '/v/odom']
    assert rounds == list(range(rounds[0], rounds[0] + len(rounds)))
