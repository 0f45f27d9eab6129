"""``modular-vtol run``: the closed loop as a graph of node processes.

Starts ``sim_node``, ``controller_node`` and ``allocator_node`` (and ``recorder_node``
when recording) as separate processes with parameter files built from
``config/params/*.yaml`` plus the run's vehicle and scenario, the sim paused. The
sim, the controller and the allocator are managed nodes: the runner configures them,
then activates them, through their ``change_state`` services; a node that refuses a
transition ends the run (:class:`GraphError` naming the node, the transition and the
reason from its log). It publishes the scenario's ``pose_setpoint`` until the controller has it, waits until
every topic is connected and, when recording, until the recorder subscribes every
recorded topic of every publisher; only then does it release the sim (parameter
``paused``), so the bag holds the flight from t = 0. It watches ``odom`` until the
simulated duration has passed, then stops every node (SIGINT first, so the recorder
closes its bag; the sim before the others, so the loop is quiet when they stop; the
recorder after them, so the bag has what they sent) and returns a summary. The
nodes' output lines (prefixed with the node name) and the runner's own progress lines
(``[run] ...``) go to ``log``, stderr by default. The nodes run with the runner's
environment plus, when it names no Fast DDS profile, ``config/dds/fastdds_writers.xml``
(:func:`node_environment`).

The run ends early, with every node stopped, the bag closed and the temporary folder
removed, when a node ends (:class:`GraphError` naming it and how it ended) or a stop
signal (:data:`STOP_SIGNALS`) reaches the runner (:class:`GraphInterrupted`). The
temporary folder (parameter files, the controlled vehicle) is removed as soon as every
node has read it, so not even a SIGKILL of the runner leaves it behind after start-up.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from modular_vtol_allocator.control.controller import PoseSetpoint
from modular_vtol_allocator.ros.lifecycle import AUTOSTART
from modular_vtol_model.errors import ConfigError
from modular_vtol_model.model.config import save_vehicle
from modular_vtol_model.model.paths import package_share_directory
from modular_vtol_model.model.reconfiguration import FORMATION_UPDATE
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.vehicle import Vehicle
from modular_vtol_model.model.yaml_fields import read_yaml_file
from modular_vtol_sim.loop import metrics
from modular_vtol_sim.plant.actuators import ActuatorOptions
from modular_vtol_sim.plant.scenario import load_scenario
from modular_vtol_sim.ros import topics
from modular_vtol_sim.ros.graph import POLL_SECONDS, Graph, GraphError, NodeSpec

if TYPE_CHECKING:
    from modular_vtol_allocator.ros.node_main import StopRequest

#: Wall seconds allowed for the node processes to start and discover each other.
CONNECT_TIMEOUT = 60.0

#: Node names of the graph (``__node`` remaps).
SIM_NODE = 'sim_node'
CONTROLLER_NODE = 'controller_node'
ALLOCATOR_NODE = 'allocator_node'
RECORDER_NODE = 'recorder_node'
PAYLOAD_ESTIMATOR_NODE = 'payload_estimator'
FAILURE_DETECTOR_NODE = 'failure_detector'

#: This process's node (the ``odom`` monitor and the ``pose_setpoint`` publisher).
MONITOR_NODE = 'run_monitor'

#: Signals that stop a run (the exit status of ``modular-vtol run`` is 128 + the number).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

#: Times the setpoint is published once the controller listens, before the sim starts.
SETPOINT_REPEATS = 5

#: Which node publishes each project topic (:data:`topics.TOPIC_TYPES`) in this graph,
#: and ``formation_update`` (recorded when the estimators run).
PUBLISHERS: dict[str, tuple[str, ...]] = {
    topics.ODOM: (SIM_NODE,),
    topics.POSE_SETPOINT: (MONITOR_NODE,),
    topics.WRENCH_SETPOINT: (CONTROLLER_NODE,),
    topics.ACHIEVED_WRENCH: (ALLOCATOR_NODE,),
    topics.TRUE_WRENCH: (SIM_NODE,),
    topics.DISTURBANCE_WRENCH: (SIM_NODE,),
    topics.MODULE_COMMANDS: (ALLOCATOR_NODE,),
    topics.DIAGNOSTICS: (SIM_NODE, CONTROLLER_NODE, ALLOCATOR_NODE),
    topics.CLOCK: (SIM_NODE,),
    FORMATION_UPDATE: (PAYLOAD_ESTIMATOR_NODE, FAILURE_DETECTOR_NODE),
}

#: Wall seconds without a new ``odom`` after which the run is declared stalled.
STALL_TIMEOUT = 20.0

#: Wall seconds to wait for the monitor's executor thread at the end.
SHUTDOWN_JOIN_SECONDS = 2.0


def default_params_dir() -> Path:
    """``config/params`` of the current directory, else of this package's share
    directory (installed by colcon: ``share/modular_vtol_sim/config/params``), else of
    the checkout this module lies in."""
    share = package_share_directory('modular_vtol_sim')
    bases = (Path.cwd(), *(() if share is None else (share,)), *Path(__file__).resolve().parents)
    for base in bases:
        candidate = base / 'config' / 'params'
        if candidate.is_dir():
            return candidate
    return Path.cwd() / 'config' / 'params'


#: Environment variables naming the Fast DDS profiles file (Fast DDS 2 reads the first).
FASTDDS_PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
#: The profile the nodes get when none is set, beside the parameter files (``../dds``).
WRITER_PROFILE = 'fastdds_writers.xml'


def node_environment(environment: Mapping[str, str], params_dir: Path) -> dict[str, str]:
    """The environment of the graph's nodes: ``environment`` and, when it names no Fast
    DDS profile, the one at ``params_dir/../dds/`` :data:`WRITER_PROFILE` (reliable
    writers with a 50 ms heartbeat, so samples a reader missed are resent at once and
    the bag has the end of the run). A profile of the user's is left as it is."""
    nodes = dict(environment)
    profile = params_dir.parent / 'dds' / WRITER_PROFILE
    if not any(nodes.get(name) for name in FASTDDS_PROFILE_VARIABLES) and profile.is_file():
        nodes.update(dict.fromkeys(FASTDDS_PROFILE_VARIABLES, str(profile.resolve())))
    return nodes


