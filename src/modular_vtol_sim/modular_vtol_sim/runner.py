"""``modular-vtol run``: the closed loop as a graph of node processes.

Starts ``sim_node``, ``controller_node`` and ``allocator_node`` (and ``recorder_node``
when recording) as separate processes with parameter files built from
``config/params/*.yaml`` plus the run's vehicle and scenario, publishes the scenario's
``pose_setpoint``, waits until every topic is connected, watches ``odom`` until the
simulated duration has passed, then stops every node (SIGINT first, so the recorder
closes its bag) and returns a summary.
"""
from __future__ import annotations

import math
import os
import sys
import tempfile
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from modular_vtol_allocator.control import PoseSetpoint, rotation_angle
from modular_vtol_model.config import save_vehicle
from modular_vtol_model.errors import ConfigError
from modular_vtol_model.state import RigidBodyState
from modular_vtol_model.vehicle import Vehicle
from modular_vtol_model.yaml_fields import read_yaml_file
from modular_vtol_sim import topics
from modular_vtol_sim.graph import Graph, GraphError, NodeSpec

#: Wall seconds allowed for the node processes to start and discover each other.
CONNECT_TIMEOUT = 60.0

#: The node that must start last (it moves the plant on its first command).
SIM_NODE = 'sim_node'

#: Times the setpoint is published once the controller listens, before the sim starts.
SETPOINT_REPEATS = 5

#: Wall seconds without a new ``odom`` after which the run is declared stalled.
STALL_TIMEOUT = 20.0


def default_params_dir() -> Path:
    """``config/params`` of the checkout or of the current directory."""
    for base in (Path.cwd(), *Path(__file__).resolve().parents):
        candidate = base / 'config' / 'params'
        if candidate.is_dir():
            return candidate
    return Path.cwd() / 'config' / 'params'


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


def node_specs(options: RunOptions, mode: str, controlled_vehicle_file: Path) -> list[NodeSpec]:
    """The nodes of the closed loop with their parameters. The sim applies the scenario's
    payload itself; the controller and allocator get ``controlled_vehicle_file``, the same
    vehicle with that payload, so their T_hov and limits are the plant's."""
    vehicle = str(Path(options.vehicle_file).resolve())
    scenario = str(Path(options.scenario_file).resolve()) if options.scenario_file else ''
    common = {'use_sim_time': True}
    sim = load_node_parameters(options.params_dir / 'sim.yaml') | common | {
        'vehicle_file': vehicle,
        'scenario_file': scenario,
        'real_time_factor': float(options.real_time_factor),
        'lockstep': bool(options.lockstep),
    }
    controlled = str(controlled_vehicle_file.resolve())
    controller = load_node_parameters(options.params_dir / 'controller.yaml') | common | {
        'vehicle_file': controlled,
        'mode': mode,
    }
    allocator = load_node_parameters(options.params_dir / 'allocator.yaml') | common | {
        'vehicle_file': controlled,
        'mode': mode,
    }
    specs = [
        NodeSpec('modular_vtol_sim', 'sim_node', SIM_NODE, sim),
        NodeSpec('modular_vtol_allocator', 'controller_node', 'controller_node', controller),
        NodeSpec('modular_vtol_allocator', 'allocator_node', 'allocator_node', allocator),
    ]
    if options.record_dir is not None:
        recorder = load_node_parameters(options.params_dir / 'recorder.yaml') | common | {
            'output': str(Path(options.record_dir).resolve()),
        }
        specs.append(NodeSpec('modular_vtol_sim', 'recorder_node', 'recorder_node', recorder))
    return specs


def connection_expectations(recording: bool) -> dict[str, tuple[int, int]]:
    """(publishers, subscribers) each topic needs before the run starts."""
    extra = 1 if recording else 0
    return {
        topics.ODOM: (1, 2 + extra),                 # controller and this runner
        topics.POSE_SETPOINT: (1, 1 + extra),
        topics.WRENCH_SETPOINT: (1, 1 + extra),
        topics.MODULE_COMMANDS: (1, 1 + extra),
    }


