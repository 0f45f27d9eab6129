"""FA-CCAP / VT-CCAP allocation (eqs. 10-11) against independent LP and QP references."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).parent))
from allocator_reference import (  # noqa: E402
    attainable_scale,
    least_squares_error,
    least_squares_solution,
    preferred_solution,
)
from random_modules import random_module  # noqa: E402

from modular_vtol_allocator.allocation.allocator import (  # noqa: E402
    EXACT_TOLERANCE,
    AllocationMode,
    AllocationStatus,
    Allocator,
)
from modular_vtol_allocator.allocation.priorities import ALLOCATED_COMPONENTS  # noqa: E402
from modular_vtol_model import load_vehicle  # noqa: E402
from modular_vtol_model.errors import ModelError  # noqa: E402
from modular_vtol_model.model.module import ModuleParams  # noqa: E402
from modular_vtol_model.model.vehicle import Payload, Vehicle  # noqa: E402

#: Targets closer than this (relative) to the boundary of the attainable set may be
#: classified either way (the allocator's 1e-6 wrench tolerance).
BOUNDARY_BAND = 1e-5

#: Objective of our stage-2 answer vs quadprog's (relative): both solve to ~1e-9.
OBJECTIVE_TOLERANCE = 1e-6


PROTOTYPE = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.204, k_lift_yaw=0.082)


def _input_weights(vehicle: Vehicle) -> np.ndarray:
    """Default W_u per unit of w: 1 / half-width of Omega_w (allocator's default)."""
    lower, upper = vehicle.wrench_box()
    return 2.0 / (upper - lower)


@st.composite
def vehicles(draw: st.DrawFn) -> Vehicle:
    """Random formations of 1-6 prototype-like modules, some with a payload."""
    n = draw(st.integers(1, 6))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    module = random_module(rng)
    psi = rng.uniform(-np.pi, np.pi, n)
    r = rng.uniform(0.0, 1.2, n)
    h = rng.uniform(-0.8, 0.8, n)
    payload = None
    if rng.uniform() < 0.3:
        payload = Payload(mass=float(rng.uniform(0.1, 1.0)), position=rng.uniform(-0.2, 0.2, 3))
    return Vehicle.from_formation(module, psi=psi, r=r, h=h, payload=payload, name=f'random{seed}')


def _targets(vehicle: Vehicle, rows: tuple[int, ...], rng: np.random.Generator, count: int) -> np.ndarray:
    """Wrenches around hover: mostly in the range of B (scaled 0-1.5 x a unit-ish step),
    some fully random (unattainable for rank-deficient B)."""
    b = vehicle.fa_matrix[list(rows)]
    centre = vehicle.fa_matrix @ vehicle.hover_module_wrench()
    lower, upper = vehicle.wrench_box()
    half = (upper - lower) / 2
    targets = np.tile(centre, (count, 1))
    for k in range(count):
        if k % 5 == 4:
            step = rng.normal(size=6) * np.array([1.0, 1.0, 3.0, 0.5, 0.5, 0.3]) * rng.uniform(0.0, 2.0)
            targets[k] += step
        else:
            step = b @ (half * rng.uniform(-1.0, 1.0, half.shape) * rng.uniform(0.0, 1.5))
            targets[k, list(rows)] += step
    return targets


@pytest.mark.parametrize('mode', list(AllocationMode))
@settings(max_examples=50, deadline=None, database=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(vehicle=vehicles(), seed=st.integers(0, 2**32 - 1))
def test_random_wrenches_match_references(mode: AllocationMode, vehicle: Vehicle, seed: int) -> None:
    """Box always holds; exact iff the LP says attainable; exact answers are the
    reference QP's optimum; saturated top levels match lsq_linear (2 x 50 x 100 wrenches)."""
    rng = np.random.default_rng(seed)
    alloc = Allocator(vehicle, mode)
    rows = ALLOCATED_COMPONENTS[mode]
    b = vehicle.fa_matrix[list(rows)]
    lower, upper = vehicle.wrench_box()
    hover = vehicle.hover_module_wrench()
    weights = _input_weights(vehicle)
    top = [rows.index(c) for c in alloc.levels[0]]
    for target in _targets(vehicle, rows, rng, 100):
        res = alloc.allocate(target)
        w = res.module_wrenches
        assert np.all(w >= lower) and np.all(w <= upper)
        np.testing.assert_allclose(res.achieved_wrench, vehicle.fa_matrix @ w, atol=1e-12)
        np.testing.assert_allclose(
            res.commands.reshape(-1) * np.tile(np.diag(vehicle.module.gain(vehicle.hover_thrust)), vehicle.n_modules), w
        )
        t = target[list(rows)]
        assert res.residual == pytest.approx(np.linalg.norm(t - b @ w), abs=1e-12)
        scale = attainable_scale(b, lower, upper, b @ hover, t)
        if scale >= 1 + BOUNDARY_BAND:
            assert res.status == AllocationStatus.EXACT, (scale, res.residual)
        elif scale <= 1 - BOUNDARY_BAND:
            # out_of_range: B (rank-deficient here) cannot make the target at all.
            assert res.status in (AllocationStatus.SATURATED, AllocationStatus.OUT_OF_RANGE), (scale, res.residual)
        if res.status == AllocationStatus.EXACT:
            assert res.residual <= EXACT_TOLERANCE
            reference = preferred_solution(b, t, lower, upper, weights, hover)
            ours = float(np.sum((weights * (w - hover)) ** 2))
            best = float(np.sum((weights * (reference - hover)) ** 2))
            assert ours == pytest.approx(best, rel=OBJECTIVE_TOLERANCE, abs=1e-9)
        else:
            assert res.residual > EXACT_TOLERANCE
            top_error = float(np.linalg.norm(b[top] @ w - t[top]))
            best = least_squares_solution(b[top], t[top], lower, upper)
            # The top level is met exactly as well as the box allows (lsq_linear's optimum).
            best_top = float(np.linalg.norm(b[top] @ best - t[top]))
            assert top_error == pytest.approx(best_top, abs=EXACT_TOLERANCE)


@pytest.mark.parametrize('mode', list(AllocationMode))
@pytest.mark.parametrize('name', ['single', 'stacked2', 'planar2', 'planar3'])
def test_hover_is_exact_at_hover_commands(vehicles_dir: Path, name: str, mode: AllocationMode) -> None:
    vehicle = load_vehicle(vehicles_dir / f'{name}.yaml')
    alloc = Allocator(vehicle, mode)
    res = alloc.allocate(vehicle.hover_wrench())
    assert res.status == 'exact'
    assert res.method == 'pseudo_inverse'
    np.testing.assert_allclose(res.commands, alloc.hover_commands(), atol=1e-9)
    np.testing.assert_allclose(res.achieved_wrench, vehicle.hover_wrench(), atol=1e-9)


def test_torque_kept_exactly_when_force_is_unattainable(vehicles_dir: Path) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    alloc = Allocator(vehicle, 'fa')
    target = vehicle.hover_wrench() + np.array([40.0, -25.0, 0.0, 0.3, -0.2, 0.05])
    res = alloc.allocate(target)
    assert res.status == 'saturated'
    np.testing.assert_allclose(res.achieved_wrench[3:], target[3:], atol=EXACT_TOLERANCE)
    assert np.linalg.norm(res.achieved_wrench[:2] - target[:2]) > 1.0


@pytest.mark.parametrize('mode', list(AllocationMode))
def test_torque_before_thrust(vehicles_dir: Path, mode: AllocationMode) -> None:
    """Thrust far beyond N (T_hov + T_bar) while a small torque stays attainable."""
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    alloc = Allocator(vehicle, mode)
    target = vehicle.hover_wrench() + np.array([0.0, 0.0, -30.0, 0.2, 0.1, -0.05])
    res = alloc.allocate(target)
    assert res.status == 'saturated'
    np.testing.assert_allclose(res.achieved_wrench[3:], target[3:], atol=EXACT_TOLERANCE)
    # as much thrust as the torque leaves: within a tenth of the limit
    max_thrust = vehicle.n_modules * (vehicle.hover_thrust + vehicle.module.thrust_range)
    assert -res.achieved_wrench[2] == pytest.approx(max_thrust, rel=0.02)


def test_single_level_is_weighted_least_squares(vehicles_dir: Path) -> None:
    """One level with all components (QCAT's Wv): the error is lsq_linear's weighted optimum."""
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    weights = np.array([1.0, 1.0, 0.5, 4.0, 4.0, 2.0])
    alloc = Allocator(vehicle, 'fa', priorities=[['fx', 'fy', 'fz', 'tx', 'ty', 'tz']], wrench_weights=weights)
    lower, upper = vehicle.wrench_box()
    target = vehicle.hover_wrench() + np.array([20.0, 5.0, -6.0, 2.0, -1.0, 0.4])
    res = alloc.allocate(target)
    assert res.status == 'saturated'
    ours = np.linalg.norm(weights * (res.achieved_wrench - target))
    best = least_squares_error(weights[:, None] * vehicle.fa_matrix, weights * target, lower, upper)
    assert ours == pytest.approx(best, rel=1e-3)


def test_preferred_input_is_kept_when_free(vehicles_dir: Path) -> None:
    """With a non-hover preferred input, the answer to a hover target is the closest exact one."""
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    preferred = np.tile([vehicle.hover_thrust, 0.1, -0.1, 0.05], (3, 1))
    alloc = Allocator(vehicle, 'fa', preferred=preferred)
    lower, upper = vehicle.wrench_box()
    res = alloc.allocate(vehicle.hover_wrench())
    gain = np.tile(np.diag(vehicle.module.gain(vehicle.hover_thrust)), 3)
    reference = preferred_solution(
        vehicle.fa_matrix, vehicle.hover_wrench(), lower, upper, _input_weights(vehicle), preferred.reshape(-1) * gain
    )
    np.testing.assert_allclose(res.module_wrenches, reference, atol=1e-7)


def _hexagon() -> Vehicle:
    psi = np.arange(6) * np.pi / 3
    return Vehicle.from_formation(PROTOTYPE, psi=psi, r=[0.7] * 6, h=[0.0] * 6, name='hexagon')


def test_failed_module_holds_and_the_rest_compensate() -> None:
    vehicle = _hexagon()
    alloc = Allocator(vehicle, 'fa')
    target = vehicle.hover_wrench() + np.array([0.3, -0.2, 0.0, 0.1, 0.05, -0.02])
    before = alloc.allocate(target)
    held = np.array([[vehicle.hover_thrust - 0.5, 0.1, 0.0, -0.1]])
    alloc.set_failed_modules([2], commands=held)
    after = alloc.allocate(target)
    np.testing.assert_array_equal(after.commands[2], held[0])
    assert after.status == 'exact'
    np.testing.assert_allclose(after.achieved_wrench, target, atol=EXACT_TOLERANCE)
    assert not np.allclose(after.commands[[0, 1, 3, 4, 5]], before.commands[[0, 1, 3, 4, 5]], atol=1e-6)
    assert alloc.failed_modules == (2,)
    assert alloc.fixed_mask()[2].all() and alloc.fixed_mask().sum() == 4


def test_failed_module_held_at_last_command_and_unattainable_reported() -> None:
    vehicle = _hexagon()
    alloc = Allocator(vehicle, 'fa')
    alloc.allocate(vehicle.hover_wrench() + np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0]))
    last = alloc.last_commands()[0].copy()
    alloc.set_failed_modules([0, 3])
    demanding = vehicle.hover_wrench() + np.array([0.0, 0.0, -4.0 * 1.2 - 2.0, 0.0, 0.0, 0.0])
    res = alloc.allocate(demanding)
    np.testing.assert_array_equal(res.commands[0], last)
    assert res.status == 'saturated'
    lower, upper = vehicle.wrench_box()
    free = ~alloc.fixed_mask().reshape(-1)
    assert np.all(res.module_wrenches[free] >= lower[free]) and np.all(res.module_wrenches[free] <= upper[free])
    alloc.clear_failures()
    assert alloc.allocate(vehicle.hover_wrench()).status == 'exact'


