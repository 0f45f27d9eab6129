"""``bag plot``: time series of a recorded flight on the messages' own time.

The time axis is each message's header stamp, not the time the recorder received it:
with ``/clock`` in the bag (a simulated flight, ``use_sim_time``) it is simulated time
from the simulation's t = 0, so a lockstep run's 6 s of flight span 6 s on the axis and
a scenario's disturbance shows at the scenario's times, however fast the recording
went. ``module_commands`` (std_msgs/Float64MultiArray) has no header: it takes the
``/clock`` value last received before it; without ``/clock``, its receive time shifted
by the median receive-minus-stamp delay of the stamped topics. A topic whose stamps
are all zero counts as unstamped. Without ``/clock`` and with stamps that are wall
time, the axis starts at the first stamp.

Frames are converted for display to the paper's (as ``simulate --plot`` draws):
position in world NED, attitude as ZYX roll, pitch, yaw of body FRD in world NED,
the disturbance force rotated into world NED by the attitude at the nearest ``odom``
stamp (body FRD when the bag has no ``odom``) and its torque in body FRD. A topic's
frame is REP-103 (``odom`` ENU, ``base_link`` FLU) unless its frame id ends in
``_ned``/``_frd``. Saturated intervals are shaded on every panel: allocations whose
``achieved_wrench`` missed the ``wrench_setpoint`` of the same stamp
(:func:`~modular_vtol_sim.loop.metrics.saturated_by_residual`), or, without those
topics, the allocator's explicit saturation status on ``/diagnostics``. Moments given
as markers (a scenario's events, formation updates) are vertical lines on every panel
(:func:`~modular_vtol_sim.cli.plots.time_series.mark_times`).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from modular_vtol_model.errors import CommandError
from modular_vtol_model.model import frames
from modular_vtol_sim.cli.plots import time_series as ts
from modular_vtol_sim.loop.flight_phases import ALLOCATOR_STATUS, recorder_delay_ns, time_of_receipt
from modular_vtol_sim.ros.topics import (
    ACHIEVED_WRENCH,
    CLOCK,
    DIAGNOSTICS,
    DISTURBANCE_WRENCH,
    MODULE_COMMANDS,
    ODOM,
    WRENCH_SETPOINT,
    basename,
)

#: Values per module in ``module_commands``: T, alpha_x, alpha_y, alpha_z.
ACTUATORS_PER_MODULE = 4
#: Key of a diagnostic value that states saturation explicitly.
SATURATION_KEYS = ('status', 'saturated')
#: Diagnostic values that mean saturated.
SATURATED_VALUES = ('saturated', 'true', '1', 'yes')
#: Header stamps below this (s) are simulated time, not wall time since the epoch
#: (about 11.6 days: no simulated flight is that long, no wall clock that early).
SIM_STAMP_LIMIT_S = 1e6
NS_PER_S = 1_000_000_000
#: x-axis labels of the three time bases.
SIM_TIME_LABEL = 'sim time (s, header stamps)'
STAMP_TIME_LABEL = 'time since the first header stamp (s)'
RECEIVE_TIME_LABEL = 'time since the first message (s, recording time)'

Series = tuple[NDArray[np.float64], NDArray[np.float64]]


@dataclass
class BagSeries:
    """Time series of a bag, on the time axis described by ``time_label`` (s).

    Attributes:
        position: (t (n,), xyz (n, 3)) world NED, m.
        attitude: (t (n,), roll/pitch/yaw (n, 3)) rad, ZYX of body FRD in world NED.
        commands: (t (n,), (n, N, 4)) rows [T (N), alpha_x, alpha_y, alpha_z (rad)].
        saturation: (t (n,), level (n,)) diagnostic level 0 OK, 1 WARN, 2 ERROR, 3 STALE,
            or 1/0 from an explicit ``status``/``saturated`` value.
        disturbance: (t (n,), force/torque (n, 6)) N in ``disturbance_force_frame``, N m body FRD.
        saturated_intervals: [(start, end)] s, the allocator saturated.
        time_label: what the time axis is (sim time, time since the first stamp, ...).
        vehicle: the vehicle's name (allocator diagnostics) or the topics' namespace.
        recorded: UTC date and time of the bag's first message.
        topics: every topic of the bag.
    """

    position: Series | None = None
    attitude: Series | None = None
    commands: Series | None = None
    saturation: Series | None = None
    disturbance: Series | None = None
    disturbance_force_frame: str = 'world NED'
    saturated_intervals: list[tuple[float, float]] = field(default_factory=list)
    time_label: str = RECEIVE_TIME_LABEL
    vehicle: str = ''
    bag: str = ''
    recorded: str = ''
    topics: list[str] = field(default_factory=list)


def rpy_from_quaternion(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad) of a quaternion ``[x, y, z, w]``, ZYX convention; NaN for one
    that is not finite or has zero norm (a gap in the plot).

    >>> np.round(rpy_from_quaternion(0.0, 0.0, np.sin(0.25), np.cos(0.25)), 6).tolist() == [0.0, 0.0, 0.5]
    True
    """
    try:
        roll, pitch, yaw = frames.euler_from_rotation(frames.quaternion_to_matrix([x, y, z, w]))
    except ValueError:
        return math.nan, math.nan, math.nan
    return float(roll), float(pitch), float(yaw)


