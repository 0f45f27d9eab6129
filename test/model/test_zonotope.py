"""Zonotope tools against brute force: ConvexHull of all box corners and LPs (scipy)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

from modular_vtol_model import load_vehicle
from modular_vtol_model.analysis import zonotope as zmod
from modular_vtol_model.analysis.hover import force_set, torque_set, wrench_set
from modular_vtol_model.analysis.zonotope import Zonotope, control_authority_margin
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.module import ModuleParams
from modular_vtol_model.model.vehicle import Vehicle

PRESETS = ('single', 'stacked2', 'planar2', 'planar3')
#: Two hull facets are the same plane when their unit normals agree to this.
NORMAL_MATCH = 1e-7


def corners(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    return np.array(list(itertools.product(*zip(lower, upper, strict=False))))


def brute_hull(matrix: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> ConvexHull:
    return ConvexHull(corners(lower, upper) @ matrix.T)


def distinct_planes(hull: ConvexHull, offset_tol: float) -> np.ndarray:
    """qhull's (triangulated) facet equations merged into distinct planes, (F, 4)."""
    planes: list[np.ndarray] = []
    for eq in hull.equations:
        if not any(
            np.linalg.norm(eq[:-1] - p[:-1]) < NORMAL_MATCH and abs(eq[-1] - p[-1]) < offset_tol for p in planes
        ):
            planes.append(eq)
    return np.array(planes)


def nearly_degenerate(generators: np.ndarray) -> bool:
    """Whether a column is almost zero, two almost parallel or three almost coplanar
    (relative length, sine or normalised determinant in (1e-14, 1e-6); exact ones sit at
    round-off): then qhull keeps slivers of that thickness, which our tolerances merge."""
    lengths = np.linalg.norm(generators, axis=0)
    relative = lengths / lengths.max()
    if np.any((relative > 1e-14) & (relative < 1e-6)):
        return True
    g = generators[:, lengths > 0]
    g = g / np.linalg.norm(g, axis=0)
    i, j = np.triu_indices(g.shape[1], 1)
    sines = np.linalg.norm(np.cross(g[:, i].T, g[:, j].T), axis=1)
    triples = np.array(list(itertools.combinations(range(g.shape[1]), 3)), dtype=int).reshape(-1, 3)
    dets = np.abs(np.linalg.det(np.moveaxis(g[:, triples], 1, 0))) if triples.size else np.zeros(0)
    return bool(np.any((sines > 1e-14) & (sines < 1e-6)) or np.any((dets > 1e-14) & (dets < 1e-6)))


def assert_same_polytope(z: Zonotope, hull: ConvexHull, generators: np.ndarray) -> None:
    """Our faces of ``z`` against qhull's hull of all box corners; ``generators`` (3, m)
    are the box half-widths times the columns, before merging.

    Nearly degenerate generators make slivers, kinks and thin facets whose normals
    neither side resolves to better than ~1e-8: then counts are not compared, positions
    only to 1e-7, and a vertex of ours may sit on a hull edge (a kink qhull flattened)."""
    faces = z.faces3d()
    assert faces.volume == pytest.approx(hull.volume, rel=1e-9)
    degenerate = nearly_degenerate(generators)
    scale = z.size
    tol = (1e-7 if degenerate else 1e-9) * scale
    normal_tol = 1e-5 if degenerate else NORMAL_MATCH
    hull_vertices = hull.points[hull.vertices]
    gaps = np.linalg.norm(faces.vertices[:, None, :] - hull_vertices[None, :, :], axis=2)
    on_hull = np.abs((faces.vertices @ hull.equations[:, :3].T + hull.equations[:, 3]).max(axis=1)) < tol
    assert np.all((gaps.min(axis=1) < tol) | (degenerate & on_hull))  # each of ours is a hull vertex
    # each hull vertex is one of ours, or (a merged sliver) on our boundary
    assert all(gaps[:, k].min() < tol or abs(z.signed_distance(v)) < tol for k, v in enumerate(hull_vertices))
    planes = distinct_planes(hull, 1e-9 * scale)
    for n, h in zip(faces.normals, faces.offsets, strict=False):  # each facet of ours is a hull plane
        close = np.linalg.norm(planes[:, :3] - n, axis=1) < normal_tol
        assert np.any(close)
        assert np.abs(-planes[close, 3] - h).min() < tol
    if not degenerate:
        assert faces.n_vertices == hull_vertices.shape[0]
        assert faces.n_facets == planes.shape[0]
        for plane in planes:
            assert np.linalg.norm(faces.normals - plane[:3], axis=1).min() < NORMAL_MATCH
    for facet, n, h in zip(faces.facets, faces.normals, faces.offsets, strict=False):
        assert np.allclose(faces.vertices[facet] @ n, h, atol=1e-9 * scale)


