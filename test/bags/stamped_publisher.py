"""A test publisher of 5 stamped topics at a fixed rate, for the recorder's fault tests.

Run as a script (``python stamped_publisher.py --namespace /f --rate-hz 1000 --log TICKS``)
inside scripts/netns-run. Tick ``k`` publishes on every topic a message whose header
carries ``frame_id = str(k)`` and the system-clock stamp of the tick, on an absolute
schedule. It starts when every topic has a subscriber and runs until SIGTERM; its last
tick is stamped after the signal arrived, so a test that sends SIGTERM after an event
knows the publisher outlived it. It writes one line ``k stamp_ns`` per tick to
``--log`` and prints ``publisher: published N``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

#: Topics (relative to the namespace) and their types.
TOPICS = {
    'odom': 'nav_msgs/msg/Odometry',
    'wrench_setpoint': 'geometry_msgs/msg/WrenchStamped',
    'achieved_wrench': 'geometry_msgs/msg/WrenchStamped',
    'disturbance_wrench': 'geometry_msgs/msg/WrenchStamped',
    'pose_setpoint': 'geometry_msgs/msg/PoseStamped',
}
#: Longest wait for the subscribers (s).
MATCH_TIMEOUT_S = 30.0


def read_ticks(log: Path) -> dict[int, int]:
    """The ``--log`` file: tick -> system-clock stamp (ns)."""
    ticks = {}
    for line in log.read_text().splitlines():
        k, stamp = line.split()
        ticks[int(k)] = int(stamp)
    return ticks


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--namespace', default='/')
    parser.add_argument('--rate-hz', type=float, default=1000.0)
    parser.add_argument('--log', required=True)
    args = parser.parse_args()

    import rclpy
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile
    from rclpy.signals import SignalHandlerOptions

    classes = {
        'nav_msgs/msg/Odometry': Odometry,
        'geometry_msgs/msg/WrenchStamped': WrenchStamped,
        'geometry_msgs/msg/PoseStamped': PoseStamped,
    }
    stop: list[bool] = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    # rclpy's own SIGTERM handler would invalidate the context before the last tick.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('stamped_publisher', namespace=args.namespace)
    publishers = [node.create_publisher(classes[t], name, QoSProfile(depth=1000)) for name, t in TOPICS.items()]
    messages = [classes[t]() for t in TOPICS.values()]
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    while any(p.get_subscription_count() < 1 for p in publishers) and time.monotonic() < deadline and not stop:
        time.sleep(0.01)
    period = 1.0 / args.rate_hz
    stamps: list[int] = []
    start = time.monotonic()
    try:
        while True:
            stopping = bool(stop)
            stamp = time.time_ns()
            for publisher, msg in zip(publishers, messages, strict=False):
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                msg.header.frame_id = str(len(stamps))
                publisher.publish(msg)
            stamps.append(stamp)
            if stopping:
                break
            delay = start + len(stamps) * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    finally:
        Path(args.log).write_text(''.join(f'{k} {s}\n' for k, s in enumerate(stamps)))
        print(f'publisher: published {len(stamps)}', flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
