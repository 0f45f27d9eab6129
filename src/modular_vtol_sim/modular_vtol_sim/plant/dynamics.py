"""Rigid-body dynamics of eq. (9) on SE(3) and the plant that drives it from module commands.

Eq. (9) in the paper's frames (world NED, body FRD, gravity ``+g e3``)::

    p_dot     = v
    M_m v_dot = M_m g e3 + R f_c + f_d          f_d: world NED (N)
    R_dot     = R skew(omega)
    J_m w_dot = -omega x J_m omega + tau_c + tau_d    tau_d: body FRD (N m)

``f_c, tau_c`` (body FRD) are held constant over a step (zero-order hold of the
commands); ``f_d, tau_d`` are evaluated at the stage times, so a time-varying
disturbance is integrated to fourth order.

Integrator: Runge-Kutta-Munthe-Kaas of order 4 (RKMK4). The attitude is written
``R(t) = R_k exp(skew(theta(t)))`` with ``theta_dot = dexp^-1_{-theta}(omega)``; the classical
RK4 tableau is applied to ``(p, v, theta, omega)`` and ``R_{k+1} = R_k exp(theta)``, so R
stays on SO(3) to round-off (no renormalisation) and the step is fourth-order accurate.
``dexp^-1`` is truncated after the second bracket, enough for order 4.

The step is one numba kernel, :func:`rkmk4_step`, compiled when this module is first
imported (explicit signature, cached beside the module; ``scripts/setup-venv`` imports
it once). It is written in vector form: one function of eq. (9), :func:`eq9_rates`,
evaluated per stage, and one exponential map and one ``dexp^-1`` shared by every stage.
Euler's equation is integrated in the principal axes of J_m (diagonal there), converted
at the boundary (see :class:`RigidBody`).

The plant's step, :func:`advance_plant`, is one compiled call for any number of steps:
the actuators (:func:`~modular_vtol_sim.plant.actuators.actuator_step`), the disturbances
at the stage times (:func:`~modular_vtol_sim.plant.disturbances.disturbance_wrench`),
:func:`rkmk4_step` and the ground contact, with no Python between steps; the headless
loop advances the plant by one controller tick per call.

>>> import numpy as np
>>> body = RigidBody(mass=2.0, inertia=np.diag([0.1, 0.1, 0.2]), gravity=9.81)
>>> body.step((0.0, 0.0, -2.0 * 9.81, 0.0, 0.0, 0.1), None, 0.0, 0.01)   # hover thrust, yaw torque
>>> s = body.state()
>>> bool(abs(s.velocity[2]) < 1e-15), round(float(s.angular_velocity[2]), 12)   # tau / J_z * dt
(True, 0.005)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from modular_vtol_allocator.allocation.kernels import ALLOCATION_FREE, entry_point
from modular_vtol_allocator.control.controller import STATE_SIZE
from modular_vtol_allocator.vector3 import (
    Matrix,
    Vector,
    add_scaled,
    apply,
    cross,
    is_finite,
    matrix,
    product,
    rows,
    store,
)
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.vehicle import Vehicle
from modular_vtol_sim.plant.actuators import ActuatorModel, ActuatorOptions, actuator_step
from modular_vtol_sim.plant.body_change import BodyChange
from modular_vtol_sim.plant.disturbances import DisturbanceSet, Wrench, phasors, stepped_wrench
from modular_vtol_sim.plant.events import AppliedEvent, PlantEvent, ScheduledEvent, StickVane, StopFan

#: Default plant step (s), the issue's 1 ms.
DEFAULT_TIME_STEP = 1e-3

#: Below this squared rotation angle (rad^2) the exponential map uses its Taylor series
#: to a^4: the first dropped term is a^6 / 5040 < 2e-16 for a < 0.01 rad, i.e. exact
#: in double precision, and it avoids the cancellation in (1 - cos a) / a^2.
SMALL_ANGLE_SQUARED = 1e-4

#: Off-diagonal inertia below this fraction of the largest entry counts as zero (the
#: body axes are then principal): 1e-12 is round-off on inertias assembled from module
#: positions, far below any physical product of inertia.
PRINCIPAL_AXIS_TOLERANCE = 1e-12

#: Part of a step ignored when an event's time is turned into the step it falls due at:
#: absorbs the round-off of ``time / dt`` (3 s / 1 ms is 3000.0000000000005), so an event
#: on a step boundary falls due there and not one step later.
EVENT_TIME_ROUNDING = 1e-9

#: A function of time (s) giving the disturbance ``(f_d world NED (N) x3, tau_d body FRD (N m) x3)``.
DisturbanceFunction = Callable[[float], Wrench]


class DivergenceError(ArithmeticError):
    """The state became non-finite; the rigid body keeps its last finite state."""


_NO_DISTURBANCE: Wrench = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

#: The RKMK4 state ``(p, v, theta, omega)`` of eq. (9) (see :func:`eq9_rates`), or its rate.
StageState = tuple[Vector, Vector, Vector, Vector]
#: ``(diagonal of J_m in the principal axes (kg m^2), M_m (kg), g (m/s^2))``.
BodyConstants = tuple[Vector, float, float]


@njit(cache=True)
def exp_so3(theta: Vector) -> Matrix:
    """``exp(skew(theta))``: the rotation by the rotation vector ``theta`` (rad), as rows.

    The attitude of eq. (9) over a step is ``R(t) = R_k exp(skew(theta(t)))``: theta is
    in the body frame (principal axes) at t_k, and the result maps the body frame at t
    into the body frame at t_k. Rodrigues' formula ``I + s K + c K^2``, ``K = skew(theta)``,
    ``s = sin(a)/a``, ``c = (1 - cos a)/a^2``, ``a = |theta|``; below
    :data:`SMALL_ANGLE_SQUARED` the Taylor series of s and c to a^4.
    """
    x, y, z = theta
    angle_squared = x * x + y * y + z * z
    if angle_squared < SMALL_ANGLE_SQUARED:
        s = 1.0 - angle_squared * (1.0 / 6.0 - angle_squared / 120.0)
        c = 0.5 - angle_squared * (1.0 / 24.0 - angle_squared / 720.0)
    else:
        angle = math.sqrt(angle_squared)
        s = math.sin(angle) / angle
        c = (1.0 - math.cos(angle)) / angle_squared
    return (  # K^2 = theta theta^T - a^2 I
        (1.0 - c * (y * y + z * z), c * x * y - s * z, c * x * z + s * y),
        (c * x * y + s * z, 1.0 - c * (x * x + z * z), c * y * z - s * x),
        (c * x * z - s * y, c * y * z + s * x, 1.0 - c * (x * x + y * y)),
    )


@njit(cache=True)
def dexp_inverse(theta: Vector, omega: Vector) -> Vector:
    """``theta_dot = dexp^-1_{-theta}(omega)`` (rad/s): eq. (9)'s ``R_dot = R skew(omega)`` for theta.

    With ``R = R_k exp(skew(theta))``, the body angular velocity ``omega`` (rad/s) and
    ``theta`` (rad) are both in the body frame (principal axes). The series is cut after
    the second bracket, ``omega + 1/2 theta x omega + 1/12 theta x (theta x omega)``: the
    next term is O(|theta|^4 |omega|) = O(dt^4), beyond what fourth order needs.
    """
    theta_x_omega = cross(theta, omega)
    return add_scaled(add_scaled(omega, 0.5, theta_x_omega), 1.0 / 12.0, cross(theta, theta_x_omega))


@njit(cache=True)
def eq9_rates(
    stage: StageState, rotation: Matrix, force: Vector, load: tuple[Vector, Vector], constants: BodyConstants
) -> StageState:
    """Eq. (9) as the rate of the RKMK4 state ``(p, v, theta, omega)`` at one stage.

    ``p`` (m) and ``v`` (m/s) are world NED; ``theta`` (rad), the rotation since t_k
    (see :func:`exp_so3`), and ``omega`` (rad/s) are in the body principal axes.
    ``rotation`` is ``R_k`` (principal axes -> world NED) and ``force`` f_c (N,
    principal axes), both held over the step; ``load`` is ``(f_d (N, world NED),
    tau_c + tau_d (N m, principal axes))`` at the stage time. Returns
    ``(v, v_dot, theta_dot, omega_dot)``::

        v_dot     = g e3 + (R_k exp(skew(theta)) f_c + f_d) / M_m
        theta_dot = dexp^-1_{-theta}(omega)
        omega_dot = J_m^-1 (tau - omega x J_m omega)        J_m diagonal here
    """
    _, velocity, theta, omega = stage
    disturbance_force, torque = load
    (jx, jy, jz), mass, gravity = constants
    total_force = add_scaled(apply(rotation, apply(exp_so3(theta), force)), 1.0, disturbance_force)
    acceleration = (total_force[0] / mass, total_force[1] / mass, total_force[2] / mass + gravity)
    gyroscopic = cross(omega, (jx * omega[0], jy * omega[1], jz * omega[2]))
    angular_acceleration = ((torque[0] - gyroscopic[0]) / jx, (torque[1] - gyroscopic[1]) / jy,
                            (torque[2] - gyroscopic[2]) / jz)  # fmt: skip
    return velocity, acceleration, dexp_inverse(theta, omega), angular_acceleration


@njit(cache=True)
def _advance(stage: StageState, h: float, rate: StageState) -> StageState:
    """``stage + h rate``, part by part."""
    return (
        add_scaled(stage[0], h, rate[0]),
        add_scaled(stage[1], h, rate[1]),
        add_scaled(stage[2], h, rate[2]),
        add_scaled(stage[3], h, rate[3]),
    )


@njit(
    'boolean(float64[::1], UniTuple(float64, 6), UniTuple(float64, 6), UniTuple(float64, 6), UniTuple(float64, 6),'
    ' float64[:, ::1], UniTuple(float64, 3), float64, float64, float64)',
    cache=True,
    **ALLOCATION_FREE,
    inline='always',
)
def rkmk4_step(
    state: NDArray[np.float64],
    wrench: Wrench,
    disturbance_start: Wrench,
    disturbance_middle: Wrench,
    disturbance_end: Wrench,
    body_to_principal: NDArray[np.float64],
    inertia_moments: Vector,
    mass: float,
    gravity: float,
    dt: float,
) -> bool:
    """One RKMK4 step of eq. (9) over ``dt`` (s), in place on ``state``.

    ``state`` (18,) is ``[p (m); v (m/s)]`` world NED, ``R`` (principal axes -> world
    NED, row-major) and ``omega`` (rad/s, principal axes). ``wrench`` is ``[f_c; tau_c]``
    (N, N m, body FRD), held over the step; the three disturbances ``[f_d (N, world NED);
    tau_d (N m, body FRD)]`` are those at t, t + dt/2 and t + dt. ``body_to_principal``
    is Q^T, (3, 3); ``inertia_moments`` the diagonal of J_m in the principal axes.

    The classical RK4 tableau on ``(p, v, theta, omega)`` from ``theta = 0``, then
    ``R_{k+1} = R_k exp(skew(theta_{k+1}))``. Returns False, leaving ``state`` untouched,
    if the new state is not finite.
    """
    to_principal = matrix(body_to_principal)
    rotation = rows(state, 6)
    force = apply(to_principal, wrench[0:3])

    def load(disturbance: Wrench) -> tuple[Vector, Vector]:
        """(f_d world NED, tau_c + tau_d principal axes) at one stage time."""
        return disturbance[0:3], apply(to_principal, add_scaled(wrench[3:6], 1.0, disturbance[3:6]))

    load_start, load_middle, load_end = load(disturbance_start), load(disturbance_middle), load(disturbance_end)
    constants = (inertia_moments, mass, gravity)
    start = ((state[0], state[1], state[2]), (state[3], state[4], state[5]), (0.0, 0.0, 0.0),
             (state[15], state[16], state[17]))  # fmt: skip
    k1 = eq9_rates(start, rotation, force, load_start, constants)
    k2 = eq9_rates(_advance(start, 0.5 * dt, k1), rotation, force, load_middle, constants)
    k3 = eq9_rates(_advance(start, 0.5 * dt, k2), rotation, force, load_middle, constants)
    k4 = eq9_rates(_advance(start, dt, k3), rotation, force, load_end, constants)
    # y_{k+1} = y_k + dt/6 k1 + dt/3 k2 + dt/3 k3 + dt/6 k4
    partial = _advance(_advance(start, dt / 6.0, k1), dt / 3.0, k2)
    position, velocity, theta, omega = _advance(_advance(partial, dt / 3.0, k3), dt / 6.0, k4)
    if not (is_finite(position) and is_finite(velocity) and is_finite(theta) and is_finite(omega)):
        return False
    new_rotation = product(rotation, exp_so3(theta))
    store(state, 0, position)
    store(state, 3, velocity)
    for row in range(3):
        store(state, 6 + 3 * row, new_rotation[row])
    store(state, 15, omega)
    return True


@njit('boolean(float64[::1], float64)', cache=True, inline='always')
def rest_on_ground(state: NDArray[np.float64], ground_z: float) -> bool:
    """Keep the centre of mass of ``state`` (see :func:`rkmk4_step`) at or above the plane
    ``z = ground_z`` (world NED, m), in place.

    Contact is inelastic and sticky: below the plane the vehicle is put on it and
    its velocity and angular velocity are zeroed while it pushes into the ground.
    A deliberately simple model (the issue asks for an optional ground plane, not
    landing dynamics). Returns whether the vehicle is in contact.
    """
    if state[2] < ground_z:
        return False
    state[2] = ground_z
    state[3] = 0.0
    state[4] = 0.0
    state[5] = min(state[5], 0.0)
    for i in range(15, 18):
        state[i] = 0.0
    return True


@njit('void(float64[::1], float64[:, ::1], boolean, float64[::1])', cache=True, **ALLOCATION_FREE, inline='always')
def body_state(
    state: NDArray[np.float64], body_to_principal: NDArray[np.float64], principal: bool, out: NDArray[np.float64]
) -> None:
    """``out`` (18,): the integrator's ``state`` (see :func:`rkmk4_step`) in body FRD,
    ``R = R_p Q^T`` and ``omega = Q omega_p`` with ``Q^T = body_to_principal``; a copy when
    the body axes are the principal ones (``principal`` False)."""
    if not principal:
        for i in range(state.shape[0]):
            out[i] = state[i]
        return
    for i in range(6):
        out[i] = state[i]
    for i in range(3):
        for j in range(3):
            total = 0.0
            for k in range(3):
                total += state[6 + 3 * i + k] * body_to_principal[k, j]
            out[6 + 3 * i + j] = total
        total = 0.0
        for k in range(3):
            total += body_to_principal[k, i] * state[15 + k]
        out[15 + i] = total


_body_state = entry_point(body_state)


class RigidBody:
    """The rigid body of eq. (9), integrated by RKMK4 (see the module docstring).

    Internally the attitude and angular velocity are those of the principal axes of
    J_m (``R_p = R Q``, ``omega_p = Q^T omega`` with ``J_m = Q diag(J_p) Q^T``), where
    Euler's equation is diagonal; the paper itself assumes the body axes principal
    (Section II-C). Q is the identity when J_m is diagonal (every shipped vehicle
    without an off-axis payload), and every input and output is in body FRD.

    Args:
        mass: M_m (kg), modules plus payload.
        inertia: J_m, (3, 3) about the centre of mass, body FRD (kg m^2), symmetric
            positive definite (need not be diagonal).
        gravity: g (m/s^2), along +z of NED.
        state: initial state; at rest at the origin, level, by default.
    """

    def __init__(self, mass: float, inertia: ArrayLike, gravity: float, state: RigidBodyState | None = None) -> None:
        inertia_m = np.asarray(inertia, dtype=float)
        if not (mass > 0 and math.isfinite(mass)):
            raise ValueError(f'mass must be finite and > 0, got {mass}')
        if inertia_m.shape != (3, 3) or not np.all(np.isfinite(inertia_m)):
            raise ValueError('inertia must be a finite (3, 3) matrix')
        scale = float(np.abs(inertia_m).max())
        if not np.allclose(inertia_m, inertia_m.T, rtol=0.0, atol=PRINCIPAL_AXIS_TOLERANCE * scale):
            raise ValueError('inertia must be symmetric')
        if np.linalg.eigvalsh(inertia_m).min() <= 0:
            raise ValueError('inertia must be positive definite')
        self.mass = float(mass)
        self.gravity = float(gravity)
        self.inertia = inertia_m.copy()
        off_diagonal = inertia_m - np.diag(np.diag(inertia_m))
        if np.abs(off_diagonal).max() <= PRINCIPAL_AXIS_TOLERANCE * scale:
            moments, axes = np.diag(inertia_m).copy(), None
        else:
            moments, axes = np.linalg.eigh(0.5 * (inertia_m + inertia_m.T))
            if np.linalg.det(axes) < 0:
                axes[:, 2] = -axes[:, 2]
        #: Q, (3, 3) principal axes as columns in body FRD; None when J_m is diagonal.
        self.principal_axes = axes
        # Q^T for the kernel (the identity when J_m is diagonal: it then changes nothing, exactly).
        self._body_to_principal = np.ascontiguousarray(np.eye(3) if axes is None else axes.T)
        self._inertia_moments: Vector = (float(moments[0]), float(moments[1]), float(moments[2]))
        #: [p; v; R_p row-major; omega_p], (18,): see :func:`rkmk4_step`.
        self._x = np.zeros(STATE_SIZE)
        self.set_state(state or RigidBodyState())

    # ----- state --------------------------------------------------------------------
    def set_state(self, state: RigidBodyState) -> None:
        """Replace the state; R is re-orthonormalised (nearest rotation) first.

        Raises:
            ValueError: a field has the wrong shape or is not finite, or R is not a
                proper rotation.
        """
        p = np.asarray(state.position, dtype=float)
        v = np.asarray(state.velocity, dtype=float)
        rot = np.asarray(state.rotation, dtype=float)
        w = np.asarray(state.angular_velocity, dtype=float)
        if p.shape != (3,) or v.shape != (3,) or w.shape != (3,) or rot.shape != (3, 3):
            raise ValueError('state needs position, velocity, angular_velocity (3,) and rotation (3, 3)')
        if not all(np.all(np.isfinite(x)) for x in (p, v, rot, w)):
            raise ValueError('state must be finite')
        if np.linalg.det(rot) <= 0:
            raise ValueError('rotation must be a proper rotation (det > 0)')
        u, _, vt = np.linalg.svd(rot)
        rot = u @ vt
        if self.principal_axes is not None:
            rot, w = rot @ self.principal_axes, self.principal_axes.T @ w
        self._x[:] = np.concatenate([p, v, rot.ravel(), w])  # in place: a plant's kernel holds the array

    def state(self) -> RigidBodyState:
        """A copy of the current state (body FRD, world NED)."""
        x = np.empty(STATE_SIZE)
        self.write_state(x)
        rotation = x[6:15].reshape(3, 3)
        return RigidBodyState(position=x[0:3], velocity=x[3:6], rotation=rotation, angular_velocity=x[15:18])

    def write_state(self, out: NDArray[np.float64]) -> None:
        """Write the state into ``out`` (18,): ``[p (m), v (m/s)]`` world NED, R body FRD ->
        world NED (row-major), omega (rad/s) body FRD; the vector
        :meth:`~modular_vtol_allocator.control.controller.PoseController.update_state` takes
        (:func:`body_state`)."""
        _body_state(self._x, self._body_to_principal, self.principal_axes is not None, out)

    def kinetic_energy(self) -> float:
        """1/2 M |v|^2 + 1/2 omega . J omega (J)."""
        s = self.state()
        return 0.5 * self.mass * float(s.velocity @ s.velocity) + 0.5 * float(
            s.angular_velocity @ self.inertia @ s.angular_velocity
        )

    def angular_momentum_world(self) -> NDArray[np.float64]:
        """R J omega, world NED (kg m^2/s), (3,): conserved without torque."""
        s = self.state()
        return s.rotation @ (self.inertia @ s.angular_velocity)

    # ----- eq. (9) ------------------------------------------------------------------
    def step(self, wrench: Sequence[float], disturbance: DisturbanceFunction | None, t: float, dt: float) -> None:
        """Advance eq. (9) by ``dt`` (s) from time ``t`` (s) with one RKMK4 step.

        Args:
            wrench: ``[f_c (N); tau_c (N m)]``, 6 numbers, body FRD, held over the step.
            disturbance: ``t -> (f_d world NED, tau_d body FRD)``, evaluated at t,
                t + dt/2 and t + dt; None for none.

        Raises:
            DivergenceError: the new state is not finite (the old one is kept).
        """
        if disturbance is None:
            start = middle = end = _NO_DISTURBANCE
        else:
            start, middle, end = disturbance(t), disturbance(t + 0.5 * dt), disturbance(t + dt)
        fx, fy, fz, tx, ty, tz = wrench  # any sequence of 6 numbers; the kernel takes a tuple
        constants = (self._body_to_principal, self._inertia_moments, self.mass, self.gravity)
        if not rkmk4_step(self._x, (fx, fy, fz, tx, ty, tz), start, middle, end, *constants, dt):
            raise DivergenceError(f'state diverged at t = {t:.6g} s (non-finite)')

    def rest_on_ground(self, ground_z: float) -> bool:
        """Keep the centre of mass at or above the plane ``z = ground_z`` (NED, m); see
        :func:`rest_on_ground`. Returns whether the vehicle is in contact."""
        return bool(rest_on_ground(self._x, float(ground_z)))


@dataclass(frozen=True)
class GroundPlane:
    """An optional ground: the plane ``z = height`` in world NED (m); height 0 is the origin's level."""

    height: float = 0.0


