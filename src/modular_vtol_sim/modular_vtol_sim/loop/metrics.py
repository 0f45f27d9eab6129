"""Flight metrics: the one definition of each figure a flight is judged by.

The headless loop (:mod:`modular_vtol_sim.loop.closed_loop`), the per-phase figures of a
recorded flight (:mod:`modular_vtol_sim.loop.flight_phases`) and the graph runner's
``odom`` monitor (:mod:`modular_vtol_sim.ros.runner`) all report these. Pure numpy on
arrays with any leading (sample) dimensions; SI units, angles in degrees.

>>> import numpy as np
>>> float(position_error([3.0, 4.0, -1.0], [0.0, 0.0, -1.0]))
5.0
>>> tilt_deg(np.eye(3)).tolist(), saturated_fraction([True, False, False, False])
(0.0, 0.25)
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: The allocator's status of an allocation that did not meet the asked wrench: the value
#: of ``modular_vtol_allocator.allocation.allocator.AllocationStatus.SATURATED`` (a str
#: enum), as a plain str so that judging a flight does not import the allocator.
SATURATED_STATUS = 'saturated'

#: |achieved - requested| (N, N m) above which an allocation counts as saturated when
#: only the two wrenches are known (a bag): the allocator is exact to 1e-6 when the
#: wrench is attainable.
SATURATION_TOLERANCE = 1e-4


def position_error(position: ArrayLike, setpoint: ArrayLike) -> NDArray[np.float64]:
    """Distance from the setpoint, ``|p - p*|`` (m), over the last axis.

    Args:
        position: (..., 3) positions, world NED (m).
        setpoint: (3,) or (..., 3) setpoint position, world NED (m).

    Returns:
        (...) distances (m); NaN where the position is NaN.
    """
    offset = np.asarray(position, dtype=float) - np.asarray(setpoint, dtype=float)
    return np.asarray(np.linalg.norm(offset, axis=-1), dtype=float)


def tilt_deg(rotation: ArrayLike) -> NDArray[np.float64]:
    """Angle between the body z axis and the world z axis (deg), in [0, 180].

    Args:
        rotation: (..., 3, 3) attitudes, body FRD -> world NED. Body FLU -> world ENU
            gives the same angle (``R[2, 2]`` is unchanged by the two frame flips).

    Returns:
        (...) tilts (deg); 0 when level.
    """
    zz = np.asarray(rotation, dtype=float)[..., 2, 2]
    return np.asarray(np.degrees(np.arccos(np.clip(zz, -1.0, 1.0))), dtype=float)


def attitude_error_deg(rotation: ArrayLike, setpoint_rotation: ArrayLike) -> NDArray[np.float64]:
    """Angle of the rotation from the setpoint attitude to the attitude, ``R*^T R`` (deg).

    The controller's attitude error (:func:`~modular_vtol_allocator.control.controller.rotation_angle`:
    ``acos((trace(R*^T R) - 1) / 2)``, the trace summed in its order), on every sample at once.

    Args:
        rotation: (..., 3, 3) attitudes, body FRD -> world NED.
        setpoint_rotation: (3, 3) setpoint attitude R*, body FRD -> world NED.

    Returns:
        (...) angles in [0, 180] (deg); NaN where the attitude is not finite.
    """
    rotations = np.asarray(rotation, dtype=float)
    desired = np.asarray(setpoint_rotation, dtype=float).reshape(3, 3)
    trace = np.zeros(rotations.shape[:-2])
    with np.errstate(invalid='ignore'):  # 0 * inf in an attitude that is not finite: NaN below anyway
        for i in range(3):
            for k in range(3):
                trace += desired[k, i] * rotations[..., k, i]
    angle = np.degrees(np.arccos(np.clip(0.5 * (trace - 1.0), -1.0, 1.0)))
    return np.asarray(np.where(np.isfinite(rotations).all(axis=(-2, -1)), angle, math.nan), dtype=float)


def saturated_by_residual(
    achieved: ArrayLike, requested: ArrayLike, tolerance: float = SATURATION_TOLERANCE
) -> NDArray[np.bool_]:
    """Whether each allocation missed its request by more than ``tolerance`` in some component.

    Args:
        achieved: (..., 6) achieved wrenches ``[f (N); tau (N m)]``, body FRD.
        requested: (..., 6) requested wrenches, same frame and order.
        tolerance: largest miss (N, N m) of an exact allocation.

    Returns:
        (...) flags.
    """
    miss = np.abs(np.asarray(achieved, dtype=float) - np.asarray(requested, dtype=float))
    return np.asarray(np.max(miss, axis=-1) > tolerance, dtype=bool)


def saturated_fraction(saturated: ArrayLike, empty: float = math.nan) -> float:
    """Fraction of allocations that were saturated, in [0, 1]; ``empty`` when there are none.

    Args:
        saturated: (K,) flags, one per allocation.
        empty: the value for K = 0.
    """
    flags = np.asarray(saturated, dtype=bool)
    return float(np.mean(flags)) if flags.size else float(empty)


def saturated_intervals(time: ArrayLike, saturated: ArrayLike) -> list[list[float]]:
    """The spans of consecutive saturated samples, ``[start, end]`` (s) each: from the
    first saturated sample's time to the next unsaturated one's (or the last sample's).

    Args:
        time: (K,) sample times (s), increasing.
        saturated: (K,) flags, one per sample.

    >>> saturated_intervals([0.0, 0.1, 0.2, 0.3, 0.4], [False, True, True, False, True])
    [[0.1, 0.3], [0.4, 0.4]]
    """
    times = np.asarray(time, dtype=float)
    flags = np.asarray(saturated, dtype=bool)
    before = np.concatenate(([False], flags[:-1]))
    starts = np.flatnonzero(flags & ~before)
    ends = np.flatnonzero(~flags & before)
    if flags.size and flags[-1]:
        ends = np.append(ends, flags.size - 1)
    return [[float(times[a]), float(times[b])] for a, b in zip(starts, ends, strict=True)]
