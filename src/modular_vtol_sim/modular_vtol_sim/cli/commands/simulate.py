"""``modular-vtol simulate [CONFIG]``: the closed loop of eq. (9) headless, as fast as possible.

The same controller, allocator and dynamics as the node graph, in one process without
DDS (:mod:`modular_vtol_sim.loop.closed_loop`), with the scenario's events (told to the
controller and the allocator at their times when the scenario is ``informed``). The
vehicle: CONFIG, else the scenario's ``vehicle``, else planar3. A scenario with events
or windowed pushes also gets the per-phase table of ``demo``
(:mod:`modular_vtol_sim.loop.flight_phases`; ``phases`` in the JSON). Exit status 0, or
1 when the run diverged (position error over the scenario's threshold, or non-finite);
saturation alone is reported, not an error.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from modular_vtol_allocator.control.controller import DEFAULT_GAINS, load_controller_gains
from modular_vtol_model.errors import CommandError
from modular_vtol_model.model.frames import euler_from_rotation
from modular_vtol_sim.cli.common import add_payload_arguments, print_json, vehicle_from_args
from modular_vtol_sim.loop.closed_loop import SimulationResult, run_closed_loop
from modular_vtol_sim.loop.flight_phases import FlightRecord, PhaseFigures, phase_figures, phase_table, scenario_phases
from modular_vtol_sim.plant.scenario import Scenario, load_scenario

#: Exit status of a run that diverged (cli.py: "the command ran, its answer is negative").
DIVERGED = 1

#: Keys of the summary printed as text, with their labels and formats.
_TEXT_FIELDS = (
    ('final_position_error', 'final position error', '{:.4f} m'),
    ('max_position_error', 'max position error', '{:.4f} m'),
    ('max_attitude_error_deg', 'max attitude error', '{:.3f} deg'),
    ('max_tilt_deg', 'max tilt', '{:.3f} deg'),
    ('saturated_fraction', 'saturated fraction', '{:.3f}'),
    ('real_time_factor', 'real-time factor', '{:.1f}x'),
)


def register(subparsers: Any) -> None:
    """Add the ``simulate`` subcommand."""
    parser = subparsers.add_parser(
        'simulate', help='simulate the closed loop (controller, allocator, eq. 9) without ROS, as fast as possible'
    )
    parser.add_argument(
        'config', metavar='CONFIG', nargs='?', help="vehicle YAML file (default: the scenario's vehicle, else planar3)"
    )
    parser.add_argument('--duration', type=float, metavar='S', help="simulated time (s); default the scenario's")
    parser.add_argument(
        '--scenario',
        metavar='NAME|FILE',
        help='a shipped scenario by name (e.g. reconfigure) or a scenario YAML (setpoint, disturbances, events, ...)',
    )
    parser.add_argument(
        '--params',
        metavar='FILE',
        help='controller parameter file (default: the gains of config/params/controller.yaml)',
    )
    add_payload_arguments(parser)
    parser.add_argument('--json', action='store_true', help='print the summary as one JSON object')
    parser.add_argument(
        '--plot', metavar='OUT', help='write plots of position, attitude and commands: .png (150 dpi), .svg or .pdf'
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Check the plot path, run the closed loop and report."""
    from modular_vtol_sim.cli.plots.output import check_figure_path

    if args.plot:
        check_figure_path(args.plot, '--plot')
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise CommandError(f'--duration must be > 0, got {args.duration:g}')
    scenario = load_scenario(args.scenario) if args.scenario else Scenario(name='hover')
    vehicle = vehicle_from_args(str(scenario.vehicle_path(args.config)), args)
    gains = load_controller_gains(args.params) if args.params else DEFAULT_GAINS
    result = run_closed_loop(vehicle, scenario, gains, duration=args.duration)
    figures = result_phases(result, scenario, args.duration)
    if args.plot:
        write_plot(result, args.plot)
    if args.json:
        print_json({**result.summary, 'phases': [f.as_dict() for f in figures]})
    else:
        print(format_summary(result.summary))
        if figures:
            print('\n'.join(phase_table(figures)))
    return DIVERGED if result.summary['diverged'] else 0


