"""``modular-vtol run [CONFIG]``: the closed loop as separate node processes (sim, controller,
allocator, optionally the recorder), the way ``ros2 launch`` would start them. The
vehicle: CONFIG, else the scenario's ``vehicle``, else planar3; the scenario a file or a
shipped scenario's name (``--scenario reconfigure``).

Exit status: 0 after the flight, 2 on a bad file or argument or when a node ends
during the run (one line naming it and how it ended), 128 + N when signal N stops the
run: 130 for SIGINT (Ctrl-C), 143 for SIGTERM, 129 for SIGHUP. In every case all
nodes are stopped first (SIGINT, so the recorder closes its bag) and the temporary
folder is gone; no node outlives the runner, even a SIGKILLed one.

The node logs and the runner's progress lines go to stderr, the summary to stdout (with
``--json`` stdout holds only the JSON).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from modular_vtol_model.errors import CommandError
from modular_vtol_model.model.config import load_vehicle
from modular_vtol_sim.cli.common import (
    add_real_time_factor_argument,
    null_for_non_finite,
    print_json,
    real_time_factor,
)


def register(subparsers: Any) -> None:
    """Add the ``run`` subcommand."""
    parser = subparsers.add_parser(
        'run',
        help='run sim, controller and allocator nodes as a ROS 2 graph',
        description='Run sim, controller and allocator (and the recorder) as node processes. Exit status: 0 done, '
        '2 bad input or a node ended, 128 + N on signal N (SIGINT 130, SIGTERM 143, SIGHUP 129), '
        'always with every node stopped and the bag closed.',
    )
    parser.add_argument(
        'config', metavar='CONFIG', nargs='?', help="vehicle YAML file (default: the scenario's vehicle, else planar3)"
    )
    parser.add_argument(
        '--duration', type=float, metavar='S', help="simulated seconds (default: the scenario's, or 10)"
    )
    parser.add_argument(
        '--scenario',
        metavar='NAME|FILE',
        help='a shipped scenario by name (e.g. reconfigure) or a scenario YAML (setpoint, disturbances, events, ...)',
    )
    parser.add_argument('--record', metavar='BAG_DIR', help='record the project topics to this rosbag2 directory')
    parser.add_argument('--namespace', default='/vtol', help='vehicle namespace (default /vtol)')
    parser.add_argument('--mode', choices=['fa', 'vt'], help='allocation mode (default: fa if rank B_FA = 6)')
    add_real_time_factor_argument(parser)
    parser.add_argument('--lockstep', action='store_true', help='the sim waits for each command (no command missed)')
    parser.add_argument('--params-dir', type=Path, metavar='DIR', help='ROS parameter files (default config/params)')
    parser.add_argument(
        '--estimators',
        action=argparse.BooleanOptionalAction,
        default=None,
        help='run payload_estimator and failure_detector (default: when the scenario has events)',
    )
    parser.add_argument('--json', action='store_true', help='print the summary as JSON')
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Start the graph, run it, stop it, print the summary."""
    from modular_vtol_allocator.control.controller import select_mode
    from modular_vtol_sim.plant.scenario import Scenario, load_scenario, scenario_path
    from modular_vtol_sim.ros.graph import GraphError, GraphInterrupted
    from modular_vtol_sim.ros.runner import RunOptions, run_graph

    # Files are validated here, naming the field, before any process starts.
    scenario_file = scenario_path(args.scenario) if args.scenario else None
    scenario = load_scenario(scenario_file) if scenario_file else Scenario()
    vehicle_file = scenario.vehicle_path(args.config)
    vehicle = load_vehicle(vehicle_file)
    duration = scenario.duration if args.duration is None else args.duration
    if not (math.isfinite(duration) and duration > 0):
        raise CommandError('--duration must be > 0')
    controlled = scenario.vehicle_for(vehicle)
    estimators = bool(scenario.events) if args.estimators is None else args.estimators
    requested = args.mode or scenario.mode
    mode = select_mode(controlled, requested).value
    options = RunOptions(
        vehicle_file=vehicle_file,
        vehicle=controlled,
        setpoint=scenario.setpoint,
        duration=duration,
        scenario_file=scenario_file,
        record_dir=Path(args.record) if args.record else None,
        namespace=args.namespace,
        real_time_factor=real_time_factor(args.real_time_factor, args.lockstep, estimators),
        lockstep=args.lockstep,
        estimators=estimators,
    )
    if args.params_dir is not None:
        options.params_dir = args.params_dir
    try:
        summary = run_graph(options, mode)
    except GraphInterrupted as exc:
        print(f'modular-vtol run: {exc}; every node stopped', file=sys.stderr)
        return exc.exit_status
    except GraphError as exc:
        raise CommandError(str(exc)) from None
    if args.json:
        print_json(null_for_non_finite(summary.as_dict()), finite=True)
    else:
        print(
            f'{vehicle.name} ({mode}): {summary.sim_time:.2f} s simulated, final position error '
            f'{summary.final_position_error:.4f} m, max attitude error {summary.max_attitude_error_deg:.2f} deg, '
            f'saturated {summary.saturated_fraction:.1%} of allocations'
        )
    return 0
