"""Benchmark: Phi_f + Phi_tau (eq. 14) of rings of N modules, ours against brute force.

For each ring (N = 1, 2, 3, 5, 8, 16, 32, 64) it times, in the same run:

* ours: :class:`modular_vtol_model.analysis.zonotope.Zonotope` -- vertices, facets and volume of
  both sets by generator-pair enumeration;
* qhull: ``scipy.spatial.ConvexHull`` of all 2^(4N) box corners mapped through B_f and
  B_tau, while the corners fit in memory (4N <= 20);
* cdd: pycddlib (double arithmetic) converting the same corners to inequalities, while
  that finishes in reasonable time (4N <= 12), if pycddlib is installed.

and checks that the volumes and vertex counts agree ("speed-up" = peer time / our time;
the peers' times include making the corners). Run:
``.venv/bin/python bench/attainable.py`` (a few seconds; the N = 5 brute force hulls 2^20 points).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial import ConvexHull

from modular_vtol_model.analysis.zonotope import Zonotope
from modular_vtol_model.model.module import ModuleParams
from modular_vtol_model.model.vehicle import Vehicle

RINGS = (1, 2, 3, 5, 8, 16, 32, 64)
#: The prototype of Section V-A.
MODULE = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.204, k_lift_yaw=0.082)
#: Ring radius (m): the paper's 0.7 m, widened for large N to keep 0.45 m between modules.
RING_RADIUS = 0.7
MODULE_SPACING = 0.45
#: Largest number of box dimensions whose 2^m corners the brute-force peers are given.
QHULL_MAX_DIMS = 20
CDD_MAX_DIMS = 12


def ring(n: int) -> Vehicle:
    """N modules evenly spaced on a circle (a single module for N = 1), h = 0."""
    if n == 1:
        return Vehicle.from_formation(MODULE, psi=[0.0], r=[0.0], h=[0.0], name='ring1')
    radius = max(RING_RADIUS, MODULE_SPACING / (2 * np.sin(np.pi / n)))
    psi = 2 * np.pi * np.arange(n) / n
    return Vehicle.from_formation(MODULE, psi=psi, r=[radius] * n, h=[0.0] * n, name=f'ring{n}')


def best_time(func, repeats: int) -> tuple[float, object]:
    """Shortest wall time (s) of ``repeats`` calls, and the last result."""
    best, result = float('inf'), None
    for _ in range(repeats):
        start = time.perf_counter()
        result = func()
        best = min(best, time.perf_counter() - start)
    return best, result


def ours(vehicle: Vehicle) -> tuple:
    lower, upper = vehicle.wrench_box()
    f = Zonotope.from_box(vehicle.force_matrix, lower, upper).faces3d()
    t = Zonotope.from_box(vehicle.torque_matrix, lower, upper).faces3d()
    return f, t


def box_corners(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    m = lower.size
    bits = ((np.arange(2**m, dtype=np.uint32)[:, None] >> np.arange(m, dtype=np.uint32)) & 1).astype(np.float64)
    return lower + bits * (upper - lower)


def qhull(vehicle: Vehicle) -> tuple:
    lower, upper = vehicle.wrench_box()
    corners = box_corners(lower, upper)
    return ConvexHull(corners @ vehicle.force_matrix.T), ConvexHull(corners @ vehicle.torque_matrix.T)


def cdd_facets(vehicle: Vehicle) -> tuple[int, int]:
    import cdd

    lower, upper = vehicle.wrench_box()
    corners = box_corners(lower, upper)
    counts = []
    for matrix in (vehicle.force_matrix, vehicle.torque_matrix):
        points = corners @ matrix.T
        generators = cdd.matrix_from_array(
            np.hstack([np.ones((points.shape[0], 1)), points]).tolist(), rep_type=cdd.RepType.GENERATOR
        )
        inequalities = cdd.copy_inequalities(cdd.polyhedron_from_matrix(generators))
        counts.append(len(inequalities.array))
    return counts[0], counts[1]


def main() -> None:
    try:
        import cdd  # noqa: F401

        cdd_note = 'pycddlib installed'
    except ImportError:
        cdd_note = 'pycddlib not installed (pip install pycddlib needs libcdd-dev): cdd column empty'
    header = (
        f"{'N':>3} {'m=4N':>5} {'ours ms':>9} {'V_f/F_f':>9} {'V_tau/F_tau':>12} "
        f"{'qhull ms':>10} {'speed-up':>9} {'cdd ms':>9} {'speed-up':>9}  check"
    )
    print(header)
    print('-' * len(header))
    for n in RINGS:
        vehicle = ring(n)
        m = 4 * n
        t_ours, (f, t) = best_time(lambda vehicle=vehicle: ours(vehicle), 7 if n < 32 else 5)
        q_cell = speed_q = c_cell = speed_c = '-'
        check = 'volumes exact (no brute force)'
        if m <= QHULL_MAX_DIMS:
            t_q, (hf, ht) = best_time(lambda vehicle=vehicle: qhull(vehicle), 3 if m <= 12 else 1)
            q_cell, speed_q = f'{1e3 * t_q:.1f}', f'{t_q / t_ours:.1f}'
            rel = max(abs(f.volume - hf.volume) / hf.volume, abs(t.volume - ht.volume) / ht.volume)
            same_v = f.n_vertices == len(hf.vertices) and t.n_vertices == len(ht.vertices)
            check = f'vol rel diff {rel:.1e}, vertices {"equal" if same_v else "DIFFER"}'
        if m <= CDD_MAX_DIMS and cdd_note == 'pycddlib installed':
            t_c, counts = best_time(lambda vehicle=vehicle: cdd_facets(vehicle), 1)
            c_cell, speed_c = f'{1e3 * t_c:.1f}', f'{t_c / t_ours:.1f}'
            check += f', cdd facets {"equal" if counts == (f.n_facets, t.n_facets) else f"{counts}"}'
        print(
            f'{n:>3} {m:>5} {1e3 * t_ours:>9.2f} {f"{f.n_vertices}/{f.n_facets}":>9} '
            f'{f"{t.n_vertices}/{t.n_facets}":>12} {q_cell:>10} {speed_q:>9} {c_cell:>9} {speed_c:>9}  {check}'
        )
    print(
        f'\nours: vertices, facets and volume of Phi_f and Phi_tau together (best of several runs); '
        f'qhull: scipy ConvexHull of all 2^m corners (m <= {QHULL_MAX_DIMS}); '
        f'cdd: {cdd_note}, V->H of the same corners (m <= {CDD_MAX_DIMS}).'
    )


if __name__ == '__main__':
    main()