def result_phases(result: SimulationResult, scenario: Scenario, duration: float | None = None) -> list[PhaseFigures]:
    """The per-phase figures of a run of ``scenario`` for ``duration`` (s, default the
    scenario's); [] when the scenario has neither events nor windowed pushes (a single
    phase: the summary says it all)."""
    phases = scenario_phases(scenario, duration)
    if len(phases) <= 1:
        return []
    record = FlightRecord(
        odom_time=result.time,
        position=result.position,
        tilt_deg=result.tilt_deg,
        allocation_time=result.time,
        saturated=result.saturated,
    )
    return phase_figures(record, phases, result.setpoint)


def format_summary(summary: dict[str, Any]) -> str:
    """A human-readable block."""
    lines = [
        f"{summary['vehicle']} / {summary['scenario']}: mode {summary['mode']}, {summary['duration']:.2f} s simulated,"
        f" controller {summary['controller_rate']:g} Hz, plant step {summary['time_step'] * 1e3:g} ms"
    ]
    lines += [f'  {label:<24} {fmt.format(summary[key])}' for key, label, fmt in _TEXT_FIELDS]
    intervals = summary['saturated_intervals']
    if intervals:
        shown = ', '.join(f'{a:.2f}-{b:.2f} s' for a, b in intervals[:5]) + (' ...' if len(intervals) > 5 else '')
        lines.append(f'  {"saturated":<24} {shown}  (the wrench asked for was not attainable)')
    lines.append(f"  {'diverged':<24} {'YES' if summary['diverged'] else 'no'}")
    return '\n'.join(lines)


def write_plot(result: SimulationResult, path: str) -> None:
    """Position error, attitude, module commands and disturbance against time, one figure
    (png, svg or pdf by the extension of ``path``)."""
    from modular_vtol_sim.cli.plots.output import save_figure

    save_figure(build_plot(result), path)


def build_plot(result: SimulationResult) -> Any:
    """The matplotlib Figure that :func:`write_plot` writes (Agg backend); the caller closes it.

    The panels and labels of ``bag plot`` (:mod:`modular_vtol_sim.cli.plots.time_series`):
    world NED, ZYX of body FRD in NED, modules numbered from 0; saturated intervals shaded."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from modular_vtol_sim.cli.plots import time_series as ts

    t = result.time
    fig, axes = plt.subplots(5, 1, figsize=(9, 11), sharex=True)
    err = result.position - result.setpoint
    for k, name in enumerate('xyz'):
        axes[0].plot(t, err[:, k], label=name, linewidth=1.0)
    axes[0].set_ylabel(ts.POSITION_ERROR_LABEL, fontsize='small')
    for series, name in zip(euler_from_rotation(result.rotation), ('roll', 'pitch', 'yaw'), strict=True):
        axes[1].plot(t, np.degrees(series), label=name, linewidth=1.0)
    axes[1].set_ylabel(ts.ATTITUDE_LABEL, fontsize='small')
    n = result.commands.shape[1]
    for i in range(n):
        axes[2].plot(t, result.commands[:, i, 0], label=ts.module_label(i), color=ts.module_colour(i), linewidth=1.0)
    axes[2].set_ylabel(ts.THRUST_LABEL, fontsize='small')
    for i in range(n):
        for a, (axis, style) in enumerate(zip(ts.VANE_AXES, ts.VANE_STYLES, strict=True), start=1):
            axes[3].plot(
                t,
                np.degrees(result.commands[:, i, a]),
                label=ts.vane_label(i, axis),
                color=ts.module_colour(i),
                linestyle=style,
                linewidth=1.0,
            )
    axes[3].set_ylabel(ts.VANE_LABEL, fontsize='small')
    for k, name in enumerate('xyz'):
        axes[4].plot(t, result.disturbance[:, k], label=f'f_d {name}', linewidth=1.0)
    axes[4].set_ylabel(ts.DISTURBANCE_FORCE_LABEL, fontsize='small')
    axes[4].set_xlabel('sim time (s)')
    ts.shade_saturation(axes, result.summary.get('saturated_intervals', []))
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ts.legend_outside(ax)
    s = result.summary
    fig.suptitle(
        f"{s.get('vehicle', '')} / {s.get('scenario', '')} ({s.get('mode', '')}): "
        f"saturated {s['saturated_fraction']:.0%} (red), diverged {'yes' if s['diverged'] else 'no'}"
    )
    fig.tight_layout()
    return fig
