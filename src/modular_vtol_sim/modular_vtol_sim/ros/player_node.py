"""``player_node``: republish a rosbag2 bag's serialized messages with the recorded timing.

A thin shell around :mod:`modular_vtol_sim.bags.reader`: one publisher per played topic
(type as recorded), messages published raw (no deserialisation) at
``first_wall + (t - t_first) / rate``, or back to back with ``--fast``. With
``--clock HZ`` the bag time goes out on ``/clock`` (rosgraph_msgs/Clock) at HZ wall
rate (before every message with ``--fast``), and a recorded ``/clock`` is not replayed.
SIGINT/SIGTERM stop playback between messages.

Nothing is lost to a subscriber that is there when playback starts:

- by default the player first waits (at most ``--wait-timeout``, default
  :data:`~modular_vtol_sim.ros.bag_options.DEFAULT_SUBSCRIBER_TIMEOUT_S`) until every
  played topic has a matched subscriber, then plays (naming on stderr the topics that
  have none); ``--wait-for-subscribers`` makes a missing subscriber an error (exit 2),
  ``--no-wait`` starts at once;
- every publisher is reliable (also for a topic recorded best effort: a reliable
  publisher serves best-effort subscribers too) with a queue of
  :data:`PUBLISHER_DEPTH`, transient-local if every recorded publisher was;
- after every :data:`ACK_WINDOW` messages on a topic the player waits (at most
  :data:`ACK_TIMEOUT_S`) until the reliable subscribers acknowledged them, so the queue
  never drops a message a slow subscriber has not received; a late message is then
  published as soon as the subscribers caught up (the timing follows the slowest
  reliable subscriber);
- before exiting it waits the same way for the last messages.

On exit: ``player: published N messages``.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from rosbags.interfaces import QosDurability
from rosgraph_msgs.msg import Clock

from modular_vtol_allocator.ros.node_main import stoppable_context
from modular_vtol_model.errors import CommandError
from modular_vtol_sim.bags.reader import (
    NS_PER_S,
    BagReadError,
    BagSummary,
    TopicSummary,
    iter_messages,
    playback_offset_s,
    read_summary,
)
from modular_vtol_sim.ros.bag_options import add_play_arguments, check_play_arguments
from modular_vtol_sim.ros.recorder_node import message_class
from modular_vtol_sim.ros.topics import CLOCK

#: Publisher queue depth: 1 s at 1 kHz, so reliable delivery does not drop on a slow reader.
PUBLISHER_DEPTH = 1000
#: How long the player waits for reliable subscribers to acknowledge (s), during and at
#: the end of playback.
ACK_TIMEOUT_S = 5.0
#: Messages per topic between two waits for acknowledgement: half the queue, so the queue
#: never overwrites a message a reliable subscriber has not acknowledged.
ACK_WINDOW = PUBLISHER_DEPTH // 2
#: Longest sleep before a stop request or a /clock tick is seen (s).
STOP_POLL_S = 0.1
#: Below this much time to the next message the player spins instead of sleeping (s):
#: time.sleep overshoots by ~0.1 ms, which at 1 kHz would shift every message.
SPIN_BELOW_S = 0.0005


def publisher_qos(topic: TopicSummary) -> QoSProfile:
    """Reliable always (it matches reliable and best-effort subscribers alike, and loses
    nothing to the reliable ones); transient-local if every recorded publisher offered it
    (rosbag2 play)."""
    offered = topic.offered_qos
    latched = bool(offered) and all(q.durability == QosDurability.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=PUBLISHER_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class PlayerNode(Node):
    """Publishers for the played topics of a bag, and ``/clock`` on request."""

    def __init__(self, topics: Sequence[TopicSummary], publish_clock: bool, context: Any = None) -> None:
        super().__init__('player', context=context)
        self.publishers_by_topic = {
            t.name: self.create_publisher(message_class(t.msgtype), t.name, publisher_qos(t)) for t in topics
        }
        self.clock_publisher = self.create_publisher(Clock, CLOCK, 10) if publish_clock else None
        self.published = 0
        self.unacknowledged = dict.fromkeys(self.publishers_by_topic, 0)
        self.ack_timeouts = 0

    def publish(self, topic: str, data: bytes) -> None:
        """Publish one serialized message; every :data:`ACK_WINDOW` messages on ``topic``
        first wait for its reliable subscribers to acknowledge the previous ones."""
        publisher = self.publishers_by_topic[topic]
        if self.unacknowledged[topic] >= ACK_WINDOW:
            if not publisher.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S)):
                self.ack_timeouts += 1
            self.unacknowledged[topic] = 0
        publisher.publish(data)
        self.unacknowledged[topic] += 1
        self.published += 1

    def publish_clock(self, bag_time_ns: int) -> None:
        """The bag time on /clock."""
        if self.clock_publisher is None:
            return
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(bag_time_ns), NS_PER_S)
        self.clock_publisher.publish(msg)

    def wait_for_acks(self, timeout_s: float) -> bool:
        """Wait until reliable subscribers acknowledged every message (a subscriber that
        matched late gets them re-sent), at most ``timeout_s`` per topic."""
        timeout = Duration(seconds=timeout_s)
        return all([p.wait_for_all_acked(timeout) for p in self.publishers_by_topic.values()])

    def unsubscribed(self) -> list[str]:
        """The played topics without a matched subscriber."""
        return [t for t, p in self.publishers_by_topic.items() if p.get_subscription_count() == 0]


def played_topics(summary: BagSummary, requested: Sequence[str] | None, publish_clock: bool) -> list[TopicSummary]:
    """The topics to play, in bag order; ``/clock`` is left out when the player publishes it."""
    names = {t.name for t in summary.topics}
    if requested:
        missing = sorted(set(requested) - names)
        if missing:
            raise CommandError(f'{summary.path}: topic(s) not in the bag: {", ".join(missing)}')
    chosen = [t for t in summary.topics if not requested or t.name in requested]
    return [t for t in chosen if not (publish_clock and t.name == CLOCK)]


def play_once(
    node: PlayerNode,
    args: argparse.Namespace,
    topics: Sequence[str],
    stop: threading.Event,
    clock_period_s: float | None,
) -> None:
    """Play the bag once (from ``--start-offset``) with its timing, or back to back."""
    first_ns: int | None = None
    start_wall = 0.0
    next_tick = 0.0

    def bag_time(wall: float) -> int:
        return int(first_ns + (wall - start_wall) * args.rate * NS_PER_S)

    for message in iter_messages(args.bag, topics, args.start_offset):
        if stop.is_set():
            return
        if first_ns is None:
            first_ns, start_wall = message.timestamp_ns, time.monotonic()
            next_tick = start_wall
        if args.fast:
            node.publish_clock(message.timestamp_ns)
        else:
            due = start_wall + playback_offset_s(message.timestamp_ns, first_ns, args.rate)
            next_tick = _wait_until(due, stop, clock_period_s, next_tick, lambda w: node.publish_clock(bag_time(w)))
            if stop.is_set():
                return
        node.publish(message.topic, message.data)


def _wait_until(
    due: float,
    stop: threading.Event,
    clock_period_s: float | None,
    next_tick: float,
    tick: Callable[[float], None],
) -> float:
    """Sleep to wall time ``due`` (monotonic s), ticking the clock; returns the next tick."""
    while not stop.is_set():
        now = time.monotonic()
        if clock_period_s is not None and now >= next_tick:
            tick(now)
            next_tick += clock_period_s * max(1, int((now - next_tick) / clock_period_s) + 1)
            continue
        remaining = due - now
        if remaining <= 0:
            break
        wake = min(due, next_tick) if clock_period_s is not None else due
        pause = min(wake - now, STOP_POLL_S)
        if pause > SPIN_BELOW_S:
            time.sleep(pause - SPIN_BELOW_S)
    return next_tick


def wait_for_subscribers(node: PlayerNode, stop: threading.Event, timeout_s: float, required: bool) -> None:
    """Wait until every played topic has a matched subscriber, at most ``timeout_s``; then
    raise :class:`CommandError` (``required``) or say on stderr which topics have none."""
    deadline = time.monotonic() + timeout_s
    while missing := node.unsubscribed():
        if stop.is_set():
            return
        if time.monotonic() > deadline:
            problem = f'no subscriber after {timeout_s:g} s on {", ".join(missing)}'
            if required:
                raise CommandError(problem)
            print(f'player: {problem}; playing anyway', file=sys.stderr, flush=True)
            return
        time.sleep(STOP_POLL_S / 10)


def check_start_offset(summary: BagSummary, start_offset_s: float) -> None:
    """Reject a ``--start-offset`` past the end of the bag (it would play nothing)."""
    if start_offset_s > summary.duration_s:
        raise CommandError(
            f'{summary.path}: --start-offset {start_offset_s:g} s is past the end of the bag '
            f'({summary.duration_s:.3f} s long)'
        )


def play(args: argparse.Namespace, ros_args: Sequence[str] | None = None) -> int:
    """Play as ``args`` say (see :func:`modular_vtol_sim.ros.bag_options.add_play_arguments`)."""
    check_play_arguments(args)
    try:
        summary = read_summary(args.bag)
    except BagReadError as exc:
        raise CommandError(str(exc)) from None
    check_start_offset(summary, args.start_offset)
    topics = played_topics(summary, args.topics, args.clock is not None)
    with stoppable_context(ros_args) as (context, stop):
        node: PlayerNode | None = None
        try:
            node = PlayerNode(topics, publish_clock=args.clock is not None, context=context)
            if not args.no_wait:
                wait_for_subscribers(node, stop, args.wait_timeout, required=args.wait_for_subscribers)
            clock_period = None if args.clock is None else 1.0 / args.clock
            names = [t.name for t in topics]
            while not stop.is_set():
                play_once(node, args, names, stop, clock_period)
                if not args.loop:
                    break
            if not node.wait_for_acks(ACK_TIMEOUT_S) or node.ack_timeouts:
                node.get_logger().warning(f'some messages not acknowledged within {ACK_TIMEOUT_S:g} s')
        except BagReadError as exc:
            raise CommandError(str(exc)) from None
        finally:
            published = node.published if node is not None else 0
            if node is not None:
                node.destroy_node()
            print(f'player: published {published} messages', flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run modular_vtol_sim player_node``."""
    argv = list(sys.argv if argv is None else argv)
    parser = argparse.ArgumentParser(prog='player_node', description='Play a rosbag2 bag.')
    add_play_arguments(parser)
    args = parser.parse_args(remove_ros_args(argv)[1:])
    try:
        return play(args, ros_args=argv)
    except CommandError as exc:
        print(f'player_node: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
