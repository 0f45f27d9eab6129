"""Build diagnostic_msgs messages for ``/diagnostics`` (any node of this suite).

Two functions, no state::

    >>> status = make_status('allocator', 'warn', 'no setpoint', {'rejected': 3, 'residual': 0.5})
    >>> status.level == DiagnosticStatus.WARN, [(v.key, v.value) for v in status.values]
    (True, [('rejected', '3'), ('residual', '0.5')])
    >>> make_array([status], Time(sec=1)).status[0].message
    'no setpoint'

Levels are given by name (``'ok'``, ``'warn'``, ``'error'``, ``'stale'``); values are
formatted with ``str``, floats with six significant digits.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

#: Level names -> DiagnosticStatus level bytes.
LEVELS = {
    'ok': DiagnosticStatus.OK,
    'warn': DiagnosticStatus.WARN,
    'error': DiagnosticStatus.ERROR,
    'stale': DiagnosticStatus.STALE,
}


def make_status(
    name: str, level: str, message: str, values: Mapping[str, Any] | None = None, hardware_id: str = ''
) -> DiagnosticStatus:
    """One DiagnosticStatus; ``level`` is a key of :data:`LEVELS`.

    Raises:
        ValueError: unknown level name.
    """
    if level not in LEVELS:
        raise ValueError(f"diagnostic level must be one of {', '.join(LEVELS)}, got {level!r}")
    status = DiagnosticStatus()
    status.level = LEVELS[level]
    status.name = name
    status.message = message
    status.hardware_id = hardware_id
    status.values = [KeyValue(key=str(k), value=_format(v)) for k, v in (values or {}).items()]
    return status


def make_array(statuses: Iterable[DiagnosticStatus], stamp: Time) -> DiagnosticArray:
    """A DiagnosticArray stamped ``stamp`` holding ``statuses``."""
    array = DiagnosticArray()
    array.header.stamp = stamp
    array.status = list(statuses)
    return array


def _format(value: Any) -> str:
    if isinstance(value, float):
        return format(value, '.6g')
    return str(value)
