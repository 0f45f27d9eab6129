"""External disturbances f_d and tau_d of eq. (9): constant, step, sinusoid, seeded gust.

Frames (as in eq. 9 and eq. 21): the force ``f_d`` is in the **world NED** frame (wind,
a tether, a push from a wall keep their direction as the vehicle turns); the torque
``tau_d`` is in the **body FRD** frame. Each disturbance is a deterministic function of
time, so the integrator can evaluate it at its stage times and a run is reproducible.

Every disturbance returns 6 floats ``(f_d (N) x3 world NED, tau_d (N m) x3 body FRD)``.

>>> d = DisturbanceSet([StepDisturbance(force=(0.0, 1.0, 0.0), start=2.0)])
>>> d.evaluate(1.0)[1], d.evaluate(2.5)[1]
(0.0, 1.0)
>>> d.set_runtime_wrench(force=(0.5, 0.0, 0.0))
>>> d.evaluate(2.5)[:2]
(0.5, 1.0)
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from modular_vtol_model.model.validation import finite_vector

#: A 3-vector as floats (frame and unit as documented where used).
Vector3 = tuple[float, float, float]
#: A wrench ``[force (N) x3; torque (N m) x3]`` as 6 floats; a disturbance's is
#: ``(f_d world NED, tau_d body FRD)``.
Wrench = tuple[float, float, float, float, float, float]

#: Six zeros: (f_d, tau_d) when nothing acts.
ZERO_WRENCH: Wrench = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

#: Sinusoids summed by the gust model: enough for a smooth, broadband signal whose
#: sample variance is within a few per cent of the requested one over a minute.
GUST_COMPONENTS = 48

#: The gust spectrum is sampled from corner / GUST_LOW_FACTOR to corner * GUST_HIGH_FACTOR
#: (Hz): that band holds 96 % of a first-order spectrum's variance (the amplitudes are
#: then scaled to the full requested variance), and cutting the slow 1/f^2 tail keeps
#: the gust rate, which a first-order spectrum leaves unbounded, physical.
GUST_LOW_FACTOR = 100.0
GUST_HIGH_FACTOR = 20.0


def _as_vector3(value: ArrayLike, name: str) -> Vector3:
    """``value`` as a 3-tuple of floats; the check (ValueError) is the model's finite_vector."""
    x, y, z = finite_vector(value, 3, name, error=ValueError).tolist()
    return (x, y, z)


def _window(start: float, end: float) -> None:
    if not (math.isfinite(start) and start >= 0.0):
        raise ValueError(f'start must be finite and >= 0, got {start}')
    if not end > start:
        raise ValueError(f'end must be after start, got start {start}, end {end}')


@dataclass(frozen=True)
class ConstantDisturbance:
    """f_d (world NED, N) and tau_d (body FRD, N m), always acting."""

    force: Vector3 = (0.0, 0.0, 0.0)
    torque: Vector3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'force', _as_vector3(self.force, 'force'))
        object.__setattr__(self, 'torque', _as_vector3(self.torque, 'torque'))

    def __call__(self, t: float) -> Wrench:
        return self.force + self.torque


@dataclass(frozen=True)
class StepDisturbance:
    """f_d, tau_d switched on at ``start`` and off at ``end`` (s; ``inf`` = never off)."""

    force: Vector3 = (0.0, 0.0, 0.0)
    torque: Vector3 = (0.0, 0.0, 0.0)
    start: float = 0.0
    end: float = math.inf

    def __post_init__(self) -> None:
        object.__setattr__(self, 'force', _as_vector3(self.force, 'force'))
        object.__setattr__(self, 'torque', _as_vector3(self.torque, 'torque'))
        _window(self.start, self.end)

    def __call__(self, t: float) -> Wrench:
        if self.start <= t < self.end:
            return self.force + self.torque
        return ZERO_WRENCH


