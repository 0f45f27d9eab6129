"""Actuator model: clipping to eq. (4), thrust lag, vane rate limit, eq. (2) with the actual thrust."""

from __future__ import annotations

import math

import numpy as np
import pytest

from modular_vtol_model import load_vehicle
from modular_vtol_sim.plant.actuators import ActuatorModel, ActuatorOptions

#: Round-off on wrenches of ~10-50 N.
WRENCH_TOLERANCE = 1e-12


@pytest.fixture
def planar3(vehicles_dir):
    return load_vehicle(vehicles_dir / 'planar3.yaml')


def _commands(vehicle, thrust, vanes=(0.0, 0.0, 0.0)):
    return np.tile([thrust, *vanes], (vehicle.n_modules, 1))


def test_commands_are_clipped_to_the_input_box(planar3):
    act = ActuatorModel(planar3)
    lower, upper = planar3.module_input_box()
    act.set_commands(_commands(planar3, planar3.hover_thrust + 5.0, (0.9, -0.9, 0.1)))
    assert act.clipped
    act.advance(1e-3)
    np.testing.assert_allclose(act.inputs[0], [upper[0], upper[1], lower[2], 0.1])
    act.set_commands(_commands(planar3, planar3.hover_thrust + 1.0, (0.3, -0.3, 0.1)))
    assert not act.clipped


def test_module_wrench_uses_the_actual_thrust_not_k_of_t_hov(planar3):
    act = ActuatorModel(planar3)
    m = planar3.module
    thrust, vanes = planar3.hover_thrust + 1.1, (0.3, -0.2, 0.35)
    act.set_commands(_commands(planar3, thrust, vanes))
    wrench = act.advance(1e-3)
    w_i = np.array(
        [thrust, m.k_lift * vanes[0] * thrust, m.k_lift * vanes[1] * thrust, m.k_lift_yaw * vanes[2] * thrust]
    )
    np.testing.assert_allclose(act.module_wrenches(), np.tile(w_i, 3), rtol=0, atol=WRENCH_TOLERANCE)
    np.testing.assert_allclose(wrench, planar3.fa_matrix @ np.tile(w_i, 3), rtol=0, atol=WRENCH_TOLERANCE)
    # the allocator's linear model K(T_hov) u differs by kL alpha (T - T_hov)
    linear = m.gain(planar3.hover_thrust) @ np.array([thrust, *vanes])
    assert w_i[1] - linear[1] == pytest.approx(m.k_lift * vanes[0] * 1.1, rel=1e-12)


def test_first_order_thrust_lag_is_exact(planar3):
    tau, dt = 0.02, 1e-3
    act = ActuatorModel(planar3, ActuatorOptions(thrust_time_constant=tau))
    t0, tc = planar3.hover_thrust, planar3.hover_thrust + 1.0
    act.set_commands(_commands(planar3, tc))
    for _ in range(10):
        act.advance(dt)
    expected = tc + (t0 - tc) * math.exp(-10 * dt / tau)
    np.testing.assert_allclose(act.inputs[:, 0], expected, rtol=1e-13)
    for _ in range(2000):
        act.advance(dt)
    assert np.all(act.inputs[:, 0] == tc)  # settled exactly


def test_vane_rate_limit(planar3):
    rate, dt = 5.0, 1e-3
    act = ActuatorModel(planar3, ActuatorOptions(vane_rate_limit=rate))
    act.set_commands(_commands(planar3, planar3.hover_thrust, (0.3, -0.1, 0.0)))
    act.advance(dt)
    np.testing.assert_allclose(act.inputs[:, 1:], [[rate * dt, -rate * dt, 0.0]] * 3, rtol=1e-12)
    for _ in range(100):  # 0.3 rad at 5 rad/s takes 60 ms
        act.advance(dt)
    np.testing.assert_allclose(act.inputs[:, 1:], [[0.3, -0.1, 0.0]] * 3, rtol=0, atol=1e-15)


def test_starts_at_hover_with_the_hover_wrench(planar3):
    act = ActuatorModel(planar3)
    np.testing.assert_allclose(act.body_wrench(), planar3.hover_wrench(), atol=WRENCH_TOLERANCE)


@pytest.mark.parametrize('bad', [np.full((3, 4), np.inf), np.zeros((2, 4)), np.zeros(12)])
def test_bad_commands_raise_and_keep_the_previous(planar3, bad):
    act = ActuatorModel(planar3)
    before = act.target.copy()
    with pytest.raises(ValueError, match='NaN or Inf|shape'):
        act.set_commands(bad)
    np.testing.assert_array_equal(act.target, before)


@pytest.mark.parametrize(
    ('kwargs', 'match'),
    [({'thrust_time_constant': -0.1}, 'thrust_time_constant'), ({'vane_rate_limit': 0.0}, 'vane_rate_limit')],
)
def test_bad_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ActuatorOptions(**kwargs)


def test_fixed_inputs_hold_a_stopped_fan_whatever_is_commanded():
    from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring

    vehicle = ring(PROTOTYPE_MODULE, 3, 0.7)
    model = ActuatorModel(vehicle)
    model.fix_inputs({4: 0.0, 5: 0.0, 6: 0.0, 7: 0.0})  # module 1 stopped
    commands = np.tile([vehicle.hover_thrust + 1.0, 0.3, -0.3, 0.2], (3, 1))
    model.set_commands(commands)
    model.advance(1e-3)
    wrenches = model.module_wrenches().reshape(3, 4)
    np.testing.assert_array_equal(model.inputs[1], [0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(wrenches[1], [0.0, 0.0, 0.0, 0.0])  # no thrust, so no vane force (eq. 2)
    assert wrenches[0][0] == pytest.approx(vehicle.hover_thrust + 1.0)
    with pytest.raises(ValueError, match='fixed input 12'):
        model.fix_inputs({12: 0.0})
    model.fix_inputs({})
    model.set_commands(commands)
    model.advance(1e-3)
    assert model.inputs[1][0] == pytest.approx(vehicle.hover_thrust + 1.0)
