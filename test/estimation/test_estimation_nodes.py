"""The payload estimator and failure detector nodes in a graph: fed tick by tick with the
odometry and the allocator's output of the closed-loop harness (hover_loop.py), whose
controller and allocator take the formation updates the nodes publish as the graph's
would; the updates are checked against the true payload or fault; bad input is refused.

Each tick the test publishes the tick's messages and waits until the node has taken
them (its sample count), so every run is the same flight whatever the machine's load.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from hover_loop import GUST_NOISE, GUSTS, PLANAR3, RING8, SETPOINT, HoverLoop, Tick, gusts  # noqa: E402
from node_testing import spinning, started, wait_until  # noqa: E402
from parameter_testing import executable, node_process  # noqa: E402

from modular_vtol_model.model.config import load_vehicle, save_vehicle, vehicle_to_mapping  # noqa: E402
from modular_vtol_model.model.reconfiguration import FlightFormation, apply_update  # noqa: E402
from modular_vtol_model.model.state import RigidBodyState  # noqa: E402
from modular_vtol_model.model.vehicle import Payload, Vehicle  # noqa: E402

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]
PLANAR3_FILE = REPO / 'config' / 'vehicles' / 'planar3.yaml'

#: Longest wait for one event (s of wall clock).
WAIT = 30.0

#: The requirements: the payload within 5 % in mass and 2 cm laterally, the update within
#: 2 s of the pick-up; a stopped fan published within 0.3 s of the fault.
MASS_TOLERANCE = 0.05
LATERAL_TOLERANCE = 0.02
CONVERGENCE_LIMIT = 2.0
DETECTION_LIMIT = 0.3

ESTIMATE = 'payload_estimator: payload estimate'
DETECTION = 'failure_detector: fault detection'
#: Poll period while a flight waits for each sample to be taken (s): a flight waits ~2000 times.
FLIGHT_POLL_S = 0.0002
ALLOCATION = 'allocator_node: allocation'


def wait_for(condition: Callable[[], bool], what: str) -> None:
    """:func:`node_testing.wait_until` polling at :data:`FLIGHT_POLL_S`; ``what`` names the condition."""
    try:
        wait_until(condition, WAIT, poll=FLIGHT_POLL_S)
    except AssertionError:
        raise AssertionError(f'timed out waiting for {what}') from None


class Probe:
    """The test's node: publishes the flight's messages, collects updates and diagnostics."""

    def __init__(self, context: Any, namespace: str) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from nav_msgs.msg import Odometry
        from std_msgs.msg import Float64MultiArray, String

        from modular_vtol_allocator.ros.formation import FORMATION_QOS

        self.namespace = namespace
        self.node = rclpy.create_node('estimation_probe', namespace=namespace, context=context)
        self.odom = self.node.create_publisher(Odometry, 'odom', 100)
        self.wrench = self.node.create_publisher(WrenchStamped, 'achieved_wrench', 100)
        self.commands = self.node.create_publisher(Float64MultiArray, 'module_commands', 100)
        self.updates: list[str] = []
        self.statuses: dict[str, list[Any]] = {}
        self.node.create_subscription(String, 'formation_update', lambda m: self.updates.append(m.data), FORMATION_QOS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            self.statuses.setdefault(status.name, []).append(status)

    def wait_for_subscribers(self, topic: str, count: int) -> None:
        wait_for(lambda: self.node.count_subscribers(f'{self.namespace}/{topic}') >= count, f'{topic} subscribers')

    def latest(self, name: str) -> Any:
        """The last status called ``name`` (waits for one)."""
        wait_for(lambda: bool(self.statuses.get(name)), f'a status of {name}')
        return self.statuses[name][-1]

    def value(self, name: str, key: str) -> str:
        return _value(self.latest(name), key)

    def wait_for_status(self, name: str, accept: Callable[[Any], bool], what: str) -> Any:
        """Wait for a status of ``name`` that ``accept`` takes; that status."""
        wait_for(lambda: bool(self.statuses.get(name)) and accept(self.statuses[name][-1]), f'{name}: {what}')
        return self.statuses[name][-1]

    def wait_for_value(self, name: str, key: str, accept: Callable[[str], bool]) -> str:
        """Wait for a status of ``name`` whose ``key`` is accepted; its value."""
        self.wait_for_status(name, lambda status: accept(_value(status, key)), key)
        return self.value(name, key)

    def publish_odometry(self, sample_time: float, state: RigidBodyState) -> None:
        from modular_vtol_allocator.ros import messages as rm

        self.odom.publish(rm.odometry_to_msg(state, rm.seconds_to_stamp(sample_time)))

    def publish_wrench(self, sample_time: float, wrench: np.ndarray) -> None:
        from modular_vtol_allocator.ros import messages as rm

        self.wrench.publish(rm.wrench_to_msg(wrench, rm.seconds_to_stamp(sample_time), rm.BODY_FRAME))

    def publish_commands(self, commands: np.ndarray) -> None:
        from modular_vtol_allocator.ros import messages as rm

        self.commands.publish(rm.module_commands_to_msg(commands))


def _value(status: Any, key: str) -> str:
    return next(v.value for v in status.values if v.key == key)


def overrides(vehicle_file: Path, **values: Any) -> list[Any]:
    from rclpy.parameter import Parameter

    settings = {'vehicle_file': str(vehicle_file), 'diagnostics_period': 0.05, 'expected_rate': 0.0, **values}
    return [Parameter(name, value=value) for name, value in settings.items()]


def lockstep(
    node: Any, probe: Probe, publish: Callable[[Tick], None], follow: Callable[[float, str], None]
) -> Callable[[Tick], None]:
    """The harness's observer: ``publish`` one tick's messages, wait until ``node`` took the
    sample, and hand each update it published meanwhile to ``follow`` (tick time (s), the
    JSON text) before the next tick, as the graph's controller and allocator would take it."""
    followed = 0

    def observe(tick: Tick) -> None:
        nonlocal followed
        taken = node.samples + 1
        publish(tick)
        wait_for(lambda: node.samples == taken, 'the sample taken')
        if node.updates_published > followed:
            wait_for(lambda: len(probe.updates) == node.updates_published, 'the update')
            for text in probe.updates[followed:]:
                follow(tick.time, text)
            followed = len(probe.updates)

    return observe


