"""The one ``main`` of every node: init, build, spin, and a clean exit on SIGINT/SIGTERM.

Exit status: 0 after a shutdown request, 2 when the node cannot be built from its
parameters (bad vehicle file, gains, ...: a ``ValueError`` such as ``ConfigError``, or a
parameter of the wrong type, e.g. ``0`` where a float is declared; for a managed node
with ``autostart: true``, whatever made it refuse to configure or activate), with one
FATAL log line naming the problem. A ``--params-file`` that is missing, unreadable or not YAML is
one of those too: it is read before rclpy starts, so the line names the file (rcl's own
parse error would be a traceback). Once the node is built, keys of its parameter files
that it did not declare are reported (:func:`.parameters.report_unknown`: a WARN line
each, or exit 2 with ``strict_parameters: true``).

rclpy's own signal handler shuts the context down (the executor then raises
``ExternalShutdownException``) and chains to the Python handler that was there before.
Python's default SIGINT handler raises ``KeyboardInterrupt`` wherever the main thread
is, also inside rclpy turning a received message into Python, which surfaces as a
``RuntimeError`` from ``take_message``. So each node installs a Python handler that only
records the request, and stopping is left to rclpy's shutdown. A callback that fails
because the context was shut down under it is part of stopping too.
"""

from __future__ import annotations

import gc
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from types import FrameType
from typing import Any, TypeVar

import rclpy
from rclpy.context import Context
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from modular_vtol_allocator.ros.lifecycle import AUTOSTART, ManagedNode, TransitionRefused
from modular_vtol_allocator.ros.parameters import (
    ParameterSpec,
    closed,
    params_file_arguments,
    read_params_files,
    report_unknown,
)
from modular_vtol_model.errors import ModelError

#: History depth of the nodes' publishers: a reliable reader that falls behind (the
#: recorder, while a lockstep run goes faster than real time) loses nothing until it is
#: this many messages late (0.1 s at 1 kHz). With depth 10 a recorder once missed 60 %
#: of a lockstep run's odom on a loaded machine.
PUBLISHER_DEPTH = 100

#: Exit status of a node whose parameters or files are invalid.
BAD_CONFIGURATION = 2

#: Signals that stop a node.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

#: Environment variable naming the inherited fd of the runner's pipe (see the module docstring).
PARENT_PIPE_ENV = 'MODULAR_VTOL_PARENT_PIPE_FD'

#: Seconds an orphaned node gets to stop on its own SIGTERM before it SIGKILLs itself:
#: the runner's own grace per signal (``graph.STOP_GRACE_SECONDS``).
ORPHAN_STOP_GRACE_S = 5.0


#: The node class a :func:`run_node` call builds and spins.
NodeT = TypeVar('NodeT', bound=Node)


class StopRequest(threading.Event):
    """Set by a stop signal; :attr:`signum` is the first signal that set it (None if unset)."""

    def __init__(self) -> None:
        super().__init__()
        self.signum: int | None = None

    def request(self, signum: int) -> None:
        """Record ``signum`` (the first one is kept) and set the event."""
        if self.signum is None:
            self.signum = signum
        self.set()


def watch_parent() -> None:
    """Stop this process when the runner that started it is gone (see the module
    docstring); does nothing unless :data:`PARENT_PIPE_ENV` names an open fd. The
    variable is removed so processes this node starts do not inherit the watch."""
    value = os.environ.pop(PARENT_PIPE_ENV, '')
    try:
        fd = int(value)
        os.fstat(fd)
    except (ValueError, OSError):
        return

    def stop_when_orphaned() -> None:
        try:
            while os.read(fd, 1):  # the runner never writes; only end of file matters
                pass
        except OSError:
            pass
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(ORPHAN_STOP_GRACE_S)  # the process normally exits meanwhile, ending this thread
        os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=stop_when_orphaned, name='parent-watch', daemon=True).start()


def _record_stop_request(signum: int, frame: FrameType | None) -> None:
    """Python-level part of SIGINT/SIGTERM: rclpy's handler has already begun the shutdown."""


