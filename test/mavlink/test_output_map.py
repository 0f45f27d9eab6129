"""Output maps: the example files load, the curves and servo maps give the right numbers, errors name the field."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from harness import THRUST, VANE

from modular_vtol_allocator.mavlink.output_map import (
    Backend,
    ThrustCurve,
    load_output_map,
    output_map_from_mapping,
)
from modular_vtol_model.errors import ConfigError
from modular_vtol_model.model.config import load_vehicle

REPO = __import__('pathlib').Path(__file__).resolve().parents[2]
MAPS = sorted((REPO / 'config' / 'mavlink').glob('*.yaml'))

BASE = {
    'modules': 1,
    'thrust': THRUST,
    'vane': VANE,
    'links': [
        {
            'name': 'fc',
            'url': 'udpout:127.0.0.1:14550',
            'backend': 'ardupilot_rc_override',
            'target_system': 1,
            'channels': {0: [1, 2, 3, 4]},
        }
    ],
}


@pytest.mark.parametrize('path', MAPS, ids=lambda p: p.name)
def test_example_maps_cover_planar3(path):
    vehicle = load_vehicle(REPO / 'config' / 'vehicles' / 'planar3.yaml')
    output_map = load_output_map(path, n_modules=len(vehicle.positions))
    assert output_map.n_modules == 3
    assert sum(len(link.outputs) for link in output_map.links) == 12


def test_quadratic_curve_inverts_and_saturates():
    curve = ThrustCurve((0.5, 2.0, 20.0))
    u = np.linspace(0.0, 1.0, 41)
    np.testing.assert_allclose(curve.throttle(curve.thrust(u)), u, atol=1e-12)
    assert float(curve.throttle(0.0)) == 0.0 and float(curve.throttle(99.0)) == 1.0
    linear = ThrustCurve((0.0, 10.0, 0.0))
    assert float(linear.throttle(2.5)) == pytest.approx(0.25)
    flat_start = ThrustCurve((0.0, 0.0, 24.0))
    assert float(flat_start.throttle(0.0)) == 0.0  # denominator 0 at T = c0 handled


def test_outputs_give_pwm_and_back():
    data = copy.deepcopy(BASE)
    data['links'][0]['overrides'] = [{'module': 0, 'actuator': 'vane_y', 'direction': -1, 'pwm_trim': 1520}]
    spec = output_map_from_mapping(data).links[0]
    pwm = spec.pwm(np.array([[6.0, 0.2, 0.1, 1.0]]))
    # u = sqrt(6/24) = 0.5 -> 1500; 0.2 rad -> +200 us; mirrored 0.1 rad about 1520 -> 1420; 1 rad clips at 2000.
    np.testing.assert_allclose(pwm, [1500.0, 1700.0, 1420.0, 2000.0])
    np.testing.assert_allclose([o.value(p) for o, p in zip(spec.outputs[:3], pwm[:3], strict=False)], [6.0, 0.2, 0.1])
    np.testing.assert_allclose(spec.neutral_pwm(), [1100.0, 1500.0, 1520.0, 1500.0])
    assert [o.normalised(p) for o, p in zip(spec.outputs, pwm, strict=False)] == pytest.approx([0.0, 0.4, -0.16, 1.0])


def _broken(change):
    data = copy.deepcopy(BASE)
    change(data)
    return data


@pytest.mark.parametrize(
    ('change', 'field', 'problem'),
    [
        (lambda d: d.update(colour='red'), 'colour', 'unknown key'),
        (lambda d: d.pop('links'), 'links', 'missing'),
        (lambda d: d['thrust'].update(curve=[0.0, -1.0, 0.5]), 'thrust.curve', 'must increase'),
        (lambda d: d['thrust'].update(pwm_max=1000), 'thrust.pwm_max', 'must be > pwm_min'),
        (lambda d: d['vane'].update(direction=2), 'vane.direction', 'must be 1 or -1'),
        (lambda d: d['vane'].update(pwm_trim=3000), 'vane.pwm_trim', r'must be in \[500, 2500\]'),
        (lambda d: d['links'][0].update(backend='betaflight'), r'links\[0\].backend', 'unknown value'),
        (lambda d: d['links'][0].update(url='http://x:1'), r'links\[0\].url', "unknown scheme 'http'"),
        (lambda d: d['links'][0].update(url='udpin:127.0.0.1'), r'links\[0\].url', 'HOST:PORT'),
        (
            lambda d: d['links'][0].update(channels={0: [1, 2, 3, 3]}),
            r'links\[0\].channels',
            r'outputs used twice: \[3\]',
        ),
        (lambda d: d['links'][0].update(channels={0: [1, 2, 3, None]}), 'links', 'module 0 vane_z: not mapped'),
        (lambda d: d['links'][0].update(channels={0: [1, 2, 3, 19]}), r'channels\[0\]\[3\]', r'must be in \[1, 18\]'),
        (
            lambda d: d['links'][0].update(backend='px4_set_actuator', channels={0: [1, 2, 3, 7]}),
            r'channels\[0\]\[3\]',
            r'\[1, 6\]',
        ),
        (
            lambda d: d['links'][0].update(backend='px4_set_actuator', failsafe='release'),
            'failsafe',
            'needs backend ardupilot_rc_override',
        ),
        (lambda d: d['links'][0].update(channels={1: [1, 2, 3, 4]}), r'channels\[1\]', 'module index'),
        (lambda d: d['links'][0].update(target_system=0), 'target_system', r'\[1, 255\]'),
        (lambda d: d['links'].append(dict(d['links'][0])), 'links', 'unique'),
        (
            lambda d: d['links'][0].update(overrides=[{'module': 0, 'actuator': 'thrust', 'direction': -1}]),
            'overrides',
            'only pwm_min and pwm_max',
        ),
    ],
)
def test_bad_maps_name_the_field(change, field, problem):
    with pytest.raises(ConfigError, match=f'{field}.*{problem}'):
        output_map_from_mapping(_broken(change), source='map.yaml')


def test_module_count_must_match_the_vehicle():
    with pytest.raises(ConfigError, match='modules: map covers 1 modules, the vehicle has 3'):
        output_map_from_mapping(BASE, n_modules=3)


def test_file_errors(tmp_path):
    with pytest.raises(ConfigError, match='no such file'):
        load_output_map(tmp_path / 'missing.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('links: [\n', encoding='utf-8')
    with pytest.raises(ConfigError, match=r'<yaml>: invalid YAML at line'):
        load_output_map(bad)


def test_urls_can_be_replaced_by_parameters():
    output_map = output_map_from_mapping(BASE).with_urls({'fc': 'udpout:127.0.0.1:9999'})
    assert output_map.links[0].url == 'udpout:127.0.0.1:9999'
    with pytest.raises(ConfigError, match='no link named'):
        output_map.with_urls({'other': 'udpout:127.0.0.1:1'})


@pytest.mark.parametrize('backend', list(Backend))
def test_every_backend_accepts_its_first_four_outputs(backend):
    data = copy.deepcopy(BASE)
    data['links'][0]['backend'] = backend.value
    assert output_map_from_mapping(data).links[0].backend is backend
