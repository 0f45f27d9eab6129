"""Physics of the eq. (9) integrator: against solve_ivp, conservation, exact one-step answers, hover."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from modular_vtol_model import load_vehicle
from modular_vtol_model.model.frames import rotation_from_euler
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.vehicle import Payload
from modular_vtol_sim.plant.actuators import ActuatorOptions
from modular_vtol_sim.plant.disturbances import DisturbanceSet, SinusoidDisturbance, StepDisturbance
from modular_vtol_sim.plant.dynamics import DivergenceError, GroundPlane, Plant, RigidBody

#: solve_ivp reference tolerances (rtol 1e-10).
REFERENCE_RTOL = 1e-10
REFERENCE_ATOL = 1e-12
#: Required agreement of positions over 10 s of rich input (m).
POSITION_TOLERANCE = 1e-6
#: Required relative conservation of energy and angular momentum while tumbling.
CONSERVATION_TOLERANCE = 1e-8
#: One RK4 step is exact for polynomial motion of degree <= 4: round-off only.
ONE_STEP_TOLERANCE = 1e-13
#: Hover drift allowed over 10 s (m): the hover command cancels gravity to round-off.
HOVER_DRIFT_TOLERANCE = 1e-6
#: The step against the textbook RKMK4 below: the same method, so only round-off, which
#: grows along a tumbling trajectory (a few 1e-13 after thousands of steps).
SAME_METHOD_TOLERANCE = 1e-12

#: A full, non-diagonal inertia (kg m^2) and mass (kg) for the rigid-body tests.
INERTIA = np.array([[0.9, 0.05, -0.03], [0.05, 1.2, 0.08], [-0.03, 0.08, 1.7]])
MASS = 4.5
GRAVITY = 9.80665


def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _reference(y0, t0, t1, force, torque, disturbance, inertia):
    """Eq. (9) with R as 9 unconstrained entries, integrated by DOP853."""
    inv_j = np.linalg.inv(inertia)
    e3 = np.array([0.0, 0.0, 1.0])

    def rhs(t, y):
        rot = y[6:15].reshape(3, 3)
        w = y[15:18]
        d = np.array(disturbance(t))
        dv = GRAVITY * e3 + (rot @ force + d[:3]) / MASS
        dr = rot @ _skew(w)
        dw = inv_j @ (torque + d[3:] - np.cross(w, inertia @ w))
        return np.concatenate([y[3:6], dv, dr.ravel(), dw])

    sol = solve_ivp(rhs, (t0, t1), y0, method='DOP853', rtol=REFERENCE_RTOL, atol=REFERENCE_ATOL)
    assert sol.success
    return sol.y[:, -1]


def _textbook_rkmk4_step(y, t, dt, force, torque, disturbance, inertia):
    """One RKMK4 step of eq. (9) on ``y = [p, v, R (9), omega]`` in body FRD with the full J.

    The classical RK4 tableau on ``(p, v, theta, omega)`` with ``R = R_k exp(skew(theta))``
    and ``theta_dot = omega + 1/2 theta x omega + 1/12 theta x (theta x omega)``; the
    exponential map is scipy's, no principal axes.
    """
    rot_k = y[6:15].reshape(3, 3)
    inv_j = np.linalg.inv(inertia)

    def rates(time, x):
        v, theta, w = x[3:6], x[6:9], x[9:12]
        d = np.array(disturbance(time))
        dv = (
            GRAVITY * np.array([0.0, 0.0, 1.0])
            + (rot_k @ Rotation.from_rotvec(theta).as_matrix() @ force + d[:3]) / MASS
        )
        dtheta = w + 0.5 * np.cross(theta, w) + np.cross(theta, np.cross(theta, w)) / 12.0
        dw = inv_j @ (torque + d[3:] - np.cross(w, inertia @ w))
        return np.concatenate([v, dv, dtheta, dw])

    x = np.concatenate([y[0:6], np.zeros(3), y[15:18]])
    k1 = rates(t, x)
    k2 = rates(t + dt / 2, x + dt / 2 * k1)
    k3 = rates(t + dt / 2, x + dt / 2 * k2)
    k4 = rates(t + dt, x + dt * k3)
    x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    rot = rot_k @ Rotation.from_rotvec(x[6:9]).as_matrix()
    return np.concatenate([x[0:6], rot.ravel(), x[9:12]])


@pytest.mark.parametrize('inertia', [INERTIA, np.diag(np.diag(INERTIA))], ids=['full', 'principal'])
@pytest.mark.parametrize('dt', [1e-3, 2e-2], ids=['small-angle-series', 'rodrigues'])
def test_step_is_the_textbook_rkmk4_to_round_off_while_tumbling(inertia, dt):
    disturbances = DisturbanceSet(
        [SinusoidDisturbance(force=(1.5, -0.8, 2.0), torque=(0.3, -0.2, 0.25), frequency=1.3, phase=0.3)]
    )
    state = RigidBodyState(
        position=np.array([0.5, -0.2, -3.0]),
        velocity=np.array([0.3, -0.1, 0.2]),
        rotation=rotation_from_euler(0.2, -0.3, 1.0),
        angular_velocity=np.array([3.0, -4.0, 5.5]),  # |omega| dt: below the series bound at 1 ms, above at 20 ms
    )
    body = RigidBody(MASS, inertia, GRAVITY, state)
    y = np.concatenate([state.position, state.velocity, state.rotation.ravel(), state.angular_velocity])
    force, torque = np.array([0.8, -0.5, -MASS * GRAVITY]), np.array([0.05, -0.1, 0.08])
    steps = round(2.0 / dt)
    for k in range(steps):
        body.step((*force, *torque), disturbances.evaluate, k * dt, dt)
        y = _textbook_rkmk4_step(y, k * dt, dt, force, torque, disturbances.evaluate, inertia)
    s = body.state()
    for name, ours, expected in [
        ('position', s.position, y[0:3]),
        ('velocity', s.velocity, y[3:6]),
        ('rotation', s.rotation.ravel(), y[6:15]),
        ('omega', s.angular_velocity, y[15:18]),
    ]:
        np.testing.assert_allclose(ours, expected, rtol=0, atol=SAME_METHOD_TOLERANCE, err_msg=name)
    # it tumbled: omega turned in the body frame
    assert np.linalg.norm(s.angular_velocity - state.angular_velocity) > 0.5


def test_step_takes_any_sequence_of_numbers_and_keeps_the_state_on_divergence():
    body = RigidBody(MASS, INERTIA, GRAVITY, RigidBodyState(angular_velocity=np.array([0.2, -0.1, 0.3])))
    reference = RigidBody(MASS, INERTIA, GRAVITY, RigidBodyState(angular_velocity=np.array([0.2, -0.1, 0.3])))
    body.step([0, 0, -40, 1, 0, 0], None, 0.0, 0.01)  # a list of ints
    reference.step((0.0, 0.0, -40.0, 1.0, 0.0, 0.0), None, 0.0, 0.01)
    np.testing.assert_array_equal(body.state().rotation, reference.state().rotation)
    np.testing.assert_array_equal(body.state().velocity, reference.state().velocity)
    before = body.state()
    with pytest.raises(DivergenceError):
        body.step(np.array([0.0, 0.0, math.nan, 0.0, 0.0, 0.0]), None, 0.01, 0.01)
    after = body.state()
    for field in ('position', 'velocity', 'rotation', 'angular_velocity'):
        np.testing.assert_array_equal(getattr(after, field), getattr(before, field))


@pytest.mark.parametrize('inertia', [INERTIA, np.diag(np.diag(INERTIA))], ids=['full', 'principal'])
def test_matches_solve_ivp_over_ten_seconds_of_rich_input(inertia):
    rng = np.random.default_rng(5)
    disturbances = DisturbanceSet(
        [
            SinusoidDisturbance(force=(1.5, -0.8, 2.0), torque=(0.05, -0.04, 0.03), frequency=0.7, phase=0.3),
            SinusoidDisturbance(force=(-0.4, 0.9, 0.0), torque=(0.02, 0.03, -0.05), frequency=2.3),
        ]
    )
    state = RigidBodyState(
        position=np.array([0.5, -0.2, -3.0]),
        velocity=np.array([0.3, -0.1, 0.2]),
        rotation=rotation_from_euler(0.2, -0.3, 1.0),
        angular_velocity=np.array([0.8, -1.1, 1.5]),
    )
    body = RigidBody(MASS, inertia, GRAVITY, state)
    assert (body.principal_axes is None) == (inertia[0, 1] == 0.0)
    y = np.concatenate([state.position, state.velocity, state.rotation.ravel(), state.angular_velocity])
    dt, segment, t = 1e-3, 0.5, 0.0
    for _ in range(20):  # piecewise-constant wrench, new every 0.5 s
        force = np.array([0.0, 0.0, -MASS * GRAVITY]) + rng.normal(0.0, 2.0, 3)
        torque = rng.normal(0.0, 0.1, 3)
        for k in range(round(segment / dt)):
            body.step((*force, *torque), disturbances.evaluate, t + k * dt, dt)
        y = _reference(y, t, t + segment, force, torque, disturbances.evaluate, inertia)
        t += segment
    s = body.state()
    assert np.linalg.norm(s.position - y[0:3]) < POSITION_TOLERANCE
    assert np.linalg.norm(s.velocity - y[3:6]) < POSITION_TOLERANCE
    assert np.linalg.norm(s.rotation - y[6:15].reshape(3, 3)) < POSITION_TOLERANCE
    assert np.linalg.norm(s.rotation @ s.rotation.T - np.eye(3)) < 1e-12  # stays on SO(3)
    assert np.linalg.norm(s.position - np.array([0.5, -0.2, -3.0])) > 1.0  # it did move


def test_torque_free_tumbling_conserves_energy_and_angular_momentum():
    state = RigidBodyState(rotation=rotation_from_euler(0.4, 0.1, -0.7), angular_velocity=np.array([1.5, -0.7, 2.0]))
    body = RigidBody(MASS, INERTIA, 0.0, state)
    energy0, momentum0 = body.kinetic_energy(), body.angular_momentum_world()
    for k in range(10_000):  # 10 s at 1 ms
        body.step((0.0,) * 6, None, k * 1e-3, 1e-3)
    energy, momentum = body.kinetic_energy(), body.angular_momentum_world()
    assert abs(energy - energy0) / energy0 < CONSERVATION_TOLERANCE
    assert np.linalg.norm(momentum - momentum0) / np.linalg.norm(momentum0) < CONSERVATION_TOLERANCE
    # and it tumbled: omega is not constant in the body frame
    assert np.linalg.norm(body.state().angular_velocity - state.angular_velocity) > 0.1


def test_constant_force_over_one_step_matches_analytic():
    rot = rotation_from_euler(0.3, -0.2, 0.9)
    state = RigidBodyState(position=np.array([1.0, 2.0, -3.0]), velocity=np.array([0.5, -0.4, 0.1]), rotation=rot)
    body = RigidBody(MASS, INERTIA, GRAVITY, state)
    force, dt = np.array([1.0, -2.0, -30.0]), 0.01
    body.step((*force, 0.0, 0.0, 0.0), None, 0.0, dt)
    acc = GRAVITY * np.array([0.0, 0.0, 1.0]) + rot @ force / MASS
    s = body.state()
    np.testing.assert_allclose(s.velocity, state.velocity + acc * dt, rtol=0, atol=ONE_STEP_TOLERANCE)
    np.testing.assert_allclose(
        s.position, state.position + state.velocity * dt + 0.5 * acc * dt**2, rtol=0, atol=ONE_STEP_TOLERANCE
    )
    np.testing.assert_allclose(s.rotation, rot, rtol=0, atol=ONE_STEP_TOLERANCE)


def test_constant_torque_about_a_principal_axis_over_one_step_matches_analytic():
    inertia = np.diag([0.9, 1.2, 1.7])
    w0, torque, dt = 0.8, 0.05, 0.01
    # spin about z with thrust along z: R f_c keeps its direction, so v is analytic too
    body = RigidBody(MASS, inertia, GRAVITY, RigidBodyState(angular_velocity=np.array([0.0, 0.0, w0])))
    body.step((0.0, 0.0, -10.0, 0.0, 0.0, torque), None, 0.0, dt)
    s = body.state()
    alpha = torque / inertia[2, 2]
    angle = w0 * dt + 0.5 * alpha * dt**2
    np.testing.assert_allclose(s.angular_velocity, [0.0, 0.0, w0 + alpha * dt], rtol=0, atol=ONE_STEP_TOLERANCE)
    np.testing.assert_allclose(
        s.rotation, Rotation.from_rotvec([0, 0, angle]).as_matrix(), rtol=0, atol=ONE_STEP_TOLERANCE
    )
    acc_z = GRAVITY - 10.0 / MASS
    np.testing.assert_allclose(s.velocity, [0.0, 0.0, acc_z * dt], rtol=0, atol=ONE_STEP_TOLERANCE)


@pytest.mark.parametrize('name', ['planar3', 'planar2', 'stacked2', 'single'])
def test_hover_commands_hold_the_vehicle_still(vehicles_dir, name):
    vehicle = load_vehicle(vehicles_dir / f'{name}.yaml')
    plant = Plant(vehicle, initial_state=RigidBodyState.at_rest([0.0, 0.0, -2.0], yaw=0.4))
    hover = np.zeros((vehicle.n_modules, 4))
    hover[:, 0] = vehicle.hover_thrust
    plant.set_commands(hover)
    assert not plant.commands_clipped
    assert plant.run(10.0)
    s = plant.state
    assert np.linalg.norm(s.position - [0.0, 0.0, -2.0]) < HOVER_DRIFT_TOLERANCE
    assert np.linalg.norm(s.angular_velocity) < HOVER_DRIFT_TOLERANCE
    np.testing.assert_allclose(plant.true_wrench, vehicle.hover_wrench(), atol=1e-12)


def test_hover_with_payload_uses_total_mass_and_full_inertia(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml').with_payload(
        Payload(mass=0.6, position=np.array([0.0, 0.0, 0.2]))
    )
    plant = Plant(vehicle, initial_state=RigidBodyState.at_rest([0.0, 0.0, -1.0]))
    assert plant.body.mass == pytest.approx(5.1)
    np.testing.assert_allclose(plant.body.inertia, vehicle.inertia)
    plant.run(2.0)
    assert np.linalg.norm(plant.state.position - [0.0, 0.0, -1.0]) < HOVER_DRIFT_TOLERANCE


def test_world_force_disturbance_accelerates_as_eq9_says(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    push = StepDisturbance(force=(0.0, 0.9, 0.0), start=0.0)
    plant = Plant(vehicle, disturbances=DisturbanceSet([push]), initial_state=RigidBodyState.at_rest(yaw=1.0))
    plant.run(1.0)
    # hover thrust cancels gravity; f_d is world NED whatever the yaw: y = 1/2 a t^2
    expected = 0.5 * 0.9 / vehicle.total_mass
    np.testing.assert_allclose(plant.state.position[1], expected, rtol=1e-9)
    assert abs(plant.state.position[0]) < 1e-9
    np.testing.assert_allclose(plant.disturbance_force_world, [0.0, 0.9, 0.0])
    body = plant.disturbance_wrench_body
    np.testing.assert_allclose(body[:3], plant.state.rotation.T @ [0.0, 0.9, 0.0])


def test_ground_plane_stops_a_falling_vehicle(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'single.yaml')
    plant = Plant(vehicle, ground=GroundPlane(0.0), initial_state=RigidBodyState.at_rest([0.0, 0.0, -0.5]))
    plant.set_commands([[vehicle.hover_thrust - vehicle.module.thrust_range, 0.0, 0.0, 0.0]])
    plant.run(3.0)
    s = plant.state
    assert s.position[2] == 0.0 and plant.on_ground
    np.testing.assert_allclose(s.velocity, 0.0)
    # without the plane it keeps falling
    free = Plant(vehicle, initial_state=RigidBodyState.at_rest([0.0, 0.0, -0.5]))
    free.set_commands([[vehicle.hover_thrust - vehicle.module.thrust_range, 0.0, 0.0, 0.0]])
    free.run(3.0)
    assert free.state.position[2] > 1.0


def test_divergence_is_flagged_not_raised(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'single.yaml')
    plant = Plant(vehicle, disturbances=DisturbanceSet([StepDisturbance(torque=(1e300, 0.0, 0.0))]))
    steps = [plant.step() for _ in range(20)]
    assert plant.diverged and steps[-1] is False
    assert np.all(np.isfinite(plant.state.position))


def test_bad_commands_are_rejected_and_previous_ones_kept(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'planar2.yaml')
    plant = Plant(vehicle)
    good = np.tile([vehicle.hover_thrust + 0.5, 0.1, 0.0, 0.0], (2, 1))
    plant.set_commands(good)
    with pytest.raises(ValueError, match='NaN'):
        plant.set_commands(np.full((2, 4), math.nan))
    with pytest.raises(ValueError, match='shape'):
        plant.set_commands(np.zeros((3, 4)))
    plant.step()
    np.testing.assert_allclose(plant.module_inputs, good)


def test_runtime_disturbance_acts_from_the_next_step(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    plant = Plant(vehicle, actuators=ActuatorOptions())
    plant.run(0.5)
    plant.disturbances.set_runtime_wrench(force=(0.0, 0.0, -0.45))  # lift, world NED (N)
    v0 = plant.state.velocity[2]
    plant.run(1.0)
    assert plant.state.velocity[2] - v0 == pytest.approx(-0.45 / vehicle.total_mass, rel=1e-9)
    np.testing.assert_allclose(plant.disturbance_force_world, [0.0, 0.0, -0.45])


def _reference_actuators(inputs, target, lag, vane_step):
    """The actuator dynamics of plant/actuators.py's docstring, one step, in numpy."""
    new = inputs.copy()
    gap = target[:, 0] - inputs[:, 0]
    new[:, 0] = np.where(np.abs(gap) <= 1e-12, target[:, 0], inputs[:, 0] + gap * lag)
    new[:, 1:] = inputs[:, 1:] + np.clip(target[:, 1:] - inputs[:, 1:], -vane_step, vane_step)
    return new


