"""Per-phase figures of a flight: how well each disturbance or change was met.

A scenario splits a flight into phases (:func:`scenario_phases`): its events
(:func:`phases_from_events`: hover until the first, then one phase per event, named
after it) or else its disturbance windows (:func:`phases_from_windows`). Each phase gets its largest
position error, largest tilt, and the fraction of allocations that were saturated, as
defined in :mod:`modular_vtol_sim.loop.metrics`, from a :class:`FlightRecord`: read
from a bag (:func:`read_flight`) or made from a headless run. From a bag, a phase
also gets the formation version the allocator reported running on at its end and the
formation updates that were published in it (:class:`FormationUpdate`).

From a bag: ``odom`` (position, attitude), ``wrench_setpoint`` and ``achieved_wrench``
(matched by header stamp: the allocator stamps its answer with the setpoint's stamp;
saturated when achieved differs from requested by more than
:data:`~modular_vtol_sim.loop.metrics.SATURATION_TOLERANCE`), the allocator's
``formation_version`` on ``/diagnostics``, and ``formation_update``. Times are those of
the header stamps (simulated time in a graph on ``/clock``); a ``formation_update`` (a
std_msgs/String, no header) is at the time of its receipt on that axis
(:func:`time_of_receipt`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from modular_vtol_model.errors import ConfigError
from modular_vtol_model.model import frames
from modular_vtol_model.model.reconfiguration import FlightFormation, StaleUpdate, apply_update
from modular_vtol_sim.loop import metrics
from modular_vtol_sim.plant.events import (
    VANE_NAMES,
    AttachPayload,
    DetachPayload,
    DockModule,
    PlantEvent,
    ScheduledEvent,
    StopFan,
    UndockModule,
)
from modular_vtol_sim.ros import topics

if TYPE_CHECKING:
    from modular_vtol_sim.plant.scenario import Scenario

#: Diagnostic status names (substring, lower case) taken as the allocator's.
ALLOCATOR_STATUS = 'allocator'
#: The diagnostic value of the formation version a node runs on.
FORMATION_VERSION_KEY = 'formation_version'
#: Kinds of formation update: a failure found (the failure detector's) or anything else
#: (the payload estimator's: the payload).
DETECTED = 'detected'
ESTIMATED = 'estimated'
#: Width of the phase column of :func:`phase_table` at least.
PHASE_COLUMN = 14


@dataclass(frozen=True)
class Phase:
    """A time window of a flight and what acted in it."""

    name: str
    start: float
    end: float


@dataclass(frozen=True)
class FormationUpdate:
    """A formation update published during a flight.

    Attributes:
        time: simulated time it was published at (s).
        version: its formation version.
        kind: :data:`DETECTED` (the failures changed) or :data:`ESTIMATED`.
        change: what it changed (``module 4 fan stopped``, ``payload 0.497 kg at ...``).
        formation: the formation it brought (:meth:`FlightFormation.describe`).
    """

    time: float
    version: int
    kind: str
    change: str
    formation: str

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            'time': self.time,
            'version': self.version,
            'kind': self.kind,
            'change': self.change,
            'formation': self.formation,
        }


@dataclass(frozen=True)
class PhaseFigures:
    """Figures of one phase (SI units; degrees for angles).

    Attributes:
        formation_version: the version the allocator reported running on last before
            the phase's end, None when nothing said.
        formation_updates: the updates published in the phase.
    """

    phase: Phase
    max_position_error: float
    max_tilt_deg: float
    saturated_fraction: float
    samples: int
    formation_version: int | None = None
    formation_updates: tuple[FormationUpdate, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (NaN where a phase had no sample)."""
        return {
            'phase': self.phase.name,
            'start': self.phase.start,
            'end': self.phase.end,
            'max_position_error': self.max_position_error,
            'max_tilt_deg': self.max_tilt_deg,
            'saturated_fraction': self.saturated_fraction,
            'odom_samples': self.samples,
            'formation_version_at_end': self.formation_version,
            'formation_updates': [u.as_dict() for u in self.formation_updates],
        }


