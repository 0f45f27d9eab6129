#!/usr/bin/env python3
"""Simulator benchmark: microseconds per step and real-time factor of eq. (9) at dt = 1 ms.

Ours, on planar3 (``modular_vtol_sim.plant.dynamics``), one ``step()`` call per step:

* ``rigid body``: one RKMK4 step of eq. (9) with a given wrench, tumbling;
* ``plant, hover``: actuators + eq. (9) at the hover command (the wrench is cached);
* ``plant, lag + rate``: first-order thrust lag and vane rate limit active, a new
  command every 5 steps (the 200 Hz controller), so eq. (2) is re-evaluated each step;
* ``plant, gusts``: hover under the seeded gust model (288 sinusoids at two new stage
  times per step, carried forward by rotation);
* ``closed loop``: ``run_closed_loop`` on lateral_step (controller and allocator at
  200 Hz, plant at 1 kHz, 12 s): what ``modular-vtol simulate`` achieves. ``loop`` is
  the simulation loop (the run's ``wall_time``), ``whole call`` adds the set-up and the
  summary metrics.

Each plant row times every step on its own (``time.perf_counter_ns`` around the call,
minus the timer's own median cost) and gives the median, the 99th percentile and the
largest; the closed loop repeats the run and gives the median and the fastest run.

Peer, in the same run: RotorPy's ``Multirotor.step`` (a quadrotor rigid body, scipy
``solve_ivp`` each step, aerodynamics off, motor-speed commands at hover), timed the same
way in its own virtual environment (``$ROTORPY_VENV``, default /tmp/rotorpy-venv), made with
``python3 -m venv`` and ``pip install rotorpy`` on first run if it is missing, and
called through a subprocess so its dependencies never touch .venv.

With ``--batched``, also the batched closed loop (:mod:`modular_vtol_sim.loop.batched`)
on the sweep's gust runs of gusts.yaml without failures, B = 1, 64, 256, 1024, 5 s each,
the second call per size (the first also pays for memory the process has not used yet):
microseconds per vehicle-step and the aggregate real-time factor on one core
(bench/sweep.py shows both and the spread of repeated calls).

Run: ``.venv/bin/python bench/sim.py [--steps 20000] [--runs 5] [--no-rotorpy] [--batched]``.
Targets: the plant with its actuator model (``plant, lag + rate``) and the closed loop
at least 200x real time at dt = 1 ms, i.e. at most 5 us per step, median.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from modular_vtol_model import load_vehicle
from modular_vtol_sim.loop.closed_loop import run_closed_loop
from modular_vtol_sim.plant.actuators import ActuatorOptions
from modular_vtol_sim.plant.disturbances import DisturbanceSet, GustDisturbance
from modular_vtol_sim.plant.dynamics import Plant, RigidBody, RigidBodyState
from modular_vtol_sim.plant.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
#: The plant step the targets are stated for (s).
TIME_STEP = 1e-3
#: Real-time factor both targets ask for (at most 5 us per step at dt = 1 ms).
TARGET = 200.0
#: Steps run untimed before a plant row is timed (caches, branch predictors).
WARM_UP = 500
#: RotorPy's steps (it is ~1000 times slower than our plant).
ROTORPY_STEPS = 3000
#: RotorPy's virtual environment, made on first run.
ROTORPY_VENV = Path(os.environ.get('ROTORPY_VENV', '/tmp/rotorpy-venv'))
#: Seconds allowed for creating the venv and installing rotorpy.
INSTALL_TIMEOUT = 900

#: Times each step as our rows do (the timer's own cost subtracted) and prints
#: ``[median, p99, max]`` seconds per step as JSON.
_ROTORPY_SCRIPT = textwrap.dedent(
    """
    import json, sys, time
    import numpy as np
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.vehicles.crazyflie_params import quad_params
    steps, dt = int(sys.argv[1]), float(sys.argv[2])
    hover_speed = float(np.sqrt(quad_params['mass'] * 9.81 / (quad_params['num_rotors'] * quad_params['k_eta'])))
    initial = {'x': np.zeros(3), 'v': np.zeros(3), 'q': np.array([0.0, 0.0, 0.0, 1.0]), 'w': np.zeros(3),
               'wind': np.zeros(3), 'rotor_speeds': np.full(4, hover_speed)}
    vehicle = Multirotor(quad_params, initial_state=initial, control_abstraction='cmd_motor_speeds', aero=False)
    control = {'cmd_motor_speeds': np.full(4, hover_speed)}
    clock = time.perf_counter_ns
    timer = float(np.median([-(clock() - clock()) for _ in range(1000)]))
    state = {k: np.array(v, dtype=float) for k, v in initial.items()}
    samples = np.empty(steps)
    for k in range(steps):
        t0 = clock()
        state = vehicle.step(state, control, dt)
        samples[k] = clock() - t0
    samples = (samples - timer) * 1e-9
    import rotorpy
    version = getattr(rotorpy, '__version__', None)
    if version is None:
        from importlib.metadata import version as v
        version = v('rotorpy')
    print(json.dumps({'per_step': [float(np.median(samples)), float(np.percentile(samples, 99)),
                                   float(samples.max())],
                      'version': version, 'drift': float(np.linalg.norm(state['x']))}))
    """
)


def timer_cost() -> float:
    """Median ns of one ``perf_counter_ns`` pair with nothing between."""
    clock = time.perf_counter_ns
    return float(np.median([-(clock() - clock()) for _ in range(1000)]))


def per_step(make: Callable[[], Callable[[int], object]], steps: int, timer: float) -> tuple[float, float, float]:
    """(median, p99, max) seconds of one step of ``make()`` over ``steps`` individually timed steps."""
    step = make()
    for k in range(WARM_UP):
        step(k)
    clock = time.perf_counter_ns
    samples = np.empty(steps)
    for k in range(steps):
        t0 = clock()
        step(WARM_UP + k)
        samples[k] = clock() - t0
    samples = (samples - timer) * 1e-9
    return float(np.median(samples)), float(np.percentile(samples, 99)), float(samples.max())


def plant_rows(steps: int) -> list[tuple[str, tuple[float, float, float]]]:
    """(label, (median, p99, max) seconds per step) of our dynamics on planar3."""
    vehicle = load_vehicle(ROOT / 'config' / 'vehicles' / 'planar3.yaml')
    timer = timer_cost()
    rows = []

    def rigid_body():
        body = RigidBody(vehicle.total_mass, vehicle.inertia, vehicle.gravity,
                         RigidBodyState(angular_velocity=np.array([0.5, -0.3, 0.8])))  # fmt: skip
        wrench = (0.1, -0.2, -vehicle.total_mass * vehicle.gravity, 0.01, 0.0, -0.02)
        return lambda k: body.step(wrench, None, k * TIME_STEP, TIME_STEP)

    rows.append(('rigid body (RKMK4 step)', per_step(rigid_body, steps, timer)))

    def hover():
        plant = Plant(vehicle, TIME_STEP)
        return lambda k: plant.step()

    rows.append(('plant, hover', per_step(hover, steps, timer)))

    def lagged():
        plant = Plant(vehicle, TIME_STEP, actuators=ActuatorOptions(thrust_time_constant=0.02, vane_rate_limit=10.0))
        rng = np.random.default_rng(1)
        commands = [
            np.column_stack([vehicle.hover_thrust + rng.uniform(-1, 1, 3), rng.uniform(-0.3, 0.3, (3, 3))])
            for _ in range(64)
        ]

        def step(k):
            if k % 5 == 0:
                plant.set_commands(commands[(k // 5) % 64])
            plant.step()

        return step

    rows.append(('plant, lag + rate limit', per_step(lagged, steps, timer)))

    def gusts():
        gust = GustDisturbance(force_std=(0.3, 0.3, 0.15), torque_std=(0.02, 0.02, 0.01), seed=7)
        plant = Plant(vehicle, TIME_STEP, disturbances=DisturbanceSet([gust]))
        return lambda k: plant.step()

    rows.append(('plant, gusts', per_step(gusts, steps, timer)))
    return rows


def closed_loop_rows(runs: int) -> list[tuple[str, tuple[float, float]]]:
    """(label, (median, fastest) seconds per plant step) of ``runs`` runs of lateral_step."""
    vehicle = load_vehicle(ROOT / 'config' / 'vehicles' / 'planar3.yaml')
    scenario = load_scenario(ROOT / 'config' / 'scenarios' / 'lateral_step.yaml')
    run_closed_loop(vehicle, scenario, duration=0.1)  # warm-up
    loop, whole = [], []
    for _ in range(runs):
        t0 = time.perf_counter()
        summary = run_closed_loop(vehicle, scenario).summary
        elapsed = time.perf_counter() - t0
        plant_steps = summary['duration'] / TIME_STEP
        loop.append(summary['wall_time'] / plant_steps)
        whole.append(elapsed / plant_steps)
    return [
        ('closed loop (lateral_step): loop', (float(np.median(loop)), min(loop))),
        ('closed loop (lateral_step): whole call', (float(np.median(whole)), min(whole))),
    ]


def ensure_rotorpy() -> tuple[Path | None, str]:
    """The venv's python with rotorpy importable, or None and why not."""
    python = ROTORPY_VENV / 'bin' / 'python'
    check = [str(python), '-c', 'import rotorpy.vehicles.multirotor']
    if python.exists() and subprocess.run(check, capture_output=True).returncode == 0:
        return python, ''
    print(f'(installing rotorpy into {ROTORPY_VENV} on first run ...)', file=sys.stderr)
    try:
        subprocess.run([sys.executable, '-m', 'venv', str(ROTORPY_VENV)], check=True, capture_output=True, timeout=120)
        done = subprocess.run([str(python), '-m', 'pip', 'install', '-q', 'rotorpy'], capture_output=True, text=True,
                              timeout=INSTALL_TIMEOUT)  # fmt: skip
    except (OSError, subprocess.SubprocessError) as exc:
        return None, f'cannot create the venv: {exc}'
    if done.returncode != 0:
        last = (done.stderr or done.stdout).strip().splitlines()[-1:] or ['pip failed']
        return None, f'pip install rotorpy failed: {last[0]}'
    if subprocess.run(check, capture_output=True).returncode != 0:
        return None, 'rotorpy installed but does not import'
    return python, ''


