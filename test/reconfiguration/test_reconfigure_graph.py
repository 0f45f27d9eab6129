"""The reconfiguration flight as a ROS graph: ring8 picks up 0.5 kg at 3 s and loses
module 4's fan at 6 s (config/scenarios/reconfigure.yaml). Only the sim knows; the
payload estimator and the failure detector find out and tell the controller and the
allocator through formation updates, and the vehicle holds its setpoint."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]


def test_the_graph_estimates_the_payload_detects_the_fan_and_holds_the_setpoint() -> None:
    scenario_file = REPO / 'config' / 'scenarios' / 'reconfigure.yaml'
    scenario = yaml.safe_load(scenario_file.read_text())
    payload = next(e['attach_payload'] for e in scenario['events'] if 'attach_payload' in e)
    stopped = next(e['stop_fan'] for e in scenario['events'] if 'stop_fan' in e)
    command = [
        str(Path(sys.prefix) / 'bin' / 'modular-vtol'),
        'run',
        str(REPO / 'config' / 'vehicles' / 'ring8.yaml'),
        '--scenario',
        str(scenario_file),
        '--lockstep',
        '--real-time-factor',
        '0',
        '--json',
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads(result.stdout)
    assert summary['final_position_error'] < 0.1, summary
    assert set(summary['exit_codes']) >= {'payload_estimator', 'failure_detector'}
    estimate = re.search(
        r'published formation update v1: payload ([0-9.]+) kg at \[([-0-9.]+), ([-0-9.]+)', result.stderr
    )
    assert estimate is not None, result.stderr[-3000:]
    mass, x, y = (float(v) for v in estimate.groups())
    assert mass == pytest.approx(payload['mass'], rel=0.05)
    assert abs(x - payload['position'][0]) < 0.02 and abs(y - payload['position'][1]) < 0.02
    assert f'published formation update v2: module {stopped} fan stopped' in result.stderr
    for node in ('controller_node', 'allocator_node'):
        assert re.search(rf'\[{node}\].*now on formation v2: .*fans stopped: {stopped}', result.stderr), node
