"""Which module commands are in force from each odometry sample, by stamp.

``module_commands`` carries no stamp, and the order in which a node's callbacks see two
topics is not the order the messages were sent: a node that falls behind (a loaded
machine) takes odometry and commands from its queues several control periods apart. The
allocator publishes with each commands message an ``achieved_wrench`` stamped with the
setpoint it answers, the odometry stamp, whose value is ``B_FA K(T_hov) u`` of those very
commands (eqs. 3, 10): matching that value stamps the commands exactly.

:class:`CommandPairing` keeps the commands by the stamp they answer and hands out each
odometry sample, in stamp order, with the commands in force from it: those answering the
sample ``delay`` samples before (1: a free-running sim steps right after publishing a
sample, with the commands it has, so the answer to sample k acts from sample k + 1; 0: a
lockstep sim waits for the answer). A sample waits for those commands until
``max_waiting`` newer samples have come (the controller may skip one), then goes with the
newest commands answering an earlier sample; the first sample takes the first commands.
Commands whose achieved wrench does not come within a few messages (another formation's
model during a swap) are stamped with the newest odometry stamp received before them
(counted); those that came before any odometry have nothing to be stamped by and are
dropped (counted apart).

A clock that goes back (a restarted simulator) starts a new run of it: seen on the
odometry (the old run's samples still waiting are dropped; counted in ``restarts``) and,
independently, on the achieved wrenches (one publisher: their stamps rise within a run).
A sample takes only commands stamped in its own run, whichever of the two streams shows
the restart first, so no sample of the new run takes a command of the old one.

>>> import numpy as np
>>> pairing = CommandPairing(delay=1)
>>> pairing.odometry(0.0, 'state 0')
>>> pairing.commands(np.array([[1.0]]), np.array([1.0, 0, 0, 0, 0, 0]))
>>> pairing.answer(0.0, np.array([1.0, 0, 0, 0, 0, 0]))       # the commands answer sample 0
>>> pairing.odometry(0.005, 'state 1')
>>> [(t, s, c.tolist()) for t, s, c in pairing.ready()]       # the first sample takes the first commands
[(0.0, 'state 0', [[1.0]]), (0.005, 'state 1', [[1.0]])]
"""

from __future__ import annotations

import bisect
from collections import deque
from collections.abc import Iterator
from typing import Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

#: Largest difference between a command's ``B_FA K(T_hov) u`` and the allocator's achieved
#: wrench for them to match (N, N m): the allocator's arithmetic agrees to ~1e-14, and
#: two successive commands differ by far more than 1e-6 unless they are the same.
MATCH_TOLERANCE = 1e-6

#: How many commands wait for their achieved wrench, and achieved wrenches for their
#: commands (messages): the two are published back to back, so a few cover any
#: reordering between the topics; an older one is taken as unmatched.
UNMATCHED_KEPT = 4

#: How many stamped commands are kept (messages): a second at 200 Hz.
KEPT = 200

State = TypeVar('State')