def estimator_input(probe: Probe) -> Callable[[Tick], None]:
    """Publish a tick's odometry and achieved wrench (the estimator pairs them by stamp)."""

    def publish(tick: Tick) -> None:
        probe.publish_odometry(tick.time, tick.odometry)
        probe.publish_wrench(tick.time, tick.achieved_wrench)

    return publish


def detector_input(detector: Any, probe: Probe) -> Callable[[Tick], None]:
    """Publish a tick's odometry, then, once the detector has it, the commands answering it
    and their achieved wrench (stamped with the tick: the detector stamps the commands by
    it). The harness's plant runs each tick's commands from that tick, as a lockstep sim
    does: the detector runs with ``command_delay`` 0 (:func:`detector_parameters`)."""

    def publish(tick: Tick) -> None:
        received = detector.odometry_received + 1
        probe.publish_odometry(tick.time, tick.odometry)
        wait_for(lambda: detector.odometry_received == received, 'the odometry taken')
        probe.publish_commands(tick.commands)
        probe.publish_wrench(tick.time, tick.achieved_wrench)

    return publish


def detector_parameters() -> dict[str, Any]:
    """The detector's parameters in the harness: the gust scenario's standard deviations,
    the commands in force from the sample they answer (lockstep), on time."""
    return {
        'force_std': list(GUST_NOISE.force_std),
        'torque_std': list(GUST_NOISE.torque_std),
        'command_delay': 0,
        'command_lag': 0,
    }


def without_payload(vehicle: Vehicle) -> dict[str, Any]:
    """The vehicle file mapping of ``vehicle``'s structure (modules, module, gravity)."""
    mapping = vehicle_to_mapping(vehicle)
    mapping.pop('payload', None)
    return mapping


# ----- the payload estimator ---------------------------------------------------------------