def load_node_parameters(path: Path) -> dict[str, Any]:
    """The ``ros__parameters`` of the first node in a ROS 2 parameter file ({} if absent)."""
    if not path.is_file():
        return {}
    data = read_yaml_file(path) or {}
    if not isinstance(data, Mapping) or not data:
        raise ConfigError(str(path), '<root>', 'must map a node name to {ros__parameters: ...}')
    node = next(iter(data.values()))
    if not isinstance(node, Mapping) or not isinstance(node.get('ros__parameters', {}), Mapping):
        raise ConfigError(str(path), 'ros__parameters', 'must be a mapping')
    return dict(node.get('ros__parameters', {}))


@dataclass
class RunOptions:
    """What ``modular-vtol run`` was asked to do.

    Attributes:
        vehicle_file: the vehicle YAML given to the sim.
        vehicle: that vehicle with the scenario's payload (what controller and allocator use).
        setpoint: the pose to hold (world NED), published on ``pose_setpoint``.
        estimators: also run ``payload_estimator`` and ``failure_detector``, which tell the
            controller and allocator of a payload or a failure through ``formation_update``.
    """

    vehicle_file: Path
    vehicle: Vehicle
    setpoint: PoseSetpoint
    duration: float = 10.0
    scenario_file: Path | None = None
    record_dir: Path | None = None
    namespace: str = '/vtol'
    real_time_factor: float = 1.0
    lockstep: bool = False
    params_dir: Path = field(default_factory=default_params_dir)
    estimators: bool = False


def detector_parameters(options: RunOptions) -> dict[str, Any]:
    """What ``failure_detector`` is told of the flight: the scenario's actuator model (the
    sim's thrust lag and vane rate limit, 0 for none), and in lockstep that the commands
    answering an odometry sample act from the next step on (``command_delay`` 0: the sim
    waits for them)."""
    actuators = load_scenario(options.scenario_file).actuators if options.scenario_file else ActuatorOptions()
    rate = actuators.vane_rate_limit
    values: dict[str, Any] = {
        'thrust_time_constant': float(actuators.thrust_time_constant),
        'vane_rate_limit': float(rate) if math.isfinite(rate) else 0.0,
    }
    if options.lockstep:
        values['command_delay'] = 0
    return values


