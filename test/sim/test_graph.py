"""The closed loop as three node processes (sim, controller, allocator) over DDS.

Runs only inside scripts/netns-run (loopback-only network namespace)."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from modular_vtol_allocator.control.controller import select_mode
from modular_vtol_allocator.ros.messages import stamp_to_seconds
from modular_vtol_model.model.config import load_vehicle
from modular_vtol_sim.bags.reader import iter_decoded, read_summary
from modular_vtol_sim.loop.flight_phases import flight_figures, phases_from_windows
from modular_vtol_sim.plant.scenario import load_scenario
from modular_vtol_sim.ros.runner import RunOptions, load_node_parameters, run_graph

REPO = Path(__file__).resolve().parents[2]
PLANAR3 = REPO / 'config' / 'vehicles' / 'planar3.yaml'
SIM_PARAMETERS = load_node_parameters(REPO / 'config' / 'params' / 'sim.yaml')

SCENARIO = """
name: graph_hover
duration: 8.0
setpoint: {position: [0.0, 0.0, -1.0], yaw: 0.0}
initial: {position: [0.1, -0.05, -0.95]}     # start 12 cm off the setpoint
actuators: {thrust_time_constant: 0.02, vane_rate_limit: 10.0}
"""


@pytest.mark.ros
def test_three_node_processes_hover_within_5_cm_after_5_s(ros_context, tmp_path):
    scenario_file = tmp_path / 'graph_hover.yaml'
    scenario_file.write_text(SCENARIO)
    scenario = load_scenario(scenario_file)
    vehicle = scenario.vehicle_for(load_vehicle(PLANAR3))
    options = RunOptions(
        vehicle_file=PLANAR3,
        vehicle=vehicle,
        setpoint=scenario.setpoint,
        duration=8.0,
        scenario_file=scenario_file,
        namespace='/graph_test',
        record_dir=tmp_path / 'bag',
        real_time_factor=0.0,
        lockstep=True,
    )
    log = io.StringIO()
    summary = run_graph(options, select_mode(vehicle).value, log=log, settle_time=5.0)
    output = log.getvalue()
    for node in ('sim_node', 'controller_node', 'allocator_node', 'recorder_node'):
        assert f'[{node}]' in output  # three processes, each with its prefixed log
        assert summary.exit_codes[node] == 0, output[-3000:]
    assert 'leaked' not in output  # no extension reports leaked objects at exit
    assert 'FATAL' not in output and 'Traceback' not in output, output[-3000:]  # a clean stop of every node
    assert summary.sim_time >= 8.0
    assert summary.max_position_error_after_settle < 0.05, output[-3000:]
    assert summary.final_position_error < 0.05
    assert summary.max_attitude_error_deg < 1.0
    # The recorder ran as a fourth process and closed a readable bag on SIGINT; the
    # per-phase figures from it agree with what the runner saw live.
    counts = {t.name: t.count for t in read_summary(tmp_path / 'bag').topics}
    assert counts['/graph_test/odom'] > 1000 and counts['/graph_test/module_commands'] > 1000
    # The whole flight is in the bag: the recorder subscribed before the plant's first
    # step (the first odom is the initial state, stamped before one time step), and
    # no publish period of the flight is missing up to its end.
    stamps = [stamp_to_seconds(msg.header.stamp) for _, _, msg in iter_decoded(tmp_path / 'bag', ['/graph_test/odom'])]
    assert stamps[0] < SIM_PARAMETERS['time_step']
    publish_period = 1.0 / SIM_PARAMETERS['publish_rate']
    flight = sorted(set(stamps))
    assert max(later - earlier for earlier, later in zip(flight, flight[1:], strict=False)) < 1.5 * publish_period
    assert flight[-1] >= 8.0
    hover, settled = flight_figures(
        tmp_path / 'bag', phases_from_windows(8.0, [('settled', 5.0, 8.0)]), scenario.setpoint.position
    )
    assert hover.max_position_error > 0.1  # it started 12 cm off
    assert settled.max_position_error < 0.05
    assert settled.saturated_fraction == 0.0