@dataclass(frozen=True, eq=False)
class FlightRecord:
    """The time series a flight is judged by.

    Attributes:
        odom_time: (K,) s.
        position: (K, 3) world NED (m).
        tilt_deg: (K,) angle between body z and world z (deg).
        allocation_time: (M,) s, one per allocation.
        saturated: (M,) the allocation was saturated.
        allocator_versions: (time s, formation version) the allocator reported, in time order.
        formation_updates: the updates published, in time order.
    """

    odom_time: NDArray[np.float64]
    position: NDArray[np.float64]
    tilt_deg: NDArray[np.float64]
    allocation_time: NDArray[np.float64]
    saturated: NDArray[np.bool_]
    allocator_versions: tuple[tuple[float, int], ...] = ()
    formation_updates: tuple[FormationUpdate, ...] = ()


def event_label(event: PlantEvent) -> str:
    """What an event does, in a few words (a phase's name).

    >>> from modular_vtol_sim.plant.events import StickVane
    >>> event_label(StopFan(4)), event_label(StickVane(0, 1, 0.1))
    ('module 4 fan stopped', 'module 0 vane_x stuck at 0.1 rad')
    """
    if isinstance(event, AttachPayload):
        return f'payload attached {event.payload.mass:g} kg'
    if isinstance(event, DetachPayload):
        return 'payload let go'
    if isinstance(event, DockModule):
        return 'module docked at [{:g}, {:g}, {:g}] m'.format(*np.asarray(event.position, dtype=float))
    if isinstance(event, UndockModule):
        return f'module {event.module} undocked'
    if isinstance(event, StopFan):
        return f'module {event.module} fan stopped'
    return f'module {event.module} {VANE_NAMES[event.vane - 1]} stuck at {event.angle:g} rad'


def phases_from_events(duration: float, events: Iterable[ScheduledEvent]) -> list[Phase]:
    """Consecutive phases covering [0, duration]: hover until the first event, then one
    per event until the next, named after it (:func:`event_label`); events at the same
    time share a phase, events after ``duration`` make none.

    >>> [(p.name, p.start, p.end) for p in phases_from_events(8.0, [ScheduledEvent(3.0, StopFan(1))])]
    [('hover', 0.0, 3.0), ('module 1 fan stopped', 3.0, 8.0)]
    """
    phases: list[Phase] = []
    name, start = 'hover', 0.0
    for scheduled in events:
        label = event_label(scheduled.event)
        at = min(max(scheduled.time, 0.0), duration)
        if at > start:
            phases.append(Phase(name, start, at))
            name, start = label, at
        else:  # at the same time as the one before (or at t = 0): the same phase
            name = label if not phases and name == 'hover' else f'{name}, {label}'
    if start < duration:
        phases.append(Phase(name, start, duration))
    return phases


def phases_from_windows(duration: float, windows: Iterable[tuple[str, float, float]]) -> list[Phase]:
    """Consecutive phases covering [0, duration]: each window and the gaps between them.

    >>> [(p.name, p.start, p.end) for p in phases_from_windows(10.0, [('push', 2.0, 5.0)])]
    [('hover', 0.0, 2.0), ('push', 2.0, 5.0), ('recovery', 5.0, 10.0)]
    """
    phases: list[Phase] = []
    cursor = 0.0
    for name, start, end in sorted(windows, key=lambda w: w[1]):
        start = max(start, cursor)  # an overlapping window starts where the one before ended
        if start >= duration:  # after the flight (a shortened run): no phase
            break
        if start > cursor:
            phases.append(Phase('hover' if not phases else 'recovery', cursor, start))
        end = min(max(end, start), duration)
        phases.append(Phase(name, start, end))
        cursor = end
    if cursor < duration:
        phases.append(Phase('hover' if not phases else 'recovery', cursor, duration))
    return phases


