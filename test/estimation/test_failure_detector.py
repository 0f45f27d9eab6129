"""The fault detector: a stopped fan and a stuck vane in gusty closed-loop hover, detected
within 0.3 s and isolated; 60 s of gusty hover without a false alarm; isolation of every
column on exact data; bad input.

Gusts: the shipped config/scenarios/gusts.yaml (seeded GustDisturbance, force std
0.3/0.3/0.15 N, torque std 0.02/0.02/0.01 N m, a 0.3 N mean from the north, 0.5 Hz
corner, seed 7) with its actuators (20 ms thrust lag, 10 rad/s vanes); the detector's
noise model is that scenario's standard deviations.

Vehicles. A stuck vane: planar3, which hovers with any vane stuck (failure analysis,
``stuck_at_hover``). A stopped fan: planar3 and every ring of prototype modules lose hover
with one fan stopped (the others' thrust box, T_hov + 1.2 N, cannot make up 14.7 N), and
the stacks that survive (14 modules and up) have identical thrust columns, so which fan
stopped cannot be told from the wrench. The test flies a ring of 8 prototype modules at
r = 0.7 m with the thrust range widened to T_bar = 6 N, which the N-1 analysis says
survives every single fan stop.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from hover_loop import GUST_NOISE, PLANAR3, RING8, fly_fault, gusty_hover  # noqa: E402

from modular_vtol_allocator.estimation.failure_detection import (  # noqa: E402
    FaultDetector,
    FaultDetectorOptions,
    FaultKind,
)
from modular_vtol_model.analysis.failures import Failure, FailureValue, failure_analysis  # noqa: E402
from modular_vtol_model.errors import ModelError  # noqa: E402
from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring  # noqa: E402
from modular_vtol_model.model.state import RigidBodyState  # noqa: E402
from modular_vtol_model.model.vehicle import Vehicle  # noqa: E402

#: The requirement: detected within 0.3 s of the fault.
DETECTION_LIMIT = 0.3


def test_the_vehicles_are_the_ones_the_analysis_says_survive() -> None:
    assert not failure_analysis(PLANAR3, FailureValue.THRUST_LOST, actuators=False).all_survive
    assert not failure_analysis(ring(PROTOTYPE_MODULE, 6, 0.7), FailureValue.THRUST_LOST, actuators=False).all_survive
    assert failure_analysis(RING8, FailureValue.THRUST_LOST, actuators=False).all_survive
    assert failure_analysis(PLANAR3, FailureValue.STUCK_AT_HOVER).all_survive


@pytest.mark.parametrize('module', [0, 5])
def test_a_stopped_fan_is_detected_isolated_and_survived(module: int) -> None:
    run = fly_fault(RING8, {4 * module + j: 0.0 for j in range(4)}, after=2.0, reconfigure=True)
    first, last = run.faults[0], run.faults[-1]
    assert first.time - run.fault_time <= DETECTION_LIMIT
    assert first.alarm_time <= first.time
    assert (first.module, first.actuator, first.kind) == (module, 0, FaultKind.FAN_STOPPED)
    assert abs(last.value) < 0.5  # N: the thrust actually made
    assert last.as_failure() == Failure(modules=(module,), value=FailureValue.THRUST_LOST)
    assert run.loop.allocator.failed_modules == (module,)
    assert run.loop.position_error() < 0.1  # the reconfigured allocator keeps it hovering


def test_a_stuck_vane_is_detected_isolated_and_its_angle_estimated() -> None:
    run = fly_fault(PLANAR3, {4 * 1 + 2: 0.2}, after=1.0, reconfigure=False)
    first, last = run.faults[0], run.faults[-1]
    assert first.time - run.fault_time <= DETECTION_LIMIT
    assert (first.module, first.actuator_name, first.kind) == (1, 'vane_y', FaultKind.STUCK)
    assert all((f.module, f.actuator) == (1, 2) for f in run.faults)  # latched
    assert last.value == pytest.approx(0.2, abs=0.02)
    assert last.label == f'module 1 vane_y held at {last.value:.3f} rad'
    assert last.as_failure() == Failure(actuator=(1, 2), value=FailureValue.STUCK_AT_HOVER)


def test_parallel_columns_raise_the_alarm_without_isolating() -> None:
    """planar3's yaw vanes all make a pure yaw torque (identical columns of B_FA): a stuck
    one is detected, and no module is named."""
    directions = PLANAR3.fa_matrix[:, 3::4]
    assert np.allclose(directions, directions[:, :1])
    run = fly_fault(PLANAR3, {4 * 1 + 3: 0.2}, after=1.0, reconfigure=False)
    assert run.detector.alarm_time is not None
    assert run.detector.alarm_time - run.fault_time <= DETECTION_LIMIT
    assert not run.faults


@pytest.mark.parametrize('vehicle', [PLANAR3, RING8], ids=['planar3', 'ring8'])
def test_no_false_alarm_in_a_minute_of_gusty_hover(vehicle: Vehicle) -> None:
    detector, peak = gusty_hover(vehicle, 60.0)
    assert not detector.alarm and detector.fault is None
    assert 0.0 < peak < GUST_NOISE.threshold  # the gusts were seen, and stayed below the threshold


#: A calm day's noise model: a tenth of the gusts' standard deviations.
CALM = FaultDetectorOptions(force_std=(0.03, 0.03, 0.015), torque_std=(0.002, 0.002, 0.001))


#: Samples (5 ms) of fault-free hover before a static fault: the detector's learning time and more.
QUIET_SAMPLES = int(round(CALM.learning_time / 0.005)) + 20


def static_detector(vehicle: Vehicle, column: int, error: float) -> FaultDetector:
    """A vehicle at rest, commanded at hover plus ``error`` on input ``column`` that it does
    not make (it keeps making the hover wrench): the residual is exactly along column k."""
    detector = FaultDetector(vehicle, CALM)
    hover = np.tile([vehicle.hover_thrust, 0.0, 0.0, 0.0], (vehicle.n_modules, 1))
    faulty = hover.copy()
    faulty.reshape(-1)[column] += error
    for k in range(QUIET_SAMPLES + 40):
        detector.update(0.005 * k, RigidBodyState(), hover if k < QUIET_SAMPLES else faulty)
    return detector


@pytest.mark.parametrize('column', range(12))
def test_every_column_but_the_parallel_yaw_vanes_is_isolated_on_exact_data(column: int) -> None:
    error = 2.0 if column % 4 == 0 else 0.2  # N or rad
    detector = static_detector(PLANAR3, column, error)
    assert detector.alarm
    fault = detector.fault
    if column % 4 == 3:  # vane_z: the same column for every module
        assert fault is None
        return
    assert fault is not None
    assert divmod(column, 4) == (fault.module, fault.actuator)
    hover_value = PLANAR3.hover_thrust if column % 4 == 0 else 0.0
    # what it still makes; the slow baseline has taken in ~1 % of the fault before the declaration
    assert fault.value == pytest.approx(hover_value, abs=0.02 * error)


@pytest.mark.parametrize(
    ('time', 'state', 'commands'),
    [
        (0.01, RigidBodyState(angular_velocity=np.array([0.0, np.nan, 0.0])), None),
        (0.01, RigidBodyState(), np.zeros((2, 4))),
        (0.0, RigidBodyState(), None),
    ],
    ids=['nan-rate', 'wrong-shape', 'time-not-increasing'],
)
def test_bad_input_is_refused(time: float, state: RigidBodyState, commands: np.ndarray | None) -> None:
    detector = FaultDetector(PLANAR3, GUST_NOISE)
    hover = np.tile([PLANAR3.hover_thrust, 0.0, 0.0, 0.0], (3, 1))
    detector.update(0.0, RigidBodyState(), hover)
    with pytest.raises(ModelError):
        detector.update(time, state, hover if commands is None else commands)
    assert detector.update(0.005, RigidBodyState(), hover) is None and not detector.alarm


def test_options_are_checked() -> None:
    with pytest.raises(ModelError):
        FaultDetectorOptions(force_std=(0.3, 0.0, 0.1))
    with pytest.raises(ModelError):
        FaultDetectorOptions(min_fit=1.5)


def test_a_take_over_chain_keeps_the_first_detectors_level() -> None:
    """A detector that takes over from one that took over and saw no interval since
    (two formation updates back to back) moves its baseline from the level the first
    one had: back on the first one's vehicle, the baseline is that level itself."""
    from hover_loop import GUSTS, SETPOINT, HoverLoop, gusts

    from modular_vtol_model.model.vehicle import Payload

    loop = HoverLoop(PLANAR3, PLANAR3, SETPOINT, actuators=GUSTS.actuators, disturbances=gusts())
    first = FaultDetector(PLANAR3, GUST_NOISE)
    ticks = []

    def observe(tick: Any) -> None:
        first.update(tick.time, tick.odometry, tick.commands)
        ticks.append(tick)

    assert loop.run(2.0, observe)
    assert first.quiet_baseline is not None and not first.alarm
    level = first._residual_filter.value.copy()  # what the first detector's baseline stood at
    loaded = FaultDetector(PLANAR3.with_payload(Payload(mass=0.5, position=np.array([0.05, 0.0, 0.0]))), GUST_NOISE)
    loaded.take_over(first)
    back = FaultDetector(PLANAR3, GUST_NOISE)
    back.take_over(loaded)  # before ``loaded`` saw an interval
    assert back.quiet_baseline is None
    next_tick = []
    assert loop.run(loop.tick, next_tick.append)
    back.update(next_tick[0].time, next_tick[0].odometry, next_tick[0].commands)
    assert back.quiet_baseline is not None  # not learnt again from scratch
    # that level, then tracked slowly: one interval moves it by well under a millinewton
    np.testing.assert_allclose(back.quiet_baseline, level, rtol=0.0, atol=1e-3)
    assert not np.allclose(level, 0.0, atol=1e-2)  # a level far from what learning afresh starts at
