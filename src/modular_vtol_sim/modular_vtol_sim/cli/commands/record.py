"""``modular-vtol record -o DIR [TOPICS...]``: record topics into a rosbag2 bag.

Default topics: the project's (:data:`modular_vtol_sim.ros.topics.PROJECT_TOPICS`),
relative ones in ``--namespace``. Stops on SIGINT or SIGTERM with the bag closed.
The same options are those of ``ros2 run modular_vtol_sim recorder_node``.

``--flush-interval S`` (parameter ``flush_interval_s``, default
:data:`~modular_vtol_sim.bags.writer.DEFAULT_FLUSH_INTERVAL_S`) is the longest time
received messages stay in memory: if the recorder is killed (SIGKILL, power loss of
the process) the bag loses at most about that much of its last messages, and stays
readable (``modular-vtol bag reindex DIR`` if a kill fell inside a write). A shorter
interval writes more often, in smaller pieces (with ``--compress``, a little less
compression); a longer one the reverse. A full disk stops the recorder with one
error line naming the bag and exit status 2, the bag closed with what was flushed.
"""

from __future__ import annotations

import argparse
from typing import Any

from modular_vtol_model.errors import CommandError
from modular_vtol_sim.ros.bag_options import RecordSettings, add_record_arguments


def register(subparsers: Any) -> None:
    """Add the ``record`` subcommand."""
    parser = subparsers.add_parser('record', help='record topics into a rosbag2 bag (mcap or sqlite3)')
    add_record_arguments(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Record until SIGINT or SIGTERM."""
    if args.all and args.topics:
        raise CommandError('give either --all or topics, not both')
    settings = RecordSettings.from_args(args)
    settings.check()
    from modular_vtol_sim.ros import recorder_node

    return recorder_node.record(settings, namespace=args.namespace)