def test_plant_is_actuators_then_eq9_with_disturbances_at_the_stage_times(vehicles_dir):
    """Plant.advance against its parts composed by hand: the actuator model in numpy, eq. (2)
    through the model's module_wrench and B_FA, and RigidBody.step evaluating the
    disturbances at its stage times, with commands every 5 steps and disturbances added
    and changed between calls (which must not reuse a stale value at a step's start)."""
    from modular_vtol_model.model.module import module_wrench
    from modular_vtol_sim.plant.disturbances import GustDisturbance

    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    tau, rate, dt = 0.02, 10.0, 1e-3
    gust = GustDisturbance(force_std=(0.3, 0.3, 0.15), torque_std=(0.02, 0.0, 0.01), seed=4, start=0.05)
    disturbances = DisturbanceSet([gust, SinusoidDisturbance(force=(0.2, 0.0, -0.1), frequency=3.0, end=0.2)])
    start = RigidBodyState.at_rest([0.0, 0.0, -1.0], yaw=0.3)
    plant = Plant(vehicle, dt, ActuatorOptions(tau, rate), disturbances, initial_state=start)
    body = RigidBody(vehicle.total_mass, vehicle.inertia, vehicle.gravity, start)
    lower, upper = vehicle.module_input_box()
    inputs = np.tile([vehicle.hover_thrust, 0.0, 0.0, 0.0], (3, 1))
    rng = np.random.default_rng(2)
    lag = 1.0 - math.exp(-dt / tau)
    for tick in range(60):
        commands = np.column_stack([vehicle.hover_thrust + rng.uniform(-2, 2, 3), rng.uniform(-0.5, 0.5, (3, 3))])
        if tick == 20:
            disturbances.add(StepDisturbance(force=(0.0, 0.4, 0.0), torque=(0.0, 0.01, 0.0)))
        if tick == 40:
            disturbances.set_runtime_wrench(force=(0.1, 0.0, 0.0))
        plant.set_commands(commands)
        assert plant.advance(5)
        target = np.clip(commands, lower, upper)
        for k in range(5):
            inputs = _reference_actuators(inputs, target, lag, rate * dt)
            wrench = vehicle.fa_matrix @ module_wrench(vehicle.module, inputs).reshape(-1)
            body.step(wrench, disturbances.evaluate, (5 * tick + k) * dt, dt)
        np.testing.assert_allclose(plant.module_inputs, inputs, rtol=0, atol=1e-12)
        np.testing.assert_allclose(plant.true_wrench, wrench, rtol=0, atol=1e-12)
    s, r = plant.state, body.state()
    assert plant.time == pytest.approx(0.3, abs=1e-15) and plant.steps == 300
    np.testing.assert_allclose(s.position, r.position, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.velocity, r.velocity, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.rotation, r.rotation, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.angular_velocity, r.angular_velocity, rtol=0, atol=1e-12)
    assert np.linalg.norm(s.position - start.position) > 1e-3  # the inputs and disturbances moved it


