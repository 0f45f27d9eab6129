"""Disturbances of eq. (9): f_d world NED, tau_d body FRD; constant, step, sinusoid, seeded gust."""

from __future__ import annotations

import math

import numpy as np
import pytest

from modular_vtol_sim.plant.disturbances import (
    ConstantDisturbance,
    DisturbanceSet,
    GustDisturbance,
    SinusoidDisturbance,
    StepDisturbance,
)

#: Relative error allowed on the gust's sample standard deviation over 200 s
#: (a 0.5 Hz process gives ~100 independent samples: a few per cent of scatter).
GUST_STD_TOLERANCE = 0.15


def test_constant_and_step():
    c = ConstantDisturbance(force=(1.0, 2.0, 3.0), torque=(0.1, 0.2, 0.3))
    assert c(123.0) == (1.0, 2.0, 3.0, 0.1, 0.2, 0.3)
    s = StepDisturbance(force=(0.0, 1.0, 0.0), start=2.0, end=7.0)
    assert s(1.999)[1] == 0.0 and s(2.0)[1] == 1.0 and s(6.999)[1] == 1.0 and s(7.0)[1] == 0.0


def test_sinusoid_value():
    d = SinusoidDisturbance(force=(2.0, 0.0, 0.0), torque=(0.0, 0.0, 0.5), frequency=0.5, phase=0.25, start=1.0)
    t = 1.7
    s = math.sin(2 * math.pi * 0.5 * 0.7 + 0.25)
    assert d(t) == pytest.approx((2.0 * s, 0.0, 0.0, 0.0, 0.0, 0.5 * s), rel=1e-15)
    assert d(0.5) == (0.0,) * 6


def test_gust_is_seeded_stationary_and_has_the_requested_statistics():
    kwargs = dict(
        force_std=(0.3, 0.2, 0.1), torque_std=(0.02, 0.0, 0.01), force_mean=(0.5, 0.0, 0.0), corner_frequency=0.5
    )
    g1, g2, g3 = GustDisturbance(seed=3, **kwargs), GustDisturbance(seed=3, **kwargs), GustDisturbance(seed=4, **kwargs)
    times = np.arange(0.0, 200.0, 0.05)
    a = np.array([g1(t) for t in times])
    assert np.array_equal(a, np.array([g2(t) for t in times]))  # same seed, same gusts
    assert not np.allclose(a, np.array([g3(t) for t in times]))
    std = a.std(axis=0)
    wanted = np.array(kwargs['force_std'] + kwargs['torque_std'])
    np.testing.assert_allclose(std[wanted > 0], wanted[wanted > 0], rtol=GUST_STD_TOLERANCE)
    assert std[4] == 0.0
    assert abs(a[:, 0].mean() - 0.5) < 0.1
    # smooth (band-limited), not white: 1 ms apart it moves by a small part of its std
    b = np.array([g1(t) for t in np.arange(10.0, 12.0, 1e-3)])
    assert np.max(np.abs(np.diff(b[:, 0]))) < 0.1 * 0.3


def test_set_sums_runtime_wrench_and_invalidates_its_cache():
    d = DisturbanceSet([StepDisturbance(force=(0.0, 1.0, 0.0), start=0.0), ConstantDisturbance(torque=(0.0, 0.0, 0.2))])
    assert d.evaluate(1.0) == (0.0, 1.0, 0.0, 0.0, 0.0, 0.2)
    d.set_runtime_wrench(force=(0.5, 0.0, 0.0), torque=(0.1, 0.0, 0.0))
    assert d.evaluate(1.0) == (0.5, 1.0, 0.0, 0.1, 0.0, 0.2)
    d.add(ConstantDisturbance(force=(0.0, 0.0, 1.0)))
    assert d.evaluate(1.0)[2] == 1.0
    d.clear()
    assert d.evaluate(1.0) == (0.0,) * 6
    with pytest.raises(ValueError, match='force'):
        d.set_runtime_wrench(force=(math.nan, 0.0, 0.0))


@pytest.mark.parametrize(
    ('factory', 'match'),
    [
        (lambda: StepDisturbance(start=3.0, end=2.0), 'end must be after start'),
        (lambda: StepDisturbance(start=-1.0), 'start'),
        (lambda: SinusoidDisturbance(frequency=0.0), 'frequency'),
        (lambda: GustDisturbance(force_std=(-1.0, 0.0, 0.0)), 'standard deviations'),
        (lambda: ConstantDisturbance(force=(1.0, 2.0)), 'force must be 3'),
    ],
)
def test_bad_parameters(factory, match):
    with pytest.raises(ValueError, match=match):
        factory()