def scenario_phases(scenario: Scenario, duration: float | None = None) -> list[Phase]:
    """The phases of a flight of ``scenario`` lasting ``duration`` (s, default the
    scenario's): from its events if it has any, else from its windowed pushes (step and
    sinusoid disturbances, named by their force: ``1 N push``); one ``hover`` phase
    without either.

    >>> from modular_vtol_sim.plant.scenario import scenario_from_mapping
    >>> step = {'type': 'step', 'force': [0, 2, 0], 'start': 1}
    >>> push = scenario_from_mapping({'duration': 6, 'disturbances': [step]})
    >>> [p.name for p in scenario_phases(push)]
    ['hover', '2 N push']
    """
    from modular_vtol_sim.plant.disturbances import SinusoidDisturbance, StepDisturbance

    length = scenario.duration if duration is None else duration
    if scenario.events:
        return phases_from_events(length, scenario.events)
    windows = [
        (f'{np.linalg.norm(d.force):g} N push', d.start, d.end)
        for d in scenario.disturbances
        if isinstance(d, StepDisturbance | SinusoidDisturbance)
    ]
    return phases_from_windows(length, windows)


def sim_time_of_receipt(clock_receive: ArrayLike, clock_value: ArrayLike, receive: ArrayLike) -> NDArray[np.int64]:
    """The simulated time (ns) of messages without a header stamp: the ``/clock`` value
    received last at or before each receive time (ns; the first value for a message
    received before any). ``clock_receive`` is sorted, ``clock_value`` in the same order.

    >>> sim_time_of_receipt([10, 20, 30], [0, 5, 10], [5, 20, 25, 99]).tolist()
    [0, 5, 5, 10]
    """
    received = np.asarray(clock_receive, dtype=np.int64)
    values = np.asarray(clock_value, dtype=np.int64)
    k = np.searchsorted(received, np.asarray(receive, dtype=np.int64), side='right') - 1
    return np.asarray(values[np.clip(k, 0, None)], dtype=np.int64)


def recorder_delay_ns(receive: Sequence[int], stamp: Sequence[int], default: int = 0) -> int:
    """The recorder's usual delay after the header stamps (ns): the median of receive -
    stamp over stamped messages, ``default`` without any (:func:`time_of_receipt`).

    >>> recorder_delay_ns([12, 25, 31], [10, 20, 30])
    2
    """
    delays = [r - s for r, s in zip(receive, stamp, strict=True)]
    return int(np.median(delays)) if delays else default


def time_of_receipt(
    receive: ArrayLike, clock_receive: ArrayLike, clock_value: ArrayLike, delay_ns: int
) -> NDArray[np.int64]:
    """The header-stamp time (ns) of messages without a header, received at ``receive``
    (ns): with ``/clock`` recorded (``clock_receive``, ``clock_value``: :func:`sim_time_of_receipt`)
    its value received last before; without, the receive time less ``delay_ns``, the
    recorder's usual delay after the stamps (:func:`recorder_delay_ns`: nodes on the
    system clock stamp with the clock the recorder receives by).

    >>> time_of_receipt([105, 207], [], [], delay_ns=5).tolist()
    [100, 202]
    """
    if len(np.asarray(clock_receive)):
        return sim_time_of_receipt(clock_receive, clock_value, receive)
    return np.asarray(np.asarray(receive, dtype=np.int64) - int(delay_ns), dtype=np.int64)


def formation_change(before: FlightFormation, after: FlightFormation) -> tuple[str, str]:
    """(kind, what changed) of the update from ``before`` to ``after``: :data:`DETECTED`
    when the failures changed, else :data:`ESTIMATED`."""
    parts: list[str] = []
    if after.vehicle.n_modules != before.vehicle.n_modules:
        parts.append(f'{after.vehicle.n_modules} modules (were {before.vehicle.n_modules})')
    old, new = before.vehicle.payload, after.vehicle.payload
    if new is None and old is not None:
        parts.append('payload let go')
    elif new is not None and (old is None or old.mass != new.mass or not np.array_equal(old.position, new.position)):
        parts.append('payload {:.3f} kg at [{:.3f}, {:.3f}, {:.3f}] m'.format(new.mass, *new.position))
    failed = set(after.failed_modules) - set(before.failed_modules)
    recovered = set(before.failed_modules) - set(after.failed_modules)
    parts += [f'module {i} fan stopped' for i in sorted(failed)]
    parts += [f'module {i} fan running' for i in sorted(recovered)]
    stuck = [s for s in after.stuck if s not in before.stuck]
    still_stuck = {(s.module, s.actuator) for s in after.stuck}
    freed = [s for s in before.stuck if (s.module, s.actuator) not in still_stuck]
    parts += [f'module {s.module} {s.name} stuck at {s.value:.3g}' for s in stuck]
    parts += [f'module {s.module} {s.name} free' for s in freed]
    kind = DETECTED if failed or recovered or stuck or freed else ESTIMATED
    return kind, ', '.join(parts) or 'no change'


