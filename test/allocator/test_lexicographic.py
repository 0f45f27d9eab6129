"""The allocator against the exact prioritised (lexicographic) allocation, level by level.

For every priority level k the allocator's B_{L_k} w must equal the reference's r_k*
(the level's optimum with the earlier levels held), and w must equal the reference's
stage-2 answer w* (closest to the preferred input with every level at r_k*), on
attainable and saturated targets, for random formations of 1-16 modules and the vehicle
files, both modes, several priority orders, custom weights and preferred inputs, failed
modules, stuck actuators and rate limits. The reference is checked against lsq_linear
and preferred_solution where they apply.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from allocator_reference import (  # noqa: E402
    attainable_scale,
    least_squares_error,
    lexicographic_solution,
    preferred_solution,
)
from random_modules import random_module  # noqa: E402

from modular_vtol_allocator.allocation.allocator import Allocator  # noqa: E402
from modular_vtol_allocator.allocation.rate_limits import RateLimits  # noqa: E402
from modular_vtol_model import load_vehicle  # noqa: E402
from modular_vtol_model.model.module import ModuleParams  # noqa: E402
from modular_vtol_model.model.vehicle import Vehicle  # noqa: E402

VEHICLES = Path(__file__).resolve().parents[2] / 'config' / 'vehicles'

#: |B_{L_k} w - r_k*| and |w - w*| (N, N m; componentwise) the allocator must meet.
LEVEL_TOLERANCE = 1e-6
INPUT_TOLERANCE = 1e-6

#: Relative margin of the LP's attainability scale outside which the status must agree.
STATUS_MARGIN = 1e-6

#: The reference against its oracles (lsq_linear, preferred_solution).
REFERENCE_TOLERANCE = 1e-9

NAMES = ('fx', 'fy', 'fz', 'tx', 'ty', 'tz')
ASSIGNED = {'fa': (0, 1, 2, 3, 4, 5), 'vt': (2, 3, 4, 5)}
#: Default priority levels, written out here (not read from the allocator).
DEFAULT_LEVELS = {'fa': (('tx', 'ty', 'tz'), ('fx', 'fy'), ('fz',)), 'vt': (('tx', 'ty', 'tz'), ('fz',))}
PRIORITIES: dict[str, dict[str, list[list[str]] | None]] = {
    'default': {'fa': None, 'vt': None},
    'one_level': {'fa': [list(NAMES)], 'vt': [['fz', 'tx', 'ty', 'tz']]},
    'thrust_first': {'fa': [['fz'], ['tx', 'ty', 'tz'], ['fx', 'fy']], 'vt': [['fz'], ['tx', 'ty', 'tz']]},
    'split': {'fa': [['tz'], ['tx', 'ty'], ['fz'], ['fx', 'fy']], 'vt': [['tx', 'ty'], ['fz', 'tz']]},
}


@dataclass(frozen=True)
class Case:
    """One allocator set-up and a sequence of targets."""

    vehicle: str  # a file under config/vehicles or 'random<N>'
    mode: str
    priorities: str = 'default'
    weights: bool = False  # custom wrench_weights, input_weights, preferred
    failure: str = 'none'  # 'none', 'module' (one failed module), 'stuck' (one stuck input)
    rate_limits: bool = False
    targets: int = 8

    @property
    def id(self) -> str:
        extra = [p for p, on in (('weights', self.weights), ('rate', self.rate_limits)) if on]
        failure = [] if self.failure == 'none' else [self.failure]
        return '-'.join([self.vehicle, self.mode, self.priorities, *extra, *failure])


def _cases() -> list[Case]:
    cases = [Case(name, mode) for name in ('single', 'stacked2', 'planar2', 'planar3') for mode in ('fa', 'vt')]
    cases += [Case('planar3_max_thrust', 'fa', weights=True), Case('planar3', 'fa', 'thrust_first', failure='stuck')]
    orders = list(PRIORITIES)
    for k, n in enumerate((1, 2, 3, 4, 5, 6, 7, 8, 10, 12, 14, 16)):
        for mode in ('fa', 'vt'):
            cases.append(
                Case(
                    f'random{n}',
                    mode,
                    orders[(k + (mode == 'vt')) % len(orders)],
                    weights=k % 2 == 0,
                    failure=('none', 'module', 'stuck')[k % 3] if n >= 3 else 'none',
                    rate_limits=k % 4 == 1,
                    targets=8 if n <= 8 else 5,
                )
            )
    return cases


CASES = _cases()


def _vehicle(name: str, rng: np.random.Generator) -> Vehicle:
    if not name.startswith('random'):
        return load_vehicle(VEHICLES / f'{name}.yaml')
    n = int(name.removeprefix('random'))
    module = random_module(rng)
    psi = rng.uniform(-np.pi, np.pi, n)
    r = rng.uniform(0.0, 1.2, n)
    h = rng.uniform(-0.6, 0.6, n)
    return Vehicle.from_formation(module, psi=psi, r=r, h=h, name=name)


@dataclass
class Setup:
    """The allocator and everything the reference needs, derived from the vehicle alone."""

    alloc: Allocator
    b: np.ndarray  # (m, 4N) assigned rows of B_FA
    rows: tuple[int, ...]
    levels: list[list[int]]  # row indices of b per level
    wrench_weights: np.ndarray  # (m,)
    input_weights_w: np.ndarray  # (4N,)
    preferred_w: np.ndarray  # (4N,)
    lower: np.ndarray  # (4N,) with fixed inputs as lower == upper
    upper: np.ndarray
    step: np.ndarray | None  # (4N,) largest change of w per allocation, rate limits only
    dt: float | None
    full_rank: bool


def _setup(case: Case, rng: np.random.Generator) -> Setup:
    vehicle = _vehicle(case.vehicle, rng)
    n = vehicle.n_modules
    module = vehicle.module
    gain = np.tile(np.diag(module.gain(vehicle.hover_thrust)), n)  # u -> w (eq. 3)
    ranges = np.array([module.thrust_range, module.vane_limit, module.vane_limit, module.vane_limit])
    input_weights = np.tile(1.0 / ranges, (n, 1))
    preferred = np.tile([vehicle.hover_thrust, 0.0, 0.0, 0.0], (n, 1))
    wrench_weights = np.ones(6)
    kwargs: dict = {'priorities': PRIORITIES[case.priorities][case.mode]}
    if case.weights:
        wrench_weights = rng.uniform(0.3, 3.0, 6)
        input_weights = input_weights * rng.uniform(0.3, 3.0, (n, 4))
        preferred = preferred + rng.uniform(-0.4, 0.4, (n, 4)) * ranges
        kwargs.update(wrench_weights=wrench_weights, input_weights=input_weights, preferred=preferred)
    step = None
    dt = None
    if case.rate_limits:
        thrust_rate, vane_rate = float(rng.uniform(5.0, 40.0)), float(rng.uniform(1.0, 10.0))
        dt = float(rng.uniform(0.005, 0.03))
        step = np.tile([thrust_rate * dt, vane_rate * dt, vane_rate * dt, vane_rate * dt], n) * gain
        kwargs['rate_limits'] = RateLimits(thrust=thrust_rate, vane=vane_rate)
    alloc = Allocator(vehicle, case.mode, **kwargs)
    lower, upper = vehicle.wrench_box()
    if case.failure == 'module':
        i = int(rng.integers(n))
        held = np.array([vehicle.hover_thrust, 0.0, 0.0, 0.0]) + rng.uniform(-0.8, 0.8, 4) * ranges
        alloc.set_failed_modules([i], [held])
        lower[4 * i : 4 * i + 4] = upper[4 * i : 4 * i + 4] = held * gain[4 * i : 4 * i + 4]
    elif case.failure == 'stuck':
        i, j = int(rng.integers(n)), int(rng.integers(4))
        value = (vehicle.hover_thrust if j == 0 else 0.0) + float(rng.uniform(-0.8, 0.8)) * ranges[j]
        alloc.set_stuck_actuator(i, j, value)
        lower[4 * i + j] = upper[4 * i + j] = value * gain[4 * i + j]
    rows = ASSIGNED[case.mode]
    names = DEFAULT_LEVELS[case.mode] if kwargs['priorities'] is None else kwargs['priorities']
    levels = [[rows.index(NAMES.index(c)) for c in level] for level in names]
    b = vehicle.fa_matrix[list(rows)]
    free = lower < upper
    return Setup(
        alloc=alloc,
        b=b,
        rows=rows,
        levels=levels,
        wrench_weights=wrench_weights[list(rows)],
        input_weights_w=input_weights.reshape(-1) / gain,
        preferred_w=preferred.reshape(-1) * gain,
        lower=lower,
        upper=upper,
        step=step,
        dt=dt,
        full_rank=np.linalg.matrix_rank(b[:, free]) == len(rows),
    )


def _box(setup: Setup, previous: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box of the next allocation: Omega_w_bar with the fixed inputs, intersected with
    the rate-limited box about the previous module wrenches (free inputs only)."""
    if setup.step is None:
        return setup.lower, setup.upper
    free = setup.lower < setup.upper
    start = np.clip(previous, setup.lower, setup.upper)
    lower, upper = setup.lower.copy(), setup.upper.copy()
    lower[free] = np.maximum(setup.lower, start - setup.step)[free]
    upper[free] = np.minimum(setup.upper, start + setup.step)[free]
    return lower, upper