def attitude_ned_frd(msg: Any) -> NDArray[np.float64]:
    """R (body FRD -> world NED) of an Odometry's pose, whatever its two frames; NaN if
    the quaternion is not a rotation."""
    o = msg.pose.pose.orientation
    try:
        r = frames.quaternion_to_matrix([o.x, o.y, o.z, o.w])
    except ValueError:
        return np.full((3, 3), math.nan)
    world = np.eye(3) if frames.is_ned_frame(msg.header.frame_id) else frames.NED_ENU
    body = np.eye(3) if frames.is_frd_frame(msg.child_frame_id) else frames.FRD_FLU
    return np.asarray(world @ r @ body, dtype=float)


def _position_ned(msg: Any) -> NDArray[np.float64]:
    p = msg.pose.pose.position
    xyz = np.array([p.x, p.y, p.z], dtype=float)
    return xyz if frames.is_ned_frame(msg.header.frame_id) else frames.enu_to_ned(xyz)


def _wrench_frd(msg: Any) -> NDArray[np.float64]:
    f, q = msg.wrench.force, msg.wrench.torque
    force, torque = np.array([f.x, f.y, f.z], dtype=float), np.array([q.x, q.y, q.z], dtype=float)
    if not frames.is_frd_frame(msg.header.frame_id):
        force, torque = frames.flu_to_frd(force), frames.flu_to_frd(torque)
    return np.concatenate([force, torque])


def _saturation_level(msg: Any) -> tuple[float, bool] | None:
    """The allocator's saturation in a DiagnosticArray and whether it was stated explicitly,
    or None if the array has no allocator status."""
    for status in msg.status:
        if ALLOCATOR_STATUS not in status.name.lower():
            continue
        for kv in status.values:
            if kv.key.lower() in SATURATION_KEYS:
                return (1.0 if kv.value.strip().lower() in SATURATED_VALUES else 0.0), True
        return float(status.level), False
    return None


def _allocator_vehicle(msg: Any) -> str:
    for status in msg.status:
        if ALLOCATOR_STATUS in status.name.lower() and status.hardware_id:
            return str(status.hardware_id)
    return ''


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


@dataclass
class _Samples:
    """One plotted quantity as read: receive times (ns), header stamps (ns, None when the
    type has no header) and values."""

    receive: list[int] = field(default_factory=list)
    stamp: list[int | None] = field(default_factory=list)
    values: list[Any] = field(default_factory=list)

    def add(self, receive: int, stamp: int | None, value: Any) -> None:
        self.receive.append(receive)
        self.stamp.append(stamp)
        self.values.append(value)

    def stamped(self) -> bool:
        return any(s for s in self.stamp)