def _seconds(stamp: Any) -> float:
    return float(stamp.sec + stamp.nanosec * 1e-9)


def _wrench(msg: Any) -> NDArray[np.float64]:
    f, t = msg.wrench.force, msg.wrench.torque
    return np.array([f.x, f.y, f.z, t.x, t.y, t.z], dtype=float)


def _allocator_version(msg: Any) -> int | None:
    for status in msg.status:
        if ALLOCATOR_STATUS not in status.name.lower():
            continue
        for kv in status.values:
            if kv.key == FORMATION_VERSION_KEY:
                try:
                    return int(kv.value)
                except ValueError:
                    return None
    return None


def read_flight(bag: str | Path, start: FlightFormation | None = None) -> FlightRecord:
    """The :class:`FlightRecord` of the bag at ``bag`` (topics in any namespace).

    Formation updates are followed from ``start``, the formation the graph started on
    (version 0), as every node follows them: repeated or older ones (stale) and refused
    ones are left out. Without ``start`` none is read.
    """
    from modular_vtol_model.model.reconfiguration import FORMATION_UPDATE
    from modular_vtol_sim.bags.reader import iter_decoded, read_summary

    wanted: tuple[str, ...] = (
        topics.ODOM,
        topics.WRENCH_SETPOINT,
        topics.ACHIEVED_WRENCH,
        topics.DIAGNOSTICS,
        topics.CLOCK,
    )
    wanted += (FORMATION_UPDATE,) if start is not None else ()
    names = [t.name for t in read_summary(bag).topics if topics.basename(t.name) in wanted]
    odom_t: list[float] = []
    odom_receive: list[int] = []  # ns, for the recorder's delay after the stamps
    odom_stamp: list[int] = []
    positions: list[NDArray[np.float64]] = []  # world NED (m)
    attitudes: list[NDArray[np.float64]] = []  # body FLU -> world ENU
    requested: dict[float, NDArray[np.float64]] = {}
    achieved: dict[float, NDArray[np.float64]] = {}
    versions: list[tuple[float, int]] = []
    clock: list[tuple[int, int]] = []  # (receive ns, sim ns)
    updates: list[tuple[int, str]] = []  # (receive ns, text)
    for topic, receive, msg in iter_decoded(bag, names):
        kind = topics.basename(topic)
        if kind == topics.CLOCK:
            clock.append((receive, int(msg.clock.sec) * 1_000_000_000 + int(msg.clock.nanosec)))
        elif kind == FORMATION_UPDATE:
            updates.append((receive, msg.data))
        elif kind == topics.DIAGNOSTICS:
            version = _allocator_version(msg)
            if version is not None:
                versions.append((_seconds(msg.header.stamp), version))
        elif kind == topics.ODOM:
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            odom_t.append(_seconds(msg.header.stamp))
            odom_receive.append(receive)
            odom_stamp.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
            positions.append(frames.enu_to_ned([p.x, p.y, p.z]))
            attitudes.append(frames.quaternion_to_matrix([q.x, q.y, q.z, q.w]))
        elif kind == topics.WRENCH_SETPOINT:
            requested[_seconds(msg.header.stamp)] = _wrench(msg)
        else:
            achieved[_seconds(msg.header.stamp)] = _wrench(msg)
    matched = sorted(set(requested) & set(achieved))
    saturated = metrics.saturated_by_residual(
        np.reshape([achieved[t] for t in matched], (-1, 6)), np.reshape([requested[t] for t in matched], (-1, 6))
    )
    return FlightRecord(
        odom_time=np.asarray(odom_t, dtype=float),
        position=np.reshape(positions, (-1, 3)),
        tilt_deg=metrics.tilt_deg(np.reshape(attitudes, (-1, 3, 3))),
        allocation_time=np.asarray(matched, dtype=float),
        saturated=saturated,
        allocator_versions=tuple(sorted(versions)),
        formation_updates=(
            _followed(start, updates, sorted(clock), recorder_delay_ns(odom_receive, odom_stamp))
            if start is not None
            else ()
        ),
    )


