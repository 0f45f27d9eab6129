"""Large formations: the report without exact set geometry agrees with the exact one,
and the hover shortcut of the box centre agrees with the LP."""

from __future__ import annotations

import numpy as np
import pytest

from modular_vtol_model import load_vehicle
from modular_vtol_model.analysis import attainable
from modular_vtol_model.analysis.attainable import attainable_summary
from modular_vtol_model.analysis.hover import _slice_lp, hover_feasible
from modular_vtol_model.model.vehicle import Payload

PRESETS = ['single', 'stacked2', 'planar2', 'planar3', 'planar3_max_thrust']
DISTURBANCES = [
    ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
    ([1.5, -0.5, 0.3], [0.0, 0.05, 0.0]),
    ([5.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
    ([0.0, 0.0, 0.0], [0.0, 0.0, 0.4]),
]


@pytest.mark.parametrize('name', PRESETS)
def test_lp_report_matches_the_exact_one(name, vehicles_dir, monkeypatch):
    vehicle = load_vehicle(vehicles_dir / f'{name}.yaml')
    for force, torque in DISTURBANCES:
        exact = attainable_summary(vehicle, force, torque)
        monkeypatch.setattr(attainable, 'MAX_EXACT_SET_MODULES', 0)
        large = attainable_summary(vehicle, force, torque)
        monkeypatch.undo()
        assert exact['exact_sets'] is True and large['exact_sets'] is False
        assert large['hover'] == exact['hover']
        for key in ('force_set', 'torque_set'):
            assert large[key]['dimension'] == exact[key]['dimension']
            np.testing.assert_allclose(large[key]['bounds'], exact[key]['bounds'], atol=1e-9)
            assert large[key]['volume'] is None and large[key]['hover_margin'] is None
        assert large['wrench_set_dimension'] == exact['wrench_set_dimension']
        assert large['wrench_hover_margin'] is None and large['vt_hover_margin'] is None
        assert large['max_disturbance_force'] == exact['max_disturbance_force']
        assert large['max_payload_kg'] == exact['max_payload_kg']


@pytest.mark.parametrize('name', PRESETS)
def test_box_centre_shortcut_agrees_with_the_lp(name, vehicles_dir):
    """Balanced and unbalanced payloads, with and without disturbances: the shortcut
    may only say yes where the LP says yes, and hover_feasible equals the LP."""
    bare = load_vehicle(vehicles_dir / f'{name}.yaml')
    centroid = bare.module_centroid
    for mass in (0.0, 0.5, 3.0, 30.0):
        for offset in ([0.0, 0.0, 0.3], [0.2, 0.0, 0.0]):
            vehicle = bare if mass == 0 else bare.with_payload(Payload(mass, centroid + np.array(offset)))
            for force, torque in DISTURBANCES:
                wrench = vehicle.hover_wrench(force, torque)
                lp = _slice_lp(vehicle, wrench[3:], np.zeros(4 * vehicle.n_modules), wrench[:3])[0]
                assert hover_feasible(vehicle, force, torque) == lp
