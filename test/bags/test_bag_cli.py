"""``modular-vtol bag info|plot``, and the user errors of ``record``/``play``, without DDS."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from bags_support import msgtype_of, sample_messages
from rclpy.serialization import serialize_message

from modular_vtol_sim.bags.writer import BagWriter
from modular_vtol_sim.cli.commands.bag import extract_series, rpy_from_quaternion, series_figure
from modular_vtol_sim.cli.main import main

ROUNDS = 20
PERIOD_NS = 50_000_000
#: PNG file signature.
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


@pytest.fixture
def sample_bag(tmp_path: Path) -> Path:
    """A bag of every sample topic plus a disturbance, ROUNDS rounds 50 ms apart."""
    from geometry_msgs.msg import WrenchStamped

    path = tmp_path / 'sample'
    with BagWriter(path) as bag:
        handles: dict[str, int] = {}
        for i in range(ROUNDS):
            messages = sample_messages(i)
            disturbance = WrenchStamped()
            disturbance.wrench.force.x, disturbance.wrench.torque.z = 0.5 * i, -0.01 * i
            messages['/v/disturbance_wrench'] = disturbance
            for topic, msg in messages.items():
                if topic not in handles:
                    handles[topic] = bag.add_topic(topic, msgtype_of(msg))
                bag.write(handles[topic], 10**18 + i * PERIOD_NS, serialize_message(msg))
    return path


def test_bag_info_prints_topics_types_counts(sample_bag: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['bag', 'info', str(sample_bag)]) == 0
    out = capsys.readouterr().out
    assert f'Messages:          {7 * ROUNDS}' in out
    assert f'Duration:          {(ROUNDS - 1) * PERIOD_NS / 1e9:.9f}s' in out
    assert 'Files:             sample_0.mcap' in out
    for topic in ('/v/odom', '/v/module_commands', '/diagnostics', '/clock', '/v/disturbance_wrench'):
        line = next(line for line in out.splitlines() if f'Topic: {topic} ' in line)
        assert f'| Count: {ROUNDS} |' in line


def test_series_hold_the_recorded_values(sample_bag: Path) -> None:
    series = extract_series(str(sample_bag))
    t, position = series.position
    i = np.arange(ROUNDS)
    np.testing.assert_allclose(t, i + 7e-9 * i, rtol=0, atol=1e-12)  # odom's header stamps, sim time (/clock)
    a = 0.1 * i + 1e-7
    np.testing.assert_allclose(position, np.stack([-a, a, -2 * a], axis=1))  # ENU (a, -a, 2a) in NED
    np.testing.assert_allclose(series.attitude[1][:, 2], np.pi / 2 - a, atol=1e-12)  # ENU yaw a: NED heading
    assert series.commands[1].shape == (ROUNDS, 4, 4)
    np.testing.assert_allclose(series.commands[0], i + 0.999999999, rtol=0, atol=1e-12)  # the /clock received
    np.testing.assert_allclose(series.commands[1][:, 1, 0], a * 4)
    np.testing.assert_allclose(series.saturation[1], i % 2)
    np.testing.assert_allclose(np.linalg.norm(series.disturbance[1][:, :3], axis=1), 0.5 * i, atol=1e-12)


def test_rpy_inverts_a_zyx_rotation() -> None:
    roll, pitch, yaw = 0.3, -0.2, 2.5
    cr, sr, cp, sp, cy, sy = (f(v / 2) for v in (roll, pitch, yaw) for f in (math.cos, math.sin))
    q = (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )
    np.testing.assert_allclose(rpy_from_quaternion(*q), (roll, pitch, yaw), atol=1e-12)


def test_bag_plot_writes_a_png_with_every_panel(
    sample_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / 'plot.png'
    assert main(['bag', 'plot', str(sample_bag), '-o', str(out)]) == 0
    assert out.read_bytes()[:8] == PNG_MAGIC
    assert '7 panel(s)' in capsys.readouterr().out


def test_bag_figure_plots_the_recorded_values_per_panel(sample_bag: Path) -> None:
    import matplotlib.pyplot as plt

    i = np.arange(ROUNDS)
    a = 0.1 * i + 1e-7
    zero = np.zeros(ROUNDS)
    t_odom = i + 7e-9 * i  # odom's header stamps
    t_clock = i + 0.999999999  # unstamped messages: the /clock received with them
    # the disturbance (body FLU, unstamped) turned into world NED by the nearest odom's
    # attitude: level, NED heading pi/2 - a of the next round (the last round's own)
    heading = np.pi / 2 - a[np.minimum(i + 1, ROUNDS - 1)]
    # what sample_messages wrote, per panel: y label, x data and the y data of each line
    expected = [
        ('position (m, world NED)', t_odom, [-a, a, -2 * a]),
        ('attitude (deg, ZYX,\nbody FRD in world NED)', t_odom, [zero, zero, np.degrees(np.pi / 2 - a)]),
        ('thrust command T (N)', t_clock, [a * 4 * m for m in range(4)]),
        ('vane commands (deg)', t_clock, [np.degrees(a * (4 * m + k)) for m in range(4) for k in (1, 2, 3)]),
        ('allocator saturation\n(diagnostics)', t_clock, [i % 2]),
        ('disturbance force (N, world NED)', t_clock, [0.5 * i * np.cos(heading), 0.5 * i * np.sin(heading), zero]),
        ('disturbance torque (N m, body FRD)', t_clock, [zero, zero, 0.01 * i]),
    ]
    fig = series_figure(extract_series(str(sample_bag)))
    try:
        assert len(fig.axes) == len(expected)
        for ax, (ylabel, t, lines) in zip(fig.axes, expected, strict=True):
            assert ax.get_ylabel() == ylabel
            assert len(ax.lines) == len(lines)
            for line, y in zip(ax.lines, lines, strict=True):
                np.testing.assert_allclose(line.get_xdata(), t, rtol=0, atol=1e-12)
                np.testing.assert_allclose(line.get_ydata(), y, atol=1e-9)
        assert [ax.get_xlabel() for ax in fig.axes] == [''] * (len(expected) - 1) + ['sim time (s, header stamps)']
    finally:
        plt.close(fig)


def test_bag_plot_without_plottable_topics_is_a_user_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with BagWriter(tmp_path / 'b') as bag:
        bag.add_topic('/v/pose_setpoint', 'geometry_msgs/msg/PoseStamped')
    assert main(['bag', 'plot', str(tmp_path / 'b'), '-o', str(tmp_path / 'p.png')]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'nothing to plot' in err and '/v/pose_setpoint' in err


@pytest.mark.parametrize(
    ('argv', 'message'),
    [
        (['bag', 'info', '{tmp}/missing'], 'not a rosbag2 directory'),
        (['play', '{tmp}/missing'], 'not a rosbag2 directory'),
        (['play', '{tmp}', '--rate', '0'], '--rate must be > 0'),
        (['play', '{tmp}', '--start-offset', '-1'], '--start-offset must be >= 0'),
        (['record', '-o', '{tmp}'], 'exists already'),
        (['record', '-o', '{tmp}/new', '--split-size', '-1'], 'split size must be >= 0'),
        (['record', '-o', '{tmp}/new', '--queue-depth', '0'], 'queue depth must be >= 1'),
        (['record', '-o', '{tmp}/new', '--all', '/x'], 'either --all or topics'),
    ],
)
def test_user_errors_are_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and message in err and 'Traceback' not in err
    assert not (tmp_path / 'new').exists()
