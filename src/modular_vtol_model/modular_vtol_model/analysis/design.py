"""Design search: where to put N modules (positions and yaws) to maximise a hover margin.

The design space (structure frame FRD, m and rad): module i at
``[rho_i cos theta_i, rho_i sin theta_i, z_i]`` with ``0 <= rho_i <= radius``,
``|z_i| <= height`` (``z_i = 0`` with ``keep_planar``) and yaw ``psi_i`` free. The
payload, if any, stays at its structure-frame position. Feasible designs satisfy
constraint (5) with a minimum centre-to-centre spacing (default the module diameter),
enforced by a penalty larger than any objective value; the returned design is checked.

Objectives (all to be maximised, evaluated at level hover under the given f_d, tau_d and
payload; see docs/design.md):

* ``wrench_margin``: the joint 6-D hover margin, the signed distance of the hover
  wrench (eq. 21) to the boundary of B_FA(Omega_w_bar) (mixed N / N m), exact, from
  the facets of :mod:`modular_vtol_model.analysis.zonotope` (C(m, 5) generator subsets, m <= 4N:
  ~1 ms at N = 3, 30-130 ms at N = 6, 1.5-5 s at N = 12; bench/design.py).
* ``n_minus_1_margin``: the worst 6-D margin over the N single *module* failures
  (:func:`modular_vtol_model.analysis.failures.n_minus_1_module_margin`; stuck actuators are
  left out of the inner loop, ``modular-vtol analyze --failures`` checks them after).
* ``max_payload``: the largest payload mass (kg) at the payload position for which
  hover stays feasible for every lighter one (:func:`max_payload_at`, one LP per mass).

Inside the search the last two get :data:`TIE_BREAK_WEIGHT` times the intact
``wrench_margin`` added, to break their ties; reported values are the objectives alone.

The optimiser is scipy's ``differential_evolution`` (``workers=1``, fixed ``seed``:
deterministic), its initial population seeded with the ring and, unless planar, the
stack of the same N (:mod:`modular_vtol_model.model.generate`), the rest drawn from
``numpy.random.default_rng(seed)``. Evaluations are cached on the parameters rounded to
:data:`CACHE_RESOLUTION`.

>>> from modular_vtol_model.model.generate import PROTOTYPE_MODULE
>>> space = DesignSpace(PROTOTYPE_MODULE, n_modules=3, keep_planar=True)
>>> result = design_search(space, Objective.WRENCH_MARGIN, population=8, generations=2, seed=1)
>>> result.value >= result.ring_value, result.vehicle.min_module_spacing() >= space.min_spacing
(True, True)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import OptimizeResult, differential_evolution

from modular_vtol_model.analysis.failures import FailureValue, n_minus_1_module_margin, parse_failure_value
from modular_vtol_model.analysis.hover import hover_feasible, wrench_set
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.generate import ring, stack
from modular_vtol_model.model.module import ModuleParams
from modular_vtol_model.model.validation import finite_vector
from modular_vtol_model.model.vehicle import GEOMETRY_TOLERANCE, Payload, Vehicle

#: Default horizontal reach of a module from the structure origin (m): the paper's
#: planar pair and triangle have r_bar = 0.7 m.
DEFAULT_RADIUS = 0.7

#: Default vertical reach (m): the paper's stacked pair has h = +/-0.7 m.
DEFAULT_HEIGHT = 0.7

#: Added to the objective (to be minimised) of a design that violates the spacing: larger
#: than any margin or payload (|values| < 1e3 for any vehicle of sane size), so every
#: feasible design beats every infeasible one, and the violation (m) still guides the search.
INFEASIBLE_PENALTY = 1e6

#: Weight of the intact 6-D hover margin added to the ``n_minus_1_margin`` and
#: ``max_payload`` objectives inside the search, to break their ties: a planar vehicle
#: with a module stuck at hover keeps only a 5-D set (N-1 margin exactly 0 for every
#: design), and payloads hit the search limit. 1e-3 keeps the primary objective in
#: charge (it moves it by at most 1e-3 x a margin of a few N); reported values exclude it.
TIE_BREAK_WEIGHT = 1e-3

#: Parameters are rounded to this (m, rad) for the evaluation cache: a nanometre or
#: nanoradian changes no margin beyond 1e-8 and repeated points (the seeds, DE's
#: converged members) hit the cache.
CACHE_RESOLUTION = 1e-9

#: Payload search (``max_payload``): coarse masses tried before bisecting, and the
#: bisection's resolution as a fraction of the search limit.
PAYLOAD_SCAN_POINTS = 16
PAYLOAD_RESOLUTION = 1e-4

#: Default payload search limit, in multiples of the modules' own mass.
PAYLOAD_LIMIT_FACTOR = 10.0


class Objective(StrEnum):
    """What the design search maximises (see the module docstring)."""

    WRENCH_MARGIN = 'wrench_margin'
    N_MINUS_1_MARGIN = 'n_minus_1_margin'
    MAX_PAYLOAD = 'max_payload'


@dataclass(frozen=True, eq=False)
class DesignSpace:
    """Where modules may go, and the conditions they are judged under.

    Attributes:
        module: the module used for every position.
        n_modules: N >= 1.
        radius: largest horizontal distance of a module from the structure origin (m).
        height: largest |z| of a module (m); ignored with ``keep_planar``.
        keep_planar: all modules at z = 0.
        min_spacing: smallest centre-to-centre distance (m); default the module diameter.
        payload: optional payload carried by every design (``max_payload`` replaces it).
        payload_position: (3,) where ``max_payload`` puts the payload, structure FRD (m);
            default the payload's position, else the origin.
        disturbance_force: (3,) f_d, inertial NED (N).
        disturbance_torque: (3,) tau_d, body FRD (N m).
        failure_value: for ``n_minus_1_margin``.
        payload_search_limit: largest mass tried by ``max_payload`` (kg); default
            :data:`PAYLOAD_LIMIT_FACTOR` times the modules' mass.
    """

    module: ModuleParams
    n_modules: int
    radius: float = DEFAULT_RADIUS
    height: float = DEFAULT_HEIGHT
    keep_planar: bool = False
    min_spacing: float | None = None
    payload: Payload | None = None
    payload_position: NDArray[np.float64] | None = None
    disturbance_force: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    disturbance_torque: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    failure_value: FailureValue = FailureValue.THRUST_LOST
    payload_search_limit: float | None = None

    def __post_init__(self) -> None:
        if int(self.n_modules) != self.n_modules or self.n_modules < 1:
            raise ModelError(f'the number of modules must be an integer >= 1, got {self.n_modules}')
        for name in ('radius', 'height'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ModelError(f'{name} must be finite and >= 0, got {value}')
        spacing = self.spacing
        if not (math.isfinite(spacing) and spacing > GEOMETRY_TOLERANCE):
            raise ModelError(f'the minimum spacing must be > 0, got {spacing}')
        object.__setattr__(self, 'min_spacing', spacing)
        for name in ('disturbance_force', 'disturbance_torque'):
            object.__setattr__(self, name, finite_vector(getattr(self, name), 3, name.replace('_', ' ')))
        object.__setattr__(self, 'failure_value', parse_failure_value(self.failure_value))
        object.__setattr__(self, 'payload_position', finite_vector(self.payload_point, 3, 'payload position'))
        limit = self.payload_search_limit
        if limit is not None and not (math.isfinite(limit) and limit > 0):
            raise ModelError(f'payload search limit must be > 0, got {limit}')

    @property
    def spacing(self) -> float:
        """The minimum spacing in force (m): ``min_spacing``, or the module diameter if unset."""
        return self.module.diameter if self.min_spacing is None else float(self.min_spacing)

    @property
    def payload_point(self) -> NDArray[np.float64]:
        """Where ``max_payload`` puts the payload, (3,) structure FRD (m): ``payload_position``,
        or the payload's position, else the origin."""
        if self.payload_position is not None:
            return self.payload_position
        return np.zeros(3) if self.payload is None else np.asarray(self.payload.position, dtype=np.float64)

    @property
    def per_module(self) -> int:
        """Parameters per module: (rho, theta, yaw), plus z unless planar."""
        return 3 if self.keep_planar else 4

    def bounds(self) -> list[tuple[float, float]]:
        """Box of the parameter vector, module after module: rho, theta, [z,] yaw."""
        one = [(0.0, self.radius), (-math.pi, math.pi)]
        if not self.keep_planar:
            one.append((-self.height, self.height))
        one.append((-math.pi, math.pi))
        return one * self.n_modules

    def positions_and_yaws(self, params: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Module positions (N, 3), structure FRD (m), and yaws (N,) (rad) of a parameter vector."""
        p = np.asarray(params, dtype=float).reshape(self.n_modules, self.per_module)
        rho, theta, yaw = p[:, 0], p[:, 1], p[:, -1]
        z = np.zeros(self.n_modules) if self.keep_planar else p[:, 2]
        return np.column_stack([rho * np.cos(theta), rho * np.sin(theta), z]), yaw

    def parameters_of(self, vehicle: Vehicle) -> NDArray[np.float64]:
        """The parameter vector of a vehicle with the same N (inverse of :meth:`positions_and_yaws`)."""
        pos = vehicle.positions
        rho, theta = np.hypot(pos[:, 0], pos[:, 1]), np.arctan2(pos[:, 1], pos[:, 0])
        yaw = np.angle(np.exp(1j * vehicle.yaws))
        columns = [rho, theta, yaw] if self.keep_planar else [rho, theta, pos[:, 2], yaw]
        return np.column_stack(columns).reshape(-1)

    def vehicle(self, positions: ArrayLike, yaws: ArrayLike, name: str = 'design') -> Vehicle:
        """A vehicle of this space's module and payload."""
        return Vehicle(
            self.module,
            np.asarray(positions, dtype=float),
            np.asarray(yaws, dtype=float),
            payload=self.payload,
            name=name,
        )

    def spacing_violation(self, positions: NDArray[np.float64]) -> float:
        """Sum over module pairs of how much closer than ``min_spacing`` they are (m); 0 if feasible."""
        if positions.shape[0] < 2:
            return 0.0
        gaps = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=2)
        i, j = np.triu_indices(positions.shape[0], 1)
        return float(np.clip(self.spacing - gaps[i, j], 0.0, None).sum())

    def inside(self, vehicle: Vehicle) -> bool:
        """Whether ``vehicle`` lies in the design space and keeps the spacing (and (5))."""
        pos = vehicle.positions
        reach = np.hypot(pos[:, 0], pos[:, 1]).max() <= self.radius + GEOMETRY_TOLERANCE
        height = np.abs(pos[:, 2]).max() <= (0.0 if self.keep_planar else self.height) + GEOMETRY_TOLERANCE
        return bool(reach and height and vehicle.min_module_spacing() >= self.spacing - GEOMETRY_TOLERANCE)

    def ring(self) -> Vehicle:
        """N modules on a circle of radius ``radius`` about the origin, x axes at the centre."""
        v = ring(self.module, self.n_modules, self.radius)
        return self.vehicle(v.positions, v.yaws, name=f'ring{self.n_modules}')

    def stack(self) -> Vehicle:
        """N modules on the z axis, ``2 height / (N - 1)`` apart (at least ``min_spacing``)."""
        spacing = max(2.0 * self.height / max(self.n_modules - 1, 1), self.spacing)
        v = stack(self.module, self.n_modules, spacing)
        return self.vehicle(v.positions, v.yaws, name=f'stack{self.n_modules}')


