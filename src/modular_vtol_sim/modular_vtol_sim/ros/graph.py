"""Start, watch and stop a graph of node processes, as ``ros2 run`` and ``ros2 launch`` would.

Each node runs as its own process from its package's executable
(``<prefix>/lib/<package>/<executable>``, where colcon and our editable installs put
console scripts; ``<prefix>/bin`` for wheel installs), with a ROS 2 parameter file
and remappings on its ``--ros-args``. Output lines are prefixed with the node name and go
to the graph's log (stderr by default, so that a command's stdout keeps only its result).
Stopping sends SIGINT to every node (rclpy shuts down cleanly on it), then SIGTERM,
then SIGKILL to what is left after the grace periods.

No node outlives the graph's process, even one killed with SIGKILL: each node is
spawned with the parent-death signal SIGTERM (Linux ``PR_SET_PDEATHSIG``), from one
long-lived spawner thread because the kernel sends it when the *thread* that forked
exits, and inherits the read end of a pipe whose write end only this process holds,
on which :func:`modular_vtol_allocator.ros.node_main.watch_parent` sees end of file when
this process is gone (also where the parent-death signal is unavailable).

>>> spec = NodeSpec('modular_vtol_allocator', 'allocator_node', 'allocator')
>>> spec.ros_arguments(Path('/tmp/p.yaml'), '/vtol')
['--ros-args', '-r', '__node:=allocator', '-r', '__ns:=/vtol', '--params-file', '/tmp/p.yaml']
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

if TYPE_CHECKING:
    from modular_vtol_allocator.ros.node_main import StopRequest

import yaml

#: Seconds a node gets to exit after SIGINT, then after SIGTERM, before the next signal.
STOP_GRACE_SECONDS = 5.0

#: Seconds between two looks at the graph or the processes while waiting.
POLL_SECONDS = 0.05

#: ``prctl`` option that sets the signal a process gets when its parent thread exits.
PR_SET_PDEATHSIG = 1

#: The parent-death signal of every node: their normal stop (the recorder closes its bag).
PARENT_DEATH_SIGNAL = signal.SIGTERM


#: How rclpy's console output starts an error line of a node.
ERROR_LOG_PREFIXES = ('[ERROR]', '[FATAL]')

#: The lifecycle transitions that bring a managed node up, in order.
BRING_UP_TRANSITIONS = ('configure', 'activate')

#: Wall seconds a refusal waits for the node's error line to reach the graph's log.
REFUSAL_LOG_WAIT_SECONDS = 2.0


class GraphError(RuntimeError):
    """A node could not be found or started, exited early, or the graph did not connect."""


#: A process stopped by signal N exits with this plus N, as shells report it.
SIGNAL_EXIT_BASE = 128


class GraphInterrupted(Exception):
    """A stop signal reached the graph's process; :attr:`signum` says which."""

    def __init__(self, signum: int) -> None:
        super().__init__(f'stopped by {signal.Signals(signum).name}')
        self.signum = signum

    @property
    def exit_status(self) -> int:
        """128 + the signal number (130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP)."""
        return SIGNAL_EXIT_BASE + self.signum


def describe_exit(returncode: int) -> str:
    """How a process ended, from its ``Popen.returncode``.

    >>> describe_exit(0), describe_exit(3), describe_exit(-9)
    ('exited with status 0', 'exited with status 3', 'was killed by SIGKILL')
    """
    if returncode < 0:
        return f'was killed by {signal.Signals(-returncode).name}'
    return f'exited with status {returncode}'


def _parent_death_hook(parent_pid: int) -> Callable[[], None] | None:
    """The ``preexec_fn`` that sets :data:`PARENT_DEATH_SIGNAL` in a forked child, or None
    where ``prctl`` is unavailable (not Linux). libc is resolved here, in the parent, so
    the child only makes the call. If the parent died between fork and ``prctl`` (the
    child was re-parented already) the child exits at once."""
    if not sys.platform.startswith('linux'):
        return None
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None

    def set_parent_death_signal() -> None:
        prctl(PR_SET_PDEATHSIG, int(PARENT_DEATH_SIGNAL), 0, 0, 0)
        if os.getppid() != parent_pid:
            os._exit(SIGNAL_EXIT_BASE + int(PARENT_DEATH_SIGNAL))

    return set_parent_death_signal


