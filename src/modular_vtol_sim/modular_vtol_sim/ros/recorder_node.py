"""``recorder_node``: record topics into a rosbag2 bag through raw (serialized) subscriptions.

A thin shell around :class:`modular_vtol_sim.bags.writer.BagWriter`. Every
:data:`DISCOVERY_PERIOD_S` the node looks at the graph; a requested topic that has a
publisher is subscribed with the type the graph reports, the publishers' offered QoS
go into the bag metadata, and each message is written with its receive time (system
clock, as ``ros2 bag record`` without ``--use-sim-time``; header stamps keep the sim
time) as it arrives, without deserialising.

Settings come from the command line (``recorder_node -o DIR [TOPICS...]``, the
options of ``modular-vtol record``) or from ROS parameters of the same names
(``output``, ``topics``, ``all``, ``storage``, ``compress``, ``split_size_mb``,
``split_duration_s``, ``queue_depth``, ``executor``), e.g. from the parameter file
``modular-vtol run --record DIR`` writes; a parameter overrides the command line.

SIGINT and SIGTERM stop the spin loop between callbacks; the bag is then closed, so
its message count equals the number of messages received. Received messages reach
the file at least every ``flush_interval_s`` (see
:mod:`modular_vtol_sim.cli.commands.record`): after SIGKILL the bag holds all but about
that much of the last messages and opens as it is (or after ``modular-vtol bag
reindex``). When the storage fails (no space left on device) the node stops, the bag
closed with what was flushed, prints one error line naming the bag and the cause,
and exits with status 2. Subscription callbacks run behind the node's
:class:`~modular_vtol_allocator.ros.callback_guard.CallbackGuard`: an exception is
logged (rate-limited) and counted, and recording goes on (the node publishes no
diagnostics). On exit the node prints one line on stdout::

    recorder: received 1234 messages, wrote 1234 to BAG

and when it subscribes to a topic, ``recorder: subscribed TOPIC TYPE`` (flushed), so
a supervisor can wait for the subscriptions it needs.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rclpy.utilities import remove_ros_args
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability

from modular_vtol_allocator.ros.callback_guard import CallbackGuard
from modular_vtol_allocator.ros.node_main import make_executor, stoppable_context
from modular_vtol_model.errors import CommandError
from modular_vtol_sim.bags.writer import BagStorageError, BagWriteError, BagWriter, StorageFormat, qos_time
from modular_vtol_sim.ros.bag_options import RecordSettings, add_record_arguments
from modular_vtol_sim.ros.topics import resolve

#: How often the graph is searched for requested topics (s); rosbag2 uses 0.1 s too.
DISCOVERY_PERIOD_S = 0.1
#: Longest wait in the spin loop before a stop request is seen (s).
STOP_POLL_S = 0.1
#: Topics of the ROS infrastructure that ``--all`` leaves out.
INFRASTRUCTURE_TOPICS = frozenset({'/rosout', '/parameter_events'})


def message_class(msgtype: str) -> Any:
    """The rclpy message class of ``pkg/msg/Type`` (imported from ``pkg.msg``)."""
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def offered_qos(info: TopicEndpointInfo) -> Qos:
    """A publisher's offered QoS as recorded in rosbag2 metadata."""
    profile = info.qos_profile
    return Qos(
        QosHistory(int(profile.history)),
        int(profile.depth),
        QosReliability(int(profile.reliability)),
        QosDurability(int(profile.durability)),
        qos_time(profile.deadline.nanoseconds),
        qos_time(profile.lifespan.nanoseconds),
        QosLiveliness(int(profile.liveliness)),
        qos_time(profile.liveliness_lease_duration.nanoseconds),
        bool(profile.avoid_ros_namespace_conventions),
    )


