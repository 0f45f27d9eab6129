"""The command line in scripts: ``--version``, a bad option's usage, a closed pipe, and
``run --json`` whose stdout is only the JSON (that one through scripts/netns-run)."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PLANAR3 = REPO / 'config' / 'vehicles' / 'planar3.yaml'
TIMEOUT_S = 120.0
#: 128 + SIGPIPE, as a shell reports a program stopped by a closed pipe.
CLOSED_PIPE_STATUS = 128 + 13


def cli(*args: str, timeout: float = TIMEOUT_S) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, '-m', 'modular_vtol_sim.cli.main', *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=os.environ.copy(),
        check=False,
    )


def test_version_is_the_package_version() -> None:
    package_xml = (REPO / 'src' / 'modular_vtol_sim' / 'package.xml').read_text()
    version = re.search(r'<version>([^<]+)</version>', package_xml).group(1)
    result = cli('--version')
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f'modular-vtol {version}'


@pytest.mark.parametrize(
    ('args', 'usage'),
    [
        (['allocate', str(PLANAR3), '--bogus'], 'usage: modular-vtol allocate '),
        (['analyze', str(PLANAR3), '--bogus', 'x'], 'usage: modular-vtol analyze '),
        (['bag', 'info', 'some_bag', '--bogus'], 'usage: modular-vtol bag info '),
    ],
)
def test_a_bad_option_prints_the_subcommands_usage(args: list[str], usage: str) -> None:
    result = cli(*args)
    assert result.returncode == 2
    assert result.stderr.startswith(usage), result.stderr
    assert 'unrecognized arguments: --bogus' in result.stderr
    assert result.stdout == ''


def test_a_closed_pipe_ends_quietly_with_141() -> None:
    process = subprocess.Popen(
        [sys.executable, '-m', 'modular_vtol_sim.cli.main', 'analyze', str(PLANAR3)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=os.environ.copy(),
    )
    process.stdout.close()  # before the command has printed anything: every write fails
    try:
        stderr = process.stderr.read()
        status = process.wait(timeout=TIMEOUT_S)
    finally:
        process.kill()
    assert stderr == b''
    assert status == CLOSED_PIPE_STATUS


@pytest.mark.ros
def test_run_json_stdout_is_only_the_json(ros_context) -> None:  # noqa: ANN001
    duration = 0.3
    result = cli('run', str(PLANAR3), '--duration', str(duration), '--real-time-factor', '0', '--lockstep', '--json')
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout, parse_constant=_strict)  # NaN and Infinity are not JSON
    assert report['exit_codes'] == {'sim_node': 0, 'controller_node': 0, 'allocator_node': 0}
    assert report['sim_time'] >= duration
    assert report['odom_samples'] > 0 and math.isfinite(report['final_position_error'])
    # the node logs are still there, on stderr
    assert '[run] graph connected' in result.stderr
    assert '[sim_node]' in result.stderr


def _strict(constant: str) -> float:
    raise AssertionError(f'{constant} in the JSON output')


def test_the_graph_commands_pace_a_lockstep_graph_with_estimators_at_half_the_wall_clock() -> None:
    from modular_vtol_model.errors import CommandError
    from modular_vtol_sim.cli.common import ESTIMATORS_LOCKSTEP_REAL_TIME_FACTOR, real_time_factor

    assert ESTIMATORS_LOCKSTEP_REAL_TIME_FACTOR == 0.5
    assert real_time_factor(None, lockstep=True, estimators=True) == 0.5
    assert real_time_factor(None, lockstep=True, estimators=False) == 1.0
    assert real_time_factor(None, lockstep=False, estimators=True) == 1.0
    assert real_time_factor(0.0, lockstep=True, estimators=True) == 0.0  # asked for: as fast as possible
    with pytest.raises(CommandError, match='--real-time-factor must be >= 0'):
        real_time_factor(-1.0, lockstep=False, estimators=False)
