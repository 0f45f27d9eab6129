"""External disturbances f_d and tau_d of eq. (9): constant, step, sinusoid, seeded gust.

Frames (as in eq. 9 and eq. 21): the force ``f_d`` is in the **world NED** frame (wind,
a tether, a push from a wall keep their direction as the vehicle turns); the torque
``tau_d`` is in the **body FRD** frame. Each disturbance is a deterministic function of
time, so the integrator can evaluate it at its stage times and a run is reproducible.

Every disturbance returns 6 floats ``(f_d (N) x3 world NED, tau_d (N m) x3 body FRD)``.

Every kind is one form: on a window ``[start, end)``, an offset plus a sum of sinusoids
``a sin(omega (t - start) + phi)``, each on one axis (:class:`DisturbanceTerms`). A set of
them is a :class:`DisturbanceTable` of arrays, summed by one numba kernel,
:func:`disturbance_wrench`, which every ``__call__`` here goes through. The plant's
compiled step, whose stage times are a grid of half-steps, sums the same table with
:func:`stepped_wrench`: each item's sinusoids carried from one grid point to the next by
a rotation (four products instead of a sine and a cosine, over the item's sinusoids at
once), :data:`SAMPLES_PER_REFILL` points ahead into a ring of samples, and evaluated
afresh every :data:`ROTATIONS_PER_ANCHOR` half-steps from the item's start on the grid.
It differs from the direct sum by about what one ulp of the time changes in it (1e-14 N
at t ~ 1 s, 1e-13 N at t ~ 100 s). An item's samples are a function of its grid alone,
so a batch of runs that share an item evaluates it once (:func:`item_series`) and holds
the samples in each run's ring (:func:`hold_samples`).

>>> d = DisturbanceSet([StepDisturbance(force=(0.0, 1.0, 0.0), start=2.0)])
>>> d.evaluate(1.0)[1], d.evaluate(2.5)[1]
(0.0, 1.0)
>>> d.set_runtime_wrench(force=(0.5, 0.0, 0.0))
>>> d.evaluate(2.5)[:2]
(0.5, 1.0)
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from modular_vtol_allocator.allocation.kernels import ALLOCATION_FREE, entry_point
from modular_vtol_model.model.validation import finite_vector

#: A 3-vector as floats (frame and unit as documented where used).
Vector3 = tuple[float, float, float]
#: A wrench ``[force (N) x3; torque (N m) x3]`` as 6 floats; a disturbance's is
#: ``(f_d world NED, tau_d body FRD)``.
Wrench = tuple[float, float, float, float, float, float]

#: Six zeros: (f_d, tau_d) when nothing acts.
ZERO_WRENCH: Wrench = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

#: Axes of a wrench: f_d x, y, z (world NED), tau_d x, y, z (body FRD).
AXES = 6

#: Sinusoids summed by the gust model: enough for a smooth, broadband signal whose
#: sample variance is within a few per cent of the requested one over a minute.
GUST_COMPONENTS = 48

#: The gust spectrum is sampled from corner / GUST_LOW_FACTOR to corner * GUST_HIGH_FACTOR
#: (Hz): that band holds 96 % of a first-order spectrum's variance (the amplitudes are
#: then scaled to the full requested variance), and cutting the slow 1/f^2 tail keeps
#: the gust rate, which a first-order spectrum leaves unbounded, physical.
GUST_LOW_FACTOR = 100.0
GUST_HIGH_FACTOR = 20.0


class DisturbanceTerms(NamedTuple):
    """One disturbance in the form :func:`disturbance_wrench` sums.

    On ``start <= t < end`` (s) axis ``j`` is ``offset[j] + sum_k a_k sin(omega_k (t - start)
    + phi_k)`` over the sinusoids ``k`` with ``axes[k] == j``; outside the window, zero.

    Attributes:
        start, end: the window (s); ``-inf`` and ``inf`` for always.
        offset: the constant part (f_d world NED (N), tau_d body FRD (N m)).
        axes: (S,) the axis 0-5 of each sinusoid.
        sinusoids: (S, 3) ``[a (N or N m), omega (rad/s), phi (rad)]`` per sinusoid.
    """

    start: float
    end: float
    offset: Wrench
    axes: NDArray[np.int64]
    sinusoids: NDArray[np.float64]


def _no_sinusoids() -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    return np.zeros(0, dtype=np.int64), np.zeros((0, 3))


class DisturbanceTable(NamedTuple):
    """Disturbances as arrays for :func:`disturbance_wrench` (row 0: a run-time wrench).

    Attributes:
        items: (M, 8) per disturbance ``[start, end, offset (6)]`` (s, N, N m).
        term_bounds: (M, 7): the sinusoids of item m on axis j are rows
            ``term_bounds[m, j]:term_bounds[m, j + 1]`` of ``sinusoids``.
        sinusoids: (S, 3) ``[a, omega (rad/s), phi (rad)]``, by item, then axis.
    """

    items: NDArray[np.float64]
    term_bounds: NDArray[np.int64]
    sinusoids: NDArray[np.float64]


def tabulate(runtime: Wrench, disturbances: Sequence[DisturbanceTerms]) -> DisturbanceTable:
    """The table of a constant ``runtime`` wrench (row 0, always acting) and ``disturbances`` in order."""
    rows = [DisturbanceTerms(-math.inf, math.inf, runtime, *_no_sinusoids()), *disturbances]
    items = np.array([[row.start, row.end, *row.offset] for row in rows], dtype=np.float64)
    bounds = np.zeros((len(rows), AXES + 1), dtype=np.int64)
    blocks = []
    count = 0
    for m, row in enumerate(rows):
        order = np.argsort(row.axes, kind='stable')  # by axis, each axis's sinusoids in their given order
        blocks.append(row.sinusoids[order])
        bounds[m] = count + np.searchsorted(row.axes[order], np.arange(AXES + 1))
        count += len(order)
    return DisturbanceTable(items, bounds, np.ascontiguousarray(np.concatenate(blocks).reshape(-1, 3)))


@njit(cache=True, inline='always')  # inlined: a call passing an array costs more than an empty sum
def _axis_value(t: float, start: float, offset: float, first: int, stop: int, sinusoids: NDArray[np.float64]) -> float:
    """One axis of one disturbance in its window: ``sum_k a_k sin(omega_k (t - start) + phi_k) + offset``."""
    value = 0.0
    for k in range(first, stop):
        value += sinusoids[k, 0] * math.sin(sinusoids[k, 1] * (t - start) + sinusoids[k, 2])
    return value + offset


@njit('UniTuple(float64, 6)(float64, float64[:, ::1], int64[:, ::1], float64[:, ::1])', cache=True)
def disturbance_wrench(
    t: float, items: NDArray[np.float64], term_bounds: NDArray[np.int64], sinusoids: NDArray[np.float64]
) -> Wrench:
    """``(f_d world NED (N), tau_d body FRD (N m))`` at time ``t`` (s): the sum of a
    :class:`DisturbanceTable`'s items in row order, each a :class:`DisturbanceTerms`."""
    f0 = f1 = f2 = q0 = q1 = q2 = 0.0
    for m in range(items.shape[0]):
        start = items[m, 0]
        if start <= t < items[m, 1]:
            b = term_bounds
            f0 += _axis_value(t, start, items[m, 2], b[m, 0], b[m, 1], sinusoids)
            f1 += _axis_value(t, start, items[m, 3], b[m, 1], b[m, 2], sinusoids)
            f2 += _axis_value(t, start, items[m, 4], b[m, 2], b[m, 3], sinusoids)
            q0 += _axis_value(t, start, items[m, 5], b[m, 3], b[m, 4], sinusoids)
            q1 += _axis_value(t, start, items[m, 6], b[m, 4], b[m, 5], sinusoids)
            q2 += _axis_value(t, start, items[m, 7], b[m, 5], b[m, 6], sinusoids)
    return (f0, f1, f2, q0, q1, q2)