def max_payload_at(
    vehicle: Vehicle,
    position: ArrayLike,
    disturbance_force: ArrayLike = (0.0, 0.0, 0.0),
    disturbance_torque: ArrayLike = (0.0, 0.0, 0.0),
    search_limit: float | None = None,
) -> float:
    """Largest payload mass (kg) at ``position`` (structure FRD, m) such that hover stays
    feasible for every mass in [0, it] (a grid of :data:`PAYLOAD_SCAN_POINTS`, then
    bisection to :data:`PAYLOAD_RESOLUTION` of the limit); the limit if none fails,
    0 if the bare vehicle cannot hover. Replaces any payload of ``vehicle``."""
    limit = PAYLOAD_LIMIT_FACTOR * vehicle.n_modules * vehicle.module.mass if search_limit is None else search_limit
    where = np.asarray(position, dtype=float)
    bare = vehicle.with_payload(None)

    def feasible(mass: float) -> bool:
        loaded = bare if mass <= 0.0 else bare.with_payload(Payload(mass=mass, position=where))
        return hover_feasible(loaded, disturbance_force, disturbance_torque)

    if not feasible(0.0):
        return 0.0
    good, bad = 0.0, None
    for mass in np.linspace(0.0, limit, PAYLOAD_SCAN_POINTS + 1)[1:]:
        if not feasible(float(mass)):
            bad = float(mass)
            break
        good = float(mass)
    if bad is None:
        return float(limit)
    while bad - good > PAYLOAD_RESOLUTION * limit:
        middle = 0.5 * (good + bad)
        good, bad = (middle, bad) if feasible(middle) else (good, middle)
    return good


