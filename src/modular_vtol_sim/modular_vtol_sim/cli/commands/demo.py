"""``modular-vtol demo``: the main job, a scenario flown as separate node processes over
DDS, recorded to a bag, plotted and summarised per phase from the bag.

The default scenario, ``demo``: planar3 hovers, rejects a lateral push inside its
margin with attitude level, then meets one beyond its margin (saturation, reported).
``--scenario reconfigure``: ring8 hovers, picks up a payload and loses a fan; the
payload estimator and the failure detector run in the graph and tell the controller and
the allocator through formation updates. A scenario with events is split into phases
at its events (hover, then one phase per event), and the report gives, per phase, the
formation version the allocator ran on at its end and the formation updates published
in it; the plot marks the events and the updates. The vehicle: ``--config``, else the
scenario's ``vehicle``, else planar3.

Exit status as ``modular-vtol run``: 128 + N when signal N stops the flight (130 for
SIGINT), with every node stopped and the bag closed; no plot or table then. The node
logs go to stderr; with ``--json`` stdout holds only the JSON report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from modular_vtol_sim.cli.common import (
    add_real_time_factor_argument,
    null_for_non_finite,
    print_json,
    real_time_factor,
)

if TYPE_CHECKING:
    from modular_vtol_model.model.vehicle import Vehicle
    from modular_vtol_sim.cli.plots.time_series import TimeMarker
    from modular_vtol_sim.loop.flight_phases import PhaseFigures
    from modular_vtol_sim.plant.scenario import Scenario

#: The scenario flown by default (a shipped scenario's name).
DEFAULT_SCENARIO = 'demo'


def register(subparsers: Any) -> None:
    """Add the ``demo`` subcommand."""
    parser = subparsers.add_parser(
        'demo', help='the closed-loop demo as a ROS graph: hover and pushes (default), or --scenario reconfigure'
    )
    parser.add_argument('--config', metavar='FILE', help="vehicle YAML (default: the scenario's vehicle, else planar3)")
    parser.add_argument(
        '--scenario',
        default=DEFAULT_SCENARIO,
        metavar='NAME|FILE',
        help=f'a shipped scenario by name (e.g. reconfigure) or a scenario YAML (default {DEFAULT_SCENARIO})',
    )
    parser.add_argument(
        '-o', '--output', type=Path, help='output directory (default out/<scenario name>, e.g. out/demo)'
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
    from modular_vtol_model.model.reconfiguration import FlightFormation
    from modular_vtol_sim.cli.commands.bag import extract_series, plot_series
    from modular_vtol_sim.loop.flight_phases import phase_figures, read_flight, scenario_phases
    from modular_vtol_sim.plant.disturbances import SinusoidDisturbance, StepDisturbance
    from modular_vtol_sim.plant.scenario import load_scenario, scenario_path
    from modular_vtol_sim.ros.graph import GraphError, GraphInterrupted
    from modular_vtol_sim.ros.runner import RunOptions, run_graph

    scenario_file = scenario_path(args.scenario)
    scenario = load_scenario(scenario_file)
    vehicle_file = scenario.vehicle_path(args.config)
    vehicle_as_built = load_vehicle(vehicle_file)
    failures = failure_report(scenario, vehicle_as_built)  # checks the events fit the vehicle, before any node
    vehicle = scenario.vehicle_for(vehicle_as_built)
    mode = select_mode(vehicle, scenario.mode).value
    # the windowed pushes (a gust has no single force to name a phase by)
    pushes = [d for d in scenario.disturbances if isinstance(d, StepDisturbance | SinusoidDisturbance)]
    direction = np.asarray(pushes[0].force) if pushes else np.array([0.0, 1.0, 0.0])
    margin = max_disturbance_force(vehicle, direction)
    # with --json, stdout holds only the report; the node logs go to stderr anyway
    text = sys.stderr if args.json else sys.stdout
    headline = f'{vehicle.name}: rank B_FA/B_VT {vehicle.ranks()}, mode {mode}; '
    if failures is None:
        headline += (
            f'largest lateral disturbance it can hover against, level, along {direction.tolist()} (NED): {margin:.2f} N'
        )
    print(headline + ('' if failures is None else failure_lines(failures)), file=text)

    output = args.output or Path('out') / scenario.name
    output.mkdir(parents=True, exist_ok=True)
    bag = output / 'bag'
    if bag.exists():
        shutil.rmtree(bag)
    options = RunOptions(
        vehicle_file=vehicle_file,
        vehicle=vehicle,
        setpoint=scenario.setpoint,
        duration=scenario.duration,
        scenario_file=scenario_file,
        record_dir=bag,
        namespace='/demo',
        real_time_factor=real_time_factor(args.real_time_factor, True, bool(scenario.events)),
        lockstep=True,
        estimators=bool(scenario.events),
    )
    try:
        summary = run_graph(options, mode)
    except GraphInterrupted as exc:
        print(f'modular-vtol demo: {exc}; every node stopped, bag {bag} closed', file=sys.stderr)
        return exc.exit_status
    except GraphError as exc:
        raise CommandError(str(exc)) from None
    record = read_flight(bag, FlightFormation(vehicle))
    figures = phase_figures(record, scenario_phases(scenario), scenario.setpoint.position)
    markers = plot_markers(scenario, figures)
    plot = output / f'{scenario.name}.png'
    plot_series(extract_series(str(bag)), str(plot), markers)
    report = {
        'vehicle': vehicle.name,
        'vehicle_file': str(vehicle_file),
        'scenario': scenario.name,
        'scenario_file': str(scenario_file),
        'mode': mode,
        'lateral_margin_N': margin,
        'failures': failures,
        'bag': str(bag),
        'plot': str(plot),
        'run': summary.as_dict(),
        'events': [{'time': m.time, 'label': m.label} for m in markers if m.kind == 'event'],
        'formation_updates': [u.as_dict() for u in record.formation_updates],
        'plot_markers': [{'time': m.time, 'label': m.label, 'kind': m.kind} for m in markers],
        'phases': [f.as_dict() for f in figures],
    }
    if args.json:
        print_json(null_for_non_finite(report), finite=True)
        return 0
    print_summary(figures, margin, bool(scenario.events))
    print(
        f'final position error {summary.final_position_error:.3f} m at t = {summary.sim_time:.2f} s; '
        f'node exit codes {summary.exit_codes}'
    )
    print(f'bag: {bag}\nplot: {plot}')
    return 0


def failure_report(scenario: Scenario, vehicle: Vehicle) -> dict[str, Any] | None:
    """For a scenario that stops fans, flown with ``vehicle`` (as its file describes it):
    the N-1 analysis (:mod:`modular_vtol_model.analysis.failures`, one stopped fan,
    ``thrust_lost``) of the formation flown when the first fan stops, and the hover
    margin after each stop; None when no fan stops.

    Raises:
        ConfigError: an event the vehicle cannot take (:meth:`Scenario.formations`).
    """
    from modular_vtol_model.analysis.failures import Failure, FailureValue, failure_analysis, failure_margins
    from modular_vtol_model.model.reconfiguration import FlightFormation
    from modular_vtol_sim.loop.flight_phases import event_label
    from modular_vtol_sim.plant.events import StopFan

    after = scenario.formations(vehicle)
    stops = [k for k, scheduled in enumerate(scenario.events) if isinstance(scheduled.event, StopFan)]
    if not stops:
        return None
    before = after[stops[0] - 1] if stops[0] > 0 else FlightFormation(scenario.vehicle_for(vehicle))
    analysis = failure_analysis(before.vehicle, FailureValue.THRUST_LOST, actuators=False)
    stopped = []
    for k in stops:
        flown = after[k]
        margins = failure_margins(flown.vehicle, Failure(modules=flown.failed_modules))
        stopped.append(
            {
                'time': scenario.events[k].time,
                'event': event_label(scenario.events[k].event),
                'fans_stopped': list(flown.failed_modules),
                'can_hover': margins.feasible,
                'wrench_margin': margins.wrench_margin + 0.0,
            }
        )
    payload = before.vehicle.payload
    return {
        'formation': before.describe(),
        'payload_kg': None if payload is None else payload.mass,
        'n_minus_1_margin': analysis.n_minus_1_margin + 0.0,
        'n_minus_1_worst': analysis.worst.failure.label,
        'survives_every_single_stopped_fan': analysis.all_survive,
        'stopped_fans': stopped,
    }


def failure_lines(failures: dict[str, Any]) -> str:
    """The headline's end for a scenario that stops fans (:func:`failure_report`)."""
    carrying = '' if failures['payload_kg'] is None else f" with {failures['payload_kg']:g} kg payload"
    verdict = (
        'it hovers after any one fan stops'
        if failures['survives_every_single_stopped_fan']
        else 'some single stopped fan loses hover'
    )
    lines = [
        f"N-1 margin{carrying} over single stopped fans {failures['n_minus_1_margin']:+.3f} "
        f"(worst: {failures['n_minus_1_worst']}): {verdict}"
    ]
    for stop in failures['stopped_fans']:
        can = 'can hover' if stop['can_hover'] else 'cannot hover'
        lines.append(
            f"  at {stop['time']:g} s {stop['event']}: hover margin after it {stop['wrench_margin']:+.3f} ({can})"
        )
    return '\n'.join(lines)