@dataclass(frozen=True)
class NodeSpec:
    """One node process.

    Attributes:
        package: ROS package name, e.g. ``modular_vtol_sim``.
        executable: console script of the package, e.g. ``sim_node``.
        name: node name (``__node`` remap) and log prefix.
        parameters: ROS parameters for this node, written to its parameter file.
        remaps: topic remappings ``from:=to``.
        managed: a lifecycle node that :meth:`Graph.bring_up` configures and activates.
    """

    package: str
    executable: str
    name: str
    parameters: Mapping[str, Any] = field(default_factory=dict)
    remaps: tuple[tuple[str, str], ...] = ()
    managed: bool = False

    def ros_arguments(self, params_file: Path, namespace: str) -> list[str]:
        """The ``--ros-args`` part of the command line."""
        args = ['--ros-args', '-r', f'__node:={self.name}']
        if namespace not in ('', '/'):
            args += ['-r', f'__ns:={namespace}']
        for source, target in self.remaps:
            args += ['-r', f'{source}:={target}']
        return args + ['--params-file', str(params_file)]


def find_executable(package: str, executable: str, prefixes: Iterable[str] | None = None) -> Path:
    """Locate a package's executable as ``ros2 run`` does (AMENT_PREFIX_PATH), then in this
    Python's prefix (a venv).

    Raises:
        GraphError: not found anywhere.
    """
    search = list(prefixes) if prefixes is not None else _default_prefixes()
    for prefix in search:
        for candidate in (Path(prefix) / 'lib' / package / executable, Path(prefix) / 'bin' / executable):
            if candidate.is_file() and os.access(candidate, os.X_OK):
                return candidate
    raise GraphError(f"no executable '{executable}' of package '{package}' under {', '.join(search)}")


def _default_prefixes() -> list[str]:
    ament = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    return ament + [sys.prefix]


def write_params_file(directory: Path, node_name: str, parameters: Mapping[str, Any]) -> Path:
    """A ROS 2 parameter file for one node, ``{/**: {ros__parameters: ...}}``, in ``directory``
    (the wildcard matches the node whatever its namespace)."""
    path = directory / f'{node_name}.params.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': dict(parameters)}}, sort_keys=True))
    return path