def run_node(
    make_node: Callable[[], NodeT],
    name: str,
    args: list[str] | None = None,
    spin: Callable[[NodeT], Any] | None = None,
    configuration_errors: tuple[type[Exception], ...] = (),
) -> int:
    """Run a node until shutdown and return the process exit status.

    Args:
        make_node: builds the node (after ``rclpy.init``).
        name: logger name for a configuration error.
        args: command-line arguments (``--ros-args ...``); ``sys.argv`` when None.
        spin: how to run it; a single-threaded executor by default.
        configuration_errors: further exceptions that mean "cannot start with this
            configuration" (e.g. a MAVLink port already in use), reported like a bad file.
    """
    try:
        params_files = read_params_files(params_file_arguments(sys.argv if args is None else args))
    except ValueError as exc:
        rclpy.logging.get_logger(name).fatal(str(exc))
        return BAD_CONFIGURATION
    for signum in STOP_SIGNALS:
        signal.signal(signum, _record_stop_request)
    rclpy.init(args=args)
    watch_parent()
    node: NodeT | None = None
    status = 0
    bad_configuration: tuple[type[Exception], ...] = (
        ValueError,
        ParameterException,
        TransitionRefused,
        *configuration_errors,
    )
    try:
        node = make_node()
        report_unknown(node, params_files)
        start_if_asked(node)
        # Start-up made every long-lived object (modules, messages, solvers): freeze them
        # so the collector's full passes scan only what the callbacks allocate since.
        gc.freeze()
        raise_priority_if_asked(node)
        if spin is None:
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            executor.spin()
        else:
            spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except bad_configuration as exc:
        rclpy.logging.get_logger(name).fatal(str(exc))
        status = BAD_CONFIGURATION
    except Exception:
        # A callback still publishing when the signal handler has just shut the context
        # down fails with "publisher's context is invalid": part of stopping.
        if rclpy.ok():
            raise
    finally:
        gc.unfreeze()  # let the exit's collection free what start-up made
        if node is not None:
            node.destroy_node()
        try:
            rclpy.try_shutdown()
        except Exception:  # already shut down by the signal handler at the same moment
            pass
    return status


#: Values of a node's read-only ``executor`` parameter (:data:`EXECUTOR_PARAMETER`).
EXECUTORS = ('events', 'single')

#: The ``executor`` parameter of the nodes on the control path (allocator, controller).
EXECUTOR_PARAMETER = ParameterSpec(
    'executor', 'events', f"executor, one of {', '.join(EXECUTORS)} (events: lowest latency)", read_only=True
)

#: Longest wait of one ``EventsExecutor.spin_once`` (s). Its ``spin()`` (rclpy 7.1.5)
#: busy-waits at 100 % of a core as soon as the node has a timer and does not return
#: when the context shuts down (measured: SIGINT ignored); a ``spin_once`` loop uses
#: 1-2 % of a core idle, fires the node's timers at their periods and stops within this time.
SPIN_POLL_S = 0.1


#: Highest priority of Linux's SCHED_FIFO policy.
MAX_REALTIME_PRIORITY = 99

#: The ``realtime_priority`` parameter of the nodes on the control path (allocator,
#: controller, MAVLink bridge), applied by :func:`run_node` before it spins the node.
REALTIME_PRIORITY_PARAMETER = ParameterSpec(
    'realtime_priority',
    0,
    f'SCHED_FIFO priority of every thread of the node while it spins, 1-{MAX_REALTIME_PRIORITY} (higher first; '
    'needs CAP_SYS_NICE or an rtprio limit, else a WARN line and the normal scheduler); 0: the normal scheduler',
    closed(0, MAX_REALTIME_PRIORITY),
    read_only=True,
)


def use_realtime_priority(priority: int) -> str:
    """Put every thread of this process under SCHED_FIFO at ``priority`` (1-99) and say
    what happened: '' when done, else why not (the threads keep their scheduler).

    Threads started afterwards inherit the policy from the thread that starts them (the
    worker a :class:`~modular_vtol_allocator.reconfiguration.replanner.Replanner` starts
    from the executor's thread). Such a thread runs as soon as it is ready, before any
    thread of the normal scheduler on its core, so a busy machine no longer delays the
    control loop and its re-plans by whole scheduler time slices; the node's threads
    block in waits between messages and leave the cores to the rest.
    """
    param = os.sched_param(priority)
    try:
        threads = [int(tid) for tid in os.listdir('/proc/self/task')]
    except OSError as exc:
        return f'cannot list the threads: {exc.strerror}'
    for tid in threads:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
        except ProcessLookupError:
            continue  # the thread ended meanwhile
        except OSError as exc:  # the right is the process's: refused for the first thread, so for none
            return exc.strerror or str(exc)
    return ''


