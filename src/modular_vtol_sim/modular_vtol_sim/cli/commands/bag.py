"""``modular-vtol bag info DIR``, ``modular-vtol bag plot DIR -o OUT.png`` and
``modular-vtol bag reindex DIR``.

``info`` prints what ``ros2 bag info`` prints. ``reindex`` (the counterpart of
``ros2 bag reindex``) repairs a bag whose recorder was killed or ran out of disk
space: it moves storage files left in the staging directory into the bag (sqlite3:
rolled back to the last commit by its journal), rewrites an mcap without summary with
every complete record and a summary, and rebuilds ``metadata.yaml`` from the storage
files (:mod:`modular_vtol_sim.bags.repair`). Exit 0 with one line of what it did, 2
with one line when the directory holds no storage file or a file cannot be repaired. ``plot`` draws time series of the
topics present: position and attitude (roll, pitch, yaw; ZYX of the FLU body in ENU)
from ``odom``, module commands (thrust and vane angles), allocator saturation from
``/diagnostics`` and ``disturbance_wrench``. Each topic is found by its last name
(``/ring4/odom`` -> ``odom``).
"""

from __future__ import annotations

import argparse
import math
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from modular_vtol_model.errors import CommandError
from modular_vtol_model.model.frames import euler_from_rotation, quaternion_to_matrix
from modular_vtol_sim.ros.topics import DIAGNOSTICS, DISTURBANCE_WRENCH, MODULE_COMMANDS, ODOM, basename

#: Values per module in ``module_commands``: T, alpha_x, alpha_y, alpha_z.
ACTUATORS_PER_MODULE = 4
#: Diagnostic status names (substring, lower case) taken as the allocator's.
ALLOCATOR_STATUS = 'allocator'
#: Key of a diagnostic value that states saturation explicitly.
SATURATION_KEYS = ('status', 'saturated')


def register(subparsers: Any) -> None:
    """Add ``bag info``, ``bag plot`` and ``bag reindex``."""
    parser = subparsers.add_parser('bag', help='inspect or plot a rosbag2 bag')
    sub = parser.add_subparsers(dest='bag_command', metavar='ACTION', required=True)
    info = sub.add_parser('info', help='topics, types, counts, duration and size (like ros2 bag info)')
    info.add_argument('bag', metavar='DIR', help='rosbag2 directory')
    info.set_defaults(handler=run_info)
    plot = sub.add_parser('plot', help='PNG time series: position, attitude, commands, saturation, disturbance')
    plot.add_argument('bag', metavar='DIR', help='rosbag2 directory')
    plot.add_argument('-o', '--output', required=True, metavar='OUT', help='PNG file to write')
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


@dataclass
class BagSeries:
    """Time series extracted from a bag; times in s from the first message of the bag.

    Attributes:
        position: (t (n,), xyz (n, 3)) odom frame (ENU unless ``_ned``), m.
        attitude: (t (n,), roll/pitch/yaw (n, 3)) rad.
        commands: (t (n,), (n, N, 4)) rows [T (N), alpha_x, alpha_y, alpha_z (rad)].
        saturation: (t (n,), level (n,)) diagnostic level 0 OK, 1 WARN, 2 ERROR, 3 STALE,
            or 1/0 from an explicit ``status``/``saturated`` value.
        disturbance: (t (n,), force/torque (n, 6)) N, N m.
        topics: every topic of the bag.
    """

    position: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    attitude: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    commands: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    saturation: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    disturbance: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    topics: list[str] = field(default_factory=list)


def rpy_from_quaternion(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad) of a quaternion ``[x, y, z, w]``, ZYX convention; NaN for one
    that is not finite or has zero norm (a gap in the plot).

    >>> np.round(rpy_from_quaternion(0.0, 0.0, np.sin(0.25), np.cos(0.25)), 6).tolist() == [0.0, 0.0, 0.5]
    True
    """
    try:
        roll, pitch, yaw = euler_from_rotation(quaternion_to_matrix([x, y, z, w]))
    except ValueError:
        return math.nan, math.nan, math.nan
    return float(roll), float(pitch), float(yaw)


def _saturation_level(msg: Any) -> float | None:
    """The allocator's saturation in a DiagnosticArray, or None if it has no allocator status."""
    for status in msg.status:
        if ALLOCATOR_STATUS not in status.name.lower():
            continue
        for kv in status.values:
            if kv.key.lower() in SATURATION_KEYS:
                return 1.0 if kv.value.strip().lower() in ('saturated', 'true', '1', 'yes') else 0.0
        return float(status.level)
    return None


