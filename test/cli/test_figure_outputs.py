"""Figures of the command line: ``bag plot`` on the header stamps, frames on every axis,
saturation shaded, the formats written, and a bad output path refused before any work."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from modular_vtol_sim.bags.writer import BagWriter
from modular_vtol_sim.cli.main import main

REPO = Path(__file__).resolve().parents[2]
VEHICLES = REPO / 'config' / 'vehicles'
PLANAR3 = str(VEHICLES / 'planar3.yaml')
ANALYZE_REPORT = 'modular_vtol_sim.cli.commands.analyze.full_report'
#: Simulated flight: 6 s at 100 Hz, recorded in 0.6 s (a lockstep run ten times real time).
STEPS = 601
SIM_PERIOD_NS = 10_000_000
RECORD_PERIOD_NS = 1_000_000
RECORD_START_NS = 1_700_000_000 * 10**9
#: The disturbance window (s, sim time) and its force, world NED (N): 1 N east.
PUSH = (3.0, 5.0)
#: Allocations in this window (s) miss their setpoint.
SATURATED = (4.0, 4.5)
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'
MAGIC = {'png': PNG_MAGIC, 'pdf': b'%PDF', 'svg': b'<svg'}
METRES_PER_INCH = 0.0254


def _stamp(msg, ns: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)


@pytest.fixture
def flight_bag(tmp_path: Path) -> Path:
    """A recorded lockstep flight: header stamps and /clock in sim time (0-6 s), receive
    times 1 ms apart; odom in odom/base_link (ENU/FLU), level, at ENU (1, 2, 3) + t e_z."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    path = tmp_path / 'flight'
    with BagWriter(path) as bag:
        h = {
            'clock': bag.add_topic('/clock', 'rosgraph_msgs/msg/Clock'),
            'odom': bag.add_topic('/ring/odom', 'nav_msgs/msg/Odometry'),
            'dist': bag.add_topic('/ring/disturbance_wrench', 'geometry_msgs/msg/WrenchStamped'),
            'cmd': bag.add_topic('/ring/module_commands', 'std_msgs/msg/Float64MultiArray'),
            'set': bag.add_topic('/ring/wrench_setpoint', 'geometry_msgs/msg/WrenchStamped'),
            'ach': bag.add_topic('/ring/achieved_wrench', 'geometry_msgs/msg/WrenchStamped'),
            'diag': bag.add_topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray'),
        }
        for k in range(STEPS):
            sim_ns, rec = k * SIM_PERIOD_NS, RECORD_START_NS + k * RECORD_PERIOD_NS
            t = sim_ns / 1e9
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(sim_ns, 10**9)
            bag.write(h['clock'], rec, serialize_message(clock))
            odom = Odometry()
            _stamp(odom, sim_ns)
            odom.header.frame_id, odom.child_frame_id = 'odom', 'base_link'
            odom.pose.pose.position.x, odom.pose.pose.position.y, odom.pose.pose.position.z = 1.0, 2.0, 3.0 + t
            odom.pose.pose.orientation.w = 1.0
            bag.write(h['odom'], rec + 10, serialize_message(odom))
            dist = WrenchStamped()
            _stamp(dist, sim_ns)
            dist.header.frame_id = 'base_link'
            # level, yaw 0 in ENU: body FLU x points east, so 1 N east is body FLU x = 1
            dist.wrench.force.x = 1.0 if PUSH[0] <= t < PUSH[1] else 0.0
            dist.wrench.torque.z = 0.2  # body FLU z up = body FRD z -0.2
            bag.write(h['dist'], rec + 20, serialize_message(dist))
            # an unstamped topic: on the clock last received before it
            bag.write(h['cmd'], rec + 30, serialize_message(Float64MultiArray(data=[t, 0.0, 0.0, 0.0] * 3)))
            setpoint, achieved = WrenchStamped(), WrenchStamped()
            for msg in (setpoint, achieved):
                _stamp(msg, sim_ns)
                msg.header.frame_id = 'base_link_frd'
                msg.wrench.force.z = -20.0
            if SATURATED[0] <= t < SATURATED[1] - 1e-9:
                achieved.wrench.force.y = 0.5
            bag.write(h['set'], rec + 40, serialize_message(setpoint))
            bag.write(h['ach'], rec + 50, serialize_message(achieved))
            if k % 10 == 0:
                status = DiagnosticStatus(
                    name='allocator_node: allocation',
                    hardware_id='ring3',
                    values=[KeyValue(key='status', value='exact')],
                )
                diag = DiagnosticArray(status=[status])
                _stamp(diag, sim_ns)
                bag.write(h['diag'], rec + 60, serialize_message(diag))
    return path