class _TimeBase:
    """Message times (s) on one axis: header stamps, ``/clock`` for unstamped messages."""

    def __init__(self, samples: dict[str, _Samples], clock: list[tuple[int, int]], start_ns: int) -> None:
        clock.sort()
        self.clock_receive = np.array([c[0] for c in clock], dtype=np.int64)
        self.clock_value = np.array([c[1] for c in clock], dtype=np.int64)
        pairs = [(r, s) for q in samples.values() if q.stamped() for r, s in zip(q.receive, q.stamp, strict=True) if s]
        self.any_stamps = bool(pairs)
        self.delay_ns = recorder_delay_ns([r for r, _ in pairs], [s for _, s in pairs], start_ns)
        stamps = [s for _, s in pairs]
        self.sim = bool(clock) or (bool(stamps) and max(stamps) < SIM_STAMP_LIMIT_S * NS_PER_S)
        self.origin_ns = 0
        if not self.sim:
            firsts = [min(self.times_ns(q)) for q in samples.values() if q.receive]
            self.origin_ns = min(firsts) if firsts else 0

    def times_ns(self, q: _Samples) -> NDArray[np.int64]:
        if q.stamped():
            return np.array([s or 0 for s in q.stamp], dtype=np.int64)
        return time_of_receipt(q.receive, self.clock_receive, self.clock_value, self.delay_ns)

    def seconds(self, q: _Samples) -> NDArray[np.float64]:
        return np.asarray((self.times_ns(q) - self.origin_ns) / 1e9, dtype=float)

    @property
    def label(self) -> str:
        if self.sim:
            return SIM_TIME_LABEL
        return STAMP_TIME_LABEL if self.any_stamps else RECEIVE_TIME_LABEL


def extract_series(path: str) -> BagSeries:
    """Read the plotted topics of the bag at ``path`` (topics in any namespace)."""
    from modular_vtol_sim.bags.reader import iter_decoded, read_summary

    summary = read_summary(path)
    plotted = (ODOM, MODULE_COMMANDS, DISTURBANCE_WRENCH, WRENCH_SETPOINT, ACHIEVED_WRENCH, DIAGNOSTICS, CLOCK)
    wanted = {t.name: _kind(t.name) for t in summary.topics if _kind(t.name) in plotted and t.count}
    samples: dict[str, _Samples] = defaultdict(_Samples)
    clock: list[tuple[int, int]] = []
    explicit = False
    vehicle = ''
    namespace = ''
    for topic, receive, msg in iter_decoded(path, list(wanted)):
        kind = wanted[topic]
        if kind == CLOCK:
            clock.append((receive, _stamp_ns(msg.clock)))
            continue
        if kind == MODULE_COMMANDS:
            values = np.asarray(msg.data, dtype=float)
            if values.size and values.size % ACTUATORS_PER_MODULE == 0:
                samples['commands'].add(receive, None, values.reshape(-1, ACTUATORS_PER_MODULE))
            continue
        stamp = _stamp_ns(msg.header.stamp)
        if kind == ODOM:
            namespace = namespace or topic.rsplit('/', 1)[0].strip('/')
            samples['odom'].add(receive, stamp, (_position_ned(msg), attitude_ned_frd(msg)))
        elif kind in (DISTURBANCE_WRENCH, WRENCH_SETPOINT, ACHIEVED_WRENCH):
            samples[kind].add(receive, stamp, _wrench_frd(msg))
        else:
            vehicle = vehicle or _allocator_vehicle(msg)
            level = _saturation_level(msg)
            if level is not None:
                samples['saturation'].add(receive, stamp, level[0])
                explicit = explicit or level[1]
    if 'commands' in samples:
        samples['commands'] = _one_shape(samples['commands'])
    base = _TimeBase(samples, clock, summary.start_ns)
    series = BagSeries(
        topics=[t.name for t in summary.topics],
        time_label=base.label,
        vehicle=vehicle or namespace,
        bag='/'.join(Path(path).resolve().parts[-2:]),
        recorded=f'{datetime.fromtimestamp(summary.start_ns / 1e9, tz=UTC):%Y-%m-%d %H:%M} UTC'
        if summary.start_ns
        else '',
    )
    times = {key: base.seconds(q) for key, q in samples.items()}
    rotations: NDArray[np.float64] | None = None
    if 'odom' in samples:
        odom = samples['odom'].values
        rotations = np.array([r for _, r in odom], dtype=float).reshape(-1, 3, 3)
        roll, pitch, yaw = frames.euler_from_rotation(rotations)
        series.position = (times['odom'], np.array([p for p, _ in odom], dtype=float).reshape(-1, 3))
        series.attitude = (times['odom'], np.stack([roll, pitch, yaw], axis=1))
    if 'commands' in samples:
        series.commands = (times['commands'], np.array(samples['commands'].values, dtype=float))
    if 'saturation' in samples:
        series.saturation = (times['saturation'], np.array(samples['saturation'].values, dtype=float))
    if DISTURBANCE_WRENCH in samples:
        t = times[DISTURBANCE_WRENCH]
        wrench = np.array(samples[DISTURBANCE_WRENCH].values, dtype=float).reshape(-1, 6)
        if rotations is not None and rotations.size:
            nearest = _nearest(times['odom'], t)
            wrench[:, :3] = np.einsum('kij,kj->ki', rotations[nearest], wrench[:, :3])
        else:
            series.disturbance_force_frame = 'body FRD'
        series.disturbance = (t, wrench)
    series.saturated_intervals = _saturation_from_wrenches(samples, times)
    if not series.saturated_intervals and explicit and series.saturation is not None:
        series.saturated_intervals = ts.saturated_intervals(series.saturation[0], series.saturation[1] >= 1.0)
    return series