@dataclass
class RunSummary:
    """What the runner saw on ``odom`` (paper frames, SI units)."""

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

        from modular_vtol_allocator import ros_messages as rm

        self._rm = rm
        self.node = node
        self.settle_time = settle_time
        self.setpoint = np.asarray(options.setpoint.position, dtype=float)
        self.setpoint_rotation = np.asarray(options.setpoint.rotation, dtype=float)
        self.summary = RunSummary()
        self.last_state: RigidBodyState | None = None
        self.last_odom_wall = time.monotonic()
        self._lock = threading.Lock()
        self._saturated = 0
        self._allocations = 0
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
        error = float(np.linalg.norm(state.position - self.setpoint))
        angle = math.degrees(rotation_angle(state.rotation, self.setpoint_rotation))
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
                    self._allocations += 1
                    self._saturated += values['status'] == 'saturated'

    def finish(self) -> RunSummary:
        """The summary with the saturated fraction of the allocator's diagnostics."""
        with self._lock:
            if self._allocations:
                self.summary.saturated_fraction = self._saturated / self._allocations
            return self.summary


def _publish_until_connected(
    graph: Graph, probe: Any, monitor: RunMonitor, expectations: Mapping[str, tuple[int, int]]
) -> None:
    """Wait for ``expectations`` (see :meth:`Graph.wait_until_connected`), publishing the
    setpoint meanwhile; raises :class:`GraphError` after :data:`CONNECT_TIMEOUT`."""
    deadline = time.monotonic() + CONNECT_TIMEOUT
    while True:
        monitor.publish_setpoint()
        try:
            graph.wait_until_connected(probe, expectations, 0.5)
            return
        except GraphError:
            if time.monotonic() > deadline:
                raise


def run_graph(options: RunOptions, mode: str, log: IO[str] | None = None, settle_time: float = 5.0) -> RunSummary:
    """Run the closed loop for ``options.duration`` simulated seconds; see the module docstring.

    Raises:
        GraphError: a node is missing, exits early, the graph does not connect, or ``odom``
            stalls.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from modular_vtol_allocator.node_main import spin_until_shutdown

    log = log or sys.stdout
    workdir = Path(tempfile.mkdtemp(prefix='modular-vtol-run-'))
    controlled_vehicle_file = workdir / 'vehicle.yaml'
    save_vehicle(options.vehicle, controlled_vehicle_file)
    context = rclpy.Context()
    rclpy.init(context=context, args=['--ros-args', '-p', 'use_sim_time:=true'])
    node = rclpy.create_node('run_monitor', namespace=options.namespace, context=context)
    monitor = RunMonitor(node, options, settle_time)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=spin_until_shutdown, args=(executor,), daemon=True)
    spinner.start()
    try:
        specs = node_specs(options, mode, controlled_vehicle_file)
        graph = Graph(specs, options.namespace, workdir, env=dict(os.environ), log=log)
        try:
            # The plant starts moving on its first command, so start it last: once the
            # controller has the pose setpoint and the allocator listens to the controller.
            graph.start([spec.name for spec in specs if spec.name != SIM_NODE])
            _publish_until_connected(graph, node, monitor, {
                topics.POSE_SETPOINT: (1, 1), topics.WRENCH_SETPOINT: (1, 1),
            })
            for _ in range(SETPOINT_REPEATS):
                monitor.publish_setpoint()
                time.sleep(0.05)
            graph.start([SIM_NODE])
            _publish_until_connected(graph, node, monitor, connection_expectations(options.record_dir is not None))
            log.write(f'[run] graph connected in namespace {options.namespace}; running {options.duration:g} s\n')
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
            exit_codes = graph.stop()
        summary = monitor.finish()
        summary.exit_codes = exit_codes
        return summary
    finally:
        context.try_shutdown()
        spinner.join(timeout=5.0)