def objective_value(space: DesignSpace, vehicle: Vehicle, objective: Objective | str) -> float:
    """The value (to maximise) of ``objective`` for ``vehicle`` under ``space``'s conditions."""
    kind = Objective(objective)
    f_d, tau_d = space.disturbance_force, space.disturbance_torque
    if kind is Objective.WRENCH_MARGIN:
        return wrench_set(vehicle).signed_distance(vehicle.hover_wrench(f_d, tau_d))
    if kind is Objective.N_MINUS_1_MARGIN:
        return n_minus_1_module_margin(vehicle, space.failure_value, f_d, tau_d)
    return max_payload_at(vehicle, space.payload_point, f_d, tau_d, space.payload_search_limit)


class CachedObjective:
    """``params -> -value`` (for a minimiser) with the spacing penalty, cached.

    Attributes:
        evaluations: objective evaluations actually computed.
        calls: calls, cache hits included.
    """

    def __init__(self, space: DesignSpace, objective: Objective) -> None:
        self.space = space
        self.objective = objective
        self.evaluations = 0
        self.calls = 0
        self._cache: dict[tuple[float, ...], float] = {}

    def __call__(self, params: NDArray[np.float64]) -> float:
        self.calls += 1
        key = tuple(np.round(np.asarray(params, dtype=float) / CACHE_RESOLUTION).astype(np.int64).tolist())
        cached = self._cache.get(key)
        if cached is not None:
            return cached
        self.evaluations += 1
        positions, yaws = self.space.positions_and_yaws(params)
        violation = self.space.spacing_violation(positions)
        if violation > 0.0:
            value = INFEASIBLE_PENALTY + violation
        else:
            value = -search_value(self.space, self.space.vehicle(positions, yaws), self.objective)
        self._cache[key] = value
        return value