def test_stuck_vane_is_fixed_and_compensated(vehicles_dir: Path) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    alloc = Allocator(vehicle, 'fa')
    alloc.set_stuck_actuator(1, 'vane_x', 0.2)
    res = alloc.allocate(vehicle.hover_wrench())
    assert res.commands[1, 1] == 0.2
    assert res.status == 'exact'
    np.testing.assert_allclose(res.achieved_wrench, vehicle.hover_wrench(), atol=EXACT_TOLERANCE)
    assert alloc.stuck_actuators == {(1, 1): 0.2}


def test_rate_limits_bound_the_step_and_converge(vehicles_dir: Path) -> None:
    from modular_vtol_allocator.allocation.rate_limits import RateLimits

    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    limits = RateLimits(thrust=5.0, vane=1.0)
    alloc = Allocator(vehicle, 'fa', rate_limits=limits)
    target = vehicle.hover_wrench() + np.array([0.5, 0.0, -2.0, 0.1, 0.0, 0.05])
    previous = alloc.hover_commands()
    dt = 0.01
    statuses = []
    for _ in range(100):
        res = alloc.allocate(target, dt=dt)
        step = np.abs(res.commands - previous)
        assert np.all(step[:, 0] <= 5.0 * dt + 1e-9) and np.all(step[:, 1:] <= 1.0 * dt + 1e-9)
        previous = res.commands
        statuses.append(res.status)
    assert statuses[0] == 'saturated' and statuses[-1] == 'exact'
    np.testing.assert_allclose(res.achieved_wrench, target, atol=EXACT_TOLERANCE)