def subscription_qos(publishers: Sequence[TopicEndpointInfo], depth: int) -> QoSProfile:
    """The QoS that matches every publisher (rosbag2's adaptation): reliable only if all
    publishers are, transient-local only if all are; keep-last ``depth``."""
    reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
    latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class RecorderNode(Node):
    """Subscribes to the requested topics as they appear and writes them to a bag.

    The settings are ROS parameters named as the fields of
    :class:`~modular_vtol_sim.ros.bag_options.RecordSettings` (``output``, ``topics``,
    ``all``, ``storage``, ``compress``, ``split_size_mb``, ``split_duration_s``,
    ``flush_interval_s``, ``queue_depth``, ``executor``), declared with ``defaults`` as
    default values, so a parameter file (as ``modular-vtol run`` gives) sets them. Call
    :meth:`start` with the open bag; the caller closes it. ``storage_failure`` is set
    when the bag's storage failed; the caller then stops.
    """

    def __init__(self, defaults: RecordSettings, *, namespace: str = '/', context: Any = None) -> None:
        super().__init__('recorder', namespace=namespace, context=context)
        values = {
            name: self.declare_parameter(name, _parameter_default(getattr(defaults, name))).value
            for name in RecordSettings.__dataclass_fields__
        }
        values['topics'] = tuple(t for t in values['topics'] if t)
        self.settings = RecordSettings(**values)
        self.bag: BagWriter | None = None
        self.storage_failure: BagStorageError | None = None
        self.guard = CallbackGuard.for_node(self)
        self.received: dict[str, int] = {}
        self._wanted = {resolve(t, self.get_namespace()) for t in self.settings.topics}
        self._recording: dict[str, Any] = {}
        self._rejected: set[str] = set()
        # Receive times from the system clock, as ``ros2 bag record`` without
        # --use-sim-time: messages before the first /clock would otherwise be stamped 0.
        self._stamp_clock = Clock(clock_type=ClockType.SYSTEM_TIME)

    def start(self, bag: BagWriter) -> None:
        """Begin recording into ``bag``; :func:`record` calls :meth:`discover` every
        :data:`DISCOVERY_PERIOD_S` from its spin loop (no timer: rclpy 7.1's
        EventsExecutor has been seen not to fire timers, which would leave the recorder
        subscribed to nothing)."""
        self.bag = bag
        self.discover()

    @property
    def received_count(self) -> int:
        """Messages received on all topics."""
        return sum(self.received.values())

    def discover(self) -> None:
        """Subscribe to every requested topic that now has a publisher."""
        if self.bag is None:
            return
        for name, types in self.get_topic_names_and_types():
            if name in self._recording or name in self._rejected:
                continue
            if not (name in self._wanted or (self.settings.all and name not in INFRASTRUCTURE_TOPICS)):
                continue
            if len(types) != 1:
                self._reject(name, f'has several types {types}')
                continue
            publishers = self.get_publishers_info_by_topic(name)
            if not publishers:
                continue
            try:
                msg_class = message_class(types[0])
                handle = self.bag.add_topic(name, types[0], [offered_qos(p) for p in publishers])
            except BagStorageError as exc:
                self.storage_failure = exc
                return
            except (ImportError, AttributeError, ValueError, BagWriteError) as exc:
                self._reject(name, f'type {types[0]}: {exc}')
                continue
            self.received[name] = 0
            self._recording[name] = self.create_subscription(
                msg_class,
                name,
                self.guard.wrap(self._writer_for(name, handle)),
                subscription_qos(publishers, self.settings.queue_depth),
                raw=True,
            )
            print(f'recorder: subscribed {name} {types[0]}', flush=True)

    def _reject(self, name: str, reason: str) -> None:
        self._rejected.add(name)
        self.get_logger().warning(f'not recording {name}: {reason}')

    def _writer_for(self, name: str, handle: int) -> Any:
        now = self._stamp_clock.now
        write = self.bag.write  # type: ignore[union-attr]
        received = self.received

        def on_message(data: bytes) -> None:
            if self.storage_failure is not None:
                return
            received[name] += 1
            try:
                write(handle, now().nanoseconds, data)
            except BagStorageError as exc:
                self.storage_failure = exc

        return on_message


def _parameter_default(value: Any) -> Any:
    """A ROS parameter default: tuples as lists; an empty list as [''] (typed string array)."""
    if isinstance(value, tuple):
        return list(value) or ['']
    return value


def record(defaults: RecordSettings, *, namespace: str = '/', ros_args: Sequence[str] | None = None) -> int:
    """Record until SIGINT/SIGTERM with ``defaults`` overridden by ROS parameters;
    returns the exit status. See the module docstring for what is printed."""
    with stoppable_context(ros_args) as (context, stop):
        node: RecorderNode | None = None
        bag: BagWriter | None = None
        failure: BagStorageError | None = None
        try:
            node = RecorderNode(defaults, namespace=namespace, context=context)
            settings = node.settings
            settings.check()
            try:
                bag = BagWriter(
                    settings.output,
                    storage=StorageFormat(settings.storage),
                    compress=settings.compress,
                    split=settings.split_policy(),
                    flush_interval_s=settings.flush_interval_s,
                )
            except BagWriteError as exc:
                raise CommandError(str(exc)) from None
            node.start(bag)
            executor = make_executor(settings.executor, context)
            executor.add_node(node)
            next_discovery = time.monotonic() + DISCOVERY_PERIOD_S
            while not stop.is_set() and context.ok() and node.storage_failure is None:
                if time.monotonic() >= next_discovery:
                    node.discover()
                    next_discovery = time.monotonic() + DISCOVERY_PERIOD_S
                executor.spin_once(timeout_sec=min(STOP_POLL_S, DISCOVERY_PERIOD_S))
                bag.flush_if_due()
        except ExternalShutdownException:
            pass
        except BagStorageError as exc:
            failure = exc
        finally:
            if bag is not None:
                try:
                    bag.close()
                except BagStorageError as exc:
                    failure = exc
                received = node.received_count if node is not None else 0
                print(f'recorder: received {received} messages, wrote {bag.message_count} to {bag.path}', flush=True)
            if node is not None:
                failure = failure or node.storage_failure
                node.destroy_node()
    if failure is not None:
        raise CommandError(str(failure))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run modular_vtol_sim recorder_node``."""
    argv = list(sys.argv if argv is None else argv)
    parser = argparse.ArgumentParser(prog='recorder_node', description='Record topics into a rosbag2 bag.')
    add_record_arguments(parser, output_required=False)
    args = parser.parse_args(remove_ros_args(argv)[1:])
    try:
        if args.output and Path(args.output).exists():
            raise CommandError(f'{args.output} exists already; choose a new bag directory')
        return record(RecordSettings.from_args(args), namespace=args.namespace, ros_args=argv)
    except CommandError as exc:
        print(f'recorder_node: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
