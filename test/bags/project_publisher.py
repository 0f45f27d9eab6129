"""A test publisher of project topics with values that are a known function of the index.

Run as a script (``python project_publisher.py --namespace /v --count 50 --rate-hz 100``)
inside scripts/netns-run; the tests import :func:`expected_values` to check bags.
Message ``i`` carries ``i`` in its header stamp (sec = i) or in its first value.
Publishes ``odom`` (reliable), ``module_commands`` (reliable, transient local),
``disturbance_wrench`` (best effort) and ``/diagnostics``; prints
``publisher: published N`` and exits after ``--count`` rounds (0 = until SIGTERM).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time

#: Modules in the test ``module_commands``.
N_MODULES = 3
#: Longest wait for the subscribers, and for them to acknowledge the last messages (s).
MATCH_TIMEOUT_S = 20.0
ACK_TIMEOUT_S = 10.0


def expected_values(i: int) -> dict[str, list[float]]:
    """Values of round ``i``: odom position + quaternion, commands (3 x 4), disturbance."""
    a = 0.01 * i
    half = 0.5 * a
    return {
        'odom': [1.0 + a, -2.0 * a, 0.5 + math.sin(a), 0.0, 0.0, math.sin(half), math.cos(half)],
        'module_commands': [float(i) + 0.25 * k + 1e-9 * k * i for k in range(N_MODULES * 4)],
        'disturbance_wrench': [0.1 * i, -0.2, 0.3, 1e-3 * i, 0.0, -1e-3],
    }


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--namespace', default='/')
    parser.add_argument('--count', type=int, default=10)
    parser.add_argument('--rate-hz', type=float, default=100.0)
    parser.add_argument(
        '--wait-for',
        nargs='*',
        default=['odom', 'module_commands', 'disturbance_wrench', 'diagnostics'],
        help='publishers that must have a subscriber before publishing starts',
    )
    args = parser.parse_args()

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Float64MultiArray

    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    # rclpy's own SIGTERM handler would invalidate the context before the last tick.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('project_publisher', namespace=args.namespace)
    odom = node.create_publisher(Odometry, 'odom', QoSProfile(depth=1000))
    commands = node.create_publisher(
        Float64MultiArray,
        'module_commands',
        QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL),
    )
    disturbance = node.create_publisher(
        WrenchStamped,
        'disturbance_wrench',
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT),
    )
    diagnostics = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
    waited = [
        {'odom': odom, 'module_commands': commands, 'disturbance_wrench': disturbance, 'diagnostics': diagnostics}[name]
        for name in args.wait_for
    ]
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    while any(p.get_subscription_count() < 1 for p in waited) and time.monotonic() < deadline:
        time.sleep(0.01)
    period = 1.0 / args.rate_hz
    start = time.monotonic()
    i = 0
    try:
        while not stop and (args.count == 0 or i < args.count):
            values = expected_values(i)
            msg = Odometry()
            msg.header.stamp.sec = i
            msg.header.frame_id = 'odom'
            msg.child_frame_id = 'base_link'
            p, o = msg.pose.pose.position, msg.pose.pose.orientation
            p.x, p.y, p.z, o.x, o.y, o.z, o.w = values['odom']
            odom.publish(msg)
            commands.publish(Float64MultiArray(data=values['module_commands']))
            w = WrenchStamped()
            w.header.stamp.sec = i
            w.header.frame_id = 'base_link'
            f, t = w.wrench.force, w.wrench.torque
            f.x, f.y, f.z, t.x, t.y, t.z = values['disturbance_wrench']
            disturbance.publish(w)
            status = DiagnosticStatus(
                level=DiagnosticStatus.WARN if i % 2 else DiagnosticStatus.OK,
                name='allocator',
                message=f'round {i}',
                values=[KeyValue(key='round', value=str(i))],
            )
            diagnostics.publish(DiagnosticArray(status=[status]))
            i += 1
            delay = start + i * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        # The last messages acknowledged by every reliable subscriber before the participant goes.
        for publisher in (odom, commands, diagnostics):
            publisher.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
    finally:
        print(f'publisher: published {i}', flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