@st.composite
def small_vehicles(draw: st.DrawFn) -> Vehicle:
    """1-3 modules with random parameters, positions and yaws (drawn from a seed, so the
    geometry is generic: no two generators within 1e-5 of parallel and, at once, within
    1e-10 of coplanar with a third -- the one case where tolerance decisions can split
    or double a sliver facet; exact symmetries are tested by the presets and rings)."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = draw(st.integers(1, 3))
    module = ModuleParams(
        mass=rng.uniform(0.5, 3.0),
        thrust_range=rng.uniform(0.5, 3.0),
        vane_limit=rng.uniform(0.1, 0.6),
        k_lift=rng.uniform(0.1, 0.4),
        k_lift_yaw=rng.uniform(0.02, 0.2),
        cop_offset=rng.uniform(0.0, 0.2),
    )
    positions = rng.uniform(-1.0, 1.0, size=(n, 3))
    if draw(st.booleans()):  # a structured case: modules on one vertical axis or one plane
        positions[:, draw(st.sampled_from([0, 2]))] = 0.0
    return Vehicle(module, positions, rng.uniform(-np.pi, np.pi, size=n))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_vehicles())
def test_vehicle_force_and_torque_sets_equal_brute_force_hull(vehicle: Vehicle) -> None:
    lower, upper = vehicle.wrench_box()
    for matrix, z in ((vehicle.force_matrix, force_set(vehicle)), (vehicle.torque_matrix, torque_set(vehicle))):
        if z.dimension < 3:  # a flat set has no hull to compare; its volume is zero
            assert z.volume() == 0.0
            continue
        assert_same_polytope(z, brute_hull(matrix, lower, upper), matrix * (upper - lower))


@pytest.mark.parametrize('n', [2, 3, 4])
@pytest.mark.parametrize('height', [0.0, 0.35])
def test_symmetric_rings_equal_brute_force_hull(n: int, height: float) -> None:
    """Rings are full of exactly parallel and coplanar generators (the symmetric case)."""
    module = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.204, k_lift_yaw=0.082)
    vehicle = Vehicle.from_formation(
        module, psi=2 * np.pi * np.arange(n) / n, r=[0.7] * n, h=[height * (-1) ** i for i in range(n)]
    )
    lower, upper = vehicle.wrench_box()
    for matrix in (vehicle.force_matrix, vehicle.torque_matrix):
        z = Zonotope.from_box(matrix, lower, upper)
        assert_same_polytope(z, brute_hull(matrix, lower, upper), matrix * (upper - lower))


@settings(max_examples=30, deadline=None)
@given(st.integers(3, 10), st.integers(0, 2**32 - 1), st.booleans())
def test_random_matrix_sets_equal_brute_force_hull(m: int, seed: int, degenerate: bool) -> None:
    rng = np.random.default_rng(seed)
    matrix = rng.normal(size=(3, m))
    if degenerate and m >= 6:  # a parallel pair, a zero column and a coplanar triple
        matrix[:, 1] = -2.5 * matrix[:, 0]
        matrix[:, 2] = 0.0
        matrix[:, 5] = 0.3 * matrix[:, 3] - 1.7 * matrix[:, 4]
    lower = rng.normal(size=m)
    upper = lower + rng.uniform(0.1, 2.0, size=m)
    assert_same_polytope(
        Zonotope.from_box(matrix, lower, upper), brute_hull(matrix, lower, upper), matrix * (upper - lower)
    )


def test_four_dimensional_volume_equals_hull() -> None:
    rng = np.random.default_rng(4)
    matrix = rng.normal(size=(4, 7))
    lower, upper = -rng.uniform(0.2, 1, 7), rng.uniform(0.2, 1, 7)
    z = Zonotope.from_box(matrix, lower, upper)
    assert z.volume() == pytest.approx(brute_hull(matrix, lower, upper).volume, rel=1e-9)


def test_support_function_equals_max_over_corners() -> None:
    rng = np.random.default_rng(1)
    matrix = rng.normal(size=(5, 8))
    lower, upper = -rng.uniform(0, 1, 8), rng.uniform(0, 2, 8)
    z = Zonotope.from_box(matrix, lower, upper)
    points = corners(lower, upper) @ matrix.T
    for d in rng.normal(size=(20, 5)):
        assert z.support(d) == pytest.approx((points @ d).max(), rel=1e-12)


# ----- membership against an LP ---------------------------------------------------------------
def lp_contains(matrix: np.ndarray, lower: np.ndarray, upper: np.ndarray, point: np.ndarray) -> bool:
    """Brute-force membership: the largest t with c + t (p - c) attainable is >= 1."""
    centre = matrix @ ((lower + upper) / 2)
    q = point - centre
    if not np.any(q):
        return True
    m = matrix.shape[1]
    cost = np.zeros(m + 1)
    cost[-1] = -1.0
    half = (upper - lower) / 2
    result = linprog(
        cost,
        A_eq=np.hstack([matrix * half, -q[:, None]]),
        b_eq=np.zeros(matrix.shape[0]),
        bounds=[(-1, 1)] * m + [(0, None)],
        method='highs-ds',
    )
    assert result.status == 0
    return bool(result.x[-1] >= 1.0)


def facet_points(z: Zonotope, rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Points in the relative interior of random facets and the facets' unit normals."""
    planes = z.hyperplanes()
    assert planes is not None
    picks = rng.integers(0, planes.normals.shape[0], size=count)
    points, normals = [], []
    lengths = np.linalg.norm(z.generators, axis=0)
    for i in picks:
        n = planes.normals[i]
        dots = n @ z.generators
        in_plane = np.abs(dots) <= zmod.COPLANAR_TOLERANCE * lengths
        coeff = np.where(in_plane, rng.uniform(-0.5, 0.5, size=dots.size), np.sign(dots))
        points.append(z.center + z.generators @ coeff)
        normals.append(n)
    return np.array(points), np.array(normals)


