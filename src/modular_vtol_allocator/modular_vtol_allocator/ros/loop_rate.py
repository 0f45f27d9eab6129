"""A node's loop rate against the rate it is expected to run at, for ``/diagnostics``.

Each node counts one tick per turn of its loop (the allocator per allocated setpoint,
the controller per published wrench, the simulator per published state, the bridge per
MAVLink step) on the clock that loop runs on, and reports the number of ticks in the
last :data:`WINDOW_S` seconds of that clock::

    >>> rate = LoopRate(expected=100.0)
    >>> for k in range(301):
    ...     rate.tick(k / 50)  # 50 Hz for 6 s
    >>> round(rate.rate(6.0), 6), rate.shortfall(6.0)
    (50.0, 'loop at 50 Hz, expected 100 Hz')

No ROS import: the clock is the caller's (seconds as floats).
"""

from __future__ import annotations

from collections import deque
from typing import Any

#: Length of the window the rate is counted over (s of the loop's clock).
WINDOW_S = 1.0

#: A loop below this fraction of its expected rate is reported (WARN).
LOW_RATE_FRACTION = 0.8


class LoopRate:
    """Ticks of one loop; see the module docstring.

    Args:
        expected: the rate the loop should run at (Hz); 0 when it has none (reported as such).
        window: seconds counted (:data:`WINDOW_S`).
    """

    def __init__(self, expected: float, window: float = WINDOW_S) -> None:
        self.expected = float(expected)
        self.window = float(window)
        self._ticks: deque[float] = deque()
        self._first: float | None = None

    def tick(self, now: float) -> None:
        """One turn of the loop at time ``now`` (s)."""
        if self._first is None:
            self._first = now
        self._ticks.append(now)
        self._forget_before(now - self.window)

    def reset(self) -> None:
        """Forget every tick (the loop stopped on purpose, e.g. a node deactivated)."""
        self._ticks.clear()
        self._first = None

    def rate(self, now: float) -> float | None:
        """Ticks per second over the window ending at ``now``; None until one window has
        passed since the first tick."""
        if self._first is None or now - self._first < self.window:
            return None
        self._forget_before(now - self.window)
        return len(self._ticks) / self.window

    def shortfall(self, now: float) -> str:
        """'' while the rate is unknown, there is no expected rate, or the rate is at
        least :data:`LOW_RATE_FRACTION` of it; else a line saying both rates."""
        rate = self.rate(now)
        if rate is None or self.expected <= 0 or rate >= LOW_RATE_FRACTION * self.expected:
            return ''
        return f'loop at {rate:.3g} Hz, expected {self.expected:.3g} Hz'

    def status_values(self, now: float) -> dict[str, Any]:
        """``loop_rate_hz`` and ``expected_rate_hz`` for a DiagnosticStatus."""
        rate = self.rate(now)
        return {
            'loop_rate_hz': 'unknown' if rate is None else rate,
            'expected_rate_hz': self.expected if self.expected > 0 else 'none',
        }

    def _forget_before(self, start: float) -> None:
        ticks = self._ticks
        while ticks and ticks[0] <= start:
            ticks.popleft()
