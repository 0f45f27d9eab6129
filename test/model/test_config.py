"""The vehicle loader: presets load, every bad input names file, field and problem."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from modular_vtol_model.errors import ConfigError
from modular_vtol_model.model.config import load_vehicle, save_vehicle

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
    'nan': (
        'module: {mass: .nan, thrust_range: 1, vane_limit: 1, k_lift: 1, k_lift_yaw: 1}\n' 'modules: [{r: 0}]\n',
        'module.mass',
        'must be finite',
    ),
    'infinite position': (
        _with('modules.0', {'position': [0, 0, float('inf')]}),
        'modules[0].position[2]',
        'must be finite',
    ),
    'negative r': (_with('modules.0.r', -0.7), 'modules[0].r', 'must be >= 0'),
    'mixed forms': (_with('modules.0', {'psi': 0.0, 'position': [0, 0, 0]}), 'modules[0]', 'either'),
    'unknown module entry key': (_with('modules.0', {'radius': 0.7}), 'modules[0].radius', 'unknown key'),
    'coincident modules': (_with('modules.1', {'psi': 0.0, 'r': 0.7, 'h': 0.0}), 'modules', 'coincide'),
    'empty module list': (_with('modules', []), 'modules', 'non-empty list'),
    'payload without mass': (_with('payload', {'position': [0, 0, 0]}), 'payload.mass', 'missing'),
    'non-positive payload': (_with('payload', {'mass': 0.0}), 'payload.mass', 'must be > 0'),
    'asymmetric inertia': (_with('module.inertia', [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]), 'module.inertia', 'symmetric'),
    # bounds: each just outside its documented range
    'huge radius': (_with('modules.0.r', 1e300), 'modules[0].r', r'must be in \[0, 100\] m, got 1e\+300'),
    'radius past 100 m': (_with('modules.0.r', 100.001), 'modules[0].r', r'must be in \[0, 100\] m'),
    'far position': (
        _with('modules.0', {'position': [60.0, 60.0, 60.0]}),
        'modules[0].position',
        r'within 100 m of the origin, got 103\.9',
    ),
    'heavy module': (_with('module.mass', 1.0001e4), 'module.mass', r'must be in \[0\.001, 10000\] kg'),
    'tiny thrust range': (_with('module.thrust_range', 1e-300), 'module.thrust_range', r'\[0\.001, 1e\+06\] N'),
    'vane beyond a right angle': (_with('module.vane_limit', 1.6), 'module.vane_limit', r'\[0\.001, 1\.5708\] rad'),
    'huge lift constant': (_with('module.k_lift', 11.0), 'module.k_lift', r'\[0\.0001, 10\] 1/rad'),
    'huge yaw constant': (_with('module.k_lift_yaw', 1e9), 'module.k_lift_yaw', r'\[1e-05, 10\] m/rad'),
    'far centre of pressure': (_with('module.cop_offset', -101.0), 'module.cop_offset', r'\[-100, 100\] m'),
    'huge inertia': (_with('module.inertia', [1e7, 1.0, 1.0]), 'module.inertia', 'at most 1e\\+06 kg m\\^2'),
    'yaw in degrees': (_with('modules.0.psi', 120.0), 'modules[0].psi', r'\[-12\.5664, 12\.5664\] rad'),
    'gravity of a neutron star': (_with('gravity', 1e12), 'gravity', r'\[0\.1, 100\] m/s\^2'),
    'heavy payload': (_with('payload', {'mass': 2e4}), 'payload.mass', r'\(?must be in \[0, 10000\] kg'),
    'name of two lines': (_with('name', 'a\nb'), 'name', 'one printable line'),
    'too many modules': (
        _with('modules', [{'position': [0.01 * k, 0, 0]} for k in range(1001)]),
        'modules',
        '1001 modules, at most 1000',
    ),
    '400-digit integer': (f'name: x\ngravity: {"9" * 400}\n', '<yaml>', 'line 2, column 10: integer of 400 digits'),
    'duplicate key': (
        'name: a\nmodule:\n  mass: 1.5\n  mass: 2.5\n',
        '<yaml>',
        "line 4, column 3: duplicate key 'mass' \\(first at line 3\\)",
    ),
    'duplicate key in a flow mapping': ('modules: [{r: 1, r: 2}]\n', '<yaml>', "duplicate key 'r'"),
    'deep nesting': ('name: ' + '[' * 100 + ']' * 100 + '\n', '<yaml>', 'nested deeper than 64 levels at line 1'),
    'very deep nesting': ('name: ' + '[' * 100_000 + ']' * 100_000 + '\n', '<yaml>', 'nest'),
    'recursive alias': ('name: &a [*a]\n', '<yaml>', r'recursive alias \*a at line 1'),
    'undefined alias': ('name: *a\n', '<yaml>', r'undefined alias \*a'),
    'bad timestamp': ('name: 2026-13-45\n', '<yaml>', 'invalid value: month must be in 1..12'),
    'mixed unknown keys': ('modules: [{7: 1, x: 2}]\nmodule: {}\n', 'module.mass', 'missing'),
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


def _alias_bomb(levels: int) -> str:
    """The "billion laughs": level k is 9 aliases of level k - 1, 9^levels strings."""
    lines = ['l0: &l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]']
    lines += [f'l{k}: &l{k} [' + ', '.join([f'*l{k - 1}'] * 9) + ']' for k in range(1, levels)]
    return '\n'.join(lines) + '\n'


def test_alias_bomb_is_refused_before_it_expands(tmp_path):
    """9^10 = 3.5e9 strings: refused from the event stream, with bounded memory (the
    parser never builds more than the file's own few hundred nodes)."""
    import resource

    path = _write(tmp_path, _alias_bomb(10))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    # levels hold 10, 91, 820, 7381, 66430, 597871 nodes: line 6 passes 500 000
    with pytest.raises(ConfigError, match=r'more than 500000 nodes \(aliases expanded\) at line 6') as info:
        load_vehicle(path)
    growth_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    assert info.value.field == '<yaml>'
    assert growth_mb < 100  # expanded, 3.5e9 references would take > 25 GB


def test_aliases_within_the_bound_and_merge_keys_are_read(tmp_path):
    text = (
        'module: &m {mass: 1.5, thrust_range: 1.2, vane_limit: 0.4, k_lift: 0.204, k_lift_yaw: 0.082}\n'
        'modules:\n  - &first {psi: 0.0, r: 0.7, h: 0.0}\n  - {<<: *first, psi: 3.141592653589793}\n'
    )
    vehicle = load_vehicle(_write(tmp_path, text))
    assert vehicle.n_modules == 2
    np.testing.assert_allclose(vehicle.positions[:, 0], [-0.7, 0.7], atol=1e-12)


def test_control_characters_of_a_key_are_escaped_in_the_one_line_message(tmp_path):
    path = _write(tmp_path, '"bad\\nkey\\u2028": 1\n')
    with pytest.raises(ConfigError) as info:
        load_vehicle(path)
    assert info.value.field == 'bad\nkey\u2028'
    assert str(info.value).startswith(f'{path}: bad\\nkey\\u2028: unknown key')
    assert len(str(info.value).splitlines()) == 1


def test_file_larger_than_the_bound_is_refused_unread(tmp_path):
    from modular_vtol_model.model.yaml_fields import MAX_YAML_BYTES

    path = tmp_path / 'big.yaml'
    path.write_text('name: x\n' + '#' * MAX_YAML_BYTES + '\n')
    with pytest.raises(ConfigError, match=f'larger than {MAX_YAML_BYTES} bytes') as info:
        load_vehicle(path)
    assert info.value.field == '<file>'


def test_every_shipped_vehicle_is_within_the_bounds(vehicles_dir):
    for path in sorted(vehicles_dir.glob('*.yaml')):
        assert load_vehicle(path).n_modules >= 1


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


def test_config_error_crosses_a_process_pool_whole(tmp_path):
    """A sweep worker's bad vehicle file reaches the caller as the same one-line ConfigError."""
    from concurrent.futures import ProcessPoolExecutor

    path = tmp_path / 'bad.yaml'
    path.write_text('name: bad\nmodules: 3\n')
    with pytest.raises(ConfigError) as here:
        load_vehicle(path)
    with ProcessPoolExecutor(max_workers=1) as pool:
        error = pool.submit(load_vehicle, path).exception(timeout=60)
    assert isinstance(error, ConfigError)
    assert (str(error), error.source, error.field, error.problem) == (
        str(here.value),
        here.value.source,
        here.value.field,
        here.value.problem,
    )


def test_inertia_is_refused_exactly_when_numpy_finds_it_not_positive_definite(tmp_path):
    """The loader's positive-definiteness check agrees with numpy's smallest eigenvalue (of
    the lower triangle) over random matrices either side of singular, of any scale, with
    the asymmetry the symmetry check admits (and the principal-moment form)."""
    rng = np.random.default_rng(7)
    path = tmp_path / 'v.yaml'
    for k in range(300):
        a = rng.normal(size=(3, 3))
        shift = rng.uniform(-1.0, 1.0)
        matrix = a @ a.T / 3 + shift * np.eye(3)
        matrix = (matrix + matrix.T) / 2 * 10.0 ** rng.uniform(-120, 5)
        if k % 2:  # the upper triangle off by a relative 1e-6, within np.allclose's rtol of 1e-5
            matrix[np.triu_indices(3, 1)] *= 1 + 1e-6 * rng.choice([-1.0, 1.0], size=3)
        positive = bool(np.linalg.eigvalsh(matrix).min() > 0)
        path.write_text(yaml.safe_dump(_with('module.inertia', matrix.tolist())))
        if positive:
            assert np.array_equal(load_vehicle(path).module.inertia, matrix)
        else:
            with pytest.raises(ConfigError, match='module.inertia.*positive definite'):
                load_vehicle(path)
    path.write_text(yaml.safe_dump(_with('module.inertia', [0.02, -0.01, 0.03])))
    with pytest.raises(ConfigError, match='positive definite'):
        load_vehicle(path)
