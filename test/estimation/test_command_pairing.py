"""CommandPairing: commands stamped by their achieved wrench whatever the arrival order,
each odometry sample handed out once, in stamp order, with the commands in force from it."""

from __future__ import annotations

import numpy as np
import pytest

from modular_vtol_allocator.estimation.command_pairing import CommandPairing

PERIOD = 0.005


def commands_of(k: int) -> np.ndarray:
    """Distinct commands answering sample k, (1, 4)."""
    return np.array([[10.0 + k, 0.01 * k, 0.0, 0.0]])


def wrench_of(k: int) -> np.ndarray:
    """Their (made-up) linearised wrench: any injective map does for the pairing, (6,)."""
    return np.array([0.0, 0.0, -(10.0 + k), 0.01 * k, 0.0, 0.0])


def feed(pairing: CommandPairing, order: str, stamp: float, state: object, k: int) -> None:
    """Sample ``state`` at ``stamp`` and the commands answering it (those of k), in ``order``."""
    if order == 'odometry first':
        pairing.odometry(stamp, state)
        pairing.commands(commands_of(k), wrench_of(k))
        pairing.answer(stamp, wrench_of(k))
    elif order == 'answers first':
        pairing.commands(commands_of(k), wrench_of(k))
        pairing.answer(stamp, wrench_of(k))
        pairing.odometry(stamp, state)
    else:
        pairing.answer(stamp, wrench_of(k))
        pairing.commands(commands_of(k), wrench_of(k))
        pairing.odometry(stamp, state)


@pytest.mark.parametrize('delay', [0, 1, 2])
@pytest.mark.parametrize('order', ['odometry first', 'answers first', 'wrench before commands'])
def test_each_sample_gets_the_commands_answering_the_sample_delay_before(delay: int, order: str) -> None:
    """A backlogged node takes the three topics in any order: the pairing does not depend on it."""
    pairing: CommandPairing[int] = CommandPairing(delay)
    n = 30
    handed: list[tuple[float, int, np.ndarray]] = []
    for k in range(n):
        feed(pairing, order, k * PERIOD, k, k)
        handed.extend(pairing.ready())
    # the samples come out once each, in order; the last few may still wait for their answer
    assert [state for _, state, _ in handed] == list(range(len(handed)))
    assert len(handed) >= n - 1
    for stamp, k, commands in handed:
        assert stamp == pytest.approx(k * PERIOD)
        expected = max(k - delay, 0)  # before `delay` samples: the first commands known
        np.testing.assert_array_equal(commands, commands_of(expected))
    assert pairing.unmatched_commands == 0


def test_a_skipped_answer_leaves_the_sample_with_the_newest_earlier_commands() -> None:
    pairing: CommandPairing[int] = CommandPairing(delay=1, max_waiting=3)
    handed = []
    for k in range(8):
        pairing.odometry(k * PERIOD, k)
        if k != 3:  # the controller skipped sample 3
            pairing.commands(commands_of(k), wrench_of(k))
            pairing.answer(k * PERIOD, wrench_of(k))
        handed.extend(pairing.ready())
    by_sample = {k: commands for _, k, commands in handed}
    np.testing.assert_array_equal(by_sample[4], commands_of(2))  # answer to 3 never came: the one to 2
    np.testing.assert_array_equal(by_sample[5], commands_of(4))


def test_commands_without_an_achieved_wrench_are_stamped_by_their_arrival() -> None:
    """Another formation's model (during a swap): no wrench matches; the commands count
    as answering the newest sample received before them, once newer commands come."""
    pairing: CommandPairing[int] = CommandPairing(delay=0, max_waiting=50)
    handed = []
    for k in range(10):
        pairing.odometry(k * PERIOD, k)
        pairing.commands(commands_of(k), wrench_of(k) + 1.0)  # never equal to an achieved wrench
        pairing.answer(k * PERIOD, wrench_of(k))
        handed.extend(pairing.ready())
    assert pairing.unmatched_commands > 0
    for _, k, commands in handed:
        np.testing.assert_array_equal(commands, commands_of(k))


def test_commands_evicted_before_any_odometry_are_counted_as_dropped() -> None:
    from modular_vtol_allocator.estimation.command_pairing import UNMATCHED_KEPT

    pairing: CommandPairing[int] = CommandPairing(delay=0)
    extra = 3
    for k in range(UNMATCHED_KEPT + extra):  # no achieved wrench, no odometry yet
        pairing.commands(commands_of(k), wrench_of(k))
    assert (pairing.dropped_commands, pairing.unmatched_commands) == (extra, 0)
    pairing.odometry(0.0, 0)
    for k in range(2 * UNMATCHED_KEPT):  # push out the kept ones, then some that came after the sample
        pairing.commands(commands_of(k), wrench_of(k) + 1.0)
    assert (pairing.dropped_commands, pairing.unmatched_commands) == (UNMATCHED_KEPT + extra, UNMATCHED_KEPT)


@pytest.mark.parametrize('delay', [0, 1, 2])
@pytest.mark.parametrize('order', ['odometry first', 'answers first', 'wrench before commands'])
def test_a_restarted_clock_pairs_the_new_run_with_its_own_commands(delay: int, order: str) -> None:
    """The clock going back (the sim restarted, at a time inside the old run's) starts a
    new run of it, whichever stream shows it first: no sample of the new run gets a
    command of the old one, and each gets its own, as in a first run."""
    pairing: CommandPairing[tuple[int, int]] = CommandPairing(delay)
    handed: list[tuple[float, tuple[int, int], np.ndarray]] = []
    for run, first, samples in ((0, 0, 40), (1, 10, 30)):  # the second run restarts the clock at 0.05 s
        for k in range(first, first + samples):
            feed(pairing, order, k * PERIOD, (run, k), 100 * run + k)
            handed.extend(pairing.ready())
    second = [(stamp, k, commands) for stamp, (run, k), commands in handed if run == 1]
    assert [k for _, k, _ in second] == list(range(10, 10 + len(second)))
    assert len(second) >= 30 - 1
    for stamp, k, commands in second:
        assert stamp == pytest.approx(k * PERIOD)
        np.testing.assert_array_equal(commands, commands_of(100 + max(k - delay, 10)))
    assert pairing.restarts == 1
    assert pairing.late_samples == 0 and pairing.unmatched_commands == 0
