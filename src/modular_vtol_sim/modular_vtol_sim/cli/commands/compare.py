"""``modular-vtol compare CONFIG...``: attainable sets, margins and limits across vehicles.

Prints one table (Markdown pipe table: ranks, volumes of Phi_f and Phi_tau, hover
margins, disturbance and payload limits) and, with ``--figure OUT``, writes one comparison
figure of every vehicle's Phi_f and Phi_tau to OUT (png, svg or pdf by the extension).
Exit status 1 when a disturbance is given and a vehicle cannot hover under it. The
table and figure need the exact sets: vehicles beyond
:data:`~modular_vtol_model.analysis.attainable.MAX_EXACT_SET_MODULES` modules are refused.
"""

from __future__ import annotations

import argparse
from typing import Any

from modular_vtol_sim.cli.commands.analyze import (
    add_disturbance_arguments,
    analysis_inputs,
    full_report,
    hover_status,
    require_exact_sets,
)
from modular_vtol_sim.cli.common import add_payload_arguments, print_json, vehicle_from_args

#: Columns of the table: header and how to format a report's value.
COLUMNS = (
    ('vehicle', lambda r: r['name']),
    ('N', lambda r: str(r['n_modules'])),
    ('rank B_FA / B_VT', lambda r: f"{r['rank_fa']} / {r['rank_vt']}"),
    ('vol Phi_f (N^3)', lambda r: f"{r['force_set']['volume']:.4g}"),
    ('vol Phi_tau ((N m)^3)', lambda r: f"{r['torque_set']['volume']:.4g}"),
    ('V / F Phi_f', lambda r: f"{r['force_set']['n_vertices']} / {r['force_set']['n_facets']}"),
    ('V / F Phi_tau', lambda r: f"{r['torque_set']['n_vertices']} / {r['torque_set']['n_facets']}"),
    ('hover', lambda r: 'yes' if r['hover']['feasible'] else 'no'),
    ('margin f (N)', lambda r: f"{r['force_set']['hover_margin']:.3f}"),
    ('margin tau (N m)', lambda r: f"{r['torque_set']['hover_margin']:.3f}"),
    ('margin 6-D', lambda r: f"{r['wrench_hover_margin']:.3f}"),
    ('max lateral f_d (N)', lambda r: _lateral(r)),
    ('max balanced payload (kg)', lambda r: _payload(r)),
)


def _lateral(report: dict[str, Any]) -> str:
    limits = [report['max_disturbance_force'][k] for k in ('+x', '-x', '+y', '-y')]
    return '-' if any(v is None for v in limits) else f'{min(limits):.3f}'


def _payload(report: dict[str, Any]) -> str:
    mass = report['max_payload_kg']
    return f"> {report['max_payload_search_limit_kg']:.0f}" if mass is None else f'{mass:.3f}'


def register(subparsers: Any) -> None:
    """Add the ``compare`` subcommand."""
    parser = subparsers.add_parser('compare', help='compare attainable sets, margins and payload across vehicles')
    parser.add_argument('config', nargs='+', metavar='CONFIG', help='vehicle YAML files')
    add_payload_arguments(parser)
    add_disturbance_arguments(parser)
    parser.add_argument(
        '--figure',
        metavar='OUT',
        help='write the comparison figure to OUT (.png at 150 dpi, .svg or .pdf); default no figure',
    )
    parser.add_argument('--json', action='store_true', help='print the reports as a JSON list instead of the table')
    parser.set_defaults(handler=run)


def format_table(reports: list[dict[str, Any]]) -> str:
    """The comparison as a Markdown pipe table."""
    rows = [[header for header, _ in COLUMNS]] + [[cell(r) for _, cell in COLUMNS] for r in reports]
    widths = [max(len(row[i]) for row in rows) for i in range(len(COLUMNS))]
    lines = ['| ' + ' | '.join(c.ljust(w) for c, w in zip(row, widths, strict=False)) + ' |' for row in rows]
    lines.insert(1, '|' + '|'.join('-' * (w + 2) for w in widths) + '|')
    return '\n'.join(lines)


def run(args: argparse.Namespace) -> int:
    """Analyse every vehicle, print the table and write the figure if asked."""
    from modular_vtol_sim.cli.plots.output import check_figure_path

    if args.figure is not None:
        check_figure_path(args.figure, '--figure')
    inputs = analysis_inputs(args)
    vehicles = [vehicle_from_args(path, args) for path in args.config]
    require_exact_sets(args.config, vehicles, 'compare')
    reports = [full_report(vehicle, inputs) for vehicle in vehicles]
    figure = None
    if args.figure is not None:
        from modular_vtol_sim.cli.plots.attainable_plots import plot_comparison

        figure = plot_comparison(vehicles, args.figure)
    if args.json:
        print_json(reports, finite=True)
    else:
        print(format_table(reports))
        f_d = ', '.join(f'{c:g}' for c in inputs['disturbance_force'])
        tau_d = ', '.join(f'{c:g}' for c in inputs['disturbance_torque'])
        print(
            f'\nmargins: signed distance of the hover wrench to the boundary (eq. 21, f_d = [{f_d}] N, '
            f'tau_d = [{tau_d}] N m); 6-D is 0 when rank B_FA < 6.' + (f' figure: {figure}' if figure else '')
        )
    return hover_status(args, reports)