class BodyArrays(NamedTuple):
    """What :func:`advance_plant` takes of a plant after its per-call scalars: the rigid
    body's and the actuators' state (updated in place) and constants, as named there."""

    state: NDArray[np.float64]
    body_to_principal: NDArray[np.float64]
    inertia_moments: Vector
    mass: float
    gravity: float
    dt: float
    inputs: NDArray[np.float64]
    target: NDArray[np.float64]
    lag: float
    vane_step: float
    lift: NDArray[np.float64]
    fa: NDArray[np.float64]
    wrench: NDArray[np.float64]
    applied: NDArray[np.float64]


class DisturbanceArrays(NamedTuple):
    """:func:`advance_plant`'s last arguments: the disturbance table, the set's last
    evaluation and the plant's :class:`~modular_vtol_sim.plant.disturbances.Phasors` of it."""

    items: NDArray[np.float64]
    term_bounds: NDArray[np.int64]
    sinusoids: NDArray[np.float64]
    last_evaluation: NDArray[np.float64]
    phasor_values: NDArray[np.float64]
    phasor_turn: NDArray[np.float64]
    phasor_grid_index: NDArray[np.int64]
    phasor_rotations: NDArray[np.int64]


@njit(
    'Tuple((int64, boolean, boolean))(int64, float64, int64, boolean, boolean, boolean, boolean, float64,'
    ' float64[::1], float64[:, ::1], UniTuple(float64, 3), float64, float64, float64, float64[::1], float64[::1],'
    ' float64, float64, float64[::1], float64[:, ::1], float64[::1], float64[::1], float64[:, ::1], int64[:, ::1],'
    ' float64[:, ::1], float64[::1], float64[:, ::1], float64[:, ::1], int64[::1], int64[::1])',
    cache=True,
    **ALLOCATION_FREE,
    inline='always',
)
def advance_plant(
    steps: int,
    start_time: float,
    first_step: int,
    settled: bool,
    on_ground: bool,
    disturbed: bool,
    ground: bool,
    ground_z: float,
    state: NDArray[np.float64],
    body_to_principal: NDArray[np.float64],
    inertia_moments: Vector,
    mass: float,
    gravity: float,
    dt: float,
    inputs: NDArray[np.float64],
    target: NDArray[np.float64],
    lag: float,
    vane_step: float,
    lift: NDArray[np.float64],
    fa: NDArray[np.float64],
    wrench: NDArray[np.float64],
    applied: NDArray[np.float64],
    items: NDArray[np.float64],
    term_bounds: NDArray[np.int64],
    sinusoids: NDArray[np.float64],
    last_evaluation: NDArray[np.float64],
    phasor_values: NDArray[np.float64],
    phasor_turn: NDArray[np.float64],
    phasor_grid_index: NDArray[np.int64],
    phasor_rotations: NDArray[np.int64],
) -> tuple[int, bool, bool]:
    """``steps`` plant steps of ``dt`` (s) in one call, in place: what :meth:`Plant.step` does.

    Step k starts at ``t = start_time + (first_step + k) dt``. Each step moves the
    actuators (:func:`~modular_vtol_sim.plant.actuators.actuator_step` on ``inputs``,
    ``target``, ``wrench``, with ``lag``, ``vane_step``, ``lift``, ``fa``, ``settled``),
    copies their wrench into ``applied`` (6,), evaluates the disturbance table (``items``,
    ``term_bounds``, ``sinusoids``, with its :class:`~modular_vtol_sim.plant.disturbances.Phasors`
    on the grid of half-steps from ``start_time``: ``phasor_*``;
    :func:`~modular_vtol_sim.plant.disturbances.stepped_wrench`)
    at t, t + dt/2, t + dt when ``disturbed`` (the value at t taken from
    ``last_evaluation``, ``[t, wrench]`` (7,), when the previous step ended there, and
    the one at t + dt left in it), takes one :func:`rkmk4_step` of ``state``
    (body constants as there) and, with a ``ground``, applies :func:`rest_on_ground` at
    ``ground_z``.

    Returns ``(steps done, settled, on_ground)``; fewer steps than asked when a step
    diverged (that step's state is not written).
    """
    start = middle = end = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    end_time = last_evaluation[0]
    if disturbed:
        end = (last_evaluation[1], last_evaluation[2], last_evaluation[3], last_evaluation[4], last_evaluation[5],
               last_evaluation[6])  # fmt: skip
    for k in range(steps):
        t = start_time + (first_step + k) * dt
        settled = actuator_step(inputs, target, lag, vane_step, lift, fa, wrench, settled)
        for r in range(6):
            applied[r] = wrench[r]
        if disturbed:
            grid = 2 * (first_step + k)  # half-steps from start_time
            # the table spelled out in each call: numba inlines no call that passes *args
            start = end if t == end_time else stepped_wrench(
                t, grid, items, term_bounds, sinusoids, phasor_values, phasor_turn, phasor_grid_index, phasor_rotations
            )  # fmt: skip
            middle = stepped_wrench(t + 0.5 * dt, grid + 1, items, term_bounds, sinusoids, phasor_values, phasor_turn,
                                    phasor_grid_index, phasor_rotations)  # fmt: skip
            end_time = t + dt
            end = stepped_wrench(end_time, grid + 2, items, term_bounds, sinusoids, phasor_values, phasor_turn,
                                 phasor_grid_index, phasor_rotations)  # fmt: skip
            last_evaluation[0] = end_time
            for r in range(6):
                last_evaluation[1 + r] = end[r]
        held = (wrench[0], wrench[1], wrench[2], wrench[3], wrench[4], wrench[5])
        if not rkmk4_step(state, held, start, middle, end, body_to_principal, inertia_moments, mass, gravity, dt):
            return k, settled, on_ground
        if ground:
            on_ground = rest_on_ground(state, ground_z)
    return steps, settled, on_ground


