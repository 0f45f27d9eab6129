"""Re-plan off the control path: formation updates are validated and the new allocator
(and controller) built on a worker thread; the control loop takes the finished plan
between two cycles.

The control loop never waits for a build. Each cycle it calls :meth:`Replanner.take`,
which only looks whether the worker has finished (no lock held across a build): the
cycle that sees a finished plan swaps it in and allocates on it, so the first command
on a new formation leaves at most one cycle after the build ends. Updates are handled
one after another in arrival order, each against the formation the previous one made
(a change set names the version it changes, see
:mod:`modular_vtol_model.model.reconfiguration`); a refused update changes nothing and
is reported by :meth:`Replanner.take` as a :class:`Refusal`.

>>> import time
>>> from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
>>> from modular_vtol_model.model.reconfiguration import FlightFormation, change_message
>>> start = FlightFormation(ring(PROTOTYPE_MODULE, 3, 0.7))
>>> replanner = Replanner(start, lambda formation: formation.vehicle.hover_thrust)
>>> replanner.submit(change_message(start, [{'attach_payload': {'mass': 0.5}}]), received=0.0)
>>> replanner.submit('{"version": 2}', received=0.0)
>>> while replanner.pending:
...     time.sleep(0.001)
>>> plan = replanner.take()
>>> plan.formation.version, round(plan.built, 4)
(1, 16.3444)
>>> refusal = replanner.take()
>>> refusal.reason
"formation update v2: vehicle: missing (an update holds 'vehicle' or 'changes')"
>>> replanner.take() is None
True
>>> replanner.close()
"""

from __future__ import annotations

import sys
import threading
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from modular_vtol_allocator.allocation.allocator import Allocator
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.reconfiguration import FlightFormation, StaleUpdate, apply_update

#: What a build makes from a formation (an allocator, a controller, ...).
Built = TypeVar('Built')

#: How long one thread may hold the GIL while another waits for it (s; Python's default
#: is 5 ms). A :class:`Replanner` sets the process's interval down to this: its worker
#: builds beside callbacks that come every millisecond, which would otherwise wait for
#: the GIL in 5 ms steps (a controller's 10-message odometry queue then overflows).
SWITCH_INTERVAL_S = 0.0005


@dataclass(frozen=True)
class Plan(Generic[Built]):
    """A finished re-plan: the formation, what was built for it, and when its update arrived."""

    formation: FlightFormation
    built: Built
    received: float


@dataclass(frozen=True)
class Refusal:
    """An update that changed nothing, and why (``stale``: an old or repeated version)."""

    reason: str
    stale: bool
    received: float


class Replanner(Generic[Built]):
    """Apply formation updates and build for them on one worker thread (see the module docstring).

    Args:
        formation: the formation flown now.
        build: makes what the control loop needs for a formation; an exception (e.g. a
            ``ModelError``) refuses the update.
    """

    def __init__(self, formation: FlightFormation, build: Callable[[FlightFormation], Built]) -> None:
        if sys.getswitchinterval() > SWITCH_INTERVAL_S:
            sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._formation = formation  # the worker's: the last formation it built
        self._build = build
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix='replanner')
        self._done: deque[Plan[Built] | Refusal] = deque()
        self._lock = threading.Lock()
        self._queued = 0

    @property
    def pending(self) -> int:
        """Updates submitted and not yet finished (built or refused)."""
        return self._queued

    def submit(self, text: str, received: float) -> None:
        """Queue the update ``text`` (arrived at ``received``, s of the caller's clock)."""
        with self._lock:
            self._queued += 1
        self._worker.submit(self._apply, text, received)

    def take(self) -> Plan[Built] | Refusal | None:
        """The oldest finished re-plan or refusal, or None: never waits for a build."""
        try:
            return self._done.popleft()
        except IndexError:
            return None

    def close(self) -> None:
        """Stop the worker (pending updates are dropped)."""
        self._worker.shutdown(wait=False, cancel_futures=True)

    def _apply(self, text: str, received: float) -> None:
        outcome: Plan[Built] | Refusal
        try:
            formation = apply_update(self._formation, text)
            outcome = Plan(formation, self._build(formation), received)
            self._formation = formation
        except StaleUpdate as exc:
            outcome = Refusal(str(exc), True, received)
        except (ModelError, ValueError) as exc:
            outcome = Refusal(str(exc), False, received)
        self._done.append(outcome)
        with self._lock:
            self._queued -= 1


def declare_failures(allocator: Allocator, formation: FlightFormation, held: Sequence[int] = ()) -> None:
    """Put ``formation``'s failures into ``allocator``: a stopped fan is a
    failed module at T = 0 with its vanes at 0 (they make nothing, eq. 2), a stuck
    actuator holds its value; ``held`` are further failed modules that keep their last
    command (the allocator node's ``failed_modules`` parameter)."""
    for i in held:
        if not 0 <= i < allocator.n_modules:
            raise ModelError(f'module index {i} out of range 0..{allocator.n_modules - 1}')
    stopped = [i for i in formation.failed_modules if i not in held]
    if not (stopped or held or formation.stuck or allocator.failed_modules or allocator.stuck_actuators):
        return  # nothing failed, nothing to clear
    last = allocator.last_commands()
    modules = [*stopped, *held]
    commands = np.array([np.zeros(4) for _ in stopped] + [last[i] for i in held]).reshape(len(modules), 4)
    allocator.set_failed_modules(modules, commands=commands)
    for stuck in formation.stuck:
        allocator.set_stuck_actuator(stuck.module, stuck.actuator, stuck.value)
