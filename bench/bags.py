#!/usr/bin/env python3
"""Recorder benchmark: 5 topics at 1 kHz for 10 s over DDS into ``recorder_node``.

Run inside the loopback-only namespace::

    scripts/netns-run .venv/bin/python bench/bags.py [--seconds 10] [--rate-hz 1000]

One publisher process (5 reliable publishers, depth 1000: odom, wrench_setpoint,
achieved_wrench, disturbance_wrench, module_commands of 4 modules) publishes on an
absolute 1 ms schedule; ``recorder_node`` runs in its own process with each executor
(and mcap with zstd). Reported per configuration: messages published, recorded and
lost (must be 0), the recorder's CPU over the publishing window (from /proc, % of one
core) and the payload throughput (MB/s). Peers in the same run, without DDS: rosbags'
``Writer`` and our ``BagWriter`` writing the same serialized messages as fast as they
can (the upper bound of the writing part).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RECORDER = REPO / '.venv' / 'lib' / 'modular_vtol_sim' / 'recorder_node'
NAMESPACE = '/bench'
TOPICS = ('odom', 'wrench_setpoint', 'achieved_wrench', 'disturbance_wrench', 'module_commands')
CLOCK_TICKS = os.sysconf('SC_CLK_TCK')
#: Settling time after all subscriptions matched, before the clock starts (s).
SETTLE_S = 0.5
#: Time after the last message for reliable delivery to finish (s).
DRAIN_S = 1.0


def sample_messages() -> dict[str, object]:
    """One message per benchmark topic (rclpy)."""
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Float64MultiArray

    odom = Odometry()
    odom.header.frame_id, odom.child_frame_id = 'odom', 'base_link'
    odom.pose.pose.orientation.w = 1.0
    wrench = WrenchStamped()
    wrench.header.frame_id = 'base_link'
    wrench.wrench.force.z = 9.81
    commands = Float64MultiArray(data=[0.1 * k for k in range(16)])
    return {
        'odom': odom,
        'wrench_setpoint': wrench,
        'achieved_wrench': wrench,
        'disturbance_wrench': wrench,
        'module_commands': commands,
    }


def publish(seconds: float, rate_hz: float) -> int:
    """Child: publish every topic at ``rate_hz`` for ``seconds``; print counts as JSON."""
    import rclpy
    from rclpy.qos import QoSProfile

    rclpy.init()
    node = rclpy.create_node('bench_publisher', namespace=NAMESPACE)
    messages = sample_messages()
    publishers = {t: node.create_publisher(type(m), t, QoSProfile(depth=1000)) for t, m in messages.items()}
    deadline = time.monotonic() + 30.0
    while any(p.get_subscription_count() < 1 for p in publishers.values()) and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(SETTLE_S)
    period = 1.0 / rate_hz
    n_ticks = int(round(seconds * rate_hz))
    start = time.monotonic()
    late = 0
    for k in range(n_ticks):
        stamp = node.get_clock().now().to_msg()
        for topic, msg in messages.items():
            if hasattr(msg, 'header'):
                msg.header.stamp = stamp
            publishers[topic].publish(msg)
        delay = start + (k + 1) * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        else:
            late += 1
    elapsed = time.monotonic() - start
    time.sleep(DRAIN_S)
    print(json.dumps({'published': n_ticks * len(messages), 'elapsed_s': elapsed, 'late_ticks': late}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def process_cpu_s(pid: int) -> float:
    """User + system CPU time of a process so far (s), from /proc/PID/stat."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def run_config(name: str, options: list[str], seconds: float, rate_hz: float, workdir: Path) -> dict[str, object]:
    """One recorder configuration against the publisher."""
    from modular_vtol_sim.bags.reader import iter_messages, read_summary

    bag = workdir / name
    recorder = subprocess.Popen(
        [str(RECORDER), '-o', str(bag), *TOPICS, *options, '--ros-args', '-r', f'__ns:={NAMESPACE}'],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    publisher = subprocess.Popen(
        [sys.executable, __file__, 'publish', '--seconds', str(seconds), '--rate-hz', str(rate_hz)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        subscribed = 0
        while subscribed < len(TOPICS):
            line = recorder.stdout.readline()
            if not line:
                raise RuntimeError(f'recorder ended: {recorder.stderr.read()}')
            subscribed += 'recorder: subscribed' in line
        time.sleep(SETTLE_S * 0.9)
        cpu0, wall0 = process_cpu_s(recorder.pid), time.monotonic()
        time.sleep(seconds)
        cpu1, wall1 = process_cpu_s(recorder.pid), time.monotonic()
        out, _ = publisher.communicate(timeout=seconds + 60)
        stats = json.loads(out.strip().splitlines()[-1])
        recorder.send_signal(signal.SIGINT)
        recorder.communicate(timeout=60)
    finally:
        publisher.kill()
        recorder.kill()
    summary = read_summary(bag)
    payload = sum(len(m.data) for m in iter_messages(bag))
    return {
        'config': name,
        'published': stats['published'],
        'recorded': summary.message_count,
        'lost': stats['published'] - summary.message_count,
        'late_ticks': stats['late_ticks'],
        'cpu_percent': 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
        'payload_mb_s': payload / 1e6 / stats['elapsed_s'],
        'file_mb_s': summary.size_bytes / 1e6 / stats['elapsed_s'],
        'msgs_per_s': summary.message_count / stats['elapsed_s'],
    }


def direct_peers(n_messages: int, workdir: Path) -> list[dict[str, object]]:
    """rosbags Writer and our BagWriter writing the serialized messages directly (no DDS)."""
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from modular_vtol_sim.bags.writer import BagWriter

    store = get_typestore(Stores.ROS2_JAZZY)
    messages = sample_messages()
    data = {t: serialize_message(m) for t, m in messages.items()}
    types = {t: f'{type(m).__module__.split(".")[0]}/msg/{type(m).__name__}' for t, m in messages.items()}
    per_topic = n_messages // len(TOPICS)
    payload = per_topic * sum(len(d) for d in data.values())
    results = []

    def timed(name: str, write_all) -> None:  # noqa: ANN001
        cpu0 = resource.getrusage(resource.RUSAGE_SELF)
        wall0 = time.perf_counter()
        write_all()
        wall = time.perf_counter() - wall0
        cpu1 = resource.getrusage(resource.RUSAGE_SELF)
        cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
        results.append(
            {
                'config': name,
                'msgs_per_s': per_topic * len(TOPICS) / wall,
                'payload_mb_s': payload / 1e6 / wall,
                'cpu_s_per_10k': 1e4 * cpu / (per_topic * len(TOPICS)),
            }
        )

    def rosbags_writer() -> None:
        with Writer(workdir / 'peer_rosbags', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            connections = {t: writer.add_connection(f'{NAMESPACE}/{t}', types[t], typestore=store) for t in TOPICS}
            for k in range(per_topic):
                for t in TOPICS:
                    writer.write(connections[t], k * 1_000_000, data[t])

    def our_writer() -> None:
        with BagWriter(workdir / 'peer_ours', typestore=store) as bag:
            handles = {t: bag.add_topic(f'{NAMESPACE}/{t}', types[t]) for t in TOPICS}
            for k in range(per_topic):
                for t in TOPICS:
                    bag.write(handles[t], k * 1_000_000, data[t])

    timed('rosbags Writer, direct (peer)', rosbags_writer)
    timed('BagWriter, direct', our_writer)
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('mode', nargs='?', default='bench', choices=['bench', 'publish'])
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--rate-hz', type=float, default=1000.0)
    parser.add_argument('--configs', nargs='+', default=['events', 'single', 'events+zstd'])
    args = parser.parse_args()
    if args.mode == 'publish':
        return publish(args.seconds, args.rate_hz)
    if os.environ.get('MODULAR_VTOL_NETNS') != '1':
        print('bench/bags.py: run through scripts/netns-run (loopback-only namespace)', file=sys.stderr)
        return 2
    options = {
        'events': ['--executor', 'events'],
        'single': ['--executor', 'single'],
        'events+zstd': ['--executor', 'events', '--compress'],
    }
    workdir = Path(tempfile.mkdtemp(prefix='bench-bags-'))
    try:
        rows = [run_config(c, options[c], args.seconds, args.rate_hz, workdir) for c in args.configs]
        peers = direct_peers(int(args.seconds * args.rate_hz * len(TOPICS)), workdir)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    print(
        f'\nrecorder over DDS: {len(TOPICS)} topics x {args.rate_hz:g} Hz for {args.seconds:g} s '
        f'(2 cores shared; publisher in its own process)'
    )
    print(
        f"{'config':<14} {'published':>9} {'recorded':>9} {'lost':>5} {'late ticks':>10} "
        f"{'CPU %':>6} {'msg/s':>7} {'payload MB/s':>12} {'file MB/s':>9}"
    )
    for r in rows:
        print(
            f"{r['config']:<14} {r['published']:>9} {r['recorded']:>9} {r['lost']:>5} {r['late_ticks']:>10} "
            f"{r['cpu_percent']:>6.1f} {r['msgs_per_s']:>7.0f} {r['payload_mb_s']:>12.3f} {r['file_mb_s']:>9.3f}"
        )
    print('\nwriting only, same messages, no DDS (upper bound)')
    print(f"{'writer':<32} {'msg/s':>9} {'payload MB/s':>12} {'CPU s / 10k msgs':>16}")
    for r in peers:
        print(f"{r['config']:<32} {r['msgs_per_s']:>9.0f} {r['payload_mb_s']:>12.2f} {r['cpu_s_per_10k']:>16.3f}")
    return 0 if all(r['lost'] == 0 for r in rows) else 1


if __name__ == '__main__':
    sys.exit(main())