def _target(
    setup: Setup, lower: np.ndarray, upper: np.ndarray, centre_w: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, float]:
    """(t (m,), s): 0.3-3 times the attainable boundary in a random direction about
    B centre_w (in the range of B, or for rank-deficient B sometimes anywhere)."""
    b = setup.b
    centre = b @ centre_w
    half = (setup.upper - setup.lower) / 2
    s = float(rng.uniform(0.3, 0.97) if rng.uniform() < 0.5 else rng.uniform(1.03, 3.0))
    if not setup.full_rank and rng.uniform() < 0.3:
        direction = rng.normal(size=b.shape[0])
        return centre + s * float(np.linalg.norm(b @ half)) * direction / np.linalg.norm(direction), s
    ray = b @ (half * rng.normal(size=half.shape[0]))
    ray = ray / np.linalg.norm(ray)
    boundary = attainable_scale(b, lower, upper, centre, centre + ray)
    return centre + s * boundary * ray, s


def _run(case: Case, seed: int) -> tuple[list[str], dict[str, float]]:
    """Allocate the case's targets; (failures, worst errors)."""
    rng = np.random.default_rng(seed)
    setup = _setup(case, rng)
    alloc, b = setup.alloc, setup.b
    # The allocator starts from hover, its fixed inputs at their values.
    previous = np.where(setup.lower == setup.upper, setup.lower, alloc.vehicle.hover_module_wrench())
    failures: list[str] = []
    worst = {'w': 0.0, **{f'level{k}': 0.0 for k in range(len(setup.levels))}}
    for index in range(case.targets):
        lower, upper = _box(setup, previous)
        centre_w = np.clip(previous if setup.step is not None else alloc.vehicle.hover_module_wrench(), lower, upper)
        t, s = _target(setup, lower, upper, centre_w, rng)
        wrench = alloc.vehicle.hover_wrench()
        wrench[list(setup.rows)] = t
        res = alloc.allocate(wrench, setup.dt)
        w = res.module_wrenches
        previous = w.copy()
        reference, achieved = lexicographic_solution(
            b, t, lower, upper, setup.levels, setup.wrench_weights, setup.input_weights_w, setup.preferred_w
        )
        label = f'target {index} (s = {s:.2f}, {res.status}, {res.method})'
        if np.any(w < lower - 1e-9) or np.any(w > upper + 1e-9):
            failures.append(f'{label}: outside the box')
        for k, (level, r_star) in enumerate(zip(setup.levels, achieved, strict=True)):
            error = float(np.max(np.abs(b[level] @ w - r_star)))
            worst[f'level{k}'] = max(worst[f'level{k}'], error)
            if error > LEVEL_TOLERANCE:
                names = ','.join(NAMES[setup.rows[i]] for i in level)
                failures.append(f'{label}: level {k} ({names}) off by {error:.2e}')
        error = float(np.max(np.abs(w - reference)))
        worst['w'] = max(worst['w'], error)
        if error > INPUT_TOLERANCE:
            failures.append(f'{label}: |w - w*| = {error:.2e}')
        if setup.full_rank:
            scale = attainable_scale(b, lower, upper, b @ centre_w, t)
            if scale >= 1 + STATUS_MARGIN and res.status != 'exact':
                failures.append(f'{label}: attainable (LP scale {scale:.6f}) but {res.status}')
            if scale <= 1 - STATUS_MARGIN and res.status != 'saturated':
                failures.append(f'{label}: unattainable (LP scale {scale:.6f}) but {res.status}')
    return failures, worst


