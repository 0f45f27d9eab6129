"""`colcon build` of the three packages, as a user with a full ROS 2 install builds them,
puts every executable where `ros2 run` looks and the packages in the ament index."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ('modular_vtol_model', 'modular_vtol_allocator', 'modular_vtol_sim')
EXECUTABLES = {
    'modular_vtol_allocator': ('allocator_node', 'controller_node', 'mavlink_bridge'),
    'modular_vtol_sim': ('sim_node', 'recorder_node', 'player_node', 'mavlink_vehicle', 'modular-vtol'),
}


def test_colcon_build_installs_ros2_run_layout(tmp_path):
    workspace = tmp_path / 'ws'
    shutil.copytree(REPO / 'src', workspace / 'src', ignore=shutil.ignore_patterns('*.egg-info', '__pycache__'))
    colcon = Path(sys.prefix) / 'bin' / 'colcon'
    result = subprocess.run([str(colcon), 'build'], cwd=workspace, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'Summary: 3 packages finished' in result.stdout
    install = workspace / 'install'
    for package in PACKAGES:
        assert (install / package / 'share' / 'ament_index' / 'resource_index' / 'packages' / package).is_file()
        assert (install / package / 'share' / package / 'package.xml').is_file()
    for package, executables in EXECUTABLES.items():
        for executable in executables:
            path = install / package / 'lib' / package / executable
            assert path.is_file() and os.access(path, os.X_OK), path
    assert (install / 'modular_vtol_sim' / 'share' / 'modular_vtol_sim' / 'launch' / 'closed_loop.launch.py').is_file()

    # The installed command line runs from the install space alone.
    site = [str(p) for p in install.glob('*/lib/python3.*/site-packages')]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(site))
    cli = install / 'modular_vtol_sim' / 'lib' / 'modular_vtol_sim' / 'modular-vtol'
    analysed = subprocess.run(
        [sys.executable, str(cli), 'analyze', str(REPO / 'config' / 'vehicles' / 'planar3.yaml'), '--json'],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert analysed.returncode == 0, analysed.stderr
    report = json.loads(analysed.stdout)
    assert (report['rank_fa'], report['rank_vt']) == (6, 4)
    assert (
        'ws/install'
        in subprocess.run(
            [sys.executable, '-c', 'import modular_vtol_model; print(modular_vtol_model.__file__)'],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
        ).stdout
    )