_disturbance_wrench = entry_point(disturbance_wrench)

#: Samples of one item's sinusoid sums a refill of :func:`stepped_wrench` computes ahead,
#: the ring :attr:`Phasors.values` holds per item: enough for every stage time of a
#: controller tick of the plant (2 x 5 half-steps + 1) to be one refill's.
SAMPLES_PER_REFILL = 32

#: Half-steps between two fresh evaluations (a sine and a cosine each) of a sinusoid
#: carried forward by rotation (:func:`stepped_wrench`): a rotation adds about an ulp of
#: round-off, so between two of them the gusts of the sweep (1 N) stay within 5e-14 N of
#: the direct sum, what the rounding of t changes in it at t ~ 10 s, while the fresh
#: evaluations cost a few per cent of the rotations.
ROTATIONS_PER_ANCHOR = 2048

#: :attr:`Phasors.grid_index` of an item not evaluated yet: no grid index (>= 0) is it or follows it.
NOT_EVALUATED = int(np.iinfo(np.int64).min)

#: :attr:`Phasors.rotations` of an item whose ring :func:`hold_samples` filled (its phasors not kept up).
HELD = -1

#: Columns of an item's row of :attr:`Phasors.values` before its ring of samples.
_GRID_COLUMNS = 2


class Phasors(NamedTuple):
    """A :class:`DisturbanceTable`'s sinusoids on a grid of half-steps ``h`` (s), for
    :func:`stepped_wrench`: the state a plant keeps between its stage times.

    Attributes:
        values: (M, 2 + 6 W) per item m, W = :data:`SAMPLES_PER_REFILL`: its grid,
            ``[t_first, h]`` (s; t_first the time of its first evaluation), then a ring of
            its W newest samples, ``6 j + 2 ... 6 j + 7`` the sinusoid sums on the six axes
            (offsets excluded) at grid index i with ``i mod W = j``.
        turn: (4, S) the sinusoids as turning phasors, columns as the table's rows:
            ``a sin theta, a cos theta`` at the newest sample (``theta = omega (t - start) + phi``)
            and ``sin(omega h), cos(omega h)``, one half-step's turn.
        grid_index: (M,) grid index of each item's newest sample; :data:`NOT_EVALUATED` before the first.
        rotations: (M,) half-steps from each item's first evaluation to its newest sample
            (:data:`HELD` after :func:`hold_samples`).
    """

    values: NDArray[np.float64]
    turn: NDArray[np.float64]
    grid_index: NDArray[np.int64]
    rotations: NDArray[np.int64]


