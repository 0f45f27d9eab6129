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
