"""Closed loop (controller + allocator + actuators + eq. 9): Section V's hover under disturbances."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from modular_vtol_allocator.control.controller import DEFAULT_GAINS
from modular_vtol_model import load_vehicle
from modular_vtol_model.analysis.hover import max_disturbance_force
from modular_vtol_sim.loop.closed_loop import SimulationResult, run_closed_loop
from modular_vtol_sim.plant.scenario import load_scenario, scenario_from_mapping

SCENARIOS = Path(__file__).resolve().parents[2] / 'config' / 'scenarios'
#: planar3 rejects 1 N lateral with attitude within 1 deg.
LEVEL_ATTITUDE_DEG = 1.0
#: Position error (m) counted as "holding position" under a steady 1 N push.
HOLD_TOLERANCE = 0.05


def _sample(result, t):
    return int(np.searchsorted(result.time, t - 1e-9))


def test_hover_from_rest_at_the_setpoint_stays_put(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    result = run_closed_loop(vehicle, scenario_from_mapping({'duration': 3.0}))
    s = result.summary
    assert s['max_position_error'] < 1e-6 and s['max_attitude_error_deg'] < 1e-4
    assert s['saturated_fraction'] == 0.0 and not s['diverged']


@pytest.mark.parametrize('rate', [200.0, 100.0])
def test_planar3_rejects_1n_lateral_with_attitude_level(vehicles_dir, rate):
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    gains = replace(DEFAULT_GAINS, rate=rate)
    result = run_closed_loop(vehicle, load_scenario(SCENARIOS / 'lateral_step.yaml'), gains)
    assert result.summary['controller_rate'] == pytest.approx(rate)
    s = result.summary
    assert s['mode'] == 'fa' and not s['diverged'] and s['saturated_fraction'] == 0.0
    assert s['max_attitude_error_deg'] < LEVEL_ATTITUDE_DEG
    pushed = result.position[_sample(result, 2.0) : _sample(result, 7.0), 1]
    assert pushed.max() > 0.02  # the push did move it (east, +y NED) ...
    at_end_of_push = np.linalg.norm(result.position[_sample(result, 6.99)] - result.setpoint)
    assert at_end_of_push < HOLD_TOLERANCE  # ... and the integral brought it back
    # the lateral force came from the vanes: body y force ~ -1 N while level
    fy = result.true_wrench[_sample(result, 6.99), 1]
    assert fy == pytest.approx(-1.0, abs=0.05)


@pytest.mark.parametrize('rate', [200.0, 100.0])
def test_planar2_holds_position_by_tilting(vehicles_dir, rate):
    vehicle = load_vehicle(vehicles_dir / 'planar2.yaml')
    scenario = scenario_from_mapping(
        {'duration': 8.0, 'disturbances': [{'type': 'step', 'force': [1.0, 0.0, 0.0], 'start': 1.0}]}
    )
    result = run_closed_loop(vehicle, scenario, replace(DEFAULT_GAINS, rate=rate))
    s = result.summary
    assert s['mode'] == 'vt' and not s['diverged']
    k = len(result.time) - 1
    assert np.linalg.norm(result.position[k] - result.setpoint) < HOLD_TOLERANCE
    # steady state: thrust tilted so that its horizontal part cancels 1 N: tan(tilt) = 1 / (M g)
    expected = math.degrees(math.atan(1.0 / (vehicle.total_mass * vehicle.gravity)))
    assert result.tilt_deg[k] == pytest.approx(expected, abs=0.3)
    # thrust pointing back against the push (north, +x NED): body z leans to +x
    assert result.rotation[k][0, 2] > 0


def test_beyond_margin_is_reported_not_hidden(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    scenario = load_scenario(SCENARIOS / 'beyond_margin.yaml')
    assert scenario.disturbances[0].force[1] > max_disturbance_force(vehicle, [0.0, 1.0, 0.0])
    result = run_closed_loop(vehicle, scenario)
    s = result.summary
    assert s['saturated_fraction'] > 0.3
    start, _ = s['saturated_intervals'][0]
    assert 2.0 <= start < 3.0  # saturates soon after the push begins
    assert not result.saturated[: _sample(result, 2.0)].any()
    assert s['max_position_error'] > 1.0  # it cannot hold: it is blown away, and says so
    assert s['diverged']
    assert s['max_attitude_error_deg'] < LEVEL_ATTITUDE_DEG  # FA keeps level even then


def test_gusts_are_ridden_out(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    result = run_closed_loop(vehicle, load_scenario(SCENARIOS / 'gusts.yaml'), duration=10.0)
    s = result.summary
    assert not s['diverged'] and s['max_position_error'] < 0.2 and s['max_disturbance_force'] > 0.3


def test_divergence_never_raises(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'single.yaml')
    scenario = scenario_from_mapping(
        {'duration': 5.0, 'disturbances': [{'type': 'constant', 'torque': [5.0, 0.0, 0.0]}]}
    )
    result = run_closed_loop(vehicle, scenario)
    s = result.summary
    assert s['diverged'] and s['saturated_fraction'] > 0.5
    assert result.time[-1] < 5.0  # stopped early
    for key in ('final_position_error', 'max_position_error', 'max_attitude_error_deg', 'saturated_fraction'):
        assert isinstance(s[key], float)


def test_payload_is_carried_by_plant_controller_and_allocator(vehicles_dir):
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    scenario = scenario_from_mapping({'duration': 3.0, 'payload': {'mass': 0.6, 'position': [0.0, 0.0, 0.2]}})
    result = run_closed_loop(vehicle, scenario)
    assert result.summary['max_position_error'] < 1e-6
    thrust = result.commands[0, :, 0]
    np.testing.assert_allclose(thrust, (vehicle.total_mass + 0.6) * vehicle.gravity / 3, rtol=1e-9)


def test_simulate_command_json_plot_and_exit_status(vehicles_dir, tmp_path, capsys):
    import json

    from modular_vtol_sim.cli.main import main

    png = tmp_path / 'run.png'
    status = main(
        [
            'simulate', str(vehicles_dir / 'planar3.yaml'), '--duration', '3', '--scenario',
            str(SCENARIOS / 'lateral_step.yaml'), '--json', '--plot', str(png),
        ]
    )  # fmt: skip
    assert status == 0
    summary = json.loads(capsys.readouterr().out)
    for key in (
        'final_position_error',
        'max_position_error',
        'max_attitude_error_deg',
        'saturated_fraction',
        'diverged',
    ):
        assert key in summary
    assert summary['duration'] == pytest.approx(3.0) and summary['max_attitude_error_deg'] < LEVEL_ATTITUDE_DEG
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    # beyond the margin it is blown away: reported, exit status 1
    status = main(['simulate', str(vehicles_dir / 'planar3.yaml'), '--scenario', str(SCENARIOS / 'beyond_margin.yaml')])
    text = capsys.readouterr().out
    assert status == 1 and 'saturated' in text and 'diverged                 YES' in text
    # user errors: one line, status 2
    assert main(['simulate', str(vehicles_dir / 'planar3.yaml'), '--scenario', str(tmp_path / 'none.yaml')]) == 2
    assert 'no such file' in capsys.readouterr().err


def test_simulate_figure_plots_the_result_series():
    import matplotlib.pyplot as plt

    from modular_vtol_sim.cli.commands.simulate import build_plot

    k, n = 6, 2
    t = 0.01 * np.arange(k)
    yaw = 0.1 * np.arange(k)
    rotation = np.zeros((k, 3, 3))
    rotation[:, 0, 0], rotation[:, 0, 1] = np.cos(yaw), -np.sin(yaw)
    rotation[:, 1, 0], rotation[:, 1, 1] = np.sin(yaw), np.cos(yaw)
    rotation[:, 2, 2] = 1.0
    setpoint = np.array([1.0, -2.0, -3.0])
    position = setpoint + np.stack([t, -t, 2 * t], axis=1)
    commands = np.arange(k * n * 4, dtype=float).reshape(k, n, 4) * 0.01
    disturbance = np.zeros((k, 6))
    disturbance[:, 0], disturbance[:, 2] = 0.5 * t, -t
    result = SimulationResult(
        time=t, position=position, velocity=np.zeros((k, 3)), rotation=rotation,
        attitude_error_deg=np.zeros(k), tilt_deg=np.zeros(k), commands=commands,
        desired_wrench=np.zeros((k, 6)), achieved_wrench=np.zeros((k, 6)), true_wrench=np.zeros((k, 6)),
        disturbance=disturbance, saturated=np.zeros(k, dtype=bool), setpoint=setpoint,
        summary={'saturated_intervals': [(0.01, 0.03)], 'saturated_fraction': 0.4, 'diverged': False},
    )  # fmt: skip
    zero = np.zeros(k)
    expected = [  # (x label, y label, y data of each line)
        ('', 'position error (m, world NED)', [t, -t, 2 * t]),
        ('', 'attitude (deg, ZYX,\nbody FRD in world NED)', [zero, zero, np.degrees(yaw)]),
        ('', 'thrust command T (N)', [commands[:, i, 0] for i in range(n)]),
        ('', 'vane commands (deg)', [np.degrees(commands[:, i, a]) for i in range(n) for a in (1, 2, 3)]),
        ('sim time (s)', 'disturbance force (N, world NED)', [0.5 * t, zero, -t]),
    ]
    fig = build_plot(result)
    try:
        assert len(fig.axes) == len(expected)
        for ax, (xlabel, ylabel, lines) in zip(fig.axes, expected, strict=True):
            assert (ax.get_xlabel(), ax.get_ylabel()) == (xlabel, ylabel)
            assert len(ax.lines) == len(lines)
            for line, y in zip(ax.lines, lines, strict=True):
                np.testing.assert_allclose(line.get_xdata(), t)
                np.testing.assert_allclose(line.get_ydata(), y, atol=1e-12)
        assert [line.get_label() for line in fig.axes[0].lines] == ['x', 'y', 'z']
        assert [line.get_label() for line in fig.axes[2].lines] == ['module 0', 'module 1']  # as module_commands
    finally:
        plt.close(fig)


_NO_ROS_PROGRAM = r"""
import importlib, importlib.abc, sys
BLOCKED = ('rclpy', 'rosidl', 'rcl_interfaces', 'builtin_interfaces', 'std_msgs', 'geometry_msgs',
           'nav_msgs', 'diagnostic_msgs', 'rosgraph_msgs', 'matplotlib')

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in BLOCKED:
            raise ImportError(f'{name} is blocked in this test')
        return None