@pytest.mark.parametrize('index', range(len(CASES)), ids=[c.id for c in CASES])
def test_every_level_matches_the_lexicographic_reference(index: int) -> None:
    """B_{L_k} w = r_k* for every level and w = w* (1e-6), status from the LP."""
    failures, worst = _run(CASES[index], seed=1000 + index)
    summary = ', '.join(f'{name} {value:.1e}' for name, value in worst.items())
    assert not failures, f'worst: {summary}\n' + '\n'.join(failures)


# ----- the reference against its oracles --------------------------------------------
REFERENCE_CASES = [Case(f'random{n}', mode, weights=True) for n in (1, 3, 6, 12, 16) for mode in ('fa', 'vt')]


@pytest.mark.parametrize('case', REFERENCE_CASES, ids=[c.id for c in REFERENCE_CASES])
def test_reference_level_zero_is_the_box_least_squares_optimum(case: Case) -> None:
    """Level 0 has no equalities: its weighted error is lsq_linear's optimum."""
    rng = np.random.default_rng(7)
    setup = _setup(case, rng)
    b, top = setup.b, setup.levels[0]
    hover = setup.alloc.vehicle.hover_module_wrench()
    weight = setup.wrench_weights[top]
    for _ in range(6):
        t, _ = _target(setup, setup.lower, setup.upper, hover, rng)
        _, achieved = lexicographic_solution(
            b, t, setup.lower, setup.upper, setup.levels, setup.wrench_weights, setup.input_weights_w, setup.preferred_w
        )
        ours = float(np.linalg.norm(weight * (achieved[0] - t[top])))
        best = least_squares_error(weight[:, None] * b[top], weight * t[top], setup.lower, setup.upper)
        assert ours == pytest.approx(best, abs=REFERENCE_TOLERANCE)


