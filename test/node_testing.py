"""Helpers for tests that run ROS nodes: spin in-process nodes on a background thread,
stop a node process the way a user does (SIGINT) and collect its output."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

#: Longest wait for a node process to exit after SIGINT (s), then it is killed.
EXIT_TIMEOUT_S = 10.0


@contextmanager
def spinning(context: Any, *nodes: Any) -> Iterator[None]:
    """Spin ``nodes`` with one SingleThreadedExecutor of ``context`` on a daemon thread;
    afterwards shut the executor down and destroy the nodes."""
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield
    finally:
        executor.shutdown()
        thread.join(timeout=5)
        for node in nodes:
            node.destroy_node()


def interrupt(process: subprocess.Popen[bytes]) -> str:
    """SIGINT to a node process; its combined output once it exited (killed after
    :data:`EXIT_TIMEOUT_S`)."""
    process.send_signal(signal.SIGINT)
    try:
        output, _ = process.communicate(timeout=EXIT_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        process.kill()
        output, _ = process.communicate()
    return output.decode(errors='replace')


def started(node: Any) -> Any:
    """A managed node of the suite, configured and activated (as ``autostart: true`` does);
    raises what made it refuse."""
    node.start()
    return node


#: Longest wait for a DDS condition in the node tests (s), generous for a loaded 2-core machine.
DDS_WAIT_S = 30.0


def wait_until(
    condition: Callable[[], bool],
    timeout: float = DDS_WAIT_S,
    action: Callable[[], Any] | None = None,
    poll: float = 0.005,
) -> None:
    """Poll ``condition`` every ``poll`` seconds (doing ``action`` before each look) until
    it holds; fail the test after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        if action is not None:
            action()
        if condition():
            return
        assert time.monotonic() < deadline, f'condition not met within {timeout} s'
        time.sleep(poll)


def may_use_fifo() -> bool:
    """Whether this machine lets a process of this user take SCHED_FIFO (a bare child tries)."""
    check = 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))'
    return subprocess.run([sys.executable, '-S', '-c', check], capture_output=True).returncode == 0


def thread_policies(pid: int) -> set[tuple[int, int]]:
    """``(policy, priority)`` of the threads of process ``pid``, read from outside it."""
    import os

    threads = [int(tid) for tid in os.listdir(f'/proc/{pid}/task')]
    return {(os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority) for tid in threads}
