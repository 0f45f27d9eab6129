"""Scenario files: the shipped ones load and mean what they say; bad ones fail with file, field, problem."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from modular_vtol_model import load_vehicle
from modular_vtol_model.analysis.hover import max_disturbance_force
from modular_vtol_model.errors import ConfigError
from modular_vtol_sim.plant.disturbances import GustDisturbance, StepDisturbance
from modular_vtol_sim.plant.scenario import load_scenario, scenario_from_mapping

SCENARIOS = Path(__file__).resolve().parents[2] / 'config' / 'scenarios'


@pytest.mark.parametrize('name', ['hover', 'lateral_step', 'beyond_margin', 'gusts', 'reconfigure'])
def test_shipped_scenarios_load(name):
    scenario = load_scenario(SCENARIOS / f'{name}.yaml')
    assert scenario.name == name
    assert scenario.duration > 0 and scenario.time_step == 1e-3


def test_lateral_step_is_inside_and_beyond_margin_outside_planar3s_margin(vehicles_dir):
    planar3 = load_vehicle(vehicles_dir / 'planar3.yaml')
    margin = max_disturbance_force(planar3, [0.0, 1.0, 0.0])  # N, LP on B_FA(Omega_w_bar)
    inside = load_scenario(SCENARIOS / 'lateral_step.yaml').disturbances[0]
    beyond = load_scenario(SCENARIOS / 'beyond_margin.yaml').disturbances[0]
    assert isinstance(inside, StepDisturbance) and isinstance(beyond, StepDisturbance)
    assert inside.force == (0.0, 1.0, 0.0) and 1.0 < 0.5 * margin
    assert beyond.force[1] > 1.2 * margin


def test_fields_reach_the_plant(vehicles_dir):
    scenario = scenario_from_mapping(
        {
            'duration': 3.0,
            'setpoint': {'position': [1.0, 2.0, -3.0], 'yaw': 0.5},
            'initial': {'velocity': [0.1, 0.0, 0.0], 'attitude': [0.1, 0.0, 0.0]},
            'payload': {'mass': 0.5, 'position': [0.0, 0.0, 0.2]},
            'actuators': {'thrust_time_constant': 0.03, 'vane_rate_limit': 4.0},
            'ground': {'height': 0.5},
            'disturbances': [{'type': 'gust', 'force_std': [0.1, 0.1, 0.0], 'seed': 2, 'start': 1.0, 'end': 2.0}],
        }
    )
    plant = scenario.make_plant(load_vehicle(vehicles_dir / 'planar3.yaml'))
    s = plant.state
    np.testing.assert_allclose(s.position, [1.0, 2.0, -3.0])  # starts at the setpoint by default
    np.testing.assert_allclose(s.velocity, [0.1, 0.0, 0.0])
    assert s.rotation[2, 1] == pytest.approx(np.sin(0.1))
    assert plant.vehicle.total_mass == pytest.approx(5.0)
    assert plant.actuators.options.thrust_time_constant == 0.03 and plant.actuators.options.vane_rate_limit == 4.0
    assert plant.ground is not None and plant.ground.height == 0.5
    gust = plant.disturbances.items[0]
    assert isinstance(gust, GustDisturbance) and gust.seed == 2 and gust.end == 2.0
    assert scenario.setpoint.yaw == pytest.approx(0.5)


@pytest.mark.parametrize(
    ('data', 'field', 'problem'),
    [
        ({'durration': 3}, 'durration', 'unknown key'),
        ({'duration': -1}, 'duration', 'must be > 0'),
        ({'duration': 'long'}, 'duration', 'must be a number'),
        ({'mode': 'hover'}, 'mode', 'must be auto, fa or vt'),
        ({'setpoint': {'position': [0, 0]}}, 'setpoint.position', 'list of 3 numbers'),
        ({'initial': {'position': [0, 0, float('nan')]}}, r'initial.position\[2\]', 'finite'),
        ({'payload': {'position': [0, 0, 0]}}, 'payload.mass', 'missing'),
        ({'actuators': {'vane_rate_limit': 0}}, 'actuators.vane_rate_limit', 'must be > 0'),
        ({'ground': {'enabled': 'yes'}}, 'ground.enabled', 'true or false'),
        ({'disturbances': {'type': 'step'}}, 'disturbances', 'must be a list'),
        ({'disturbances': [{'type': 'wind'}]}, r'disturbances\[0\].type', 'must be one of'),
        ({'disturbances': [{'type': 'step', 'frequency': 1}]}, r'disturbances\[0\].frequency', 'unknown key'),
        ({'disturbances': [{'type': 'sinusoid', 'force': [1, 0, 0]}]}, r'disturbances\[0\].frequency', 'missing'),
        ({'disturbances': [{'type': 'step', 'start': 3, 'end': 1}]}, r'disturbances\[0\].end', 'must be after start'),
        ({'disturbances': [{'type': 'gust', 'seed': 1.5}]}, r'disturbances\[0\].seed', 'integer'),
        ({'disturbances': [{'type': 'gust', 'force_std': [-1, 0, 0]}]}, r'disturbances\[0\].force_std', '>= 0'),
    ],
)
def test_bad_fields_name_file_field_and_problem(data, field, problem):
    with pytest.raises(ConfigError, match=rf'^bad.yaml: {field}: .*{problem}'):
        scenario_from_mapping(data, source='bad.yaml')


def test_file_errors(tmp_path):
    with pytest.raises(ConfigError, match='no such file'):
        load_scenario(tmp_path / 'missing.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('duration: [1,\n')
    with pytest.raises(ConfigError, match=r'<yaml>: invalid YAML at line'):
        load_scenario(bad)
    empty = tmp_path / 'empty.yaml'
    empty.write_text('')
    assert load_scenario(empty).name == 'empty'  # every key is optional