@dataclass(frozen=True)
class SinusoidDisturbance:
    """``amplitude * sin(2 pi frequency (t - start) + phase)`` on ``[start, end)``.

    Attributes:
        force: amplitude of f_d, world NED (N).
        torque: amplitude of tau_d, body FRD (N m).
        frequency: Hz, > 0.
        phase: rad.
    """

    force: Vector3 = (0.0, 0.0, 0.0)
    torque: Vector3 = (0.0, 0.0, 0.0)
    frequency: float = 1.0
    phase: float = 0.0
    start: float = 0.0
    end: float = math.inf

    def __post_init__(self) -> None:
        object.__setattr__(self, 'force', _as_vector3(self.force, 'force'))
        object.__setattr__(self, 'torque', _as_vector3(self.torque, 'torque'))
        if not (self.frequency > 0 and math.isfinite(self.frequency)):
            raise ValueError(f'frequency must be finite and > 0, got {self.frequency}')
        if not math.isfinite(self.phase):
            raise ValueError('phase must be finite')
        _window(self.start, self.end)

    def __call__(self, t: float) -> Wrench:
        if not self.start <= t < self.end:
            return ZERO_WRENCH
        s = math.sin(2.0 * math.pi * self.frequency * (t - self.start) + self.phase)
        f, q = self.force, self.torque
        return (s * f[0], s * f[1], s * f[2], s * q[0], s * q[1], s * q[2])


@dataclass(frozen=True)
class GustDisturbance:
    """Seeded turbulence: mean plus a random-phase sum of sinusoids on ``[start, end)``.

    Each of the six axes is an independent stationary signal with standard deviation
    ``force_std``/``torque_std`` and a first-order (Dryden-like) spectrum
    ``S(f) ~ 1 / (1 + (f / corner_frequency)^2)``, realised by :data:`GUST_COMPONENTS`
    sinusoids with log-spaced, jittered frequencies and random phases drawn from
    ``numpy.random.default_rng(seed)``. Smooth and a pure function of t, so the same
    seed gives the same gusts in the node and in the headless loop.

    Attributes:
        force_mean / force_std: f_d, world NED (N).
        torque_mean / torque_std: tau_d, body FRD (N m).
        corner_frequency: Hz, > 0.
        seed: integer seed.
    """

    force_std: Vector3 = (0.0, 0.0, 0.0)
    torque_std: Vector3 = (0.0, 0.0, 0.0)
    force_mean: Vector3 = (0.0, 0.0, 0.0)
    torque_mean: Vector3 = (0.0, 0.0, 0.0)
    corner_frequency: float = 0.5
    seed: int = 0
    start: float = 0.0
    end: float = math.inf
    _omega: NDArray[np.float64] = field(init=False, repr=False, compare=False)  # (6K,) rad/s
    _phase: NDArray[np.float64] = field(init=False, repr=False, compare=False)  # (6K,) rad
    _mixing: NDArray[np.float64] = field(init=False, repr=False, compare=False)  # (6, 6K) amplitudes
    _buffer: NDArray[np.float64] = field(init=False, repr=False, compare=False)  # (6K,) scratch

    def __post_init__(self) -> None:
        for name in ('force_std', 'torque_std', 'force_mean', 'torque_mean'):
            object.__setattr__(self, name, _as_vector3(getattr(self, name), name))
        if min(self.force_std + self.torque_std) < 0:
            raise ValueError('standard deviations must be >= 0')
        if not (self.corner_frequency > 0 and math.isfinite(self.corner_frequency)):
            raise ValueError(f'corner_frequency must be finite and > 0, got {self.corner_frequency}')
        _window(self.start, self.end)
        rng = np.random.default_rng(self.seed)
        edges = self.corner_frequency * np.logspace(
            -math.log10(GUST_LOW_FACTOR), math.log10(GUST_HIGH_FACTOR), GUST_COMPONENTS + 1
        )
        width = np.diff(edges)
        freq = edges[:-1] + width * rng.uniform(0.0, 1.0, size=(6, GUST_COMPONENTS))  # (6, K) Hz
        weight = width / (1.0 + (freq / self.corner_frequency) ** 2)  # (6, K) S(f) df
        weight /= weight.sum(axis=1, keepdims=True)
        std = np.array(self.force_std + self.torque_std)[:, None]
        amplitude = std * np.sqrt(2.0 * weight)  # (6, K): sum_k a_k^2 / 2 = std^2
        mixing = np.zeros((6, 6 * GUST_COMPONENTS))  # axis j sums its own K sinusoids
        for j in range(6):
            mixing[j, j * GUST_COMPONENTS : (j + 1) * GUST_COMPONENTS] = amplitude[j]
        object.__setattr__(self, '_mixing', mixing)
        object.__setattr__(self, '_omega', (2.0 * np.pi * freq).reshape(-1))
        object.__setattr__(self, '_phase', rng.uniform(0.0, 2.0 * np.pi, size=6 * GUST_COMPONENTS))
        object.__setattr__(self, '_buffer', np.empty(6 * GUST_COMPONENTS))

    def __call__(self, t: float) -> Wrench:
        if not self.start <= t < self.end:
            return ZERO_WRENCH
        phase = self._buffer
        np.multiply(self._omega, t - self.start, out=phase)
        np.add(phase, self._phase, out=phase)
        np.sin(phase, out=phase)
        value = (self._mixing @ phase).tolist()
        mean = self.force_mean + self.torque_mean
        return (value[0] + mean[0], value[1] + mean[1], value[2] + mean[2],
                value[3] + mean[3], value[4] + mean[4], value[5] + mean[5])  # fmt: skip


