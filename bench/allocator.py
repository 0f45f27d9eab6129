"""Allocator benchmark: our FA-CCAP allocator and its peers on one wrench path.

Usage (from the repository root)::

    .venv/bin/python bench/allocator.py                     # N = 3 8 16 32, 2000 wrenches, 3 repeats
    .venv/bin/python bench/allocator.py --sizes 3 16 --samples 500

(The allocator node's latency over DDS is measured by bench/allocator_node.py.)

Vehicles: N modules of the Section V-A prototype on a ring (r = 0.7 m, radius grows
with N to respect the module diameter, h alternating +-0.1 m so rank B_FA = 6 for N >= 3).
Wrenches: 2000 per N along a smooth path around hover, each a fraction s of the
boundary of the attainable set B_FA(Omega_w_bar) in its direction (LP), s sweeping
0.3 - 1.2 (so about a quarter are unattainable).

Solvers, per wrench, each timed around the call (perf_counter) with the garbage
collector disabled:

- ``ours``: :class:`~modular_vtol_allocator.allocation.allocator.Allocator` in FA mode,
  default priorities and weights, a fresh allocator for every repeat (so its warm starts
  replay alike). Errors against the exact prioritised answer of
  ``test/allocator/allocator_reference.py`` (``lexicographic_solution``, quadprog
  proximal-point levels), on every ERROR_STRIDE-th wrench: the largest ``|w - w*|`` and,
  per priority level k, ``|B_{L_k} w - r_k*|`` (N, N m), attainable and saturated apart.
- peers solve the single weighted least-squares QP of QCAT's wls_alloc,
  ``min ||B w - t||^2 + gamma ||W_u (w - w_hov)||^2`` over the box (gamma = 1e-6), which
  is what they can express in one QP: quadprog (the reference; error 0 by definition),
  daqp, OSQP (eps 1e-9, at most 4000 iterations, warm-started), ProxQP (proxsuite dense,
  box constraints, eps 1e-9 on residuals and duality gap, warm-started from its previous
  result), scipy lsq_linear
  (BVLS on the stacked system) and pinv + clip (PX4-style, no desaturation). Error:
  max |w - w_quadprog|; also the worst wrench error on attainable wrenches (0 for an
  exact method, up to 1e-6 gamma-bias for the weighted form).

Statistics (median, p99, max in microseconds, and ours / daqp for each) are given two
ways: over every call of every repeat (what a control loop on this machine sees,
scheduling noise included), and per wrench the fastest of the repeats (most of the
machine's noise removed; repeats are interleaved across solvers, so a slow spell hits
all of them).
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linprog, lsq_linear

from modular_vtol_allocator.allocation.allocator import Allocator
from modular_vtol_model.model.module import ModuleParams
from modular_vtol_model.model.vehicle import Vehicle

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'test', 'allocator'))
from allocator_reference import lexicographic_solution  # noqa: E402

PROTOTYPE = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.204, k_lift_yaw=0.082)
#: Weight of the preferred-input term in the peers' single weighted QP (QCAT's gamma^-1).
PEER_GAMMA = 1e-6


def ring(n: int) -> Vehicle:
    """N prototype modules on a ring, h alternating +-0.1 m (N = 1: one module)."""
    if n == 1:
        return Vehicle.from_formation(PROTOTYPE, psi=[0.0], r=[0.0], h=[0.0], name='single')
    radius = max(0.7, 0.45 * n / np.pi)
    psi = np.arange(n) * 2 * np.pi / n
    h = [0.1 * (-1) ** i for i in range(n)] if n >= 3 else [0.0] * n
    return Vehicle.from_formation(PROTOTYPE, psi=psi, r=[radius] * n, h=h, name=f'ring{n}')


def boundary_scale(b: NDArray[np.float64], lower, upper, centre, direction) -> float:
    """max lambda with centre + lambda * direction attainable (LP)."""
    n = b.shape[1]
    cost = np.zeros(n + 1)
    cost[-1] = -1.0
    res = linprog(
        cost,
        A_eq=np.hstack([b, -direction[:, None]]),
        b_eq=centre,
        bounds=list(zip(lower, upper, strict=False)) + [(0, None)],
        method='highs',
    )
    return float(res.x[-1])


def wrench_path(vehicle: Vehicle, samples: int, seed: int = 0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(targets (samples, 6), scale s (samples,)): smooth directions in the range of B_FA."""
    rng = np.random.default_rng(seed)
    b = vehicle.fa_matrix
    lower, upper = vehicle.wrench_box()
    centre = b @ vehicle.hover_module_wrench()
    half = (upper - lower) / 2
    phases = rng.uniform(0, 2 * np.pi, (3, b.shape[1]))
    freqs = np.array([1.0, 2.3, 3.7])
    k = np.arange(samples)
    scale = 0.75 + 0.45 * np.sin(2 * np.pi * k / 400.0)
    targets = np.empty((samples, 6))
    for i in k:
        angle = 2 * np.pi * i / samples
        w = half * np.sum(np.sin(freqs[:, None] * angle + phases), axis=0)
        direction = b @ w
        direction /= np.linalg.norm(direction)
        targets[i] = centre + scale[i] * boundary_scale(b, lower, upper, centre, direction) * direction
    return targets, scale