class NodeProcess:
    """A running node: its process and the thread that prefixes its output.

    Args:
        parent_pipe_fd: read end of the graph's parent pipe, inherited by the node under
            the number given in its environment (see the module docstring).
    """

    def __init__(
        self, spec: NodeSpec, command: list[str], env: Mapping[str, str], log: IO[str], parent_pipe_fd: int
    ) -> None:
        from modular_vtol_allocator.ros.node_main import PARENT_PIPE_ENV

        self.spec = spec
        self.command = command
        self.process = subprocess.Popen(
            command,
            env={**env, PARENT_PIPE_ENV: str(parent_pipe_fd)},
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,  # Ctrl-C in the terminal reaches the runner only
            pass_fds=(parent_pipe_fd,),
            preexec_fn=_parent_death_hook(os.getpid()),
        )
        self._log = log
        self._log_lock = threading.Lock()
        #: The text of the node's last ERROR or FATAL log line ('' while none).
        self.last_error = ''
        self._error_logged = threading.Event()
        self._pump = threading.Thread(target=self._forward_output, name=f'log-{spec.name}', daemon=True)
        self._pump.start()

    def _forward_output(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            with self._log_lock:
                self._log.write(f'[{self.spec.name}] {line.rstrip()}\n')
                self._log.flush()
            if line.startswith(ERROR_LOG_PREFIXES):
                self.last_error = line.rstrip().split(']: ', 1)[-1]
                self._error_logged.set()

    def wait_for_error(self, timeout: float) -> str:
        """:attr:`last_error`, once a line is there or ``timeout`` seconds have passed."""
        self._error_logged.wait(timeout)
        return self.last_error

    @property
    def pid(self) -> int:
        """Process id."""
        return self.process.pid

    @property
    def returncode(self) -> int | None:
        """Exit status, None while running."""
        return self.process.poll()

    def signal(self, signum: int) -> None:
        """Send ``signum`` if the process still runs."""
        if self.process.poll() is None:
            try:
                self.process.send_signal(signum)
            except ProcessLookupError:
                pass

    def join_output(self, timeout: float) -> None:
        """Wait for the last output lines to be forwarded."""
        self._pump.join(timeout)


class Graph:
    """Processes of a node graph; a context manager that always stops them::

        with Graph(specs, namespace='/vtol', workdir=run_dir) as graph:
            graph.wait_for(lambda: graph.connection_gaps(probe, {'odom': (1, 1)}), timeout=20)
            ...  # watch the run

    Set :attr:`stop_request` (a :class:`~modular_vtol_allocator.ros.node_main.StopRequest`)
    to end every wait with :class:`GraphInterrupted` once it is set.
    """

    def __init__(
        self,
        specs: Iterable[NodeSpec],
        namespace: str,
        workdir: Path,
        env: Mapping[str, str] | None = None,
        log: IO[str] | None = None,
    ) -> None:
        self.specs = list(specs)
        self.namespace = namespace
        self.workdir = workdir
        self.env = dict(os.environ if env is None else env)
        self.env.setdefault('PYTHONUNBUFFERED', '1')
        self.env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
        self.log = log or sys.stderr
        self.nodes: list[NodeProcess] = []
        self.stop_request: StopRequest | None = None
        self._spawner: ThreadPoolExecutor | None = None
        self._parent_pipe: tuple[int, int] | None = None

    def __enter__(self) -> Graph:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self, names: Iterable[str] | None = None) -> None:
        """Start the nodes named (all not yet started by default); every executable is
        located before any process starts, and :class:`GraphError` names a missing one.
        The processes are forked by the graph's spawner thread, which lives until
        :meth:`stop` (see the module docstring)."""
        self.workdir.mkdir(parents=True, exist_ok=True)
        started = {n.spec.name for n in self.nodes}
        wanted = None if names is None else set(names)
        commands = []
        for spec in self.specs:
            if spec.name in started or (wanted is not None and spec.name not in wanted):
                continue
            executable = find_executable(spec.package, spec.executable)
            params = write_params_file(self.workdir, spec.name, spec.parameters)
            commands.append((spec, [str(executable), *spec.ros_arguments(params, self.namespace)]))
        if self._spawner is None:
            self._spawner = ThreadPoolExecutor(max_workers=1, thread_name_prefix='graph-spawner')
            self._parent_pipe = os.pipe()  # both ends close-on-exec; only the read end is passed on
        read_end = self._parent_pipe[0]  # type: ignore[index]
        for spec, command in commands:
            spawn = self._spawner.submit(NodeProcess, spec, command, self.env, self.log, read_end)
            self.nodes.append(spawn.result())

    def bring_up(self, probe: Any, timeout: float) -> None:
        """Configure, then activate, every managed node (:attr:`NodeSpec.managed`) through
        its ``change_state`` service (``probe``: a spinning rclpy node in the graph's
        domain), each transition asked of all nodes at once.

        Raises:
            GraphError: a node refused a transition (named, with the reason its log gave),
                or did not answer within ``timeout`` seconds.
        """
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        managed = {n.spec.name: n for n in self.nodes if n.spec.managed}
        clients = {name: probe.create_client(ChangeState, f'{self.resolve(name)}/change_state') for name in managed}
        try:
            self.wait_for(partial(_without_service, clients), timeout)
            for label in BRING_UP_TRANSITIONS:
                request = ChangeState.Request(transition=Transition(label=label))
                answers = {name: client.call_async(request) for name, client in clients.items()}
                self.wait_for(partial(_unanswered, answers, label), timeout)
                refused = [name for name, answer in answers.items() if not answer.result().success]
                if refused:
                    reasons = (
                        f'{name} refused to {label}: {_refusal_reason(managed[name], label)}' for name in refused
                    )
                    raise GraphError('; '.join(reasons))
        finally:
            for client in clients.values():
                probe.destroy_client(client)

    def exited(self) -> list[NodeProcess]:
        """Nodes that have stopped on their own."""
        return [n for n in self.nodes if n.returncode is not None]

    def check_running(self) -> None:
        """Raise :class:`GraphInterrupted` once :attr:`stop_request` is set, and
        :class:`GraphError` in one line naming each node that ended and how."""
        if self.stop_request is not None and self.stop_request.is_set():
            raise GraphInterrupted(self.stop_request.signum or signal.SIGTERM)
        gone = self.exited()
        if gone:
            names = '; '.join(f'{n.spec.name} (pid {n.pid}) {describe_exit(n.returncode or 0)}' for n in gone)
            raise GraphError(f'node ended during the run: {names}')

    def wait_for(self, missing: Callable[[], str], timeout: float) -> None:
        """Poll until ``missing()`` returns '' (it describes what is still missing),
        checking the nodes meanwhile (:meth:`check_running`); raises :class:`GraphError`
        with that description after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while True:
            self.check_running()
            detail = missing()
            if not detail:
                return
            if time.monotonic() >= deadline:
                raise GraphError(f'graph not connected after {timeout:g} s: {detail}')
            time.sleep(POLL_SECONDS)

    def resolve(self, topic: str) -> str:
        """The absolute name of ``topic`` in the graph's namespace."""
        return topic if topic.startswith('/') else f'{self.namespace.rstrip("/")}/{topic}'

    def connection_gaps(self, probe: Any, expectations: Mapping[str, tuple[int, int]]) -> str:
        """'' once each topic has at least (publishers, subscribers), as ``probe`` (an
        rclpy node in the same domain) sees the graph; else what is short, for
        :meth:`wait_for`."""
        short = []
        for topic, (pubs, subs) in expectations.items():
            name = self.resolve(topic)
            seen = (probe.count_publishers(name), probe.count_subscribers(name))
            if seen[0] < pubs or seen[1] < subs:
                short.append(f'{name} has {seen[0]} pub / {seen[1]} sub')
        return ', '.join(short)

    def subscription_gaps(self, probe: Any, subscriber: str, publishers: Mapping[str, Iterable[str]]) -> str:
        """'' once, as ``probe`` sees the graph, each topic of ``publishers`` is published
        by every node named there and node ``subscriber`` is among its subscribers (node
        names in this graph's namespace unless absolute); else what is missing."""

        def names(endpoints: Iterable[Any]) -> set[str]:
            return {self.resolve_node(e.node_namespace, e.node_name) for e in endpoints}

        short = []
        for topic, publisher_names in publishers.items():
            name = self.resolve(topic)
            needed = {self.resolve(n) for n in publisher_names} - names(probe.get_publishers_info_by_topic(name))
            if needed:
                short.append(f'{name} not yet published by {", ".join(sorted(needed))}')
            elif self.resolve(subscriber) not in names(probe.get_subscriptions_info_by_topic(name)):
                short.append(f'{name} not yet subscribed by {subscriber}')
        return ', '.join(short)

    @staticmethod
    def resolve_node(namespace: str, name: str) -> str:
        """The fully qualified name of a node (``/ns/name``)."""
        return f'{namespace.rstrip("/")}/{name}'

    def stop(self, first: Iterable[str] = (), last: Iterable[str] = ()) -> dict[str, int | None]:
        """SIGINT, then SIGTERM, then SIGKILL to the nodes named in ``first``, then the
        same to the others but those named in ``last``, then to those; returns each node's
        exit status. Stopping the source of the traffic first (the sim) leaves the others
        idle when their turn comes, so none is inside a callback when its context shuts
        down; stopping the recorder last lets it take what the others sent until they
        exit. The spawner thread and the parent pipe go last, once every node has exited."""
        leading, trailing = set(first), set(last)
        for group in (
            [n for n in self.nodes if n.spec.name in leading],
            [n for n in self.nodes if n.spec.name not in leading | trailing],
            [n for n in self.nodes if n.spec.name in trailing - leading],
        ):
            _stop_processes(group)
        for node in self.nodes:
            node.process.wait()
            node.join_output(1.0)
        if self._spawner is not None:
            self._spawner.shutdown()
            self._spawner = None
        if self._parent_pipe is not None:
            for fd in self._parent_pipe:
                os.close(fd)
            self._parent_pipe = None
        return {n.spec.name: n.returncode for n in self.nodes}


