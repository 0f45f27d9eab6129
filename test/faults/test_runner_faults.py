"""The graph runner stops as a whole: a stop signal, a dead node or a dead runner
leaves no node process, no temporary folder and (when the recorder could close it) a
readable bag.

Each test starts ``modular-vtol run --record`` as a process, waits on its output lines
(with deadlines derived from the runner's own timeouts), then signals or kills.
Runs only inside scripts/netns-run (loopback-only network namespace)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from modular_vtol_allocator.ros.node_main import ORPHAN_STOP_GRACE_S, PARENT_PIPE_ENV
from modular_vtol_sim.ros.graph import SIGNAL_EXIT_BASE, STOP_GRACE_SECONDS
from modular_vtol_sim.ros.runner import CONNECT_TIMEOUT, RECORDER_NODE

REPO = Path(__file__).resolve().parents[2]
MODULAR_VTOL = REPO / '.venv' / 'bin' / 'modular-vtol'
PLANAR3 = REPO / 'config' / 'vehicles' / 'planar3.yaml'

#: Simulated seconds asked for: far longer than any test waits, so every signal or
#: kill lands during the flight.
FLIGHT_S = 600.0

#: Wall seconds until the runner reports the graph connected: its connection timeout,
#: twice over for the processes' start-up on a loaded machine.
CONNECTED_WITHIN_S = 2 * CONNECT_TIMEOUT

#: Wall seconds for the runner to stop its nodes: SIGINT, SIGTERM and SIGKILL grace
#: periods, plus one more for a loaded machine.
STOPPED_WITHIN_S = 4 * STOP_GRACE_SECONDS

#: Wall seconds for orphaned nodes to be gone: each SIGKILLs itself after its grace;
#: one runner grace more for a loaded machine.
ORPHANS_GONE_WITHIN_S = ORPHAN_STOP_GRACE_S + STOP_GRACE_SECONDS

STARTED = re.compile(r'^\[run\] started (\w+) \(pid (\d+)\)$')
CONNECTED = '[run] graph connected'


class RunProcess:
    """``modular-vtol run`` as a child process, its output lines collected by a thread."""

    def __init__(self, tmp_path: Path) -> None:
        self.bag = tmp_path / 'bag'
        self.tmpdir = tmp_path / 'tmp'
        self.tmpdir.mkdir()
        command = [
            str(MODULAR_VTOL),
            'run',
            str(PLANAR3),
            '--duration',
            str(FLIGHT_S),
            '--real-time-factor',
            '1',
            '--namespace',
            '/faults',
            '--record',
            str(self.bag),
        ]
        env = {**os.environ, 'TMPDIR': str(self.tmpdir)}
        self.process = subprocess.Popen(
            command,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
        )
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            with self._changed:
                self.lines.append(line.rstrip('\n'))
                self._changed.notify_all()

    def output(self) -> str:
        with self._changed:
            return '\n'.join(self.lines)

    def wait_for_line(self, wanted: Callable[[str], bool], timeout: float) -> str:
        """The first output line ``wanted`` accepts; fails after ``timeout`` or if the run ends first."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                found = next((line for line in self.lines if wanted(line)), None)
                if found is not None:
                    return found
                remaining = deadline - time.monotonic()
                if remaining <= 0 or (self.process.poll() is not None and not self._reader.is_alive()):
                    pytest.fail(f'no such line within {timeout:g} s; output:\n' + '\n'.join(self.lines[-60:]))
                self._changed.wait(min(remaining, 0.5))

    def node_pids(self) -> dict[str, int]:
        """The node PIDs the runner reported, by node name."""
        with self._changed:
            return {m.group(1): int(m.group(2)) for m in map(STARTED.match, self.lines) if m}

    def wait_in_flight(self) -> dict[str, int]:
        """Wait until the flight runs (graph connected, the bag folder created); the node PIDs."""
        self.wait_for_line(lambda line: line.startswith(CONNECTED), CONNECTED_WITHIN_S)
        assert self.bag.is_dir()
        pids = self.node_pids()
        assert set(pids) == {'sim_node', 'controller_node', 'allocator_node', RECORDER_NODE}, self.output()
        return pids

    def wait_exit(self, timeout: float) -> int:
        try:
            status = self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            pytest.fail(f'the runner did not exit within {timeout:g} s; output:\n{self.output()[-3000:]}')
        self._reader.join(timeout)
        return status

    def leftover_folders(self) -> list[Path]:
        return sorted(self.tmpdir.glob('modular-vtol-run-*'))


