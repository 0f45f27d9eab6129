"""``modular-vtol analyze CONFIG``: structure, ranks, attainable sets and hover of a vehicle.

Besides the structural summary, reports Phi_f and Phi_tau (eq. 14: volume, vertices,
facets, margin of the hover wrench), hover feasibility under a disturbance (eqs. 21-23,
exact), the joint 6-D margin, disturbance-force limits and the largest balanced
payload. ``--plots DIR`` draws Phi_f and Phi_tau (the paper's Figures 3-6) as
``DIR/<name>_attainable.<fmt>`` (``--plot-format`` png, svg or pdf).
``--failures`` adds the hover margins after each single module failure and each stuck
actuator and their worst case, the N-1 margin (:mod:`modular_vtol_model.analysis.failures`).
Exit status 1 when ``--disturbance-force`` or ``--disturbance-torque`` is given and a
vehicle cannot hover under it.

Vehicles of more than :data:`~modular_vtol_model.analysis.attainable.MAX_EXACT_SET_MODULES`
modules get ranks, hover feasibility and limits (LPs) without the set geometry and
margins; ``--plots`` and ``--failures`` need that geometry and are refused for them.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from modular_vtol_model.analysis.attainable import MAX_EXACT_SET_MODULES, attainable_summary, exact_sets_affordable
from modular_vtol_model.analysis.summary import structural_summary
from modular_vtol_model.errors import CommandError
from modular_vtol_model.model.vehicle import Vehicle
from modular_vtol_sim.cli.common import add_payload_arguments, print_json, vehicle_from_args

#: Exit status when the command ran but a vehicle cannot hover (see cli.py).
CANNOT_HOVER = 1


def register(subparsers: Any) -> None:
    """Add the ``analyze`` subcommand."""
    parser = subparsers.add_parser('analyze', help='analyse a vehicle file (ranks, attainable sets, hover)')
    parser.add_argument('config', nargs='+', metavar='CONFIG', help='vehicle YAML file(s)')
    add_payload_arguments(parser)
    add_disturbance_arguments(parser)
    parser.add_argument('--json', action='store_true', help='print one JSON object (a list for several files)')
    parser.add_argument('--plots', metavar='DIR', help='write figures of Phi_f and Phi_tau to DIR')
    parser.add_argument(
        '--plot-format',
        default='png',
        metavar='FMT',
        help='format of the --plots figures: png (150 dpi, default), svg or pdf',
    )
    add_failure_arguments(parser)
    parser.set_defaults(handler=run)


def add_failure_arguments(parser: argparse.ArgumentParser) -> None:
    """``--failures``, ``--failure-value``, ``--failure-pairs``."""
    from modular_vtol_model.analysis.failures import FailureValue

    parser.add_argument(
        '--failures',
        action='store_true',
        help='hover margins after each single module failure and stuck actuator (N-1 margin)',
    )
    parser.add_argument(
        '--failure-value',
        choices=[v.value for v in FailureValue],
        default=FailureValue.THRUST_LOST.value,
        help='what a failed input does: thrust_lost (T = 0, module wrench 0) or stuck_at_hover '
        '(u = [T_hov, 0, 0, 0]); default thrust_lost',
    )
    parser.add_argument('--failure-pairs', action='store_true', help='with --failures: also every pair of modules')


def add_disturbance_arguments(parser: argparse.ArgumentParser) -> None:
    """``--disturbance-force``, ``--disturbance-torque`` and the payload-search options."""
    parser.add_argument(
        '--disturbance-force',
        type=float,
        nargs=3,
        metavar=('FX', 'FY', 'FZ'),
        help='f_d, inertial NED (N); default 0. Exit status 1 if it cannot hover',
    )
    parser.add_argument(
        '--disturbance-torque',
        type=float,
        nargs=3,
        metavar=('TX', 'TY', 'TZ'),
        help='tau_d, body FRD (N m); default 0. Exit status 1 if it cannot hover',
    )
    parser.add_argument(
        '--payload-offset-z',
        type=float,
        default=0.0,
        metavar='M',
        help='max-payload search: payload on the body z axis, M below the module centroid ' '(FRD, + down); default 0',
    )
    parser.add_argument(
        '--payload-search-limit',
        type=float,
        metavar='KG',
        help="max-payload search: largest mass tried (default 10 x the modules' mass)",
    )


def analysis_inputs(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of :func:`attainable_summary` from the parsed options."""
    force = [0.0, 0.0, 0.0] if args.disturbance_force is None else args.disturbance_force
    torque = [0.0, 0.0, 0.0] if args.disturbance_torque is None else args.disturbance_torque
    values = [*force, *torque, args.payload_offset_z]
    if not np.all(np.isfinite(values)):
        raise CommandError('--disturbance-force, --disturbance-torque and --payload-offset-z must be finite')
    if args.payload_search_limit is not None and not (
        np.isfinite(args.payload_search_limit) and args.payload_search_limit > 0
    ):
        raise CommandError(f'--payload-search-limit must be > 0, got {args.payload_search_limit:g}')
    return {
        'disturbance_force': force,
        'disturbance_torque': torque,
        'payload_offset_z': args.payload_offset_z,
        'payload_search_limit': args.payload_search_limit,
    }


