"""``modular-vtol demo --scenario reconfigure`` through the real graph, on a shortened copy
of the shipped scenario: ring8 (named by the scenario) picks up the payload, the payload
estimator and the failure detector publish their formation updates, and the report and
the plot split the flight at the events and mark the updates.

Runs only inside scripts/netns-run (loopback-only network namespace). How well the flight
holds after the stopped fan is not judged here: that depends on the machine's load (the
detector's single declaration is tested in test/estimation/test_failure_detector_rearm.py)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from modular_vtol_sim.bags.reader import read_summary
from modular_vtol_sim.loop.flight_phases import read_flight

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]
SHIPPED = REPO / 'config' / 'scenarios' / 'reconfigure.yaml'
#: The shortened flight: payload picked up at 1 s, fan stopped at 3 s, 3.5 s in all.
PAYLOAD_AT, FAN_AT, DURATION = 1.0, 3.0, 3.5
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


def shortened_scenario(folder: Path) -> tuple[Path, dict]:
    data = yaml.safe_load(SHIPPED.read_text())
    data['name'] = 'reconfigure_short'
    data['duration'] = DURATION
    payload = next(e for e in data['events'] if 'attach_payload' in e)
    stop = next(e for e in data['events'] if 'stop_fan' in e)
    payload['time'], stop['time'] = PAYLOAD_AT, FAN_AT
    data['events'] = [payload, stop]
    path = folder / 'reconfigure_short.yaml'
    path.write_text(yaml.safe_dump(data))
    return path, data


def test_the_demo_splits_the_flight_at_the_events_and_marks_the_updates(ros_context, tmp_path: Path) -> None:  # noqa: ANN001
    scenario_file, data = shortened_scenario(tmp_path)
    payload = data['events'][0]['attach_payload']
    fan = data['events'][1]['stop_fan']
    output = tmp_path / 'out'
    command = [
        str(Path(sys.prefix) / 'bin' / 'modular-vtol'),
        'demo',
        '--scenario',
        str(scenario_file),
        '--real-time-factor',
        '0',
        '-o',
        str(output),
        '--json',
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout)
    assert report['vehicle'] == 'ring8'  # the scenario's vehicle: no --config given
    assert set(report['run']['exit_codes']) >= {'payload_estimator', 'failure_detector', 'recorder_node'}

    # the project's N-1 analysis: ring8 with the payload survives any one stopped fan
    failures = report['failures']
    assert failures['survives_every_single_stopped_fan'] and failures['n_minus_1_margin'] > 0
    assert failures['payload_kg'] == payload['mass']
    assert [s['fans_stopped'] for s in failures['stopped_fans']] == [[fan]]

    # phases: hover until the first event, then one per event, named after it
    names = ['hover', f"payload attached {payload['mass']:g} kg", f'module {fan} fan stopped']
    phases = report['phases']
    assert [(p['phase'], p['start'], p['end']) for p in phases] == [
        (names[0], 0.0, PAYLOAD_AT),
        (names[1], PAYLOAD_AT, FAN_AT),
        (names[2], FAN_AT, DURATION),
    ]
    assert report['events'] == [{'time': PAYLOAD_AT, 'label': names[1]}, {'time': FAN_AT, 'label': names[2]}]
    hover, carrying, _ = phases
    assert hover['odom_samples'] > 100 and hover['max_position_error'] < 0.01
    assert carrying['max_position_error'] < 0.25  # it sags until the estimate is in
    assert hover['formation_version_at_end'] == 0 and hover['formation_updates'] == []

    # the estimated payload, published in the phase that picked it up, and flown by the
    # allocator before that phase ends
    estimated = carrying['formation_updates'][0]
    assert (estimated['version'], estimated['kind']) == (1, 'estimated')
    assert PAYLOAD_AT < estimated['time'] < FAN_AT
    mass = re.match(r'payload ([0-9.]+) kg at', estimated['change'])
    assert mass is not None and float(mass.group(1)) == pytest.approx(payload['mass'], rel=0.05)
    reported = read_flight(report['bag']).allocator_versions  # (time, version) on /diagnostics
    assert carrying['formation_version_at_end'] >= 1, (estimated, reported)

    # the stopped fan, detected in its phase
    detected = [u for u in report['formation_updates'] if u['kind'] == 'detected']
    assert detected and detected[0]['change'] == f'module {fan} fan stopped'
    assert FAN_AT <= detected[0]['time'] < FAN_AT + 0.5

    # the plot: the events and every update marked, from the bag's formation_update topic
    assert Path(report['plot']).read_bytes()[:8] == PNG_MAGIC
    marked = {(m['time'], m['kind']) for m in report['plot_markers']}
    assert {(PAYLOAD_AT, 'event'), (FAN_AT, 'event')} <= marked
    assert {(u['time'], u['kind']) for u in report['formation_updates']} <= marked
    counts = {t.name: t.count for t in read_summary(report['bag']).topics}
    assert counts['/demo/formation_update'] >= len(report['formation_updates']) >= 2
