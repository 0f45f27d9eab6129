"""Formation updates: every change kind, and a bad update refused whole with its reason."""

from __future__ import annotations

import json

import numpy as np
import pytest

from modular_vtol_model import load_vehicle
from modular_vtol_model.errors import ConfigError
from modular_vtol_model.model.reconfiguration import (
    FlightFormation,
    StaleUpdate,
    apply_update,
    change_message,
    formation_message,
)

PLANAR3 = 'config/vehicles/planar3.yaml'


@pytest.fixture
def start() -> FlightFormation:
    return FlightFormation(load_vehicle(PLANAR3))


def test_payload_attach_and_detach_move_the_centre_of_mass_and_the_hover_thrust(start) -> None:
    vehicle = start.vehicle
    loaded = apply_update(start, change_message(start, [{'attach_payload': {'mass': 0.5, 'position': [0.05, 0, 0]}}]))
    # independent: total mass and first moment of the point masses
    total = vehicle.total_mass + 0.5
    assert loaded.vehicle.total_mass == pytest.approx(total, rel=1e-12)
    assert loaded.vehicle.hover_thrust == pytest.approx(total * vehicle.gravity / 3, rel=1e-12)
    com = (vehicle.total_mass * vehicle.center_of_mass + 0.5 * np.array([0.05, 0.0, 0.0])) / total
    np.testing.assert_allclose(loaded.vehicle.center_of_mass, com, atol=1e-12)
    dropped = apply_update(loaded, change_message(loaded, [{'detach_payload': True}]))
    assert dropped.vehicle.payload is None and dropped.version == 2
    assert dropped.vehicle.hover_thrust == pytest.approx(vehicle.hover_thrust, rel=1e-12)


def test_modules_dock_and_undock_with_their_failures_renumbered(start) -> None:
    docked = apply_update(start, change_message(start, [{'add_module': {'position': [0.0, -1.2, 0.0], 'yaw': 0.0}}]))
    assert docked.vehicle.n_modules == 4
    np.testing.assert_allclose(docked.vehicle.positions[3], [0.0, -1.2, 0.0], atol=1e-12)
    failed = apply_update(
        docked,
        change_message(
            docked,
            [{'fail_module': 3}, {'stick_actuator': {'module': 2, 'actuator': 'vane_y', 'angle': 0.1}}],
        ),
    )
    assert failed.failed_modules == (3,) and [(s.module, s.name, s.value) for s in failed.stuck] == [(2, 'vane_y', 0.1)]
    undocked = apply_update(failed, change_message(failed, [{'remove_module': 0}]))
    assert undocked.vehicle.n_modules == 3
    assert undocked.failed_modules == (2,)  # module 3 is module 2 now
    assert [(s.module, s.name) for s in undocked.stuck] == [(1, 'vane_y')]
    recovered = apply_update(
        undocked,
        change_message(undocked, [{'recover_module': 2}, {'free_actuator': {'module': 1, 'actuator': 'vane_y'}}]),
    )
    assert recovered.failed_modules == () and recovered.stuck == ()


def test_the_whole_formation_round_trips_and_brings_a_late_node_up_to_date(start) -> None:
    a = apply_update(start, change_message(start, [{'attach_payload': {'mass': 0.3}}]))
    b = apply_update(a, change_message(a, [{'fail_module': 1}]))
    late = apply_update(start, formation_message(b))  # a node that missed both updates
    assert late == b and late.version == 2


@pytest.mark.parametrize(
    ('changes', 'field'),
    [
        ([{'attach_payload': {'mass': 0.5}}, {'remove_module': 7}], 'changes[1].remove_module'),
        ([{'attach_payload': {'mass': -1.0}}], 'payload.mass'),
        ([{'add_module': {'position': [0.0, 0.0]}}], 'modules'),
        ([{'stick_actuator': {'module': 0, 'actuator': 'vane_q', 'angle': 0.1}}], 'changes[0].stick_actuator.actuator'),
        ([{'stick_actuator': {'module': 0, 'actuator': 'vane_x', 'angle': 2.0}}], 'module 0 vane_x'),
        ([{'fail_module': 0}, {'fail_module': 1}, {'fail_module': 2}], 'failed_modules'),
        ([{'teleport': 1}], 'changes[0]'),
    ],
)
def test_a_bad_update_is_refused_whole_naming_the_field(start, changes, field) -> None:
    with pytest.raises(ConfigError) as refused:
        apply_update(start, change_message(start, changes))
    assert refused.value.source == 'formation update v1'
    assert refused.value.field.startswith(field), str(refused.value)
    assert start.version == 0 and start.vehicle.payload is None  # nothing changed


def test_versions_must_grow_and_a_change_set_names_its_base(start) -> None:
    one = apply_update(start, change_message(start, [{'attach_payload': {'mass': 0.2}}]))
    with pytest.raises(StaleUpdate):
        apply_update(one, change_message(start, [{'detach_payload': True}]))  # version 1 again
    with pytest.raises(ConfigError, match='base'):
        apply_update(one, json.dumps({'version': 5, 'base': 3, 'changes': []}))
    for text in (
        'not json',
        '[1]',
        '{"version": 1.5}',
        '{"version": 2, "vehicle": {}, "color": 1}',
        '{"version": NaN}',
    ):
        with pytest.raises(ConfigError):
            apply_update(start, text)
