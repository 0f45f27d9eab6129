"""``modular-vtol analyze`` attainable-set output, ``--plots``, disturbances and ``compare``."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from modular_vtol_model import load_vehicle
from modular_vtol_sim.cli.main import main

PRESETS = ('single', 'stacked2', 'planar2', 'planar3')
PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'


def run_json(capsys, *argv: str) -> tuple[int, object]:
    status = main(list(argv))
    return status, json.loads(capsys.readouterr().out)


@pytest.mark.parametrize('name', PRESETS)
def test_json_has_the_attainable_set_keys_with_brute_force_values(name: str, vehicles_dir, capsys) -> None:
    path = vehicles_dir / f'{name}.yaml'
    status, report = run_json(capsys, 'analyze', str(path), '--json')
    assert status == 0
    for key in ('rank_fa', 'rank_vt', 'total_mass', 'hover_thrust_per_module', 'formation'):
        assert key in report  # the structural keys stay
    vehicle = load_vehicle(path)
    lower, upper = vehicle.wrench_box()
    box = np.array(list(itertools.product(*zip(lower, upper, strict=False))))
    for key, matrix in (('force_set', vehicle.force_matrix), ('torque_set', vehicle.torque_matrix)):
        hull = ConvexHull(box @ matrix.T)
        entry = report[key]
        assert entry['volume'] == pytest.approx(hull.volume, rel=1e-9)
        assert entry['n_vertices'] == len(hull.vertices)
        assert entry['n_facets'] >= 4 and entry['hover_margin'] > 0
    assert report['hover']['feasible'] is True
    # undisturbed: the vertical force margin is N T_bar (thrust range about T_hov)
    assert report['force_set']['hover_margin'] == pytest.approx(vehicle.n_modules * vehicle.module.thrust_range)
    assert report['wrench_hover_margin'] >= 0.0
    assert report['max_payload_kg'] is None  # balanced payload never blocks undisturbed hover
    assert report['max_payload_search_limit_kg'] == pytest.approx(10 * vehicle.n_modules * vehicle.module.mass)


def test_disturbance_that_eq22_accepts_but_cannot_be_resisted(vehicles_dir, capsys) -> None:
    path = str(vehicles_dir / 'stacked2.yaml')
    status, report = run_json(capsys, 'analyze', path, '--json', '--disturbance-force', '2.2', '0', '0')
    assert status == 1
    assert report['hover']['feasible'] is False and report['hover']['eq22_necessary_condition'] is True
    assert report['wrench_hover_margin'] < 0 < report['force_set']['hover_margin']
    assert report['max_disturbance_force']['+x'] == pytest.approx(2.1005844, rel=1e-6)


def test_exit_status_is_1_only_when_a_disturbance_was_asked_about(vehicles_dir, capsys) -> None:
    """An off-axis payload on the planar pair makes a roll torque it cannot balance."""
    args = [
        'analyze',
        str(vehicles_dir / 'planar2.yaml'),
        '--json',
        '--payload-mass',
        '1.0',
        '--payload-position',
        '0.2',
        '0.1',
        '0.3',
    ]
    status, report = run_json(capsys, *args)
    assert status == 0 and report['hover']['feasible'] is False
    assert report['max_disturbance_force']['+x'] is None
    status, report = run_json(capsys, *args, '--disturbance-torque', '0', '0', '0')
    assert status == 1 and report['hover']['feasible'] is False


def test_disturbance_text_report_and_payload_limit(vehicles_dir, capsys) -> None:
    path = str(vehicles_dir / 'stacked2.yaml')
    status = main(['analyze', path, '--disturbance-force', '1.8', '0', '0', '--payload-offset-z', '-2.0'])
    out = capsys.readouterr().out
    assert status == 0
    assert 'can hover (exact, eq. 23)        yes' in out
    mass = float(out.split('max balanced payload')[1].split()[0])
    assert 0.3 < mass < 1.0


def test_plots_are_written_for_every_preset(vehicles_dir, tmp_path, capsys) -> None:
    paths = [str(vehicles_dir / f'{name}.yaml') for name in PRESETS]
    status, reports = run_json(capsys, 'analyze', *paths, '--json', '--plots', str(tmp_path / 'figs'))
    assert status == 0
    for name, report in zip(PRESETS, reports, strict=False):
        png = tmp_path / 'figs' / f'{name}_attainable.png'
        assert report['plot'] == str(png)
        data = png.read_bytes()
        assert data.startswith(PNG_SIGNATURE) and 20_000 < len(data) < 300_000


def _box_image(vehicle, matrix) -> np.ndarray:
    """Every vertex of the actuator box mapped by ``matrix``: the set's points, brute force."""
    lower, upper = vehicle.wrench_box()
    return np.array(list(itertools.product(*zip(lower, upper, strict=False)))) @ matrix.T