def rotorpy(steps: int) -> tuple[tuple[float, float, float] | None, str]:
    """RotorPy's (median, p99, max) seconds per step, or None and why not."""
    python, why = ensure_rotorpy()
    if python is None:
        return None, why
    done = subprocess.run(
        [str(python), '-c', _ROTORPY_SCRIPT, str(steps), str(TIME_STEP)], capture_output=True, text=True, timeout=600
    )
    if done.returncode != 0:
        return None, 'RotorPy run failed: ' + (done.stderr.strip().splitlines() or ['?'])[-1]
    data = json.loads(done.stdout.strip().splitlines()[-1])
    median, p99, largest = data['per_step']
    return (float(median), float(p99), float(largest)), f"rotorpy {data['version']}, hover drift {data['drift']:.1e} m"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=int, default=20000, help='timed steps per plant row (default 20000)')
    parser.add_argument('--runs', type=int, default=5, help='closed-loop runs of 12 s simulated (default 5)')
    parser.add_argument('--no-rotorpy', action='store_true', help='skip the RotorPy peer')
    parser.add_argument('--batched', action='store_true', help='also time the batched loop at B = 1 .. 1024')
    args = parser.parse_args()
    print(f'Python {platform.python_version()}, numpy {np.__version__}, dt = {TIME_STEP * 1e3:g} ms; plant rows: '
          f'{args.steps} steps timed one by one; closed loop: {args.runs} runs')  # fmt: skip
    plant = plant_rows(args.steps)
    loop = closed_loop_rows(args.runs)
    peer, note = (None, 'skipped (--no-rotorpy)') if args.no_rotorpy else rotorpy(ROTORPY_STEPS)
    width = max(len(label) for label, _ in plant + loop) + 2
    head = ('us/step', 'p99', 'max', 'x real time', 'vs RotorPy')
    print(f"{'':<{width}}{head[0]:>9}{head[1]:>9}{head[2]:>9}{head[3]:>13}{head[4]:>12}")

    def ratio(median: float) -> str:
        return f'{peer[0] / median:>11.0f}x' if peer else f"{'-':>12}"

    for label, (median, p99, largest) in plant:
        print(f'{label:<{width}}{median * 1e6:>9.2f}{p99 * 1e6:>9.2f}{largest * 1e6:>9.1f}'
              f'{TIME_STEP / median:>12.0f}x{ratio(median)}')  # fmt: skip
    for label, (median, fastest) in loop:
        print(f"{label:<{width}}{median * 1e6:>9.2f}{'':>9}{'':>9}{TIME_STEP / median:>12.0f}x{ratio(median)}"
              f'   (fastest run {fastest * 1e6:.2f} us/step, {TIME_STEP / fastest:.0f}x)')  # fmt: skip
    if peer:
        median, p99, largest = peer
        print(f"{'RotorPy Multirotor.step':<{width}}{median * 1e6:>9.0f}{p99 * 1e6:>9.0f}{largest * 1e6:>9.0f}"
              f"{TIME_STEP / median:>12.2f}x{'1x':>12}   ({note}, {ROTORPY_STEPS} steps)")  # fmt: skip
    else:
        print(f'RotorPy: not measured: {note}')
    print('(us/step, x real time: medians; p99 and max per step; "vs RotorPy" = RotorPy median / ours)')
    for label, median in (('plant, lag + rate limit', plant[2][1][0]), ('closed loop, loop', loop[0][1][0])):
        factor = TIME_STEP / median
        verdict = 'met' if factor >= TARGET else 'NOT met'
        print(f'target >= {TARGET:.0f}x real time (5 us/step), {label}: median {factor:.0f}x -> {verdict}')
    if args.batched:
        from modular_vtol_sim.loop.sweep import batched_throughput, throughput_table

        vehicle = load_vehicle(ROOT / 'config' / 'vehicles' / 'planar3.yaml')
        scenario = load_scenario(ROOT / 'config' / 'scenarios' / 'gusts.yaml')
        batched_throughput(vehicle, scenario)  # each size's first call: memory this process has not used yet
        print('batched closed loop, gust runs of gusts.yaml without failures, 5 s each, second call per size:')
        print(throughput_table(batched_throughput(vehicle, scenario)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