def test_a_pick_up_is_published_once_and_the_allocator_follows(ros_context) -> None:
    """planar3 hovers, picks up 0.2 kg 5 cm off its centre (inside its thrust margin, so
    the nominal controller and allocator keep it up), the estimator publishes the
    formation with the payload once, the allocator node takes it in, the harness's
    controller and allocator fly it from the next tick, and the estimate against the new
    formation stays ~0: nothing more is published."""
    from modular_vtol_allocator.ros.allocator_node import AllocatorNode
    from modular_vtol_allocator.ros.payload_estimator_node import PayloadEstimatorNode

    namespace = '/payload_graph'
    estimator = started(
        PayloadEstimatorNode(context=ros_context, namespace=namespace, parameter_overrides=overrides(PLANAR3_FILE))
    )
    allocator = started(
        AllocatorNode(context=ros_context, namespace=namespace, parameter_overrides=overrides(PLANAR3_FILE))
    )
    probe = Probe(ros_context, namespace)
    truth = Payload(0.2, PLANAR3.center_of_mass + np.array([0.0, 0.05, 0.0]))
    loop = HoverLoop(PLANAR3, PLANAR3, SETPOINT, actuators=GUSTS.actuators)
    start = FlightFormation(PLANAR3)
    published_at: list[float] = []

    def follow(tick_time: float, text: str) -> None:
        published_at.append(tick_time)
        loop.use_control_vehicle(apply_update(start, text).vehicle)

    feed = lockstep(estimator, probe, estimator_input(probe), follow)
    with spinning(ros_context, estimator, allocator, probe.node):
        probe.wait_for_subscribers('odom', 1)
        probe.wait_for_subscribers('achieved_wrench', 1)
        pick_up_time = 1.0
        assert loop.run(pick_up_time, feed)
        assert not probe.updates  # hovering without a payload: nothing to say
        loop.pick_up(truth)
        assert loop.run(4.0, feed)

        assert estimator.updates_published == 1 and len(probe.updates) == 1
        assert published_at[0] - pick_up_time <= CONVERGENCE_LIMIT
        formation = apply_update(start, probe.updates[0])
        assert formation.version == 1
        assert (formation.failed_modules, formation.stuck) == ((), ())
        assert without_payload(formation.vehicle) == without_payload(PLANAR3)
        payload = formation.vehicle.payload
        assert payload is not None
        assert abs(payload.mass - truth.mass) <= MASS_TOLERANCE * truth.mass
        assert np.linalg.norm(payload.position[:2] - truth.position[:2]) <= LATERAL_TOLERANCE

        probe.wait_for_value(ALLOCATION, 'formation_version', lambda v: v == '1')
        probe.wait_for_value(ESTIMATE, 'samples', lambda v: int(v) == estimator.samples)
        assert probe.value(ESTIMATE, 'formation_version') == '1'
        assert probe.value(ESTIMATE, 'updates_published') == '1'
        assert probe.value(ESTIMATE, 'converged') == 'True'
        # against the new formation the residual is what the estimate missed: inside the tolerance
        assert abs(float(probe.value(ESTIMATE, 'estimated_mass_kg'))) <= MASS_TOLERANCE * truth.mass
        loaded = PLANAR3.with_payload(truth)  # Assumptions 1-2 (eqs. 15, 20) of the true loaded vehicle
        assert probe.value(ESTIMATE, 'assumption1') == str(loaded.assumption1())
        assert probe.value(ESTIMATE, 'assumption2') == str(loaded.assumption2())
        status = probe.latest(ESTIMATE)
        assert status.level == status.OK, status.message
        assert loop.position_error() < 0.2


def test_a_released_payload_is_published_without_it(ros_context, tmp_path: Path) -> None:
    """A formation carrying 0.3 kg whose modules make the bare vehicle's hover wrench at
    rest: the payload is gone, the update carries none."""
    from modular_vtol_allocator.ros.payload_estimator_node import PayloadEstimatorNode

    carrying = PLANAR3.with_payload(Payload(0.3, PLANAR3.center_of_mass + np.array([0.04, 0.0, 0.1])))
    save_vehicle(carrying, tmp_path / 'carrying.yaml')
    namespace = '/payload_release'
    estimator = started(
        PayloadEstimatorNode(
            context=ros_context, namespace=namespace, parameter_overrides=overrides(tmp_path / 'carrying.yaml')
        )
    )
    probe = Probe(ros_context, namespace)
    bare_hover = PLANAR3.hover_wrench()
    with spinning(ros_context, estimator, probe.node):
        probe.wait_for_subscribers('achieved_wrench', 1)
        for k in range(300):
            probe.publish_wrench(0.005 * k, bare_hover)  # the wrench first: either order pairs
            probe.publish_odometry(0.005 * k, RigidBodyState())
            wait_for(lambda k=k: estimator.samples == k + 1, 'the sample taken')
        wait_for(lambda: len(probe.updates) == 1, 'the update')
        assert estimator.updates_published == 1
        formation = apply_update(FlightFormation(carrying), probe.updates[0])
        assert formation.vehicle.payload is None
        assert vehicle_to_mapping(formation.vehicle) == vehicle_to_mapping(PLANAR3)