def _followed(
    start: FlightFormation, updates: list[tuple[int, str]], clock: list[tuple[int, int]], delay_ns: int
) -> tuple[FormationUpdate, ...]:
    """The updates taken from ``start`` on, at the time they were received
    (:func:`time_of_receipt`)."""
    if not updates:
        return ()
    updates.sort()
    receipts = [u[0] for u in updates]
    times = time_of_receipt(receipts, [c[0] for c in clock], [c[1] for c in clock], delay_ns) / 1e9
    formation = start
    taken: list[FormationUpdate] = []
    for (_, text), at in zip(updates, times, strict=True):
        try:
            after = apply_update(formation, text)
        except StaleUpdate:  # a repeat (the topic keeps its last updates for late joiners)
            continue
        except ConfigError:  # refused by every follower too: nothing changed
            continue
        kind, change = formation_change(formation, after)
        taken.append(FormationUpdate(float(at), after.version, kind, change, after.describe()))
        formation = after
    return tuple(taken)


def phase_figures(record: FlightRecord, phases: Sequence[Phase], setpoint_ned: ArrayLike) -> list[PhaseFigures]:
    """The figures of each phase of ``record`` (samples in [start, end); the formation
    updates of the last phase include those after its end)."""
    times, sat_t = record.odom_time, record.allocation_time
    errors = metrics.position_error(record.position, setpoint_ned)
    figures = []
    for k, phase in enumerate(phases):
        in_phase = (times >= phase.start) & (times < phase.end)
        in_sat = (sat_t >= phase.start) & (sat_t < phase.end)
        upper = math.inf if k == len(phases) - 1 else phase.end
        reported = [v for t, v in record.allocator_versions if t <= phase.end]
        figures.append(
            PhaseFigures(
                phase=phase,
                max_position_error=float(np.max(errors[in_phase])) if in_phase.any() else math.nan,
                max_tilt_deg=float(np.max(record.tilt_deg[in_phase])) if in_phase.any() else math.nan,
                saturated_fraction=metrics.saturated_fraction(record.saturated[in_sat]),
                samples=int(in_phase.sum()),
                formation_version=reported[-1] if reported else None,
                formation_updates=tuple(u for u in record.formation_updates if phase.start <= u.time < upper),
            )
        )
    return figures


def flight_figures(
    bag: str | Path, phases: Sequence[Phase], setpoint_ned: ArrayLike, start: FlightFormation | None = None
) -> list[PhaseFigures]:
    """The figures of each phase from the bag at ``bag`` (:func:`read_flight`, :func:`phase_figures`)."""
    return phase_figures(read_flight(bag, start), phases, setpoint_ned)


def phase_table(figures: Sequence[PhaseFigures], versions: bool = False) -> list[str]:
    """The per-phase figures as text lines: a header and one row per phase; with
    ``versions`` also the formation version the allocator ran on at the phase's end."""
    width = max([PHASE_COLUMN, *(len(f.phase.name) for f in figures)])
    header = f'{"phase":<{width}} {"time (s)":>12} {"max pos err (m)":>16} {"max tilt (deg)":>15} {"saturated":>10}'
    lines = [header + (f' {"allocator on":>13}' if versions else '')]
    for f in figures:
        sat = '-' if math.isnan(f.saturated_fraction) else f'{f.saturated_fraction:.0%}'
        row = (
            f'{f.phase.name:<{width}} {f.phase.start:>5.1f}-{f.phase.end:<6.1f} {f.max_position_error:>16.3f} '
            f'{f.max_tilt_deg:>15.3f} {sat:>10}'
        )
        if versions:
            row += f' {"-" if f.formation_version is None else f"v{f.formation_version}":>13}'
        lines.append(row)
    return lines
