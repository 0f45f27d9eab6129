"""Per-phase figures of a recorded flight: how well each disturbance was rejected.

A scenario's disturbance windows split a flight into phases. From a bag's ``odom``
(position, attitude), ``wrench_setpoint`` and ``achieved_wrench`` (matched by header
stamp: the allocator stamps its answer with the setpoint's stamp), each phase gets its
largest position error, largest tilt, and the fraction of allocations that were
saturated (achieved differs from requested by more than
:data:`~modular_vtol_sim.loop.metrics.SATURATION_TOLERANCE`), as defined in
:mod:`modular_vtol_sim.loop.metrics`. Times are the messages' header stamps: simulated time.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from modular_vtol_model.model import frames
from modular_vtol_sim.loop import metrics
from modular_vtol_sim.ros import topics


@dataclass(frozen=True)
class Phase:
    """A time window of a flight and what acted in it."""

    name: str
    start: float
    end: float


@dataclass(frozen=True)
class PhaseFigures:
    """Figures of one phase (SI units; degrees for angles)."""

    phase: Phase
    max_position_error: float
    max_tilt_deg: float
    saturated_fraction: float
    samples: int


def phases_from_windows(duration: float, windows: Iterable[tuple[str, float, float]]) -> list[Phase]:
    """Consecutive phases covering [0, duration]: each window and the gaps between them.

    >>> [(p.name, p.start, p.end) for p in phases_from_windows(10.0, [('push', 2.0, 5.0)])]
    [('hover', 0.0, 2.0), ('push', 2.0, 5.0), ('recovery', 5.0, 10.0)]
    """
    phases: list[Phase] = []
    cursor = 0.0
    for name, start, end in sorted(windows, key=lambda w: w[1]):
        if start > cursor:
            phases.append(Phase('hover' if not phases else 'recovery', cursor, start))
        phases.append(Phase(name, start, min(end, duration)))
        cursor = min(end, duration)
    if cursor < duration:
        phases.append(Phase('hover' if not phases else 'recovery', cursor, duration))
    return phases


def _seconds(stamp: Any) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _wrench(msg: Any) -> NDArray[np.float64]:
    f, t = msg.wrench.force, msg.wrench.torque
    return np.array([f.x, f.y, f.z, t.x, t.y, t.z], dtype=float)


def flight_figures(bag: str | Path, phases: Sequence[Phase], setpoint_ned: NDArray[np.float64]) -> list[PhaseFigures]:
    """The figures of each phase from the bag at ``bag`` (topics in any namespace)."""
    from modular_vtol_sim.bags.reader import iter_decoded, read_summary

    wanted = (topics.ODOM, topics.WRENCH_SETPOINT, topics.ACHIEVED_WRENCH)
    names = [t.name for t in read_summary(bag).topics if topics.basename(t.name) in wanted]
    odom_t: list[float] = []
    positions: list[NDArray[np.float64]] = []  # world NED (m)
    attitudes: list[NDArray[np.float64]] = []  # body FLU -> world ENU
    requested: dict[float, NDArray[np.float64]] = {}
    achieved: dict[float, NDArray[np.float64]] = {}
    for topic, _, msg in iter_decoded(bag, names):
        kind = topics.basename(topic)
        t = _seconds(msg.header.stamp)
        if kind == topics.ODOM:
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            odom_t.append(t)
            positions.append(frames.enu_to_ned([p.x, p.y, p.z]))
            attitudes.append(frames.quaternion_to_matrix([q.x, q.y, q.z, q.w]))
        elif kind == topics.WRENCH_SETPOINT:
            requested[t] = _wrench(msg)
        else:
            achieved[t] = _wrench(msg)
    times = np.asarray(odom_t)
    errors = metrics.position_error(np.reshape(positions, (-1, 3)), setpoint_ned)
    tilts = metrics.tilt_deg(np.reshape(attitudes, (-1, 3, 3)))
    matched = sorted(set(requested) & set(achieved))
    sat_t = np.asarray(matched)
    saturated = metrics.saturated_by_residual(
        np.reshape([achieved[t] for t in matched], (-1, 6)), np.reshape([requested[t] for t in matched], (-1, 6))
    )
    figures = []
    for phase in phases:
        in_phase = (times >= phase.start) & (times < phase.end)
        in_sat = (sat_t >= phase.start) & (sat_t < phase.end) if sat_t.size else np.zeros(0, dtype=bool)
        figures.append(
            PhaseFigures(
                phase=phase,
                max_position_error=float(np.max(errors[in_phase])) if in_phase.any() else math.nan,
                max_tilt_deg=float(np.max(tilts[in_phase])) if in_phase.any() else math.nan,
                saturated_fraction=metrics.saturated_fraction(saturated[in_sat]),
                samples=int(in_phase.sum()),
            )
        )
    return figures
