"""Vehicle: payload, centre of mass, recomputed Definition 1, inertia, assumptions, T_hov."""

from __future__ import annotations

import numpy as np
import pytest

from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring, stack
from modular_vtol_model.model.module import ModuleParams
from modular_vtol_model.model.vehicle import Payload, Vehicle

M = PROTOTYPE_MODULE


def test_payload_below_lowers_centre_of_mass_and_raises_every_h():
    vehicle = ring(M, 3, 0.7)
    payload = Payload(mass=2.0, position=np.array([0.0, 0.0, 0.3]))  # 0.3 m below (FRD)
    loaded = vehicle.with_payload(payload)
    shift = 2.0 * 0.3 / (3 * 1.5 + 2.0)
    assert loaded.center_of_mass[2] == pytest.approx(shift)
    np.testing.assert_allclose(loaded.formation.h, vehicle.formation.h + shift, atol=1e-12)
    np.testing.assert_allclose(loaded.formation.r, vehicle.formation.r, atol=1e-12)
    assert not loaded.assumption1() and loaded.assumption2()


def test_hover_thrust_is_total_weight_over_n():
    vehicle = stack(M, 2, 1.4).with_payload(Payload(mass=1.0))
    assert vehicle.total_mass == pytest.approx(4.0)
    assert vehicle.hover_thrust == pytest.approx(4.0 * vehicle.gravity / 2)
    lower, upper = vehicle.wrench_box()
    t_hov = vehicle.hover_thrust
    np.testing.assert_allclose(
        lower[:4], [t_hov - 1.2, -0.204 * t_hov * 0.4, -0.204 * t_hov * 0.4, -0.082 * t_hov * 0.4]
    )
    np.testing.assert_allclose(upper[4:], -lower[4:] + [2 * t_hov, 0, 0, 0])


def test_off_axis_payload_breaks_both_assumptions_and_is_still_modelled():
    vehicle = ring(M, 3, 0.7).with_payload(Payload(mass=1.0, position=np.array([0.4, 0.0, 0.0])))
    assert not vehicle.assumption1() and not vehicle.assumption2()
    com_x = 0.4 / 5.5
    assert vehicle.center_of_mass[0] == pytest.approx(com_x)
    # r_i recomputed about the new centre of mass: module 0 sits at x = -0.7.
    assert vehicle.formation.r[0] == pytest.approx(0.7 + com_x)
    # The module no longer points at the formation axis: non-zero vane offsets for modules 1, 2.
    assert abs(vehicle.formation.vane_offset[1]) > 1e-3
    assert vehicle.ranks() == (6, 4)


def test_stack_inertia_by_parallel_axis():
    module = ModuleParams(1.5, 1.2, 0.4, 0.204, 0.082, inertia=np.diag([0.03, 0.04, 0.02]))
    vehicle = stack(module, 2, 1.4)
    np.testing.assert_allclose(
        vehicle.inertia, np.diag([2 * (0.03 + 1.5 * 0.49), 2 * (0.04 + 1.5 * 0.49), 2 * 0.02]), atol=1e-12
    )


def test_payload_inertia_adds_point_mass_about_new_centre():
    vehicle = Vehicle(M, np.zeros((1, 3)), np.zeros(1), payload=Payload(1.5, np.array([0.0, 0.0, 0.2])))
    # Two equal masses 0.2 m apart: each 0.1 m from the centre of mass.
    expected_x = 0.03 + 2 * 1.5 * 0.1**2
    assert vehicle.inertia[0, 0] == pytest.approx(expected_x)
    assert vehicle.inertia[2, 2] == pytest.approx(0.02)


def test_single_module_with_payload_at_d_above_loses_vectored_thrust():
    # h = d needs the centre of mass d below the module: a payload below it (Prop. 2, N = 1).
    d = M.cop_offset
    payload_mass = 1.5
    vehicle = Vehicle(M, np.zeros((1, 3)), np.zeros(1), payload=Payload(payload_mass, np.array([0.0, 0.0, 2 * d])))
    assert vehicle.formation.h[0] == pytest.approx(d)
    assert vehicle.ranks()[1] == 2


def test_definition1_round_trip():
    triangle = Vehicle.from_formation(M, [0.0, -2 * np.pi / 3, 2 * np.pi / 3], [0.7] * 3, [0.0] * 3)
    np.testing.assert_allclose(triangle.formation.r, 0.7, atol=1e-12)
    np.testing.assert_allclose(triangle.formation.psi, [0.0, -2 * np.pi / 3, 2 * np.pi / 3], atol=1e-12)
    np.testing.assert_allclose(triangle.formation.vane_offset, 0.0, atol=1e-12)


def test_uncentred_definition1_is_recomputed_about_the_centre_of_mass():
    # Without payload the centre of mass is the module centroid: Assumption 1 always holds,
    # and r_i, h_i are taken about it whatever the file's origin.
    vehicle = Vehicle.from_formation(M, [0.0, np.pi], [0.7, 0.3], [0.2, 0.2])
    assert vehicle.assumption1()
    np.testing.assert_allclose(vehicle.formation.r, [0.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(vehicle.formation.h, [0.0, 0.0], atol=1e-12)


def test_coincident_modules_violate_constraint_5():
    with pytest.raises(ModelError, match=r'modules 0 and 1 coincide.*constraint \(5\)'):
        Vehicle(M, np.zeros((2, 3)), np.zeros(2))


def test_generators_reject_bad_sizes():
    with pytest.raises(ModelError, match=r'radius in \(0, 100\] m'):
        ring(M, 3, 0.0)
    with pytest.raises(ModelError, match=r'radius in \(0, 100\] m'):
        ring(M, 3, 100.5)
    with pytest.raises(ModelError, match='1 to 1000 modules, got 0'):
        stack(M, 0, 1.0)
    with pytest.raises(ModelError, match='1 to 1000 modules, got 1001'):
        ring(M, 1001, 64.0)
    with pytest.raises(ModelError, match='ends within 100 m'):
        stack(M, 3, 100.5)


@pytest.mark.parametrize('n', [2, 3, 8, 64, 65, 200])
def test_closest_pair_is_the_nearest_pair_on_either_side_of_the_direct_limit(n):
    """Both methods (direct up to DIRECT_PAIR_LIMIT, k-d tree beyond) against every pair by math.dist."""
    import itertools
    import math

    from modular_vtol_model.model.vehicle import closest_pair

    positions = np.random.default_rng(n).uniform(-3.0, 3.0, (n, 3))
    nearest = min(math.dist(positions[a], positions[b]) for a, b in itertools.combinations(range(n), 2))
    i, j, distance = closest_pair(positions)
    assert i < j
    assert distance == pytest.approx(nearest, rel=1e-12)
    assert math.dist(positions[i], positions[j]) == pytest.approx(nearest, rel=1e-12)
