"""Benchmark: the design search's inner loop and the robustness sweep's throughput.

1. Evaluations per second of the margin objectives (:mod:`modular_vtol_model.analysis.design`) on
   random feasible 3-D designs of N = 3, 6, 12 modules (uncached; m generators after
   merging, C(m, 5) facet subsets): ``wrench_margin`` (the exact 6-D hover margin from
   the zonotope's facets) and ``n_minus_1_margin`` (N of them, one per lost module). The
   peer, in the same run, is brute force for N = 3:
   scipy ``ConvexHull`` of all 2^(4N) box corners mapped through B_FA (qhull in 6-D),
   whose facets give the same margin (checked).
2. A whole search: ``design_search`` for N = 3 planar and N = 4, default budget.
3. Sweep throughput (runs per second of wall time) of :func:`modular_vtol_sim.loop.sweep.run_sweep`
   with 1 and 2 worker processes: planar3, 8 runs of 6 s simulated time.

Run: ``.venv/bin/python bench/design.py`` (about a minute on 2 shared cores).
"""

from __future__ import annotations

import itertools
import os
import time

import numpy as np
from scipy.spatial import ConvexHull

from modular_vtol_model.analysis.design import DesignSpace, Objective, design_search, objective_value
from modular_vtol_model.analysis.hover import wrench_set
from modular_vtol_model.model.generate import PROTOTYPE_MODULE

#: Designs timed per N (fewer where one evaluation takes seconds).
SAMPLES = {3: 40, 6: 10, 12: 2}
#: Horizontal reach (m) per N: 12 modules of 0.4 m need a wider disc.
RADIUS = {3: 0.7, 6: 0.7, 12: 1.2}
#: N-1 objective only where it stays under a minute.
N_MINUS_1_SAMPLES = {3: 10, 6: 2, 12: 0}
SWEEP_RUNS = 8
SWEEP_DURATION = 6.0


def random_designs(n: int, count: int, seed: int = 0) -> tuple[DesignSpace, list]:
    """``count`` random designs of the 3-D space that keep the module spacing (rejection)."""
    space = DesignSpace(PROTOTYPE_MODULE, n, radius=RADIUS[n])
    rng = np.random.default_rng(seed)
    low, high = np.array(space.bounds()).T
    designs = []
    while len(designs) < count:
        positions, yaws = space.positions_and_yaws(rng.uniform(low, high))
        if space.spacing_violation(positions) == 0.0:
            designs.append(space.vehicle(positions, yaws))
    return space, designs


def qhull_margin(vehicle) -> float:
    """Brute force: facets of the hull of all box corners through B_FA, min offset - n.p."""
    lower, upper = vehicle.wrench_box()
    corners = np.array(list(itertools.product(*zip(lower, upper, strict=False)))) @ vehicle.fa_matrix.T
    hull = ConvexHull(corners)
    point = vehicle.hover_wrench()
    return float(-np.max(hull.equations[:, :-1] @ point + hull.equations[:, -1]))


def time_objective(space, designs, objective) -> tuple[float, float]:
    """(evaluations per second, last value)."""
    start = time.perf_counter()
    value = float('nan')
    for vehicle in designs:
        value = objective_value(space, vehicle, objective)
    return len(designs) / (time.perf_counter() - start), value


def bench_objectives() -> None:
    print('margin objective, random feasible 3-D designs (uncached)')
    header = (
        f"{'N':>3} {'m':>3} {'subsets':>8} {'wrench evals/s':>15} {'N-1 evals/s':>12}"
        f" {'qhull evals/s':>14} {'speed-up':>9}  check"
    )
    print(header)
    print('-' * len(header))
    for n in (3, 6, 12):
        space, designs = random_designs(n, SAMPLES[n])
        z = wrench_set(designs[0])
        rate, _ = time_objective(space, designs, Objective.WRENCH_MARGIN)
        n1 = N_MINUS_1_SAMPLES[n]
        n1_rate = time_objective(space, designs[:n1], Objective.N_MINUS_1_MARGIN)[0] if n1 else None
        peer, speedup, check = '-', '-', f'no brute force (2^{4 * n} corners)'
        if n == 3:
            start = time.perf_counter()
            peer_values = [qhull_margin(v) for v in designs[:5]]
            peer_rate = 5 / (time.perf_counter() - start)
            ours = [objective_value(space, v, Objective.WRENCH_MARGIN) for v in designs[:5]]
            diff = max(abs(a - b) for a, b in zip(ours, peer_values, strict=False))
            peer, speedup, check = f'{peer_rate:.1f}', f'{rate / peer_rate:.0f}x', f'max |ours - qhull| {diff:.1e}'
        n1_text = '-' if n1_rate is None else f'{n1_rate:.2f}'
        print(
            f'{n:>3} {z.n_generators:>3} {z.facet_candidates():>8} {rate:>15.2f} {n1_text:>12} {peer:>14}'
            f' {speedup:>9}  {check}'
        )


def bench_search() -> None:
    print('\nwhole search (wrench_margin, population 20, 30 generations, seed 0)')
    for n, planar in ((3, True), (4, False)):
        space = DesignSpace(PROTOTYPE_MODULE, n, keep_planar=planar)
        start = time.perf_counter()
        result = design_search(space, Objective.WRENCH_MARGIN, seed=0)
        wall = time.perf_counter() - start
        stack = '-' if result.stack_value is None else f'{result.stack_value:.4f}'
        print(
            f"  N = {n} {'planar' if planar else '3-D   '}  {wall:6.1f} s, {result.evaluations} evaluations"
            f" ({result.calls - result.evaluations} cached): design {result.value:.4f}, ring {result.ring_value:.4f},"
            f' stack {stack}'
        )


def bench_sweep() -> None:
    from modular_vtol_model.model.config import load_vehicle
    from modular_vtol_sim.loop.sweep import SweepSpec, run_sweep
    from modular_vtol_sim.plant.scenario import load_scenario

    root = os.path.join(os.path.dirname(__file__), '..', 'config')
    vehicle = load_vehicle(os.path.join(root, 'vehicles', 'planar3.yaml'))
    scenario = load_scenario(os.path.join(root, 'scenarios', 'gusts.yaml'))
    spec = SweepSpec(runs=SWEEP_RUNS, seed=0, duration=SWEEP_DURATION)
    print(f'\nsweep throughput: planar3 / gusts, {SWEEP_RUNS} runs of {SWEEP_DURATION:g} s simulated')
    base = None
    for workers in (1, 2):
        start = time.perf_counter()
        rows = run_sweep(vehicle, scenario, spec, workers=workers)
        wall = time.perf_counter() - start
        base = base or wall
        success = sum(r['success'] for r in rows) / len(rows)
        print(
            f'  {workers} worker(s): {wall:6.2f} s, {len(rows) / wall:5.2f} runs/s,'
            f' {len(rows) * SWEEP_DURATION / wall:5.1f} x real time, speed-up {base / wall:.2f}, success {success:.0%}'
        )
    print(f'  (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)')


def main() -> None:
    bench_objectives()
    bench_search()
    bench_sweep()


if __name__ == '__main__':
    main()
