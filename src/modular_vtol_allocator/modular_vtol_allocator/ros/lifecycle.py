"""Managed nodes: the lifecycle every control-path node of the suite shares.

The allocator, the controller, the simulator and the MAVLink bridge are ROS 2 managed
nodes (``rclpy.lifecycle``, the states of the ROS 2 node lifecycle design):

- **unconfigured** after start-up: the parameters are declared (``ros2 param`` works,
  a value outside its range has already stopped the process), nothing else exists;
- **configure** loads and validates the files and builds the node's core, its
  publishers, subscriptions and timers; a problem refuses the transition (the node
  stays unconfigured), names itself in an ERROR log line and is kept in
  :attr:`ManagedNode.refusal`;
- **activate** starts the outputs (commands, odometry, the failsafe watchdog, the
  MAVLink traffic); **deactivate** stops them and leaves the node configured, able to
  be activated again; **cleanup** destroys what configure built; **shutdown** does
  whatever of deactivate and cleanup is left.

While inactive a node takes no input into its state, publishes nothing on its outputs
(they are lifecycle publishers) and keeps reporting on ``/diagnostics`` (an ordinary
publisher) that it is inactive, so an operator sees why nothing moves.

Who drives the transitions: the graph runner (``modular-vtol run``/``demo``) through
each node's ``change_state`` service, reporting a node that refuses one; with the
parameter ``autostart: true`` the node configures and activates itself once built
(:meth:`ManagedNode.start`), and a refusal then stops the process with one FATAL line
and exit status 2 (:func:`.node_main.run_node`); on a full ROS 2 install, ``ros2
lifecycle set /<node> configure`` then ``activate``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any, TypeVar

from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import State
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from modular_vtol_allocator.ros.parameters import ParameterSpec, declare

#: Name of the parameter of every managed node that makes it configure and activate itself.
AUTOSTART = 'autostart'

#: The parameter every managed node has besides its own.
AUTOSTART_SPEC = ParameterSpec(
    AUTOSTART,
    False,
    'true: configure and activate at start-up (a refusal stops the node, exit 2); '
    'false: wait for the lifecycle transitions (change_state service)',
    read_only=True,
)

#: Lifecycle state ids -> the labels ROS 2 gives them.
STATE_LABELS = {
    State.PRIMARY_STATE_UNCONFIGURED: 'unconfigured',
    State.PRIMARY_STATE_INACTIVE: 'inactive',
    State.PRIMARY_STATE_ACTIVE: 'active',
    State.PRIMARY_STATE_FINALIZED: 'finalized',
}

Callback = TypeVar('Callback', bound=Callable[..., Any])


class TransitionRefused(RuntimeError):
    """A managed node refused a transition; the message says which and why."""


class ManagedNode(LifecycleNode):
    """Base of the managed nodes (see the module docstring).

    A subclass declares its parameters through the constructor, builds everything in
    :meth:`configure` (raising an exception to refuse; its text is the reason), and may
    override :meth:`activate` and :meth:`deactivate` for what starts and stops besides
    its lifecycle publishers. Publishers, subscriptions and timers made in
    :meth:`configure` through :meth:`output_publisher`, :meth:`subscription` and
    :meth:`timer` are destroyed by cleanup.

    Args:
        node_name: the node's default name.
        parameters: the node's own parameters (:data:`AUTOSTART_SPEC` and the strict
            flag are added).
        kwargs: rclpy's Node options (``context``, ``parameter_overrides``, ...).
    """

    def __init__(self, node_name: str, parameters: Iterable[ParameterSpec], **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        #: The declared parameter values at start-up, by name.
        self.parameter_values: dict[str, Any] = declare(self, (*parameters, AUTOSTART_SPEC))
        #: The exception of the last refused configure, None after a successful one.
        self.refusal: Exception | None = None
        #: Messages that arrived while the node was not active (not taken into its state).
        self.inputs_ignored = 0
        self._active = False
        self._log_refusals = True  # False while start() runs: its caller reports the refusal
        self._destroyers: list[Callable[[], Any]] = []  # of what configure built

    # ----- what subclasses provide ----------------------------------------------------
    def configure(self) -> None:
        """Load, validate and build the node; raise to refuse (see the class docstring)."""
        raise NotImplementedError

    def activate(self) -> None:
        """Start what the lifecycle publishers do not (timers are running from configure)."""

    def deactivate(self) -> None:
        """Stop the outputs; the node stays configured."""

    # ----- building blocks of configure ---------------------------------------------------
    def output_publisher(self, msg_type: Any, topic: str, qos: Any) -> Any:
        """A lifecycle publisher: it publishes only while the node is active."""
        publisher = self.create_lifecycle_publisher(msg_type, topic, qos)
        self._destroyers.append(lambda: self.destroy_lifecycle_publisher(publisher))
        return publisher

    def diagnostics_publisher(self, qos: Any) -> Any:
        """The ``/diagnostics`` publisher, which also reports an inactive node."""
        publisher = self.create_publisher(DiagnosticArray, '/diagnostics', qos)
        self._destroyers.append(lambda: self.destroy_publisher(publisher))
        return publisher

    def subscription(
        self,
        msg_type: Any,
        topic: str,
        callback: Callable[[Any], Any],
        qos: Any,
        while_inactive: bool = False,
        **kwargs: Any,
    ) -> Any:
        """A subscription whose ``callback`` runs only while the node is active (an
        inactive node takes no input into its state) unless ``while_inactive`` (the
        formation updates, which a configured node follows in any state)."""

        def while_active(msg: Any) -> Any:
            if self._active or while_inactive:
                return callback(msg)
            self.inputs_ignored += 1
            return None

        subscription = self.create_subscription(msg_type, topic, while_active, qos, **kwargs)
        self._destroyers.append(lambda: self.destroy_subscription(subscription))
        return subscription

    def add_teardown(self, callback: Callable[[], Any]) -> None:
        """Call ``callback`` when cleanup (or shutdown) destroys what configure built."""
        self._destroyers.append(callback)

    def timer(
        self, period: float, callback: Callable[[], Any], while_inactive: bool = False, wall_clock: bool = False
    ) -> Any:
        """A timer of ``period`` seconds of the node's clock (sim time with
        ``use_sim_time``), or of the steady wall clock with ``wall_clock``; its
        ``callback`` runs only while the node is active unless ``while_inactive``
        (diagnostics)."""

        def when_due() -> Any:
            if self._active or while_inactive:
                return callback()
            return None

        clock = Clock(clock_type=ClockType.STEADY_TIME) if wall_clock else None
        timer = self.create_timer(period, when_due, clock=clock)
        self._destroyers.append(lambda: self.destroy_timer(timer))
        return timer

    # ----- state ------------------------------------------------------------------------
    @property
    def is_active(self) -> bool:
        """True between a successful activate and the next deactivate."""
        return self._active

    @property
    def lifecycle_state(self) -> str:
        """The current state's label (``unconfigured``, ``inactive``, ``active``, ...)."""
        return str(self._state_machine.current_state[1])

    def lifecycle_values(self) -> dict[str, Any]:
        """Key/values for the node's DiagnosticStatus: its state and the inputs it ignored."""
        return {'lifecycle': self.lifecycle_state, 'inputs_ignored_while_inactive': self.inputs_ignored}

    def start(self) -> None:
        """Configure, then activate (what ``autostart`` does).

        Raises:
            Exception: the exception that made configure refuse (a ``ConfigError``, a
                ``ValueError``, a ``LinkError``, ...), so callers report it as a bad
                configuration.
            TransitionRefused: activate was refused.
        """
        self._log_refusals = False
        try:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise self.refusal or TransitionRefused(f'{self.get_name()} refused to configure')
            if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
                raise self.refusal or TransitionRefused(f'{self.get_name()} refused to activate')
        finally:
            self._log_refusals = True

    # ----- transitions (rclpy's callbacks) ------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.configure()
        except Exception as exc:  # a refusal: the node stays unconfigured, with its reason
            self._refuse('configure', exc)
            self._destroy_built()
            return TransitionCallbackReturn.FAILURE
        self.refusal = None
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.activate()
        except Exception as exc:
            self._refuse('activate', exc)
            return TransitionCallbackReturn.FAILURE
        result = super().on_activate(state)  # enables the lifecycle publishers
        self._active = result == TransitionCallbackReturn.SUCCESS
        if self._active:
            self.get_logger().info('active')
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self.deactivate()
        self.get_logger().info('inactive: outputs stopped')
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._destroy_built()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self._active:
            self._active = False
            self.deactivate()
        self._destroy_built()
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._destroy_built()
        return super().on_error(state)

    def _refuse(self, transition: str, exc: Exception) -> None:
        self.refusal = exc
        if self._log_refusals:
            self.get_logger().error(f'{transition} refused: {exc}')

    def _destroy_built(self) -> None:
        """Destroy what configure built, newest first."""
        while self._destroyers:
            self._destroyers.pop()()
