"""Helpers for tests of the nodes' parameters over DDS: describe and set a node's
parameters through its parameter services (what ``ros2 param`` does), and run a node
executable while watching its output."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

#: Longest wait for a node's parameter services and their answers (s).
SERVICE_TIMEOUT_S = 20.0

#: Longest wait for an expected line of a node process (s).
LINE_TIMEOUT_S = 60.0


class RemoteParameters:
    """The parameter services of the node ``target`` seen from a client node of ``context``
    (spin both with ``node_testing.spinning``)."""

    def __init__(self, context: Any, target: str) -> None:
        from rclpy.node import Node
        from rclpy.parameter_client import AsyncParameterClient

        self.node = Node('parameter_probe', context=context)
        self.client = AsyncParameterClient(self.node, target)

    def ready(self) -> bool:
        return self.client.wait_for_services(timeout_sec=SERVICE_TIMEOUT_S)

    def _answer(self, future: Any) -> Any:
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        assert done.wait(SERVICE_TIMEOUT_S), 'no answer from the parameter service'
        return future.result()

    def list_names(self) -> list[str]:
        return list(self._answer(self.client.list_parameters()).result.names)

    def describe(self, names: list[str]) -> dict[str, Any]:
        """name -> rcl_interfaces/ParameterDescriptor, as the service returns them."""
        descriptors = self._answer(self.client.describe_parameters(names)).descriptors
        return dict(zip(names, descriptors, strict=True))

    def set(self, name: str, value: Any) -> Any:
        """Set one parameter; its rcl_interfaces/SetParametersResult."""
        from rclpy.parameter import Parameter

        return self._answer(self.client.set_parameters([Parameter(name, value=value)])).results[0]


def executable(package: str, name: str) -> str:
    """The installed node executable (where ``ros2 run`` looks)."""
    return str(Path(sys.prefix) / 'lib' / package / name)


@contextmanager
def node_process(command: list[str]) -> Iterator[tuple[subprocess.Popen[str], LineWatch]]:
    """Start ``command`` (stderr into stdout) and watch its output lines; the process is
    stopped (SIGINT, then killed) at the end if it still runs."""
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    watch = LineWatch(process)
    try:
        yield process, watch
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        watch.thread.join(timeout=10)


class LineWatch:
    """Collects a process's output lines on a thread; :meth:`wait_for` waits for one."""

    def __init__(self, process: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._ended = False
        self.thread = threading.Thread(target=self._read, args=(process,), daemon=True)
        self.thread.start()

    def _read(self, process: subprocess.Popen[str]) -> None:
        assert process.stdout is not None
        for line in process.stdout:
            with self._changed:
                self.lines.append(line.rstrip('\n'))
                self._changed.notify_all()
        with self._changed:
            self._ended = True
            self._changed.notify_all()

    def wait_for(self, *parts: str) -> str | None:
        """The first line containing every one of ``parts`` (None if the output ended or
        :data:`LINE_TIMEOUT_S` passed without one)."""

        def found() -> str | None:
            return next((line for line in self.lines if all(p in line for p in parts)), None)

        with self._changed:
            self._changed.wait_for(lambda: found() is not None or self._ended, timeout=LINE_TIMEOUT_S)
            return found()
