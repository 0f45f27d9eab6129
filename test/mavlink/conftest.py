"""Fixtures of the MAVLink tests: autopilot emulators on 127.0.0.1 and bridge helpers."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

# The emulator and harness are plain modules beside the tests (pytest runs with
# --import-mode=importlib, which does not put test folders on sys.path).
sys.path.insert(0, str(Path(__file__).resolve().parent))

from harness import started_emulators  # noqa: E402


@pytest.fixture
def emulators():
    """Factory of started emulators, all stopped at the end of the test."""
    with started_emulators() as make:
        yield make


MAVPROXY = Path(sys.executable).with_name('mavproxy.py')


@pytest.fixture
def mavproxy(tmp_path):
    """Factory: start MAVProxy headless as a router (``--non-interactive``), stopped afterwards.

    ``make(master_url, out_url)``; logs and state stay in ``tmp_path``. MAVProxy is in
    requirements-dev.txt, so a missing one is a failure, not a skip.
    """
    import subprocess

    processes: list[subprocess.Popen] = []

    def make(master: str, out: str) -> subprocess.Popen:
        log = open(tmp_path / f'mavproxy{len(processes)}.log', 'w', encoding='utf-8')  # noqa: SIM115
        command = [
            sys.executable,
            str(MAVPROXY),
            '--non-interactive',
            '--master',
            master,
            '--out',
            out,
            '--state-basedir',
            str(tmp_path),
            '--default-modules',
            'link',
        ]
        process = subprocess.Popen(
            command, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
        )
        process.log_path = log.name
        processes.append(process)
        return process

    yield make
    for process in processes:
        process.terminate()
        try:
            process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