_advance_plant = entry_point(advance_plant)


class Plant:
    """The simulated vehicle: actuators (eq. 2 with the actual thrust), eq. (9), disturbances.

    Call sequence (what the sim node and the headless loop do)::

        plant = Plant(vehicle, dt=1e-3, actuators=ActuatorOptions(thrust_time_constant=0.02),
                      disturbances=DisturbanceSet([...]), initial_state=RigidBodyState.at_rest([0, 0, -1]))
        plant.set_commands(commands)        # (N, 4) [T, ax, ay, az]; held until replaced
        plant.step()                        # advance dt; plant.time += dt
        plant.advance(5)                    # 5 steps in one compiled call, as 5 step() calls
        plant.state                         # RigidBodyState (world NED, body FRD)
        plant.true_wrench                   # (6,) [f_c; tau_c] body FRD of the last step
        plant.disturbance_wrench_body       # (6,) [R^T f_d; tau_d] body FRD at plant.time
        plant.disturbances.set_runtime_wrench(force_ned, torque_frd)   # at run time
        plant.apply_event(AttachPayload(payload))   # now; or Plant(..., events=[ScheduledEvent(t, ...)])
        plant.events_applied                # [AppliedEvent(time, event, com_shift)]

    **Events** (:mod:`modular_vtol_sim.plant.events`) change the body or hold inputs in
    flight. A scheduled event is applied at the first step boundary at or after its time:
    :meth:`advance` stops its compiled call there, applies it and goes on, so a run in one
    call is the same as one step at a time. A body event (:meth:`change_body`) swaps in
    the new vehicle (mass, centre of mass, inertia, the module geometry psi_i, r_i, h_i
    about the new centre of mass, B_FA, the input box at the new T_hov) and the state that
    conserves linear and angular momentum (:mod:`modular_vtol_sim.plant.body_change`); the
    modules that stay keep their actuator states and failures, a docked module arrives at
    its own hover thrust (``T = M g``, vanes centred; see
    :meth:`~modular_vtol_sim.plant.actuators.ActuatorModel.for_changed_body`); the time runs on.
    A failure (:meth:`hold_inputs`) holds inputs from then on.

    **The odometry reference point is the centre of mass** (of the vehicle flown now):
    :attr:`state`'s position and velocity are those of the centre of mass, so they jump
    by :attr:`AppliedEvent.com_shift <modular_vtol_sim.plant.events.AppliedEvent.com_shift>`
    (world NED) when a part joins or leaves, while the structure's own points (``p + R
    (s - c)``, structure-frame s, centre of mass c) do not move.

    Args:
        vehicle: the vehicle (mass, inertia, B_FA, limits; payload included).
        dt: plant step (s).
        actuators: actuator options (lag, vane rate limit).
        disturbances: f_d (world NED) and tau_d (body FRD) as functions of time.
        ground: optional ground plane.
        initial_state: initial state; at rest at the origin by default.
        initial_inputs: (N, 4) initial actual module inputs; hover by default.
        events: events at their plant times (any order; equal times in the order given).

    Raises:
        ModelError: an event the vehicle flown at its time cannot take (a module out of
            range, no payload to let go, ...), when it is due.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        dt: float = DEFAULT_TIME_STEP,
        actuators: ActuatorOptions | None = None,
        disturbances: DisturbanceSet | None = None,
        ground: GroundPlane | None = None,
        initial_state: RigidBodyState | None = None,
        initial_inputs: ArrayLike | None = None,
        events: Sequence[ScheduledEvent] = (),
    ) -> None:
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f'dt must be finite and > 0, got {dt}')
        self.vehicle = vehicle
        self.dt = float(dt)
        self.body = RigidBody(vehicle.total_mass, vehicle.inertia, vehicle.gravity, initial_state)
        self.actuators = ActuatorModel(vehicle, actuators or ActuatorOptions(), initial_inputs)
        self.disturbances = disturbances if disturbances is not None else DisturbanceSet()
        self.ground = ground
        self.time = 0.0  # s, plant time
        self._start_time = 0.0
        self.steps = 0
        self.diverged = False
        self.on_ground = False
        self._applied = self.actuators.wrench.copy()  # [f_c; tau_c] (6,) of the last step
        self.body_arrays = self._body_arrays()
        self._table = self.disturbances.table
        self._disturbance_arrays = self._disturbance_state()
        #: Events not yet applied, in the order they fall due.
        self.pending_events: list[ScheduledEvent] = sorted(events, key=lambda scheduled: scheduled.time)
        #: The events applied so far, in order.
        self.events_applied: list[AppliedEvent] = []
        self._apply_due_events()

    def _body_arrays(self) -> BodyArrays:
        """What :func:`advance_plant` takes of the rigid body and the actuators now."""
        body, act = self.body, self.actuators
        return BodyArrays(
            body._x, body._body_to_principal, body._inertia_moments, body.mass, body.gravity, self.dt,
            act.flat_inputs, act.flat_target, *act.step_constants(self.dt), act.lift, act.fa, act.wrench,
            self._applied,
        )  # fmt: skip

    def _disturbance_state(self) -> DisturbanceArrays:
        """The table, the set's last evaluation and fresh phasors of the table on this plant's half-steps."""
        table, state = self._table, phasors(self._table, 0.5 * self.dt)
        return DisturbanceArrays(
            table.items, table.term_bounds, table.sinusoids, self.disturbances.last_evaluation, state.values,
            state.turn, state.grid_index, state.rotations,
        )  # fmt: skip

    def disturbance_arrays(self) -> DisturbanceArrays:
        """What :func:`advance_plant` takes of the disturbances, for the present table."""
        if self.disturbances.table is not self._table:  # a disturbance added or removed, or a new set
            self._table = self.disturbances.table
            self._disturbance_arrays = self._disturbance_state()
        return self._disturbance_arrays

    def set_commands(self, commands: ArrayLike) -> None:
        """Hold new module commands ``(N, 4) [T (N), alpha_x, alpha_y, alpha_z (rad)]``.

        Commands outside the input box are clipped (see :attr:`commands_clipped`).

        Raises:
            ValueError: wrong shape or non-finite; the previous commands stay in force.
        """
        self.actuators.set_commands(commands)

    @property
    def commands_clipped(self) -> bool:
        """Whether the held commands were outside the input box of eq. (4)."""
        return self.actuators.clipped

    def step(self, commands: ArrayLike | None = None) -> bool:
        """Advance by ``dt``; optionally set commands first. Returns False once diverged.

        After divergence the plant holds its last finite state and :attr:`diverged` is
        True; it never raises for it.
        """
        if commands is not None:
            self.set_commands(commands)
        return self.advance(1)

    def advance(self, steps: int) -> bool:
        """``steps`` steps of ``dt`` with the held commands, in one compiled call
        (:func:`advance_plant`) between two events, the same as that many :meth:`step`
        calls. The events that fall due are applied at their step boundaries, also at the
        one this call ends on, so :attr:`state` at an event's time is the state after it.
        False once diverged."""
        if self.diverged:
            return False
        end = self.steps + int(steps)
        while self.pending_events and (due := self._due_step(self.pending_events[0])) <= end:
            if not self._run(due - self.steps):
                return False
            self._apply_due_events()
        return self.steps == end or self._run(end - self.steps)

    def _run(self, steps: int) -> bool:
        """``steps`` steps in one compiled call; False (and :attr:`diverged`) when one diverged."""
        act, ground = self.actuators, self.ground
        disturbance = self.disturbance_arrays()
        done, act.settled, self.on_ground = _advance_plant(
            steps, self._start_time, self.steps, act.settled, self.on_ground, self.disturbances.active,
            ground is not None, 0.0 if ground is None else ground.height, *self.body_arrays, *disturbance,
        )  # fmt: skip
        self.steps += done
        self.time = self._start_time + self.steps * self.dt  # no accumulated round-off
        if done < steps:
            self.diverged = True
            return False
        return True

    # ----- events ---------------------------------------------------------------------
    def _due_step(self, scheduled: ScheduledEvent) -> int:
        """The step count (from :attr:`time` at the last reset) at which ``scheduled`` falls
        due: the first step boundary at or after its time."""
        steps = (scheduled.time - self._start_time) / self.dt
        return max(0, math.ceil(steps - EVENT_TIME_ROUNDING))

    def _apply_due_events(self) -> None:
        while self.pending_events and self._due_step(self.pending_events[0]) <= self.steps:
            self.apply_event(self.pending_events.pop(0).event)

    def apply_event(self, event: PlantEvent) -> AppliedEvent:
        """Apply ``event`` now (see the class docstring) and record it in :attr:`events_applied`.

        Raises:
            ModelError: the vehicle flown now cannot take it (nothing changes).
        """
        if isinstance(event, StopFan | StickVane):
            self.hold_inputs(event.held_inputs(self.vehicle))
            applied = AppliedEvent(self.time, event)
        else:
            change, previous = event.body_change(self.state, self.vehicle)
            self.change_body(change, previous)
            applied = AppliedEvent(self.time, event, change.com_shift.copy())
        self.events_applied.append(applied)
        return applied

    def change_body(self, change: BodyChange, previous: Sequence[int | None] | None = None) -> None:
        """Fly on as ``change.vehicle`` from ``change.state`` (a
        :class:`~modular_vtol_sim.plant.body_change.BodyChange`): new rigid body (mass,
        inertia, principal axes) and actuators (B_FA about the new centre of mass, the
        input box at the new T_hov) with the carried actuator states
        (:meth:`~modular_vtol_sim.plant.actuators.ActuatorModel.for_changed_body`), the
        same time, commands, disturbances and ground.

        Args:
            change: the vehicle and its state (world NED, body FRD) after the change.
            previous: ``previous[k]`` is the index before the change of module k after it,
                None for a module that joined; by default the modules stay as they are.
        """
        vehicle = change.vehicle
        if previous is None:
            previous = range(vehicle.n_modules)
        actuators = self.actuators.for_changed_body(vehicle, list(previous))
        self.body = RigidBody(vehicle.total_mass, vehicle.inertia, vehicle.gravity, change.state)
        self.vehicle, self.actuators = vehicle, actuators
        self.body_arrays = self._body_arrays()

    def hold_inputs(self, fixed: Mapping[int, float]) -> None:
        """Inputs ``4 i + j`` held at their values from now on, whatever is commanded (a
        failure, :meth:`~modular_vtol_sim.plant.actuators.ActuatorModel.fix_inputs`), with
        those held already."""
        self.actuators.fix_inputs({**self.actuators.fixed_mapping, **fixed})

    def run(self, duration: float) -> bool:
        """Step for ``duration`` (s) with the held commands; False once diverged."""
        return self.advance(int(round(duration / self.dt)))

    @property
    def state(self) -> RigidBodyState:
        """The current state (copy)."""
        return self.body.state()

    def reset(self, state: RigidBodyState | None = None, time: float = 0.0) -> None:
        """Restart at ``state`` (at rest at the origin by default), actuators at hover.

        The vehicle flown now stays, and so do the events not yet applied (due from
        their plant times on)."""
        self.body.set_state(state or RigidBodyState())
        self.actuators.reset()
        self.time = self._start_time = float(time)
        self.steps = 0
        self.diverged = False
        self._applied[:] = self.actuators.wrench
        self._disturbance_arrays = self._disturbance_state()  # a new time grid
        self._apply_due_events()

    @property
    def module_inputs(self) -> NDArray[np.float64]:
        """The actual inputs after lag and rate limit, (N, 4) [T (N), alpha (rad) x3]."""
        return self.actuators.inputs

    def write_state(self, out: NDArray[np.float64]) -> None:
        """Write the state vector into ``out`` (18,): see :meth:`RigidBody.write_state`."""
        self.body.write_state(out)

    @property
    def true_wrench(self) -> NDArray[np.float64]:
        """[f_c; tau_c] body FRD (N, N m) applied over the last step, from eq. (2) with the actual thrust."""
        return self._applied.copy()

    @property
    def disturbance_force_world(self) -> NDArray[np.float64]:
        """f_d at :attr:`time`, world NED (N), (3,)."""
        return np.array(self.disturbances.evaluate(self.time)[0:3])

    @property
    def disturbance_torque_body(self) -> NDArray[np.float64]:
        """tau_d at :attr:`time`, body FRD (N m), (3,)."""
        return np.array(self.disturbances.evaluate(self.time)[3:6])

    @property
    def disturbance_wrench_body(self) -> NDArray[np.float64]:
        """[R^T f_d; tau_d] at :attr:`time`, both body FRD (N, N m), (6,): for a body-frame message."""
        d = np.array(self.disturbances.evaluate(self.time))
        rot = self.body.state().rotation
        return np.concatenate([rot.T @ d[0:3], d[3:6]])