# ----- the failure detector ------------------------------------------------------------------


def test_a_stopped_fan_is_published_and_gusty_hover_is_not(ros_context, tmp_path: Path) -> None:
    """The ring of 8 the core tests use (it survives any single stopped fan): 3 s of the
    gust scenario's hover publish nothing and raise no alarm; module 5's fan stops, the
    detector publishes the formation with module 5 failed within 0.3 s, once, the
    harness's allocator takes it in and the vehicle keeps hovering."""
    from modular_vtol_allocator.reconfiguration.replanner import declare_failures
    from modular_vtol_allocator.ros.failure_detector_node import FailureDetectorNode

    save_vehicle(RING8, tmp_path / 'ring8.yaml')
    namespace = '/fault_graph'
    detector = started(
        FailureDetectorNode(
            context=ros_context,
            namespace=namespace,
            parameter_overrides=overrides(tmp_path / 'ring8.yaml', **detector_parameters()),
        )
    )
    probe = Probe(ros_context, namespace)
    loop = HoverLoop(RING8, RING8, SETPOINT, actuators=GUSTS.actuators, disturbances=gusts())
    applied: list[tuple[float, FlightFormation]] = []

    def follow(tick_time: float, text: str) -> None:
        formation = apply_update(applied[-1][1] if applied else FlightFormation(RING8), text)
        declare_failures(loop.allocator, formation)  # what the allocator node does with it
        applied.append((tick_time, formation))

    feed = lockstep(detector, probe, detector_input(detector, probe), follow)
    with spinning(ros_context, detector, probe.node):
        probe.wait_for_subscribers('odom', 1)
        probe.wait_for_subscribers('module_commands', 1)
        fault_time = 3.0
        assert loop.run(fault_time, feed)
        assert not probe.updates
        probe.wait_for_value(DETECTION, 'samples', lambda v: int(v) == detector.samples)
        assert probe.value(DETECTION, 'alarm') == 'False'
        status = probe.latest(DETECTION)
        assert status.level == status.OK and status.message == 'no fault', status.message

        loop.fail({4 * 5 + j: 0.0 for j in range(4)})  # module 5's fan stops: no thrust, no vane force
        assert loop.run(1.5, feed)

        assert detector.updates_published == 1 and len(probe.updates) == 1
        declared_at, formation = applied[0]
        assert declared_at - fault_time <= DETECTION_LIMIT
        assert formation.version == 1 and formation.failed_modules == (5,) and formation.stuck == ()
        assert vehicle_to_mapping(formation.vehicle) == vehicle_to_mapping(RING8)
        probe.wait_for_value(DETECTION, 'samples', lambda v: int(v) == detector.samples)
        status = probe.latest(DETECTION)
        assert status.level == status.ERROR and 'module 5 fan stopped' in status.message, status.message
        assert probe.value(DETECTION, 'formation_version') == '1'
        assert probe.value(DETECTION, 'faults_declared') == '1'
        assert loop.position_error() < 0.1


