"""``modular-vtol allocate CONFIG --wrench FX FY FZ TX TY TZ``: constrained allocation (eqs. 10-11).

The wrench is in the paper's body frame (FRD, N and N m): hover is
``0 0 -M_m*g 0 0 0``. In ``vt`` mode FZ is minus the collective thrust and FX, FY are
ignored. ``--batch IN.csv --out OUT.csv`` allocates every row of IN.csv (header
``fx,fy,fz,tx,ty,tz``) with one allocator (warm-started) and prints median and p99
solve times.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from modular_vtol_model.errors import CommandError
from modular_vtol_sim.cli.common import add_payload_arguments, print_json, vehicle_from_args

#: Header of the batch input (body FRD wrench, N and N m).
WRENCH_COLUMNS = ('fx', 'fy', 'fz', 'tx', 'ty', 'tz')


def register(subparsers: Any) -> None:
    """Add the ``allocate`` subcommand."""
    parser = subparsers.add_parser('allocate', help='allocate a body wrench to module commands (FA-/VT-CCAP)')
    parser.add_argument('config', metavar='CONFIG', help='vehicle YAML file')
    parser.add_argument(
        '--wrench',
        type=float,
        nargs=6,
        metavar=('FX', 'FY', 'FZ', 'TX', 'TY', 'TZ'),
        help='target wrench, body FRD (N, N m); hover is 0 0 -M*g 0 0 0',
    )
    parser.add_argument(
        '--mode', choices=('fa', 'vt'), default='fa', help='fa: 6-D wrench (eq. 10); vt: thrust + torques (eq. 11)'
    )
    parser.add_argument('--batch', metavar='IN.csv', help='allocate every row of IN.csv (header fx,fy,fz,tx,ty,tz)')
    parser.add_argument('--out', metavar='OUT.csv', help='with --batch: where to write one row per input')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    add_payload_arguments(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Allocate one wrench or a batch."""
    from modular_vtol_allocator.allocation.allocator import Allocator

    if (args.wrench is None) == (args.batch is None):
        raise CommandError('give exactly one of --wrench or --batch')
    if args.batch is not None and args.out is None:
        raise CommandError('--batch needs --out OUT.csv')
    if args.out is not None and args.batch is None:
        raise CommandError('--out is only used with --batch')
    vehicle = vehicle_from_args(args.config, args)
    allocator = Allocator(vehicle, args.mode)
    if args.batch is not None:
        return _run_batch(allocator, Path(args.batch), Path(args.out), args.json)
    wrench = np.asarray(args.wrench, dtype=float)
    if not np.all(np.isfinite(wrench)):
        raise CommandError('--wrench must be 6 finite numbers')
    result = allocator.allocate(wrench)
    report = {'vehicle': vehicle.name, 'mode': str(allocator.mode), **result.as_dict()}
    report['notes'] = allocation_notes(result, vehicle.total_mass * vehicle.gravity)
    if args.json:
        print_json(report)
    else:
        print(format_result(report))
    return 0


def allocation_notes(result: Any, weight: float) -> list[str]:
    """Why an allocation missed its target, in words: components outside the range of B,
    components the mode dropped, a cut-short solve, and a thrust of the wrong sign for
    body FRD (a positive fz that saturates every thrust at its minimum: the sign a ROS
    user writes in FLU)."""
    notes = []
    if result.unreachable:
        notes.append(
            f"{', '.join(result.unreachable)} outside the range of B: this vehicle cannot make "
            'that component at all (rank-deficient)'
        )
    if result.dropped:
        notes.append(f"{', '.join(result.dropped)} not allocated in vt mode (only fz and the torques are)")
    if result.cut_short:
        notes.append(f'the solve was cut short by its budget after {result.iterations} iterations')
    thrust_limits = result.at_limit[:, 0]
    if result.target_wrench[2] > 0 and result.status != 'exact' and np.all(thrust_limits < 0):
        notes.append(
            f'every thrust is at its minimum for fz = {result.target_wrench[2]:+.4g} N: wrenches here are '
            f'body FRD (z down), so hover is fz = {-weight:.4g} N; a positive fz is the ROS FLU sign'
        )
    return notes


def format_result(report: dict[str, Any]) -> str:
    """A human-readable block for one allocation."""
    achieved = ' '.join(f'{v:+.4f}' for v in report['achieved_wrench'])
    lines = [
        f"{report['vehicle']} ({report['mode']}): {report['status']}, residual {report['residual']:.3g}",
        f'  achieved wrench (FRD)   [{achieved}]',
        '  module    T (N)   alpha_x  alpha_y  alpha_z (rad)',
    ]
    for i, (thrust, ax, ay, az) in enumerate(report['commands']):
        lines.append(f'  {i:>6} {thrust:8.4f} {ax:+8.4f} {ay:+8.4f} {az:+8.4f}')
    if report['active_limits']:
        lines.append('  at limits: ' + ', '.join(report['active_limits']))
    lines.extend(f'  note: {note}' for note in report.get('notes', ()))
    return '\n'.join(lines)


def _read_wrenches(path: Path) -> np.ndarray:
    try:
        with path.open(newline='', encoding='utf-8') as handle:
            reader = csv.DictReader(handle)
            if reader.fieldnames is None or [f.strip() for f in reader.fieldnames][:6] != list(WRENCH_COLUMNS):
                raise CommandError(f'{path}: header must be {",".join(WRENCH_COLUMNS)}, got {reader.fieldnames}')
            rows = []
            for line, row in enumerate(reader, start=2):
                try:
                    values = [float(row[c]) for c in WRENCH_COLUMNS]
                except (TypeError, ValueError):
                    raise CommandError(f'{path}: line {line}: six numbers expected') from None
                if not all(math.isfinite(v) for v in values):
                    raise CommandError(f'{path}: line {line}: values must be finite')
                rows.append(values)
    except FileNotFoundError:
        raise CommandError(f'{path}: no such file') from None
    if not rows:
        raise CommandError(f'{path}: no wrenches')
    return np.array(rows)


def _run_batch(allocator: Any, source: Path, destination: Path, as_json: bool) -> int:
    wrenches = _read_wrenches(source)
    n = allocator.n_modules
    header = list(WRENCH_COLUMNS) + ['status', 'residual', 'solve_time_us']
    header += [f'{name}_{c}' for name in ('achieved',) for c in WRENCH_COLUMNS]
    header += [f'm{i}_{a}' for i in range(n) for a in ('thrust', 'vane_x', 'vane_y', 'vane_z')]
    times = []
    saturated = 0
    with destination.open('w', newline='', encoding='utf-8') as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for wrench in wrenches:
            res = allocator.allocate(wrench)
            times.append(res.solve_time)
            saturated += res.status != 'exact'
            writer.writerow(
                [repr(float(v)) for v in wrench]
                + [str(res.status), repr(res.residual), f'{res.solve_time * 1e6:.1f}']
                + [repr(float(v)) for v in res.achieved_wrench]
                + [repr(float(v)) for v in res.commands.reshape(-1)]
            )
    micros = np.array(times) * 1e6
    summary = {
        'rows': int(wrenches.shape[0]),
        'saturated': int(saturated),
        'median_us': float(np.median(micros)),
        'p99_us': float(np.percentile(micros, 99)),
        'out': str(destination),
    }
    if as_json:
        print_json(summary)
    else:
        print(
            f"{summary['rows']} wrenches ({summary['saturated']} saturated) -> {destination}: "
            f"median {summary['median_us']:.1f} us, p99 {summary['p99_us']:.1f} us per allocation"
        )
    return 0
