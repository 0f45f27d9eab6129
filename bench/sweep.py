#!/usr/bin/env python3
"""Sweep throughput by engine: runs per second and simulated seconds per wall second.

The task: ``modular-vtol sweep`` of planar3 on ``config/scenarios/gusts.yaml`` (hover
1 m up in seeded turbulence), ``--runs`` runs (default 16) of 5 s simulated, seed 0,
the sweep's default draws (gust, payload, a failure in half the runs); plant at 1 ms,
controller and allocator at 200 Hz. Engines, each a function in :data:`ENGINES`:

* the local pool (:func:`modular_vtol_sim.loop.engines.local_engine`) with 1 and 2
  worker processes, each task a batch of runs advanced together by the batched closed
  loop (what ``modular-vtol sweep`` does), and with 2 workers run by run
  (``--no-batch``: ``run_closed_loop``, one run per task);
* a Dask LocalCluster of 2 worker processes on 127.0.0.1
  (:func:`modular_vtol_sim.loop.engines.dask_engine`), batches as tasks;
* the batched closed loop in this process (:mod:`modular_vtol_sim.loop.batched`), B =
  1, 64, 256 and 1024 failure-free runs of 5 s advanced together, us per vehicle-step:
  each size's first call, then the median and max of ``--repeats`` calls (wall clock,
  whole call), their CPU time and the loop alone;
* the same at B = 256 with the default draws (a failure in half the runs): the whole
  call and where its time goes (compiled loop, the runs' own ``allocate()``, set-up).

Each engine is started and warmed up first (one short run per worker: process start,
imports, the numba cache), reported as start-up, then timed on ``--repeats`` sweeps
(default 3): the best (what the engine does on free cores; the machine is shared) and
the median are reported. Every engine's rows are compared with the first engine's:
bit-identical for the batched engines, equal to round-off (1e-9) run by run.

Peer, in the same run: RotorPy's batched simulator (``BatchedMultirotor`` with
``simulate_batch``, torch on the CPU, one thread) on a hover task of its own vehicle:
``--runs`` Crazyflies hovering for 5 s in Dryden gusts (0.5 m/s per axis, aerodynamic
drag on, so the wind acts) under its ``BatchedSE3Control``, RK4 at
:data:`ROTORPY_TIME_STEP` (its controller runs every step: 200 Hz as ours). It runs in
RotorPy's own virtual environment, the one ``bench/sim.py`` makes
(``ensure_rotorpy``), with the ``batched`` extra (torch, torchdiffeq, roma,
opt-einsum) added on first run; if that fails the reason is printed.

Run: ``.venv/bin/python bench/sweep.py [--runs 16] [--repeats 3] [--no-rotorpy]``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from functools import partial
from pathlib import Path
from typing import Any

from modular_vtol_model import load_vehicle
from modular_vtol_model.model.vehicle import Vehicle
from modular_vtol_sim.loop.engines import dask_engine, local_engine
from modular_vtol_sim.loop.sweep import SweepSpec, run_sweep
from modular_vtol_sim.plant.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
#: Simulated time of one run (s).
DURATION = 5.0
#: Runs of the default sweep.
DEFAULT_RUNS = 16
#: Batch sizes of the batched closed loop.
BATCHED_SIZES = (1, 64, 256, 1024)
#: Simulated time of a warm-up run (s): enough to import and call every kernel once.
WARM_UP_DURATION = 0.05
#: RotorPy's step (s): plant and controller together, so 200 Hz like our controller.
ROTORPY_TIME_STEP = 0.005
#: Seconds allowed for installing RotorPy's batched extra (torch) into its venv.
BATCHED_INSTALL_TIMEOUT = 1800

Rows = list[dict[str, Any]]
#: A started engine: runs one sweep spec (of the bench's vehicle and scenario), returns its rows.
SweepRunner = Callable[[SweepSpec], Rows]


def the_task() -> tuple[Vehicle, Scenario]:
    """The benchmark's vehicle and scenario: planar3 in ``config/scenarios/gusts.yaml``."""
    vehicle = load_vehicle(ROOT / 'config' / 'vehicles' / 'planar3.yaml')
    return vehicle, load_scenario(ROOT / 'config' / 'scenarios' / 'gusts.yaml')


def print_table_head(title: str, header: str) -> None:
    """A table's title, its column header and a rule as wide as the header."""
    print(title)
    print(header)
    print('-' * len(header))