def phasors(table: DisturbanceTable, half_step: float) -> Phasors:
    """Fresh :class:`Phasors` of ``table`` for a grid of ``half_step`` (s), nothing evaluated yet."""
    angle = table.sinusoids[:, 1] * half_step
    turn = np.zeros((4, angle.shape[0]))
    turn[2], turn[3] = np.sin(angle), np.cos(angle)
    rows = table.items.shape[0]
    values = np.zeros((rows, _GRID_COLUMNS + AXES * SAMPLES_PER_REFILL))
    values[:, 1] = half_step
    return Phasors(values, turn, np.full(rows, NOT_EVALUATED, dtype=np.int64), np.zeros(rows, dtype=np.int64))


@njit(cache=True, inline='always')
def _total(values: NDArray[np.float64]) -> float:
    """``sum(values)`` in a fixed order: four partial sums (so that the additions need not
    wait on each other), then ``(p0 + p1) + (p2 + p3)``."""
    p0 = p1 = p2 = p3 = 0.0
    n = values.shape[0]
    k = 0
    while k + 4 <= n:
        p0 += values[k]
        p1 += values[k + 1]
        p2 += values[k + 2]
        p3 += values[k + 3]
        k += 4
    while k < n:
        p0 += values[k]
        k += 1
    return (p0 + p1) + (p2 + p3)