def _sum_of_terms(terms, t):
    """A disturbance from its DisturbanceTerms by the formula they document, in numpy."""
    if not terms.start <= t < terms.end:
        return np.zeros(6)
    a, omega, phi = terms.sinusoids.T
    value = np.array(terms.offset, dtype=float)
    np.add.at(value, terms.axes, a * np.sin(omega * (t - terms.start) + phi))
    return value


def test_every_kind_is_the_sum_its_terms_document():
    gust = GustDisturbance(force_std=(0.3, 0.0, 0.1), torque_std=(0.02, 0.01, 0.0), torque_mean=(0.0, 0.1, 0.0),
                           seed=9, start=0.5, end=20.0)  # fmt: skip
    kinds = [
        ConstantDisturbance(force=(1.0, -2.0, 0.5), torque=(0.0, 0.1, 0.0)),
        StepDisturbance(torque=(0.0, 0.0, -0.3), start=1.0, end=2.0),
        SinusoidDisturbance(force=(0.0, 0.7, -0.2), torque=(0.05, 0.0, 0.0), frequency=1.7, phase=-0.4, start=0.2),
        gust,
    ]
    assert len(gust.terms().axes) == 4 * 48  # one sinusoid per component on the axes with a std
    times = np.concatenate([np.linspace(0.0, 25.0, 301), [0.5, 1.0, 2.0, 20.0]])
    for kind in kinds:
        for t in times:
            np.testing.assert_allclose(kind(t), _sum_of_terms(kind.terms(), t), rtol=0, atol=1e-14)
    both = DisturbanceSet(kinds)
    both.set_runtime_wrench(force=(0.0, 0.0, 0.25))
    for t in times:
        expected = sum(np.array(kind(t)) for kind in kinds) + np.array([0.0, 0.0, 0.25, 0.0, 0.0, 0.0])
        np.testing.assert_allclose(both.evaluate(t), expected, rtol=0, atol=1e-14)


def test_gust_terms_have_the_spectrum_and_variance_asked_for():
    corner = 0.5
    gust = GustDisturbance(force_std=(0.4, 0.0, 0.0), corner_frequency=corner, seed=1)
    terms = gust.terms()
    a, omega, phi = terms.sinusoids.T
    frequency = omega / (2.0 * math.pi)
    assert np.all(terms.axes == 0) and np.all((0.0 <= phi) & (phi < 2.0 * math.pi))
    assert corner / 100.0 <= frequency.min() and frequency.max() <= corner * 20.0
    assert np.sum(a**2 / 2.0) == pytest.approx(0.4**2, rel=1e-12)  # variance of a sum of random-phase sinusoids


def test_stepped_evaluation_is_the_direct_sum_on_its_grid():
    from modular_vtol_sim.plant.disturbances import ROTATIONS_PER_ANCHOR, disturbance_wrench, phasors, stepped_wrench

    kinds = [
        GustDisturbance(force_std=(0.3, 0.3, 0.15), torque_std=(0.02, 0.02, 0.01), seed=7, start=0.7, end=4.0),
        SinusoidDisturbance(force=(0.4, 0.0, 0.1), torque=(0.0, 0.03, 0.0), frequency=2.2, phase=0.3),
    ]
    table = DisturbanceSet(kinds).table
    half_step, t0 = 5e-4, 0.25
    state = phasors(table, half_step)
    # a long run of consecutive grid points, then a jump back and a jump ahead (evaluated afresh)
    indices = [*range(0, 8 * ROTATIONS_PER_ANCHOR + 3), 17, 18, 19, 9000, 9001]
    worst = 0.0
    for index in indices:
        t = t0 + index * half_step
        stepped = stepped_wrench(t, index, *table, *state)
        direct = disturbance_wrench(t, *table)
        worst = max(worst, float(np.max(np.abs(np.subtract(stepped, direct)))))
        assert stepped == stepped_wrench(t, index, *table, *state)  # the same point again: the same value
    assert 0.0 < worst < 1e-13  # carried forward by rotation, not evaluated afresh each time


def test_evaluate_grid_is_evaluate_at_each_time():
    d = DisturbanceSet([GustDisturbance(force_std=(0.3, 0.2, 0.1), torque_std=(0.01, 0.0, 0.02), seed=5, start=1.0)])
    d.set_runtime_wrench(torque=(0.0, 0.05, 0.0))
    times = 0.2 + 0.005 * np.arange(3000)
    grid = d.evaluate_grid(times, 0.005)
    assert grid.shape == (3000, 6)
    np.testing.assert_allclose(grid, [d.evaluate(t) for t in times], rtol=0, atol=1e-13)