@pytest.mark.parametrize('vane', ['vane_y', 'vane_z'])
def test_a_stuck_vane_is_published_with_its_angle_or_raises_the_alarm(ros_context, vane: str) -> None:
    """planar3 (it hovers with any vane stuck): module 1's vane held at 0.2 rad from
    t = 2 s. vane_y: the update holds it at the estimated angle (within 0.02 rad).
    vane_z: planar3's yaw vanes all make the same pure yaw torque, so the fault is
    detected but not isolated: WARN on /diagnostics, no update."""
    from modular_vtol_allocator.reconfiguration.replanner import declare_failures
    from modular_vtol_allocator.ros.failure_detector_node import FailureDetectorNode
    from modular_vtol_model.analysis.failures import ACTUATOR_NAMES

    namespace = f'/stuck_{vane}'
    detector = started(
        FailureDetectorNode(
            context=ros_context,
            namespace=namespace,
            parameter_overrides=overrides(PLANAR3_FILE, **detector_parameters()),
        )
    )
    probe = Probe(ros_context, namespace)
    loop = HoverLoop(PLANAR3, PLANAR3, SETPOINT, actuators=GUSTS.actuators, disturbances=gusts())

    def follow(tick_time: float, text: str) -> None:
        declare_failures(loop.allocator, apply_update(FlightFormation(PLANAR3), text))

    feed = lockstep(detector, probe, detector_input(detector, probe), follow)
    with spinning(ros_context, detector, probe.node):
        probe.wait_for_subscribers('odom', 1)
        probe.wait_for_subscribers('module_commands', 1)
        assert loop.run(2.0, feed)
        loop.fail({4 * 1 + ACTUATOR_NAMES.index(vane): 0.2})
        assert loop.run(1.5, feed)
        probe.wait_for_value(DETECTION, 'samples', lambda v: int(v) == detector.samples)
        status = probe.latest(DETECTION)
        if vane == 'vane_z':
            assert detector.updates_published == 0 and not probe.updates
            assert status.level == status.WARN and 'not isolated' in status.message, status.message
            assert probe.value(DETECTION, 'alarm') == 'True'
            return
        assert detector.updates_published == 1 and len(probe.updates) == 1
        formation = apply_update(FlightFormation(PLANAR3), probe.updates[0])
        assert formation.failed_modules == ()
        ((stuck,),) = (formation.stuck,)
        assert (stuck.module, stuck.name) == (1, vane)
        assert stuck.value == pytest.approx(0.2, abs=0.02)
        assert status.level == status.ERROR and f'module 1 {vane} held at' in status.message, status.message
        assert loop.position_error() < 0.1


# ----- bad input -----------------------------------------------------------------------------


def test_bad_input_is_counted_and_changes_nothing(ros_context) -> None:
    """NaN odometry, an unknown frame, a NaN wrench, commands of the wrong size or with
    Inf: each node counts what it was sent, neither fails nor publishes, and both take the
    valid samples after them; a sample time that goes back restarts the estimate."""
    from modular_vtol_allocator.ros import messages as rm
    from modular_vtol_allocator.ros.failure_detector_node import FailureDetectorNode
    from modular_vtol_allocator.ros.payload_estimator_node import PayloadEstimatorNode

    namespace = '/bad_input'
    estimator = started(
        PayloadEstimatorNode(context=ros_context, namespace=namespace, parameter_overrides=overrides(PLANAR3_FILE))
    )
    detector = started(
        FailureDetectorNode(context=ros_context, namespace=namespace, parameter_overrides=overrides(PLANAR3_FILE))
    )
    probe = Probe(ros_context, namespace)
    hover_wrench = PLANAR3.hover_wrench()
    hover_commands = np.tile([PLANAR3.hover_thrust, 0.0, 0.0, 0.0], (3, 1))

    def valid_sample(sample_time: float) -> None:
        taken = (estimator.samples + 1, detector.samples + 1)
        commands = detector.commands_received + 1
        probe.publish_commands(hover_commands)  # in force from the next sample (command_delay 1)
        probe.publish_wrench(sample_time, hover_wrench)  # their achieved wrench, stamped
        wait_for(lambda: detector.commands_received == commands, 'the commands')
        probe.publish_odometry(sample_time, RigidBodyState())
        wait_for(lambda: (estimator.samples, detector.samples) == taken, 'the sample taken')

    def rejected() -> tuple[int, int]:
        return estimator.rejected, detector.rejected

    with spinning(ros_context, estimator, detector, probe.node):
        for topic in ('odom', 'achieved_wrench', 'module_commands'):
            probe.wait_for_subscribers(topic, 1 if topic == 'module_commands' else 2)
        valid_sample(0.0)

        nan_odometry = rm.odometry_to_msg(RigidBodyState(), rm.seconds_to_stamp(0.005))
        nan_odometry.twist.twist.linear.x = float('nan')
        probe.odom.publish(nan_odometry)
        wait_for(lambda: rejected() == (1, 1), 'the NaN odometry rejected')
        wrong_frame = rm.odometry_to_msg(RigidBodyState(), rm.seconds_to_stamp(0.005), world_frame='map')
        probe.odom.publish(wrong_frame)
        wait_for(lambda: rejected() == (2, 2), 'the unknown frame rejected')
        nan_wrench = rm.wrench_to_msg(hover_wrench, rm.seconds_to_stamp(0.005))
        nan_wrench.wrench.torque.y = float('nan')
        probe.wrench.publish(nan_wrench)
        wait_for(lambda: rejected() == (3, 3), 'the NaN wrench rejected')  # the detector stamps commands by it
        short = rm.module_commands_to_msg(np.zeros((2, 4)))
        probe.commands.publish(short)
        wait_for(lambda: rejected() == (3, 4), 'the short commands rejected')
        infinite = rm.module_commands_to_msg(hover_commands)
        infinite.data[5] = float('inf')
        probe.commands.publish(infinite)
        wait_for(lambda: rejected() == (3, 5), 'the infinite commands rejected')
        for name in (ESTIMATE, DETECTION):  # WARN while the rejections are recent, naming the last
            probe.wait_for_status(name, lambda s: s.level == s.WARN and 'rejected' in s.message, 'the warning')

        for k in range(1, 41):
            valid_sample(0.005 * k)
        valid_sample(0.1)  # time went back: the estimate restarts
        assert (estimator.restarts, detector.restarts) == (1, 1)
        for node, name in ((estimator, ESTIMATE), (detector, DETECTION)):
            probe.wait_for_value(name, 'samples', lambda v, node=node: int(v) == node.samples)
            assert probe.value(name, 'rejected_messages') == str(node.rejected)
            assert probe.value(name, 'callback_failures') == '0'
            assert probe.value(name, 'restarts') == '1'
            assert node.samples == 42
        assert estimator.updates_published == detector.updates_published == 0
        assert not probe.updates
        assert probe.value(DETECTION, 'unmatched_commands') == '0'  # each stamped by its achieved wrench
        assert probe.value(DETECTION, 'late_samples') == '0'


