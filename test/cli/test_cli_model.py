"""modular-vtol analyze / generate, and user errors (exit 2, one line, no traceback)."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import pytest
import yaml

from modular_vtol_sim.cli.main import main

REPO = Path(__file__).resolve().parents[2]
VEHICLES = REPO / 'config' / 'vehicles'
EXECUTABLE = REPO / '.venv' / 'bin' / 'modular-vtol'


def run_cli(capsys, *args):
    status = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return status, out, err


def test_analyze_planar3_json(capsys):
    status, out, _ = run_cli(capsys, 'analyze', VEHICLES / 'planar3.yaml', '--json')
    assert status == 0
    report = json.loads(out)
    assert report['n_modules'] == 3
    assert report['rank_fa'] == 6 and report['rank_vt'] == 4
    assert report['fully_actuated'] is True and report['vectored_thrust'] is True
    assert report['assumption1'] is True and report['assumption2'] is True
    assert report['total_mass'] == pytest.approx(4.5)
    assert report['hover_thrust_per_module'] == pytest.approx(4.5 * 9.80665 / 3)


def test_analyze_with_off_axis_payload(capsys):
    status, out, _ = run_cli(
        capsys,
        'analyze',
        VEHICLES / 'planar2.yaml',
        '--json',
        '--payload-mass',
        '1.0',
        '--payload-position',
        '0.2',
        '0.1',
        '0.3',
    )
    report = json.loads(out)
    assert status == 0
    assert report['total_mass'] == pytest.approx(4.0)
    assert report['assumption1'] is False and report['assumption2'] is False
    assert report['center_of_mass'] == pytest.approx([0.05, 0.025, 0.075])


def test_analyze_text_report_lists_every_preset(capsys):
    status, out, _ = run_cli(capsys, 'analyze', *sorted(VEHICLES.glob('*.yaml')))
    assert status == 0
    for name in ('single', 'stacked2', 'planar2', 'planar3'):
        assert f'{name}: ' in out
    assert 'rank B_FA / B_VT                 5 / 4' in out  # planar2


@pytest.mark.parametrize(
    ('shape', 'option', 'value', 'n', 'ranks'),
    [
        ('ring', '--radius', 0.7, 6, (6, 4)),
        ('stack', '--spacing', 1.4, 2, (6, 4)),
        ('ring', '--radius', 0.7, 2, (5, 4)),
    ],
)
def test_generate_writes_loadable_vehicle(capsys, tmp_path, shape, option, value, n, ranks):
    out_file = tmp_path / f'{shape}{n}.yaml'
    status, out, _ = run_cli(capsys, 'generate', shape, '--modules', n, option, value, '-o', out_file)
    assert status == 0 and str(out_file) in out
    status, out, _ = run_cli(capsys, 'analyze', out_file, '--json')
    report = json.loads(out)
    assert (report['rank_fa'], report['rank_vt']) == ranks
    assert report['n_modules'] == n
    if shape == 'ring':
        assert report['formation']['r'] == pytest.approx([value] * n)
    else:
        assert report['min_module_spacing'] == pytest.approx(value)


def _bad_files(tmp_path):
    good = yaml.safe_load((VEHICLES / 'planar2.yaml').read_text())
    cases = {}

    def write(name, data):
        path = tmp_path / f'{name}.yaml'
        path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
        cases[name] = path

    write('invalid_yaml', 'module: {mass: 1.5\n')
    write('unknown_key', {**good, 'wings': 2})
    write('wrong_type', {**good, 'module': {**good['module'], 'k_lift': 'big'}})
    write('negative_mass', {**good, 'module': {**good['module'], 'mass': -1.5}})
    write('zero_limit', {**good, 'module': {**good['module'], 'vane_limit': 0}})
    write('coincident', {**good, 'modules': [good['modules'][0], good['modules'][0]]})
    write('nan', {**good, 'module': {**good['module'], 'thrust_range': math.nan}})
    cases['missing'] = tmp_path / 'missing.yaml'
    return cases


EXPECTED = {
    'invalid_yaml': ('<yaml>', 'invalid YAML'),
    'unknown_key': ('wings', 'unknown key'),
    'wrong_type': ('module.k_lift', 'must be a number'),
    'negative_mass': ('module.mass', 'must be > 0'),
    'zero_limit': ('module.vane_limit', 'must be > 0'),
    'coincident': ('modules', 'violating constraint (5)'),
    'nan': ('module.thrust_range', 'must be finite'),
    'missing': ('<file>', 'no such file'),
}


@pytest.mark.parametrize('case', sorted(EXPECTED))
def test_bad_input_exits_2_with_one_line(capsys, tmp_path, case):
    path = _bad_files(tmp_path)[case]
    status, out, err = run_cli(capsys, 'analyze', path, '--json')
    field, problem = EXPECTED[case]
    assert status == 2
    assert out == ''
    lines = err.strip().splitlines()
    assert len(lines) == 1
    assert str(path) in lines[0] and f': {field}: ' in lines[0] and problem in lines[0]


def test_installed_command_reports_user_error_without_traceback(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('module: [1, 2\n')
    result = subprocess.run([str(EXECUTABLE), 'analyze', str(bad)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert 'Traceback' not in result.stderr
    assert result.stderr.strip().splitlines() == [
        f'modular-vtol analyze: error: {bad}: <yaml>: invalid YAML at line 2, column 1: '
        "did not find expected ',' or ']'"
    ]


def test_beyond_the_exact_set_limit_analyze_reports_lp_answers_and_refuses_geometry(capsys, tmp_path):
    from modular_vtol_model.analysis.attainable import MAX_EXACT_SET_MODULES

    n = MAX_EXACT_SET_MODULES + 1
    ring = tmp_path / 'ring.yaml'
    assert run_cli(capsys, 'generate', 'ring', '--modules', n, '--radius', 10.0, '-o', ring)[0] == 0
    status, out, _ = run_cli(capsys, 'analyze', ring, '--json')
    report = json.loads(out)
    assert status == 0 and report['exact_sets'] is False and report['hover']['feasible'] is True
    assert report['n_modules'] == n and report['torque_set']['n_facets'] is None
    status, out, _ = run_cli(capsys, 'analyze', ring)
    assert status == 0 and f'not computed beyond {MAX_EXACT_SET_MODULES} modules' in out
    refused = {
        '--plots': ['analyze', ring, '--plots', tmp_path / 'plots'],
        '--failures': ['analyze', ring, '--failures'],
        'compare': ['compare', ring, '--figure', tmp_path / 'c.png'],
    }
    for what, argv in refused.items():
        status, out, err = run_cli(capsys, *argv)
        assert status == 2 and out == ''
        assert err.splitlines() == [
            f'modular-vtol {argv[0]}: error: {ring}: {what} needs the exact attainable sets, '
            f'computed for at most {MAX_EXACT_SET_MODULES} modules; this vehicle has {n}'
        ]
    assert not (tmp_path / 'plots').exists() and not (tmp_path / 'c.png').exists()


def test_duplicate_key_exits_2_naming_key_and_lines(capsys, tmp_path):
    path = tmp_path / 'dup.yaml'
    text = (VEHICLES / 'planar3.yaml').read_text().replace('  k_lift: 0.204', '  k_lift: 0.204\n  k_lift: 2.04')
    path.write_text(text)
    status, out, err = run_cli(capsys, 'analyze', path, '--json')
    line = next(k for k, row in enumerate(text.splitlines(), 1) if row.startswith('  k_lift: 2.04'))
    assert status == 2 and out == ''
    assert err.splitlines() == [
        f'modular-vtol analyze: error: {path}: <yaml>: invalid YAML at line {line}, '
        f"column 3: duplicate key 'k_lift' (first at line {line - 1})"
    ]
