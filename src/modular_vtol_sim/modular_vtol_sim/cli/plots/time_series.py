"""What the flight plots (``simulate --plot``, ``bag plot``) share: axis labels that name
each panel's frame, module names, saturated intervals, legends outside the data and
moments marked by vertical lines (the events of a scenario, formation updates).

Both plots show the paper's frames: positions and the disturbance force in world NED,
attitudes as ZYX roll, pitch, yaw of body FRD in world NED, torques in body FRD. Modules
are numbered from 0, as the rows of ``module_commands`` and the allocator's messages.

>>> module_label(0), saturated_intervals([0.0, 0.1, 0.2, 0.3], [False, True, True, False])
('module 0', [(0.1, 0.3)])
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from modular_vtol_sim.loop.flight_phases import DETECTED, ESTIMATED

POSITION_LABEL = 'position (m, world NED)'
POSITION_ERROR_LABEL = 'position error (m, world NED)'
ATTITUDE_LABEL = 'attitude (deg, ZYX,\nbody FRD in world NED)'
THRUST_LABEL = 'thrust command T (N)'
VANE_LABEL = 'vane commands (deg)'
DISTURBANCE_FORCE_LABEL = 'disturbance force (N, world NED)'
DISTURBANCE_FORCE_BODY_LABEL = 'disturbance force (N, body FRD)'
DISTURBANCE_TORQUE_LABEL = 'disturbance torque (N m, body FRD)'
SATURATION_LABEL = 'allocator saturation\n(diagnostics)'
#: Names of the three vane angles of a module, the columns 1-3 of ``module_commands``.
VANE_AXES = ('x', 'y', 'z')
#: Line style of each vane angle; a module keeps its colour across the thrust and vane panels.
VANE_STYLES = ('-', '--', ':')
#: Shading of the intervals where the allocator was saturated.
SATURATION_SHADE = {'color': 'red', 'alpha': 0.12, 'linewidth': 0}
#: Most legend entries drawn; beyond it a panel's lines are told apart by colour only.
MAX_LEGEND_ENTRIES = 24
#: The kind of marker of a scenario's event (the others: the kinds of formation update).
EVENT = 'event'
#: Line style of each kind of marker: events solid black, formation updates dashed.
MARKER_STYLES: dict[str, dict[str, Any]] = {
    EVENT: {'color': 'black', 'linestyle': '-', 'linewidth': 1.2},
    ESTIMATED: {'color': 'tab:green', 'linestyle': '--', 'linewidth': 1.0},
    DETECTED: {'color': 'tab:purple', 'linestyle': '--', 'linewidth': 1.0},
}


@dataclass(frozen=True)
class TimeMarker:
    """A moment marked by a vertical line on every panel, labelled on the top one.

    Attributes:
        time: s, on the plot's time axis.
        label: what happened (``module 4 fan stopped``, ``v2 detected``).
        kind: a key of :data:`MARKER_STYLES`.
    """

    time: float
    label: str
    kind: str = EVENT


def module_label(i: int) -> str:
    """The name of module ``i`` (from 0) in every plot."""
    return f'module {i}'


def vane_label(i: int, axis: str) -> str:
    """The name of vane angle ``alpha_axis`` of module ``i``."""
    return f'module {i} alpha_{axis}'


def module_colour(i: int) -> str:
    """Module ``i``'s colour, the same in every panel."""
    return f'C{i % 10}'


def saturated_intervals(times: ArrayLike, saturated: ArrayLike) -> list[tuple[float, float]]:
    """``[(start, end)]`` of the runs of saturated samples; a run lasts until the next
    sample's time (the last sample's own time at the end of the series)."""
    t = np.asarray(times, dtype=float)
    flags = np.asarray(saturated, dtype=bool)
    intervals: list[tuple[float, float]] = []
    k = 0
    while k < len(t):
        if not flags[k]:
            k += 1
            continue
        j = k
        while j + 1 < len(t) and flags[j + 1]:
            j += 1
        end = t[j + 1] if j + 1 < len(t) else t[j]
        intervals.append((float(t[k]), float(end)))
        k = j + 1
    return intervals


def shade_saturation(axes: Sequence[Any], intervals: Sequence[tuple[float, float]]) -> None:
    """Shade each saturated interval on every axis of ``axes``."""
    for ax in axes:
        for start, end in intervals:
            ax.axvspan(start, end, **SATURATION_SHADE)


def mark_times(axes: Sequence[Any], markers: Sequence[TimeMarker]) -> None:
    """A vertical line at each marker on every axis of ``axes`` (the style of its kind,
    the line's ``gid`` ``marker:<kind>``), its label written beside it at the top of the
    first axis (an event's to its left, a formation update's to its right, so that an
    update soon after its event stays legible); markers without a finite time are left out."""
    shown = [m for m in markers if math.isfinite(m.time)]
    for ax in axes:
        for m in shown:
            ax.axvline(m.time, gid=f'marker:{m.kind}', **MARKER_STYLES[m.kind])
    if not axes:
        return
    for m in shown:
        left = m.kind == EVENT
        axes[0].annotate(
            m.label,
            xy=(m.time, 1.0),
            xycoords=('data', 'axes fraction'),
            xytext=(-2 if left else 2, -2),
            textcoords='offset points',
            rotation=90,
            ha='right' if left else 'left',
            va='top',
            fontsize='x-small',
            color=MARKER_STYLES[m.kind]['color'],
        )


def legend_outside(ax: Any) -> None:
    """The legend of ``ax`` to the right of its data, if it has labelled lines."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles or len(handles) > MAX_LEGEND_ENTRIES:
        return
    ax.legend(
        handles,
        labels,
        loc='upper left',
        bbox_to_anchor=(1.01, 1.0),
        borderaxespad=0.0,
        fontsize='small',
        ncol=1 if len(handles) <= 8 else 2,
        frameon=False,
    )
