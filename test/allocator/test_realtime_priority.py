"""``realtime_priority``: the control-path nodes' threads under SCHED_FIFO, or a refusal
that changes nothing (a WARN line, the normal scheduler on diagnostics)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from node_testing import interrupt, may_use_fifo, spinning, thread_policies, wait_until  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
VEHICLE = REPO / 'config' / 'vehicles' / 'planar3.yaml'
BIN = REPO / '.venv' / 'lib' / 'modular_vtol_allocator'

#: A priority low enough to leave the machine's own real-time threads alone.
PRIORITY = 3

#: Runs in a child process: a thread started before, the call, a thread started after;
#: prints what the call returned, the scheduler of every thread and thread_scheduling().
THREADS_SCRIPT = textwrap.dedent(
    """
    import json, os, sys, threading
    from modular_vtol_allocator.ros.node_main import thread_scheduling, use_realtime_priority
    release = threading.Event()
    before = threading.Thread(target=release.wait)
    before.start()
    refused = use_realtime_priority(int(sys.argv[1]))
    after = threading.Thread(target=release.wait)
    after.start()
    threads = {}
    for tid in os.listdir('/proc/self/task'):
        threads[tid] = [os.sched_getscheduler(int(tid)), os.sched_getparam(int(tid)).sched_priority]
    release.set()
    print(json.dumps({'refused': refused, 'threads': threads, 'scheduling': thread_scheduling()}))
    """
)


def _without_privilege() -> list[str]:
    """The command prefix that runs a program without the right to SCHED_FIFO: root
    drops CAP_SYS_NICE from its bounding set; another user has it only by rlimit."""
    if os.geteuid() == 0:
        assert shutil.which('setpriv'), 'setpriv (util-linux) is needed to drop CAP_SYS_NICE'
        return ['setpriv', '--bounding-set=-sys_nice']
    return ['prlimit', '--rtprio=0']


def _threads_report(prefix: list[str]) -> dict:
    result = subprocess.run(
        [*prefix, sys.executable, '-c', THREADS_SCRIPT, str(PRIORITY)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_every_thread_takes_the_priority_and_new_threads_inherit_it() -> None:
    if not may_use_fifo():
        pytest.skip('this user may not use SCHED_FIFO here (no CAP_SYS_NICE, rtprio limit 0)')
    report = _threads_report([])
    assert report['refused'] == ''
    assert len(report['threads']) >= 3  # main, the thread before, the thread after
    assert set(map(tuple, report['threads'].values())) == {(os.SCHED_FIFO, PRIORITY)}
    assert report['scheduling'] == f'SCHED_FIFO {PRIORITY}'


def test_a_refused_priority_changes_no_thread() -> None:
    report = _threads_report(_without_privilege())
    assert report['refused'] == 'Operation not permitted'
    assert set(map(tuple, report['threads'].values())) == {(os.SCHED_OTHER, 0)}
    assert report['scheduling'] == 'normal'


class DiagnosticsProbe:
    """Records the last ``/diagnostics`` values of the statuses named ``prefix...``."""

    def __init__(self, context, prefix: str) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node

        self.node = Node('scheduling_probe', context=context)
        self.prefix = prefix
        self.values: dict[str, str] = {}
        self.lock = threading.Lock()
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            if status.name.startswith(self.prefix):
                with self.lock:
                    self.values = {kv.key: kv.value for kv in status.values}

    def scheduling(self) -> str | None:
        with self.lock:
            return self.values.get('scheduling')


def _start(executable: str, prefix: list[str], parameters: list[str]) -> subprocess.Popen[bytes]:
    command = [*prefix, str(BIN / executable), '--ros-args', '-p', 'autostart:=true']
    command += ['-p', f'vehicle_file:={VEHICLE}', '-p', f'realtime_priority:={PRIORITY}']
    for parameter in parameters:
        command += ['-p', parameter]
    return subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


@pytest.mark.ros
def test_allocator_node_runs_its_threads_at_the_priority(ros_context) -> None:
    """Every thread of the node process, seen from outside, is SCHED_FIFO at the
    parameter's priority, and its diagnostics say so."""
    if not may_use_fifo():
        pytest.skip('this user may not use SCHED_FIFO here (no CAP_SYS_NICE, rtprio limit 0)')
    process = _start('allocator_node', [], ['diagnostics_period:=0.1'])
    probe = DiagnosticsProbe(ros_context, 'allocator_node')
    try:
        with spinning(ros_context, probe.node):
            wait_until(lambda: probe.scheduling() is not None or process.poll() is not None)
            assert probe.scheduling() == f'SCHED_FIFO {PRIORITY}'
            assert thread_policies(process.pid) == {(os.SCHED_FIFO, PRIORITY)}
    finally:
        output = interrupt(process)
    assert process.returncode == 0, output[-2000:]
    assert f'threads at SCHED_FIFO priority {PRIORITY}' in output


@pytest.mark.ros
def test_controller_node_refused_the_priority_runs_on_normally(ros_context) -> None:
    """Without the right to SCHED_FIFO the node says so once and keeps the normal scheduler."""
    process = _start('controller_node', _without_privilege(), [])
    probe = DiagnosticsProbe(ros_context, 'controller_node')
    try:
        with spinning(ros_context, probe.node):
            wait_until(lambda: probe.scheduling() is not None or process.poll() is not None)
            assert probe.scheduling() == 'normal'
            assert thread_policies(process.pid) == {(os.SCHED_OTHER, 0)}
    finally:
        output = interrupt(process)
    assert process.returncode == 0, output[-2000:]
    assert f'realtime_priority {PRIORITY} refused (Operation not permitted): normal scheduler' in output
