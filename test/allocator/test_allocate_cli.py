"""``modular-vtol allocate``: one wrench, batch CSV, user errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from modular_vtol_model import load_vehicle
from modular_vtol_sim.cli.main import main


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize('mode', ['fa', 'vt'])
def test_single_wrench_json(vehicles_dir: Path, capsys: pytest.CaptureFixture[str], mode: str) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    fz = vehicle.hover_wrench()[2] - 1.0
    code, out, _ = _run(
        capsys,
        'allocate',
        str(vehicles_dir / 'planar3.yaml'),
        '--wrench',
        '0.2',
        '0',
        str(fz),
        '0',
        '0.05',
        '0',
        '--mode',
        mode,
        '--json',
    )
    assert code == 0
    report = json.loads(out)
    assert report['status'] == 'exact'
    commands = np.array(report['commands'])
    assert commands.shape == (3, 4)
    assert len(report['achieved_wrench']) == 6
    assert report['achieved_wrench'][2] == pytest.approx(fz, abs=1e-6)
    assert report['residual'] <= 1e-6
    assert commands[:, 0].sum() == pytest.approx(-fz, abs=1e-6)


def test_saturated_text_output(vehicles_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(
        capsys, 'allocate', str(vehicles_dir / 'single.yaml'), '--wrench', '0', '0', '-40', '0', '0', '0'
    )
    assert code == 0
    assert 'saturated' in out and 'module 0 thrust upper' in out


def test_batch_writes_one_row_per_input(vehicles_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    source, destination = tmp_path / 'in.csv', tmp_path / 'out.csv'
    hover = vehicle.hover_wrench()
    rows = [hover + [0.05 * k, 0, -0.1 * k, 0.005 * k, 0, 0] for k in range(20)] + [hover + [0, 0, -30, 0, 0, 0]]
    with source.open('w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(['fx', 'fy', 'fz', 'tx', 'ty', 'tz'])
        writer.writerows(rows)
    code, out, _ = _run(
        capsys, 'allocate', str(vehicles_dir / 'planar3.yaml'), '--batch', str(source), '--out', str(destination)
    )
    assert code == 0
    assert 'median' in out and 'p99' in out and '(1 saturated)' in out
    with destination.open() as handle:
        written = list(csv.DictReader(handle))
    assert len(written) == len(rows)
    assert [r['status'] for r in written] == ['exact'] * 20 + ['saturated']
    assert float(written[5]['achieved_fz']) == pytest.approx(rows[5][2], abs=1e-6)
    assert float(written[0]['m0_thrust']) == pytest.approx(vehicle.hover_thrust, abs=1e-9)


@pytest.mark.parametrize(
    ('args', 'message'),
    [
        ([], 'give exactly one of --wrench or --batch'),
        (['--batch', 'x.csv'], '--batch needs --out'),
        (['--wrench', '0', '0', 'nan', '0', '0', '0'], '--wrench must be 6 finite numbers'),
        (['--batch', 'missing.csv', '--out', 'o.csv'], 'missing.csv: no such file'),
    ],
)
def test_user_errors_exit_2_with_one_line(
    vehicles_dir: Path,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    args: list[str],
    message: str,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    code, _, err = _run(capsys, 'allocate', str(vehicles_dir / 'planar3.yaml'), *args)
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1


def test_bad_batch_header(vehicles_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    source = tmp_path / 'in.csv'
    source.write_text('a,b,c\n1,2,3\n')
    code, _, err = _run(
        capsys, 'allocate', str(vehicles_dir / 'planar3.yaml'), '--batch', str(source), '--out', str(tmp_path / 'o.csv')
    )
    assert code == 2 and 'header must be fx,fy,fz,tx,ty,tz' in err
