"""Allocator benchmark: our FA-CCAP allocator and its peers in one run; node latency.

Usage (from the repository root)::

    .venv/bin/python bench/allocator.py                     # allocation table
    .venv/bin/python bench/allocator.py --sizes 3 16 --samples 500
    scripts/netns-run .venv/bin/python bench/allocator.py --node   # + node latency (DDS), both executors

Vehicles: N modules of the Section V-A prototype on a ring (r = 0.7 m, radius grows
with N to respect the module diameter, h alternating +-0.1 m so rank B_FA = 6 for N >= 3).
Wrenches: 2000 per N along a smooth path around hover, each a fraction s of the
boundary of the attainable set B_FA(Omega_w_bar) in its direction (LP), s sweeping
0.3 - 1.2 (so about a quarter are unattainable).

Solvers, per wrench:

- ``ours``: :class:`~modular_vtol_allocator.allocation.allocator.Allocator` (fast path + proxsuite).
  Error: max |w - w_ref| against quadprog's optimum of stage 2 (attainable wrenches)
  and the excess of the top-priority error over lsq_linear's optimum (saturated ones).
- peers solve the single weighted least-squares QP of QCAT's wls_alloc,
  ``min ||B w - t||^2 + gamma ||W_u (w - w_hov)||^2`` over the box (gamma = 1e-6), which
  is what they can express in one QP: quadprog (the reference; error 0 by definition),
  daqp, OSQP (eps 1e-9, at most 4000 iterations, warm-started), scipy lsq_linear (BVLS on the stacked system)
  and pinv + clip (PX4-style, no desaturation). Error: max |w - w_quadprog|; also the
  worst wrench error on attainable wrenches (0 for an exact method, up to 1e-6 gamma-bias
  for the weighted form).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linprog, lsq_linear

from modular_vtol_allocator.allocation.allocator import Allocator
from modular_vtol_model.model.module import ModuleParams
from modular_vtol_model.model.vehicle import Vehicle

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
        'lsq_linear': solve_lsq,
        'pinv+clip': solve_pinv,
    }


def timed(fn, arg):
    start = time.perf_counter()
    out = fn(arg)
    return out, time.perf_counter() - start


def bench_size(n: int, samples: int, repeats: int) -> list[tuple]:
    """Rows (solver, median us, p99 us, max error, max attainable wrench error) for one N.

    Every solver runs the whole path ``repeats`` times (ours with a fresh allocator each
    time, so its warm starts replay alike); a wrench's time is its fastest run, which
    removes most of this virtual machine's scheduling noise from the comparison.
    """
    sys.path.insert(0, 'test/allocator')
    from allocator_reference import least_squares_error, preferred_solution

    vehicle = ring(n)
    targets, scale = wrench_path(vehicle, samples)
    p = peer_problem(vehicle)
    peers = make_peers(p)
    references = [peers['quadprog'](t) for t in targets]
    # Repeats interleaved across solvers: a slow spell of the machine hits all of them.
    ours_runs: list[list[float]] = []
    peer_runs: dict[str, list[list[float]]] = {name: [] for name in peers}
    peer_errors: dict[str, list[float]] = {name: [] for name in peers}
    peer_wrench_errors: dict[str, list[float]] = {name: [0.0] for name in peers}
    for _ in range(repeats):
        alloc = Allocator(vehicle, 'fa')
        results = [alloc.allocate(t) for t in targets]
        ours_runs.append([res.solve_time for res in results])
        for name, fn in peers.items():
            run = []
            for t, s, reference in zip(targets, scale, references, strict=False):
                x, elapsed = timed(fn, t)
                run.append(elapsed)
                peer_errors[name].append(float(np.abs(x - reference).max()))
                if s < 1 - 1e-3:
                    peer_wrench_errors[name].append(float(np.linalg.norm(p['b'] @ x - t)))
            peer_runs[name].append(run)
    errors, wrench_errors = [0.0], [0.0]
    for t, s, res in zip(targets, scale, results, strict=False):
        if s < 1 - 1e-3:
            reference = preferred_solution(p['b'], t, p['lower'], p['upper'], p['wu'], p['hover'])
            errors.append(float(np.abs(res.module_wrenches - reference).max()))
            wrench_errors.append(res.residual)
        elif s > 1 + 1e-3:
            top = [3, 4, 5]
            best = least_squares_error(p['b'][top], t[top], p['lower'], p['upper'])
            errors.append(max(0.0, float(np.linalg.norm(res.achieved_wrench[top] - t[top])) - best))
    times = np.min(ours_runs, axis=0)
    inside = scale < 1
    rows = [
        ('ours', *_stats(times), max(errors), max(wrench_errors)),
        ('  attainable', *_stats(times[inside]), float('nan'), float('nan')),
        ('  saturated', *_stats(times[~inside]), float('nan'), float('nan')),
    ]
    for name in peers:
        rows.append(
            (name, *_stats(np.min(peer_runs[name], axis=0)), max(peer_errors[name]), max(peer_wrench_errors[name]))
        )
    return rows


def _stats(times: NDArray[np.float64]) -> tuple[float, float]:
    micros = np.array(times) * 1e6
    return float(np.median(micros)), float(np.percentile(micros, 99))


def print_allocation_table(sizes: list[int], samples: int, repeats: int) -> None:
    print(
        f'allocation: {samples} wrenches per N, s = 0.3-1.2 of the attainable boundary, '
        f'fastest of {repeats} runs per wrench'
    )
    print(f"{'N':>3} {'solver':<13} {'median us':>8} {'p99 us':>10} {'max err':>10} {'max |Bw-t| (attainable)':>25}")
    for n in sizes:
        rows = bench_size(n, samples, repeats)
        ours = rows[0][1]
        for name, median, p99, err, werr in rows:
            errors = '' if np.isnan(err) else f' {err:10.2e} {werr:25.2e}'
            print(f'{n:>3} {name:<13} {median:8.1f} {p99:10.1f}{errors}')
        lsq = next(r for r in rows if r[0] == 'lsq_linear')[1]
        print(f'{n:>3} speed-up vs lsq_linear (median): {lsq / ours:.1f}x')
        sys.stdout.flush()


# ----- node latency -------------------------------------------------------------------
def node_latency(seconds: float, separate_process: bool, executor_kind: str) -> None:
    """Publish setpoints at 1 kHz; latency = arrival of module_commands - setpoint stamp
    (matched through achieved_wrench, which carries the setpoint's stamp and is published
    right after module_commands), and the same for achieved_wrench.

    The probe (and, in-process, the node) is spun on the main thread by one executor of
    ``allocator_node.make_executor`` (``executor_kind``), as ``allocator_node`` spins itself.
    """
    import os
    import signal
    import subprocess

    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray

    from modular_vtol_allocator.ros.allocator_node import SPIN_POLL_S, AllocatorNode, make_executor
    from modular_vtol_model import load_vehicle

    if os.environ.get('MODULAR_VTOL_NETNS') != '1':
        raise SystemExit('node benchmark: run through scripts/netns-run (loopback-only namespace)')
    vehicle_file = 'config/vehicles/planar3.yaml'
    vehicle = load_vehicle(vehicle_file)
    context = rclpy.Context()
    rclpy.init(context=context)
    process = None
    executor = make_executor(executor_kind, context)
    try:
        if separate_process:
            process = subprocess.Popen(
                [
                    '.venv/lib/modular_vtol_allocator/allocator_node',
                    '--ros-args',
                    '--params-file',
                    'config/params/allocator.yaml',
                    '-p',
                    f'executor:={executor_kind}',
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        else:
            node = AllocatorNode(
                context=context, parameter_overrides=[Parameter('vehicle_file', Parameter.Type.STRING, vehicle_file)]
            )
            executor.add_node(node)
        probe = Node('latency_probe', context=context)
        latencies: list[float] = []  # setpoint -> achieved_wrench
        command_latencies: list[float] = []  # setpoint -> module_commands
        commands_arrival = [0.0]
        clock = probe.get_clock()

        def on_commands(msg: Float64MultiArray) -> None:
            commands_arrival[0] = clock.now().nanoseconds * 1e-9

        def on_achieved(msg: WrenchStamped) -> None:
            # module_commands of the same allocation is published just before achieved_wrench,
            # which carries the setpoint's stamp: the last commands arrival is that allocation's.
            now = clock.now().nanoseconds * 1e-9
            sent = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            if sent > 0 and msg.header.frame_id == 'base_link_frd':
                latencies.append(now - sent)
                if commands_arrival[0] >= sent:
                    command_latencies.append(commands_arrival[0] - sent)

        probe.create_subscription(Float64MultiArray, 'module_commands', on_commands, 100)
        probe.create_subscription(WrenchStamped, 'achieved_wrench', on_achieved, 100)
        publisher = probe.create_publisher(WrenchStamped, 'wrench_setpoint', 100)
        target = vehicle.hover_wrench()
        sent = [0]

        def send() -> None:
            msg = WrenchStamped()
            msg.header.frame_id = 'base_link_frd'
            msg.header.stamp = clock.now().to_msg()
            k = sent[0]
            msg.wrench.force.x = 0.3 * np.sin(k * 2e-3)
            msg.wrench.force.z = float(target[2] - 0.5 * np.cos(k * 1e-3))
            msg.wrench.torque.y = 0.05 * np.sin(k * 3e-3)
            publisher.publish(msg)
            sent[0] += 1

        executor.add_node(probe)

        def spin_for(duration: float) -> None:
            end = time.monotonic() + duration
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=SPIN_POLL_S)

        spin_for(3.0)  # discovery
        latencies.clear()
        command_latencies.clear()
        sent[0] = 0
        timer = probe.create_timer(1e-3, send)
        spin_for(seconds)
        timer.cancel()
        spin_for(0.2)
        rate = sent[0] / seconds
        lat = np.array(latencies) * 1e6
        to_commands = np.array(command_latencies) * 1e6
        where = 'separate processes' if separate_process else 'in-process'
        if lat.size and to_commands.size:
            print(
                f'node ({where}, {executor_kind} executor): sent {sent[0]} setpoints at {rate:.0f} Hz, '
                f'{lat.size} answered; '
                f'setpoint -> module_commands median {np.median(to_commands):.0f} us, '
                f'p99 {np.percentile(to_commands, 99):.0f} us, '
                f'max {to_commands.max():.0f} us; -> achieved_wrench median {np.median(lat):.0f} us, '
                f'p99 {np.percentile(lat, 99):.0f} us'
            )
        else:
            print(f'node ({where}, {executor_kind} executor): no answers')
        sys.stdout.flush()
    finally:
        executor.shutdown()
        if process is not None:
            process.send_signal(signal.SIGINT)
            process.wait(timeout=10)
        context.try_shutdown()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sizes', type=int, nargs='+', default=[1, 2, 3, 8, 16, 32])
    parser.add_argument('--samples', type=int, default=2000)
    parser.add_argument(
        '--repeats', type=int, default=3, help='runs of the path per solver; a wrench counts its fastest'
    )
    parser.add_argument('--node', action='store_true', help='also measure the node at 1 kHz (needs scripts/netns-run)')
    parser.add_argument('--node-only', action='store_true', help='only the node measurement')
    parser.add_argument('--seconds', type=float, default=10.0, help='node measurement duration')
    parser.add_argument(
        '--executor',
        nargs='+',
        default=['events', 'single'],
        choices=['events', 'single'],
        help='executors to measure the node with (allocator_node parameter executor)',
    )
    args = parser.parse_args()
    if not args.node_only:
        print_allocation_table(args.sizes, args.samples, args.repeats)
    if args.node or args.node_only:
        for kind in args.executor:
            node_latency(args.seconds, separate_process=False, executor_kind=kind)
            node_latency(args.seconds, separate_process=True, executor_kind=kind)
    return 0


if __name__ == '__main__':
    sys.exit(main())
