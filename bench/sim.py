#!/usr/bin/env python3
"""Simulator benchmark: microseconds per step and real-time factor of eq. (9) at dt = 1 ms.

Ours, on planar3 (``modular_vtol_sim.plant.dynamics``):

* ``rigid body``: one RKMK4 step of eq. (9) with a given wrench, tumbling;
* ``plant, hover``: actuators + eq. (9) at the hover command (the wrench is cached);
* ``plant, lag + rate``: first-order thrust lag and vane rate limit active, a new
  command every 5 steps (the 200 Hz controller), so eq. (2) is re-evaluated each step;
* ``plant, gusts``: hover under the seeded gust model;
* ``closed loop``: ``run_closed_loop`` on lateral_step (controller and allocator at
  200 Hz, plant at 1 kHz): what ``modular-vtol simulate`` achieves.

Peer, in the same run: RotorPy's ``Multirotor.step`` (a quadrotor rigid body, scipy
``solve_ivp`` each step, aerodynamics off, motor-speed commands at hover), timed in its
own virtual environment (``$ROTORPY_VENV``, default /tmp/rotorpy-venv), made with
``python3 -m venv`` and ``pip install rotorpy`` on first run if it is missing, and
called through a subprocess so its dependencies never touch .venv.

Run: ``.venv/bin/python bench/sim.py [--steps 20000] [--no-rotorpy]``. Target:
at least 200x real time at dt = 1 ms, i.e. 5 us per step.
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
#: Steps are timed in chunks of this many; the best and the median chunk are reported
#: (the machine is shared: the best is what the code does on a free core, the median
#: what it did in this run).
CHUNK = 1000
#: RotorPy runs this many repeats of its (much slower) loop; the best is reported.
REPEATS = 3
#: RotorPy's virtual environment, made on first run.
ROTORPY_VENV = Path(os.environ.get('ROTORPY_VENV', '/tmp/rotorpy-venv'))
#: Seconds allowed for creating the venv and installing rotorpy.
INSTALL_TIMEOUT = 900

_ROTORPY_SCRIPT = textwrap.dedent(
    """
    import json, sys, time
    import numpy as np
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.vehicles.crazyflie_params import quad_params
    steps, dt, repeats = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
    hover_speed = float(np.sqrt(quad_params['mass'] * 9.81 / (quad_params['num_rotors'] * quad_params['k_eta'])))
    initial = {'x': np.zeros(3), 'v': np.zeros(3), 'q': np.array([0.0, 0.0, 0.0, 1.0]), 'w': np.zeros(3),
               'wind': np.zeros(3), 'rotor_speeds': np.full(4, hover_speed)}
    vehicle = Multirotor(quad_params, initial_state=initial, control_abstraction='cmd_motor_speeds', aero=False)
    control = {'cmd_motor_speeds': np.full(4, hover_speed)}
    best = float('inf')
    for _ in range(repeats):
        state = {k: np.array(v, dtype=float) for k, v in initial.items()}
        t0 = time.perf_counter()
        for _ in range(steps):
            state = vehicle.step(state, control, dt)
        best = min(best, (time.perf_counter() - t0) / steps)
    import rotorpy
    version = getattr(rotorpy, '__version__', None)
    if version is None:
        from importlib.metadata import version as v
        version = v('rotorpy')
    print(json.dumps({'seconds_per_step': best, 'version': version, 'drift': float(np.linalg.norm(state['x']))}))
    """
)


def per_step(make, steps: int) -> tuple[float, float]:
    """(best, median) seconds per step over chunks of :data:`CHUNK` of ``steps`` steps of ``make()``."""
    step = make()
    chunks = []
    for start in range(0, steps, CHUNK):
        t0 = time.perf_counter()
        for k in range(start, start + CHUNK):
            step(k)
        chunks.append((time.perf_counter() - t0) / CHUNK)
    return min(chunks), float(np.median(chunks))


def ours(steps: int) -> list[tuple[str, float, float]]:
    """(label, best, median seconds per step) of our dynamics on planar3."""
    vehicle = load_vehicle(ROOT / 'config' / 'vehicles' / 'planar3.yaml')
    rows = []

    def rigid_body():
        body = RigidBody(vehicle.total_mass, vehicle.inertia, vehicle.gravity,
                         RigidBodyState(angular_velocity=np.array([0.5, -0.3, 0.8])))  # fmt: skip
        wrench = (0.1, -0.2, -vehicle.total_mass * vehicle.gravity, 0.01, 0.0, -0.02)
        return lambda k: body.step(wrench, None, k * TIME_STEP, TIME_STEP)

    rows.append(('rigid body (RKMK4 step)', *per_step(rigid_body, steps)))

    def hover():
        plant = Plant(vehicle, TIME_STEP)
        return lambda k: plant.step()

    rows.append(('plant, hover', *per_step(hover, steps)))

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

    rows.append(('plant, lag + rate limit', *per_step(lagged, steps)))

    def gusts():
        gust = GustDisturbance(force_std=(0.3, 0.3, 0.15), torque_std=(0.02, 0.02, 0.01), seed=7)
        plant = Plant(vehicle, TIME_STEP, disturbances=DisturbanceSet([gust]))
        return lambda k: plant.step()

    rows.append(('plant, gusts', *per_step(gusts, steps)))

    scenario = load_scenario(ROOT / 'config' / 'scenarios' / 'lateral_step.yaml')
    result = run_closed_loop(vehicle, scenario)
    plant_steps = result.summary['duration'] / TIME_STEP
    whole = result.summary['wall_time'] / plant_steps  # one run: no chunks
    rows.append(('closed loop (simulate, lateral_step)', whole, whole))
    return rows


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


def rotorpy(steps: int) -> tuple[float | None, str]:
    """RotorPy's seconds per step, or None and why not."""
    python, why = ensure_rotorpy()
    if python is None:
        return None, why
    done = subprocess.run(
        [str(python), '-c', _ROTORPY_SCRIPT, str(steps), str(TIME_STEP), str(REPEATS)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    if done.returncode != 0:
        return None, 'RotorPy run failed: ' + (done.stderr.strip().splitlines() or ['?'])[-1]
    data = json.loads(done.stdout.strip().splitlines()[-1])
    return float(data['seconds_per_step']), f"rotorpy {data['version']}, hover drift {data['drift']:.1e} m"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--steps', type=int, default=20000, help='steps per timing (default 20000 = 20 s simulated)')
    parser.add_argument('--no-rotorpy', action='store_true', help='skip the RotorPy peer')
    args = parser.parse_args()
    print(f'Python {platform.python_version()}, numpy {np.__version__}, dt = {TIME_STEP * 1e3:g} ms, '
          f'{args.steps} steps in chunks of {CHUNK}: best and median chunk')  # fmt: skip
    rows = ours(args.steps)
    peer, note = (None, 'skipped (--no-rotorpy)') if args.no_rotorpy else rotorpy(min(args.steps, 5000))
    width = max(len(label) for label, _, _ in rows) + 2
    print(f"{'':<{width}}{'us/step':>9}{'(median)':>10}{'x real time':>13}{'(median)':>10}{'vs RotorPy':>12}")
    for label, best, median in rows:
        ratio = f'{peer / median:>11.0f}x' if peer else f"{'-':>12}"
        print(f'{label:<{width}}{best * 1e6:>9.2f}{median * 1e6:>10.2f}{TIME_STEP / best:>12.0f}x'
              f'{TIME_STEP / median:>9.0f}x{ratio}')  # fmt: skip
    if peer:
        print(f"{'RotorPy Multirotor.step':<{width}}{peer * 1e6:>9.1f}{'':>10}{TIME_STEP / peer:>12.2f}x{'':>10}"
              f"{'1x':>12}   ({note}, best of {REPEATS})")  # fmt: skip
    else:
        print(f'RotorPy: not measured: {note}')
    target = 200.0
    best_rtf, median_rtf = TIME_STEP / rows[1][1], TIME_STEP / rows[1][2]
    print(f'target >= {target:.0f}x real time (5 us/step), plant at hover: best {best_rtf:.0f}x, median '
          f'{median_rtf:.0f}x -> ' + ('met' if best_rtf >= target else 'NOT met'))  # fmt: skip
    print('("vs RotorPy" = RotorPy us/step / our median us/step)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