def _kind(topic: str) -> str:
    name = basename(topic)
    return '/' + name if name in (DIAGNOSTICS.lstrip('/'), CLOCK.lstrip('/')) else name


def _one_shape(q: _Samples) -> _Samples:
    """The commands of the last message's shape (a vehicle whose module count changed
    mid-bag keeps its last one)."""
    shape = q.values[-1].shape
    kept = _Samples()
    for r, s, v in zip(q.receive, q.stamp, q.values, strict=True):
        if v.shape == shape:
            kept.add(r, s, v)
    return kept


def _nearest(reference: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.intp]:
    """Index of the ``reference`` time nearest each of ``t`` (``reference`` any order)."""
    order = np.argsort(reference, kind='stable')
    ref = reference[order]
    k = np.clip(np.searchsorted(ref, t), 1, max(len(ref) - 1, 1))
    left = np.clip(k - 1, 0, len(ref) - 1)
    right = np.clip(k, 0, len(ref) - 1)
    pick = np.where(np.abs(ref[right] - t) < np.abs(t - ref[left]), right, left)
    return np.asarray(order[pick], dtype=np.intp)


def _saturation_from_wrenches(samples: dict[str, _Samples], times: dict[str, Any]) -> list[tuple[float, float]]:
    """Saturated intervals of the allocations whose achieved wrench missed the setpoint of the same stamp."""
    from modular_vtol_sim.loop import metrics

    if WRENCH_SETPOINT not in samples or ACHIEVED_WRENCH not in samples:
        return []
    requested = dict(zip(times[WRENCH_SETPOINT].tolist(), samples[WRENCH_SETPOINT].values, strict=True))
    achieved = dict(zip(times[ACHIEVED_WRENCH].tolist(), samples[ACHIEVED_WRENCH].values, strict=True))
    matched = sorted(set(requested) & set(achieved))
    if not matched:
        return []
    flags = metrics.saturated_by_residual(
        np.reshape([achieved[t] for t in matched], (-1, 6)), np.reshape([requested[t] for t in matched], (-1, 6))
    )
    return ts.saturated_intervals(matched, flags)


