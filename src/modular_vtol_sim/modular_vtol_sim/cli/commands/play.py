"""``modular-vtol play DIR``: republish a bag with its recorded timing (or as fast as
possible), optionally looping and publishing ``/clock``.

The same options are those of ``ros2 run modular_vtol_sim player_node``.
"""

from __future__ import annotations

import argparse
from typing import Any

from modular_vtol_sim.ros.bag_options import add_play_arguments, check_play_arguments


def register(subparsers: Any) -> None:
    """Add the ``play`` subcommand."""
    parser = subparsers.add_parser('play', help='republish a rosbag2 bag with its timing')
    add_play_arguments(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Play until the end (or, with ``--loop``, until SIGINT/SIGTERM)."""
    check_play_arguments(args)
    from modular_vtol_sim.ros import player_node

    return player_node.play(args)