def _panel(fig, prefix: str):
    return next(ax for ax in fig.axes if ax.get_ylabel().startswith(prefix))


def test_bag_plot_time_axis_is_the_header_stamps_in_sim_time(flight_bag: Path) -> None:
    import matplotlib.pyplot as plt

    from modular_vtol_sim.cli.commands.bag import extract_series, series_figure

    sim_t = np.arange(STEPS) * SIM_PERIOD_NS / 1e9
    fig = series_figure(extract_series(str(flight_bag)))
    try:
        position = _panel(fig, 'position')
        for line in position.lines:
            np.testing.assert_allclose(line.get_xdata(), sim_t, atol=1e-12)
        x = position.lines[0].get_xdata()
        assert x[-1] - x[0] == pytest.approx(6.0)  # 6 s of flight span 6 s, recorded in 0.6 s
        # ENU (1, 2, 3 + t) is NED (2, 1, -3 - t)
        np.testing.assert_allclose(
            [line.get_ydata() for line in position.lines], [2 + 0 * sim_t, 1 + 0 * sim_t, -3 - sim_t]
        )
        thrust = _panel(fig, 'thrust')
        assert [line.get_label() for line in thrust.lines] == ['module 0', 'module 1', 'module 2']
        np.testing.assert_allclose(thrust.lines[0].get_xdata(), sim_t, atol=1e-12)
        np.testing.assert_allclose(thrust.lines[0].get_ydata(), sim_t, atol=1e-12)
        force = _panel(fig, 'disturbance force')
        assert 'world NED' in force.get_ylabel()
        fx, fy, fz = (line.get_ydata() for line in force.lines)
        t = force.lines[1].get_xdata()
        pushed = (t >= PUSH[0] - 1e-9) & (t < PUSH[1] - 1e-9)
        np.testing.assert_allclose(fy, np.where(pushed, 1.0, 0.0), atol=1e-12)
        np.testing.assert_allclose(np.abs(fx) + np.abs(fz), 0.0, atol=1e-12)
        assert t[pushed].min() == pytest.approx(PUSH[0]) and t[pushed].max() == pytest.approx(PUSH[1] - 0.01)
        torque = _panel(fig, 'disturbance torque')
        assert 'body FRD' in torque.get_ylabel()
        np.testing.assert_allclose(torque.lines[2].get_ydata(), -0.2)
        assert 'world NED' in _panel(fig, 'attitude').get_ylabel()
        assert fig.axes[-1].get_xlabel().startswith('sim time (s')
        title = fig._suptitle.get_text()
        assert 'ring3' in title and 'flight' in title and '2023-11-14' in title
        # the saturated allocations, shaded on every panel
        for ax in fig.axes:
            spans = [(p.get_x(), p.get_x() + p.get_width()) for p in ax.patches]
            assert len(spans) == 1 and spans[0] == pytest.approx(SATURATED)
            legend = ax.get_legend()
            if legend is not None:  # outside the data, to the right of the axes
                assert legend.get_bbox_to_anchor().x0 >= ax.get_window_extent().x1
    finally:
        plt.close(fig)


def _png_dpi(data: bytes) -> float:
    at = data.index(b'pHYs')
    per_metre, _, _ = struct.unpack('>IIB', data[at + 4 : at + 13])
    return per_metre * METRES_PER_INCH


