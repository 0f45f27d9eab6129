"""``modular-vtol design --modules N -o best.yaml``: search module positions and yaws.

Maximises a hover margin (``wrench_margin``, ``n_minus_1_margin``) or the payload
(``max_payload``) over module positions within ``--radius`` / ``--height`` of the
structure origin, keeping constraint (5) with ``--min-spacing`` (default the module
diameter), by differential evolution seeded with the ring and the stack
(:mod:`modular_vtol_model.analysis.design`). Writes the best vehicle file and prints a report
comparing it with the ring and the stack of the same N. Deterministic for a ``--seed``.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from modular_vtol_model.errors import CommandError
from modular_vtol_sim.cli.common import print_json


def register(subparsers: Any) -> None:
    """Add the ``design`` subcommand."""
    from modular_vtol_model.analysis.design import DEFAULT_HEIGHT, DEFAULT_RADIUS, Objective
    from modular_vtol_model.analysis.failures import FailureValue

    parser = subparsers.add_parser('design', help='search module positions and yaws for the best hover margin')
    parser.add_argument('--modules', type=int, required=True, metavar='N', help='number of modules')
    parser.add_argument('-o', '--output', required=True, metavar='YAML', help='where to write the best vehicle')
    parser.add_argument(
        '--module',
        metavar='CONFIG',
        help='take the module parameters from this vehicle file ' '(default the prototype of Section V-A)',
    )
    parser.add_argument(
        '--objective',
        choices=[o.value for o in Objective],
        default=Objective.WRENCH_MARGIN.value,
        help='what to maximise (default wrench_margin, the joint 6-D hover margin)',
    )
    parser.add_argument(
        '--failure-value',
        choices=[v.value for v in FailureValue],
        default=FailureValue.THRUST_LOST.value,
        help='for n_minus_1_margin: thrust_lost (default) or stuck_at_hover',
    )
    parser.add_argument('--keep-planar', action='store_true', help='all modules at z = 0')
    parser.add_argument(
        '--radius',
        type=float,
        default=DEFAULT_RADIUS,
        metavar='M',
        help=f'largest horizontal distance of a module from the origin (default {DEFAULT_RADIUS} m)',
    )
    parser.add_argument(
        '--height',
        type=float,
        default=DEFAULT_HEIGHT,
        metavar='M',
        help=f'largest |z| of a module (default {DEFAULT_HEIGHT} m)',
    )
    parser.add_argument('--min-spacing', type=float, metavar='M', help='smallest module spacing (default the diameter)')
    parser.add_argument('--payload-mass', type=float, metavar='KG', help='payload mass (ignored by max_payload)')
    parser.add_argument(
        '--payload-position',
        type=float,
        nargs=3,
        metavar=('X', 'Y', 'Z'),
        help='payload position, structure frame FRD (m); default the origin',
    )
    parser.add_argument(
        '--disturbance-force',
        type=float,
        nargs=3,
        metavar=('FX', 'FY', 'FZ'),
        help='f_d to hover against, inertial NED (N)',
    )
    parser.add_argument(
        '--disturbance-torque',
        type=float,
        nargs=3,
        metavar=('TX', 'TY', 'TZ'),
        help='tau_d to hover against, body FRD (N m)',
    )
    parser.add_argument('--population', type=int, default=20, help='population size (default 20)')
    parser.add_argument('--generations', type=int, default=30, help='generations (default 30)')
    parser.add_argument('--seed', type=int, default=0, help='random seed (default 0): same seed, same design')
    parser.add_argument('--json', action='store_true', help='print the report as one JSON object')
    parser.set_defaults(handler=run)


def design_space(args: argparse.Namespace) -> Any:
    """The :class:`~modular_vtol_model.analysis.design.DesignSpace` of the parsed options."""
    from modular_vtol_model.analysis.design import DesignSpace, Objective
    from modular_vtol_model.model.config import load_vehicle
    from modular_vtol_model.model.generate import PROTOTYPE_MODULE
    from modular_vtol_model.model.vehicle import Payload

    module = load_vehicle(args.module).module if args.module else PROTOTYPE_MODULE
    if args.modules < 1:
        raise CommandError(f'--modules must be >= 1, got {args.modules}')
    numbers = [
        args.radius,
        args.height,
        *(args.payload_position or []),
        *(args.disturbance_force or []),
        *(args.disturbance_torque or []),
    ]
    if not all(math.isfinite(x) for x in numbers):
        raise CommandError('--radius, --height, --payload-position and the disturbances must be finite')
    position = np.zeros(3) if args.payload_position is None else np.asarray(args.payload_position, dtype=float)
    payload = None
    if args.objective == Objective.MAX_PAYLOAD.value:
        pass  # the payload mass is the answer; only its position is used
    elif args.payload_mass is not None:
        if not (math.isfinite(args.payload_mass) and args.payload_mass > 0):
            raise CommandError(f'--payload-mass must be > 0, got {args.payload_mass:g}')
        payload = Payload(mass=args.payload_mass, position=position)
    elif args.payload_position is not None:
        raise CommandError('--payload-position needs --payload-mass (or --objective max_payload)')
    return DesignSpace(
        module=module,
        n_modules=args.modules,
        radius=args.radius,
        height=args.height,
        keep_planar=args.keep_planar,
        min_spacing=args.min_spacing,
        payload=payload,
        payload_position=position,
        disturbance_force=np.zeros(3) if args.disturbance_force is None else args.disturbance_force,
        disturbance_torque=np.zeros(3) if args.disturbance_torque is None else args.disturbance_torque,
        failure_value=args.failure_value,
    )


def candidate_report(space: Any, vehicle: Any, value: float | None) -> dict[str, Any]:
    """Objective value and hover margins of one candidate (design, ring or stack)."""
    from modular_vtol_model.analysis.hover import hover_feasibility

    hover = hover_feasibility(vehicle, space.disturbance_force, space.disturbance_torque)
    spacing = vehicle.min_module_spacing()
    return {
        'name': vehicle.name,
        'in_design_space': space.inside(vehicle),
        'objective_value': value,
        'can_hover': hover.feasible,
        'wrench_margin': hover.wrench_margin + 0.0,
        'force_margin': hover.force_margin + 0.0,
        'torque_margin': hover.torque_margin + 0.0,
        'rank_fa': vehicle.ranks()[0],
        'min_module_spacing': None if spacing == math.inf else spacing,
        'positions': vehicle.positions.tolist(),
        'yaws': vehicle.yaws.tolist(),
    }


def run(args: argparse.Namespace) -> int:
    """Search, write the best vehicle, print the comparison."""
    from modular_vtol_model.analysis.design import design_search
    from modular_vtol_model.model.config import save_vehicle
    from modular_vtol_sim.cli.progress import ProgressBar

    space = design_space(args)
    bar = ProgressBar(args.generations, f'design N={args.modules}')
    result = design_search(
        space,
        args.objective,
        population=args.population,
        generations=args.generations,
        seed=args.seed,
        progress=lambda g, total, best: bar.update(g, f'best {best:+.4f}'),
    )
    bar.close()
    save_vehicle(result.vehicle, args.output)
    report = {
        'objective': str(result.objective),
        'n_modules': args.modules,
        'seed': result.seed,
        'generations': result.generations,
        'evaluations': result.evaluations,
        'calls': result.calls,
        'output': args.output,
        'design': candidate_report(space, result.vehicle, result.value),
        'ring': candidate_report(space, result.ring, result.ring_value),
        'stack': candidate_report(space, result.stack, result.stack_value),
    }
    if args.json:
        print_json(report)
    else:
        print(format_report(report))
    return 0


def format_report(report: dict[str, Any]) -> str:
    """A comparison table of the design, the ring and the stack."""

    def number(value: float | None) -> str:
        return '-' if value is None else f'{value:+.4f}'

    lines = [
        f"design of {report['n_modules']} module(s), objective {report['objective']}: {report['generations']} "
        f"generations, {report['evaluations']} evaluations ({report['calls'] - report['evaluations']} cached), "
        f"seed {report['seed']} -> {report['output']}",
        f"  {'candidate':<10} {'objective':>10} {'hover':>5} {'joint 6-D':>10} {'force N':>9} {'torque N m':>10}"
        f" {'rank':>4} {'spacing m':>9}  in space",
    ]
    for key in ('design', 'ring', 'stack'):
        c = report[key]
        spacing = '-' if c['min_module_spacing'] is None else f"{c['min_module_spacing']:.3f}"
        lines.append(
            f"  {key:<10} {number(c['objective_value']):>10} {'yes' if c['can_hover'] else 'no':>5}"
            f" {c['wrench_margin']:>+10.4f} {c['force_margin']:>+9.4f} {c['torque_margin']:>+10.4f}"
            f" {c['rank_fa']:>4} {spacing:>9}  {'yes' if c['in_design_space'] else 'no'}"
        )
    return '\n'.join(lines)
