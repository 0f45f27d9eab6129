"""``modular-vtol analyze --failures`` (the failure table, the N-1 margin in JSON, the allocator's view)
and ``modular-vtol design`` (the vehicle file it writes, its report)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from modular_vtol_allocator.allocation.allocator import Allocator
from modular_vtol_model import load_vehicle
from modular_vtol_model.model.config import save_vehicle
from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
from modular_vtol_sim.cli.main import main


@pytest.fixture
def hexagon_file(tmp_path):
    """A ring of six strong-fan modules (T_bar = 5 N) that keeps rank 6 after a lost fan
    but cannot hover (ACAI's hexacopter)."""
    path = tmp_path / 'hexagon.yaml'
    save_vehicle(ring(dataclasses.replace(PROTOTYPE_MODULE, thrust_range=5.0), 6, 0.7), path)
    return path


def test_json_reports_the_n_minus_1_margin_and_every_case(vehicles_dir, capsys) -> None:
    status = main(
        [
            'analyze',
            str(vehicles_dir / 'planar3.yaml'),
            '--failures',
            '--failure-value',
            'stuck_at_hover',
            '--failure-pairs',
            '--json',
        ]
    )
    report = json.loads(capsys.readouterr().out)
    assert status == 0
    failures = report['failures']
    assert report['n_minus_1_margin'] == failures['n_minus_1_margin'] == 0.0  # 5-D set after a module freezes
    assert failures['failure_value'] == 'stuck_at_hover'
    assert failures['intact']['wrench_margin'] == pytest.approx(report['wrench_hover_margin'])
    assert len(failures['failures']) == 3 + 12 + 3
    for case in failures['failures']:
        assert set(case) >= {'label', 'can_hover', 'force_margin', 'torque_margin', 'wrench_margin'}
        assert case['wrench_margin'] <= failures['intact']['wrench_margin'] + 1e-9
    assert failures['survives_every_single_failure'] is True


def test_table_says_when_a_single_failure_loses_hover(hexagon_file, capsys) -> None:
    status = main(['analyze', str(hexagon_file), '--failures'])
    out = capsys.readouterr().out
    assert status == 0
    assert 'CANNOT hover after some single failure' in out
    row = next(line for line in out.splitlines() if line.strip().startswith('module 0 thrust lost'))
    assert row.split()[4] == 'NO'

    main(['analyze', str(hexagon_file), '--failures', '--json'])
    report = json.loads(capsys.readouterr().out)
    assert report['rank_fa'] == 6 and report['n_minus_1_margin'] < 0
    lost = report['failures']['failures'][0]
    assert lost['label'] == 'module 0 thrust lost' and lost['can_hover'] is False
    assert lost['wrench_set_dimension'] == 6 and lost['force_margin'] > 0 and lost['torque_margin'] > 0
    # the allocator's failure mode agrees: the hover wrench is unattainable with fan 0 stopped
    vehicle = load_vehicle(hexagon_file)
    allocator = Allocator(vehicle, mode='fa')
    allocator.set_failed_modules([0], commands=np.zeros((1, 4)))
    assert str(allocator.allocate(vehicle.hover_wrench()).status) == 'saturated'
    allocator.set_failed_modules([])
    assert str(allocator.allocate(vehicle.hover_wrench()).status) == 'exact'


def test_without_the_option_no_failure_keys(vehicles_dir, capsys) -> None:
    main(['analyze', str(vehicles_dir / 'single.yaml'), '--json'])
    report = json.loads(capsys.readouterr().out)
    assert 'failures' not in report and 'n_minus_1_margin' not in report


def test_bad_failure_value_is_a_user_error(vehicles_dir, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(['analyze', str(vehicles_dir / 'planar3.yaml'), '--failures', '--failure-value', 'melted'])
    assert exc.value.code == 2
    assert 'invalid choice' in capsys.readouterr().err


def test_design_writes_a_loadable_vehicle_and_compares_it(tmp_path, capsys) -> None:
    out = tmp_path / 'best.yaml'
    argv = [
        'design',
        '--modules',
        '3',
        '--keep-planar',
        '--population',
        '8',
        '--generations',
        '3',
        '--seed',
        '2',
        '-o',
        str(out),
        '--json',
    ]
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    vehicle = load_vehicle(out)
    assert vehicle.n_modules == 3 and np.allclose(vehicle.positions[:, 2], 0.0)
    assert vehicle.min_module_spacing() >= vehicle.module.diameter
    assert report['design']['objective_value'] >= report['ring']['objective_value'] - 1e-12
    assert report['design']['wrench_margin'] == pytest.approx(report['design']['objective_value'])
    assert report['stack']['in_design_space'] is False
    first = out.read_text()
    assert main(argv[:-1]) == 0  # text report, same seed: same file
    text = capsys.readouterr().out
    assert out.read_text() == first
    assert 'ring' in text and 'stack' in text and 'design' in text


def test_design_user_errors(tmp_path, capsys) -> None:
    out = str(tmp_path / 'x.yaml')
    assert main(['design', '--modules', '0', '-o', out]) == 2
    assert '--modules must be >= 1' in capsys.readouterr().err
    assert main(['design', '--modules', '3', '--payload-position', '0', '0', '0.1', '-o', out]) == 2
    assert 'needs --payload-mass' in capsys.readouterr().err
    assert (
        main(
            [
                'design',
                '--modules',
                '12',
                '--radius',
                '0.3',
                '--keep-planar',
                '--population',
                '5',
                '--generations',
                '1',
                '-o',
                out,
            ]
        )
        == 2
    )
    assert 'minimum spacing' in capsys.readouterr().err