def search_value(space: DesignSpace, vehicle: Vehicle, objective: Objective) -> float:
    """What the search maximises: ``objective``'s value, plus :data:`TIE_BREAK_WEIGHT`
    times the wrench margin for the other objectives."""
    value = objective_value(space, vehicle, objective)
    if objective is not Objective.WRENCH_MARGIN:
        value += TIE_BREAK_WEIGHT * objective_value(space, vehicle, Objective.WRENCH_MARGIN)
    return value


@dataclass(frozen=True, eq=False)
class DesignResult:
    """Outcome of :func:`design_search`.

    Attributes:
        vehicle: the best design found (inside the space, spacing kept).
        value: its objective value (margins mixed N / N m; payload kg).
        objective: what was maximised.
        ring: the ring of the same N; ring_value its value (None outside the space).
        stack: the stack of the same N; stack_value its value (None outside the space,
            e.g. with ``keep_planar``).
        evaluations: objective evaluations computed; calls: with cache hits.
        generations: optimiser generations run.
        seed: the seed used.
    """

    vehicle: Vehicle
    value: float
    objective: Objective
    ring: Vehicle
    ring_value: float | None
    stack: Vehicle
    stack_value: float | None
    evaluations: int
    calls: int
    generations: int
    seed: int


def design_search(
    space: DesignSpace,
    objective: Objective | str = Objective.WRENCH_MARGIN,
    population: int = 20,
    generations: int = 30,
    seed: int = 0,
    progress: Callable[[int, int, float], None] | None = None,
) -> DesignResult:
    """Maximise ``objective`` over ``space`` with differential evolution.

    Args:
        population: population size (>= 5), seeds included.
        generations: maximum number of generations (>= 1).
        seed: seed of the initial population and of the optimiser (deterministic).
        progress: called after every generation with (generation, generations, best value).

    Raises:
        ModelError: bad sizes, or no feasible design (cannot happen while the ring fits).
    """
    kind = Objective(objective)
    if population < 5 or generations < 1:
        raise ModelError(f'population must be >= 5 and generations >= 1, got {population}, {generations}')
    cost = CachedObjective(space, kind)
    ring_vehicle, stack_vehicle = space.ring(), space.stack()
    seeds = [v for v in (ring_vehicle, stack_vehicle) if space.inside(v)]
    bounds = space.bounds()
    low, high = np.array(bounds).T
    rng = np.random.default_rng(seed)
    init = rng.uniform(low, high, size=(population, low.size))
    for k, v in enumerate(seeds[:population]):
        init[k] = np.clip(space.parameters_of(v), low, high)
    generation = 0

    def callback(intermediate_result: OptimizeResult) -> None:  # scipy passes the best so far
        nonlocal generation
        generation += 1
        if progress is not None:
            progress(generation, generations, -float(intermediate_result.fun))

    if space.n_modules == 1:
        best = init[0]  # one module: nothing to arrange but where it sits; the centre is as good as any
    else:
        result = differential_evolution(
            cost,
            bounds,
            init=init,
            maxiter=generations,
            seed=seed,
            polish=False,
            workers=1,
            updating='deferred',
            tol=0.0,
            callback=callback,
        )
        best = result.x
    # The seeds compete on equal terms, each by its own value: the cache's cells round the
    # parameters, so the optimiser's best may be a seed's cell a little off the seed. A
    # design found is kept only if it beats them (max keeps the first of equals), so the
    # result is never below the ring or the stack by round-off.
    candidates = list(seeds)
    if cost(best) < INFEASIBLE_PENALTY:
        found = space.vehicle(*space.positions_and_yaws(best))
        if not space.inside(found):
            raise ModelError('the optimiser returned a design outside the space')  # a bug, never a user error
        candidates.append(found)
    if not candidates:
        raise ModelError('no design keeps the minimum spacing in this space: enlarge the radius or height')
    chosen = max(candidates, key=lambda v: search_value(space, v, kind))
    vehicle = replace(chosen, name=f'design{space.n_modules}')
    return DesignResult(
        vehicle=vehicle,
        value=objective_value(space, vehicle, kind),
        objective=kind,
        ring=ring_vehicle,
        ring_value=objective_value(space, ring_vehicle, kind) if space.inside(ring_vehicle) else None,
        stack=stack_vehicle,
        stack_value=objective_value(space, stack_vehicle, kind) if space.inside(stack_vehicle) else None,
        evaluations=cost.evaluations,
        calls=cost.calls,
        generations=generation,
        seed=seed,
    )


__all__ = [
    'CachedObjective',
    'DesignResult',
    'DesignSpace',
    'Objective',
    'design_search',
    'max_payload_at',
    'objective_value',
]