def alive(pid: int) -> bool:
    """Whether ``pid`` runs: its /proc entry exists and is not a zombie (an exited
    child of a reaper that has not collected it yet)."""
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(')', 1)[1].split()[0] != 'Z'


def wait_all_gone(pids: dict[str, int], timeout: float) -> list[str]:
    """Names of the processes still alive after ``timeout`` (polled)."""
    deadline = time.monotonic() + timeout
    while True:
        running = [name for name, pid in pids.items() if alive(pid)]
        if not running or time.monotonic() >= deadline:
            return running
        time.sleep(0.05)


@pytest.fixture
def run(ros_context, tmp_path: Path) -> Iterator[RunProcess]:
    """A recording run (``ros_context`` fails the test outside the private network)."""
    process = RunProcess(tmp_path)
    try:
        yield process
    finally:
        if process.process.poll() is None:
            process.process.kill()
            process.process.wait()
        for pid in process.node_pids().values():  # a failed test leaves no orphans behind
            if alive(pid):
                os.kill(pid, signal.SIGKILL)


@pytest.mark.ros
@pytest.mark.parametrize('signum', [signal.SIGTERM, signal.SIGHUP, signal.SIGINT], ids=lambda s: s.name)
def test_stop_signal_stops_every_node_closes_the_bag_and_removes_the_temp_folder(run, signum):
    pids = run.wait_in_flight()
    run.process.send_signal(signum)
    status = run.wait_exit(STOPPED_WITHIN_S)
    output = run.output()
    assert status == SIGNAL_EXIT_BASE + int(signum), output[-3000:]
    assert wait_all_gone(pids, 0.0) == []  # the runner waited for each of them
    assert 'Traceback' not in output and 'FATAL' not in output, output[-3000:]
    with AnyReader([run.bag]) as reader:  # closed on the SIGINT the runner sent: metadata and all
        odom = [c for c in reader.connections if c.topic == '/faults/odom']
        assert odom and sum(c.msgcount for c in odom) > 0
    assert run.leftover_folders() == []


@pytest.mark.ros
def test_sigkill_of_the_runner_stops_every_node(run):
    pids = run.wait_in_flight()
    run.process.kill()
    run.wait_exit(STOPPED_WITHIN_S)
    assert wait_all_gone(pids, ORPHANS_GONE_WITHIN_S) == [], run.output()[-3000:]
    assert run.leftover_folders() == []  # removed once the nodes had read it, before the flight


@pytest.mark.ros
@pytest.mark.parametrize('victim', ['sim_node', 'controller_node', 'allocator_node', RECORDER_NODE])
def test_a_killed_node_stops_the_run(run, victim):
    pids = run.wait_in_flight()
    os.kill(pids[victim], signal.SIGKILL)
    status = run.wait_exit(STOPPED_WITHIN_S)
    output = run.output()
    assert status != 0
    reports = [line for line in run.lines if 'error' in line and victim in line]
    assert len(reports) == 1, output[-3000:]
    assert f'{victim} (pid {pids[victim]}) was killed by SIGKILL' in reports[0]
    assert wait_all_gone(pids, 0.0) == []
    assert run.leftover_folders() == []


def test_end_of_the_parent_pipe_stops_a_node_process():
    """The watch that survives ``exec``: a process with the pipe's read end sends itself
    SIGTERM once the last write end (here this test's) closes."""
    read_end, write_end = os.pipe()
    script = (
        'import time\nfrom modular_vtol_allocator.ros.node_main import watch_parent\nwatch_parent()\n'
        'print("watching", flush=True)\ntime.sleep(600)\n'
    )
    child = subprocess.Popen(
        [sys.executable, '-c', script],
        env={**os.environ, PARENT_PIPE_ENV: str(read_end)},
        pass_fds=(read_end,),
        stdout=subprocess.PIPE,
        text=True,
    )
    os.close(read_end)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == 'watching'
        assert child.poll() is None  # the write end is still open: it keeps running
        os.close(write_end)
        assert child.wait(ORPHANS_GONE_WITHIN_S) == -signal.SIGTERM
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
