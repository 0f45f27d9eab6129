"""Shared fixtures. ROS tests must run inside scripts/netns-run (loopback only)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
VEHICLES = REPO_ROOT / 'config' / 'vehicles'


@pytest.fixture
def vehicles_dir() -> Path:
    """config/vehicles of this checkout."""
    return VEHICLES


def require_private_network() -> None:
    """Fail (not skip) a DDS test started outside the loopback-only namespace."""
    if os.environ.get('MODULAR_VTOL_NETNS') != '1':
        pytest.fail('DDS tests must run through scripts/netns-run (loopback-only network namespace)')


@pytest.fixture
def ros_context():
    """A fresh rclpy context for one test, shut down afterwards."""
    require_private_network()
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        context.try_shutdown()
