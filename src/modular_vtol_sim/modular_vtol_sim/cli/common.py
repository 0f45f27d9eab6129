"""Helpers shared by the subcommands: vehicle arguments and output."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from modular_vtol_model.errors import CommandError
from modular_vtol_model.model.config import load_vehicle
from modular_vtol_model.model.vehicle import Payload, Vehicle

#: The sim's pace (x the wall clock) in a lockstep graph with the estimators, unless
#: ``--real-time-factor`` is given. The payload estimator and the failure detector take
#: odometry beside the lockstep handshake (the sim waits for the allocator only), so a
#: sim that runs as fast as the controller and allocator answer can leave them behind in
#: simulated time, most when the allocator saturates after a fault and takes more CPU:
#: on 2 cores, with the controller on the EventsExecutor and the loop at 0.7-0.95 of the
#: wall clock, a stopped fan of ring8 carrying 0.5 kg reached the allocator 120-160 ms
#: late in simulated time in 2 of 4 runs at 1 (the vehicle was lost), in 1 of 5 at 0.5;
#: with the single-threaded controller (the default) at 0.5, 5-10 ms late in each of 4.
ESTIMATORS_LOCKSTEP_REAL_TIME_FACTOR = 0.5


def add_real_time_factor_argument(parser: argparse.ArgumentParser) -> None:
    """``--real-time-factor R`` of the commands that fly the node graph (resolved by
    :func:`real_time_factor`)."""
    parser.add_argument(
        '--real-time-factor',
        type=float,
        default=None,
        metavar='R',
        help=(
            f'1 = wall clock (default; {ESTIMATORS_LOCKSTEP_REAL_TIME_FACTOR:g} in lockstep with the estimators), '
            '0 = as fast as possible'
        ),
    )


def real_time_factor(requested: float | None, lockstep: bool, estimators: bool) -> float:
    """The sim's real-time factor: ``requested`` if given (>= 0), else 1, or
    :data:`ESTIMATORS_LOCKSTEP_REAL_TIME_FACTOR` for a lockstep graph with the estimators.

    Raises:
        CommandError: a negative factor.
    """
    if requested is None:
        return ESTIMATORS_LOCKSTEP_REAL_TIME_FACTOR if lockstep and estimators else 1.0
    if not requested >= 0:
        raise CommandError('--real-time-factor must be >= 0')
    return float(requested)


def add_payload_arguments(parser: argparse.ArgumentParser) -> None:
    """``--payload-mass KG --payload-position X Y Z`` (structure frame FRD, m)."""
    parser.add_argument('--payload-mass', type=float, metavar='KG', help='payload mass, replacing any in the file')
    parser.add_argument(
        '--payload-position',
        type=float,
        nargs=3,
        metavar=('X', 'Y', 'Z'),
        help='payload position, structure frame FRD (m); default the structure origin',
    )


def vehicle_from_args(config: str, args: argparse.Namespace) -> Vehicle:
    """Load ``config`` and apply the payload arguments, if given."""
    vehicle = load_vehicle(config)
    mass = getattr(args, 'payload_mass', None)
    position = getattr(args, 'payload_position', None)
    if mass is None and position is None:
        return vehicle
    if mass is None:
        raise CommandError('--payload-position needs --payload-mass')
    if not np.isfinite(mass) or mass <= 0:
        raise CommandError(f'--payload-mass must be > 0, got {mass:g}')
    pos = np.zeros(3) if position is None else np.asarray(position, dtype=float)
    if not np.all(np.isfinite(pos)):
        raise CommandError('--payload-position must be finite')
    return vehicle.with_payload(Payload(mass=mass, position=pos))


def print_json(data: Any, *, finite: bool = False) -> None:
    """One JSON object on stdout. With ``finite`` it is strict JSON: a NaN or infinity
    raises ``ValueError`` instead of printing ``NaN`` (for reports whose every number is
    finite by construction, where a non-finite one is a bug to see, not to print)."""
    json.dump(data, sys.stdout, indent=2, sort_keys=False, default=_jsonable, allow_nan=not finite)
    sys.stdout.write('\n')


def null_for_non_finite(data: Any) -> Any:
    """``data`` with every NaN or infinite float (also inside lists, tuples and dicts)
    replaced by None, so that it prints as strict JSON (``null``): for reports where a
    metric may have no value, e.g. a settling error of a run too short to settle."""
    if isinstance(data, float | np.floating):
        return float(data) if math.isfinite(data) else None
    if isinstance(data, np.ndarray):
        return null_for_non_finite(data.tolist())
    if isinstance(data, dict):
        return {key: null_for_non_finite(value) for key, value in data.items()}
    if isinstance(data, list | tuple):
        return [null_for_non_finite(value) for value in data]
    return data


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f'not JSON serialisable: {type(value).__name__}')