def plot_markers(scenario: Scenario, figures: list[PhaseFigures]) -> list[TimeMarker]:
    """The events of ``scenario`` and the formation updates of ``figures``, as plot markers."""
    from modular_vtol_sim.cli.plots.time_series import EVENT, TimeMarker
    from modular_vtol_sim.loop.flight_phases import event_label

    markers = [TimeMarker(e.time, event_label(e.event), EVENT) for e in scenario.events if e.time <= scenario.duration]
    markers += [TimeMarker(u.time, f'v{u.version} {u.kind}', u.kind) for f in figures for u in f.formation_updates]
    return markers


def print_summary(figures: list[PhaseFigures], margin: float | None, events: bool) -> None:
    """The per-phase table, then the formation updates (``events``) or the verdict on
    each push against ``margin`` (N)."""
    from modular_vtol_sim.loop.flight_phases import phase_table

    print('\n' + '\n'.join(phase_table(figures, versions=events)))
    if events:
        updates = [(f, u) for f in figures for u in f.formation_updates]
        print('formation updates (from the bag):' if updates else 'formation updates: none recorded')
        for f, u in updates:
            into = f'{u.time - f.phase.start:.3f} s into {f.phase.name}'
            print(f'  v{u.version} {u.kind} at {u.time:.3f} s ({into}): {u.change}')
        return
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
