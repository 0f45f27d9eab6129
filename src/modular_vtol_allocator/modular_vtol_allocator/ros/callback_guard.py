"""The node boundary: no exception raised inside a callback ends a node.

Every subscription and timer callback of this suite's nodes is wrapped by one
:class:`CallbackGuard`. An exception inside it is caught, counted, logged (at most once
per :data:`LOG_PERIOD_S` per callback) and kept for ``/diagnostics``, where the node
reports ERROR while failures are recent. The node keeps running and whatever it
published last stays the last output; a callback that fails never publishes a partial
result, because the exception leaves it before its ``publish``.

A callback that fails because the node's context was just shut down (SIGINT arriving
while it publishes) is part of a normal stop: it is neither logged nor counted.

    >>> logged = []
    >>> guard = CallbackGuard(lambda text: logged.append(text), context_ok=lambda: True)
    >>> def on_message(value):
    ...     return 1.0 / value
    >>> safe = guard.wrap(on_message)
    >>> safe(4.0), safe(0.0), guard.failures
    (0.25, None, 1)
    >>> guard.last_failure
    'on_message: ZeroDivisionError: float division by zero'
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from typing import Any, TypeVar

#: Shortest time between two log lines of one failing callback (s).
LOG_PERIOD_S = 1.0

#: A failure this recent keeps the node's diagnostics at ERROR (s).
ERROR_HOLD_S = 5.0

Callback = TypeVar('Callback', bound=Callable[..., Any])


class CallbackGuard:
    """Catch, count and report the exceptions of a node's callbacks.

    Args:
        log_error: writes one error line (a node's ``get_logger().error``).
        context_ok: True while the node's context runs (``node.context.ok``); a failure
            after it turns False is a shutdown race, not a fault.
        clock: monotonic seconds, for rate-limiting and :meth:`recent`.
    """

    def __init__(
        self,
        log_error: Callable[[str], Any],
        context_ok: Callable[[], bool],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._log_error = log_error
        self._context_ok = context_ok
        self._clock = clock
        self._last_logged: dict[str, float] = {}
        self.failures = 0
        self.last_failure = ''
        self.last_failure_time: float | None = None

    @classmethod
    def for_node(cls, node: Any) -> CallbackGuard:
        """The guard of an rclpy node: its logger and its context."""
        logger = node.get_logger()
        return cls(logger.error, node.context.ok)

    def wrap(self, callback: Callback) -> Callback:
        """``callback`` with every ``Exception`` it raises caught (it then returns None)."""
        name = getattr(callback, '__name__', repr(callback)).lstrip('_')

        @functools.wraps(callback)
        def guarded(*args: Any, **kwargs: Any) -> Any:
            try:
                return callback(*args, **kwargs)
            except Exception as exc:  # the node boundary: nothing gets past it
                self.record(name, exc)
                return None

        return guarded  # type: ignore[return-value]

    def record(self, name: str, exc: BaseException) -> None:
        """Count and log one failure of callback ``name`` (ignored once the context stopped)."""
        if not self._context_ok():
            return
        now = self._clock()
        self.failures += 1
        self.last_failure = f'{name}: {type(exc).__name__}: {exc}'
        self.last_failure_time = now
        last = self._last_logged.get(name)
        if last is None or now - last >= LOG_PERIOD_S:
            self._last_logged[name] = now
            self._log_error(f'callback failed, output held: {self.last_failure} ({self.failures} failures so far)')

    def recent(self, window: float = ERROR_HOLD_S) -> bool:
        """Whether a callback failed within the last ``window`` seconds."""
        return self.last_failure_time is not None and self._clock() - self.last_failure_time <= window

    def status_values(self) -> dict[str, Any]:
        """Key/values for the node's DiagnosticStatus."""
        return {'callback_failures': self.failures, 'last_callback_failure': self.last_failure or 'none'}
