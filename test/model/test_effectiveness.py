"""Effectiveness matrices (eqs. 7-8) and the rank results of Propositions 1-2."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from modular_vtol_model.model.effectiveness import (
    FORCE_MAP,
    fa_matrix,
    fa_matrix_at,
    matrix_rank,
    torque_map,
    torque_map_at,
    vt_matrix_from_fa,
    yaw_rotation,
)
from modular_vtol_model.model.generate import PROTOTYPE_MODULE
from modular_vtol_model.model.vehicle import Payload, Vehicle

D = 0.1
TWO_THIRDS_PI = 2 * np.pi / 3


def ranks(psi, r, h, d=D):
    b = fa_matrix(psi, r, h, d)
    return matrix_rank(b), matrix_rank(vt_matrix_from_fa(b))


# The table of docs/model.md, row by row: (psi, r, h, rank_fa or None, rank_vt or None).
RANK_TABLE = {
    'single': ([0.0], [0.0], [0.0], 4, 4),
    'stacked pair': ([0.0, 0.0], [0.0, 0.0], [0.7, -0.7], 6, 4),
    'planar pair': ([0.0, np.pi], [0.7, 0.7], [0.0, 0.0], 5, 4),
    'planar triangle': ([0.0, -TWO_THIRDS_PI, TWO_THIRDS_PI], [0.7] * 3, [0.0] * 3, 6, 4),
    'planar pair, h = d': ([0.0, np.pi], [0.7, 0.7], [D, D], None, 3),
    'planar triangle, h = d': ([0.0, -TWO_THIRDS_PI, TWO_THIRDS_PI], [0.7] * 3, [D] * 3, 6, None),
    'single, h = d': ([0.0], [0.0], [D], None, 2),
}


@pytest.mark.parametrize('case', sorted(RANK_TABLE))
def test_rank_table_of_propositions_1_and_2(case):
    psi, r, h, expected_fa, expected_vt = RANK_TABLE[case]
    rank_fa, rank_vt = ranks(psi, r, h)
    if expected_fa is not None:
        assert rank_fa == expected_fa
    if expected_vt is not None:
        assert rank_vt == expected_vt


def test_torque_map_is_the_restored_form():
    r, h, d = 0.7, 0.3, 0.1
    expected = np.array([[0, 0, h - d, 0], [-r, d - h, 0, 0], [0, 0, -r, 1]])
    np.testing.assert_array_equal(torque_map(r, h, d), expected)
    np.testing.assert_array_equal(FORCE_MAP, [[0, 1, 0, 0], [0, 0, 1, 0], [-1, 0, 0, 0]])


def test_fa_matrix_blocks_are_rotated_g_matrices():
    psi = [0.3, -1.2]
    b = fa_matrix(psi, [0.5, 0.9], [0.2, -0.4], D)
    np.testing.assert_allclose(b[:3, 4:8], yaw_rotation(-1.2) @ FORCE_MAP)
    np.testing.assert_allclose(b[3:, 0:4], yaw_rotation(0.3) @ torque_map(0.5, 0.2, D))


# ----- property tests over random formations -------------------------------------------------
coordinate = st.floats(-2.0, 2.0, allow_nan=False)
angle = st.floats(-np.pi, np.pi, allow_nan=False)
size = st.floats(0.05, 5.0, allow_nan=False)


@st.composite
def centred_formations(draw, min_modules=1, max_modules=6):
    """Module positions with centroid at the origin (Assumption 1) and random yaws."""
    n = draw(st.integers(min_modules, max_modules))
    points = np.array([[draw(coordinate) for _ in range(3)] for _ in range(n)])
    points -= points.mean(axis=0)
    yaws = np.array([draw(angle) for _ in range(n)])
    return points, yaws


def well_separated(points, minimum=1e-3):
    if len(points) < 2:
        return True
    dist = np.linalg.norm(points[:, None] - points[None], axis=2)
    return dist[np.triu_indices(len(points), 1)].min() > minimum


@settings(max_examples=150, deadline=None)
@given(centred_formations())
def test_assumption1_implies_vectored_thrust(formation):
    points, yaws = formation
    assume(well_separated(points))
    vehicle = Vehicle(PROTOTYPE_MODULE, points, yaws)
    assert vehicle.assumption1()
    assert vehicle.ranks()[1] == 4


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(angle, size), min_size=1, max_size=2), st.floats(0.01, 0.5))
def test_all_h_equal_d_loses_vectored_thrust_for_up_to_two_modules(modules, d):
    psi = [m[0] for m in modules]
    r = [m[1] for m in modules]
    assert ranks(psi, r, [d] * len(modules), d)[1] < 4


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(angle, size), min_size=3, max_size=6), st.floats(0.01, 0.5), st.booleans())
def test_all_h_equal_d_keeps_vectored_thrust_only_off_a_line(modules, d, collinear):
    """With every h_i = d the vanes give no roll/pitch torque; thrust differences still do,
    unless the modules stand on one vertical plane. So rank B_VT < 4 exactly when the
    horizontal module positions are collinear (always for N <= 2). The planar triangle
    at h = d has rank B_VT = 4: the 'if' half of the proof of Proposition 1 is too strong."""
    psi = np.array([m[0] for m in modules])
    r = np.array([m[1] for m in modules])
    if collinear:
        psi = np.where(np.arange(psi.size) % 2 == 0, psi[0], psi[0] + np.pi)
    xy = -r[:, None] * np.stack([np.cos(psi), np.sin(psi)], axis=1)
    spread = np.linalg.svd(xy - xy.mean(axis=0), compute_uv=False)[-1]
    assume(collinear or spread >= 1e-3)  # nearly collinear by chance: neither case cleanly
    assert (ranks(psi, r, [d] * psi.size, d)[1] < 4) == collinear


@settings(max_examples=150, deadline=None)
@given(angle, size, st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi))
def test_planar_pair_under_assumption1_is_not_fully_actuated(psi1, radius, yaw1, yaw2):
    # Two modules at +/- p in a horizontal plane through the centroid, any vane yaw.
    p = -yaw_rotation(psi1) @ np.array([radius, 0.0, 0.0])
    vehicle = Vehicle(PROTOTYPE_MODULE, np.stack([p, -p]), np.array([yaw1, yaw2]))
    assert vehicle.assumption1()
    assert vehicle.ranks()[0] <= 5


@settings(max_examples=150, deadline=None)
@given(size, angle)
def test_stacked_pair_and_triangle_are_fully_actuated_for_any_size(length, psi1):
    assert ranks([psi1, psi1], [0.0, 0.0], [length, -length])[0] == 6
    triangle = [psi1, psi1 - TWO_THIRDS_PI, psi1 + TWO_THIRDS_PI]
    assert ranks(triangle, [length] * 3, [0.0] * 3)[0] == 6


# ----- B_FA against an independent resultant --------------------------------------------------
def resultant_from_module_forces(vehicle, w_bar):
    """Sum of forces and of r x F: thrust at each module's centre of mass, vane forces at its
    centre of pressure d below, yaw torque as a pure couple; body FRD about the centre of mass."""
    force = np.zeros(3)
    torque = np.zeros(3)
    d = vehicle.module.cop_offset
    for i, (position, yaw) in enumerate(zip(vehicle.positions_about_com, vehicle.yaws, strict=False)):
        thrust, fx, fy, tau_z = w_bar[4 * i : 4 * i + 4]
        c, s = np.cos(yaw), np.sin(yaw)
        x_axis, y_axis, z_axis = np.array([c, s, 0.0]), np.array([-s, c, 0.0]), np.array([0.0, 0.0, 1.0])
        thrust_force = -thrust * z_axis
        vane_force = fx * x_axis + fy * y_axis
        pressure_centre = position + d * z_axis
        force += thrust_force + vane_force
        torque += np.cross(position, thrust_force) + np.cross(pressure_centre, vane_force) + tau_z * z_axis
    return np.concatenate([force, torque])


@settings(max_examples=100, deadline=None)
@given(
    centred_formations(),
    st.floats(0.0, 5.0),
    st.tuples(coordinate, coordinate, coordinate),
    st.integers(0, 2**31 - 1),
)
def test_fa_matrix_equals_sum_of_module_forces_and_moments(formation, payload_mass, payload_position, seed):
    points, yaws = formation
    assume(well_separated(points))
    payload = Payload(payload_mass, np.array(payload_position)) if payload_mass > 0 else None
    vehicle = Vehicle(PROTOTYPE_MODULE, points, yaws, payload=payload)
    w_bar = np.random.default_rng(seed).normal(size=4 * vehicle.n_modules)
    np.testing.assert_allclose(vehicle.fa_matrix @ w_bar, resultant_from_module_forces(vehicle, w_bar), atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 8), size, angle)
def test_vehicle_matrix_from_positions_equals_definition1_matrix(n, radius, psi1):
    psi = psi1 + 2 * np.pi * np.arange(n) / n
    r = np.full(n, radius if n > 1 else 0.0)
    h = np.zeros(n)
    vehicle = Vehicle.from_formation(PROTOTYPE_MODULE, psi, r, h)
    np.testing.assert_allclose(vehicle.fa_matrix, fa_matrix(psi, r, h, PROTOTYPE_MODULE.cop_offset), atol=1e-12)


def test_b_fa_at_any_positions_is_each_modules_block() -> None:
    """Block i of B_FA is [R_i G_f; R_i G_tau(R_i^T p_i)] (torque_map_at), for modules
    anywhere about the centre of mass (an off-axis payload moves it off Definition 1)."""
    rng = np.random.default_rng(3)
    for n in (1, 2, 5, 17):
        positions, yaws, d = rng.normal(size=(n, 3)), rng.uniform(-7.0, 7.0, n), float(rng.normal())
        blocks = []
        for p, yaw in zip(positions, yaws, strict=True):
            rotation = yaw_rotation(yaw)
            blocks.append(np.vstack([rotation @ FORCE_MAP, rotation @ torque_map_at(rotation.T @ p, d)]))
        np.testing.assert_allclose(fa_matrix_at(positions, yaws, d), np.hstack(blocks), rtol=0.0, atol=1e-14)
