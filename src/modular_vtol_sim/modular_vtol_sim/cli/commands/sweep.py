"""``modular-vtol sweep [CONFIG] --scenario NAME|FILE --runs K``: robustness of the closed loop.

Runs the headless closed loop K times over seeded random gusts, payloads and single
failures (:mod:`modular_vtol_sim.loop.sweep`), with a progress bar, on an engine
(:mod:`modular_vtol_sim.loop.engines`): ``--engine local`` (default), ``--workers``
processes on this machine; ``--engine dask``, a Dask cluster at ``--scheduler ADDRESS``,
or without it a LocalCluster of ``--workers`` processes on 127.0.0.1. Each engine task
is a batch of runs advanced together by the batched loop
(:mod:`modular_vtol_sim.loop.batched`); where the scenario does not allow it (events),
or with ``--no-batch``, each run runs on its own (:mod:`modular_vtol_sim.loop.closed_loop`),
and a fallback is said in one line on stderr. Writes one CSV row per run and a summary
plot (success rate, error distributions) and prints the summary (``batched``, and
``run_by_run_reason`` when not). The rows are bit-identical for any engine and worker
count, and those of the two loops agree to round-off. Exit status 0; 2 for a bad option
or a scheduler that does not answer within ``--connect-timeout``.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from modular_vtol_model.errors import CommandError
from modular_vtol_sim.cli.common import print_json

#: ``run_by_run_reason`` of a sweep asked to run each run on its own.
NO_BATCH_REASON = 'asked for (--no-batch)'


def register(subparsers: Any) -> None:
    """Add the ``sweep`` subcommand."""
    from modular_vtol_sim.loop.engines import DEFAULT_CONNECT_TIMEOUT, ENGINES, LOCAL_ENGINE

    parser = subparsers.add_parser(
        'sweep', help='closed-loop runs over random gusts, payloads and failures, in parallel'
    )
    parser.add_argument(
        'config', metavar='CONFIG', nargs='?', help="vehicle YAML file (default: the scenario's vehicle, else planar3)"
    )
    parser.add_argument(
        '--scenario', metavar='NAME|FILE', help='a shipped scenario by name or a scenario YAML (default: hover 1 m up)'
    )
    parser.add_argument('--runs', type=int, required=True, metavar='K', help='number of runs')
    parser.add_argument(
        '--workers',
        type=int,
        default=1,
        metavar='W',
        help='worker processes of the local engine or of the Dask LocalCluster (default 1)',
    )
    parser.add_argument(
        '--engine',
        choices=ENGINES,
        default=LOCAL_ENGINE,
        help='local: processes on this machine (default); dask: a Dask cluster (--scheduler) or a LocalCluster',
    )
    parser.add_argument(
        '--scheduler',
        metavar='ADDRESS',
        help='Dask scheduler of a running cluster, e.g. tcp://HOST:8786 (with --engine dask; '
        'default: start a LocalCluster of --workers processes on 127.0.0.1)',
    )
    parser.add_argument(
        '--connect-timeout',
        type=float,
        default=DEFAULT_CONNECT_TIMEOUT,
        metavar='S',
        help=f'seconds to wait for the --scheduler to answer (default {DEFAULT_CONNECT_TIMEOUT:g})',
    )
    parser.add_argument('--seed', type=int, default=0, help='base seed (default 0); run k draws from (seed, k)')
    parser.add_argument('--duration', type=float, metavar='S', help="simulated time per run (default the scenario's)")
    parser.add_argument(
        '--gust-std',
        type=float,
        nargs=2,
        default=(0.0, 0.5),
        metavar=('LOW', 'HIGH'),
        help='range of the gust force std on x, y (N, world NED; z gets half); default 0 0.5',
    )
    parser.add_argument(
        '--payload-mass',
        type=float,
        nargs=2,
        default=(0.0, 1.0),
        metavar=('LOW', 'HIGH'),
        help='range of the payload mass (kg); default 0 1',
    )
    parser.add_argument(
        '--payload-offset',
        type=float,
        default=0.05,
        metavar='M',
        help='largest sideways payload offset from the module centroid (m); default 0.05',
    )
    parser.add_argument(
        '--failure-fraction',
        type=float,
        default=0.5,
        metavar='P',
        help='probability of a single failure (module or actuator stuck at hover); default 0.5',
    )
    parser.add_argument(
        '--success-error',
        type=float,
        default=0.3,
        metavar='M',
        help='largest final position error of a successful run (m); default 0.3',
    )
    parser.add_argument('--params', metavar='FILE', help='controller parameter file')
    parser.add_argument('--csv', default='sweep.csv', metavar='FILE', help='per-run CSV (default sweep.csv)')
    parser.add_argument(
        '--plot', default='sweep.png', metavar='OUT', help='summary plot, .png (150 dpi), .svg or .pdf (sweep.png)'
    )
    parser.add_argument('--no-plot', action='store_true', help='skip the summary plot')
    parser.add_argument(
        '--no-batch', action='store_true', help='run each run on its own instead of in batches advanced together'
    )
    parser.add_argument('--json', action='store_true', help='print the summary as one JSON object')
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Run the sweep, write the CSV and the plot, print the summary."""
    from modular_vtol_allocator.control.controller import DEFAULT_GAINS, load_controller_gains
    from modular_vtol_model.model.config import load_vehicle
    from modular_vtol_sim.cli.plots.output import check_figure_path, save_figure
    from modular_vtol_sim.cli.progress import ProgressBar
    from modular_vtol_sim.loop.engines import DASK_ENGINE, open_engine
    from modular_vtol_sim.loop.sweep import (
        SweepSpec,
        run_by_run_reason,
        run_sweep,
        summarise_sweep,
        sweep_figure,
        write_csv,
    )
    from modular_vtol_sim.plant.scenario import Scenario, load_scenario

    if not args.no_plot:
        check_figure_path(args.plot, '--plot')
    if args.workers < 1:
        raise CommandError(f'--workers must be >= 1, got {args.workers}')
    if args.scheduler is not None and args.engine != DASK_ENGINE:
        raise CommandError('--scheduler needs --engine dask')
    if not (math.isfinite(args.connect_timeout) and args.connect_timeout > 0):
        raise CommandError(f'--connect-timeout must be > 0 s, got {args.connect_timeout:g}')
    if not all(math.isfinite(x) for x in (*args.gust_std, *args.payload_mass, args.payload_offset)):
        raise CommandError('--gust-std, --payload-mass and --payload-offset must be finite')
    scenario = load_scenario(args.scenario) if args.scenario else Scenario(name='hover')
    vehicle = load_vehicle(scenario.vehicle_path(args.config))
    gains = load_controller_gains(args.params) if args.params else DEFAULT_GAINS
    spec = SweepSpec(
        runs=args.runs,
        seed=args.seed,
        gust_std=tuple(args.gust_std),
        payload_mass=tuple(args.payload_mass),
        payload_offset=args.payload_offset,
        failure_fraction=args.failure_fraction,
        duration=args.duration,
        success_error=args.success_error,
    )
    reason = NO_BATCH_REASON if args.no_batch else run_by_run_reason(scenario)
    if reason is not None and not args.no_batch:
        print(f'sweep: running each run on its own: {reason}', file=sys.stderr)
    with open_engine(args.engine, args.workers, args.scheduler, args.connect_timeout) as engine:
        workers = getattr(engine, 'workers', args.workers)  # a cluster's own count
        bar = ProgressBar(args.runs, f'sweep {vehicle.name}')
        rows = run_sweep(
            vehicle, scenario, spec, gains, executor=engine, progress=lambda done, _: bar.update(done),
            batched=reason is None,
        )  # fmt: skip
        bar.close()
    write_csv(rows, args.csv)
    summary = {
        'vehicle': vehicle.name,
        'scenario': scenario.name,
        'seed': args.seed,
        'engine': args.engine,
        'scheduler': args.scheduler,
        'workers': workers,
        'batched': reason is None,
        'run_by_run_reason': reason,
        'csv': args.csv,
        **summarise_sweep(rows),
    }
    if not args.no_plot:
        title = f'{vehicle.name} / {scenario.name}: {len(rows)} runs, seed {args.seed}'
        save_figure(sweep_figure(rows, title=title), args.plot)
        summary['plot'] = args.plot
    if args.json:
        print_json(summary)
    else:
        print(format_summary(summary))
    return 0