def node_specs(options: RunOptions, mode: str, controlled_vehicle_file: Path) -> list[NodeSpec]:
    """The nodes of the closed loop with their parameters. The sim applies the scenario's
    payload itself; the controller and allocator get ``controlled_vehicle_file``, the same
    vehicle with that payload, so their T_hov and limits are the plant's."""
    vehicle = str(Path(options.vehicle_file).resolve())
    scenario = str(Path(options.scenario_file).resolve()) if options.scenario_file else ''
    common = {'use_sim_time': True}
    managed = {AUTOSTART: False}  # this runner drives their transitions
    sim = (
        load_node_parameters(options.params_dir / 'sim.yaml')
        | common
        | {
            'vehicle_file': vehicle,
            'scenario_file': scenario,
            'real_time_factor': float(options.real_time_factor),
            'lockstep': bool(options.lockstep),
            'paused': True,  # released by run_graph once the graph (and the recorder) is connected
        }
        | managed
    )
    controlled = str(controlled_vehicle_file.resolve())
    controller = (
        load_node_parameters(options.params_dir / 'controller.yaml')
        | common
        | {
            'vehicle_file': controlled,
            'mode': mode,
        }
        | managed
    )
    allocator = (
        load_node_parameters(options.params_dir / 'allocator.yaml')
        | common
        | {
            'vehicle_file': controlled,
            'mode': mode,
        }
        | managed
    )
    specs = [
        NodeSpec('modular_vtol_sim', 'sim_node', SIM_NODE, sim, managed=True),
        NodeSpec('modular_vtol_allocator', 'controller_node', CONTROLLER_NODE, controller, managed=True),
        NodeSpec('modular_vtol_allocator', 'allocator_node', ALLOCATOR_NODE, allocator, managed=True),
    ]
    if options.estimators:
        for name in (PAYLOAD_ESTIMATOR_NODE, FAILURE_DETECTOR_NODE):
            parameters = (
                load_node_parameters(options.params_dir / f'{name}.yaml')
                | common
                | {'vehicle_file': controlled}
                | (detector_parameters(options) if name == FAILURE_DETECTOR_NODE else {})
                | managed
            )
            specs.append(NodeSpec('modular_vtol_allocator', name, name, parameters, managed=True))
    if options.record_dir is not None:
        recorder = (
            load_node_parameters(options.params_dir / 'recorder.yaml')
            | common
            | {
                'output': str(Path(options.record_dir).resolve()),
            }
        )
        if options.estimators:  # the project topics and the estimators' formation updates
            recorder.setdefault('topics', [*topics.PROJECT_TOPICS, FORMATION_UPDATE])
        specs.append(NodeSpec('modular_vtol_sim', 'recorder_node', RECORDER_NODE, recorder))
    return specs


def recorded_publishers(recorder: NodeSpec) -> dict[str, tuple[str, ...]]:
    """The topics the recorder of this graph records (its ``topics`` parameter, the
    project topics by default), each with the nodes that publish it here."""
    requested = [t for t in recorder.parameters.get('topics', ()) if t] or list(topics.PROJECT_TOPICS)
    return {topic: PUBLISHERS[topic] for topic in requested if topic in PUBLISHERS}


def connection_expectations(recording: bool) -> dict[str, tuple[int, int]]:
    """(publishers, subscribers) each topic needs before the run starts."""
    extra = 1 if recording else 0
    return {
        topics.ODOM: (1, 2 + extra),  # controller and this runner
        topics.POSE_SETPOINT: (1, 1 + extra),
        topics.WRENCH_SETPOINT: (1, 1 + extra),
        topics.MODULE_COMMANDS: (1, 1 + extra),
    }


@dataclass
class RunSummary:
    """What the runner saw on ``odom`` (paper frames, SI units; :mod:`modular_vtol_sim.loop.metrics`)."""

    sim_time: float = 0.0
    samples: int = 0
    final_position_error: float = math.nan
    max_position_error_after_settle: float = math.nan
    max_attitude_error_deg: float = 0.0
    saturated_fraction: float = math.nan
    exit_codes: dict[str, int | None] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            'sim_time': self.sim_time,
            'odom_samples': self.samples,
            'final_position_error': self.final_position_error,
            'max_position_error_after_settle': self.max_position_error_after_settle,
            'max_attitude_error_deg': self.max_attitude_error_deg,
            'saturated_fraction': self.saturated_fraction,
            'exit_codes': self.exit_codes,
        }


