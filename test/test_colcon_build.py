"""`colcon build` of the three packages, as a user with a full ROS 2 install builds them,
puts every executable where `ros2 run` looks, the packages in the ament index and the
config files in each package's share directory, where the parameter files'
``package://`` names find them from any working folder."""

from __future__ import annotations

import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ('modular_vtol_model', 'modular_vtol_allocator', 'modular_vtol_sim')
EXECUTABLES = {
    'modular_vtol_allocator': (
        'allocator_node',
        'controller_node',
        'mavlink_bridge',
        'payload_estimator',
        'failure_detector',
    ),
    'modular_vtol_sim': ('sim_node', 'recorder_node', 'player_node', 'mavlink_vehicle', 'modular-vtol'),
}


CONFIG = REPO / 'config'

#: The owning package of each shipped config file: vehicles with the model, the parameter
#: files of the allocator's nodes and the MAVLink output maps with the allocator,
#: scenarios, the parameter files of the sim's nodes and the runner's Fast DDS profile
#: with the sim.
INSTALLED_CONFIG = {
    'modular_vtol_model': sorted(CONFIG.glob('vehicles/*.yaml')),
    'modular_vtol_allocator': [
        CONFIG / 'params' / f'{node}.yaml'
        for node in ('allocator', 'controller', 'mavlink_bridge', 'payload_estimator', 'failure_detector')
    ]
    + sorted(CONFIG.glob('mavlink/*.yaml')),
    'modular_vtol_sim': [CONFIG / 'params' / f'{node}.yaml' for node in ('sim', 'mavlink_vehicle')]
    + sorted(CONFIG.glob('scenarios/*.yaml'))
    + [CONFIG / 'dds' / 'fastdds_writers.xml'],
}

#: Wall seconds for an installed node to load its vehicle and say so.
NODE_START_TIMEOUT = 120.0


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """A colcon workspace outside the repository with the three packages built."""
    workspace = tmp_path_factory.mktemp('colcon') / 'ws'
    shutil.copytree(REPO / 'src', workspace / 'src', ignore=shutil.ignore_patterns('*.egg-info', '__pycache__'))
    colcon = Path(sys.prefix) / 'bin' / 'colcon'
    result = subprocess.run([str(colcon), 'build'], cwd=workspace, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'Summary: 3 packages finished' in result.stdout
    return workspace


def _install_env(install: Path, ament: bool) -> dict[str, str]:
    """The environment of the install space alone (its site-packages first); with
    ``ament``, AMENT_PREFIX_PATH as a sourced install/setup.bash sets it."""
    site = [str(p) for p in install.glob('*/lib/python3.*/site-packages')]
    env = {k: v for k, v in os.environ.items() if k != 'AMENT_PREFIX_PATH'}
    env['PYTHONPATH'] = os.pathsep.join(site)
    if ament:
        env['AMENT_PREFIX_PATH'] = os.pathsep.join(str(install / package) for package in PACKAGES)
    return env


def test_colcon_build_installs_ros2_run_layout(workspace, tmp_path):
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
    env = _install_env(install, ament=False)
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


def test_config_files_are_installed_in_their_package_share(workspace):
    install = workspace / 'install'
    for package, files in INSTALLED_CONFIG.items():
        assert files
        share = install / package / 'share' / package
        for source in files:
            installed = share / source.relative_to(REPO)
            assert installed.is_file() and not installed.is_symlink(), installed
            assert installed.read_bytes() == source.read_bytes(), installed
    assert len(INSTALLED_CONFIG['modular_vtol_model']) == len(list(CONFIG.glob('vehicles/*.yaml'))) >= 4
    assert len(INSTALLED_CONFIG['modular_vtol_sim']) >= 2 + 5


_RESOLVE = """
import sys, yaml
from modular_vtol_allocator.mavlink.output_map import load_output_map
from modular_vtol_model.model.config import load_vehicle
from modular_vtol_model.model.paths import resolve_path
for params in sys.argv[1:]:
    values = next(iter(yaml.safe_load(open(params)).values()))['ros__parameters']
    vehicle = load_vehicle(values['vehicle_file'])
    print(resolve_path(values['vehicle_file']), vehicle.n_modules)
    if values.get('output_map_file'):
        load_output_map(values['output_map_file'], vehicle.n_modules)
        print(resolve_path(values['output_map_file']))
"""


@pytest.mark.parametrize('ament', [False, True], ids=['install-prefix', 'AMENT_PREFIX_PATH'])
def test_installed_parameter_files_find_their_vehicle_from_another_folder(workspace, tmp_path, ament):
    install = workspace / 'install'
    params = install / 'modular_vtol_allocator' / 'share' / 'modular_vtol_allocator' / 'config' / 'params'
    files = [params / 'allocator.yaml', params / 'mavlink_bridge.yaml']
    for path in files:  # installed parameter files name package files, not checkout paths
        values = next(iter(yaml.safe_load(path.read_text()).values()))['ros__parameters']
        assert values['vehicle_file'] == 'package://modular_vtol_model/config/vehicles/planar3.yaml'
    result = subprocess.run(
        [sys.executable, '-c', _RESOLVE, *map(str, files)],
        cwd=tmp_path,
        env=_install_env(install, ament),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    vehicle = install / 'modular_vtol_model' / 'share' / 'modular_vtol_model' / 'config' / 'vehicles' / 'planar3.yaml'
    output_map = install / 'modular_vtol_allocator' / 'share' / 'modular_vtol_allocator' / 'config' / 'mavlink'
    assert result.stdout.splitlines() == [
        f'{vehicle} 3',
        f'{vehicle} 3',
        str(output_map / 'planar3_ardupilot.yaml'),
    ]


@pytest.mark.ros
def test_installed_allocator_node_starts_from_another_folder(ros_context, workspace, tmp_path):
    """``ros2 run modular_vtol_allocator allocator_node --ros-args --params-file <share>/...``
    with the working folder outside the repository and the workspace: the node loads the
    vehicle its parameter file names (it logs the vehicle once loaded), then stops on SIGINT."""
    install = workspace / 'install'
    share = install / 'modular_vtol_allocator' / 'share' / 'modular_vtol_allocator'
    node = install / 'modular_vtol_allocator' / 'lib' / 'modular_vtol_allocator' / 'allocator_node'
    process = subprocess.Popen(
        [
            sys.executable,
            str(node),
            '--ros-args',
            '-p',
            'autostart:=true',
            '--params-file',
            str(share / 'config' / 'params' / 'allocator.yaml'),
        ],
        cwd=tmp_path,
        env=_install_env(install, ament=True),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        text=True,
    )
    lines: queue.Queue[str | None] = queue.Queue()

    def pump() -> None:
        assert process.stdout is not None
        for line in process.stdout:
            lines.put(line)
        lines.put(None)

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    output: list[str] = []
    try:
        while True:
            line = lines.get(timeout=NODE_START_TIMEOUT)
            if line is None or 'allocating for planar3 (3 modules)' in line:
                break
            output.append(line)
        assert line is not None, ''.join(output)
        process.send_signal(signal.SIGINT)
        process.wait(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        reader.join(timeout=10)
    assert process.returncode == 0, ''.join(output)