def format_summary(summary: dict[str, Any]) -> str:
    """A human-readable block."""

    def rate(value: float | None) -> str:
        return '-' if value is None else f'{value:.0%}'

    rates = ' / '.join(rate(summary[key]) for key in ('success_rate', 'success_rate_intact', 'success_rate_failed'))
    final_error = f"{summary['final_error_median']:.4f} / {summary['final_error_p95']:.4f} m"
    lines = [
        f"{summary['vehicle']} / {summary['scenario']}: {summary['runs']} runs, seed {summary['seed']},"
        f" {summary['workers']} worker(s), {summary['engine']} engine"
        + ('' if summary['scheduler'] is None else f" at {summary['scheduler']}"),
        f'  success rate (all / intact / failed)  {rates}',
        f"  diverged                              {summary['diverged']}",
        f'  final error median / p95              {final_error}',
        f"  worst max error                       {summary['max_error_max']:.4f} m",
        f"  loop                                  {'batched' if summary['batched'] else 'run by run'}"
        + ('' if summary['run_by_run_reason'] is None else f" ({summary['run_by_run_reason']})"),
        f"  csv                                   {summary['csv']}",
    ]
    if 'plot' in summary:
        lines.append(f"  plot                                  {summary['plot']}")
    return '\n'.join(lines)
