"""Closed loop as node processes under CPU load: how many control periods go unanswered.

Usage (from the repository root; DDS only in the loopback-only namespace)::

    scripts/netns-run .venv/bin/python bench/closed_loop_load.py                 # 0 and 4 hogs, both modes
    scripts/netns-run .venv/bin/python bench/closed_loop_load.py --hogs 4 --duration 10

For each case it starts ``--hogs`` busy-looping processes (the load; 2 cores here, so
4 hogs give a load average near 6 with the graph), runs ``modular-vtol run`` with
``--record``, and reads the bag. The sim publishes ``odom`` once per control period
(``publish_rate``); the controller answers each with a ``wrench_setpoint`` stamped with
that odometry's time, the allocator each setpoint with ``module_commands``. A period is
*missed* when no ``wrench_setpoint`` carries its odometry stamp (the controller never
saw it or answered after the next one). Also printed: the allocator's watchdog timeouts
(``no valid setpoint for setpoint_timeout``: the hover hold a user sees as a thrust
glitch) and the final position error. Non-lockstep runs the sim on the wall clock
whatever the other processes do; lockstep waits for each command.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

REPO = Path(__file__).resolve().parents[1]
CLI = REPO / '.venv' / 'bin' / 'modular-vtol'
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _hog() -> None:
    while True:
        pass


def _stamp(msg) -> int:  # noqa: ANN001
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def read_bag(bag: Path) -> dict[str, float]:
    """Periods, missed periods and the allocator's watchdog timeouts of one recorded run."""
    odom: set[int] = set()
    answered: set[int] = set()
    timeouts = 0
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        for connection, _, raw in reader.messages():
            topic = connection.topic.rsplit('/', 1)[-1]
            if topic not in ('odom', 'wrench_setpoint', 'diagnostics'):
                continue
            msg = reader.deserialize(raw, connection.msgtype)
            if topic == 'odom':
                odom.add(_stamp(msg))
            elif topic == 'wrench_setpoint':
                answered.add(_stamp(msg))
            else:
                for status in msg.status:
                    if status.name.startswith('allocator_node'):
                        for kv in status.values:
                            if kv.key == 'watchdog_timeouts':
                                timeouts = max(timeouts, int(kv.value))
    periods = len(odom)
    missed = len(odom - answered)
    return {'periods': periods, 'missed': missed, 'missed_fraction': missed / max(periods, 1), 'timeouts': timeouts}


def run_case(hogs: int, lockstep: bool, duration: float, vehicle: str) -> dict[str, float]:
    workers = [multiprocessing.Process(target=_hog, daemon=True) for _ in range(hogs)]
    for worker in workers:
        worker.start()
    try:
        with tempfile.TemporaryDirectory(prefix='closed-loop-load-') as folder:
            bag = Path(folder) / 'bag'
            command = [str(CLI), 'run', vehicle, '--duration', str(duration), '--record', str(bag), '--json']
            if lockstep:
                command.append('--lockstep')
            done = subprocess.run(command, capture_output=True, text=True, timeout=600, cwd=REPO)
            if done.returncode != 0:
                raise SystemExit(f'run failed ({done.returncode}): {done.stderr[-2000:]}')
            summary = json.loads(done.stdout[done.stdout.rindex('\n{') + 1 :] if '\n{' in done.stdout else done.stdout)
            figures = read_bag(bag)
            figures['final_error_m'] = float(summary.get('final_position_error', float('nan')))
            figures['load'] = os.getloadavg()[0]
            return figures
    finally:
        for worker in workers:
            worker.terminate()
            worker.join()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--hogs', type=int, nargs='+', default=[0, 4], help='busy processes beside the graph')
    parser.add_argument('--duration', type=float, default=10.0, help='simulated seconds per run')
    parser.add_argument('--vehicle', default='config/vehicles/planar3.yaml')
    args = parser.parse_args()
    if os.environ.get('MODULAR_VTOL_NETNS') != '1':
        raise SystemExit('closed_loop_load: run through scripts/netns-run (loopback-only namespace)')
    print(f'{os.cpu_count()} CPUs; {args.duration:g} s simulated per run; vehicle {args.vehicle}')
    print(f"{'hogs':>4} {'mode':<13} {'periods':>8} {'missed':>7} {'missed %':>9} {'timeouts':>9} {'load':>5}")
    for hogs in args.hogs:
        for lockstep in (False, True):
            r = run_case(hogs, lockstep, args.duration, args.vehicle)
            mode = 'lockstep' if lockstep else 'wall clock'
            print(
                f"{hogs:>4} {mode:<13} {r['periods']:>8} {r['missed']:>7} {100 * r['missed_fraction']:>8.2f}% "
                f"{r['timeouts']:>9} {r['load']:>5.1f}"
            )
            sys.stdout.flush()
    return 0


if __name__ == '__main__':
    sys.exit(main())