Disturbance = ConstantDisturbance | StepDisturbance | SinusoidDisturbance | GustDisturbance


class DisturbanceSet:
    """The disturbances acting on the plant: scenario ones plus a run-time wrench.

    :meth:`evaluate` is what :class:`~modular_vtol_sim.plant.dynamics.RigidBody` calls.
    Change it at run time with :meth:`add`, :meth:`clear` or :meth:`set_runtime_wrench`
    (what a sim node's service or topic would call).
    """

    def __init__(self, disturbances: Iterable[Disturbance] = ()) -> None:
        self._items: list[Disturbance] = list(disturbances)
        self._runtime: Wrench = ZERO_WRENCH
        # The integrator asks for t + dt at the end of a step and for the same t at the
        # start of the next: the last value is kept (invalidated by any change).
        self._last_time = math.nan
        self._last_value: Wrench = ZERO_WRENCH
        self.active = bool(self._items)  # anything scheduled, or a non-zero run-time wrench

    @property
    def items(self) -> tuple[Disturbance, ...]:
        """The scheduled disturbances."""
        return tuple(self._items)

    def add(self, disturbance: Disturbance) -> None:
        """Add one disturbance (times are plant time, s)."""
        self._items.append(disturbance)
        self._last_time = math.nan
        self.active = True

    def clear(self) -> None:
        """Remove every scheduled disturbance and the run-time wrench."""
        self._items.clear()
        self._runtime = ZERO_WRENCH
        self._last_time = math.nan
        self.active = False

    def set_runtime_wrench(self, force: ArrayLike = (0.0, 0.0, 0.0), torque: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """Replace the run-time constant part: ``force`` world NED (N), ``torque`` body FRD (N m).

        Raises:
            ValueError: not 3 finite numbers each (the previous value is kept).
        """
        self._runtime = _as_vector3(force, 'force') + _as_vector3(torque, 'torque')
        self._last_time = math.nan
        self.active = bool(self._items) or self._runtime != ZERO_WRENCH

    @property
    def runtime_wrench(self) -> Wrench:
        """The run-time (f_d world NED, tau_d body FRD), 6 floats."""
        return self._runtime

    def evaluate(self, t: float) -> Wrench:
        """Sum of every disturbance at time ``t`` (s): (f_d world NED (N), tau_d body FRD (N m))."""
        if not self._items:
            return self._runtime
        if t == self._last_time:
            return self._last_value
        f0, f1, f2, q0, q1, q2 = self._runtime
        for item in self._items:
            a, b, c, d, e, g = item(t)
            f0 += a
            f1 += b
            f2 += c
            q0 += d
            q1 += e
            q2 += g
        value = (f0, f1, f2, q0, q1, q2)
        self._last_time, self._last_value = t, value
        return value

    __call__ = evaluate