def full_report(vehicle: Vehicle, inputs: dict[str, Any]) -> dict[str, Any]:
    """Structural summary plus the attainable-set keys (see :func:`attainable_summary`)."""
    return {**structural_summary(vehicle), **attainable_summary(vehicle, **inputs)}


def run(args: argparse.Namespace) -> int:
    """Analyse each vehicle, print the report and draw the plots if asked."""
    from modular_vtol_sim.cli.plots.output import check_figure_format

    plot_format = check_figure_format(args.plot_format, '--plot-format')
    inputs = analysis_inputs(args)
    vehicles = [vehicle_from_args(path, args) for path in args.config]
    if args.plots or args.failures:
        require_exact_sets(args.config, vehicles, '--plots' if args.plots else '--failures')
    reports = [full_report(vehicle, inputs) for vehicle in vehicles]
    if args.failures:
        from modular_vtol_model.analysis.failures import failure_analysis

        for vehicle, report in zip(vehicles, reports, strict=False):
            failures = failure_analysis(
                vehicle,
                args.failure_value,
                inputs['disturbance_force'],
                inputs['disturbance_torque'],
                pairs=args.failure_pairs,
            ).as_dict()
            report['n_minus_1_margin'] = failures['n_minus_1_margin']
            report['failures'] = failures
    if args.plots:
        from modular_vtol_sim.cli.plots.attainable_plots import plot_vehicle_sets

        out = Path(args.plots)
        out.mkdir(parents=True, exist_ok=True)
        for vehicle, report in zip(vehicles, reports, strict=False):
            report['plot'] = str(
                plot_vehicle_sets(
                    vehicle, out, inputs['disturbance_force'], inputs['disturbance_torque'], fmt=plot_format
                )
            )
    if args.json:
        print_json(reports[0] if len(reports) == 1 else reports, finite=True)
    else:
        for report in reports:
            print(format_report(report))
    return hover_status(args, reports)


def require_exact_sets(paths: list[str], vehicles: list[Vehicle], what: str) -> None:
    """Refuse ``what`` (an option that needs the exact set geometry) up front for a vehicle
    beyond :data:`MAX_EXACT_SET_MODULES` modules."""
    for path, vehicle in zip(paths, vehicles, strict=False):
        if not exact_sets_affordable(vehicle):
            raise CommandError(
                f'{path}: {what} needs the exact attainable sets, computed for at most '
                f'{MAX_EXACT_SET_MODULES} modules; this vehicle has {vehicle.n_modules}'
            )


def hover_status(args: argparse.Namespace, reports: list[dict[str, Any]]) -> int:
    """0, or :data:`CANNOT_HOVER` when a disturbance was given and some vehicle cannot hover."""
    asked = args.disturbance_force is not None or args.disturbance_torque is not None
    return CANNOT_HOVER if asked and not all(r['hover']['feasible'] for r in reports) else 0


def _number(value: float | None, unit: str, fmt: str = '.3f') -> str:
    return '-' if value is None else f'{value:{fmt}} {unit}'


