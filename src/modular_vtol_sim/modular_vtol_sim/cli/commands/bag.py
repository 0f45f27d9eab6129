"""``modular-vtol bag info DIR``, ``modular-vtol bag plot DIR -o OUT.png`` and
``modular-vtol bag reindex DIR``.

``info`` prints what ``ros2 bag info`` prints. ``reindex`` (the counterpart of
``ros2 bag reindex``) repairs a bag whose recorder was killed or ran out of disk
space: it moves storage files left in the staging directory into the bag (sqlite3:
rolled back to the last commit by its journal), rewrites an mcap without summary with
every complete record and a summary, and rebuilds ``metadata.yaml`` from the storage
files (:mod:`modular_vtol_sim.bags.repair`). Exit 0 with one line of what it did, 2
with one line when the directory holds no storage file or a file cannot be repaired. ``plot`` draws time series of the
topics present against their header stamps (sim time when the bag holds ``/clock``):
position and attitude from ``odom`` (world NED, ZYX of body FRD in NED), module
commands (thrust and vane angles, modules from 0), allocator saturation from
``/diagnostics``, ``disturbance_wrench`` (force in world NED, torque in body FRD), with
the saturated intervals shaded (:mod:`modular_vtol_sim.cli.plots.bag_plots`); PNG at
150 dpi, SVG or PDF by the extension of ``-o``, which is checked before the bag is read.
Each topic is found by its last name (``/ring4/odom`` -> ``odom``).
"""

from __future__ import annotations

import argparse
from typing import Any

from modular_vtol_model.errors import CommandError
from modular_vtol_sim.cli.plots.bag_plots import (
    BagSeries,
    extract_series,
    plot_series,
    rpy_from_quaternion,
    series_figure,
)

__all__ = ['BagSeries', 'extract_series', 'plot_series', 'register', 'rpy_from_quaternion', 'series_figure']


def register(subparsers: Any) -> None:
    """Add ``bag info``, ``bag plot`` and ``bag reindex``."""
    parser = subparsers.add_parser('bag', help='inspect or plot a rosbag2 bag')
    sub = parser.add_subparsers(dest='bag_command', metavar='ACTION', required=True)
    info = sub.add_parser('info', help='topics, types, counts, duration and size (like ros2 bag info)')
    info.add_argument('bag', metavar='DIR', help='rosbag2 directory')
    info.set_defaults(handler=run_info)
    plot = sub.add_parser('plot', help='time series: position, attitude, commands, saturation, disturbance')
    plot.add_argument('bag', metavar='DIR', help='rosbag2 directory')
    plot.add_argument('-o', '--output', required=True, metavar='OUT', help='figure: .png (150 dpi), .svg or .pdf')
    plot.set_defaults(handler=run_plot)
    reindex = sub.add_parser(
        'reindex',
        help='repair a bag after a crash or a full disk and rebuild metadata.yaml (like ros2 bag reindex)',
        description='Repair a bag whose recorder was killed or ran out of disk space: move storage files left in '
        'the staging directory into the bag (sqlite3: rolled back to its last commit), rewrite an mcap '
        'without summary with every complete record plus a summary and index (written beside it and '
        'renamed, so a failed repair changes nothing), and rebuild metadata.yaml from the storage files. '
        'A sound bag keeps its storage files unchanged. Exit 0 on success, 2 with one line otherwise.',
    )
    reindex.add_argument('bag', metavar='DIR', help='rosbag2 directory (holding .mcap or .db3 files)')
    reindex.set_defaults(handler=run_reindex)


def run_info(args: argparse.Namespace) -> int:
    """Print the bag summary."""
    from modular_vtol_sim.bags.reader import BagReadError, format_info, read_summary

    try:
        print(format_info(read_summary(args.bag)))
    except BagReadError as exc:
        raise CommandError(str(exc)) from None
    return 0


def run_reindex(args: argparse.Namespace) -> int:
    """Repair the bag and print one line of what was done."""
    from modular_vtol_sim.bags.repair import BagRepairError, reindex

    try:
        report = reindex(args.bag)
    except BagRepairError as exc:
        raise CommandError(str(exc)) from None
    changes = [
        f'{label} {", ".join(names)}'
        for label, names in (('recovered', report.recovered), ('repaired', report.repaired))
        if names
    ]
    print(
        f'reindexed {report.path}: {report.message_count} messages in {len(report.files)} {report.storage.value} '
        f'file(s){"; " + "; ".join(changes) if changes else ""}'
    )
    return 0


def run_plot(args: argparse.Namespace) -> int:
    """Check the output, extract and plot."""
    from modular_vtol_sim.bags.reader import BagReadError
    from modular_vtol_sim.cli.plots.output import check_figure_path

    check_figure_path(args.output, '-o')
    try:
        series = extract_series(args.bag)
    except BagReadError as exc:
        raise CommandError(str(exc)) from None
    n = plot_series(series, args.output)
    print(f'wrote {args.output}: {n} panel(s) from {args.bag}')
    return 0
