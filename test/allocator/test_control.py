"""Pose controller core: hover output, FA keeps attitude, VT tilts, SO(3) error, anti-windup, gains file."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from modular_vtol_allocator.control.controller import (
    DEFAULT_GAINS,
    ControllerGains,
    ControlMode,
    PoseController,
    PoseSetpoint,
    attitude_error,
    gains_from_parameters,
    gains_to_parameters,
    load_controller_gains,
    rotation_angle,
    select_mode,
    thrust_attitude,
)
from modular_vtol_model import load_vehicle
from modular_vtol_model.errors import ConfigError, ModelError

PARAMS = Path(__file__).resolve().parents[2] / 'config' / 'params' / 'controller.yaml'
#: Round-off on wrenches of ~50 N.
WRENCH_TOLERANCE = 1e-10


def _rx(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


@pytest.fixture
def planar3(vehicles_dir):
    return load_vehicle(vehicles_dir / 'planar3.yaml')


@pytest.fixture
def planar2(vehicles_dir):
    return load_vehicle(vehicles_dir / 'planar2.yaml')


def test_select_mode_by_rank(planar3, planar2, vehicles_dir):
    assert select_mode(planar3) is ControlMode.FULLY_ACTUATED
    assert select_mode(planar2) is ControlMode.VECTORED_THRUST
    assert select_mode(planar3, 'vt') is ControlMode.VECTORED_THRUST
    with pytest.raises(ModelError, match='rank B_FA = 6'):
        select_mode(planar2, 'fa')
    with pytest.raises(ModelError, match='unknown control mode'):
        select_mode(planar3, 'hover')


@pytest.mark.parametrize('mode', list(ControlMode))
def test_at_the_setpoint_the_output_is_the_hover_wrench(planar3, mode):
    ctrl = PoseController(planar3, mode)
    sp = PoseSetpoint.level([1.0, 2.0, -3.0], yaw=0.7)
    w = ctrl.update(sp.position, np.zeros(3), sp.rotation, np.zeros(3), sp, 0.005)
    np.testing.assert_allclose(w, planar3.hover_wrench(), atol=WRENCH_TOLERANCE)


def test_fa_makes_lateral_force_and_keeps_attitude_level(planar3):
    ctrl = PoseController(planar3, ControlMode.FULLY_ACTUATED)
    sp = PoseSetpoint.level([0.0, 0.0, -1.0])
    w = ctrl.update([0.0, 0.1, -1.0], np.zeros(3), np.eye(3), np.zeros(3), sp, 0.005)
    m, g = planar3.total_mass, DEFAULT_GAINS
    expected_fy = -m * (g.position_kp[1] * 0.1 + g.position_ki[1] * 0.1 * 0.005)
    assert w[1] == pytest.approx(expected_fy, rel=1e-12)
    np.testing.assert_allclose(w[3:], 0.0, atol=WRENCH_TOLERANCE)  # no tilt asked
    np.testing.assert_allclose(ctrl.desired_rotation, np.eye(3))


def test_vt_tilts_towards_the_force_and_makes_no_lateral_force(planar2):
    ctrl = PoseController(planar2, ControlMode.VECTORED_THRUST)
    sp = PoseSetpoint.level([0.0, 0.0, -1.0])
    w = ctrl.update([0.0, 0.1, -1.0], np.zeros(3), np.eye(3), np.zeros(3), sp, 0.005)
    assert w[0] == 0.0 and w[1] == 0.0
    rd = ctrl.desired_rotation
    thrust_dir = -rd[:, 2]  # thrust acts along -body z
    assert thrust_dir[1] < 0  # pushes back towards y = 0
    # thrust direction is parallel to the desired world force M (a - g e3)
    a = -DEFAULT_GAINS.position_kp[1] * 0.1 - DEFAULT_GAINS.position_ki[1] * 0.1 * 0.005
    force = planar2.total_mass * np.array([0.0, a, -planar2.gravity])
    np.testing.assert_allclose(thrust_dir, force / np.linalg.norm(force), atol=1e-12)
    assert w[3] < 0  # roll torque about body x to tilt that way (y force needs a roll of -)
    assert w[2] == pytest.approx(force @ np.eye(3)[:, 2], rel=1e-12)


def test_thrust_attitude_limits_the_tilt_and_keeps_the_yaw():
    rd = thrust_attitude([50.0, 0.0, -10.0], yaw=0.3, max_tilt=0.35)
    assert math.acos(rd[2, 2]) == pytest.approx(0.35, rel=1e-12)
    assert rd[1, 2] == pytest.approx(0.0, abs=1e-15) and rd[0, 2] < 0  # tilted along x
    np.testing.assert_allclose(rd.T @ rd, np.eye(3), atol=1e-14)
    level = thrust_attitude([0.0, 0.0, -10.0], yaw=0.3, max_tilt=0.35)
    assert math.atan2(level[1, 0], level[0, 0]) == pytest.approx(0.3)


def test_attitude_error_and_torque_sign(planar3):
    e = attitude_error(_rx(0.1), np.eye(3))
    np.testing.assert_allclose(e, [math.sin(0.1), 0.0, 0.0], atol=1e-15)
    assert rotation_angle(_rx(0.1), np.eye(3)) == pytest.approx(0.1)
    ctrl = PoseController(planar3, ControlMode.FULLY_ACTUATED)
    sp = PoseSetpoint.level([0.0, 0.0, -1.0])
    w = ctrl.update(sp.position, np.zeros(3), _rx(0.1), np.zeros(3), sp, 0.005)
    expected = -planar3.inertia[0, 0] * DEFAULT_GAINS.attitude_kp[0] * math.sin(0.1)
    assert w[3] == pytest.approx(expected, rel=1e-12)


def test_integral_freezes_while_saturated_and_is_bounded(planar3):
    ctrl = PoseController(planar3, ControlMode.FULLY_ACTUATED)
    sp = PoseSetpoint.level([0.0, 0.0, -1.0])
    args = ([1.0, 0.0, -1.0], np.zeros(3), np.eye(3), np.zeros(3), sp, 0.01)
    ctrl.update(*args)
    assert ctrl.integral[0] == pytest.approx(0.01)
    ctrl.update(*args, saturated=True)
    assert ctrl.integral[0] == pytest.approx(0.01)  # frozen
    for _ in range(10_000):
        ctrl.update(*args)
    bound = DEFAULT_GAINS.integral_limit[0] / DEFAULT_GAINS.position_ki[0]
    assert ctrl.integral[0] == pytest.approx(bound)
    ctrl.reset()
    assert np.all(ctrl.integral == 0.0)


def test_non_finite_input_is_rejected_and_leaves_the_integral(planar3):
    ctrl = PoseController(planar3, ControlMode.FULLY_ACTUATED)
    sp = PoseSetpoint.level([0.0, 0.0, -1.0])
    with pytest.raises(ValueError, match='NaN or Inf'):
        ctrl.update([math.nan, 0.0, 0.0], np.zeros(3), np.eye(3), np.zeros(3), sp, 0.01)
    with pytest.raises(ValueError, match='dt'):
        ctrl.update(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3), sp, 0.0)
    assert np.all(ctrl.integral == 0.0)


def test_the_parameter_file_holds_the_default_gains():
    gains = load_controller_gains(PARAMS)
    assert gains_to_parameters(gains) == gains_to_parameters(DEFAULT_GAINS)
    assert gains_to_parameters(gains) == yaml.safe_load(PARAMS.read_text())


def test_parameter_forms():
    inner = {'position': {'kp': [1.0, 2.0, 3.0]}, 'attitude.kd': 7.0, 'rate': 100.0, 'use_sim_time': True}
    for form in (inner, {'ros__parameters': inner}, {'controller_node': {'ros__parameters': inner}}):
        g = gains_from_parameters(form)
        assert g.position_kp.tolist() == [1.0, 2.0, 3.0] and g.attitude_kd.tolist() == [7.0] * 3 and g.rate == 100.0
        assert g.position_ki.tolist() == DEFAULT_GAINS.position_ki.tolist()
    assert isinstance(gains_from_parameters({}), ControllerGains)


@pytest.mark.parametrize(
    ('params', 'field', 'problem'),
    [
        ({'position.kq': 1.0}, 'position.kq', 'unknown parameter'),
        ({'position.kp': [1.0, 2.0]}, 'position.kp', 'one number or 3'),
        ({'position.kp': [1.0, -2.0, 1.0]}, r'position.kp\[1\]', '>= 0'),
        ({'rate': 0.0}, 'rate', '> 0'),
        ({'rate': 'fast'}, 'rate', 'must be a number'),
        ({'mode': 'hover'}, 'mode', 'auto, fa or vt'),
        ({'max_tilt': 2.0}, 'max_tilt', 'below pi/2'),
    ],
)
def test_bad_parameters(params, field, problem):
    with pytest.raises(ConfigError, match=rf'^gains.yaml: {field}: .*{problem}'):
        gains_from_parameters(params, source='gains.yaml')


def test_missing_parameter_file(tmp_path):
    with pytest.raises(ConfigError, match='no such file'):
        load_controller_gains(tmp_path / 'none.yaml')