def format_report(report: dict[str, Any]) -> str:
    """A human-readable block for one vehicle."""
    yes_no = {True: 'yes', False: 'no'}
    com = ', '.join(f'{c:+.3f}' for c in report['center_of_mass'])
    spacing = report['min_module_spacing']
    hover = report['hover']
    f_set, t_set = report['force_set'], report['torque_set']
    limits = report['max_disturbance_force']
    payload = report['max_payload_kg']
    payload_text = (
        f'{payload:.3f} kg'
        if payload is not None
        else f"unbounded up to {report['max_payload_search_limit_kg']:.1f} kg"
    )
    fd = ', '.join(f'{c:+.3f}' for c in hover['disturbance_force'])
    td = ', '.join(f'{c:+.3f}' for c in hover['disturbance_torque'])
    lines = [
        f"{report['name']}: {report['n_modules']} module(s), total mass {report['total_mass']:.3f} kg"
        f" (payload {report['payload_mass']:.3f} kg)",
        f'  centre of mass (structure FRD)   [{com}] m',
        f"  hover thrust per module          {report['hover_thrust_per_module']:.3f} N",
        f"  rank B_FA / B_VT                 {report['rank_fa']} / {report['rank_vt']}",
        f"  fully actuated (12)              {yes_no[report['fully_actuated']]}",
        f"  vectored thrust (13)             {yes_no[report['vectored_thrust']]}",
        f"  Assumption 1 (15) / 2 (20)       {yes_no[report['assumption1']]} / {yes_no[report['assumption2']]}",
        f"  min module spacing               {'-' if spacing is None else f'{spacing:.3f} m'}"
        + ('  (closer than the module diameter!)' if report['modules_overlap'] else ''),
        f"  Phi_f (14)                       {_set_shape(f_set, 'N^3')}",
        f"  Phi_tau (14)                     {_set_shape(t_set, '(N m)^3')}",
        f'  disturbance f_d / tau_d          [{fd}] N / [{td}] N m',
        f"  can hover (exact, eq. 23)        {yes_no[hover['feasible']]}"
        + (
            ''
            if hover['feasible'] or not hover['eq22_necessary_condition']
            else '  (eq. 22 holds, but force and torque are not jointly attainable)'
        ),
        *_margin_lines(report),
        f"  max disturbance force +x/+y/+z   {_number(limits['+x'], 'N')} / {_number(limits['+y'], 'N')}"
        f" / {_number(limits['+z'], 'N')}",
        f'  max balanced payload             {payload_text}',
    ]
    if 'plot' in report:
        lines.append(f"  plot                             {report['plot']}")
    if 'failures' in report:
        lines.append(format_failures(report['failures']))
    return '\n'.join(lines)


def _set_shape(summary: dict[str, Any], unit: str) -> str:
    if summary['volume'] is None:
        return f"dim {summary['dimension']} (geometry not computed beyond {MAX_EXACT_SET_MODULES} modules)"
    return (
        f"volume {summary['volume']:.4g} {unit}, {summary['n_vertices']} vertices,"
        f" {summary['n_facets']} facets, dim {summary['dimension']}"
    )


def _margin_lines(report: dict[str, Any]) -> list[str]:
    """The hover-margin lines, or why they are absent (no exact sets)."""
    f_set, t_set = report['force_set'], report['torque_set']
    if not report['exact_sets']:
        return [
            f"  hover margins                    not computed beyond {MAX_EXACT_SET_MODULES} modules"
            f" (memberships by LP: force {'in' if report['hover']['force_in_set'] else 'outside'} Phi_f,"
            f" torque {'in' if report['hover']['torque_in_set'] else 'outside'} Phi_tau)"
        ]
    return [
        f"  hover margin force / torque      {f_set['hover_margin']:+.4f} N / {t_set['hover_margin']:+.4f} N m",
        f"  hover margin joint 6-D / VT 4-D  {report['wrench_hover_margin']:+.4f} / {report['vt_hover_margin']:+.4f}"
        + ('' if report['wrench_margin_exact'] else ' (6-D: upper bound)')
        + ('' if report['vt_margin_exact'] else ' (VT: upper bound)')
        + (
            f"  (in the {report['wrench_set_dimension']}-D hull: {report['wrench_hover_margin_relative']:+.4f})"
            if report['wrench_set_dimension'] < 6
            else ''
        ),
    ]


def format_failures(failures: dict[str, Any]) -> str:
    """The failure table of ``--failures``: one row per case, then the N-1 margin."""
    yes_no = {True: 'yes', False: 'NO'}
    header = f"  {'failure':<34} {'hover':>5} {'force N':>9} {'torque N m':>10} {'joint 6-D':>10} {'dim':>3}"
    rows = [f"  failures ({failures['failure_value']}):", header, '  ' + '-' * (len(header) - 2)]
    for case in [failures['intact'], *failures['failures']]:
        rows.append(
            f"  {case['label']:<34} {yes_no[case['can_hover']]:>5} {case['force_margin']:>+9.4f}"
            f" {case['torque_margin']:>+10.4f} {case['wrench_margin']:>+10.4f} {case['wrench_set_dimension']:>3}"
            + ('' if case['wrench_margin_exact'] else ' (6-D: upper bound)')
        )
    verdict = (
        'survives every single failure'
        if failures['survives_every_single_failure']
        else 'CANNOT hover after some single failure'
    )
    rows.append(
        f"  N-1 margin (joint 6-D)           {failures['n_minus_1_margin']:+.4f}"
        f"  (worst: {failures['n_minus_1_worst']}; {verdict})"
    )
    if failures['n_minus_2_margin'] is not None:
        rows.append(f"  N-2 margin (module pairs)        {failures['n_minus_2_margin']:+.4f}")
    return '\n'.join(rows)