@contextmanager
def local_pool_sweeps(
    workers: int, vehicle: Vehicle, scenario: Scenario, batched: bool = True
) -> Iterator[SweepRunner]:
    """The local engine's ``workers`` processes, kept for every sweep of the block; the
    runs in batches or (not ``batched``) one by one."""
    with local_engine(workers) as engine:
        yield lambda spec: run_sweep(vehicle, scenario, spec, executor=engine, batched=batched)


@contextmanager
def dask_local_cluster_sweeps(workers: int, vehicle: Vehicle, scenario: Scenario) -> Iterator[SweepRunner]:
    """A Dask LocalCluster of ``workers`` processes (one thread each) on 127.0.0.1."""
    with dask_engine(workers) as engine:
        yield lambda spec: run_sweep(vehicle, scenario, spec, executor=engine)


#: The engines timed, in order: (label, workers, opener). An opener starts the engine
#: for a vehicle and a scenario and yields a :data:`SweepRunner`; another engine is
#: one more function like those above and one more row here.
ENGINES: tuple[tuple[str, int, Callable[[Vehicle, Scenario], AbstractContextManager[SweepRunner]]], ...] = (
    ('local pool, 1 worker', 1, partial(local_pool_sweeps, 1)),
    ('local pool, 2 workers', 2, partial(local_pool_sweeps, 2)),
    ('local pool, 2, run by run', 2, partial(local_pool_sweeps, 2, batched=False)),
    ('Dask LocalCluster, 2 workers', 2, partial(dask_local_cluster_sweeps, 2)),
)

#: Columns of two engines' rows that may differ by round-off (the two loops' allocations
#: of a tick may take other routes); the rest are drawn or flags, and equal.
SIMULATED_COLUMNS = ('final_error', 'max_error', 'max_attitude_deg', 'saturated_fraction')
#: What "the same rows" means between the batched loop and the runs one by one.
SAME = 1e-9


def _same_value(a: float, b: float) -> bool:
    """Within :data:`SAME`, or both NaN (a diverged run's figures)."""
    return abs(a - b) <= SAME or (math.isnan(a) and math.isnan(b))


def same_rows(rows: Rows, reference: Rows) -> str:
    """'identical', 'same to 1e-9' (simulated columns within :data:`SAME`, the rest equal) or 'DIFFER'."""
    if rows == reference:
        return 'identical'
    close = len(rows) == len(reference) and all(
        a.keys() == b.keys() and all(_same_value(a[k], b[k]) if k in SIMULATED_COLUMNS else a[k] == b[k] for k in a)
        for a, b in zip(rows, reference, strict=True)
    )
    return f'same to {SAME:g}' if close else 'DIFFER'


def bench_engines(runs: int, repeats: int) -> None:
    vehicle, scenario = the_task()
    spec = SweepSpec(runs=runs, seed=0, duration=DURATION)
    print_table_head(
        f'planar3 / gusts: {runs} runs of {DURATION:g} s simulated, seed 0 (plant 1 ms, controller 200 Hz); '
        f'best and median of {repeats} sweeps',
        f"{'engine':<30}{'start-up s':>11}{'sweep s':>9}{'(median)':>9}{'runs/s':>8}{'(median)':>9}"
        f"{'sim s/wall s':>13}{'(median)':>9}{'speed-up':>9}  rows",
    )
    reference: Rows | None = None
    base = 0.0
    for label, workers, opener in ENGINES:
        start = time.perf_counter()
        with opener(vehicle, scenario) as sweep:
            sweep(SweepSpec(runs=workers, seed=1, duration=WARM_UP_DURATION))
            started = time.perf_counter() - start
            walls, sweeps = [], []
            for _ in range(repeats):
                start = time.perf_counter()
                sweeps.append(sweep(spec))
                walls.append(time.perf_counter() - start)
        if reference is None:
            reference = sweeps[0]
            same = 'reference' if all(rows == reference for rows in sweeps) else 'DIFFER'
        else:
            verdicts = {same_rows(rows, reference) for rows in sweeps}
            same = verdicts.pop() if len(verdicts) == 1 else 'DIFFER'
        best, median = min(walls), statistics.median(walls)
        base = base or best
        simulated = runs * DURATION
        print(f'{label:<30}{started:>11.2f}{best:>9.2f}{median:>9.2f}{runs / best:>8.2f}{runs / median:>9.2f}'
              f'{simulated / best:>13.1f}{simulated / median:>9.1f}{base / best:>9.2f}  {same}')  # fmt: skip
    success = sum(row['success'] for row in reference or []) / runs
    print(f'success rate {success:.0%}; speed-up: best sweep s of the first engine / of this one')