@pytest.mark.parametrize('case', REFERENCE_CASES, ids=[c.id for c in REFERENCE_CASES])
def test_reference_stage_two_is_preferred_solution_when_attainable(case: Case) -> None:
    """Every level met: r_k* = t_k and w* is quadprog's stage-2 optimum."""
    rng = np.random.default_rng(11)
    setup = _setup(case, rng)
    b = setup.b
    hover = setup.alloc.vehicle.hover_module_wrench()
    checked = 0
    while checked < 6:
        t, s = _target(setup, setup.lower, setup.upper, hover, rng)
        if s >= 1 or not np.isfinite(t).all():
            continue
        if attainable_scale(b, setup.lower, setup.upper, b @ hover, t) < 1:
            continue  # rank-deficient B: a direction outside its range
        w, achieved = lexicographic_solution(
            b, t, setup.lower, setup.upper, setup.levels, setup.wrench_weights, setup.input_weights_w, setup.preferred_w
        )
        for level, r_star in zip(setup.levels, achieved, strict=True):
            np.testing.assert_allclose(r_star, t[level], atol=REFERENCE_TOLERANCE)
        expected = preferred_solution(b, t, setup.lower, setup.upper, setup.input_weights_w, setup.preferred_w)
        np.testing.assert_allclose(w, expected, atol=REFERENCE_TOLERANCE)
        checked += 1


