"""Options of the bag nodes, ``recorder_node`` and ``player_node``, shared with the
``modular-vtol record`` and ``play`` commands (same names, same checks).

A killed recorder loses at most about ``flush_interval_s`` of its last messages (see
:mod:`modular_vtol_sim.bags.writer`).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

from modular_vtol_model.errors import CommandError
from modular_vtol_sim.bags.writer import DEFAULT_FLUSH_INTERVAL_S, SplitPolicy, StorageFormat
from modular_vtol_sim.ros.topics import PROJECT_TOPICS

#: Bytes per MB of ``--split-size``.
BYTES_PER_MB = 1_000_000
#: Subscription queue of the recorder: 1 s at 1 kHz, so a slow write never drops.
DEFAULT_QUEUE_DEPTH = 1000


def add_record_arguments(parser: argparse.ArgumentParser, output_required: bool = True) -> None:
    """The recorder's options (shared by ``modular-vtol record`` and ``recorder_node``,
    where ``-o`` may come from the ``output`` parameter instead)."""
    parser.add_argument('topics', nargs='*', metavar='TOPIC', help='topics to record (default: the project topics)')
    parser.add_argument('-o', '--output', required=output_required, metavar='DIR', help='bag directory to create')
    parser.add_argument('-a', '--all', action='store_true', help='record every topic on the graph')
    parser.add_argument('--namespace', default='/', metavar='NS', help='vehicle namespace of relative topics')
    parser.add_argument(
        '-s',
        '--storage',
        choices=[f.value for f in StorageFormat],
        default=StorageFormat.MCAP.value,
        help='storage plugin (default mcap)',
    )
    parser.add_argument(
        '--compress',
        action='store_true',
        help='zstd: mcap chunk compression, sqlite3 per-message compression',
    )
    parser.add_argument(
        '--split-size', type=float, default=0.0, metavar='MB', help='start a new file after MB of messages (0: never)'
    )
    parser.add_argument(
        '--split-duration', type=float, default=0.0, metavar='S', help='start a new file after S seconds (0: never)'
    )
    parser.add_argument(
        '--flush-interval',
        type=float,
        default=DEFAULT_FLUSH_INTERVAL_S,
        metavar='S',
        help=f'write received messages to the file at least every S seconds: a killed recorder loses at most '
        f'about S of its last messages (default {DEFAULT_FLUSH_INTERVAL_S:g}; shorter: more, smaller writes)',
    )
    parser.add_argument(
        '--queue-depth',
        type=int,
        default=DEFAULT_QUEUE_DEPTH,
        metavar='N',
        help=f'subscription queue depth (default {DEFAULT_QUEUE_DEPTH})',
    )
    parser.add_argument(
        '--executor',
        choices=['events', 'single'],
        default='events',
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
        """The settings of parsed :func:`add_record_arguments` options (``-o`` may be empty)."""
        return cls(
            output=args.output or '',
            topics=tuple(args.topics) or PROJECT_TOPICS,
            all=args.all,
            storage=args.storage,
            compress=args.compress,
            split_size_mb=args.split_size,
            split_duration_s=args.split_duration,
            flush_interval_s=args.flush_interval,
            queue_depth=args.queue_depth,
            executor=args.executor,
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


#: ``/clock`` rate when ``--clock`` is given without one (Hz), as ``ros2 bag play``.
DEFAULT_CLOCK_HZ = 40.0
#: How long the player waits for subscribers before it plays (s), ``--wait-timeout``.
DEFAULT_SUBSCRIBER_TIMEOUT_S = 10.0


def add_play_arguments(parser: argparse.ArgumentParser) -> None:
    """The player's options (shared by ``modular-vtol play`` and ``player_node``)."""
    parser.add_argument('bag', metavar='DIR', help='rosbag2 directory')
    parser.add_argument('-r', '--rate', type=float, default=1.0, metavar='R', help='time scale (default 1)')
    parser.add_argument('--fast', action='store_true', help='publish as fast as possible, ignoring the timing')
    parser.add_argument('-l', '--loop', action='store_true', help='play again and again until stopped')
    parser.add_argument(
        '--clock',
        type=float,
        nargs='?',
        const=DEFAULT_CLOCK_HZ,
        metavar='HZ',
        help=f'publish the bag time on /clock at HZ (default {DEFAULT_CLOCK_HZ:g}); a recorded /clock is not replayed',
    )
    parser.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics (as in the bag)')
    parser.add_argument('--start-offset', type=float, default=0.0, metavar='S', help='skip the first S seconds')
    wait = parser.add_mutually_exclusive_group()
    wait.add_argument(
        '--no-wait',
        action='store_true',
        help='start at once (default: first wait until every played topic has a subscriber, at most --wait-timeout)',
    )
    wait.add_argument(
        '--wait-for-subscribers',
        action='store_true',
        help='a played topic still without subscriber after --wait-timeout is an error (exit 2) '
        '(default: say so and play anyway)',
    )
    parser.add_argument(
        '--wait-timeout',
        type=float,
        default=DEFAULT_SUBSCRIBER_TIMEOUT_S,
        metavar='S',
        help=f'longest wait for subscribers (default {DEFAULT_SUBSCRIBER_TIMEOUT_S:g} s)',
    )


def check_play_arguments(args: argparse.Namespace) -> None:
    """Reject impossible option values."""
    if not args.rate > 0:
        raise CommandError(f'--rate must be > 0, got {args.rate:g}')
    if not (math.isfinite(args.start_offset) and args.start_offset >= 0):
        raise CommandError(f'--start-offset must be >= 0, got {args.start_offset:g}')
    if args.clock is not None and not args.clock > 0:
        raise CommandError(f'--clock must be > 0 Hz, got {args.clock:g}')
    if not (math.isfinite(args.wait_timeout) and args.wait_timeout >= 0):
        raise CommandError(f'--wait-timeout must be >= 0 s, got {args.wait_timeout:g}')