_BATCHED_SCRIPT = textwrap.dedent(
    """
    import json, sys, time
    import numpy as np
    import torch
    from rotorpy.controllers.quadrotor_control import BatchedSE3Control
    from rotorpy.sensors.imu import BatchedImu
    from rotorpy.simulate import simulate_batch
    from rotorpy.trajectories.hover_traj import BatchedHoverTraj
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import BatchedMultirotor, BatchedMultirotorParams
    from rotorpy.wind.dryden_winds import BatchedDrydenGust
    from rotorpy.world import World
    drones, duration, dt = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
    torch.manual_seed(0)
    torch.set_num_threads(1)
    cpu = torch.device('cpu')
    params = BatchedMultirotorParams([quad_params] * drones, drones, cpu)
    hover = float(np.sqrt(quad_params['mass'] * 9.81 / (quad_params['num_rotors'] * quad_params['k_eta'])))
    initial = {'x': torch.zeros(drones, 3), 'v': torch.zeros(drones, 3), 'w': torch.zeros(drones, 3),
               'q': torch.tensor([0.0, 0.0, 0.0, 1.0]).repeat(drones, 1), 'wind': torch.zeros(drones, 3),
               'rotor_speeds': torch.full((drones, 4), hover)}
    initial = {key: value.double() for key, value in initial.items()}
    vehicles = BatchedMultirotor(params, drones, initial, cpu, control_abstraction='cmd_motor_speeds', aero=True,
                                 integrator='rk4')
    gusts = BatchedDrydenGust(dt=dt, avg_wind=torch.zeros(drones, 3), sig_wind=torch.full((drones, 3), 0.5), device=cpu)
    start = time.perf_counter()
    result = simulate_batch(World.empty([-10, 10, -10, 10, -10, 10]), initial, vehicles,
                            BatchedSE3Control(params, drones, cpu), BatchedHoverTraj(drones), gusts,
                            BatchedImu(drones, device=cpu), np.full(drones, duration), dt, 0.25, terminate=False,
                            check_collisions=False)
    wall = time.perf_counter() - start
    drift = np.linalg.norm(result[1]['x'], axis=-1)
    from importlib.metadata import version
    print(json.dumps({'wall': wall, 'steps': int(result[7].max()), 'max_error': float(np.nanmax(drift)),
                      'rotorpy': version('rotorpy'), 'torch': torch.__version__}))
    """
)