class RunMonitor:
    """Subscribes ``odom`` and the allocator's ``/diagnostics`` in the runner process."""

    def __init__(self, node: Any, options: RunOptions, settle_time: float) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Odometry

        from modular_vtol_allocator.ros import messages as rm

        self._rm = rm
        self.node = node
        self.settle_time = settle_time
        self.setpoint = np.asarray(options.setpoint.position, dtype=float)
        self.setpoint_rotation = np.asarray(options.setpoint.rotation, dtype=float)
        self.summary = RunSummary()
        self.last_state: RigidBodyState | None = None
        self.last_odom_wall = time.monotonic()
        self._lock = threading.Lock()
        self._saturated: list[bool] = []  # one flag per allocation reported on /diagnostics
        node.create_subscription(Odometry, topics.ODOM, self._on_odom, 50)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, 50)
        self.setpoint_pub = node.create_publisher(PoseStamped, topics.POSE_SETPOINT, 10)

    def publish_setpoint(self) -> None:
        """The scenario's pose setpoint, ENU/FLU per REP-103."""
        stamp = self.node.get_clock().now().to_msg()
        self.setpoint_pub.publish(self._rm.pose_to_msg(self.setpoint, self.setpoint_rotation, stamp))

    def _on_odom(self, msg: Any) -> None:
        try:
            state = self._rm.odometry_from_msg(msg)
        except self._rm.MessageError:
            return
        t = self._rm.stamp_to_seconds(msg.header.stamp)
        error = float(metrics.position_error(state.position, self.setpoint))
        angle = float(metrics.attitude_error_deg(state.rotation, self.setpoint_rotation))
        with self._lock:
            s = self.summary
            s.sim_time, s.samples = t, s.samples + 1
            s.final_position_error = error
            s.max_attitude_error_deg = max(s.max_attitude_error_deg, angle)
            if t >= self.settle_time:
                previous = s.max_position_error_after_settle
                s.max_position_error_after_settle = error if math.isnan(previous) else max(previous, error)
            self.last_state = state
            self.last_odom_wall = time.monotonic()

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            if not status.name.startswith('allocator'):
                continue
            values = {kv.key: kv.value for kv in status.values}
            if 'status' in values:
                with self._lock:
                    self._saturated.append(values['status'] == metrics.SATURATED_STATUS)

    def finish(self) -> RunSummary:
        """The summary with the saturated fraction of the allocator's diagnostics."""
        with self._lock:
            if self._saturated:
                self.summary.saturated_fraction = metrics.saturated_fraction(self._saturated)
            return self.summary


def _publishing_setpoint(monitor: RunMonitor, gaps: Callable[[], str]) -> Callable[[], str]:
    """``gaps`` for :meth:`Graph.wait_for` that publishes the setpoint at every look, so
    the controller has it as soon as it listens."""

    def publish_and_check() -> str:
        monitor.publish_setpoint()
        return gaps()

    return publish_and_check


def _release_sim(graph: Graph, node: Any) -> None:
    """Set the sim's ``paused`` parameter to false (its parameter service), waiting at
    most :data:`CONNECT_TIMEOUT` for the service and the answer."""
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(node, graph.resolve(SIM_NODE))
    graph.wait_for(
        lambda: '' if client.services_are_ready() else f'no parameter service of {SIM_NODE}', CONNECT_TIMEOUT
    )
    answer = client.set_parameters([Parameter('paused', value=False)])
    graph.wait_for(lambda: '' if answer.done() else f'{SIM_NODE} did not answer the release', CONNECT_TIMEOUT)
    result = answer.result()
    if result is None or not all(r.successful for r in result.results):
        raise GraphError(f'{SIM_NODE} refused to start: {result}')


