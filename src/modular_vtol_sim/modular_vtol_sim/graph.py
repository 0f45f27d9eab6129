"""Start, watch and stop a graph of node processes, as ``ros2 run`` and ``ros2 launch`` would.

Each node runs as its own process from its package's executable
(``<prefix>/lib/<package>/<executable>``, where colcon and our editable installs put
console scripts; ``<prefix>/bin`` for wheel installs), with a ROS 2 parameter file
and remappings on its ``--ros-args``. Output lines are prefixed with the node name.
Stopping sends SIGINT to every node (rclpy shuts down cleanly on it), then SIGTERM,
then SIGKILL to what is left after the grace periods.

>>> spec = NodeSpec('modular_vtol_allocator', 'allocator_node', 'allocator')
>>> spec.ros_arguments(Path('/tmp/p.yaml'), '/vtol')
['--ros-args', '-r', '__node:=allocator', '-r', '__ns:=/vtol', '--params-file', '/tmp/p.yaml']
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml

#: Seconds a node gets to exit after SIGINT, then after SIGTERM, before the next signal.
STOP_GRACE_SECONDS = 5.0


class GraphError(RuntimeError):
    """A node could not be found or started, exited early, or the graph did not connect."""


@dataclass(frozen=True)
class NodeSpec:
    """One node process.

    Attributes:
        package: ROS package name, e.g. ``modular_vtol_sim``.
        executable: console script of the package, e.g. ``sim_node``.
        name: node name (``__node`` remap) and log prefix.
        parameters: ROS parameters for this node, written to its parameter file.
        remaps: topic remappings ``from:=to``.
    """

    package: str
    executable: str
    name: str
    parameters: Mapping[str, Any] = field(default_factory=dict)
    remaps: tuple[tuple[str, str], ...] = ()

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
    """A running node: its process and the thread that prefixes its output."""

    def __init__(self, spec: NodeSpec, command: list[str], env: Mapping[str, str], log: IO[str]) -> None:
        self.spec = spec
        self.command = command
        self.process = subprocess.Popen(
            command,
            env=dict(env),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,  # Ctrl-C in the terminal reaches the runner only
        )
        self._log = log
        self._log_lock = threading.Lock()
        self._pump = threading.Thread(target=self._forward_output, name=f'log-{spec.name}', daemon=True)
        self._pump.start()

    def _forward_output(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            with self._log_lock:
                self._log.write(f'[{self.spec.name}] {line.rstrip()}\n')
                self._log.flush()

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
            graph.wait_until_connected(probe, {'odom': (1, 1)}, timeout=20)
            ...  # watch the run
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
        self.log = log or sys.stdout
        self.nodes: list[NodeProcess] = []

    def __enter__(self) -> Graph:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self, names: Iterable[str] | None = None) -> None:
        """Start the nodes named (all not yet started by default); every executable is
        located before any process starts, and :class:`GraphError` names a missing one."""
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
        for spec, command in commands:
            self.nodes.append(NodeProcess(spec, command, self.env, self.log))

    def exited(self) -> list[NodeProcess]:
        """Nodes that have stopped on their own."""
        return [n for n in self.nodes if n.returncode is not None]

    def check_running(self) -> None:
        """Raise :class:`GraphError` naming any node that exited."""
        gone = self.exited()
        if gone:
            names = ', '.join(f'{n.spec.name} (exit {n.returncode})' for n in gone)
            raise GraphError(f'node(s) exited: {names}')

    def wait_until_connected(
        self, probe: Any, expectations: Mapping[str, tuple[int, int]], timeout: float
    ) -> None:
        """Wait until each topic has at least (publishers, subscribers) matched, as seen by
        ``probe`` (an rclpy node in the same domain); raises :class:`GraphError` on timeout."""
        deadline = time.monotonic() + timeout
        missing: dict[str, tuple[int, int]] = {}
        while time.monotonic() < deadline:
            self.check_running()
            missing = {}
            for topic, (pubs, subs) in expectations.items():
                name = topic if topic.startswith('/') else f'{self.namespace.rstrip("/")}/{topic}'
                seen = (probe.count_publishers(name), probe.count_subscribers(name))
                if seen[0] < pubs or seen[1] < subs:
                    missing[name] = seen
            if not missing:
                return
            time.sleep(0.05)
        detail = ', '.join(f'{t} has {p} pub / {s} sub' for t, (p, s) in missing.items())
        raise GraphError(f'graph not connected after {timeout:g} s: {detail}')

    def stop(self) -> dict[str, int | None]:
        """SIGINT, then SIGTERM, then SIGKILL; returns each node's exit status."""
        for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            running = [n for n in self.nodes if n.returncode is None]
            if not running:
                break
            for node in running:
                node.signal(signum)
            deadline = time.monotonic() + STOP_GRACE_SECONDS
            while time.monotonic() < deadline and any(n.returncode is None for n in running):
                time.sleep(0.02)
        for node in self.nodes:
            node.process.wait()
            node.join_output(1.0)
        return {n.spec.name: n.returncode for n in self.nodes}
