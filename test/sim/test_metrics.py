"""Flight metrics: the one definition the loop, the phase figures and the runner share."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from modular_vtol_allocator.allocation.allocator import AllocationStatus
from modular_vtol_model.model import frames
from modular_vtol_sim.loop import metrics


def test_position_error_is_the_distance_per_sample() -> None:
    setpoint = np.array([1.0, -2.0, -1.0])
    positions = setpoint + np.array([[3.0, 4.0, 0.0], [0.0, 0.0, -2.0], [math.nan, 0.0, 0.0]])
    errors = metrics.position_error(positions, setpoint)
    assert errors.shape == (3,)
    assert errors[:2].tolist() == [5.0, 2.0] and math.isnan(errors[2])
    assert float(metrics.position_error(positions[0], setpoint)) == 5.0


@pytest.mark.parametrize('angle_deg', [0.0, 7.5, 45.0, 120.0])
def test_tilt_is_the_angle_of_body_z_from_world_z_in_either_frame_pair(angle_deg: float) -> None:
    axis = np.array([0.6, -0.8, 0.0])  # horizontal: tilts by exactly the rotation angle
    rotation = Rotation.from_rotvec(math.radians(angle_deg) * axis).as_matrix()  # body FRD -> world NED
    assert float(metrics.tilt_deg(rotation)) == pytest.approx(angle_deg, abs=1e-9)
    as_ros = frames.attitude_ned_frd_to_enu_flu(rotation)  # body FLU -> world ENU
    assert float(metrics.tilt_deg(as_ros)) == pytest.approx(angle_deg, abs=1e-9)
    yawed = frames.yaw_rotation(1.3) @ rotation  # heading does not tilt
    assert float(metrics.tilt_deg(yawed)) == pytest.approx(angle_deg, abs=1e-9)


def test_attitude_error_is_the_angle_from_the_setpoint_and_nan_when_not_finite() -> None:
    setpoint = frames.rotation_from_euler(0.0, 0.0, 0.4)
    stack = np.stack([setpoint, frames.rotation_from_euler(0.0, 0.0, 0.4 - 0.25), np.full((3, 3), math.nan)])
    errors = metrics.attitude_error_deg(stack, setpoint)
    assert errors.shape == (3,)
    assert errors[0] == pytest.approx(0.0, abs=1e-6)
    assert errors[1] == pytest.approx(math.degrees(0.25), abs=1e-9)
    assert math.isnan(errors[2])
    assert metrics.attitude_error_deg(setpoint, setpoint).shape == ()


def test_saturation_by_residual_and_its_fraction() -> None:
    requested = np.zeros((4, 6))
    achieved = requested.copy()
    achieved[1, 5] = 2 * metrics.SATURATION_TOLERANCE
    achieved[2, 0] = -3.0
    achieved[3, 2] = metrics.SATURATION_TOLERANCE / 2
    flags = metrics.saturated_by_residual(achieved, requested)
    assert flags.tolist() == [False, True, True, False]
    assert metrics.saturated_fraction(flags) == 0.5
    assert math.isnan(metrics.saturated_fraction([]))
    assert metrics.saturated_fraction([], empty=0.0) == 0.0


def test_the_saturated_status_is_the_allocators() -> None:
    assert metrics.SATURATED_STATUS == AllocationStatus.SATURATED


def _intervals_sample_by_sample(time: np.ndarray, saturated: np.ndarray) -> list[list[float]]:
    """The spans walked one sample at a time: opened on a saturated sample, closed on
    the next unsaturated one, or on the last sample."""
    spans: list[list[float]] = []
    for k, flag in enumerate(saturated):
        if flag and (not spans or spans[-1][1] != -1.0):
            spans.append([float(time[k]), -1.0])
        elif not flag and spans and spans[-1][1] == -1.0:
            spans[-1][1] = float(time[k])
    if spans and spans[-1][1] == -1.0:
        spans[-1][1] = float(time[-1])
    return spans


@pytest.mark.parametrize('samples', [0, 1, 2, 5, 200])
def test_saturated_intervals_open_on_a_saturated_sample_and_close_on_the_next_clear_one(samples: int) -> None:
    rng = np.random.default_rng(samples)
    for _ in range(50):
        time = np.cumsum(rng.uniform(0.001, 0.01, samples))
        saturated = rng.uniform(size=samples) < rng.uniform()
        assert metrics.saturated_intervals(time, saturated) == _intervals_sample_by_sample(time, saturated)
    assert metrics.saturated_intervals([0.0, 1.0, 2.0], [True, True, True]) == [[0.0, 2.0]]
    assert metrics.saturated_intervals([0.0, 1.0, 2.0], [False, True, False]) == [[1.0, 2.0]]