def membership_cases(matrix: np.ndarray, lower: np.ndarray, upper: np.ndarray, n: int, seed: int):
    z = Zonotope.from_box(matrix, lower, upper)
    rng = np.random.default_rng(seed)
    half = (upper - lower) / 2
    centre_x = (upper + lower) / 2
    n_random = n // 2
    spread = rng.uniform(0.5, 3.0, size=(n_random, 1))  # radial spread: both sides of the boundary
    x = centre_x + spread * half * rng.uniform(-1.0, 1.0, size=(n_random, matrix.shape[1]))
    noise = rng.normal(scale=0.05 * z.size / matrix.shape[1], size=(n_random, matrix.shape[0]))
    noise[: n_random // 2] = noise[: n_random // 2] @ z.basis @ z.basis.T  # stay in the affine hull
    random_points = x @ matrix.T + noise
    on, normals = facet_points(z, rng, n - n_random)
    side = np.where(rng.random(n - n_random) < 0.5, -1.0, 1.0)
    near = on + side[:, None] * 1e-6 * normals
    return z, np.concatenate([random_points, near]), np.concatenate([np.full(n_random, np.nan), side])


@pytest.mark.parametrize('name', PRESETS)
def test_membership_agrees_with_lp_near_and_far_from_the_boundary(name: str, vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / f'{name}.yaml')
    lower, upper = vehicle.wrench_box()
    cases = ((vehicle.fa_matrix, 600, 1), (vehicle.force_matrix, 200, 2), (vehicle.torque_matrix, 200, 3))
    for matrix, n, seed in cases:  # 1000 points per vehicle, half of them 1e-6 from a facet
        z, points, side = membership_cases(matrix, lower, upper, n, seed)
        ours = np.array([z.contains(p) for p in points])
        brute = np.array([lp_contains(matrix, lower, upper, p) for p in points])
        assert np.array_equal(ours, brute)
        near = ~np.isnan(side)
        assert np.array_equal(ours[near], side[near] < 0)  # 1e-6 inside / outside a facet
        assert 0 < ours[~near].sum() < (~near).sum()  # the random points fall on both sides


def test_lp_fallback_agrees_with_facets(monkeypatch, vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    lower, upper = vehicle.wrench_box()
    z_facets, points, _ = membership_cases(vehicle.fa_matrix, lower, upper, 200, 7)
    expected = [z_facets.contains(p) for p in points]
    monkeypatch.setattr(zmod, 'MAX_FACET_CANDIDATES', 10)
    z_lp = Zonotope.from_box(vehicle.fa_matrix, lower, upper)
    assert z_lp.hyperplanes() is None
    assert [z_lp.contains(p) for p in points] == expected


# ----- the margin (ACAI) ----------------------------------------------------------------------
def test_margin_is_zero_on_the_boundary_and_changes_sign_across_it(vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    lower, upper = vehicle.wrench_box()
    rng = np.random.default_rng(11)
    for matrix in (vehicle.fa_matrix, vehicle.torque_matrix, vehicle.vt_matrix):
        z = Zonotope.from_box(matrix, lower, upper)
        on, normals = facet_points(z, rng, 30)
        for p, n in zip(on, normals, strict=False):
            assert abs(control_authority_margin(matrix, lower, upper, p)) < 1e-9
            inside = z.signed_distance(p - 1e-6 * n)
            outside = z.signed_distance(p + 1e-6 * n)
            assert 0 < inside <= 1e-6 * (1 + 1e-6)
            assert outside == pytest.approx(-1e-6, rel=1e-4)


def test_margin_of_an_inside_point_is_the_distance_to_the_nearest_facet() -> None:
    z = Zonotope.from_box(np.diag([1.0, 2.0, 3.0]), -np.ones(3), np.ones(3))
    assert z.signed_distance([0.2, 0.0, 0.0]) == pytest.approx(0.8)
    assert z.signed_distance([3.0, 4.0, 0.0]) == pytest.approx(-np.hypot(2.0, 2.0))


@pytest.mark.parametrize('yaw_sign', [1.0, -1.0])
def test_acai_of_the_standard_quadrotor_example(yaw_sign: float) -> None:
    """Du, Quan, Yang, Cai (2015), the OpenHA ACAI tutorial: '+' quadrotor, thrusts in
    [0, 6] N, arm 0.28 m, yaw coefficient 0.1 m, hover [15, 0, 0, 0]: ACAI = 0.7299."""
    d, k = 0.28, 0.1 * yaw_sign
    matrix = np.array([[1, 1, 1, 1], [0, -d, 0, d], [d, 0, -d, 0], [-k, k, -k, k]], dtype=float)
    acai = control_authority_margin(matrix, np.zeros(4), np.full(4, 6.0), [15.0, 0.0, 0.0, 0.0])
    assert round(acai, 4) == 0.7299
    # one rotor lost (upper bound 0): hover is no longer in the interior
    assert control_authority_margin(matrix, np.zeros(4), np.array([6.0, 6.0, 6.0, 0.0]), [15.0, 0, 0, 0]) < 0


# ----- rank-deficient matrices ----------------------------------------------------------------
def test_planar_set_reports_dimension_two_and_works_in_its_plane() -> None:
    rng = np.random.default_rng(5)
    plane = rng.normal(size=(3, 2))
    matrix = plane @ rng.normal(size=(2, 5))
    lower, upper = -np.ones(5), np.ones(5)
    z = Zonotope.from_box(matrix, lower, upper)
    assert z.dimension == 2
    assert z.volume() == 0.0
    faces = z.faces3d()
    assert faces.dimension == 2 and faces.n_vertices == 10 and faces.n_facets == 10
    projected = corners(lower, upper) @ matrix.T @ z.basis
    hull2 = ConvexHull(projected)
    assert hull2.vertices.size == 10
    flat = faces.vertices @ z.basis
    nxt = np.roll(flat, -1, axis=0)
    area = 0.5 * abs(np.sum(flat[:, 0] * nxt[:, 1] - flat[:, 1] * nxt[:, 0]))
    assert area == pytest.approx(hull2.volume, rel=1e-9)
    inside = matrix @ rng.uniform(-0.3, 0.3, 5)
    normal = np.cross(z.basis[:, 0], z.basis[:, 1])
    assert z.contains(inside) and z.signed_distance(inside) == 0.0
    assert z.signed_distance(inside, relative=True) > 0
    assert not z.contains(inside + 1e-6 * normal)
    assert z.signed_distance(inside + 0.5 * normal) == pytest.approx(-0.5)


def test_segment_and_point_sets() -> None:
    segment = Zonotope.from_box(np.array([[1.0, 2.0], [2.0, 4.0], [0.0, 0.0]]), [0, 0], [1, 1])
    assert segment.dimension == 1 and segment.n_generators == 1
    assert segment.contains([1.5, 3.0, 0.0]) and not segment.contains([3.5, 7.0, 0.0])
    assert segment.signed_distance([1.5, 3.0, 0.0], relative=True) == pytest.approx(1.5 * np.sqrt(5))
    assert segment.faces3d().n_vertices == 2
    point = Zonotope.from_box(np.zeros((3, 2)), [0, 0], [1, 1])
    assert point.dimension == 0 and point.contains([0, 0, 0])
    assert point.signed_distance([0, 3, 4]) == pytest.approx(-5.0)


def test_parallel_generators_are_merged_without_changing_the_set() -> None:
    base = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    matrix = np.hstack([base, -3.0 * base[:, :1], 0.5 * base[:, 1:2]])
    z = Zonotope.from_box(matrix, -np.ones(5), np.ones(5))
    assert z.n_generators == 3
    assert z.volume() == pytest.approx(8 * 4 * 1.5 * 1)


def test_bad_input_is_rejected() -> None:
    with pytest.raises(ModelError, match='lower bounds must not exceed'):
        Zonotope.from_box(np.eye(2), [1, 0], [0, 1])
    with pytest.raises(ModelError, match='box bounds must have shape'):
        Zonotope.from_box(np.eye(2), [0, 0, 0], [1, 1, 1])
    z = Zonotope.from_box(np.eye(2), [0, 0], [1, 1])
    with pytest.raises(ModelError, match='point must be 2 finite numbers'):
        z.contains([0.0])
    with pytest.raises(ModelError, match='point must be 2 finite numbers'):
        z.signed_distance([np.nan, 0.0])
    with pytest.raises(ModelError, match='faces3d needs a set in R'):
        z.faces3d()


def test_wrench_set_dimension_is_rank_of_b_fa(vehicles_dir) -> None:
    for name in PRESETS:
        vehicle = load_vehicle(vehicles_dir / f'{name}.yaml')
        assert wrench_set(vehicle).dimension == vehicle.ranks()[0]