def raise_priority_if_asked(node: Node) -> None:
    """Put ``node``'s process under SCHED_FIFO at its ``realtime_priority`` parameter, if
    it declares one above 0 (:func:`use_realtime_priority`); an INFO line when done, a
    WARN line naming the reason when refused (the node runs on, normally scheduled)."""
    if not node.has_parameter(REALTIME_PRIORITY_PARAMETER.name):
        return
    priority = node.get_parameter(REALTIME_PRIORITY_PARAMETER.name).value
    if not priority:
        return
    refused = use_realtime_priority(priority)
    if refused:
        node.get_logger().warning(f'realtime_priority {priority} refused ({refused}): normal scheduler')
    else:
        node.get_logger().info(f'threads at SCHED_FIFO priority {priority}')


def thread_scheduling() -> str:
    """The calling thread's scheduler, for diagnostics: ``SCHED_FIFO 50`` or ``normal``."""
    if os.sched_getscheduler(0) == os.SCHED_FIFO:
        return f'SCHED_FIFO {os.sched_getparam(0).sched_priority}'
    return 'normal'


def check_executor(node_name: str, kind: str) -> None:
    """Raise ModelError unless ``kind`` is one of :data:`EXECUTORS`."""
    if kind not in EXECUTORS:
        raise ModelError(f"{node_name}: executor must be one of {', '.join(EXECUTORS)}, got {kind!r}")


def make_executor(kind: str, context: Any = None) -> Any:
    """An executor of :data:`EXECUTORS`: ``events`` (rclpy.experimental.EventsExecutor) or
    ``single`` (rclpy.executors.SingleThreadedExecutor)."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def spin_on_its_executor(node: Node) -> None:
    """Spin ``node`` on this (the main) thread with the executor its ``executor`` parameter
    names, until the context shuts down. The EventsExecutor is driven by ``spin_once``
    (see :data:`SPIN_POLL_S`)."""
    kind = node.get_parameter('executor').value
    executor = make_executor(kind, node.context)
    executor.add_node(node)
    try:
        if kind == 'events':
            while node.context.ok():
                executor.spin_once(timeout_sec=SPIN_POLL_S)
        else:
            executor.spin()
    except Exception:
        # SIGINT/SIGTERM shut the context down under a running callback (its publish
        # then fails): a normal shutdown. Anything else is a bug and is raised.
        if node.context.ok():
            raise
    finally:
        executor.shutdown()


def start_if_asked(node: Node) -> None:
    """Configure and activate a managed node whose ``autostart`` is true (a refusal
    raises, see :meth:`.lifecycle.ManagedNode.start`); say what it waits for otherwise."""
    if not isinstance(node, ManagedNode):
        return
    if node.parameter_values[AUTOSTART]:
        node.start()
    else:
        node.get_logger().info(f'unconfigured: waiting for configure and activate ({AUTOSTART} is false)')


def spin_until_shutdown(executor: Any) -> None:
    """``executor.spin()`` for a background thread: returns when the context shuts down,
    also when a callback fails because the context was shut down under it (which would
    otherwise end the thread with a traceback on stderr)."""
    try:
        executor.spin()
    except ExternalShutdownException:
        pass
    except Exception:
        if executor.context.ok():
            raise


@contextmanager
def stoppable_context(
    ros_args: Sequence[str] | None = None, signals: Sequence[int] = STOP_SIGNALS
) -> Iterator[tuple[Context, StopRequest]]:
    """A private rclpy context without rclpy's signal handlers, and a :class:`StopRequest`
    that ``signals`` (SIGINT and SIGTERM by default) set, for programs that finish their
    own work when asked to stop (the recorder closes its bag, the player reports its
    count, the graph runner stops its nodes). Handlers can only be installed on the main
    thread; elsewhere the request is only set by the caller. The parent watch of
    :func:`watch_parent` starts here too. On exit the context shuts down and the previous
    signal handlers come back."""
    stop = StopRequest()

    def request_stop(signum: int, frame: FrameType | None) -> None:
        stop.request(signum)

    on_main_thread = threading.current_thread() is threading.main_thread()
    previous = {signum: signal.signal(signum, request_stop) for signum in signals} if on_main_thread else {}
    context = Context()
    rclpy.init(args=list(ros_args or []), context=context, signal_handler_options=SignalHandlerOptions.NO)
    watch_parent()
    try:
        yield context, stop
    finally:
        context.try_shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
