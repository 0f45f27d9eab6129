"""modular_vtol_model must import and work where no ROS module can be imported."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

PROGRAM = r"""
import importlib, importlib.abc, pkgutil, sys

BLOCKED = ('rclpy', 'rosidl', 'rcl_interfaces', 'builtin_interfaces', 'std_msgs', 'geometry_msgs',
           'nav_msgs', 'diagnostic_msgs', 'rosbags', 'proxsuite', 'pymavlink', 'matplotlib')

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in BLOCKED:
            raise ImportError(f'{name} is blocked in this test')
        return None

sys.meta_path.insert(0, Block())
import modular_vtol_model
for info in pkgutil.walk_packages(modular_vtol_model.__path__, 'modular_vtol_model.'):
    importlib.import_module(info.name)
vehicle = modular_vtol_model.load_vehicle(sys.argv[1])
assert vehicle.ranks() == (6, 4), vehicle.ranks()
loaded = sorted(m for m in sys.modules if m.split('.')[0] in BLOCKED)
assert not loaded, loaded
print('ok')
"""


def test_model_imports_without_any_ros_module():
    result = subprocess.run(
        [sys.executable, '-c', PROGRAM, str(REPO / 'config' / 'vehicles' / 'planar3.yaml')],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().endswith('ok')
