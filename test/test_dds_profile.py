"""The Fast DDS profiles of the project parse whole: the one every test, demo and
benchmark runs under (``config/dds/fastdds_loopback.xml``, set by ``scripts/netns-run``,
checked to be this checkout's) and the one the graph runner gives its nodes when none is
set (``config/dds/fastdds_writers.xml``). Fast DDS drops a file with any error in it,
and with it the loopback-only transports and the writers' short heartbeat period. A
reader frozen under a flood gets a slow writer's samples at once when it resumes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from node_testing import wait_until  # noqa: E402

pytestmark = pytest.mark.ros

PROFILES = Path(__file__).resolve().parents[1] / 'config' / 'dds'
VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')

#: A participant with a reliable writer and a reader: every profile kind the file holds is loaded.
ENDPOINTS = """
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('profile_check')
node.create_publisher(String, 'profile_check', 10)
node.create_subscription(String, 'profile_check', lambda _: None, 10)
node.destroy_node()
rclpy.shutdown()
print('endpoints made')
"""


def test_the_loopback_profile_is_this_checkouts(ros_context) -> None:  # noqa: ANN001, ARG001 (the namespace check)
    for variable in VARIABLES:
        assert Path(os.environ[variable]).resolve() == PROFILES / 'fastdds_loopback.xml'


@pytest.mark.parametrize('profile', ['fastdds_loopback.xml', 'fastdds_writers.xml'])
def test_the_profile_parses(ros_context, profile: str) -> None:  # noqa: ANN001, ARG001 (the namespace check)
    environment = {**os.environ, **dict.fromkeys(VARIABLES, str(PROFILES / profile))}
    result = subprocess.run(
        [sys.executable, '-c', ENDPOINTS], capture_output=True, text=True, timeout=120, env=environment
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip().endswith('endpoints made')
    output = result.stdout + result.stderr  # Fast DDS logs on stdout
    assert 'XMLPARSER' not in output, output[-2000:]


#: A reader of ``/profile_check/slow`` that prints each sample's number as it arrives.
SLOW_READER = """
import rclpy
from std_msgs.msg import Int32
rclpy.init()
node = rclpy.create_node('slow_reader')
node.create_subscription(Int32, '/profile_check/slow', lambda m: print(m.data, flush=True), 100)
node.create_subscription(Int32, '/profile_check/flood', lambda m: None, 100)
rclpy.spin(node)
"""
#: The slow writer's period (s) and the flood's messages per slow sample while the reader is frozen.
SLOW_PERIOD_S = 0.2
FLOOD_PER_SLOW = 400
#: Longest wait, after the reader resumes, for the samples it missed (s): well above a
#: 50 ms heartbeat period and the repair on a loaded machine; below the 2 s that remain
#: of Fast DDS's default 3 s period, which starts with the first sample the frozen
#: reader did not acknowledge.
REPAIR_WAIT_S = 1.0


def test_a_reader_that_was_stalled_gets_a_slow_writers_samples_at_once(ros_context) -> None:  # noqa: ANN001
    """A reader process frozen (SIGSTOP, as a starved recorder is) while a flood fills its
    shared-memory queue misses samples of a writer that publishes five times a second;
    they come back with the writer's next heartbeat. With Fast DDS's default period of
    3 s they would still be missing when :data:`REPAIR_WAIT_S` is over."""
    import rclpy
    from std_msgs.msg import Int32

    node = rclpy.create_node('slow_writer', context=ros_context)
    slow = node.create_publisher(Int32, '/profile_check/slow', 100)
    flood = node.create_publisher(Int32, '/profile_check/flood', 100)
    reader = subprocess.Popen(
        [sys.executable, '-c', SLOW_READER], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    received: list[int] = []
    lines = threading.Thread(target=lambda: received.extend(int(line) for line in reader.stdout), daemon=True)
    lines.start()
    sent = [0]

    def publish_slow() -> None:
        slow.publish(Int32(data=sent[0]))
        sent[0] += 1
        time.sleep(SLOW_PERIOD_S)  # the writer's rate, not a wait for the reader

    try:
        wait_until(lambda: bool(received), action=publish_slow)
        reader.send_signal(signal.SIGSTOP)
        for _ in range(5):
            for n in range(FLOOD_PER_SLOW):
                flood.publish(Int32(data=n))
            publish_slow()
        reader.send_signal(signal.SIGCONT)
        last = sent[0]
        publish_slow()
        wait_until(lambda: set(range(received[0], last + 1)) <= set(received), timeout=REPAIR_WAIT_S)
    finally:
        reader.kill()
        reader.wait()
        node.destroy_node()
