"""Hover feasibility (eqs. 21-24), disturbance and payload limits, against independent LPs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import linprog

from modular_vtol_model import Payload, load_vehicle
from modular_vtol_model.analysis.hover import (
    PAYLOAD_RESOLUTION,
    force_set,
    force_slice_contains,
    force_slice_support,
    hover_feasibility,
    hover_feasible,
    max_balanced_payload,
    max_disturbance_force,
    torque_set,
    wrench_set,
)
from modular_vtol_model.errors import ModelError

PRESETS = ('single', 'stacked2', 'planar2', 'planar3')


def jointly_attainable(vehicle, force, torque) -> bool:
    """Brute force: is there w_bar in the box with B_FA w_bar = [force; torque]? (an LP)"""
    lower, upper = vehicle.wrench_box()
    result = linprog(
        np.zeros(lower.size),
        A_eq=vehicle.fa_matrix,
        b_eq=np.concatenate([force, torque]),
        bounds=list(zip(lower, upper, strict=False)),
        method='highs',
    )
    return result.status == 0


def test_eq22_accepts_a_pair_that_is_not_jointly_attainable(vehicles_dir) -> None:
    """Stacked pair (rank B_FA = 6): a vertex of Phi_f with a vertex of Phi_tau passes
    eq. (22) but cannot be produced together; the exact test says so."""
    vehicle = load_vehicle(vehicles_dir / 'stacked2.yaml')
    forces, torques = force_set(vehicle), torque_set(vehicle)
    assert vehicle.ranks()[0] == 6
    rejected = 0
    for f, tau in itertools.product(forces.faces3d().vertices, torques.faces3d().vertices):
        assert forces.contains(f) and torques.contains(tau)  # eq. (22) holds
        joint = jointly_attainable(vehicle, f, tau)
        assert wrench_set(vehicle).contains(np.concatenate([f, tau])) == joint
        assert force_slice_contains(vehicle, tau, f) == joint  # eq. (23)
        rejected += not joint
    assert rejected > 0


def test_hover_report_flags_eq22_as_only_necessary(vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / 'stacked2.yaml')
    report = hover_feasibility(vehicle, disturbance_force=[2.2, 0.0, 0.0])
    assert report.force_in_set and report.torque_in_set and report.necessary_condition
    assert not report.feasible
    assert report.wrench_margin < 0 and report.force_margin > 0
    wrench = vehicle.hover_wrench([2.2, 0.0, 0.0])
    assert not jointly_attainable(vehicle, wrench[:3], wrench[3:])


@pytest.mark.parametrize('name', PRESETS)
def test_hover_feasibility_agrees_with_lp_under_random_disturbances(name: str, vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / f'{name}.yaml')
    rng = np.random.default_rng(3)
    answers = []
    for _ in range(60):
        f_d, tau_d = rng.normal(scale=1.0, size=3), rng.normal(scale=0.3, size=3)
        if rng.random() < 0.3:  # the reachable subspace of under-actuated vehicles
            f_d[:2] = 0.0
            tau_d[:] = 0.0
        wrench = vehicle.hover_wrench(f_d, tau_d)
        expected = jointly_attainable(vehicle, wrench[:3], wrench[3:])
        report = hover_feasibility(vehicle, f_d, tau_d)
        assert report.feasible == expected == hover_feasible(vehicle, f_d, tau_d)
        if report.feasible:
            assert report.necessary_condition
        answers.append(expected)
    assert any(answers) and not all(answers)


@pytest.mark.parametrize('name', PRESETS)
def test_undisturbed_hover_margins(name: str, vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / f'{name}.yaml')
    report = hover_feasibility(vehicle)
    assert report.feasible
    # vertical force margin is limited by sum |T - T_hov| <= N T_bar
    assert report.force_margin <= vehicle.n_modules * vehicle.module.thrust_range + 1e-12
    assert report.wrench_dimension == vehicle.ranks()[0]
    if report.wrench_dimension < 6:
        assert report.wrench_margin == 0.0 and report.wrench_margin_relative > 0
    else:
        assert report.wrench_margin == pytest.approx(report.wrench_margin_relative) and report.wrench_margin > 0


@pytest.mark.parametrize('name', PRESETS)
@pytest.mark.parametrize('direction', [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, -2, 0.5)])
def test_max_disturbance_force_is_the_feasibility_boundary(name: str, direction, vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / f'{name}.yaml')
    u = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    s = max_disturbance_force(vehicle, direction)
    assert s is not None and s >= 0
    assert hover_feasible(vehicle, (s * (1 - 1e-6) - 1e-9) * u) or s == 0
    assert not hover_feasible(vehicle, (s * (1 + 1e-5) + 1e-6) * u)


def test_single_module_cannot_resist_a_lateral_force(vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / 'single.yaml')
    assert max_disturbance_force(vehicle, [1, 0, 0]) == pytest.approx(0.0, abs=1e-9)
    assert max_disturbance_force(vehicle, [0, 0, 1]) == pytest.approx(vehicle.module.thrust_range)


def test_stacked_lateral_limit_is_the_torque_balanced_vane_force(vehicles_dir) -> None:
    """Vanes of the upper (h = 0.7) and lower (h = -0.7) module act on levers |h - d| = 0.6
    and 0.8: a pure force needs F_up = 4/3 F_low, so the limit is F_max (1 + 3/4)."""
    vehicle = load_vehicle(vehicles_dir / 'stacked2.yaml')
    vane_force = vehicle.module.k_lift * vehicle.hover_thrust * vehicle.module.vane_limit
    assert max_disturbance_force(vehicle, [1, 0, 0]) == pytest.approx(vane_force * 1.75, rel=1e-9)
    assert force_slice_support(vehicle, [0, 0, 0], [1, 0, 0]) == pytest.approx(vane_force * 1.75, rel=1e-9)


def test_force_slice_support_is_none_for_an_unattainable_torque(vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    assert force_slice_support(vehicle, [100.0, 0, 0], [1, 0, 0]) is None


def test_max_balanced_payload_brackets_the_first_loss_of_hover(vehicles_dir) -> None:
    """Stacked pair, payload 2 m above the centroid, 1.8 N lateral gust. As the payload
    grows the centre of mass climbs towards the upper module's vanes (h_1 -> d), which
    lose their lever, so a pure lateral force must come from the lower module alone;
    the vane authority grows with T_hov, so hover comes back for heavier payloads."""
    vehicle = load_vehicle(vehicles_dir / 'stacked2.yaml')
    f_d = [1.8, 0.0, 0.0]
    limit = max_balanced_payload(vehicle, offset_z=-2.0, disturbance_force=f_d)
    assert limit.mass is not None and 0.3 < limit.mass < 1.0
    position = vehicle.module_centroid + [0.0, 0.0, -2.0]
    step = 2 * PAYLOAD_RESOLUTION * limit.search_limit
    for mass in np.linspace(0.01, limit.mass, 5):
        assert hover_feasible(vehicle.with_payload(Payload(mass, position)), f_d)
    assert not hover_feasible(vehicle.with_payload(Payload(limit.mass + step, position)), f_d)
    assert hover_feasible(vehicle.with_payload(Payload(10.0, position)), f_d)  # not monotonic


def test_max_balanced_payload_is_unbounded_without_disturbance(vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar2.yaml')
    limit = max_balanced_payload(vehicle, search_limit=20.0)
    assert limit.mass is None and limit.search_limit == 20.0


def test_max_balanced_payload_is_zero_when_hover_is_already_infeasible(vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / 'single.yaml')
    assert max_balanced_payload(vehicle, disturbance_force=[0.5, 0, 0]).mass == 0.0


def test_bad_arguments_are_rejected(vehicles_dir) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    with pytest.raises(ModelError, match='direction must be non-zero'):
        max_disturbance_force(vehicle, [0, 0, 0])
    with pytest.raises(ModelError, match='disturbance force must be 3 finite numbers'):
        hover_feasibility(vehicle, [np.inf, 0, 0])
    with pytest.raises(ModelError, match='search limit must be > 0'):
        max_balanced_payload(vehicle, search_limit=-1.0)


def test_max_thrust_caps_the_box_and_bounds_the_balanced_payload(vehicles_dir):
    """With an absolute fan limit the payload's weight uses up thrust: hover holds up to
    N T_max / g - M (all fans at T_max), and the thrust range above T_hov shrinks."""
    from modular_vtol_model.analysis.hover import max_balanced_payload
    from modular_vtol_model.model.config import load_vehicle

    limited = load_vehicle(vehicles_dir / 'planar3_max_thrust.yaml')
    t_max = limited.module.max_thrust
    lower, upper = limited.module_input_box()
    assert upper[0] == pytest.approx(min(limited.hover_thrust + 1.2, t_max))
    expected = limited.n_modules * t_max / limited.gravity - limited.total_mass
    limit = max_balanced_payload(limited)
    assert limit.mass == pytest.approx(expected, abs=2e-3 * limit.search_limit)
    assert max_balanced_payload(load_vehicle(vehicles_dir / 'planar3.yaml')).mass is None
