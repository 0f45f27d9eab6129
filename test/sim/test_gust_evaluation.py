"""The plant's evaluation of its disturbance table on the grid of half-steps: carried
forward by rotation, it stays the direct sum of the sinusoids to round-off over long
runs; a series of one item (what a batch evaluates once for runs that share it) is,
sample for sample, what the plant's own evaluation holds, and held in a ring it gives
the plant's values bit for bit."""

from __future__ import annotations

import numpy as np

from modular_vtol_sim.plant.disturbances import (
    ROTATIONS_PER_ANCHOR,
    SAMPLES_PER_REFILL,
    DisturbanceSet,
    GustDisturbance,
    SinusoidDisturbance,
    StepDisturbance,
    disturbance_wrench,
    hold_samples,
    item_series,
    phasors,
    stepped_wrench,
)

#: The plant's half-step at dt = 1 ms (s), and a grid origin that is not a round number.
HALF_STEP, ORIGIN = 5e-4, 0.37


def _table():
    """A run-time wrench, a gust on all six axes, a step and a sinusoid (rows 0-4)."""
    disturbances = DisturbanceSet(
        [
            GustDisturbance(force_std=(0.3, 0.3, 0.15), torque_std=(0.02, 0.02, 0.01), force_mean=(0.3, 0, 0), seed=7),
            StepDisturbance(force=(0.0, 0.2, 0.0), start=1.0),
            SinusoidDisturbance(force=(0.4, 0.0, 0.1), torque=(0.0, 0.03, 0.0), frequency=2.2, phase=0.3),
        ]
    )
    disturbances.set_runtime_wrench(torque=(0.0, 0.0, 0.05))
    return disturbances.table


def _sinusoid_sums(table, m, t):
    """Item m's sinusoid sums (6,) at t, term by term (the definition, not the kernel)."""
    start = table.items[m, 0]
    sums = np.zeros(6)
    for axis in range(6):
        for a, omega, phi in table.sinusoids[table.term_bounds[m, axis] : table.term_bounds[m, axis + 1]]:
            sums[axis] += a * np.sin(omega * (t - start) + phi)
    return sums


#: The rotations' own share of the difference from the direct sum (N): ~1 ulp per rotation
#: between two fresh evaluations, on gust sums of ~1 N.
ROTATION_ROUND_OFF = 5e-14


def test_rotation_stays_the_direct_sum_over_a_long_run():
    """100 s on the 1 ms plant's grid (2e5 half-steps, 97 fresh evaluations of each
    sinusoid): at every point checked within the rotations' round-off plus what one ulp of
    t changes in the direct sum itself (sum |a omega| ulp(t)): no drift builds up."""
    table = _table()
    slope = max(
        np.abs(table.sinusoids[table.term_bounds[m, axis] : table.term_bounds[m, axis + 1], :2]).prod(axis=1).sum()
        for m in range(table.items.shape[0])
        for axis in range(6)
    )
    state = phasors(table, HALF_STEP)
    count = 200_000
    checked = set(range(0, count, 997)) | {ROTATIONS_PER_ANCHOR * k + d for k in range(1, 97) for d in (-1, 0, 1)}
    rotated = False
    for index in range(count):
        t = ORIGIN + index * HALF_STEP
        value = stepped_wrench(t, index, *table, *state)
        if index in checked:
            error = float(np.max(np.abs(np.subtract(value, disturbance_wrench(t, *table)))))
            assert error <= ROTATION_ROUND_OFF + slope * np.spacing(t), (index, error)
            rotated = rotated or error > 0.0
    assert rotated  # carried forward by rotation, not evaluated afresh each time


def test_an_item_series_is_what_the_plant_holds_and_held_it_gives_the_same_wrench():
    table = _table()
    count = 5 * SAMPLES_PER_REFILL + 7
    own = phasors(table, HALF_STEP)
    expected = [stepped_wrench(ORIGIN + i * HALF_STEP, i, *table, *own) for i in range(count)]
    series = np.zeros((count, 6))
    item_series(1, ORIGIN, count, *table, *phasors(table, HALF_STEP), series)  # the gust, row 1
    for i in (0, 1, SAMPLES_PER_REFILL, count - 1):  # the sums by definition, to round-off
        np.testing.assert_allclose(series[i], _sinusoid_sums(table, 1, ORIGIN + i * HALF_STEP), rtol=0, atol=1e-14)
    # held in the ring of fresh phasors a few samples at a time, as a batch does before each plant call
    held = phasors(table, HALF_STEP)
    for first in range(0, count, 11):
        stop = min(count, first + 11)
        hold_samples(1, first, stop, series, held.values, held.grid_index, held.rotations)
        for i in range(first, stop):
            assert stepped_wrench(ORIGIN + i * HALF_STEP, i, *table, *held) == expected[i]
    # past the held samples the gust's phasors start afresh: the direct sum to round-off again
    t = ORIGIN + count * HALF_STEP
    np.testing.assert_allclose(
        stepped_wrench(t, count, *table, *held), disturbance_wrench(t, *table), rtol=0, atol=1e-13
    )


def test_a_jump_back_or_ahead_starts_afresh_and_a_repeated_point_is_the_same():
    table = _table()
    state = phasors(table, HALF_STEP)
    for index in [*range(0, 3 * SAMPLES_PER_REFILL), 5, 5, 40_000, 40_001, 40_001, 3]:
        t = ORIGIN + index * HALF_STEP
        value = stepped_wrench(t, index, *table, *state)
        np.testing.assert_allclose(value, disturbance_wrench(t, *table), rtol=0, atol=1e-13)
        assert stepped_wrench(t, index, *table, *state) == value