@njit(cache=True, inline='always')  # a call in the lookup loop costs its loads and registers
def _refill(
    m: int,
    index: int,
    t: float,
    items: NDArray[np.float64],
    term_bounds: NDArray[np.int64],
    sinusoids: NDArray[np.float64],
    values: NDArray[np.float64],
    turn: NDArray[np.float64],
    grid_index: NDArray[np.int64],
    rotations: NDArray[np.int64],
) -> None:
    """Item m's samples at grid indices ``index ... index + W - 1`` into its ring of
    :class:`Phasors` (W = :data:`SAMPLES_PER_REFILL`).

    Going on from the newest sample (``index`` follows it), each sample is the previous
    one turned by a half-step: ``(a sin, a cos)(theta + omega h)`` from ``(a sin, a cos)(theta)``,
    four products instead of a sine and a cosine. Otherwise (the first, after a jump, or
    after :func:`hold_samples`) the item's grid starts at ``index`` at time ``t`` (s). Every
    :data:`ROTATIONS_PER_ANCHOR` half-steps from that start the sinusoids are evaluated
    afresh at ``t_first + r h``, so that a sample is a function of its grid alone (the same
    whoever asks for it, and in whatever blocks).
    """
    first, stop = term_bounds[m, 0], term_bounds[m, AXES]
    r = rotations[m]  # half-steps from the first evaluation to the newest sample
    if grid_index[m] == NOT_EVALUATED or r == HELD or index != grid_index[m] + 1:
        values[m, 0] = t
        r = -1  # the first sample below is the start, r = 0
    start, t_first, half_step = items[m, 0], values[m, 0], values[m, 1]
    # the item's columns as slices from 0: indices the compiler knows are not negative
    sine, cosine = turn[0, first:stop], turn[1, first:stop]
    turn_sine, turn_cosine = turn[2, first:stop], turn[3, first:stop]
    amplitude, omega, phase = sinusoids[first:stop, 0], sinusoids[first:stop, 1], sinusoids[first:stop, 2]
    for j in range(SAMPLES_PER_REFILL):
        r += 1
        if r % ROTATIONS_PER_ANCHOR == 0:
            tr = t_first + r * half_step
            for k in range(stop - first):
                theta = omega[k] * (tr - start) + phase[k]
                sine[k] = amplitude[k] * math.sin(theta)
                cosine[k] = amplitude[k] * math.cos(theta)
        else:
            for k in range(stop - first):
                s, c = sine[k], cosine[k]
                sine[k] = s * turn_cosine[k] + c * turn_sine[k]
                cosine[k] = c * turn_cosine[k] - s * turn_sine[k]
        slot = _GRID_COLUMNS + AXES * ((index + j) % SAMPLES_PER_REFILL)
        for axis in range(AXES):
            values[m, slot + axis] = _total(turn[0, term_bounds[m, axis] : term_bounds[m, axis + 1]])
    rotations[m] = r
    grid_index[m] = index + SAMPLES_PER_REFILL - 1


@njit(
    'UniTuple(float64, 6)(float64, int64, float64[:, ::1], int64[:, ::1], float64[:, ::1], float64[:, ::1],'
    ' float64[:, ::1], int64[::1], int64[::1])',
    cache=True,
    **ALLOCATION_FREE,
    inline='always',
)
def stepped_wrench(
    t: float,
    index: int,
    items: NDArray[np.float64],
    term_bounds: NDArray[np.int64],
    sinusoids: NDArray[np.float64],
    values: NDArray[np.float64],
    turn: NDArray[np.float64],
    grid_index: NDArray[np.int64],
    rotations: NDArray[np.int64],
) -> Wrench:
    """:func:`disturbance_wrench` at ``t`` (s), grid index ``index`` of :class:`Phasors`
    (``values``, ``turn``, ``grid_index``, ``rotations``; updated in place).

    An item with sinusoids takes its sums from its ring of samples, refilled
    (:func:`_refill`) when ``index`` is not in it: carried forward by rotation from the
    newest sample when ``index`` follows it. The plant's stage times are the grid
    ``t_0 + index h``, so this is the direct sum to round-off (that of t included); each
    item is added in its window at ``t``, in row order, as there.
    """
    f0 = f1 = f2 = q0 = q1 = q2 = 0.0
    for m in range(items.shape[0]):
        start = items[m, 0]
        if start <= t < items[m, 1]:
            newest = grid_index[m]
            if term_bounds[m, 0] < term_bounds[m, AXES] and not (
                newest != NOT_EVALUATED and index <= newest and newest - index < SAMPLES_PER_REFILL
            ):
                _refill(m, index, t, items, term_bounds, sinusoids, values, turn, grid_index, rotations)
            sums = _GRID_COLUMNS + AXES * (index % SAMPLES_PER_REFILL)  # zeros for an item without sinusoids
            f0 += values[m, sums] + items[m, 2]
            f1 += values[m, sums + 1] + items[m, 3]
            f2 += values[m, sums + 2] + items[m, 4]
            q0 += values[m, sums + 3] + items[m, 5]
            q1 += values[m, sums + 4] + items[m, 6]
            q2 += values[m, sums + 5] + items[m, 7]
    return (f0, f1, f2, q0, q1, q2)


