#!/usr/bin/env python3
"""Payload estimation and actuator-fault detection in closed-loop hover: convergence, detection, false alarms, cost.

The flights of test/estimation/hover_loop.py (PoseController and Allocator at 200 Hz,
the plant at 1 kHz, the actuators of config/scenarios/gusts.yaml: 20 ms thrust lag,
10 rad/s vanes):

* ``pick-up``: planar3 hovers, picks up a payload at t = 1 s (the plant continues with
  the loaded vehicle), 5 s in all; the estimator (nominal vehicle) runs from t = 0 on
  odometry and the allocator's achieved wrench. "knows mass": from the pick-up the
  controller and allocator carry the payload's mass at the nominal centre of mass
  (planar3's nominal thrust box cannot lift 0.5 kg); "nominal": they never learn of it.
  Reported: the convergence time (start of the last unbroken run of the converged
  flag, from the pick-up), the largest mass error (%) and lateral offset error (cm) from
  then on, and the final height estimate (the prior's 0 in hover). Calm, and with the
  gust scenario's gusts (its seed and others).
* ``faults``: inputs held from t = 2 s in gusty hover. Reported: alarm and declaration
  times after the fault, what was declared, and the position error 2 s after the fault
  with the declared fault given to the allocator. ring8: a ring of 8 prototype modules
  with T_bar = 6 N (survives any single stopped fan); planar3: stuck vanes.
* ``faults, timed as in a graph``: the flight of the graph's reconfiguration scenario
  (ring8 carrying 0.5 kg 5 cm forward, gusty hover, a fan stops at t = 1 s) with the
  plant running each command 1-3 ticks late (seeded), the formation update reaching the
  detector 2 ticks and the allocator 8 ticks (40 ms) after the declaration, and the
  detector re-armed on it (hover_loop.fly_fault_as_in_a_graph), with the settings of
  config/params/failure_detector.yaml and, for comparison, the same without the command
  timing (command_lag 0), without the actuators' dynamics, or without the guards on a
  further fault once one is held (held_isolation_margin and held_confirmation_time
  those of a first fault). Reported: every fault
  declared, the declaration time after the fault, the largest significance of the
  re-armed detector (sigma) and the position error 3 s after the fault.
* ``false alarms``: fault-free gusty hover, ``--duration`` s per seed: alarms raised and
  the largest hypothesis significance against the CUSUM threshold (sigma).
* ``cost``: microseconds per ``update`` of each core (median, 99th percentile), timed
  one by one in 10 s of gusty hover.

Run: ``.venv/bin/python bench/estimation.py [--seeds 7,1,2] [--duration 60]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test' / 'estimation'))
from hover_loop import (  # noqa: E402
    GUST,
    GUST_NOISE,
    GUSTS,
    LOADED_RING8,
    PLANAR3,
    RING8,
    SETPOINT,
    HoverLoop,
    Tick,
    convergence_time,
    fly_fault,
    fly_fault_as_in_a_graph,
    fly_pick_up,
    graph_options,
    gusts,
    gusty_hover,
)

from modular_vtol_allocator.estimation.failure_detection import FaultDetector, FaultDetectorOptions  # noqa: E402
from modular_vtol_allocator.estimation.payload import PayloadEstimator  # noqa: E402
from modular_vtol_model.model.vehicle import Vehicle  # noqa: E402

PICK_UP_TIME = 1.0
FAULT_TIME = 2.0


def machine() -> str:
    model = platform.processor() or 'unknown CPU'
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as cpuinfo:
            names = [line.split(':', 1)[1].strip() for line in cpuinfo if line.startswith('model name')]
        if names:
            model = names[0]
    except OSError:
        pass
    load = ' '.join(f'{x:.2f}' for x in os.getloadavg())
    return f'{model}, {os.cpu_count()} cores, Python {platform.python_version()}; load average {load}'


def pick_up_row(label: str, mass: float, offset: list[float], knows_mass: bool, seed: int | None) -> None:
    disturbances = None if seed is None else gusts(seed)
    estimates, loop = fly_pick_up(mass, np.array(offset), knows_mass, PICK_UP_TIME, disturbances=disturbances)
    converged = convergence_time(estimates, PICK_UP_TIME)
    start = PICK_UP_TIME + (converged if math.isfinite(converged) else 2.0)
    settled = [e for e in estimates if e.time >= start]
    mass_error = max(abs(e.mass - mass) for e in settled) / mass * 100
    lateral_error = max(float(np.linalg.norm(e.offset[:2] - offset[:2])) for e in settled) * 100
    final = estimates[-1]
    shown = f'{converged:.3f}' if math.isfinite(converged) else ('never' if converged > 0 else 'no drop')
    since = 'conv.' if math.isfinite(converged) else '+2 s'
    print(
        f'  {label:<44} {shown:>7} {mass_error:>9.2f} {lateral_error:>9.2f} {since:>6} {final.offset[2] * 100:>7.2f}'
        f' {final.mass:>7.4f} {loop.position_error():>6.3f}'
    )


def fault_row(label: str, vehicle: Vehicle, fixed: dict[int, float], seed: int) -> None:
    try:
        run = fly_fault(vehicle, fixed, after=2.0, reconfigure=True, fault_time=FAULT_TIME, disturbances=gusts(seed))
    except AssertionError as failed:
        print(f'  {label:<34} {seed:>4}  {failed}')
        return
    alarm = run.detector.alarm_time
    alarm_after = f'{alarm - FAULT_TIME:.3f}' if alarm is not None else '-'
    declared = f'{run.faults[0].time - FAULT_TIME:.3f}' if run.faults else '-'
    what = run.faults[-1].label if run.faults else ('alarm, not isolated' if alarm is not None else 'not detected')
    print(f'  {label:<34} {seed:>4} {alarm_after:>7} {declared:>8}  {what:<36} {run.loop.position_error():>6.3f}')


def graph_fault_row(label: str, module: int, options: FaultDetectorOptions, seed: int) -> None:
    run = fly_fault_as_in_a_graph(LOADED_RING8, {4 * module + j: 0.0 for j in range(4)}, options, seed)
    declared = '; '.join(f'{f.label} at +{f.time - run.fault_time:.3f} s' for f in run.declared) or 'none'
    peak = f'{run.peak_after:.1f}' if run.declared else '-'
    print(f'  {label:<30} {seed:>4}  {declared:<70} {peak:>6} {run.loop.position_error():>6.3f}')


def cost_rows(vehicle: Vehicle) -> None:
    """Time each update of both cores in 10 s of gusty hover of ``vehicle``."""
    loop = HoverLoop(vehicle, vehicle, SETPOINT, actuators=GUSTS.actuators, disturbances=gusts())
    estimator, detector = PayloadEstimator(vehicle), FaultDetector(vehicle, GUST_NOISE)
    payload_ns: list[int] = []
    detector_ns: list[int] = []

    def observe(tick: Tick) -> None:
        t0 = time.perf_counter_ns()
        estimator.update(tick.time, tick.odometry, tick.achieved_wrench)
        t1 = time.perf_counter_ns()
        detector.update(tick.time, tick.odometry, tick.commands)
        t2 = time.perf_counter_ns()
        payload_ns.append(t1 - t0)
        detector_ns.append(t2 - t1)

    loop.run(10.0, observe)
    for name, samples in (('PayloadEstimator.update', payload_ns), ('FaultDetector.update', detector_ns)):
        us = np.array(samples[1:]) / 1e3
        print(f'  {vehicle.name:<8} {name:<26} {np.median(us):>8.1f} {np.percentile(us, 99):>8.1f}')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', default=f'{GUST.seed},1,2', help='gust seeds (default 7, the scenario seed, 1, 2)')
    parser.add_argument('--duration', type=float, default=60.0, help='fault-free gusty hover per seed (s, default 60)')
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(',')]
    print(f'machine: {machine()}')
    print(f'gusts: {GUSTS.source} (force std {GUST.force_std} N, torque std {GUST.torque_std} N m, seeds {seeds})')

    print('\npick-up (planar3, at t = 1 s):')
    head = ('conv. s', 'mass %', 'lat. cm', 'from', 'z cm', 'm kg', 'perr m')
    print(f'  {"case":<44} {head[0]:>7} {head[1]:>9} {head[2]:>9} {head[3]:>6} {head[4]:>7} {head[5]:>7} {head[6]:>6}')
    pick_up_row('0.5 kg at x +5 cm, knows mass, calm', 0.5, [0.05, 0.0, 0.0], True, None)
    pick_up_row('0.5 kg at y -5 cm, knows mass, calm', 0.5, [0.0, -0.05, 0.0], True, None)
    pick_up_row('0.5 kg at x +5 cm z +10 cm, knows mass, calm', 0.5, [0.05, 0.0, 0.10], True, None)
    pick_up_row('0.2 kg at y +5 cm, nominal, calm', 0.2, [0.0, 0.05, 0.0], False, None)
    for seed in seeds:
        pick_up_row(f'0.5 kg at x +5 cm, knows mass, gusts seed {seed}', 0.5, [0.05, 0.0, 0.0], True, seed)

    print('\nfaults (at t = 2 s, gusty hover; perr: 2 s after, the declared fault given to the allocator):')
    print(f'  {"case":<34} {"seed":>4} {"alarm s":>7} {"isol. s":>8}  {"declared":<36} {"perr m":>6}')
    for seed in seeds:
        for module in range(RING8.n_modules):
            fault_row(f'ring8 module {module} fan stopped', RING8, {4 * module + j: 0.0 for j in range(4)}, seed)
    for seed in seeds:
        for actuator, name in ((1, 'vane_x'), (2, 'vane_y'), (3, 'vane_z')):
            for value in (0.2, -0.1):
                fault_row(f'planar3 module 1 {name} at {value:+.1f} rad', PLANAR3, {4 + actuator: value}, seed)

    print('\nfaults timed as in a graph (ring8 + 0.5 kg, fan stopped at t = 1 s, commands 1-3 ticks late):')
    print(f'  {"detector":<30} {"seed":>4}  {"declared":<70} {"peak":>6} {"perr m":>6}')
    shipped = graph_options()
    variants = {
        'params file': shipped,
        'params file, command_lag 0': dataclasses.replace(shipped, command_lag=0),
        'params file, ideal actuators': dataclasses.replace(
            shipped, thrust_time_constant=0.0, vane_rate_limit=math.inf
        ),
        'no held guards': dataclasses.replace(shipped, held_isolation_margin=4.0, held_confirmation_time=0.0),
        'no held guards, command_lag 0': dataclasses.replace(
            shipped, held_isolation_margin=4.0, held_confirmation_time=0.0, command_lag=0
        ),
    }
    for label, options in variants.items():
        for seed in seeds:
            graph_fault_row(label, 4, options, seed)

    threshold = GUST_NOISE.threshold
    print(f'\nfalse alarms ({args.duration:g} s of fault-free gusty hover per seed; threshold {threshold:g} sigma):')
    for vehicle in (PLANAR3, RING8):
        for seed in seeds:
            detector, peak = gusty_hover(vehicle, args.duration, seed)
            alarms = int(detector.alarm)
            print(f'  {vehicle.name:<8} seed {seed:>3}: alarms {alarms}, peak significance {peak:.2f} sigma')

    print('\ncost per update (us, median and p99):')
    for vehicle in (PLANAR3, RING8):
        cost_rows(vehicle)
    return 0


if __name__ == '__main__':
    sys.exit(main())