def series_figure(series: BagSeries, markers: Sequence[ts.TimeMarker] = ()) -> Any:
    """The matplotlib Figure of the series, one axis per panel (Agg backend), with a
    vertical line at each of ``markers``; the caller closes it. Raises CommandError when
    the series hold nothing to plot."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    panels: list[tuple[str, Series, list[str], list[dict[str, Any]]]] = []
    if series.position is not None:
        panels.append((ts.POSITION_LABEL, series.position, ['x', 'y', 'z'], []))
    if series.attitude is not None:
        t, v = series.attitude
        panels.append((ts.ATTITUDE_LABEL, (t, np.degrees(v)), ['roll', 'pitch', 'yaw'], []))
    if series.commands is not None:
        t, v = series.commands
        n = v.shape[1]
        thrust_styles = [{'color': ts.module_colour(i)} for i in range(n)]
        panels.append((ts.THRUST_LABEL, (t, v[:, :, 0]), [ts.module_label(i) for i in range(n)], thrust_styles))
        vanes = np.degrees(v[:, :, 1:]).reshape(len(t), -1)
        labels = [ts.vane_label(i, a) for i in range(n) for a in ts.VANE_AXES]
        styles = [{'color': ts.module_colour(i), 'linestyle': s} for i in range(n) for s in ts.VANE_STYLES]
        panels.append((ts.VANE_LABEL, (t, vanes), labels, styles))
    if series.saturation is not None:
        panels.append((ts.SATURATION_LABEL, series.saturation, ['level'], []))
    if series.disturbance is not None:
        t, v = series.disturbance
        in_world = series.disturbance_force_frame == 'world NED'
        force_label = ts.DISTURBANCE_FORCE_LABEL if in_world else ts.DISTURBANCE_FORCE_BODY_LABEL
        panels.append((force_label, (t, v[:, :3]), ['f_d x', 'f_d y', 'f_d z'], []))
        panels.append((ts.DISTURBANCE_TORQUE_LABEL, (t, v[:, 3:]), ['tau_d x', 'tau_d y', 'tau_d z'], []))
    if not panels:
        raise CommandError(
            f'nothing to plot: no odom, module_commands, /diagnostics or disturbance_wrench in '
            f'the bag (topics: {", ".join(series.topics) or "none"})'
        )
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.1 * len(panels) + 0.6), sharex=True, squeeze=False)
    for ax, (ylabel, (t, v), labels, styles) in zip(axes[:, 0], panels, strict=True):
        values = v.reshape(len(t), -1)
        if ylabel == ts.SATURATION_LABEL:
            ax.step(t, values[:, 0], where='post', label=labels[0])
        else:
            for j in range(values.shape[1]):
                style = styles[j] if j < len(styles) else {}
                ax.plot(t, values[:, j], label=labels[j] if j < len(labels) else None, linewidth=1.0, **style)
        ax.set_ylabel(ylabel, fontsize='small')
        ax.grid(True, alpha=0.3)
        ts.legend_outside(ax)
    ts.shade_saturation(list(axes[:, 0]), series.saturated_intervals)
    ts.mark_times(list(axes[:, 0]), markers)
    axes[-1, 0].set_xlabel(series.time_label)
    title = f'{series.vehicle or "vehicle"}: bag {series.bag}' + (
        f', recorded {series.recorded}' if series.recorded else ''
    )
    if series.saturated_intervals:
        title += ' (red: allocator saturated)'
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_series(series: BagSeries, output: str | Path, markers: Sequence[ts.TimeMarker] = ()) -> int:
    """Write the figure (with ``markers``, :func:`series_figure`) to ``output`` (png, svg
    or pdf by its extension); returns the number of panels."""
    from modular_vtol_sim.cli.plots.output import save_figure

    fig = series_figure(series, markers)
    n = len(fig.axes)
    save_figure(fig, output)
    return n