sys.meta_path.insert(0, Block())
for name in ('modular_vtol_sim.plant.dynamics', 'modular_vtol_sim.plant.actuators',
             'modular_vtol_sim.plant.disturbances', 'modular_vtol_sim.plant.scenario',
             'modular_vtol_sim.loop.closed_loop', 'modular_vtol_sim.cli.commands.simulate',
             'modular_vtol_allocator.control.controller'):
    importlib.import_module(name)
from modular_vtol_model import load_vehicle
from modular_vtol_sim.loop.closed_loop import SimulationResult, run_closed_loop
from modular_vtol_sim.plant.scenario import scenario_from_mapping
summary = run_closed_loop(load_vehicle(sys.argv[1]), scenario_from_mapping({'duration': 0.5})).summary
assert not summary['diverged'], summary
print('ok')
"""


def test_the_headless_loop_needs_no_ros(vehicles_dir):
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, '-c', _NO_ROS_PROGRAM, str(vehicles_dir / 'planar3.yaml')],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().endswith('ok')


def test_the_loop_records_what_its_parts_do_tick_by_tick(vehicles_dir):
    """The loop's records against its parts run by hand: a fresh controller fed the
    recorded states and saturation flags gives the recorded wrenches, and the plant
    replayed open loop with the recorded commands, one step() at a time, passes through
    the recorded states, true wrenches and disturbances."""
    from modular_vtol_allocator.control.controller import PoseController, select_mode

    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    scenario = load_scenario(SCENARIOS / 'lateral_step.yaml')
    result = run_closed_loop(vehicle, scenario, duration=2.5)
    controller = PoseController(vehicle, select_mode(vehicle))
    plant = scenario.make_plant(vehicle)
    tick = 1.0 / DEFAULT_GAINS.rate
    steps = round(tick / plant.dt)
    saturated = False
    for k in range(len(result.time) - 1):
        s = plant.state
        assert result.time[k] == plant.time
        np.testing.assert_allclose(result.position[k], s.position, rtol=0, atol=1e-12)
        np.testing.assert_allclose(result.velocity[k], s.velocity, rtol=0, atol=1e-12)
        np.testing.assert_allclose(result.rotation[k], s.rotation, rtol=0, atol=1e-12)
        np.testing.assert_allclose(result.true_wrench[k], plant.true_wrench, rtol=0, atol=1e-12)
        np.testing.assert_allclose(result.disturbance[k], plant.disturbances.evaluate(plant.time), rtol=0, atol=1e-13)
        wrench = controller.update(s.position, s.velocity, s.rotation, s.angular_velocity, scenario.setpoint, tick,
                                   saturated)  # fmt: skip
        np.testing.assert_allclose(result.desired_wrench[k], wrench, rtol=0, atol=1e-10)
        saturated = bool(result.saturated[k])
        plant.set_commands(result.commands[k])
        for _ in range(steps):
            plant.step()
    assert result.time[-1] == pytest.approx(2.5) and result.disturbance[:, 1].max() == 1.0  # the push began at 2 s


def test_a_run_is_set_up_for_the_scenario_payload_not_for_an_event_due_at_the_start() -> None:
    """The plant applies events due at t = 0 when it is made; the controller and the
    allocator are set up for the vehicle before them (the scenario's payload only)."""
    from modular_vtol_sim.loop.closed_loop import prepare_run

    vehicle = load_vehicle(SCENARIOS.parents[0] / 'vehicles' / 'ring8.yaml')
    scenario = scenario_from_mapping(
        {
            'payload': {'mass': 0.3},
            'events': [{'time': 0.0, 'detach_payload': True}, {'time': 0.0, 'undock_module': 7}],
        }
    )
    prepared = prepare_run(vehicle, scenario, duration=0.1)
    assert prepared.loaded.n_modules == vehicle.n_modules
    assert prepared.loaded.total_mass == pytest.approx(vehicle.total_mass + 0.3)
    assert prepared.allocator.n_modules == vehicle.n_modules
    flown = prepared.plant.vehicle  # the events are the plant's
    assert (flown.n_modules, flown.payload) == (vehicle.n_modules - 1, None)
