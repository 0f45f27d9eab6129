"""``modular-vtol record -o DIR [TOPICS...]``: record topics into a rosbag2 bag.

Default topics: the project's (:data:`modular_vtol_sim.topics.PROJECT_TOPICS`),
relative ones in ``--namespace``. Stops on SIGINT or SIGTERM with the bag closed.
The same options are those of ``ros2 run modular_vtol_sim recorder_node``.

``--flush-interval S`` (parameter ``flush_interval_s``, default
:data:`~modular_vtol_sim.bag_writer.DEFAULT_FLUSH_INTERVAL_S`) is the longest time
received messages stay in memory: if the recorder is killed (SIGKILL, power loss of
the process) the bag loses at most about that much of its last messages, and stays
readable (``modular-vtol bag reindex DIR`` if a kill fell inside a write). A shorter
interval writes more often, in smaller pieces (with ``--compress``, a little less
compression); a longer one the reverse. A full disk stops the recorder with one
error line naming the bag and exit status 2, the bag closed with what was flushed.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from modular_vtol_sim.bag_writer import DEFAULT_FLUSH_INTERVAL_S, SplitPolicy, StorageFormat
from modular_vtol_sim.commands import CommandError
from modular_vtol_sim.topics import PROJECT_TOPICS

#: Bytes per MB of ``--split-size``.
BYTES_PER_MB = 1_000_000
#: Subscription queue of the recorder: 1 s at 1 kHz, so a slow write never drops.
DEFAULT_QUEUE_DEPTH = 1000


def add_arguments(parser: argparse.ArgumentParser, output_required: bool = True) -> None:
    """The recorder's options (shared by ``modular-vtol record`` and ``recorder_node``,
    where ``-o`` may come from the ``output`` parameter instead)."""
    parser.add_argument('topics', nargs='*', metavar='TOPIC', help='topics to record (default: the project topics)')
    parser.add_argument('-o', '--output', required=output_required, metavar='DIR', help='bag directory to create')
    parser.add_argument('-a', '--all', action='store_true', help='record every topic on the graph')
    parser.add_argument('--namespace', default='/', metavar='NS', help='vehicle namespace of relative topics')
    parser.add_argument(
        '-s', '--storage', choices=[f.value for f in StorageFormat], default=StorageFormat.MCAP.value,
        help='storage plugin (default mcap)',
    )
    parser.add_argument(
        '--compress', action='store_true',
        help='zstd: mcap chunk compression, sqlite3 per-message compression',
    )
    parser.add_argument('--split-size', type=float, default=0.0, metavar='MB',
                        help='start a new file after MB of messages (0: never)')
    parser.add_argument('--split-duration', type=float, default=0.0, metavar='S',
                        help='start a new file after S seconds (0: never)')
    parser.add_argument(
        '--flush-interval', type=float, default=DEFAULT_FLUSH_INTERVAL_S, metavar='S',
        help=f'write received messages to the file at least every S seconds: a killed recorder loses at most '
             f'about S of its last messages (default {DEFAULT_FLUSH_INTERVAL_S:g}; shorter: more, smaller writes)',
    )
    parser.add_argument(
        '--queue-depth', type=int, default=DEFAULT_QUEUE_DEPTH, metavar='N',
        help=f'subscription queue depth (default {DEFAULT_QUEUE_DEPTH})',
    )
    parser.add_argument(
        '--executor', choices=['events', 'single'], default='events',
        help='rclpy executor: events (EventsExecutor, fastest) or single (SingleThreadedExecutor)',
    )


@dataclass(frozen=True)
class RecordSettings:
    """What to record and how; the ROS parameters of ``recorder_node`` have these names.

    Attributes:
        split_size_mb: MB of serialized messages per file, 0 for no size split.
        split_duration_s: seconds per file, 0 for no time split.
        flush_interval_s: longest time messages stay in memory before they are
            written (s, > 0): what a crash can lose.
    """

    output: str
    topics: tuple[str, ...] = PROJECT_TOPICS
    all: bool = False
    storage: str = StorageFormat.MCAP.value
    compress: bool = False
    split_size_mb: float = 0.0
    split_duration_s: float = 0.0
    flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S
    queue_depth: int = DEFAULT_QUEUE_DEPTH
    executor: str = 'events'

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> RecordSettings:
        """The settings of parsed :func:`add_arguments` options (``-o`` may be empty)."""
        return cls(
            output=args.output or '', topics=tuple(args.topics) or PROJECT_TOPICS, all=args.all,
            storage=args.storage, compress=args.compress, split_size_mb=args.split_size,
            split_duration_s=args.split_duration, flush_interval_s=args.flush_interval,
            queue_depth=args.queue_depth, executor=args.executor,
        )

    def check(self) -> None:
        """Reject impossible settings and an existing output, before any DDS starts."""
        if not self.output:
            raise CommandError('no output bag: give -o DIR or the output parameter')
        if Path(self.output).exists():
            raise CommandError(f'{self.output} exists already; choose a new bag directory')
        for name, value in (('split size', self.split_size_mb), ('split duration', self.split_duration_s)):
            if not (math.isfinite(value) and value >= 0):
                raise CommandError(f'{name} must be >= 0 (0: no split), got {value:g}')
        if not (math.isfinite(self.flush_interval_s) and self.flush_interval_s > 0):
            raise CommandError(f'flush interval must be > 0 s, got {self.flush_interval_s:g}')
        if self.queue_depth < 1:
            raise CommandError(f'queue depth must be >= 1, got {self.queue_depth}')
        if self.storage not in {f.value for f in StorageFormat}:
            raise CommandError(f"storage must be one of {', '.join(f.value for f in StorageFormat)}")
        if self.executor not in ('events', 'single'):
            raise CommandError(f"executor must be 'events' or 'single', got {self.executor!r}")

    def split_policy(self) -> SplitPolicy:
        """The split policy of these settings."""
        return SplitPolicy(
            max_bytes=int(self.split_size_mb * BYTES_PER_MB) if self.split_size_mb else None,
            max_duration_ns=int(self.split_duration_s * 1e9) if self.split_duration_s else None,
        )


def register(subparsers: Any) -> None:
    """Add the ``record`` subcommand."""
    parser = subparsers.add_parser('record', help='record topics into a rosbag2 bag (mcap or sqlite3)')
    add_arguments(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Record until SIGINT or SIGTERM."""
    if args.all and args.topics:
        raise CommandError('give either --all or topics, not both')
    settings = RecordSettings.from_args(args)
    settings.check()
    from modular_vtol_sim import recorder_node

    return recorder_node.record(settings, namespace=args.namespace)
