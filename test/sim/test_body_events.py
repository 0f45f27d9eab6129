"""Scenario events in flight: the plant changes its body (payload, modules) or holds
failed inputs at the step an event falls due, with momentum conserved (computed part by
part, as test_body_change.py does), the actuator states of the modules that stay kept,
and the odometry point (the centre of mass) jumping while the structure stays put; the
scenario loader names what is wrong; the closed loop flies the events uninformed or
informed; the sim node applies them (the last test, DDS: inside scripts/netns-run)."""

from __future__ import annotations

import sys
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from modular_vtol_model import load_vehicle
from modular_vtol_model.analysis.failures import failure_analysis
from modular_vtol_model.errors import ConfigError, ModelError
from modular_vtol_model.model.config import vehicle_to_mapping
from modular_vtol_model.model.frames import yaw_rotation
from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.vehicle import Payload, Vehicle
from modular_vtol_sim.loop.closed_loop import run_closed_loop
from modular_vtol_sim.plant.actuators import ActuatorOptions
from modular_vtol_sim.plant.dynamics import Plant
from modular_vtol_sim.plant.events import (
    AttachPayload,
    DetachPayload,
    DockModule,
    ScheduledEvent,
    StickVane,
    StopFan,
    UndockModule,
)
from modular_vtol_sim.plant.scenario import load_scenario, scenario_from_mapping

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from node_testing import DDS_WAIT_S, spinning, started, wait_until  # noqa: E402
from test_body_change import assert_conserved, momentum, tumbling  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
PLANAR3 = load_vehicle(REPO / 'config' / 'vehicles' / 'planar3.yaml')
RING8 = load_vehicle(REPO / 'config' / 'vehicles' / 'ring8.yaml')
#: Plant step (s) and the step the events of the momentum tests fall due at.
DT = 1e-3
EVENT_STEP = 11
#: Thrust lag and vane rate limit: the actuator states have something to carry over.
LAGGED = ActuatorOptions(thrust_time_constant=0.02, vane_rate_limit=10.0)


def rigid_part(state: RigidBodyState, vehicle: Vehicle, mass: float, point: np.ndarray, own_inertia: np.ndarray):
    """(linear, angular about the world origin) momentum of a part of ``mass`` at the
    structure point ``point`` moving rigidly with the body, with its own inertia
    (structure frame) spinning at the body's rate."""
    rot = state.rotation
    omega = rot @ state.angular_velocity
    offset = rot @ (point - vehicle.center_of_mass)
    x, v = state.position + offset, state.velocity + np.cross(omega, offset)
    return mass * v, mass * np.cross(x, v) + rot @ own_inertia @ rot.T @ omega


def module_inertia(yaw: float) -> np.ndarray:
    return yaw_rotation(yaw) @ PROTOTYPE_MODULE.inertia @ yaw_rotation(yaw).T


def twin_plants(vehicle: Vehicle, event) -> tuple[Plant, Plant]:
    """A tumbling plant advanced to the event's step with and without the event, the
    same commands (off hover, so thrust lag and vanes are in motion) held throughout."""
    rng = np.random.default_rng(3)
    n = vehicle.n_modules
    commands = np.column_stack([vehicle.hover_thrust + rng.uniform(-1.0, 1.0, n), rng.uniform(-0.3, 0.3, (n, 3))])
    plants = []
    for events in ((ScheduledEvent(EVENT_STEP * DT - 0.4 * DT, event),), ()):
        plant = Plant(vehicle, dt=DT, actuators=LAGGED, initial_state=tumbling(), events=events)
        plant.set_commands(commands)
        assert plant.advance(EVENT_STEP)
        plants.append(plant)
    return plants[0], plants[1]


