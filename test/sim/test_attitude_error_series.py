"""The summary's attitude error on a whole series at once: the controller's angle of
R*^T R sample for sample, the rotation angle scipy gives, NaN where not finite."""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from modular_vtol_allocator.control.controller import rotation_angle
from modular_vtol_sim.loop.metrics import attitude_error_deg


def test_a_series_is_the_controllers_angle_and_scipys():
    rng = np.random.default_rng(3)
    setpoint = Rotation.from_rotvec([0.1, -0.3, 0.7]).as_matrix()
    rotations = Rotation.random(500, random_state=rng).as_matrix().reshape(5, 100, 3, 3)  # any leading shape
    errors = attitude_error_deg(rotations, setpoint)
    assert errors.shape == (5, 100)
    controller = np.degrees([rotation_angle(r, setpoint) for r in rotations.reshape(-1, 3, 3)]).reshape(5, 100)
    # the same formula, the trace summed in the same order; numpy's vectorised arccos (its
    # AVX-512 kernel where the CPU has one) may differ from libm's acos by an ulp
    np.testing.assert_allclose(errors, controller, rtol=4 * np.finfo(float).eps, atol=0)
    relative = Rotation.from_matrix(setpoint).inv() * Rotation.from_matrix(rotations.reshape(-1, 3, 3))
    np.testing.assert_allclose(errors.ravel(), np.degrees(relative.magnitude()), rtol=0, atol=1e-5)
    assert errors.max() > 150.0 and errors.min() < 30.0  # the whole range was checked


def test_an_attitude_that_is_not_finite_is_nan_without_warnings():
    series = np.stack([np.eye(3)] * 4)
    series[1, 0, 0] = math.nan
    series[2, 2, 1] = math.inf
    series[3] = -math.inf
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        errors = attitude_error_deg(series, np.eye(3))
    assert errors[0] == 0.0 and np.isnan(errors[1:]).all()
