"""package://<package>/<path> file names in the one vehicle loader (and the output-map
loader), resolved without ament_index_python; plain paths stay relative to the current folder."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import yaml

from modular_vtol_model.errors import ConfigError
from modular_vtol_model.model.config import load_vehicle
from modular_vtol_model.model.paths import package_share_directory, resolve_path

REPO = Path(__file__).resolve().parents[2]
PLANAR3_URL = 'package://modular_vtol_model/config/vehicles/planar3.yaml'


def _one_line(error: ConfigError) -> str:
    text = str(error)
    assert '\n' not in text
    return text


def test_plain_paths_are_relative_to_the_current_folder(tmp_path, monkeypatch):
    (tmp_path / 'v.yaml').write_text((REPO / 'config' / 'vehicles' / 'planar2.yaml').read_text())
    monkeypatch.chdir(tmp_path)
    assert resolve_path('v.yaml') == Path('v.yaml')
    assert load_vehicle('v.yaml').n_modules == 2
    with pytest.raises(ConfigError, match=r'^config/vehicles/planar3.yaml: <file>: no such file$'):
        load_vehicle('config/vehicles/planar3.yaml')  # the checkout's file, but not from here


def test_package_url_resolves_from_any_folder_in_the_development_checkout(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    path = resolve_path(PLANAR3_URL)
    assert path.read_bytes() == (REPO / 'config' / 'vehicles' / 'planar3.yaml').read_bytes()
    assert package_share_directory('modular_vtol_model') == REPO / 'src' / 'modular_vtol_model'
    vehicle = load_vehicle(PLANAR3_URL)
    assert vehicle.n_modules == 3 and vehicle.name == 'planar3'


@pytest.mark.parametrize(
    ('url', 'problem'),
    [
        ('package://modular_vtol_model/config/vehicles/none.yaml', 'no such file in the share directory'),
        ('package://no_such_package_here/config/v.yaml', 'package no_such_package_here not found'),
        ('package://modular_vtol_model/../config/vehicles/planar3.yaml', 'relative path inside the package'),
        ('package://modular_vtol_model/', 'relative path inside the package'),
        ('package://Bad-Name/v.yaml', 'not a package name'),
    ],
)
def test_bad_package_urls_fail_in_one_line_naming_the_url(url, problem):
    with pytest.raises(ConfigError) as caught:
        load_vehicle(url)
    text = _one_line(caught.value)
    assert text.startswith(f'{url}: <file>: ') and problem in text


def test_errors_inside_a_package_file_name_the_url(tmp_path, monkeypatch):
    share = tmp_path / 'prefix' / 'share' / 'fake_vehicles'
    (share / 'config').mkdir(parents=True)
    (share / 'package.xml').write_text('<package format="3"><name>fake_vehicles</name></package>')
    (share / 'config' / 'broken.yaml').write_text('module: {mass: 1.5\n')
    good = yaml.safe_load((REPO / 'config' / 'vehicles' / 'planar2.yaml').read_text())
    (share / 'config' / 'heavy.yaml').write_text(yaml.safe_dump({**good, 'module': {**good['module'], 'mass': -1}}))
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path / 'prefix'))
    with pytest.raises(ConfigError) as caught:
        load_vehicle('package://fake_vehicles/config/broken.yaml')
    assert _one_line(caught.value).startswith('package://fake_vehicles/config/broken.yaml: <yaml>: invalid YAML')
    with pytest.raises(ConfigError) as caught:
        load_vehicle('package://fake_vehicles/config/heavy.yaml')
    assert _one_line(caught.value).startswith('package://fake_vehicles/config/heavy.yaml: module.mass: must be > 0')


def test_ament_prefix_path_in_order_then_sys_prefix(tmp_path, monkeypatch):
    def prefix(name: str, mass: float) -> Path:
        share = tmp_path / name / 'share' / 'fake_vehicles'
        (share / 'config').mkdir(parents=True)
        (share / 'package.xml').write_text('<package format="3"><name>fake_vehicles</name></package>')
        data = yaml.safe_load((REPO / 'config' / 'vehicles' / 'single.yaml').read_text())
        data['module']['mass'] = mass
        (share / 'config' / 'v.yaml').write_text(yaml.safe_dump(data))
        return tmp_path / name

    first, second, environment = prefix('first', 1.0), prefix('second', 2.0), prefix('venv', 3.0)
    (tmp_path / 'empty').mkdir()
    url = 'package://fake_vehicles/config/v.yaml'
    monkeypatch.setenv('AMENT_PREFIX_PATH', f'{tmp_path / "empty"}:{first}:{second}')
    assert load_vehicle(url).module.mass == 1.0
    monkeypatch.setenv('AMENT_PREFIX_PATH', f'{second}:{first}')
    assert load_vehicle(url).module.mass == 2.0
    monkeypatch.delenv('AMENT_PREFIX_PATH')
    monkeypatch.setattr(sys, 'prefix', str(environment))
    assert load_vehicle(url).module.mass == 3.0


def test_shipped_parameter_files_name_files_that_resolve_from_anywhere(tmp_path, monkeypatch):
    from modular_vtol_allocator.mavlink.output_map import load_output_map

    monkeypatch.chdir(tmp_path)
    urls = {}
    for path in sorted((REPO / 'config' / 'params').glob('*.yaml')):
        parameters = next(iter(yaml.safe_load(path.read_text()).values()))['ros__parameters']
        for key, value in parameters.items():
            if key.endswith('_file') and value:
                assert value.startswith('package://'), f'{path.name}: {key}: {value}'
                urls[(path.name, key)] = value
    assert ('allocator.yaml', 'vehicle_file') in urls and ('mavlink_bridge.yaml', 'output_map_file') in urls
    for (_, key), url in urls.items():
        if key == 'vehicle_file':
            assert load_vehicle(url).n_modules == 3
    bridge_vehicle = load_vehicle(urls[('mavlink_bridge.yaml', 'vehicle_file')])
    assert load_output_map(urls[('mavlink_bridge.yaml', 'output_map_file')], bridge_vehicle.n_modules)