@njit(
    'void(int64, float64, int64, float64[:, ::1], int64[:, ::1], float64[:, ::1], float64[:, ::1], float64[:, ::1],'
    ' int64[::1], int64[::1], float64[:, ::1])',
    cache=True,
    **ALLOCATION_FREE,
)
def item_series(
    m: int,
    t_first: float,
    count: int,
    items: NDArray[np.float64],
    term_bounds: NDArray[np.int64],
    sinusoids: NDArray[np.float64],
    values: NDArray[np.float64],
    turn: NDArray[np.float64],
    grid_index: NDArray[np.int64],
    rotations: NDArray[np.int64],
    out: NDArray[np.float64],
) -> None:
    """``out[i]`` (count, 6): the sinusoid sums of item m (offset excluded) at grid indices
    ``i = 0 ... count - 1`` of :class:`Phasors` fresh for this table (updated), the grid
    starting at ``t_first`` (s): what :func:`stepped_wrench` holds in the item's ring
    there, sample for sample, when its first call for the item is at index 0 and time
    ``t_first`` and its indices follow each other."""
    for block in range(0, count, SAMPLES_PER_REFILL):
        _refill(m, block, t_first, items, term_bounds, sinusoids, values, turn, grid_index, rotations)
        for i in range(block, min(count, block + SAMPLES_PER_REFILL)):
            slot = _GRID_COLUMNS + AXES * (i % SAMPLES_PER_REFILL)
            for axis in range(AXES):
                out[i, axis] = values[m, slot + axis]


@njit(
    'void(int64, int64, int64, float64[:, ::1], float64[:, ::1], int64[::1], int64[::1])',
    cache=True,
    **ALLOCATION_FREE,
    inline='always',
)
def hold_samples(
    m: int,
    first: int,
    stop: int,
    series: NDArray[np.float64],
    values: NDArray[np.float64],
    grid_index: NDArray[np.int64],
    rotations: NDArray[np.int64],
) -> None:
    """Put rows ``first ... stop - 1`` (at most :data:`SAMPLES_PER_REFILL`) of a
    ``series`` (K, 6) of item m's sinusoid sums on the grid (an :func:`item_series`) into
    the item's ring of :class:`Phasors` (``values``, ``grid_index``; ``rotations``
    :data:`HELD`): :func:`stepped_wrench` then takes them from there, and its phasors
    (not kept up) start afresh if it ever needs the index after them."""
    for i in range(first, stop):
        slot = _GRID_COLUMNS + AXES * (i % SAMPLES_PER_REFILL)
        for axis in range(AXES):
            values[m, slot + axis] = series[i, axis]
    grid_index[m] = stop - 1
    rotations[m] = HELD


@njit(
    'void(float64[::1], float64[:, ::1], int64[:, ::1], float64[:, ::1], float64[:, ::1], float64[:, ::1],'
    ' int64[::1], int64[::1], float64[:, ::1])',
    cache=True,
    **ALLOCATION_FREE,
)
def wrench_series(
    times: NDArray[np.float64],
    items: NDArray[np.float64],
    term_bounds: NDArray[np.int64],
    sinusoids: NDArray[np.float64],
    values: NDArray[np.float64],
    turn: NDArray[np.float64],
    grid_index: NDArray[np.int64],
    rotations: NDArray[np.int64],
    out: NDArray[np.float64],
) -> None:
    """``out[k]`` (K, 6) = the table's wrench at ``times[k]`` (K,), consecutive points of the
    grid of :class:`Phasors` (``values``, ``turn``, ``grid_index``, ``rotations``):
    :func:`stepped_wrench` at index k."""
    for k in range(times.shape[0]):
        value = stepped_wrench(times[k], k, items, term_bounds, sinusoids, values, turn, grid_index, rotations)
        for j in range(AXES):
            out[k, j] = value[j]


def _as_vector3(value: ArrayLike, name: str) -> Vector3:
    """``value`` as a 3-tuple of floats; the check (ValueError) is the model's finite_vector."""
    x, y, z = finite_vector(value, 3, name, error=ValueError).tolist()
    return (x, y, z)


