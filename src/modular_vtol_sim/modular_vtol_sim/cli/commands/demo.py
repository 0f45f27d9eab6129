"""``modular-vtol demo``: the main job. planar3 hovers, rejects a lateral push inside its
margin with attitude level, then meets one beyond its margin (saturation, reported),
as separate node processes over DDS, recorded to a bag, plotted and summarised.

Exit status as ``modular-vtol run``: 128 + N when signal N stops the flight (130 for
SIGINT), with every node stopped and the bag closed; no plot or table then. The node
logs go to stderr; with ``--json`` stdout holds only the JSON report."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from modular_vtol_sim.cli.common import add_real_time_factor_argument, null_for_non_finite, print_json

REPO_CONFIG = Path(__file__).resolve().parents[5] / 'config'


def register(subparsers: Any) -> None:
    """Add the ``demo`` subcommand."""
    parser = subparsers.add_parser('demo', help='the closed-loop demo: hover, a push inside the margin, one beyond')
    parser.add_argument('--config', type=Path, default=REPO_CONFIG / 'vehicles' / 'planar3.yaml', help='vehicle YAML')
    parser.add_argument('--scenario', type=Path, default=REPO_CONFIG / 'scenarios' / 'demo.yaml', help='scenario YAML')
    parser.add_argument(
        '-o', '--output', type=Path, default=Path('out/demo'), help='output directory (default out/demo)'
    )
    add_real_time_factor_argument(parser)
    parser.add_argument('--json', action='store_true', help='print the summary as JSON')
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Analyse, fly the graph with the recorder, plot the bag, print the summary."""
    import shutil

    import numpy as np

    from modular_vtol_allocator.control.controller import select_mode
    from modular_vtol_model.analysis.hover import max_disturbance_force
    from modular_vtol_model.errors import CommandError
    from modular_vtol_model.model.config import load_vehicle
    from modular_vtol_sim.cli.commands.bag import extract_series, plot_series
    from modular_vtol_sim.loop.flight_phases import flight_figures, phases_from_windows
    from modular_vtol_sim.plant.disturbances import SinusoidDisturbance, StepDisturbance
    from modular_vtol_sim.plant.scenario import load_scenario
    from modular_vtol_sim.ros.graph import GraphError, GraphInterrupted
    from modular_vtol_sim.ros.runner import RunOptions, run_graph

    vehicle_file = load_vehicle(args.config)
    scenario = load_scenario(args.scenario)
    vehicle = scenario.vehicle_for(vehicle_file)
    mode = select_mode(vehicle, scenario.mode).value
    # the windowed pushes (a gust has no single force to name a phase by)
    pushes = [d for d in scenario.disturbances if isinstance(d, StepDisturbance | SinusoidDisturbance)]
    direction = np.asarray(pushes[0].force) if pushes else np.array([0.0, 1.0, 0.0])
    margin = max_disturbance_force(vehicle, direction)
    # with --json, stdout holds only the report; the node logs go to stderr anyway
    print(
        f'{vehicle.name}: rank B_FA/B_VT {vehicle.ranks()}, mode {mode}; largest lateral disturbance it can '
        f'hover against, level, along {direction.tolist()} (NED): {margin:.2f} N',
        file=sys.stderr if args.json else sys.stdout,
    )

    args.output.mkdir(parents=True, exist_ok=True)
    bag = args.output / 'bag'
    if bag.exists():
        shutil.rmtree(bag)
    options = RunOptions(
        vehicle_file=args.config,
        vehicle=vehicle,
        setpoint=scenario.setpoint,
        duration=scenario.duration,
        scenario_file=args.scenario,
        record_dir=bag,
        namespace='/demo',
        real_time_factor=args.real_time_factor,
        lockstep=True,
    )
    try:
        summary = run_graph(options, mode)
    except GraphInterrupted as exc:
        print(f'modular-vtol demo: {exc}; every node stopped, bag {bag} closed', file=sys.stderr)
        return exc.exit_status
    except GraphError as exc:
        raise CommandError(str(exc)) from None
    plot = args.output / 'demo.png'
    plot_series(extract_series(str(bag)), str(plot))
    windows = [(f'{np.linalg.norm(d.force):g} N push', d.start, d.end) for d in pushes]
    figures = flight_figures(bag, phases_from_windows(scenario.duration, windows), scenario.setpoint.position)
    report = {
        'vehicle': vehicle.name,
        'mode': mode,
        'lateral_margin_N': margin,
        'bag': str(bag),
        'plot': str(plot),
        'run': summary.as_dict(),
        'phases': [
            {
                'phase': f.phase.name,
                'start': f.phase.start,
                'end': f.phase.end,
                'max_position_error': f.max_position_error,
                'max_tilt_deg': f.max_tilt_deg,
                'saturated_fraction': f.saturated_fraction,
                'odom_samples': f.samples,
            }
            for f in figures
        ],
    }
    if args.json:
        print_json(null_for_non_finite(report), finite=True)
        return 0
    print(f'\n{"phase":<14} {"time (s)":>12} {"max pos err (m)":>16} {"max tilt (deg)":>15} {"saturated":>10}')
    for f in figures:
        sat = '-' if math.isnan(f.saturated_fraction) else f'{f.saturated_fraction:.0%}'
        print(
            f'{f.phase.name:<14} {f.phase.start:>5.1f}-{f.phase.end:<6.1f} {f.max_position_error:>16.3f} '
            f'{f.max_tilt_deg:>15.3f} {sat:>10}'
        )
    for f in figures:
        if 'push' not in f.phase.name:
            continue
        force = float(f.phase.name.split()[0])
        inside = margin is not None and force <= margin
        verdict = (
            'inside the margin: rejected, attitude level'
            if inside and f.saturated_fraction == 0
            else 'beyond the margin: allocator saturated, reported'
            if not inside
            else 'inside the margin but saturated'
        )
        print(f'{f.phase.name}: {verdict}')
    print(
        f'final position error {summary.final_position_error:.3f} m at t = {summary.sim_time:.2f} s; '
        f'node exit codes {summary.exit_codes}'
    )
    print(f'bag: {bag}\nplot: {plot}')
    return 0