# ----- parameters ------------------------------------------------------------------------------

NODES = {'payload_estimator': 'payload_estimator_node', 'failure_detector': 'failure_detector_node'}


@pytest.mark.parametrize('name', sorted(NODES))
def test_the_parameter_file_sets_every_parameter_at_its_default(name: str) -> None:
    """config/params/<node>.yaml holds each parameter the node declares (but autostart and
    strict_parameters) at its declared default, the vehicle as a package:// URL; every
    parameter is described, read-only, and a number has a range."""
    from modular_vtol_allocator.ros.estimation_node import COMMON_PARAMETERS

    module = importlib.import_module(f'modular_vtol_allocator.ros.{NODES[name]}')
    specs = {spec.name: spec for spec in (*COMMON_PARAMETERS, *module.PARAMETERS)}
    data = yaml.safe_load((REPO / 'config' / 'params' / f'{name}.yaml').read_text(encoding='utf-8'))
    values = data['/**']['ros__parameters']
    assert set(values) == set(specs)
    for key, value in values.items():
        if key != 'vehicle_file':
            assert value == specs[key].default, key
    assert values['vehicle_file'].startswith('package://')
    assert load_vehicle(values['vehicle_file']).n_modules == 3
    for spec in specs.values():
        assert spec.read_only and spec.description.strip(), spec.name
        assert spec.range is not None or not isinstance(spec.default, (int, float)), spec.name


@pytest.mark.parametrize('name', sorted(NODES))
def test_the_executable_starts_on_its_parameter_file_strictly(ros_context, name: str) -> None:
    """``ros2 run modular_vtol_allocator <node> --params-file config/params/<node>.yaml``
    with autostart and strict_parameters (an unknown key would stop it with exit 2)."""
    params = REPO / 'config' / 'params' / f'{name}.yaml'
    command = [
        executable('modular_vtol_allocator', name),
        '--ros-args',
        '-p',
        'autostart:=true',
        '-p',
        'strict_parameters:=true',
        '--params-file',
        str(params),
    ]
    with node_process(command) as (process, watch):
        assert watch.wait_for(f'[{name}]', 'active') is not None, '\n'.join(watch.lines)
        assert process.poll() is None
    assert not [line for line in watch.lines if 'WARN' in line or 'ERROR' in line or 'FATAL' in line]