def test_advance_is_as_many_steps(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'single.yaml')

    def plant():
        return Plant(
            vehicle, actuators=ActuatorOptions(0.03, 4.0), ground=GroundPlane(0.0),
            disturbances=DisturbanceSet([SinusoidDisturbance(force=(0.5, 0.0, 0.3), torque=(0.0, 0.02, 0.0))]),
            initial_state=RigidBodyState.at_rest([0.0, 0.0, -0.05]),
        )  # fmt: skip

    bulk, single = plant(), plant()
    low = [[vehicle.hover_thrust - 1.0, 0.2, -0.1, 0.0]]  # sinks onto the ground
    for p in (bulk, single):
        p.set_commands(low)
    assert bulk.advance(700)
    for _ in range(700):
        assert single.step()
    assert bulk.on_ground and single.on_ground and bulk.time == single.time
    for field in ('position', 'velocity', 'rotation', 'angular_velocity'):
        np.testing.assert_array_equal(getattr(bulk.state, field), getattr(single.state, field))
    np.testing.assert_array_equal(bulk.true_wrench, single.true_wrench)


def test_write_state_is_the_state_in_body_axes_also_off_the_principal_axes(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml').with_payload(
        Payload(mass=0.8, position=np.array([0.15, -0.1, 0.2]))
    )
    state = RigidBodyState(
        position=np.array([0.1, 0.2, -1.0]), velocity=np.array([0.3, 0.0, -0.1]),
        rotation=rotation_from_euler(0.1, -0.2, 0.7), angular_velocity=np.array([0.4, -0.2, 0.9]),
    )  # fmt: skip
    plant = Plant(vehicle, initial_state=state)
    assert plant.body.principal_axes is not None  # J_m is not diagonal: kept internally in its principal axes
    vector = np.empty(18)
    plant.write_state(vector)  # the initial state back, in body FRD
    expected = np.concatenate([state.position, state.velocity, state.rotation.ravel(), state.angular_velocity])
    np.testing.assert_allclose(vector, expected, rtol=0, atol=1e-15)
    plant.run(0.05)
    plant.write_state(vector)
    rotation, omega = vector[6:15].reshape(3, 3), vector[15:18]
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-14)
    # R J omega is the same vector whichever body axes it is computed in: against the
    # integrator's own principal-axis state [..., R_p, omega_p] and diagonal J_p
    internal = plant.body._x
    principal = internal[6:15].reshape(3, 3) @ (np.array(plant.body._inertia_moments) * internal[15:18])
    np.testing.assert_allclose(rotation @ vehicle.inertia @ omega, principal, rtol=1e-13)
    p = plant.state
    np.testing.assert_array_equal(
        vector, np.concatenate([p.position, p.velocity, p.rotation.ravel(), p.angular_velocity])
    )
