"""The ROS side of in-flight reconfiguration: the ``formation_update`` topic and what a
node does with it.

``formation_update`` (std_msgs/String, relative to the node's namespace) carries one
formation update as JSON text (:mod:`modular_vtol_model.model.reconfiguration`). Its QoS
is reliable and transient-local with a history of :data:`FORMATION_DEPTH`, so a node that
starts (or restarts) after an update still receives the last ones: the whole-formation
updates the suite publishes bring it to the current formation, repeated or older ones
are refused as stale and change nothing.

A :class:`FormationFollower` is the part of a node (allocator, controller) that follows
the formation: its subscription (taken in every configured state, also inactive), a
:class:`~modular_vtol_allocator.reconfiguration.replanner.Replanner` building off the
control path, and the accounting the node reports on ``/diagnostics``: the formation
version it runs on, updates applied and refused (with the last reason), and the latency
from an update's arrival to the first output made on it. That first output also makes
the node publish its diagnostics at once, besides their period, so the moment a node
starts flying a new formation is on ``/diagnostics`` (and in a bag) to within one
control cycle.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Generic

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from modular_vtol_allocator.reconfiguration.replanner import Built, Plan, Refusal, Replanner
from modular_vtol_allocator.ros.lifecycle import ManagedNode
from modular_vtol_model.model.reconfiguration import FORMATION_UPDATE, FlightFormation

#: Updates kept for late subscribers.
FORMATION_DEPTH = 10

#: QoS of ``formation_update``, publishers and subscribers alike.
FORMATION_QOS = QoSProfile(
    depth=FORMATION_DEPTH,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


class FormationFollower(Generic[Built]):
    """Follow ``formation_update`` for ``node`` (see the module docstring).

    Args:
        node: the managed node, in its configure.
        formation: the formation it starts on (its vehicle file: version 0).
        build: what the node needs for a formation, built on the worker thread.
        swap: takes a finished plan in, on the control thread (from :meth:`poll`).
        report: publishes the node's diagnostics; called after the first output made
            on a formation swapped in (:meth:`output_made`).
    """

    def __init__(
        self,
        node: ManagedNode,
        formation: FlightFormation,
        build: Callable[[FlightFormation], Built],
        swap: Callable[[Plan[Built]], None],
        report: Callable[[], None],
    ) -> None:
        self.formation = formation
        self._node = node
        self._swap = swap
        self._report = report
        self._replanner: Replanner[Built] = Replanner(formation, build)
        self.applied = 0
        self.refused = 0
        self.last_refusal = ''
        self.last_latency: float | None = None
        self.max_latency = 0.0
        self._awaiting_output: float | None = None  # arrival time of the update swapped in last
        self._unlogged: list[str] = []  # formations swapped in and not yet logged
        node.subscription(String, FORMATION_UPDATE, self._on_update, FORMATION_QOS, while_inactive=True)
        node.add_teardown(self._replanner.close)

    def _on_update(self, msg: String) -> None:
        self._replanner.submit(msg.data, received=time.monotonic())

    def poll(self) -> bool:
        """Take finished re-plans in (the newest wins) and report refusals; whether the
        formation changed. Called by the control loop at the start of each cycle."""
        changed = False
        while (outcome := self._replanner.take()) is not None:
            if isinstance(outcome, Refusal):
                self._refuse(outcome)
                continue
            self._swap(outcome)
            self.formation = outcome.formation
            self.applied += 1
            self._awaiting_output = outcome.received
            self._unlogged.append(outcome.formation.describe())
            changed = True
        return changed

    def output_made(self) -> None:
        """The control loop published an output: the first after a swap ends its latency
        and is reported (log, diagnostics)."""
        if self._awaiting_output is None:
            return
        latency = time.monotonic() - self._awaiting_output
        self._awaiting_output = None
        self.last_latency = latency
        self.max_latency = max(self.max_latency, latency)
        self._log_pending()
        self._report()

    def _log_pending(self) -> None:
        """Log the formations swapped in, after the first output on them (a log line costs
        about a control period) or from the diagnostics (:meth:`status_values`) when none
        came."""
        while self._unlogged:
            self._node.get_logger().info(f'now on {self._unlogged.pop(0)}')

    def status_values(self) -> dict[str, Any]:
        """Key/values for the node's DiagnosticStatus."""
        self._log_pending()
        return {
            'formation_version': self.formation.version,
            'formation': self.formation.describe(),
            'formation_updates_applied': self.applied,
            'formation_updates_refused': self.refused,
            'last_formation_refusal': self.last_refusal or 'none',
            'formation_latency_ms': 'none' if self.last_latency is None else self.last_latency * 1e3,
            'max_formation_latency_ms': self.max_latency * 1e3,
        }

    def _refuse(self, refusal: Refusal) -> None:
        if refusal.stale:  # a repeat (e.g. the transient-local history on joining): nothing to say
            return
        self.refused += 1
        self.last_refusal = refusal.reason
        self._node.get_logger().warn(f'formation update refused, nothing changed: {refusal.reason}')
