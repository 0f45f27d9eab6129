"""Scenarios by name (``--scenario reconfigure``) and the vehicle a scenario names
(``vehicle:``), through the loader and the commands that take them (no DDS)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from modular_vtol_model.errors import ConfigError
from modular_vtol_model.model.config import load_vehicle
from modular_vtol_model.model.paths import shipped_file
from modular_vtol_sim.cli.main import main
from modular_vtol_sim.plant.scenario import load_scenario, scenario_from_mapping, scenario_path
from modular_vtol_sim.ros.runner import RECORDER_NODE, RunOptions, node_specs

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / 'config' / 'scenarios'
VEHICLES = REPO / 'config' / 'vehicles'
SHIPPED_SCENARIOS = sorted(p.stem for p in SCENARIOS.glob('*.yaml'))
SHIPPED_VEHICLES = sorted(p.name for p in VEHICLES.glob('*.yaml'))


@pytest.mark.parametrize('name', SHIPPED_SCENARIOS)
def test_a_bare_name_is_the_shipped_scenario(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # no such file here: the name alone finds it
    assert scenario_path(name).samefile(SCENARIOS / f'{name}.yaml')
    assert load_scenario(name).name == yaml.safe_load((SCENARIOS / f'{name}.yaml').read_text())['name']


def test_an_existing_path_wins_over_a_shipped_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    Path('reconfigure').write_text('name: mine\nduration: 2.0\n')
    assert scenario_path('reconfigure') == Path('reconfigure')
    assert load_scenario('reconfigure').name == 'mine'


def test_an_unknown_name_lists_the_shipped_scenarios(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError) as error:
        load_scenario('reconfigur')
    assert error.value.source == 'reconfigur' and error.value.field == '<file>'
    assert error.value.problem.endswith(f"(shipped: {', '.join(SHIPPED_SCENARIOS)})")
    # a name with a suffix or a folder is a path: its own error, no list
    for path in ('reconfigur.yaml', 'scenarios/reconfigure'):
        with pytest.raises(ConfigError, match='no such file$'):
            load_scenario(path)


def test_shipped_files_of_a_package_without_them_say_so() -> None:
    with pytest.raises(ConfigError, match='none found: no share directory of no_such_package'):
        shipped_file('anything', 'no_such_package', 'config/scenarios', 'scenario')


@pytest.mark.parametrize(
    'value', ['ring8.yaml', 'package://modular_vtol_model/config/vehicles/ring8.yaml'], ids=['name', 'url']
)
def test_the_vehicle_key_names_a_shipped_vehicle(value: str) -> None:
    scenario = scenario_from_mapping({'vehicle': value}, source='mine.yaml')
    assert scenario.vehicle_file is not None and scenario.vehicle_file.samefile(VEHICLES / 'ring8.yaml')
    assert scenario.vehicle_path().samefile(VEHICLES / 'ring8.yaml')
    assert scenario.vehicle_path(VEHICLES / 'planar2.yaml') == VEHICLES / 'planar2.yaml'  # --config overrides


def test_without_a_vehicle_key_planar3_is_flown() -> None:
    scenario = scenario_from_mapping({}, source='mine.yaml')
    assert scenario.vehicle_file is None
    assert scenario.vehicle_path().samefile(VEHICLES / 'planar3.yaml')


def test_reconfigure_is_written_for_ring8() -> None:
    assert load_scenario('reconfigure').vehicle_path().samefile(VEHICLES / 'ring8.yaml')


@pytest.mark.parametrize(
    ('value', 'problem'),
    [
        ('ring9.yaml', f"of modular_vtol_model (shipped: {', '.join(SHIPPED_VEHICLES)})"),
        ('../vehicles/ring8.yaml', 'not a path'),
        ('more/ring8.yaml', 'not a path'),
        (str(VEHICLES / 'ring8.yaml'), 'must be a file name of the shipped vehicles or a package:// URL, not a path'),
        ('package://modular_vtol_model/config/vehicles/ring9.yaml', 'ring9.yaml: no such file in the share directory'),
        (8, 'must be a file name of the shipped vehicles or a package:// URL, got 8'),
        ('', "got ''"),
    ],
)  # fmt: skip
def test_a_bad_vehicle_key_names_the_file_the_field_and_the_problem(value: object, problem: str) -> None:
    with pytest.raises(ConfigError) as error:
        scenario_from_mapping({'vehicle': value}, source='mine.yaml')
    assert (error.value.source, error.value.field) == ('mine.yaml', 'vehicle')
    assert problem in error.value.problem
    assert str(error.value).count('\n') == 0


def test_simulate_flies_a_shipped_scenario_by_name_on_its_vehicle(capsys: pytest.CaptureFixture[str]) -> None:
    data = yaml.safe_load((SCENARIOS / 'reconfigure.yaml').read_text())
    assert main(['simulate', '--scenario', 'reconfigure', '--json']) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary['vehicle'] == load_vehicle(VEHICLES / data['vehicle']).name == 'ring8'
    payload = next(e for e in data['events'] if 'attach_payload' in e)
    stop = next(e for e in data['events'] if 'stop_fan' in e)
    expected = [
        ('hover', 0.0, payload['time']),
        (f"payload attached {payload['attach_payload']['mass']:g} kg", payload['time'], stop['time']),
        (f"module {stop['stop_fan']} fan stopped", stop['time'], data['duration']),
    ]
    assert [(p['phase'], p['start'], p['end']) for p in summary['phases']] == expected
    assert sum(p['odom_samples'] for p in summary['phases']) >= 200 * data['duration'] - 1  # 200 Hz, each in one phase
    # informed: the controller and the allocator are told at each event, and ring8 holds on
    assert data['informed'] is True
    assert all(p['max_position_error'] < 0.1 for p in summary['phases']), summary['phases']


def test_simulate_prints_the_phase_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['simulate', '--scenario', 'reconfigure', '--duration', '4']) == 0
    out = capsys.readouterr().out.splitlines()
    header = next(k for k, line in enumerate(out) if line.startswith('phase '))
    assert [line.split()[0] for line in out[header + 1 :]] == ['hover', 'payload']  # the fan stops after 4 s
    assert out[header + 2].split()[4] == '3.0-4.0'  # 'payload attached 0.5 kg', then the times


def test_a_command_vehicle_overrides_the_scenario_s(capsys: pytest.CaptureFixture[str]) -> None:
    # planar3 has no module 4: the scenario's stopped fan is refused, naming the event
    assert main(['simulate', str(VEHICLES / 'planar3.yaml'), '--scenario', 'reconfigure']) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'events[1].stop_fan' in err and 'out of range' in err


@pytest.mark.parametrize('command', ['simulate', 'run', 'demo'])
def test_an_unknown_scenario_name_is_one_line_listing_the_shipped_ones(
    command: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)  # nothing starts: the name is refused first
    assert main([command, '--scenario', 'nope']) == 2
    err = capsys.readouterr().err
    assert (
        err.count('\n') == 1
        and f"nope: <file>: no such file, nor a shipped scenario (shipped: {', '.join(SHIPPED_SCENARIOS)})" in err
    )
    assert list(tmp_path.iterdir()) == []


def test_run_and_demo_refuse_a_scenario_whose_vehicle_is_missing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = tmp_path / 'mine.yaml'
    scenario.write_text('vehicle: ring9.yaml\n')
    for command in ('run', 'demo'):
        assert main([command, '--scenario', str(scenario)]) == 2
        err = capsys.readouterr().err
        assert err.count('\n') == 1 and f'{scenario}: vehicle: ring9.yaml: no such file' in err


@pytest.mark.parametrize('estimators', [True, False])
def test_the_recorder_records_the_formation_updates_when_the_estimators_run(estimators: bool, tmp_path: Path) -> None:
    vehicle_file = VEHICLES / 'ring8.yaml'
    options = RunOptions(
        vehicle_file=vehicle_file,
        vehicle=load_vehicle(vehicle_file),
        setpoint=load_scenario('reconfigure').setpoint,
        record_dir=tmp_path / 'bag',
        estimators=estimators,
    )
    recorder = next(s for s in node_specs(options, 'fa', vehicle_file) if s.name == RECORDER_NODE)
    if estimators:
        assert 'formation_update' in recorder.parameters['topics'] and 'odom' in recorder.parameters['topics']
    else:
        assert 'topics' not in recorder.parameters  # the recorder's default: the project topics


@pytest.mark.parametrize(('scenario', 'lockstep'), [('reconfigure', False), ('reconfigure', True), ('hover', False)])
def test_the_failure_detector_is_told_the_scenarios_actuators(scenario: str, lockstep: bool) -> None:
    """Its actuator model is the sim's (from the scenario file's `actuators:`, 0 for none),
    and in lockstep the commands act on the sample they answer."""
    vehicle_file = VEHICLES / 'ring8.yaml'
    options = RunOptions(
        vehicle_file=vehicle_file,
        vehicle=load_vehicle(vehicle_file),
        setpoint=load_scenario(scenario).setpoint,
        scenario_file=SCENARIOS / f'{scenario}.yaml',
        lockstep=lockstep,
        estimators=True,
    )
    detector = next(s for s in node_specs(options, 'fa', vehicle_file) if s.name == 'failure_detector')
    written = yaml.safe_load((SCENARIOS / f'{scenario}.yaml').read_text()).get('actuators', {})
    assert detector.parameters['thrust_time_constant'] == written.get('thrust_time_constant', 0.0)
    assert detector.parameters['vane_rate_limit'] == written.get('vane_rate_limit', 0.0)
    defaults = yaml.safe_load((REPO / 'config' / 'params' / 'failure_detector.yaml').read_text())
    assert detector.parameters['command_delay'] == (
        0 if lockstep else next(iter(defaults.values()))['ros__parameters']['command_delay']
    )
