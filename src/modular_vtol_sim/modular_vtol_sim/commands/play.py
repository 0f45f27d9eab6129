"""``modular-vtol play DIR``: republish a bag with its recorded timing (or as fast as
possible), optionally looping and publishing ``/clock``.

The same options are those of ``ros2 run modular_vtol_sim player_node``.
"""
from __future__ import annotations

import argparse
from typing import Any

from modular_vtol_sim.commands import CommandError

#: ``/clock`` rate when ``--clock`` is given without one (Hz), as ``ros2 bag play``.
DEFAULT_CLOCK_HZ = 40.0
#: How long ``--wait-for-subscribers`` waits (s).
DEFAULT_SUBSCRIBER_TIMEOUT_S = 10.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The player's options (shared by ``modular-vtol play`` and ``player_node``)."""
    parser.add_argument('bag', metavar='DIR', help='rosbag2 directory')
    parser.add_argument('-r', '--rate', type=float, default=1.0, metavar='R', help='time scale (default 1)')
    parser.add_argument('--fast', action='store_true', help='publish as fast as possible, ignoring the timing')
    parser.add_argument('-l', '--loop', action='store_true', help='play again and again until stopped')
    parser.add_argument(
        '--clock', type=float, nargs='?', const=DEFAULT_CLOCK_HZ, metavar='HZ',
        help=f'publish the bag time on /clock at HZ (default {DEFAULT_CLOCK_HZ:g}); a recorded /clock is not replayed',
    )
    parser.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics (as in the bag)')
    parser.add_argument('--start-offset', type=float, default=0.0, metavar='S', help='skip the first S seconds')
    parser.add_argument(
        '--wait-for-subscribers', action='store_true',
        help=f'start only when every played topic has a subscriber (at most {DEFAULT_SUBSCRIBER_TIMEOUT_S:g} s)',
    )


def check_args(args: argparse.Namespace) -> None:
    """Reject impossible option values."""
    if not args.rate > 0:
        raise CommandError(f'--rate must be > 0, got {args.rate:g}')
    if args.start_offset < 0:
        raise CommandError(f'--start-offset must be >= 0, got {args.start_offset:g}')
    if args.clock is not None and not args.clock > 0:
        raise CommandError(f'--clock must be > 0 Hz, got {args.clock:g}')


def register(subparsers: Any) -> None:
    """Add the ``play`` subcommand."""
    parser = subparsers.add_parser('play', help='republish a rosbag2 bag with its timing')
    add_arguments(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Play until the end (or, with ``--loop``, until SIGINT/SIGTERM)."""
    check_args(args)
    from modular_vtol_sim import player_node

    return player_node.play(args)