def _refusal_reason(node: NodeProcess, transition: str) -> str:
    """Why ``node`` refused ``transition``: its last error line, without the
    ``<transition> refused:`` the managed nodes start it with."""
    line = node.wait_for_error(REFUSAL_LOG_WAIT_SECONDS)
    return line.removeprefix(f'{transition} refused: ') or 'see its log'


def _without_service(clients: Mapping[str, Any]) -> str:
    """The nodes whose ``change_state`` service is not there yet, for :meth:`Graph.wait_for`."""
    return ', '.join(f'no change_state service of {name}' for name, c in clients.items() if not c.service_is_ready())


def _unanswered(answers: Mapping[str, Any], transition: str) -> str:
    """The nodes whose answer (a future) to ``transition`` is still missing, for :meth:`Graph.wait_for`."""
    return ', '.join(f'{name} did not answer {transition}' for name, answer in answers.items() if not answer.done())


def _stop_processes(nodes: list[NodeProcess]) -> None:
    """SIGINT, then SIGTERM, then SIGKILL, each after :data:`STOP_GRACE_SECONDS`, to
    whichever of ``nodes`` still runs."""
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        running = [n for n in nodes if n.returncode is None]
        if not running:
            return
        for node in running:
            node.signal(signum)
        deadline = time.monotonic() + STOP_GRACE_SECONDS
        while time.monotonic() < deadline and any(n.returncode is None for n in running):
            time.sleep(0.02)
