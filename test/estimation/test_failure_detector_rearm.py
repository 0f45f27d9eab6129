"""After a declared stopped fan, the detector re-armed on the new formation declares
nothing more: no false second fault in the recovery manoeuvre.

The flight is the graph's (config/scenarios/reconfigure.yaml on config/vehicles/ring8.yaml)
in one process (hover_loop.fly_fault_as_in_a_graph): the ring of 8 carrying 0.5 kg 5 cm
off its centre hovers in the gust scenario's gusts, module 4's fan stops, and the
detector, the formation updates and the allocator behave as in a free-running graph
under load:

* the plant has the scenario's actuators (20 ms thrust lag, 10 rad/s vanes);
* the detector takes each sample's commands as they are sent, while the plant runs each
  1 to 3 ticks late (seeded jitter): a free-running sim applies a command from its next
  step and load adds more, the lateness the node's ``command_lag`` allows for;
* the formation with the failed module comes back to the detector 2 ticks after the
  declaration (a detector for it takes over, as the node's does), and the allocator
  re-plans on it 8 ticks (40 ms) after: until then it still asks the stopped fan for thrust.

The detector's settings are the node's parameter file's (config/params/failure_detector.yaml).
Expected, from the scenario alone: exactly one fault, module 4's fan, declared within
0.3 s of the stop, and no alarm after it. (Whether the vehicle then holds its height is
the allocator's part: 40 ms from the stop to the re-plan leave it sinking with no thrust
margin to stop; bench/estimation.py reports the position error.)
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from hover_loop import GUSTS, LOADED_RING8, fly_fault_as_in_a_graph, graph_options  # noqa: E402

from modular_vtol_allocator.estimation.failure_detection import FaultKind  # noqa: E402
from modular_vtol_model.analysis.failures import FailureValue, failure_analysis  # noqa: E402

STOPPED = 4
#: The requirement: detected within 0.3 s of the fault.
DETECTION_LIMIT = 0.3


def test_the_graph_settings_model_the_scenario_actuators() -> None:
    options = graph_options()
    assert options.thrust_time_constant == GUSTS.actuators.thrust_time_constant
    assert options.vane_rate_limit == GUSTS.actuators.vane_rate_limit
    assert options.command_lag > 0
    assert failure_analysis(LOADED_RING8, FailureValue.THRUST_LOST, actuators=False).all_survive


@pytest.mark.parametrize('seed', [7, 1])
def test_a_stopped_fan_is_declared_once_through_the_recovery(seed: int) -> None:
    run = fly_fault_as_in_a_graph(LOADED_RING8, {4 * STOPPED + j: 0.0 for j in range(4)}, graph_options(), seed)
    assert [(f.module, f.actuator, f.kind) for f in run.declared] == [(STOPPED, 0, FaultKind.FAN_STOPPED)]
    assert run.declared[0].time - run.fault_time <= DETECTION_LIMIT
    assert not run.detector.alarm  # the re-armed detector took the recovery for no fault
    assert run.peak_after < graph_options().threshold  # nothing ever accumulated in the CUSUMs
    assert run.loop.allocator.failed_modules == (STOPPED,)