def test_sets_figure_draws_both_sets_framed_on_their_extent_with_hover(vehicles_dir) -> None:
    import matplotlib.pyplot as plt

    from modular_vtol_sim.cli.plots.attainable_plots import vehicle_sets_figure

    vehicle = load_vehicle(vehicles_dir / 'planar3.yaml')
    hover = vehicle.hover_wrench()
    fig = vehicle_sets_figure(vehicle)
    try:
        assert len(fig.axes) == 2
        panels = (('f', 'N', vehicle.force_matrix, hover[:3]), (r'$\tau$', 'N m', vehicle.torque_matrix, hover[3:]))
        for ax, (symbol, units, matrix, point) in zip(fig.axes, panels, strict=True):
            assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()) == (
                f'{symbol}x ({units})',
                f'{symbol}y ({units})',
                f'{symbol}z ({units}, down)',
            )
            assert len(ax.lines) == 0 and len(ax.collections) == 2  # the shaded set and the hover marker
            marker = ax.collections[1]
            assert marker.get_label() == 'hover'  # attainable
            np.testing.assert_allclose(np.ravel(marker._offsets3d), point, atol=1e-12)
            points = np.vstack([_box_image(vehicle, matrix), point])
            lo, hi = points.min(axis=0), points.max(axis=0)
            pad = 0.05 * (hi - lo).max()
            np.testing.assert_allclose(ax.get_xlim(), (lo[0] - pad, hi[0] + pad), rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(ax.get_ylim(), (lo[1] - pad, hi[1] + pad), rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(ax.get_zlim(), (hi[2] + pad, lo[2] - pad), rtol=1e-9, atol=1e-9)  # z down
        assert fig.axes[0].get_title().startswith('(a) $\\Phi_f$')
        assert fig.axes[1].get_title().startswith('(b) $\\Phi_\\tau$')
    finally:
        plt.close(fig)


def test_comparison_figure_has_a_force_and_a_torque_panel_per_vehicle(vehicles_dir) -> None:
    import matplotlib.pyplot as plt

    from modular_vtol_sim.cli.plots.attainable_plots import comparison_figure

    names = ('planar2', 'planar3')
    vehicles = [load_vehicle(vehicles_dir / f'{name}.yaml') for name in names]
    fig = comparison_figure(vehicles)
    try:
        assert len(fig.axes) == 2 * len(vehicles)
        for row, (symbol, units, label) in enumerate((('f', 'N', '$\\Phi_f$'), (r'$\tau$', 'N m', '$\\Phi_\\tau$'))):
            axes = fig.axes[row * len(vehicles) : (row + 1) * len(vehicles)]
            images = [_box_image(v, v.force_matrix if row == 0 else v.torque_matrix) for v in vehicles]
            half = np.max([p.max(axis=0) - p.min(axis=0) for p in images], axis=0) / 2 * 1.05
            for ax, vehicle, points in zip(axes, vehicles, images, strict=True):
                assert ax.get_title().startswith(f'{vehicle.name} {label}\nvolume ')
                assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()) == (
                    f'{symbol}x ({units})',
                    f'{symbol}y ({units})',
                    f'{symbol}z ({units}, down)',
                )
                hover = vehicle.hover_wrench()[3 * row : 3 * row + 3]
                np.testing.assert_allclose(np.ravel(ax.collections[1]._offsets3d), hover, atol=1e-12)
                centre = (points.max(axis=0) + points.min(axis=0)) / 2  # a zonotope is centrally symmetric
                np.testing.assert_allclose(ax.get_xlim(), centre[0] + np.array([-1, 1]) * half[0], atol=1e-9)
                np.testing.assert_allclose(ax.get_ylim(), centre[1] + np.array([-1, 1]) * half[1], atol=1e-9)
                np.testing.assert_allclose(ax.get_zlim(), centre[2] + np.array([1, -1]) * half[2], atol=1e-9)
    finally:
        plt.close(fig)


def test_compare_prints_a_table_and_writes_one_figure(vehicles_dir, tmp_path, capsys) -> None:
    figure = tmp_path / 'compare.png'
    paths = [str(vehicles_dir / f'{name}.yaml') for name in PRESETS]
    status = main(['compare', *paths, '--figure', str(figure)])
    out = capsys.readouterr().out
    assert status == 0
    rows = [line for line in out.splitlines() if line.startswith('| ')]
    assert len(rows) == 1 + len(PRESETS)
    cells = {row.split('|')[1].strip(): [c.strip() for c in row.split('|')[1:-1]] for row in rows[1:]}
    assert cells['planar3'][2] == '6 / 4' and cells['planar2'][2] == '5 / 4'
    assert float(cells['planar3'][3]) == pytest.approx(464.6, rel=1e-3)
    assert cells['single'][11] == '0.000'  # one module cannot resist a lateral force
    data = figure.read_bytes()
    assert data.startswith(PNG_SIGNATURE) and 50_000 < len(data) < 600_000  # 150 dpi


@pytest.mark.parametrize(
    'argv, message',
    [
        (['--payload-search-limit', '-1'], '--payload-search-limit must be > 0'),
        (['--disturbance-force', 'nan', '0', '0'], 'must be finite'),
    ],
)
def test_bad_arguments_give_one_line_and_status_2(argv, message, vehicles_dir, capsys) -> None:
    status = main(['analyze', str(vehicles_dir / 'planar3.yaml'), *argv])
    err = capsys.readouterr().err
    assert status == 2
    assert message in err and len(err.strip().splitlines()) == 1
