"""The shell shared by the nodes that estimate the formation from the flight and publish
formation updates: ``payload_estimator`` (:mod:`.payload_estimator_node`) and
``failure_detector`` (:mod:`.failure_detector_node`).

An :class:`EstimationNode` is a managed node (:mod:`.lifecycle`) that

- subscribes ``odom`` (nav_msgs/Odometry, REP-103 unless the frame ids end in
  ``_ned``/``_frd``) and hands each valid sample, in the paper's frames, to the
  subclass, which pairs it with its second input and runs its core (pure numpy,
  :mod:`modular_vtol_allocator.estimation`) once per pair;
- follows ``formation_update`` (:class:`.formation.FormationFollower`): the core is
  rebuilt for each new formation off the input path and swapped in at the start of the
  next callback, so the core always estimates against the formation the allocator flies;
- publishes on ``formation_update`` (:data:`.formation.FORMATION_QOS`, a lifecycle
  publisher) whole-formation updates of version current + 1, each checked first by the
  same :func:`~modular_vtol_model.model.reconfiguration.apply_update` every follower
  runs, and none while its previous one has not come back on its own subscription (the
  node then estimates against the formation it proposed);
- reports on ``/diagnostics`` the subclass's status plus what every such node has:
  samples, rejected messages (WARN while recent), repeated and restarted sample times,
  updates published, the formation (:meth:`.FormationFollower.status_values`), the
  sample rate against ``expected_rate`` (:class:`.loop_rate.LoopRate`, node clock),
  lifecycle values and callback failures (ERROR while recent).

Sample times are the odometry stamps. A stamp equal to the last one taken (a simulator
repeating an instant while it waits for the graph) is skipped; one before it (a
simulator restarted) resets the core. Bad input (NaN/Inf, an unknown frame, a wrong
size) is rejected and counted, never reaches the core and never leads to an update.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Generic, Protocol, TypeVar

from nav_msgs.msg import Odometry
from std_msgs.msg import String

from modular_vtol_allocator.reconfiguration.replanner import Plan
from modular_vtol_allocator.ros import messages as rm
from modular_vtol_allocator.ros.callback_guard import ERROR_HOLD_S, CallbackGuard
from modular_vtol_allocator.ros.diagnostics import make_array, make_status
from modular_vtol_allocator.ros.formation import FORMATION_QOS, FormationFollower
from modular_vtol_allocator.ros.lifecycle import ManagedNode
from modular_vtol_allocator.ros.loop_rate import LoopRate
from modular_vtol_allocator.ros.node_main import PUBLISHER_DEPTH
from modular_vtol_allocator.ros.parameters import NON_NEGATIVE, POSITIVE, ParameterSpec
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.config import load_vehicle
from modular_vtol_model.model.reconfiguration import FORMATION_UPDATE, FlightFormation, apply_update, formation_message
from modular_vtol_model.model.state import RigidBodyState

#: History of the input subscriptions (keep last, reliable): a backlog of this many
#: samples (0.5 s at 200 Hz) is worked through, not dropped, as the publishers keep as many.
INPUT_DEPTH = PUBLISHER_DEPTH

#: A rejected message this recent keeps the diagnostics at WARN (s): as long as a failed
#: callback keeps them at ERROR, so one bad message is seen on a 1 s diagnostics period.
REJECTION_HOLD_S = ERROR_HOLD_S

#: The parameters every estimation node has (besides its own and autostart); all are read
#: at configure only.
COMMON_PARAMETERS = (
    ParameterSpec(
        'vehicle_file',
        '',
        'path or package:// URL of the vehicle YAML file the graph starts on (required): formation version 0',
        read_only=True,
    ),
    ParameterSpec(
        'world_frame', rm.WORLD_FRAME, "frame id of odom: ENU (REP-103), or the same with '_ned'", read_only=True
    ),
    ParameterSpec(
        'body_frame',
        rm.BODY_FRAME,
        "child frame id of odom and frame of the wrenches: FLU (REP-103), or the same with '_frd'",
        read_only=True,
    ),
    ParameterSpec(
        'expected_rate',
        200.0,
        'rate the samples should arrive at (Hz; the controller rate), checked on diagnostics; 0 = none',
        NON_NEGATIVE,
        read_only=True,
    ),
    ParameterSpec('diagnostics_period', 0.5, 'period of /diagnostics (s)', POSITIVE, read_only=True),
)


class Core(Protocol):
    """What the shell needs of an estimation core."""

    def reset(self) -> None:
        """Forget every sample."""


CoreT = TypeVar('CoreT', bound=Core)


class EstimationNode(ManagedNode, Generic[CoreT]):
    """Base of the estimation nodes (see the module docstring).

    A subclass provides :meth:`build_core` and :meth:`on_odometry`, subscribes its second
    input in its ``configure`` (after calling this one), runs the core on each pair
    behind :meth:`admit` and :meth:`sample_done`, publishes through :meth:`publish_update`
    and describes itself in :meth:`report`.

    Args:
        node_name: the node's default name.
        status_name: what its DiagnosticStatus is about (``payload estimate``, ...).
        parameters: the node's own parameters (:data:`COMMON_PARAMETERS` are added).
        kwargs: rclpy's Node options.
    """

    def __init__(self, node_name: str, status_name: str, parameters: tuple[ParameterSpec, ...], **kwargs: Any) -> None:
        super().__init__(node_name, (*COMMON_PARAMETERS, *parameters), **kwargs)
        self.status_name = status_name
        #: Valid odometry messages taken.
        self.odometry_received = 0
        #: Samples the core took.
        self.samples = 0
        #: Messages rejected (not finite, unknown frame, wrong size, refused by the core).
        self.rejected = 0
        self.last_rejection = ''
        self._last_rejection_at: float | None = None  # monotonic s
        #: Samples skipped because their time equals the last one taken.
        self.repeated = 0
        #: Times the sample time went backwards (the core was reset).
        self.restarts = 0
        #: Formation updates this node published.
        self.updates_published = 0
        self.last_update = ''
        self._pending_version: int | None = None
        self._refused_seen = 0
        self._last_time: float | None = None

    # ----- what subclasses provide ----------------------------------------------------
    def build_core(self, formation: FlightFormation) -> CoreT:
        """The core estimating against ``formation`` (also on the replanner's thread)."""
        raise NotImplementedError

    def on_odometry(self, sample_time: float, state: RigidBodyState) -> None:
        """A valid odometry sample at ``sample_time`` (s, its stamp), world NED / body FRD."""
        raise NotImplementedError

    def report(self) -> tuple[str, str, dict[str, Any]]:
        """(level, message, values) of the subclass for its DiagnosticStatus."""
        raise NotImplementedError

    # ----- lifecycle --------------------------------------------------------------------
    def configure(self) -> None:
        """Load the vehicle, build the core, follow the formation, make the topics."""
        values = self.parameter_values
        if not values['vehicle_file']:
            raise ModelError(f'{self.get_name()}: parameter vehicle_file is required')
        self.vehicle = load_vehicle(values['vehicle_file'])
        self.world_frame: str = values['world_frame']
        self.body_frame: str = values['body_frame']
        start = FlightFormation(self.vehicle)
        self.core: CoreT = self.build_core(start)
        self.follower: FormationFollower[CoreT] = FormationFollower(
            self, start, self.build_core, self._swap, self._publish_diagnostics
        )
        self.loop_rate = LoopRate(float(values['expected_rate']))
        self.update_pub = self.output_publisher(String, FORMATION_UPDATE, FORMATION_QOS)
        self.diagnostics_pub = self.diagnostics_publisher(PUBLISHER_DEPTH)
        self.guard = CallbackGuard.for_node(self)
        self.subscription(Odometry, 'odom', self.guard.wrap(self._on_odom), INPUT_DEPTH)
        self.timer(values['diagnostics_period'], self.guard.wrap(self._publish_diagnostics), while_inactive=True)

    def activate(self) -> None:
        """Start from the next sample: the core forgets what it saw before."""
        self.core.reset()
        self._last_time = None
        self.loop_rate.reset()

    # ----- for subclasses -----------------------------------------------------------------
    @property
    def formation(self) -> FlightFormation:
        """The formation the core estimates against."""
        return self.follower.formation

    @property
    def awaiting_update(self) -> bool:
        """Whether an update this node published has not come back yet."""
        return self._pending_version is not None

    def take_formation(self) -> None:
        """Swap in a core built for a new formation (at the start of each input callback)."""
        self.follower.poll()
        if self.follower.refused > self._refused_seen:  # possibly ours: do not wait for it
            self._refused_seen = self.follower.refused
            self._pending_version = None

    def admit(self, sample_time: float) -> bool:
        """Whether the sample at ``sample_time`` (s) goes to the core: not one repeated;
        one before the last resets the core first (time went backwards)."""
        last = self._last_time
        if last is not None and sample_time == last:
            self.repeated += 1
            return False
        if last is not None and sample_time < last:
            self.restarts += 1
            self.core.reset()
            self.get_logger().warn(f'sample time went back from {last:.3f} to {sample_time:.3f} s: estimate restarted')
        return True

    def sample_done(self, sample_time: float) -> None:
        """The core took the sample at ``sample_time`` (s)."""
        self._last_time = sample_time
        self.samples += 1
        self.loop_rate.tick(self._now())
        self.follower.output_made()

    def reject(self, why: str) -> None:
        """Count, log (at most once a second) and keep for diagnostics a rejected message."""
        self.rejected += 1
        self.last_rejection = why
        self._last_rejection_at = time.monotonic()
        self.get_logger().warn(f'rejected {why}', throttle_duration_sec=1.0)

    def publish_update(self, changed: FlightFormation, what: str) -> bool:
        """Publish ``changed`` (the current formation with a change) as the whole-formation
        update of version current + 1, after the check every follower makes; False (ERROR
        log line) if that check refuses it."""
        current = self.formation
        proposed = dataclasses.replace(changed, version=current.version + 1)
        try:
            text = formation_message(proposed)
            apply_update(current, text)
        except ModelError as exc:  # ConfigError (the loader's refusal) among them
            self.get_logger().error(f'not publishing the formation update for {what}: {exc}')
            return False
        self.update_pub.publish(String(data=text))
        self.updates_published += 1
        self.last_update = f'v{proposed.version}: {what}'
        self._pending_version = proposed.version
        self.get_logger().info(f'published formation update {self.last_update} ({proposed.describe()})')
        return True

    # ----- internals --------------------------------------------------------------------
    def _now(self) -> float:
        return float(self.get_clock().now().nanoseconds) * 1e-9

    def _swap(self, plan: Plan[CoreT]) -> None:
        """Estimate against ``plan``'s formation from this sample on."""
        self.core = plan.built
        self._last_time = None
        if self._pending_version is not None and plan.formation.version >= self._pending_version:
            self._pending_version = None

    def _on_odom(self, msg: Odometry) -> None:
        self.take_formation()
        try:
            state = rm.odometry_from_msg(msg, self.world_frame, self.body_frame)
        except rm.MessageError as exc:
            self.reject(f'odom: {exc}')
            return
        self.odometry_received += 1
        self.on_odometry(rm.stamp_to_seconds(msg.header.stamp), state)

    def _publish_diagnostics(self) -> None:
        self.take_formation()
        now = self._now()
        level, message, values = self.report()
        slow = self.loop_rate.shortfall(now)
        recently_rejected = (
            self._last_rejection_at is not None and time.monotonic() - self._last_rejection_at <= REJECTION_HOLD_S
        )
        if self.guard.recent():
            level, message = 'error', f'callback failed: {self.guard.last_failure}'
        elif not self.is_active:
            level, message = 'ok', 'inactive: outputs stopped'
        elif level == 'ok' and recently_rejected:
            level, message = 'warn', f'rejected {self.last_rejection}'
        elif level == 'ok' and slow:
            level, message = 'warn', f'samples {slow}'
        values = {
            **values,
            'odometry_received': self.odometry_received,
            'samples': self.samples,
            'rejected_messages': self.rejected,
            'last_rejection': self.last_rejection or 'none',
            'repeated_samples': self.repeated,
            'restarts': self.restarts,
            'updates_published': self.updates_published,
            'last_update': self.last_update or 'none',
            'awaiting_update': self.awaiting_update,
            **self.follower.status_values(),
            **self.loop_rate.status_values(now),
            **self.lifecycle_values(),
            **self.guard.status_values(),
        }
        status = make_status(
            f'{self.get_name()}: {self.status_name}', level, message, values, hardware_id=self.vehicle.name
        )
        self.diagnostics_pub.publish(make_array([status], self.get_clock().now().to_msg()))
