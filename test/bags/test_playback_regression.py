"""Playback regression over the whole ROS path (run through scripts/netns-run), with the
reference bag and node parameters of scripts/make-reference-bag (test/data/README.md):

- its ``wrench_setpoint`` stream, played by ``modular-vtol play`` into a live
  ``allocator_node``, gives the ``module_commands`` the bag recorded, to 1e-6, as
  recorded by ``modular-vtol record``;
- its ``module_commands`` stream, played into a live ``sim_node``, gives the recorded
  trajectory (``odom`` at the same sim times)."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml
from bags_support import REPO, python_command
from rosbags.typesys import Stores, get_typestore

from modular_vtol_sim.bags.reader import iter_decoded

pytestmark = pytest.mark.ros

DATA = REPO / 'test' / 'data'
REFERENCE_BAG = DATA / 'reference_bag'
ALLOCATOR_PARAMS = DATA / 'reference_allocator.yaml'
SIM_PARAMS = DATA / 'reference_sim.yaml'
NAMESPACE = '/vtol'
SETPOINTS = f'{NAMESPACE}/wrench_setpoint'
COMMANDS = f'{NAMESPACE}/module_commands'
ODOM = f'{NAMESPACE}/odom'
ALLOCATOR_EXE = REPO / '.venv' / 'lib' / 'modular_vtol_allocator' / 'allocator_node'
SIM_EXE = REPO / '.venv' / 'lib' / 'modular_vtol_sim' / 'sim_node'
#: The issue's tolerance on replayed commands (N, rad): the allocation is a deterministic
#: function of the setpoint; only solver round-off may differ.
COMMAND_TOLERANCE = 1e-6
#: The replayed commands drive the sim open loop: they arrive at the recorded wall times,
#: a few ms off the run's, and act from the sim's next 5 ms step, so the two trajectories
#: drift apart roughly as t^2 (about 2 mm after 0.5 s, 6 mm after 1 s, 6 cm after 2 s
#: here). Compared: the first second of sim time, to 2 cm; a thrust 1 % off would
#: already be 5 cm off in height after that second.
TRAJECTORY_HORIZON_NS = 1_000_000_000
TRAJECTORY_TOLERANCE_M = 0.02
#: odom period of the sim (publish_rate 200 Hz of reference_sim.yaml), ns.
SIM_PUBLISH_PERIOD_NS = 5_000_000
PROCESS_TIMEOUT_S = 60.0
#: Polling period of the waits on the graph and on the probe's count (s).
POLL_S = 0.02
#: Name of the node ``modular-vtol record`` runs.
RECORDER_NODE = 'recorder'
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def commands_of(bag: Path) -> np.ndarray:
    """module_commands of a bag in receive order, (n, 4 N)."""
    return np.array([np.asarray(m.data, dtype=float) for _, _, m in iter_decoded(bag, [COMMANDS], TYPESTORE)])


def replay_through(
    node_exe: Path,
    params: Path,
    played: str,
    recorded: str,
    bag: Path,
    tmp_path: Path,
    context,
    message_type: type,
    drained: Callable[[int, int, int], bool],
    overrides: dict | None = None,
) -> int:
    """Start the node (its parameter file with repository-relative files made absolute),
    record ``recorded``, play the reference bag's ``played`` into the node; returns the
    number of messages played.

    A probe in this process counts the node's messages on ``recorded``. The player's acks
    say its last messages reached the node's reader, not that the node answered them and
    the recorder got the answers (a fresh-clone run once recorded 315 of 320 commands), so
    the node is stopped only once ``drained(n_played, count_at_player_exit, count)`` holds."""
    data = yaml.safe_load(params.read_text())
    for node in data.values():
        values = node['ros__parameters']
        for key in ('vehicle_file', 'scenario_file'):
            if values.get(key):
                values[key] = str(REPO / values[key])
        values.update(overrides or {})
    params_file = tmp_path / params.name
    params_file.write_text(yaml.safe_dump(data))
    name = next(iter(data)).rsplit('/', 1)[-1]
    env = os.environ.copy()
    node = subprocess.Popen(
        [
            str(node_exe),
            '--ros-args',
            '-p',
            'autostart:=true',
            '-r',
            f'__node:={name}',
            '-r',
            f'__ns:={NAMESPACE}',
            '--params-file',
            str(params_file),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    recorder = subprocess.Popen(
        python_command('-m', 'modular_vtol_sim.cli.main', 'record', '-o', str(bag), recorded),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    probe = Probe(context, recorded, message_type)
    try:
        line = recorder.stdout.readline()
        assert f'recorder: subscribed {recorded}' in line, line + recorder.stderr.read()
        probe.wait_until_matched(name)
        player = subprocess.run(
            python_command(
                '-m',
                'modular_vtol_sim.cli.main',
                'play',
                str(REFERENCE_BAG),
                '--topics',
                played,
                '--wait-for-subscribers',
            ),
            capture_output=True,
            text=True,
            env=env,
            timeout=PROCESS_TIMEOUT_S,
            check=False,
        )
        assert player.returncode == 0, player.stderr
        n_played = int(player.stdout.rsplit('published', 1)[1].split()[0])
        at_exit = probe.count
        wait_until(
            lambda: drained(n_played, at_exit, probe.count),
            lambda: f'{recorded}: {probe.count} messages from the node after {n_played} played',
        )
        node.send_signal(signal.SIGINT)
        node.communicate(timeout=PROCESS_TIMEOUT_S)
        recorder.send_signal(signal.SIGINT)
        recorder.communicate(timeout=PROCESS_TIMEOUT_S)
        assert recorder.returncode == 0
    finally:
        probe.close()
        for process in (node, recorder):
            process.kill()
    return n_played


def wait_until(condition: Callable[[], bool], describe: Callable[[], str]) -> None:
    """Poll ``condition`` until it holds; fail with ``describe()`` after PROCESS_TIMEOUT_S."""
    deadline = time.monotonic() + PROCESS_TIMEOUT_S
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f'{describe()} (after {PROCESS_TIMEOUT_S:g} s)')
        time.sleep(POLL_S)


class Probe:
    """A node of this process with a reliable subscription on ``topic`` that counts the
    messages it receives, spun in a background thread."""

    def __init__(self, context, topic: str, message_type: type) -> None:  # noqa: ANN001
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        self.topic = topic
        self.count = 0
        self.node = rclpy.create_node('replay_probe', context=context)
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
        self.subscription = self.node.create_subscription(message_type, topic, self._received, qos)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _received(self, _msg) -> None:  # noqa: ANN001
        self.count += 1

    def wait_until_matched(self, node_name: str) -> None:
        """Wait until the graph shows ``node_name``'s publisher and the recorder's
        subscription on the topic, and the probe's own subscription is matched to a
        publisher: the recorder's line says it subscribed, not that discovery is done, and
        on a loaded machine it can take a few hundred ms, during which answers are lost."""

        def matched() -> bool:
            publishers = {i.node_name for i in self.node.get_publishers_info_by_topic(self.topic)}
            subscribers = {i.node_name for i in self.node.get_subscriptions_info_by_topic(self.topic)}
            return (
                node_name in publishers and RECORDER_NODE in subscribers and self.subscription.get_publisher_count() > 0
            )

        wait_until(matched, lambda: f'{self.topic}: {node_name} and {RECORDER_NODE} not matched')

    def close(self) -> None:
        self.executor.shutdown()
        self.thread.join(timeout=PROCESS_TIMEOUT_S)
        self.node.destroy_node()


def test_replayed_setpoints_give_the_recorded_commands(ros_context, tmp_path: Path) -> None:  # noqa: ANN001
    recorded = commands_of(REFERENCE_BAG)
    n_setpoints = sum(1 for _ in iter_decoded(REFERENCE_BAG, [SETPOINTS], TYPESTORE))
    # The run's first setpoints came before the recorder subscribed to them; the last
    # n_setpoints commands answer the recorded setpoints.
    assert len(recorded) >= n_setpoints > 100
    reference = recorded[-n_setpoints:]
    replay = tmp_path / 'replay'
    from std_msgs.msg import Float64MultiArray

    played = replay_through(
        ALLOCATOR_EXE,
        ALLOCATOR_PARAMS,
        SETPOINTS,
        COMMANDS,
        replay,
        tmp_path,
        ros_context,
        Float64MultiArray,
        # one command answers each setpoint
        lambda n_played, _at_exit, count: count >= n_played,
    )
    assert played == n_setpoints
    replayed = commands_of(replay)
    assert replayed.shape == reference.shape
    error = np.max(np.abs(replayed - reference))
    assert error < COMMAND_TOLERANCE, f'largest command difference {error:.3g}'


def trajectory_of(bag: Path) -> dict[int, np.ndarray]:
    """odom position (ENU, m) by header stamp (ns of sim time)."""
    return {
        m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: np.array(
            [m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z]
        )
        for _, _, m in iter_decoded(bag, [ODOM], TYPESTORE)
    }


def test_replayed_commands_give_the_recorded_trajectory(ros_context, tmp_path: Path) -> None:  # noqa: ANN001
    reference = trajectory_of(REFERENCE_BAG)
    replay = tmp_path / 'replay'
    from nav_msgs.msg import Odometry

    replay_through(
        SIM_EXE,
        SIM_PARAMS,
        COMMANDS,
        ODOM,
        replay,
        tmp_path,
        ros_context,
        Odometry,
        # the sim publishes odom on its own clock: one odom after the player's exit has
        # followed the last command
        lambda _n_played, at_exit, count: count > at_exit,
        {'use_sim_time': True},
    )
    replayed = trajectory_of(replay)
    compared = [t for t in sorted(set(reference) & set(replayed)) if 0 < t <= TRAJECTORY_HORIZON_NS]
    assert len(compared) == TRAJECTORY_HORIZON_NS // SIM_PUBLISH_PERIOD_NS
    error = max(float(np.max(np.abs(replayed[t] - reference[t]))) for t in compared)
    assert error < TRAJECTORY_TOLERANCE_M, f'largest position difference {error:.3g} m in the first second'