@pytest.mark.parametrize('fmt', ['png', 'svg', 'pdf'])
def test_bag_plot_writes_each_format(flight_bag: Path, tmp_path: Path, fmt: str, capsys) -> None:
    out = tmp_path / f'plot.{fmt}'
    assert main(['bag', 'plot', str(flight_bag), '-o', str(out)]) == 0
    data = out.read_bytes()
    assert MAGIC[fmt] in data[:400]
    if fmt == 'png':
        assert _png_dpi(data) == pytest.approx(150, abs=1)
    assert f'wrote {out}' in capsys.readouterr().out


@pytest.mark.parametrize('fmt', ['png', 'svg', 'pdf'])
def test_compare_writes_its_figure_where_it_is_told(tmp_path: Path, monkeypatch, fmt: str, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    out = tmp_path / 'figs' / f'sets.{fmt}'
    out.parent.mkdir()
    configs = [str(VEHICLES / 'single.yaml'), str(VEHICLES / 'planar3.yaml')]
    assert main(['compare', *configs, '--figure', str(out)]) == 0
    data = out.read_bytes()
    assert MAGIC[fmt] in data[:400]
    if fmt == 'png':
        assert _png_dpi(data) >= 150 - 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ['figs']  # nothing else written
    assert f'figure: {out}' in capsys.readouterr().out


def test_compare_without_figure_writes_nothing(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(['compare', str(VEHICLES / 'single.yaml')]) == 0
    assert list(tmp_path.iterdir()) == []
    assert 'figure:' not in capsys.readouterr().out


@pytest.mark.parametrize('fmt', ['svg', 'pdf'])
def test_analyze_plots_in_the_asked_format(tmp_path: Path, fmt: str, capsys) -> None:
    assert main(['analyze', str(VEHICLES / 'planar3.yaml'), '--plots', str(tmp_path), '--plot-format', fmt]) == 0
    assert MAGIC[fmt] in (tmp_path / f'planar3_attainable.{fmt}').read_bytes()[:400]
    capsys.readouterr()


def test_attainable_png_is_150_dpi(tmp_path: Path, capsys) -> None:
    assert main(['analyze', str(VEHICLES / 'single.yaml'), '--plots', str(tmp_path)]) == 0
    assert _png_dpi((tmp_path / 'single_attainable.png').read_bytes()) == pytest.approx(150, abs=1)
    capsys.readouterr()


def _refuse(*_args, **_kwargs):
    raise AssertionError('the work started before the output path was checked')


@pytest.mark.parametrize(
    ('argv', 'patch'),
    [
        (['bag', 'plot', '{tmp}/no-bag-here', '-o', '{out}'], 'modular_vtol_sim.cli.commands.bag.extract_series'),
        (['simulate', PLANAR3, '--plot', '{out}'], 'modular_vtol_sim.cli.commands.simulate.run_closed_loop'),
        (['sweep', PLANAR3, '--runs', '2', '--plot', '{out}'], 'modular_vtol_sim.loop.sweep.run_sweep'),
        (['compare', PLANAR3, '--figure', '{out}'], 'modular_vtol_sim.cli.commands.compare.full_report'),
        (['analyze', PLANAR3, '--plots', '{tmp}', '--plot-format', 'txt'], ANALYZE_REPORT),
    ],
)  # fmt: skip
def test_bad_figure_path_fails_fast_with_one_line(
    tmp_path: Path, monkeypatch, capsys, argv: list[str], patch: str
) -> None:
    monkeypatch.setattr(patch, _refuse)
    monkeypatch.chdir(tmp_path)
    out = tmp_path / 'x.txt'
    assert main([a.format(tmp=tmp_path, out=out) for a in argv]) == 2
    captured = capsys.readouterr()
    assert captured.err.count('\n') == 1 and 'Traceback' not in captured.err
    assert ('x.txt' in captured.err or 'txt' in captured.err) and 'png' in captured.err
    assert 'svg' in captured.err and 'pdf' in captured.err
    assert captured.out == ''  # no progress bar, no report
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no CSV, no figure


def test_figure_in_a_missing_folder_fails_fast(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setattr('modular_vtol_sim.cli.commands.simulate.run_closed_loop', _refuse)
    out = tmp_path / 'missing' / 'run.png'
    assert main(['simulate', str(VEHICLES / 'planar3.yaml'), '--plot', str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and str(out) in err and 'does not exist' in err
