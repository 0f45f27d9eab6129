"""Sweeps on Dask (a real LocalCluster of two worker processes on 127.0.0.1): the local
engine's rows bit for bit with 1 and 2 workers; a worker killed mid-sweep loses no run
and repeats none; ``modular-vtol sweep --engine dask`` end to end with its CSV; a
scheduler that does not answer is one line and exit status 2."""

from __future__ import annotations

import json
import os
import signal
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

from modular_vtol_model import load_vehicle
from modular_vtol_sim.cli.main import main
from modular_vtol_sim.loop.engines import DaskEngine, dask_engine
from modular_vtol_sim.loop.sweep import SweepSpec, run_sweep, write_csv
from modular_vtol_sim.plant.scenario import Scenario

PLANAR3_FILE = Path(__file__).resolve().parents[2] / 'config' / 'vehicles' / 'planar3.yaml'
PLANAR3 = load_vehicle(PLANAR3_FILE)
HOVER = Scenario(name='hover')  # what the command runs without --scenario

#: Eight short runs, half of them with a failure (half a second simulated each).
SPEC = SweepSpec(runs=8, seed=21, duration=0.5, gust_std=(0.1, 0.6), failure_fraction=0.5)

#: Runs long enough that most are still to run when the first two have finished.
KILL_SPEC = SweepSpec(runs=12, seed=22, duration=1.0, gust_std=(0.1, 0.6), failure_fraction=0.5)

#: Seconds a restarted worker may take to join (a process start with the ROS wheels' .pth).
WORKER_JOIN_TIMEOUT = 120


@pytest.fixture(scope='module')
def cluster() -> Iterator[DaskEngine]:
    """One LocalCluster of 2 worker processes for the module (binding 127.0.0.1 only)."""
    with dask_engine(workers=2) as engine:
        yield engine


def test_dask_rows_are_the_local_rows_with_one_and_two_workers(cluster: DaskEngine) -> None:
    one = run_sweep(PLANAR3, HOVER, SPEC, workers=1)
    two = run_sweep(PLANAR3, HOVER, SPEC, workers=2)
    on_dask = run_sweep(PLANAR3, HOVER, SPEC, executor=cluster)
    assert cluster.workers == 2
    assert on_dask == one == two
    assert [row['run'] for row in on_dask] == list(range(SPEC.runs))
    assert {row['failure'] for row in on_dask} != {'none'} and len({row['final_error'] for row in on_dask}) == SPEC.runs


def test_local_cluster_listens_on_loopback_only(cluster: DaskEngine) -> None:
    """Scheduler and nannies (in this process), workers (their own): 127.0.0.1 only,
    HTTP endpoints included."""

    def listening_addresses() -> list[str]:  # local: pickled by value for the workers
        connections = psutil.Process().net_connections('tcp')
        return sorted({c.laddr.ip for c in connections if c.status == psutil.CONN_LISTEN})

    info = cluster.client.scheduler_info()
    assert info['address'].startswith('tcp://127.0.0.1:') and len(info['workers']) == 2
    assert all(address.startswith('tcp://127.0.0.1:') for address in info['workers'])
    assert listening_addresses() == ['127.0.0.1']
    assert list(cluster.client.run(listening_addresses).values()) == [['127.0.0.1'], ['127.0.0.1']]


def test_worker_killed_mid_sweep_loses_no_run_and_repeats_none(cluster: DaskEngine) -> None:
    """SIGKILL to a worker holding a run, once two runs have finished: every run still
    comes back exactly once, with the rows of the local engine."""
    client = cluster.client
    client.wait_for_workers(2, timeout=WORKER_JOIN_TIMEOUT)
    pids = client.run(os.getpid)  # worker address -> process id
    killed: list[tuple[str, int]] = []
    progress: list[int] = []

    def kill_a_busy_worker(done: int, total: int) -> None:
        progress.append(done)
        if done == 2 and not killed:
            busy = [address for address, keys in client.processing().items() if keys]
            assert busy, 'no worker holds a run'
            killed.append((busy[0], pids[busy[0]]))
            os.kill(pids[busy[0]], signal.SIGKILL)

    rows = run_sweep(PLANAR3, HOVER, KILL_SPEC, executor=cluster, progress=kill_a_busy_worker)
    assert len(killed) == 1 and progress == list(range(1, KILL_SPEC.runs + 1))
    assert [row['run'] for row in rows] == list(range(KILL_SPEC.runs))
    assert rows == run_sweep(PLANAR3, HOVER, KILL_SPEC, workers=1)
    client.wait_for_workers(2, timeout=WORKER_JOIN_TIMEOUT)  # the nanny started another
    assert killed[0][1] not in client.run(os.getpid).values()


def test_sweep_command_on_a_dask_scheduler_writes_the_local_csv(cluster: DaskEngine, tmp_path, capsys) -> None:
    """``--engine dask --scheduler ADDRESS``: the CSV is byte for byte the local engine's."""
    spec = SweepSpec(runs=4, seed=23, duration=0.5, gust_std=(0.1, 0.6), failure_fraction=0.5)
    expected = tmp_path / 'local.csv'
    write_csv(run_sweep(PLANAR3, HOVER, spec), expected)
    out = tmp_path / 'dask.csv'
    address = cluster.client.scheduler_info()['address']
    argv = ['sweep', str(PLANAR3_FILE), '--runs', '4', '--seed', '23', '--duration', '0.5', '--gust-std', '0.1', '0.6',
            '--failure-fraction', '0.5', '--engine', 'dask', '--scheduler', address, '--csv', str(out), '--no-plot',
            '--json']  # fmt: skip
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary['engine'], summary['scheduler'], summary['workers'], summary['runs']) == ('dask', address, 2, 4)
    assert out.read_bytes() == expected.read_bytes()


@pytest.mark.parametrize(
    ('address', 'problem'),
    [('tcp://127.0.0.1:1', 'Timed out'), ('nonsense://127.0.0.1:1', 'unknown address scheme')],
)
def test_unreachable_scheduler_is_one_line_and_exit_2(tmp_path, capsys, address: str, problem: str) -> None:
    out = tmp_path / 'runs.csv'
    argv = ['sweep', str(PLANAR3_FILE), '--runs', '2', '--engine', 'dask', '--scheduler', address,
            '--connect-timeout', '0.5', '--csv', str(out), '--no-plot']  # fmt: skip
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err.count('\n') == 1 and address in captured.err and problem in captured.err
    assert captured.out == '' and not out.exists()


def test_scheduler_without_the_dask_engine_is_refused(capsys) -> None:
    assert main(['sweep', str(PLANAR3_FILE), '--runs', '2', '--scheduler', 'tcp://127.0.0.1:1', '--no-plot']) == 2
    assert '--scheduler needs --engine dask' in capsys.readouterr().err