def peer_problem(vehicle: Vehicle) -> dict:
    b = vehicle.fa_matrix
    lower, upper = vehicle.wrench_box()
    wu = 2.0 / (upper - lower)
    hover = vehicle.hover_module_wrench()
    hessian = b.T @ b + PEER_GAMMA * np.diag(wu**2)
    return {'b': b, 'lower': lower, 'upper': upper, 'wu': wu, 'hover': hover, 'H': hessian}


def peer_linear(p: dict, t: NDArray[np.float64]) -> NDArray[np.float64]:
    return -(p['b'].T @ t) - PEER_GAMMA * p['wu'] ** 2 * p['hover']


def make_peers(p: dict) -> dict[str, Callable[[NDArray[np.float64]], NDArray[np.float64]]]:
    import daqp
    import osqp
    import proxsuite
    import quadprog
    from scipy import sparse

    n = p['b'].shape[1]
    h, lower, upper = p['H'], p['lower'], p['upper']
    box = np.hstack([np.eye(n), -np.eye(n)])
    box_rhs = np.concatenate([lower, -upper])

    def solve_quadprog(t):
        return quadprog.solve_qp(h, -peer_linear(p, t), box, box_rhs)[0]

    empty = np.zeros((0, n))

    def solve_daqp(t):
        x, _, _, _ = daqp.solve(h, peer_linear(p, t), empty, upper.copy(), lower.copy())
        return np.asarray(x)

    solver = osqp.OSQP()
    solver.setup(
        sparse.csc_matrix(np.triu(h)),
        peer_linear(p, p['b'] @ p['hover']),
        sparse.identity(n, format='csc'),
        lower,
        upper,
        eps_abs=1e-9,
        eps_rel=0.0,
        max_iter=4000,
        polishing=False,
        verbose=False,
        warm_starting=True,
    )

    def solve_osqp(t):
        solver.update(q=peer_linear(p, t))
        return solver.solve().x

    prox = proxsuite.proxqp.dense.QP(n, 0, 0, True)
    prox.settings.eps_abs = 1e-9
    prox.settings.eps_rel = 0.0
    prox.settings.check_duality_gap = True
    prox.settings.eps_duality_gap_abs = 1e-9
    prox.settings.eps_duality_gap_rel = 0.0
    prox.settings.verbose = False
    prox.init(h, peer_linear(p, p['b'] @ p['hover']), None, None, None, None, None, lower, upper)
    prox.solve()
    prox.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT

    def solve_proxqp(t):
        prox.update(g=peer_linear(p, t), update_preconditioner=False)
        prox.solve()
        return prox.results.x.copy()

    stacked = np.vstack([p['b'], np.sqrt(PEER_GAMMA) * np.diag(p['wu'])])

    def solve_lsq(t):
        rhs = np.concatenate([t, np.sqrt(PEER_GAMMA) * p['wu'] * p['hover']])
        return lsq_linear(stacked, rhs, bounds=(lower, upper), method='bvls', tol=1e-12).x

    pinv = np.linalg.pinv(p['b'] * (1 / p['wu'])) * (1 / p['wu'])[:, None]

    def solve_pinv(t):
        return np.clip(p['hover'] + pinv @ (t - p['b'] @ p['hover']), lower, upper)

    return {
        'quadprog': solve_quadprog,
        'daqp': solve_daqp,
        'osqp': solve_osqp,
        'proxqp': solve_proxqp,
        'lsq_linear': solve_lsq,
        'pinv+clip': solve_pinv,
    }