def ensure_batched_rotorpy() -> tuple[Path | None, str]:
    """RotorPy's venv python (bench/sim.py's) with the batched extra importable, or None and why not."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    python, why = importlib.import_module('sim').ensure_rotorpy()  # bench/sim.py: makes RotorPy's venv
    if python is None:
        return None, why
    check = [str(python), '-c', 'import torch, torchdiffeq, roma, opt_einsum']
    if subprocess.run(check, capture_output=True).returncode == 0:
        return python, ''
    print('(installing rotorpy[batched] (torch) into its venv on first run ...)', file=sys.stderr)
    try:
        done = subprocess.run([str(python), '-m', 'pip', 'install', '-q', 'rotorpy[batched]'], capture_output=True,
                              text=True, timeout=BATCHED_INSTALL_TIMEOUT)  # fmt: skip
    except (OSError, subprocess.SubprocessError) as exc:
        return None, f'cannot install rotorpy[batched]: {exc}'
    if done.returncode != 0:
        last = (done.stderr or done.stdout).strip().splitlines()[-1:] or ['pip failed']
        return None, f'pip install rotorpy[batched] failed: {last[0]}'
    if subprocess.run(check, capture_output=True).returncode != 0:
        return None, 'rotorpy[batched] installed but torch, torchdiffeq, roma or opt_einsum does not import'
    return python, ''


def bench_rotorpy_batched(runs: int) -> None:
    print(f'\npeer: RotorPy batched, {runs} Crazyflies hovering {DURATION:g} s in Dryden gusts, '
          f'RK4 at {ROTORPY_TIME_STEP * 1e3:g} ms')  # fmt: skip
    python, why = ensure_batched_rotorpy()
    if python is None:
        print(f'  RotorPy batched: not measured: {why}')
        return
    done = subprocess.run(
        [str(python), '-c', _BATCHED_SCRIPT, str(runs), str(DURATION), str(ROTORPY_TIME_STEP)],
        capture_output=True, text=True, timeout=3600,
    )  # fmt: skip
    if done.returncode != 0:
        print('  RotorPy batched: run failed: ' + (done.stderr.strip().splitlines() or ['?'])[-1])
        return
    data = json.loads(done.stdout.strip().splitlines()[-1])
    wall = float(data['wall'])
    print(f"  rotorpy {data['rotorpy']}, torch {data['torch']}: {wall:.2f} s for {data['steps']} steps, "
          f"{runs / wall:.2f} runs/s, {runs * DURATION / wall:.1f} sim s/wall s, "
          f"largest position error {data['max_error']:.3f} m")  # fmt: skip


def bench_batched(sizes: tuple[int, ...], repeats: int) -> None:
    """The batched closed loop (:func:`modular_vtol_sim.loop.sweep.batched_throughput`) on
    the same vehicle and scenario, failure-free draws, B runs of :data:`DURATION` advanced
    together: each size's first call (it also pays for memory this process has not used
    yet, which a sweep worker's later batches reuse), then ``repeats`` calls, whole call
    (median and max) and the loop alone (median)."""
    from modular_vtol_sim.loop.sweep import batched_throughput

    vehicle, scenario = the_task()
    batched_throughput(vehicle, scenario, sizes=(1,), duration=WARM_UP_DURATION)  # compile and warm up
    first = batched_throughput(vehicle, scenario, sizes=sizes, duration=DURATION)
    timed = [batched_throughput(vehicle, scenario, sizes=sizes, duration=DURATION) for _ in range(repeats)]
    print_table_head(
        f'batched closed loop, one process (planar3 / gusts, no failures, {DURATION:g} s per run), '
        f'us per vehicle-step: first call, then median and max of {repeats} calls',
        f"{'B':>6}{'first':>8}{'median':>8}{'max':>8}{'CPU':>8}{'loop':>8}{'x real time':>13}"
        f"{'runs/s':>9}{'diverged':>10}",
    )
    for k, size in enumerate(sizes):
        rows = [calls[k] for calls in timed]
        whole = [row['us_per_vehicle_step'] for row in rows]
        median = statistics.median(whole)
        cpu = statistics.median(row['cpu_us_per_vehicle_step'] for row in rows)
        loop = statistics.median(row['loop_us_per_vehicle_step'] for row in rows)
        speed = statistics.median(row['real_time_factor'] for row in rows)  # vehicle-seconds per wall second
        diverged = max(row['diverged'] for row in rows)
        print(f"{size:>6}{first[k]['us_per_vehicle_step']:>8.3f}{median:>8.3f}{max(whole):>8.3f}{cpu:>8.3f}"
              f"{loop:>8.3f}{speed:>12.0f}x{speed / DURATION:>9.1f}{diverged:>10.0f}")  # fmt: skip
    print('(x real time and runs/s from the median; target: 0.5 us per vehicle-step, 2000x, at B = 256)')


def bench_batched_with_failures(size: int, repeats: int) -> None:
    """The default sweep's draws (a failure in half the runs, so some ticks leave the fast
    path's box and go to the run's own allocator), B = ``size`` runs of :data:`DURATION`:
    the whole call and where its time goes, medians of ``repeats`` calls after one."""
    from modular_vtol_sim.loop.sweep import SweepSpec, batched_throughput

    vehicle, scenario = the_task()
    fraction = SweepSpec(runs=1).failure_fraction

    def call() -> dict[str, float]:
        return batched_throughput(vehicle, scenario, (size,), DURATION, failure_fraction=fraction)[0]

    call()
    rows = [call() for _ in range(repeats)]

    def median(key: str) -> float:
        return statistics.median(row[key] for row in rows)

    whole, loop = median('us_per_vehicle_step'), median('loop_us_per_vehicle_step')
    allocate = median('allocate_us_per_vehicle_step')
    print(f'with the default draws (failure fraction {fraction:g}), B = {size}: {whole:.3f} us per vehicle-step '
          f'({1e3 / whole:.0f}x real time) = compiled loop and hand-overs {loop - allocate:.3f} + the runs\' own '
          f'allocate() {allocate:.3f} + set-up and results {whole - loop:.3f}')  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=DEFAULT_RUNS, help=f'runs per sweep (default {DEFAULT_RUNS})')
    parser.add_argument(
        '--repeats', type=int, default=3, help='timed sweeps per engine, timed batched calls per size (default 3)'
    )
    parser.add_argument('--no-rotorpy', action='store_true', help="skip RotorPy's batched simulator")
    args = parser.parse_args()
    if args.runs < 1 or args.repeats < 1:
        parser.error('--runs and --repeats must be >= 1')
    print(f'Python {platform.python_version()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}')
    bench_engines(args.runs, args.repeats)
    bench_batched(BATCHED_SIZES, args.repeats)
    bench_batched_with_failures(256, args.repeats)
    if not args.no_rotorpy:
        bench_rotorpy_batched(args.runs)
    print(f'(load average {os.getloadavg()[0]:.2f} at the end)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