def test_picking_up_in_the_plant_conserves_momentum_keeps_the_actuators_and_moves_only_the_odometry_point() -> None:
    vehicle = ring(PROTOTYPE_MODULE, 3, 0.7)
    payload = Payload(0.5, np.array([0.05, -0.1, 0.2]))
    after, before = twin_plants(vehicle, AttachPayload(payload))
    (applied,) = after.events_applied
    assert applied.time == pytest.approx(EVENT_STEP * DT, abs=1e-15) and after.steps == EVENT_STEP
    pre, post = before.state, after.state
    # the payload was at rest: the union carries the body's momentum
    assert_conserved(momentum(pre, before.vehicle), momentum(post, after.vehicle))
    # the new body: mass, centre of mass, inertia, B_FA about the new centre of mass
    loaded = vehicle.with_payload(payload)
    assert after.body.mass == pytest.approx(vehicle.total_mass + 0.5)
    np.testing.assert_allclose(after.body.inertia, loaded.inertia, rtol=0, atol=1e-15)
    np.testing.assert_allclose(after.actuators.fa, loaded.fa_matrix, rtol=0, atol=1e-15)
    # the odometry point jumps to the new centre of mass; the structure does not move
    new_com = (vehicle.total_mass * vehicle.center_of_mass + 0.5 * payload.position) / (vehicle.total_mass + 0.5)
    expected_shift = pre.rotation @ (new_com - vehicle.center_of_mass)
    np.testing.assert_allclose(post.position - pre.position, expected_shift, rtol=0, atol=1e-14)
    np.testing.assert_allclose(applied.com_shift, expected_shift, rtol=0, atol=1e-14)
    for point in vehicle.positions:
        np.testing.assert_allclose(
            post.position + post.rotation @ (point - new_com),
            pre.position + pre.rotation @ (point - vehicle.center_of_mass),
            rtol=0,
            atol=1e-14,
        )
    # the actuators go on from where they were: thrust lag and vane states carried over
    np.testing.assert_array_equal(after.module_inputs, before.module_inputs)


def test_letting_go_in_the_plant_conserves_momentum_with_the_payload_leaving() -> None:
    payload = Payload(0.8, np.array([0.1, -0.05, 0.3]))
    vehicle = ring(PROTOTYPE_MODULE, 3, 0.7).with_payload(payload)
    after, before = twin_plants(vehicle, DetachPayload())
    pre = before.state
    leaving = rigid_part(pre, vehicle, payload.mass, payload.position, np.zeros((3, 3)))
    linear, angular = momentum(after.state, after.vehicle)
    assert_conserved(momentum(pre, vehicle), (linear + leaving[0], angular + leaving[1]))
    assert after.vehicle.payload is None and after.body.mass == pytest.approx(4.5)
    np.testing.assert_array_equal(after.module_inputs, before.module_inputs)