def timed(fn: Callable, arg: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    start = time.perf_counter()
    out = fn(arg)
    return out, time.perf_counter() - start


#: Ours' errors are computed on every ERROR_STRIDE-th wrench (the exact reference takes
#: 10-100 ms per wrench at N = 16-32).
ERROR_STRIDE = 5

#: The allocator's default FA levels as rows of B_FA (torques, lateral force, thrust).
LEVELS = ((3, 4, 5), (0, 1), (2,))


def ours_errors(
    vehicle: Vehicle, targets: NDArray[np.float64], scale: NDArray[np.float64], results: list
) -> dict[str, dict[str, float]]:
    """{'attainable' | 'saturated': {'w': max |w - w*|, 'L0'..: max |B_Lk w - r_k*|}}."""
    b = vehicle.fa_matrix
    lower, upper = vehicle.wrench_box()
    module = vehicle.module
    gain = np.tile(np.diag(module.gain(vehicle.hover_thrust)), vehicle.n_modules)
    ranges = np.array([module.thrust_range, module.vane_limit, module.vane_limit, module.vane_limit])
    input_weights = np.tile(1.0 / ranges, vehicle.n_modules) / gain  # default W_u, per unit of w
    preferred = vehicle.hover_module_wrench()
    errors = {kind: {'w': 0.0, **{f'L{k}': 0.0 for k in range(len(LEVELS))}} for kind in ('attainable', 'saturated')}
    for i in range(0, len(targets), ERROR_STRIDE):
        w = results[i].module_wrenches
        reference, achieved = lexicographic_solution(
            b, targets[i], lower, upper, LEVELS, np.ones(6), input_weights, preferred
        )
        kind = errors['attainable' if scale[i] < 1 else 'saturated']
        kind['w'] = max(kind['w'], float(np.abs(w - reference).max()))
        for k, (level, r_star) in enumerate(zip(LEVELS, achieved, strict=True)):
            kind[f'L{k}'] = max(kind[f'L{k}'], float(np.abs(b[list(level)] @ w - r_star).max()))
    return errors


def bench_size(n: int, samples: int, repeats: int) -> dict[str, Any]:
    """Times (repeats, samples) per solver, peers' errors and ours' errors for one N."""
    vehicle = ring(n)
    targets, scale = wrench_path(vehicle, samples)
    p = peer_problem(vehicle)
    peers = make_peers(p)
    references = [peers['quadprog'](t) for t in targets]
    times: dict[str, list[list[float]]] = {name: [] for name in ['ours', *peers]}
    peer_errors = dict.fromkeys(peers, 0.0)
    peer_wrench_errors = dict.fromkeys(peers, 0.0)
    results: list = []
    gc.collect()
    gc.disable()
    try:
        for _ in range(repeats):
            alloc = Allocator(vehicle, 'fa')
            run, results = [], []
            for t in targets:
                res, elapsed = timed(alloc.allocate, t)
                run.append(elapsed)
                results.append(res)
            times['ours'].append(run)
            for name, fn in peers.items():
                run = []
                outputs = []
                for t in targets:
                    x, elapsed = timed(fn, t)
                    run.append(elapsed)
                    outputs.append(x)
                times[name].append(run)
                for x, t, s, reference in zip(outputs, targets, scale, references, strict=True):
                    peer_errors[name] = max(peer_errors[name], float(np.abs(x - reference).max()))
                    if s < 1 - 1e-3:
                        peer_wrench_errors[name] = max(peer_wrench_errors[name], float(np.linalg.norm(p['b'] @ x - t)))
            gc.collect()  # between repeats, outside the timed calls
    finally:
        gc.enable()
    return {
        'times': {name: np.array(runs) * 1e6 for name, runs in times.items()},
        'inside': scale < 1,
        'peer_errors': peer_errors,
        'peer_wrench_errors': peer_wrench_errors,
        'ours_errors': ours_errors(vehicle, targets, scale, results),
    }


def _stats(micros: NDArray[np.float64]) -> tuple[float, float, float]:
    return float(np.median(micros)), float(np.percentile(micros, 99)), float(np.max(micros))


def machine() -> str:
    model = platform.processor() or 'unknown CPU'
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as cpuinfo:
            names = [line.split(':', 1)[1].strip() for line in cpuinfo if line.startswith('model name')]
        if names:
            model = names[0]
    except OSError:
        pass
    return f'{model}, {os.cpu_count()} cores'


def _load() -> str:
    return ' '.join(f'{x:.2f}' for x in os.getloadavg())


def print_allocation_table(sizes: list[int], samples: int, repeats: int) -> None:
    print(f'machine: {machine()}; load average (1, 5, 15 min) before: {_load()}')
    print(
        f'allocation: {samples} wrenches per N, s = 0.3-1.2 of the attainable boundary, {repeats} repeats, '
        'gc disabled while timing; times in us'
    )
    for n in sizes:
        data = bench_size(n, samples, repeats)
        times, inside = data['times'], data['inside']
        for label, pick in (
            (f'all {repeats * samples} calls ({repeats} repeats x {samples})', lambda x: x.reshape(-1)),
            (f'per wrench, fastest of {repeats} repeats', lambda x: x.min(axis=0)),
        ):
            print(f'\nN = {n}, {label}')
            print(f"{'solver':<13} {'median':>8} {'p99':>9} {'max':>9}  {'max err':>9} {'max |Bw-t| att.':>16}")
            rows: dict[str, tuple[float, float, float]] = {}
            for name, runs in times.items():
                rows[name] = _stats(pick(runs))
                errors = ''
                if name in data['peer_errors']:
                    errors = f"  {data['peer_errors'][name]:9.2e} {data['peer_wrench_errors'][name]:16.2e}"
                print(f'{name:<13} {rows[name][0]:8.1f} {rows[name][1]:9.1f} {rows[name][2]:9.1f}{errors}')
                if name == 'ours':
                    for part, mask in (('  attainable', inside), ('  saturated', ~inside)):
                        if mask.any():
                            sub = _stats(pick(runs[:, mask]))
                            print(f'{part:<13} {sub[0]:8.1f} {sub[1]:9.1f} {sub[2]:9.1f}')
            daqp = rows['daqp']
            ratios = ' / '.join(f'{o / d:.2f}' for o, d in zip(rows['ours'], daqp, strict=True))
            print(f'ours / daqp (median / p99 / max): {ratios}')
        ours_errors_by_kind = data['ours_errors']
        print(f'\nN = {n}, ours against the exact lexicographic reference (every {ERROR_STRIDE}th wrench):')
        for kind, values in ours_errors_by_kind.items():
            levels = ', '.join(f'|r_{k[1:]} - r_{k[1:]}*| {v:.1e}' for k, v in values.items() if k != 'w')
            print(f"  {kind:<10} max |w - w*| {values['w']:.1e}; {levels}")
        sys.stdout.flush()
    print(f'\nload average after: {_load()}')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sizes', type=int, nargs='+', default=[3, 8, 16, 32])
    parser.add_argument('--samples', type=int, default=2000)
    parser.add_argument('--repeats', type=int, default=3, help='runs of the path per solver')
    args = parser.parse_args()
    print_allocation_table(args.sizes, args.samples, args.repeats)
    return 0


if __name__ == '__main__':
    sys.exit(main())