@pytest.mark.parametrize(
    ('kwargs', 'match'),
    [
        ({'mode': 'xy'}, "mode must be 'fa' or 'vt'"),
        ({'priorities': [['tx', 'ty', 'tz'], ['fx', 'fy']]}, 'miss fz'),
        ({'priorities': [['tx', 'ty', 'tz', 'fx'], ['fx', 'fy', 'fz']]}, 'fx appears in two'),
        ({'mode': 'vt', 'priorities': [['tx', 'ty', 'tz', 'fx', 'fz']]}, 'does not assign fx'),
        ({'priorities': [['tx', 'ty', 'tz', 'f'], ['fx', 'fy', 'fz']]}, 'unknown wrench component'),
        ({'wrench_weights': [1, 1, 1, 1, 1, 0]}, 'wrench_weights must be finite and > 0'),
        ({'input_weights': [1, 1, 1]}, r'input_weights must have shape \(4,\)'),
        ({'preferred': [np.nan, 0, 0, 0]}, 'preferred must be finite'),
    ],
)
def test_bad_arguments_raise(vehicles_dir: Path, kwargs: dict, match: str) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    with pytest.raises(ModelError, match=match):
        Allocator(vehicle, **kwargs)


def test_bad_inputs_raise(vehicles_dir: Path) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    alloc = Allocator(vehicle)
    with pytest.raises(ModelError, match='wrench must be 6 finite numbers'):
        alloc.allocate([0.0, 0.0, np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(ModelError, match='wrench must be 6 finite numbers'):
        alloc.allocate([0.0, 0.0, 1.0])
    with pytest.raises(ModelError, match='dt must be a finite number > 0'):
        alloc.allocate(vehicle.hover_wrench(), dt=-1.0)
    with pytest.raises(ModelError, match='module index 5 out of range'):
        alloc.set_failed_modules([5])
    with pytest.raises(ModelError, match='unknown actuator'):
        alloc.set_stuck_actuator(0, 'flap')
    with pytest.raises(ModelError, match='nothing left to allocate'):
        alloc.set_failed_modules([0, 1, 2])


def test_vt_mode_ignores_lateral_force(vehicles_dir: Path) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar2.yaml')  # rank B_FA = 5: fa cannot do all
    alloc = Allocator(vehicle, 'vt')
    target = vehicle.hover_wrench() + np.array([100.0, -100.0, -0.5, 0.1, 0.1, 0.0])
    res = alloc.allocate(target)
    assert res.status == 'exact'
    np.testing.assert_allclose(res.achieved_wrench[2:], target[2:], atol=EXACT_TOLERANCE)
    assert res.as_dict()['status'] == 'exact'


def test_one_svd_gives_numpys_pseudo_inverse_and_rank_to_the_bit():
    """The fast path's set-up: pinv and rank from one SVD equal numpy's two calls exactly."""
    from modular_vtol_allocator.allocation.allocator import _pseudo_inverse_and_rank
    from modular_vtol_model.model.effectiveness import RANK_RELATIVE_TOLERANCE

    rng = np.random.default_rng(7)
    for k in range(300):
        matrix = rng.normal(size=(int(rng.integers(3, 7)), int(rng.integers(6, 40))))
        if k % 3 == 0:
            matrix[-1] = 2.0 * matrix[0]  # rank-deficient, as a vane-only mode or a failure makes it
        inverse, rank = _pseudo_inverse_and_rank(matrix)
        assert np.array_equal(inverse, np.linalg.pinv(matrix, rcond=RANK_RELATIVE_TOLERANCE))
        assert rank == np.linalg.matrix_rank(matrix)