def extract_series(path: str) -> BagSeries:
    """Read the plotted topics of the bag at ``path``."""
    from modular_vtol_sim.bags.reader import iter_decoded, read_summary

    summary = read_summary(path)
    plotted = (ODOM, MODULE_COMMANDS, DISTURBANCE_WRENCH, DIAGNOSTICS, DIAGNOSTICS.lstrip('/'))
    wanted = {t.name: basename(t.name) for t in summary.topics if basename(t.name) in plotted}
    data: dict[str, list[tuple[float, Any]]] = defaultdict(list)
    t0 = summary.start_ns
    for topic, stamp, msg in iter_decoded(path, list(wanted)):
        kind = wanted[topic]
        t = (stamp - t0) / 1e9
        if kind == ODOM:
            p, o = msg.pose.pose.position, msg.pose.pose.orientation
            data['position'].append((t, (p.x, p.y, p.z)))
            data['attitude'].append((t, rpy_from_quaternion(o.x, o.y, o.z, o.w)))
        elif kind == MODULE_COMMANDS:
            values = np.asarray(msg.data, dtype=float)
            if values.size and values.size % ACTUATORS_PER_MODULE == 0:
                data['commands'].append((t, values.reshape(-1, ACTUATORS_PER_MODULE)))
        elif kind == DISTURBANCE_WRENCH:
            f, q = msg.wrench.force, msg.wrench.torque
            data['disturbance'].append((t, (f.x, f.y, f.z, q.x, q.y, q.z)))
        else:
            level = _saturation_level(msg)
            if level is not None:
                data['saturation'].append((t, level))
    series = BagSeries(topics=[t.name for t in summary.topics])
    for key, samples in data.items():
        if key == 'commands' and len({v.shape for _, v in samples}) != 1:
            samples = [s for s in samples if s[1].shape == samples[-1][1].shape]
        times = np.array([s[0] for s in samples])
        values = np.array([s[1] for s in samples], dtype=float)
        setattr(series, key, (times, values))
    return series


def plot_series(series: BagSeries, output: str) -> int:
    """Write the PNG; returns the number of panels."""
    import matplotlib.pyplot as plt

    fig = series_figure(series)
    fig.savefig(output, dpi=100)
    n = len(fig.axes)
    plt.close(fig)
    return n


def series_figure(series: BagSeries) -> Any:
    """The matplotlib Figure that :func:`plot_series` writes, one axis per panel (Agg backend);
    the caller closes it. Raises CommandError when the series hold nothing to plot."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    panels = []
    if series.position is not None:
        panels.append(('position (m)', series.position, ['x', 'y', 'z']))
    if series.attitude is not None:
        t, v = series.attitude
        panels.append(('attitude (deg)', (t, np.degrees(v)), ['roll', 'pitch', 'yaw']))
    if series.commands is not None:
        t, v = series.commands
        n = v.shape[1]
        panels.append(('module thrust T (N)', (t, v[:, :, 0]), [f'module {i}' for i in range(n)]))
        vanes = np.degrees(v[:, :, 1:]).reshape(len(t), -1)
        labels = [f'm{i} alpha_{a}' for i in range(n) for a in 'xyz']
        panels.append(('vane angles (deg)', (t, vanes), labels))
    if series.saturation is not None:
        panels.append(('allocator saturation', series.saturation, ['level']))
    if series.disturbance is not None:
        t, v = series.disturbance
        panels.append(('disturbance force (N)', (t, v[:, :3]), ['fx', 'fy', 'fz']))
        panels.append(('disturbance torque (N m)', (t, v[:, 3:]), ['tx', 'ty', 'tz']))
    if not panels:
        raise CommandError(
            f'nothing to plot: no odom, module_commands, /diagnostics or disturbance_wrench in '
            f'the bag (topics: {", ".join(series.topics) or "none"})'
        )
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 2.4 * len(panels)), sharex=True, squeeze=False)
    for ax, (title, (t, v), labels) in zip(axes[:, 0], panels, strict=False):
        values = v.reshape(len(t), -1)
        if title == 'allocator saturation':
            ax.step(t, values[:, 0], where='post', label=labels[0])
        else:
            for j in range(values.shape[1]):
                ax.plot(t, values[:, j], label=labels[j] if j < len(labels) else None)
        ax.set_ylabel(title)
        ax.grid(True, alpha=0.3)
        if values.shape[1] <= 12:
            ax.legend(loc='upper right', fontsize='small', ncol=min(values.shape[1], 6))
    axes[-1, 0].set_xlabel('time since first message (s)')
    fig.tight_layout()
    return fig


def run_plot(args: argparse.Namespace) -> int:
    """Extract and plot."""
    from modular_vtol_sim.bags.reader import BagReadError

    try:
        series = extract_series(args.bag)
    except BagReadError as exc:
        raise CommandError(str(exc)) from None
    n = plot_series(series, args.output)
    print(f'wrote {args.output}: {n} panel(s) from {args.bag}')
    return 0
