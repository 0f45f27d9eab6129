"""The vehicle loader: presets load, every bad input names file, field and problem."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from modular_vtol_model.config import load_vehicle, save_vehicle
from modular_vtol_model.errors import ConfigError

PRESETS = {'single': (1, 4, 4), 'stacked2': (2, 6, 4), 'planar2': (2, 5, 4), 'planar3': (3, 6, 4)}

GOOD = {
    'name': 'test',
    'module': {'mass': 1.5, 'thrust_range': 1.2, 'vane_limit': 0.4, 'k_lift': 0.204, 'k_lift_yaw': 0.082},
    'modules': [{'psi': 0.0, 'r': 0.7, 'h': 0.0}, {'psi': math.pi, 'r': 0.7, 'h': 0.0}],
}


@pytest.mark.parametrize('name', sorted(PRESETS))
def test_presets_load_with_expected_ranks(vehicles_dir, name):
    vehicle = load_vehicle(vehicles_dir / f'{name}.yaml')
    n, rank_fa, rank_vt = PRESETS[name]
    assert vehicle.n_modules == n
    assert vehicle.ranks() == (rank_fa, rank_vt)
    assert vehicle.module.mass == 1.5 and vehicle.module.vane_limit == 0.4


def test_save_and_load_round_trip(tmp_path, vehicles_dir):
    original = load_vehicle(vehicles_dir / 'planar3.yaml')
    save_vehicle(original, tmp_path / 'copy.yaml')
    copy = load_vehicle(tmp_path / 'copy.yaml')
    np.testing.assert_allclose(copy.fa_matrix, original.fa_matrix, atol=1e-10)
    np.testing.assert_allclose(copy.inertia, original.inertia, atol=1e-10)


def test_position_form_and_payload(tmp_path):
    data = dict(GOOD)
    data['modules'] = [{'position': [0, 0, -0.7], 'yaw': 0.0}, {'position': [0, 0, 0.7]}]
    data['payload'] = {'mass': 1.0, 'position': [0.0, 0.0, 0.35]}
    path = tmp_path / 'v.yaml'
    path.write_text(yaml.safe_dump(data))
    vehicle = load_vehicle(path)
    assert vehicle.total_mass == pytest.approx(4.0)
    assert vehicle.center_of_mass[2] == pytest.approx(0.35 / 4.0)


def _write(tmp_path: Path, data) -> Path:
    path = tmp_path / 'bad.yaml'
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def _with(path: str, value):
    """GOOD with the dotted ``path`` set to ``value`` (or removed for ...)."""
    data = yaml.safe_load(yaml.safe_dump(GOOD))
    keys = path.split('.')
    target = data
    for key in keys[:-1]:
        target = target[int(key)] if key.isdigit() else target[key]
    last = int(keys[-1]) if keys[-1].isdigit() else keys[-1]
    if value is ...:
        del target[last]
    else:
        target[last] = value
    return data


BAD_CASES = {
    'invalid yaml': ('module: [1, 2\n', '<yaml>', 'invalid YAML'),
    'not a mapping': ('- 1\n- 2\n', '<root>', 'must be a mapping'),
    'unknown top key': (_with('colour', 'red'), 'colour', 'unknown key'),
    'unknown module key': (_with('module.masss', 1.0), 'module.masss', 'unknown key'),
    'missing module field': (_with('module.k_lift', ...), 'module.k_lift', 'missing'),
    'wrong type': (_with('module.mass', 'heavy'), 'module.mass', 'must be a number'),
    'boolean is not a number': (_with('module.thrust_range', True), 'module.thrust_range', 'must be a number'),
    'negative mass': (_with('module.mass', -1.5), 'module.mass', 'must be > 0'),
    'zero vane limit': (_with('module.vane_limit', 0.0), 'module.vane_limit', 'must be > 0'),
    'negative thrust range': (_with('module.thrust_range', -1.0), 'module.thrust_range', 'must be > 0'),
    'nan': ('module: {mass: .nan, thrust_range: 1, vane_limit: 1, k_lift: 1, k_lift_yaw: 1}\n'
            'modules: [{r: 0}]\n', 'module.mass', 'must be finite'),
    'infinite position': (_with('modules.0', {'position': [0, 0, float('inf')]}), 'modules[0].position[2]',
                          'must be finite'),
    'negative r': (_with('modules.0.r', -0.7), 'modules[0].r', 'must be >= 0'),
    'mixed forms': (_with('modules.0', {'psi': 0.0, 'position': [0, 0, 0]}), 'modules[0]', 'either'),
    'unknown module entry key': (_with('modules.0', {'radius': 0.7}), 'modules[0].radius', 'unknown key'),
    'coincident modules': (_with('modules.1', {'psi': 0.0, 'r': 0.7, 'h': 0.0}), 'modules',
                           'coincide'),
    'empty module list': (_with('modules', []), 'modules', 'non-empty list'),
    'payload without mass': (_with('payload', {'position': [0, 0, 0]}), 'payload.mass', 'missing'),
    'non-positive payload': (_with('payload', {'mass': 0.0}), 'payload.mass', 'must be > 0'),
    'asymmetric inertia': (_with('module.inertia', [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]), 'module.inertia',
                           'symmetric'),
}


@pytest.mark.parametrize('case', sorted(BAD_CASES))
def test_bad_input_names_file_field_and_problem(tmp_path, case):
    data, field, problem = BAD_CASES[case]
    path = _write(tmp_path, data)
    with pytest.raises(ConfigError, match=problem) as info:
        load_vehicle(path)
    assert info.value.field == field
    assert str(info.value).startswith(f'{path}: {field}: ')
    assert '\n' not in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match='no such file') as info:
        load_vehicle(tmp_path / 'nope.yaml')
    assert info.value.field == '<file>'


def test_max_thrust_is_optional_positive_and_round_trips(tmp_path, vehicles_dir):
    limited = load_vehicle(vehicles_dir / 'planar3_max_thrust.yaml')
    assert limited.module.max_thrust == 16.0
    save_vehicle(limited, tmp_path / 'copy.yaml')
    assert load_vehicle(tmp_path / 'copy.yaml').module.max_thrust == 16.0
    path = _write(tmp_path, _with('module.max_thrust', -3.0))
    with pytest.raises(ConfigError, match='must be > 0') as info:
        load_vehicle(path)
    assert info.value.field == 'module.max_thrust'