# ----- symmetric formations on a smooth path -----------------------------------------
#: Share of the re-allocations that must take the fewest iterations (one per level the
#: answer misses and one for stage 2); each spurious release costs one more.
FIXED_POINT_SHARE = 0.8


def _ring(n: int) -> Vehicle:
    """N prototype modules evenly on a ring, h alternating +-0.1 m: symmetric, so the
    rows of B over the free inputs often depend on each other when inputs saturate."""
    module = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.204, k_lift_yaw=0.082)
    psi = 2 * np.pi * np.arange(n) / n
    return Vehicle.from_formation(module, psi=psi, r=[0.7] * n, h=[0.1 * (-1) ** i for i in range(n)], name=f'ring{n}')


def _smooth_path(vehicle: Vehicle, count: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Body wrenches along a smooth closed curve of directions about hover, each a
    fraction 0.85-1.25 of the attainable boundary in its direction (LP)."""
    b = vehicle.fa_matrix
    lower, upper = vehicle.wrench_box()
    centre = b @ vehicle.hover_module_wrench()
    half = (upper - lower) / 2
    phases = rng.uniform(0, 2 * np.pi, (2, b.shape[1]))
    path = []
    for k in range(count):
        angle = 2 * np.pi * k / count
        ray = b @ (half * (np.sin(angle + phases[0]) + np.sin(2 * angle + phases[1])))
        ray = ray / np.linalg.norm(ray)
        s = 1.05 + 0.2 * np.sin(3 * angle)
        path.append(centre + s * attainable_scale(b, lower, upper, centre, centre + ray) * ray)
    return path


@pytest.mark.parametrize('n', [3, 4, 6])
def test_symmetric_ring_on_a_smooth_path_is_exact_and_its_answers_are_fixed_points(n: int) -> None:
    """Warm-started from each other along a smooth path through saturation, every answer
    is the lexicographic reference's (1e-6); re-allocating a target from its own answer
    returns it unchanged and, nearly always, sees at once that it is optimal: with held
    rows that depend on each other over the free inputs, the multipliers of the held
    inputs are not unique and the optimality test must find one that passes."""
    vehicle = _ring(n)
    alloc = Allocator(vehicle, 'fa')
    b = vehicle.fa_matrix
    lower, upper = vehicle.wrench_box()
    levels = [[NAMES.index(c) for c in level] for level in DEFAULT_LEVELS['fa']]
    module = vehicle.module
    gain = np.tile(np.diag(module.gain(vehicle.hover_thrust)), n)
    ranges = np.array([module.thrust_range, module.vane_limit, module.vane_limit, module.vane_limit])
    input_weights = np.tile(1.0 / ranges, n) / gain
    fewest, reallocations = 0, 0
    for target in _smooth_path(vehicle, 40, np.random.default_rng(n)):
        first = alloc.allocate(target)
        reference, achieved = lexicographic_solution(
            b, target, lower, upper, levels, np.ones(6), input_weights, vehicle.hover_module_wrench()
        )
        np.testing.assert_allclose(first.module_wrenches, reference, atol=INPUT_TOLERANCE)
        again = alloc.allocate(target)
        np.testing.assert_allclose(again.module_wrenches, first.module_wrenches, atol=1e-12)
        if again.iterations:
            missed = sum(
                float(np.max(np.abs(r - target[level]))) > 1e-9 for level, r in zip(levels, achieved, strict=True)
            )
            fewest += again.iterations == missed + 1
            reallocations += 1
    assert reallocations > 0 and fewest >= FIXED_POINT_SHARE * reallocations, f'{fewest} of {reallocations}'