class CommandPairing(Generic[State]):
    """Odometry samples with the commands in force from each (see the module docstring).

    Args:
        delay: samples from the one whose answer it is to the first a command acts on (>= 0).
        max_waiting: newer samples after which a sample stops waiting for its commands.
    """

    def __init__(self, delay: int, max_waiting: int = 20) -> None:
        if delay < 0 or max_waiting < 1:
            raise ValueError(f'delay must be >= 0 and max_waiting >= 1, got {delay}, {max_waiting}')
        self.delay = delay
        self.max_waiting = max_waiting
        self.reset()

    def reset(self) -> None:
        """Forget every sample and command, and zero the counts."""
        # commands waiting for their achieved wrench: (commands, B_FA K u, newest odometry
        # stamp then, its run)
        self._pending: deque[tuple[NDArray[np.float64], NDArray[np.float64], float | None, int]] = deque()
        # achieved wrenches waiting for their commands: (stamp, wrench, run of the answers)
        self._answers: deque[tuple[float, NDArray[np.float64], int]] = deque(maxlen=UNMATCHED_KEPT)
        # per run of the clock: the stamps the commands answer (ascending), and those commands
        self._stamps: dict[int, list[float]] = {}
        self._in_force: dict[int, list[NDArray[np.float64]]] = {}
        self._recent: deque[float] = deque(maxlen=max(self.delay, 1))  # the last odometry stamps received
        self._waiting: deque[tuple[float, float, State, int]] = deque()  # (stamp, reference stamp, state, run)
        self._odometry_run = 0  # runs of the clock seen on the odometry and on the answers
        self._answer_run = 0
        self._last_answer: float | None = None
        #: Commands stamped by their arrival, their achieved wrench not found.
        self.unmatched_commands = 0
        #: Commands dropped with their achieved wrench not found and no odometry sample
        #: before them to stamp them by.
        self.dropped_commands = 0
        #: Samples handed out with no commands answering an earlier one (none yet, or a skip).
        self.late_samples = 0
        #: Times the odometry's clock went back (see the module docstring).
        self.restarts = 0

    def commands(self, commands: NDArray[np.float64], wrench: NDArray[np.float64]) -> None:
        """A commands message, (N, 4), and its ``B_FA K(T_hov) u`` (6,)."""
        while len(self._pending) >= UNMATCHED_KEPT:  # its achieved wrench did not come in time
            earlier, _, arrival, run = self._pending.popleft()
            if arrival is None:
                self.dropped_commands += 1
            else:
                self.unmatched_commands += 1
                self._stamp(run, arrival, earlier)
        for k, (stamp, achieved, run) in enumerate(self._answers):
            if float(np.max(np.abs(achieved - wrench))) <= MATCH_TOLERANCE:
                del self._answers[k]
                self._stamp(run, stamp, commands)
                return
        arrival = self._recent[-1] if self._recent else None
        self._pending.append((commands, wrench, arrival, self._odometry_run))

    def answer(self, stamp: float, wrench: NDArray[np.float64]) -> None:
        """An ``achieved_wrench`` (6,) answering the sample at ``stamp`` (s)."""
        if self._last_answer is not None and stamp < self._last_answer:  # the clock went back
            self._answer_run += 1
            self._drop_old_runs()
        self._last_answer = stamp
        for k, (commands, computed, _, _) in enumerate(self._pending):
            if float(np.max(np.abs(computed - wrench))) <= MATCH_TOLERANCE:
                del self._pending[k]
                self._stamp(self._answer_run, stamp, commands)
                return
        self._answers.append((stamp, wrench, self._answer_run))

    def odometry(self, stamp: float, state: State) -> None:
        """An odometry sample at ``stamp`` (s)."""
        if self._recent and stamp < self._recent[-1]:  # the clock went back: the old run's samples go
            self._odometry_run += 1
            self.restarts += 1
            self._recent.clear()
            self._waiting.clear()
            self._drop_old_runs()
        if self.delay == 0:
            reference = stamp
        else:  # the stamp ``delay`` samples before; before that many samples, none (-inf)
            reference = self._recent[-self.delay] if len(self._recent) >= self.delay else -np.inf
        self._recent.append(stamp)
        self._waiting.append((stamp, reference, state, self._odometry_run))

    def ready(self) -> Iterator[tuple[float, State, NDArray[np.float64]]]:
        """The samples whose commands are known, in stamp order: ``(stamp, state, commands)``."""
        while self._waiting:
            stamp, reference, state, run = self._waiting[0]
            stamps, in_force = self._stamps.get(run, []), self._in_force.get(run, [])
            answered = bool(stamps) and stamps[-1] >= reference
            if not answered and len(self._waiting) <= self.max_waiting:
                return
            self._waiting.popleft()
            if not in_force:
                self.late_samples += 1
                continue  # no commands at all yet: the sample is not used
            k = max(bisect.bisect_right(stamps, reference) - 1, 0)  # before any: the first known
            if not answered:
                self.late_samples += 1
            commands = in_force[k]
            del stamps[:k], in_force[:k]  # older ones are in force for no later sample
            yield stamp, state, commands

    def _stamp(self, run: int, stamp: float, commands: NDArray[np.float64]) -> None:
        """Keep ``commands`` as answering the sample at ``stamp`` of ``run`` of the clock."""
        stamps, in_force = self._stamps.setdefault(run, []), self._in_force.setdefault(run, [])
        k = bisect.bisect_right(stamps, stamp)
        stamps.insert(k, stamp)
        in_force.insert(k, commands)
        if len(stamps) > KEPT:
            del stamps[0], in_force[0]

    def _drop_old_runs(self) -> None:
        """Forget the commands of the runs of the clock both streams have left."""
        current = min(self._odometry_run, self._answer_run)
        for run in [r for r in self._stamps if r < current]:
            del self._stamps[run], self._in_force[run]


__all__ = ['MATCH_TOLERANCE', 'CommandPairing']