def test_docking_in_the_plant_conserves_momentum_and_the_new_module_arrives_at_its_own_hover_thrust() -> None:
    vehicle = ring(PROTOTYPE_MODULE, 3, 0.7)
    where, yaw = np.array([0.0, -1.4, 0.1]), 0.4
    after, before = twin_plants(vehicle, DockModule(where, yaw))
    pre = before.state
    arriving = rigid_part(pre, vehicle, PROTOTYPE_MODULE.mass, where, module_inertia(yaw))
    linear, angular = momentum(pre, vehicle)
    assert_conserved((linear + arriving[0], angular + arriving[1]), momentum(after.state, after.vehicle))
    assert after.vehicle.n_modules == 4
    np.testing.assert_array_equal(after.module_inputs[:3], before.module_inputs)
    np.testing.assert_allclose(after.module_inputs[3], [PROTOTYPE_MODULE.mass * vehicle.gravity, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r'shape \(4, 4\)'):
        after.set_commands(np.zeros((3, 4)))  # the plant now takes commands for four modules


def test_undocking_in_the_plant_conserves_momentum_and_renumbers_modules_with_their_failures() -> None:
    vehicle = ring(PROTOTYPE_MODULE, 4, 0.7)
    after, before = twin_plants(vehicle, UndockModule(1))
    pre = before.state
    leaving = rigid_part(pre, vehicle, PROTOTYPE_MODULE.mass, vehicle.positions[1], module_inertia(vehicle.yaws[1]))
    linear, angular = momentum(after.state, after.vehicle)
    assert_conserved(momentum(pre, vehicle), (linear + leaving[0], angular + leaving[1]))
    np.testing.assert_array_equal(after.module_inputs, before.module_inputs[[0, 2, 3]])
    # a failure goes with its module: module 2 stops, then module 0 leaves: it is module 1 now
    plant = Plant(vehicle, dt=DT, events=[ScheduledEvent(0.0, StopFan(2)), ScheduledEvent(0.002, UndockModule(0))])
    plant.set_commands(np.tile([vehicle.hover_thrust + 0.5, 0.1, 0.1, 0.1], (4, 1)))
    assert plant.advance(2)
    plant.set_commands(np.tile([vehicle.hover_thrust + 0.5, 0.1, 0.1, 0.1], (3, 1)))
    assert plant.advance(1)
    np.testing.assert_array_equal(plant.module_inputs[1], np.zeros(4))
    assert plant.module_inputs[0, 0] > 0 and plant.module_inputs[2, 0] > 0


@pytest.mark.parametrize('event_time', [0.3, 0.7, 3.0, 0.0123])
def test_an_event_falls_due_at_the_first_step_boundary_at_or_after_its_time(event_time: float) -> None:
    # round-off in t / dt (0.3 / 1e-3 = 299.99999999999994, 3 / 1e-3 = 3000.0000000000005)
    # moves no event off its boundary; an event between boundaries waits for the next one
    due = int(np.ceil(round(event_time / DT, 6)))
    plant = Plant(PLANAR3, dt=DT, events=[ScheduledEvent(event_time, StopFan(0))])
    assert plant.advance(due - 1) and plant.events_applied == []
    assert plant.advance(1)
    (applied,) = plant.events_applied
    assert plant.steps == due and applied.time == plant.time


def test_one_call_stops_at_the_event_and_equals_applying_it_by_hand_and_stepping_one_by_one() -> None:
    payload = Payload(0.5, np.array([0.05, 0.0, 0.1]))
    commands = np.tile([PLANAR3.hover_thrust + 0.4, 0.1, -0.1, 0.05], (3, 1))
    events = [ScheduledEvent(0.0123, AttachPayload(payload)), ScheduledEvent(0.0123, StickVane(2, 3, -0.2))]

    def plant(scheduled) -> Plant:
        made = Plant(PLANAR3, dt=DT, actuators=LAGGED, initial_state=tumbling(), events=scheduled)
        made.set_commands(commands)
        return made

    one_call, by_hand, one_by_one = plant(events), plant(()), plant(events)
    assert one_call.advance(30)
    assert by_hand.advance(13)
    by_hand.apply_event(AttachPayload(payload))
    by_hand.apply_event(StickVane(2, 3, -0.2))
    assert by_hand.advance(17)
    for _ in range(30):
        assert one_by_one.step()
    for other in (by_hand, one_by_one):
        np.testing.assert_array_equal(one_call.body_arrays.state, other.body_arrays.state)
        np.testing.assert_array_equal(one_call.module_inputs, other.module_inputs)
    assert [a.time for a in one_call.events_applied] == [a.time for a in by_hand.events_applied]


def test_a_stopped_fan_and_a_stuck_vane_hold_whatever_is_commanded() -> None:
    plant = Plant(PLANAR3, dt=DT, events=[ScheduledEvent(0.0, StopFan(1)), ScheduledEvent(0.0, StickVane(0, 2, 0.1))])
    commands = np.tile([PLANAR3.hover_thrust + 0.5, 0.2, -0.3, 0.25], (3, 1))
    plant.set_commands(commands)
    assert plant.advance(1)
    inputs = plant.module_inputs
    np.testing.assert_array_equal(inputs[1], np.zeros(4))  # the fan stopped: T = 0, vanes at rest
    assert inputs[0, 2] == 0.1 and inputs[0, 1] == 0.2 and inputs[0, 3] == 0.25
    np.testing.assert_array_equal(inputs[2], commands[2])
    # eq. (2) at the actual thrust by hand: a stopped fan's module makes no wrench
    k_lift, k_yaw = PLANAR3.module.k_lift, PLANAR3.module.k_lift_yaw
    module_wrenches = [[t, k_lift * ax * t, k_lift * ay * t, k_yaw * az * t] for t, ax, ay, az in inputs]
    np.testing.assert_allclose(plant.true_wrench, PLANAR3.fa_matrix @ np.ravel(module_wrenches), atol=1e-12)
    with pytest.raises(ModelError, match='out of range'):
        plant.apply_event(StopFan(3))


# ----- the scenario file ------------------------------------------------------------
BAD_EVENTS = [
    ({'events': [{'stop_fan': 0}]}, 'events[0].time: missing'),
    ({'events': [{'time': -1.0, 'stop_fan': 0}]}, 'events[0].time: must be >= 0'),
    ({'events': [{'time': 2.0, 'stop_fan': 0}, {'time': 1.0, 'stop_fan': 1}]}, 'events[1].time: 1 s is before'),
    ({'events': [{'time': 1.0, 'explode': 0}]}, 'events[0].explode: unknown event'),
    ({'events': [{'time': 1.0, 'stop_fan': 0, 'undock_module': 1}]}, 'events[0]: must hold time and one event'),
    ({'events': [{'time': 1.0, 'detach_payload': False}]}, 'events[0].detach_payload: must be true'),
    ({'events': [{'time': 1.0, 'stop_fan': True}]}, 'events[0].stop_fan: must be a module index'),
    ({'events': [{'time': 1.0, 'undock_module': -1}]}, 'events[0].undock_module: must be a module index'),
    ({'events': [{'time': 1.0, 'attach_payload': {'mass': 0.0}}]}, 'events[0].attach_payload.mass: must be > 0'),
    ({'events': [{'time': 1.0, 'attach_payload': {'mas': 1.0}}]}, 'events[0].attach_payload.mas: unknown key'),
    ({'events': [{'time': 1.0, 'dock_module': {'yaw': 0.1}}]}, 'events[0].dock_module.position: missing'),
    ({'events': [{'time': 1.0, 'dock_module': {'position': [1, 2]}}]}, 'events[0].dock_module.position'),
    (
        {'events': [{'time': 1.0, 'stick_vane': {'module': 0, 'vane': 'thrust', 'angle': 0.1}}]},
        'events[0].stick_vane.vane: must be one of vane_x, vane_y, vane_z',
    ),
    ({'events': [{'time': 1.0, 'stick_vane': {'module': 0, 'vane': 'vane_x'}}]}, 'events[0].stick_vane.angle: missing'),
    ({'events': {'time': 1.0}}, 'events: must be a list'),
    ({'informed': 'yes'}, 'informed: must be true or false'),
]


@pytest.mark.parametrize(('data', 'message'), BAD_EVENTS)
def test_bad_events_name_the_file_and_the_field(data, message, tmp_path) -> None:
    import yaml

    path = tmp_path / 'events.yaml'
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as raised:
        load_scenario(path)
    assert str(raised.value).startswith(f'{path}: {message}')


#: Events that do not fit planar3 (three modules, no payload, vanes within 0.4 rad), found
#: when the plant is made.
UNFIT_EVENTS = [
    ([{'time': 1.0, 'undock_module': 3}], 'events[0].undock_module: module 3 out of range 0..2'),
    ([{'time': 1.0, 'dock_module': {'position': [0.7, 0, 0]}}, {'time': 2.0, 'stop_fan': 4}], 'events[1].stop_fan'),
    ([{'time': 1.0, 'detach_payload': True}], 'events[0].detach_payload: the vehicle carries no payload'),
    (
        [{'time': 1.0, 'attach_payload': {'mass': 0.5}}, {'time': 2.0, 'attach_payload': {'mass': 0.2}}],
        'events[1].attach_payload: the vehicle carries a payload (0.5 kg) already',
    ),
    (
        [{'time': 1.0, 'stick_vane': {'module': 2, 'vane': 'vane_y', 'angle': 0.5}}],
        'events[0].stick_vane (module 2 vane_y): stuck at 0.5 rad, beyond +/-0.4',
    ),
    ([{'time': 1.0, 'stop_fan': k} for k in range(3)], 'events[2].stop_fan (failed_modules): every fan stopped'),
    ([{'time': 1.0, 'undock_module': 0} for _ in range(3)], 'events[2].undock_module: cannot remove the last module'),
]


@pytest.mark.parametrize(('events', 'message'), UNFIT_EVENTS)
def test_events_that_do_not_fit_the_vehicle_are_refused_when_the_plant_is_made(events, message) -> None:
    scenario = scenario_from_mapping({'events': events}, source='unfit.yaml')
    with pytest.raises(ConfigError) as raised:
        scenario.make_plant(PLANAR3)
    assert str(raised.value).startswith(f'unfit.yaml: {message}')


def test_the_scenario_events_reach_the_plant_in_order() -> None:
    scenario = scenario_from_mapping(
        {
            'events': [
                {'time': 0.5, 'attach_payload': {'mass': 0.5, 'position': [0.05, 0, 0]}},
                {'time': 1.0, 'dock_module': {'position': [0.0, 0.0, 0.0], 'yaw': 0.3}},
                {'time': 1.0, 'stick_vane': {'module': 3, 'vane': 'vane_z', 'angle': -0.1}},
                {'time': 2.0, 'undock_module': 1},
                {'time': 2.5, 'stop_fan': 0},
                {'time': 3.0, 'detach_payload': True},
            ]
        }
    )
    plant = scenario.make_plant(PLANAR3)
    assert [s.time for s in plant.pending_events] == [0.5, 1.0, 1.0, 2.0, 2.5, 3.0]
    stuck = plant.pending_events[2].event
    assert isinstance(stuck, StickVane) and (stuck.module, stuck.vane, stuck.angle) == (3, 3, -0.1)
    formations = scenario.formations(PLANAR3)
    assert [f.vehicle.n_modules for f in formations] == [3, 4, 4, 3, 3, 3]
    assert formations[-1].failed_modules == (0,) and formations[-1].vehicle.payload is None
    assert [(s.module, s.name, s.value) for s in formations[-1].stuck] == [(2, 'vane_z', -0.1)]  # renumbered


# ----- the closed loop ---------------------------------------------------------------
PICK_UP = {'time': 1.0, 'attach_payload': {'mass': 0.5, 'position': [0.05, 0.0, 0.0]}}


def test_a_pick_up_flown_informed_stays_put_and_uninformed_sinks_and_the_record_jumps_by_the_com_shift() -> None:
    base = {'duration': 4.0, 'actuators': {'thrust_time_constant': 0.02, 'vane_rate_limit': 10.0}}
    scenario = scenario_from_mapping({**base, 'events': [PICK_UP]})
    informed = run_closed_loop(PLANAR3, scenario, informed=True)
    uninformed = run_closed_loop(PLANAR3, scenario)
    without = run_closed_loop(PLANAR3, scenario_from_mapping(base))
    assert not informed.summary['diverged'] and informed.summary['max_position_error'] < 0.02
    assert informed.summary['final_position_error'] < 0.01
    # T_hov grows by 0.5 g / 3 = 1.63 N, beyond planar3's thrust range of 1.2 N: not told, it cannot lift it
    assert uninformed.summary['saturated_fraction'] > 0.5 and uninformed.summary['final_position_error'] > 1.0
    k = int(np.searchsorted(informed.time, 1.0))
    assert informed.time[k] == pytest.approx(1.0)
    np.testing.assert_array_equal(informed.position[:k], without.position[:k])  # the same flight until then
    shift = informed.rotation[k] @ np.array([0.5 * 0.05 / 5.0, 0.0, 0.0])  # the centre of mass of 4.5 + 0.5 kg
    np.testing.assert_allclose(informed.position[k] - without.position[k], shift, rtol=0, atol=1e-12)


def test_a_module_docked_informed_is_commanded_from_the_event_on() -> None:
    scenario = scenario_from_mapping(
        {'duration': 3.0, 'events': [{'time': 1.0, 'dock_module': {'position': [0.0, 0.0, 0.0]}}], 'informed': True}
    )
    result = run_closed_loop(PLANAR3, scenario)
    k = int(np.searchsorted(result.time, 1.0))
    assert result.commands.shape[1] == 4 and not result.summary['diverged']
    assert np.isnan(result.commands[:k, 3]).all() and np.isfinite(result.commands[k:-1, 3]).all()
    assert result.summary['final_position_error'] < 0.01


def test_the_shipped_reconfiguration_survives_informed_as_the_failure_analysis_says() -> None:
    scenario = load_scenario(REPO / 'config' / 'scenarios' / 'reconfigure.yaml')
    assert scenario.informed and [type(s.event) for s in scenario.events] == [AttachPayload, StopFan]
    (pick_up, stop) = (s.event for s in scenario.events)
    assert isinstance(pick_up, AttachPayload) and isinstance(stop, StopFan)
    widened = ring(replace(PROTOTYPE_MODULE, thrust_range=6.0), 8, 0.7)  # the estimation tests' ring
    assert vehicle_to_mapping(RING8)['module'] == vehicle_to_mapping(widened)['module']
    np.testing.assert_allclose(RING8.positions, widened.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(RING8.yaws, widened.yaws, rtol=0, atol=1e-12)
    loaded = RING8.with_payload(pick_up.payload)
    assert failure_analysis(loaded, 'thrust_lost').all_survive
    assert not failure_analysis(PLANAR3, 'thrust_lost').all_survive  # why ring8
    informed = run_closed_loop(RING8, scenario)
    assert not informed.summary['diverged'] and informed.summary['final_position_error'] < 0.02
    uninformed = run_closed_loop(RING8, scenario, informed=False)
    assert uninformed.summary['max_position_error'] > 10 * informed.summary['max_position_error']
    with pytest.raises(ModelError, match='informed run'):
        run_closed_loop(RING8, scenario, failed_inputs={0: 0.0})


# ----- the sim node ---------------------------------------------------------------------
@pytest.mark.ros
def test_sim_node_applies_a_scenario_event_and_odom_jumps_to_the_new_centre_of_mass(ros_context, tmp_path) -> None:
    import rclpy
    import yaml
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray

    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_sim.ros.sim_node import SimNode

    event_time, payload_x = 0.05, 0.3  # s; m, structure FRD
    scenario = tmp_path / 'pick_up.yaml'
    pick_up = {'time': event_time, 'attach_payload': {'mass': 0.5, 'position': [payload_x, 0.0, 0.0]}}
    scenario.write_text(yaml.safe_dump({'events': [pick_up]}))
    overrides = [
        Parameter('vehicle_file', value=str(REPO / 'config' / 'vehicles' / 'planar3.yaml')),
        Parameter('scenario_file', value=str(scenario)),
        Parameter('use_sim_time', value=True),
        Parameter('lockstep', value=True),
        Parameter('real_time_factor', value=0.0),
    ]
    node = started(SimNode(context=ros_context, namespace='/events_test', parameter_overrides=overrides))
    probe = rclpy.create_node('events_probe', namespace='/events_test', context=ros_context)
    hover = rm.module_commands_to_msg(np.tile([PLANAR3.hover_thrust, 0.0, 0.0, 0.0], (3, 1)))
    commands = probe.create_publisher(Float64MultiArray, 'module_commands', 10)
    odoms: list[tuple[float, np.ndarray]] = []
    diagnostics: list[dict[str, str]] = []
    lock = threading.Lock()

    def on_odom(msg: Odometry) -> None:  # answers every odom (lockstep) until past the event
        p, stamp = msg.pose.pose.position, rm.stamp_to_seconds(msg.header.stamp)
        with lock:
            odoms.append((stamp, np.array([p.x, p.y, p.z])))
        if stamp < event_time + 0.02:
            commands.publish(hover)

    def on_diagnostics(msg: DiagnosticArray) -> None:
        with lock:
            diagnostics.extend({kv.key: kv.value for kv in s.values} for s in msg.status if 'plant' in s.name)

    probe.create_subscription(Odometry, 'odom', on_odom, 100)
    probe.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    loop = threading.Thread(target=node.run, daemon=True)
    with spinning(ros_context, node, probe):
        loop.start()
        wait_until(lambda: probe.count_subscribers('/events_test/module_commands') >= 1)
        wait_until(lambda: any(t >= event_time + 0.01 for t, _ in odoms), action=lambda: commands.publish(hover))
        wait_until(lambda: any(d.get('events_applied') == '1' for d in diagnostics), timeout=DDS_WAIT_S)
        ros_context.try_shutdown()  # ends the plant loop
    loop.join(timeout=DDS_WAIT_S)
    with lock:
        by_time = {round(t, 6): position for t, position in odoms}
    # at hover before the event the vehicle holds still; at the event odom (ENU) jumps by
    # the centre-of-mass shift 0.5 kg x 0.3 m / 5 kg = 3 cm along NED x, ENU y
    before, at = by_time[round(event_time - 0.005, 6)], by_time[round(event_time, 6)]
    np.testing.assert_allclose(at - before, [0.0, 0.5 * payload_x / 5.0, 0.0], rtol=0, atol=1e-9)
    assert node.plant.vehicle.payload is not None and node.plant.events_applied[0].time == pytest.approx(event_time)
    (last,) = {d['last_event'] for d in diagnostics if d.get('events_applied') == '1'}
    assert last.startswith(f't = {event_time:.3f} s: attach_payload')
