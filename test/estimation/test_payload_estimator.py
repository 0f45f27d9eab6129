"""The payload estimator: a pick-up in closed-loop hover on planar3, excited open-loop
flight, what is observable, the assumptions' re-check and bad input.

The pick-up happens mid-flight (``HoverLoop.pick_up``: the plant picks up the payload at
rest, ``Plant.apply_event``). planar3's thrust box (T_hov +- 1.2 N per module)
cannot lift 0.5 kg more (3.6 N < 4.9 N), so for that payload the controller and allocator
are switched at the pick-up to the nominal geometry carrying the payload's mass at the
nominal centre of mass (T_hov and thrust box at the loaded hover thrust; B_FA, centre of
mass and inertia nominal: where the payload sits is unknown to them). A 0.2 kg payload,
within the margin, is also flown with the nominal controller and allocator throughout.
The estimator always starts at t = 0 with the nominal vehicle and sees only odometry and
the allocator's achieved wrench.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from hover_loop import PLANAR3, convergence_time, fly_pick_up, shifted  # noqa: E402

from modular_vtol_allocator.estimation.payload import (  # noqa: E402
    PayloadEstimate,
    PayloadEstimator,
    PayloadEstimatorOptions,
)
from modular_vtol_model.errors import ModelError  # noqa: E402
from modular_vtol_model.model.module import module_wrench  # noqa: E402
from modular_vtol_model.model.state import RigidBodyState  # noqa: E402
from modular_vtol_model.model.vehicle import Payload  # noqa: E402
from modular_vtol_sim.plant.dynamics import Plant  # noqa: E402

PICK_UP_TIME = 1.0  # s of nominal hover first, then 4 s with the payload

#: The requirement: converged within 2 s of the pick-up, then within 5 % in mass and 2 cm
#: in lateral position.
CONVERGENCE_LIMIT = 2.0
MASS_TOLERANCE = 0.05
LATERAL_TOLERANCE = 0.02


def picked_up(mass: float, offset: np.ndarray, controller_knows_mass: bool) -> list[PayloadEstimate]:
    """The estimates of a pick-up flight that kept hovering."""
    estimates, loop = fly_pick_up(mass, offset, controller_knows_mass, pick_up_time=PICK_UP_TIME)
    assert loop.position_error() < 0.2
    return estimates


def check_pick_up(estimates: list[PayloadEstimate], mass: float, offset: np.ndarray) -> float:
    """Assert the requirement against the true payload; return the convergence time."""
    converged_after = convergence_time(estimates, PICK_UP_TIME)
    assert converged_after <= CONVERGENCE_LIMIT  # nan (the flag never dropped: change unnoticed) fails too
    settled = [e for e in estimates if e.time >= PICK_UP_TIME + converged_after]
    masses = np.array([e.mass for e in settled])
    lateral = np.array([e.offset[:2] for e in settled])
    assert np.all(np.abs(masses - mass) <= MASS_TOLERANCE * mass)
    assert np.all(np.linalg.norm(lateral - offset[:2], axis=1) <= LATERAL_TOLERANCE)
    return converged_after


@pytest.mark.parametrize('offset', [np.array([0.05, 0.0, 0.0]), np.array([0.0, -0.05, 0.0])], ids=['x', 'y'])
def test_half_kilogram_pick_up_converges_within_two_seconds(offset: np.ndarray) -> None:
    estimates = picked_up(0.5, offset, controller_knows_mass=True)
    check_pick_up(estimates, 0.5, offset)
    final = estimates[-1]
    # hover: mass and lateral offset observable, the height along the thrust axis not
    assert final.observable == (True, True, True, False)
    assert final.detected and final.converged
    # the re-check of Assumptions 1-2 (eqs. 15, 20) matches the true loaded vehicle's
    truth = PLANAR3.with_payload(Payload(0.5, PLANAR3.center_of_mass + offset))
    assert final.assumption1() == truth.assumption1() is False
    assert final.assumption2() == truth.assumption2() is False
    expected_shift = truth.center_of_mass - PLANAR3.center_of_mass
    assert np.allclose(final.center_of_mass_shift, expected_shift, atol=5e-4)


def test_mass_unknown_to_the_controller() -> None:
    """0.2 kg (inside planar3's thrust margin) with the nominal controller and allocator
    throughout: the vehicle sags (~0.1 m), the estimator converges all the same."""
    offset = np.array([0.0, 0.05, 0.0])
    check_pick_up(picked_up(0.2, offset, controller_knows_mass=False), 0.2, offset)


def test_height_along_the_thrust_axis_stays_at_the_prior_in_hover() -> None:
    """A payload 10 cm below the centre of mass: in hover its height is not observable,
    the estimate keeps the prior height (0), the rest converges as before."""
    offset = np.array([0.05, 0.0, 0.10])
    estimates = picked_up(0.5, offset, controller_knows_mass=True)
    check_pick_up(estimates, 0.5, offset)
    final = estimates[-1]
    assert not final.observable[3]
    assert abs(final.offset[2]) < 0.005  # the prior's 0, not the true 0.10 m


def excited_flight(estimator: PayloadEstimator, payload: Payload, duration: float = 3.0) -> PayloadEstimate:
    """Open-loop flight of planar3 loaded with ``payload``: hover thrusts plus sinusoids on
    every thrust and vane (tumbling, lateral vane forces). The estimator gets the nominal
    centre of mass's odometry and the modules' wrench about it (eq. 2 through the nominal
    B_FA), so the data are exact up to the payload's own inertia."""
    loaded = PLANAR3.with_payload(payload)
    plant = Plant(loaded, dt=1e-3)
    hover = np.tile([loaded.hover_thrust, 0.0, 0.0, 0.0], (3, 1))
    offset = PLANAR3.center_of_mass - loaded.center_of_mass  # nominal minus loaded centre of mass, body FRD
    phase = np.arange(3.0)
    estimate = estimator.estimate
    for k in range(int(round(duration / 0.005))):
        t = 0.005 * k
        commands = hover.copy()
        commands[:, 0] += np.sin(2 * np.pi * np.array([1.3, 0.7, 1.9]) * t)
        commands[:, 1] = 0.3 * np.sin(2 * np.pi * 0.9 * t + phase)
        commands[:, 2] = 0.3 * np.sin(2 * np.pi * 1.7 * t + phase)
        odometry = shifted(plant.state, offset)
        wrench = PLANAR3.fa_matrix @ module_wrench(PLANAR3.module, commands).reshape(-1)
        estimate = estimator.update(t, odometry, wrench)
        plant.set_commands(commands)
        assert plant.advance(5)
    return estimate


def test_excited_flight_makes_every_parameter_observable() -> None:
    """With angular and lateral excitation and a weak height prior, the height becomes
    observable and all four parameters are recovered."""
    offset = np.array([0.03, -0.04, 0.08])
    estimator = PayloadEstimator(PLANAR3, PayloadEstimatorOptions(prior_height_moment_std=1.0))
    estimate = excited_flight(estimator, Payload(0.5, PLANAR3.center_of_mass + offset))
    assert estimate.observable == (True, True, True, True)
    assert abs(estimate.mass - 0.5) < 0.005
    assert np.allclose(estimate.offset[:2], offset[:2], atol=1e-3)
    assert abs(estimate.offset[2] - offset[2]) < 0.01  # the payload's own inertia is left out


def test_no_payload_is_not_detected() -> None:
    estimate = excited_flight(PayloadEstimator(PLANAR3), Payload(1e-9, PLANAR3.center_of_mass.copy()))
    assert not estimate.detected
    assert abs(estimate.mass) < 0.005
    assert estimate.payload is None
    assert estimate.vehicle.total_mass == PLANAR3.total_mass


def test_a_known_payload_is_combined_with_the_estimate() -> None:
    known = Payload(1.0, PLANAR3.center_of_mass + np.array([0.0, 0.0, 0.2]))
    carrying = PLANAR3.with_payload(known)
    estimator = PayloadEstimator(carrying)
    g = carrying.gravity
    hover = [0, 0, -(carrying.total_mass + 0.4) * g, -0.04 * g, 0, 0]  # 0.4 kg more at y = +0.1 m
    for k in range(300):
        estimate = estimator.update(k * 0.005, RigidBodyState(), hover)
    assert estimate.payload is not None
    total = Payload(1.4, (known.mass * known.position + 0.4 * (carrying.center_of_mass + [0, 0.1, 0])) / 1.4)
    assert estimate.payload.mass == pytest.approx(total.mass, abs=1e-4)
    assert np.allclose(estimate.payload.position, total.position, atol=1e-4)


@pytest.mark.parametrize(
    ('time', 'state', 'wrench'),
    [
        (0.01, RigidBodyState(velocity=np.array([np.nan, 0.0, 0.0])), np.zeros(6)),
        (0.01, RigidBodyState(), [0.0] * 5),
        (0.01, RigidBodyState(), [0.0, 0.0, np.inf, 0.0, 0.0, 0.0]),
        (0.0, RigidBodyState(), np.zeros(6)),  # not after the previous sample
    ],
    ids=['nan-velocity', 'short-wrench', 'inf-wrench', 'time-not-increasing'],
)
def test_bad_input_is_refused_and_changes_nothing(time: float, state: RigidBodyState, wrench: object) -> None:
    estimator = PayloadEstimator(PLANAR3)
    hover = PLANAR3.hover_wrench()
    estimator.update(0.0, RigidBodyState(), hover)
    before = estimator.estimate
    with pytest.raises(ModelError):
        estimator.update(time, state, wrench)  # type: ignore[arg-type]
    after = estimator.update(0.005, RigidBodyState(), hover)
    assert before.mass == pytest.approx(0.0, abs=1e-9) and after.mass == pytest.approx(0.0, abs=1e-6)
