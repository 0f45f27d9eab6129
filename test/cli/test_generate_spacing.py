"""modular-vtol generate refuses formations whose modules overlap (centres closer than
the module diameter, 3-D as constraint (5)), naming the pair and the distance, unless --force."""

from __future__ import annotations

import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from modular_vtol_model.model.config import load_vehicle
from modular_vtol_sim.cli.main import main

REPO = Path(__file__).resolve().parents[2]
EXECUTABLE = REPO / '.venv' / 'bin' / 'modular-vtol'
PROTOTYPE_DIAMETER = 0.4  # m, the module's default diameter (README, vehicle files)
OVERLAP = re.compile(r'modules (\d+) and (\d+) overlap: centres ([0-9.eE+-]+) m apart')


def run_cli(capsys, *args):
    status = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return status, out, err


def test_overlapping_ring_is_refused_naming_a_neighbouring_pair(tmp_path):
    out_file = tmp_path / 'ring6.yaml'
    result = subprocess.run(
        [str(EXECUTABLE), 'generate', 'ring', '--modules', '6', '--radius', '0.2', '-o', str(out_file)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2 and result.stdout == ''
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in result.stderr
    match = OVERLAP.search(lines[0])
    assert match, lines[0]
    i, j, distance = int(match[1]), int(match[2]), float(match[3])
    assert (j - i) % 6 in (1, 5)  # neighbours on the ring of six
    assert distance == pytest.approx(2 * 0.2 * math.sin(math.pi / 6), abs=5e-4)  # chord = r for six
    assert f'{PROTOTYPE_DIAMETER:g} m' in lines[0]
    assert not out_file.exists()


def test_force_writes_the_overlapping_ring(capsys, tmp_path):
    out_file = tmp_path / 'ring6.yaml'
    status, out, _ = run_cli(capsys, 'generate', 'ring', '--modules', 6, '--radius', 0.2, '-o', out_file, '--force')
    assert status == 0 and str(out_file) in out
    positions = np.array([m['position'] for m in yaml.safe_load(out_file.read_text())['modules']])
    assert len(positions) == 6
    gaps = [np.linalg.norm(a - b) for k, a in enumerate(positions) for b in positions[k + 1 :]]
    assert min(gaps) == pytest.approx(0.2, abs=1e-9)
    assert load_vehicle(out_file).n_modules == 6


@pytest.mark.parametrize(
    ('shape', 'option', 'value', 'n', 'refused'),
    [
        ('ring', '--radius', 0.4, 6, False),  # neighbours exactly one diameter apart: touching
        ('ring', '--radius', 0.39, 6, True),
        ('stack', '--spacing', 0.3, 3, True),  # same vertical axis: the 3-D distance counts
        ('stack', '--spacing', 0.4, 3, False),
        ('ring', '--radius', 0.2, 2, False),  # two modules 0.4 m apart
        ('ring', '--radius', 0.7, 1, False),
    ],
)
def test_spacing_threshold_is_the_diameter_in_3d(capsys, tmp_path, shape, option, value, n, refused):
    out_file = tmp_path / 'v.yaml'
    status, _, err = run_cli(capsys, 'generate', shape, '--modules', n, option, value, '-o', out_file)
    assert status == (2 if refused else 0), err
    assert out_file.exists() is not refused
    if refused:
        assert OVERLAP.search(err) and len(err.strip().splitlines()) == 1


def test_threshold_follows_the_module_diameter_of_module_from(capsys, tmp_path):
    source = yaml.safe_load((REPO / 'config' / 'vehicles' / 'planar3.yaml').read_text())
    source['module']['diameter'] = 0.15
    small = tmp_path / 'small.yaml'
    small.write_text(yaml.safe_dump(source))
    out_file = tmp_path / 'ring6.yaml'
    args = ('generate', 'ring', '--modules', 6, '--radius', 0.2, '-o', out_file, '--module-from', small)
    assert run_cli(capsys, *args)[0] == 0  # 0.2 m apart, 0.15 m modules
    source['module']['diameter'] = 0.25
    small.write_text(yaml.safe_dump(source))
    out_file.unlink()
    status, _, err = run_cli(capsys, *args)
    assert status == 2 and 'module diameter 0.25 m' in err and not out_file.exists()
