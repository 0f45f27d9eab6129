"""Nodes refuse bad configuration with exit status 2 and one line, never a traceback.

Runs only inside scripts/netns-run (each node starts a DDS participant)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PLANAR3 = REPO / 'config' / 'vehicles' / 'planar3.yaml'
CASES = {
    'sim_node, missing vehicle': (
        'modular_vtol_sim',
        'sim_node',
        ['-p', 'vehicle_file:=/no/such.yaml'],
        'no such file',
    ),
    'sim_node, integer for a float': (
        'modular_vtol_sim',
        'sim_node',
        ['-p', f'vehicle_file:={PLANAR3}', '-p', 'time_step:=1'],
        "expecting type 'DOUBLE'",
    ),
    'sim_node, bad scenario': (
        'modular_vtol_sim',
        'sim_node',
        ['-p', f'vehicle_file:={PLANAR3}', '-p', f'scenario_file:={PLANAR3}'],
        'unknown key',
    ),
    'controller_node, missing vehicle': (
        'modular_vtol_allocator',
        'controller_node',
        ['-p', 'vehicle_file:=/no/such.yaml'],
        'no such file',
    ),
    'controller_node, negative gain': (
        'modular_vtol_allocator',
        'controller_node',
        ['-p', f'vehicle_file:={PLANAR3}', '-p', 'position.kp:=[-1.0, 1.0, 1.0]'],
        '>= 0',
    ),
    'allocator_node, missing vehicle': (
        'modular_vtol_allocator',
        'allocator_node',
        ['-p', 'vehicle_file:=/no/such.yaml'],
        'no such file',
    ),
    'allocator_node, negative failsafe_hold': (
        'modular_vtol_allocator',
        'allocator_node',
        ['-p', f'vehicle_file:={PLANAR3}', '-p', 'failsafe_hold:=-0.5'],
        'failsafe_hold must be finite and >= 0',
    ),
}


@pytest.mark.ros
@pytest.mark.parametrize('case', sorted(CASES))
def test_bad_configuration_exits_2_with_one_line(ros_context, case):
    package, executable, args, problem = CASES[case]
    command = [str(Path(sys.prefix) / 'lib' / package / executable), '--ros-args', '-p', 'autostart:=true', *args]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    output = (result.stdout + result.stderr).strip()
    assert result.returncode == 2, output
    assert 'Traceback' not in output
    lines = [line for line in output.splitlines() if problem in line]
    assert len(lines) == 1, output
