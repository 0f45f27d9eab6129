"""diagnostics helper: levels, values, array (no DDS)."""

from __future__ import annotations

import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus

from modular_vtol_allocator.ros.diagnostics import make_array, make_status


def test_status_fields_and_formatting() -> None:
    status = make_status(
        'allocator', 'error', 'broken', {'residual': 1.0 / 3.0, 'count': 2, 'limits': 'none'}, hardware_id='hex'
    )
    assert status.level == DiagnosticStatus.ERROR
    assert (status.name, status.message, status.hardware_id) == ('allocator', 'broken', 'hex')
    assert [(v.key, v.value) for v in status.values] == [('residual', '0.333333'), ('count', '2'), ('limits', 'none')]
    array = make_array([status, make_status('b', 'ok', 'fine')], Time(sec=3, nanosec=5))
    assert array.header.stamp.sec == 3 and [s.name for s in array.status] == ['allocator', 'b']


def test_unknown_level_raises() -> None:
    with pytest.raises(ValueError, match='diagnostic level must be one of ok, warn, error, stale'):
        make_status('x', 'fatal', 'no')
