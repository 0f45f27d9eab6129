"""``modular-vtol analyze CONFIG``: structure, ranks and assumptions of a vehicle."""
from __future__ import annotations

import argparse
from typing import Any

from modular_vtol_model.analysis import structural_summary
from modular_vtol_sim.cli_common import add_payload_arguments, print_json, vehicle_from_args


def register(subparsers: Any) -> None:
    """Add the ``analyze`` subcommand."""
    parser = subparsers.add_parser('analyze', help='analyse a vehicle file (ranks, assumptions, mass)')
    parser.add_argument('config', nargs='+', metavar='CONFIG', help='vehicle YAML file(s)')
    add_payload_arguments(parser)
    parser.add_argument('--json', action='store_true', help='print one JSON object (a list for several files)')
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Analyse each vehicle and print the report."""
    reports = [structural_summary(vehicle_from_args(path, args)) for path in args.config]
    if args.json:
        print_json(reports[0] if len(reports) == 1 else reports)
    else:
        for report in reports:
            print(format_report(report))
    return 0


def format_report(report: dict[str, Any]) -> str:
    """A human-readable block for one vehicle."""
    yes_no = {True: 'yes', False: 'no'}
    com = ', '.join(f'{c:+.3f}' for c in report['center_of_mass'])
    spacing = report['min_module_spacing']
    lines = [
        f"{report['name']}: {report['n_modules']} module(s), total mass {report['total_mass']:.3f} kg"
        f" (payload {report['payload_mass']:.3f} kg)",
        f"  centre of mass (structure FRD)   [{com}] m",
        f"  hover thrust per module          {report['hover_thrust_per_module']:.3f} N",
        f"  rank B_FA / B_VT                 {report['rank_fa']} / {report['rank_vt']}",
        f"  fully actuated (12)              {yes_no[report['fully_actuated']]}",
        f"  vectored thrust (13)             {yes_no[report['vectored_thrust']]}",
        f"  Assumption 1 (15) / 2 (20)       {yes_no[report['assumption1']]} / {yes_no[report['assumption2']]}",
        f"  min module spacing               {'-' if spacing is None else f'{spacing:.3f} m'}"
        + ('  (closer than the module diameter!)' if report['modules_overlap'] else ''),
    ]
    return '\n'.join(lines)