def _window(start: float, end: float) -> None:
    if not (math.isfinite(start) and start >= 0.0):
        raise ValueError(f'start must be finite and >= 0, got {start}')
    if not end > start:
        raise ValueError(f'end must be after start, got start {start}, end {end}')


class _Tabulated:
    """``__call__`` of a disturbance through :func:`disturbance_wrench` on its own table
    (built by ``__post_init__`` from its :meth:`terms`)."""

    _table: DisturbanceTable

    def terms(self) -> DisturbanceTerms:
        raise NotImplementedError

    def _tabulate(self) -> None:
        object.__setattr__(self, '_table', tabulate(ZERO_WRENCH, [self.terms()]))

    def __call__(self, t: float) -> Wrench:
        """(f_d world NED (N), tau_d body FRD (N m)) at time ``t`` (s)."""
        return _disturbance_wrench(t, *self._table)


@dataclass(frozen=True)
class ConstantDisturbance(_Tabulated):
    """f_d (world NED, N) and tau_d (body FRD, N m), always acting."""

    force: Vector3 = (0.0, 0.0, 0.0)
    torque: Vector3 = (0.0, 0.0, 0.0)
    _table: DisturbanceTable = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'force', _as_vector3(self.force, 'force'))
        object.__setattr__(self, 'torque', _as_vector3(self.torque, 'torque'))
        self._tabulate()

    def terms(self) -> DisturbanceTerms:
        """The offset ``(force, torque)`` on ``(-inf, inf)``."""
        return DisturbanceTerms(-math.inf, math.inf, self.force + self.torque, *_no_sinusoids())


@dataclass(frozen=True)
class StepDisturbance(_Tabulated):
    """f_d, tau_d switched on at ``start`` and off at ``end`` (s; ``inf`` = never off)."""

    force: Vector3 = (0.0, 0.0, 0.0)
    torque: Vector3 = (0.0, 0.0, 0.0)
    start: float = 0.0
    end: float = math.inf
    _table: DisturbanceTable = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'force', _as_vector3(self.force, 'force'))
        object.__setattr__(self, 'torque', _as_vector3(self.torque, 'torque'))
        _window(self.start, self.end)
        self._tabulate()

    def terms(self) -> DisturbanceTerms:
        """The offset ``(force, torque)`` on ``[start, end)``."""
        return DisturbanceTerms(self.start, self.end, self.force + self.torque, *_no_sinusoids())


@dataclass(frozen=True)
class SinusoidDisturbance(_Tabulated):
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
    _table: DisturbanceTable = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, 'force', _as_vector3(self.force, 'force'))
        object.__setattr__(self, 'torque', _as_vector3(self.torque, 'torque'))
        if not (self.frequency > 0 and math.isfinite(self.frequency)):
            raise ValueError(f'frequency must be finite and > 0, got {self.frequency}')
        if not math.isfinite(self.phase):
            raise ValueError('phase must be finite')
        _window(self.start, self.end)
        self._tabulate()

    def terms(self) -> DisturbanceTerms:
        """One sinusoid per non-zero amplitude, all at ``omega = 2 pi frequency`` and ``phase``."""
        amplitudes = np.array(self.force + self.torque)
        axes = np.flatnonzero(amplitudes)
        omega = 2.0 * math.pi * self.frequency
        sinusoids = np.column_stack([amplitudes[axes], np.full(len(axes), omega), np.full(len(axes), self.phase)])
        return DisturbanceTerms(self.start, self.end, ZERO_WRENCH, axes.astype(np.int64), sinusoids.reshape(-1, 3))