def run_graph(options: RunOptions, mode: str, log: IO[str] | None = None, settle_time: float = 5.0) -> RunSummary:
    """Run the closed loop for ``options.duration`` simulated seconds; see the module docstring.

    Stop signals (:data:`STOP_SIGNALS`) are caught while it runs when it is called on the
    main thread.

    Raises:
        GraphError: a node is missing, exits early, the graph does not connect, or ``odom``
            stalls.
        GraphInterrupted: a stop signal arrived (the nodes are stopped, the bag closed).
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from modular_vtol_allocator.ros.node_main import spin_until_shutdown, stoppable_context

    log = log or sys.stderr
    ros_args = ['--ros-args', '-p', 'use_sim_time:=true']
    with stoppable_context(ros_args, signals=STOP_SIGNALS) as (context, stop_request):
        workdir = Path(tempfile.mkdtemp(prefix='modular-vtol-run-'))
        try:
            node = rclpy.create_node(MONITOR_NODE, namespace=options.namespace, context=context)
            executor = SingleThreadedExecutor(context=context)
            spinner = threading.Thread(target=spin_until_shutdown, args=(executor,), daemon=True)
            try:
                monitor = RunMonitor(node, options, settle_time)
                executor.add_node(node)
                spinner.start()
                return _run(options, mode, log, workdir, node, monitor, stop_request)
            finally:
                executor.shutdown(timeout_sec=SHUTDOWN_JOIN_SECONDS)
                spinner.join(timeout=SHUTDOWN_JOIN_SECONDS)
                node.destroy_node()
        finally:
            shutil.rmtree(workdir, ignore_errors=True)


def _run(
    options: RunOptions,
    mode: str,
    log: IO[str],
    workdir: Path,
    node: Any,
    monitor: RunMonitor,
    stop_request: StopRequest,
) -> RunSummary:
    """The body of :func:`run_graph`: start, connect, release, watch, stop."""
    controlled_vehicle_file = workdir / 'vehicle.yaml'
    save_vehicle(options.vehicle, controlled_vehicle_file)
    specs = node_specs(options, mode, controlled_vehicle_file)
    graph = Graph(specs, options.namespace, workdir, env=node_environment(os.environ, options.params_dir), log=log)
    graph.stop_request = stop_request
    try:
        graph.start()
        for started in graph.nodes:
            log.write(f'[run] started {started.spec.name} (pid {started.pid})\n')
        log.flush()
        graph.bring_up(node, CONNECT_TIMEOUT)
        log.write(f'[run] configured and activated {", ".join(s.name for s in specs if s.managed)}\n')
        # The sim starts paused: the loop closes (the controller answers the initial
        # state, the allocator the controller) while the plant holds t = 0.
        controller_listens = {topics.POSE_SETPOINT: (MONITOR_NODE,)}
        graph.wait_for(
            _publishing_setpoint(monitor, lambda: graph.subscription_gaps(node, CONTROLLER_NODE, controller_listens)),
            CONNECT_TIMEOUT,
        )
        for _ in range(SETPOINT_REPEATS):  # the controller's reader may match a moment after we see it
            monitor.publish_setpoint()
            time.sleep(POLL_SECONDS)
        recording = options.record_dir is not None
        expectations = connection_expectations(recording)
        graph.wait_for(
            _publishing_setpoint(monitor, lambda: graph.connection_gaps(node, expectations)), CONNECT_TIMEOUT
        )
        if recording:
            recorded = recorded_publishers(next(spec for spec in specs if spec.name == RECORDER_NODE))
            graph.wait_for(
                _publishing_setpoint(monitor, lambda: graph.subscription_gaps(node, RECORDER_NODE, recorded)),
                CONNECT_TIMEOUT,
            )
        # Every node has read its parameter file and the vehicle by now (their
        # endpoints exist): the folder goes before the flight, whatever ends the run.
        shutil.rmtree(workdir, ignore_errors=True)
        _release_sim(graph, node)
        log.write(f'[run] graph connected in namespace {options.namespace}; running {options.duration:g} s\n')
        log.flush()
        monitor.last_odom_wall = time.monotonic()
        next_setpoint = 0.0
        while monitor.summary.sim_time < options.duration:
            graph.check_running()
            if time.monotonic() >= next_setpoint:
                monitor.publish_setpoint()
                next_setpoint = time.monotonic() + 0.1
            if time.monotonic() - monitor.last_odom_wall > STALL_TIMEOUT:
                raise GraphError(f'no odom for {STALL_TIMEOUT:g} s')
            time.sleep(0.01)
    finally:
        exit_codes = graph.stop(first=[SIM_NODE], last=[RECORDER_NODE])
    summary = monitor.finish()
    summary.exit_codes = exit_codes
    return summary