@dataclass(frozen=True)
class GustDisturbance(_Tabulated):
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
    _terms: DisturbanceTerms = field(init=False, repr=False, compare=False)
    _table: DisturbanceTable = field(init=False, repr=False, compare=False)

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
        freq = edges[:-1] + width * rng.uniform(0.0, 1.0, size=(AXES, GUST_COMPONENTS))  # (6, K) Hz
        weight = width / (1.0 + (freq / self.corner_frequency) ** 2)  # (6, K) S(f) df
        weight /= weight.sum(axis=1, keepdims=True)
        std = np.array(self.force_std + self.torque_std)[:, None]
        amplitude = std * np.sqrt(2.0 * weight)  # (6, K): sum_k a_k^2 / 2 = std^2
        phase = rng.uniform(0.0, 2.0 * np.pi, size=AXES * GUST_COMPONENTS)
        sinusoids = np.column_stack([amplitude.reshape(-1), (2.0 * np.pi * freq).reshape(-1), phase])
        axes = np.repeat(np.arange(AXES, dtype=np.int64), GUST_COMPONENTS)
        used = sinusoids[:, 0] != 0.0  # an axis without gusts (std 0) has no sinusoids
        mean = self.force_mean + self.torque_mean
        terms = DisturbanceTerms(self.start, self.end, mean, axes[used], np.ascontiguousarray(sinusoids[used]))
        object.__setattr__(self, '_terms', terms)
        self._tabulate()

    def terms(self) -> DisturbanceTerms:
        """:data:`GUST_COMPONENTS` sinusoids per axis with a non-zero std, offset the mean."""
        return self._terms


Disturbance = ConstantDisturbance | StepDisturbance | SinusoidDisturbance | GustDisturbance


class DisturbanceSet:
    """The disturbances acting on the plant: scenario ones plus a run-time wrench.

    :meth:`evaluate` sums them at one time; :attr:`table` is their compiled form (row 0
    the run-time wrench), which the plant's step sums at its stage times. Change it at
    run time with :meth:`add`, :meth:`clear` or :meth:`set_runtime_wrench` (what a sim
    node's service or topic would call).
    """

    def __init__(self, disturbances: Iterable[Disturbance] = ()) -> None:
        self._items: list[Disturbance] = list(disturbances)
        self._runtime: Wrench = ZERO_WRENCH
        self.table = tabulate(self._runtime, [item.terms() for item in self._items])
        #: ``[t (s), wrench (6)]`` of the plant's last evaluation, at the end of its last
        #: step, which the next step starts from (t NaN: none; cleared by any change).
        self.last_evaluation = np.full(1 + AXES, math.nan)
        self.active = bool(self._items)  # anything scheduled, or a non-zero run-time wrench

    @property
    def items(self) -> tuple[Disturbance, ...]:
        """The scheduled disturbances."""
        return tuple(self._items)

    def _retabulate(self) -> None:
        self.table = tabulate(self._runtime, [item.terms() for item in self._items])
        self.last_evaluation[0] = math.nan
        self.active = bool(self._items) or self._runtime != ZERO_WRENCH

    def add(self, disturbance: Disturbance) -> None:
        """Add one disturbance (times are plant time, s)."""
        self._items.append(disturbance)
        self._retabulate()

    def clear(self) -> None:
        """Remove every scheduled disturbance and the run-time wrench."""
        self._items.clear()
        self._runtime = ZERO_WRENCH
        self._retabulate()

    def set_runtime_wrench(self, force: ArrayLike = (0.0, 0.0, 0.0), torque: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """Replace the run-time constant part: ``force`` world NED (N), ``torque`` body FRD (N m).

        Raises:
            ValueError: not 3 finite numbers each (the previous value is kept).
        """
        self._runtime = _as_vector3(force, 'force') + _as_vector3(torque, 'torque')
        self.table.items[0, 2:] = self._runtime
        self.last_evaluation[0] = math.nan
        self.active = bool(self._items) or self._runtime != ZERO_WRENCH

    @property
    def runtime_wrench(self) -> Wrench:
        """The run-time (f_d world NED, tau_d body FRD), 6 floats."""
        return self._runtime

    def evaluate(self, t: float) -> Wrench:
        """Sum of every disturbance at time ``t`` (s): (f_d world NED (N), tau_d body FRD (N m))."""
        return _disturbance_wrench(t, *self.table)

    def evaluate_grid(self, times: ArrayLike, spacing: float) -> NDArray[np.float64]:
        """(K, 6) :meth:`evaluate` at ``times`` (K,), s, spaced ``spacing`` (s) apart (a
        recorded run's ticks), in one compiled call (:func:`wrench_series`)."""
        grid = np.ascontiguousarray(times, dtype=np.float64).reshape(-1)
        out = np.empty((grid.shape[0], AXES))
        table, state = self.table, phasors(self.table, float(spacing))
        wrench_series(grid, table.items, table.term_bounds, table.sinusoids, state.values, state.turn,
                      state.grid_index, state.rotations, out)  # fmt: skip
        return out

    __call__ = evaluate
