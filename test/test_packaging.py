"""The three packages are real ament_python packages, and every entry point resolves."""

from __future__ import annotations

import ast
import configparser
import importlib
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ('modular_vtol_model', 'modular_vtol_allocator', 'modular_vtol_sim')
EMAIL = re.compile(r'^[^@\s]+@[^@\s]+\.[a-z]{2,}$')


@pytest.mark.parametrize('package', PACKAGES)
def test_package_xml_format_3(package):
    root = ET.parse(REPO / 'src' / package / 'package.xml').getroot()
    assert root.tag == 'package' and root.get('format') == '3'
    assert root.findtext('name') == package
    maintainer = root.find('maintainer')
    assert maintainer is not None and EMAIL.match(maintainer.get('email', ''))
    assert root.findtext('license')
    assert 'python3-pytest' in [e.text for e in root.findall('test_depend')]
    assert root.findall('exec_depend')
    assert root.find('export/build_type').text == 'ament_python'


@pytest.mark.parametrize('package', PACKAGES)
def test_setup_cfg_script_dirs_and_resource_marker(package):
    cfg = configparser.ConfigParser()
    cfg.read(REPO / 'src' / package / 'setup.cfg')
    assert cfg['develop']['script_dir'] == f'$base/lib/{package}'
    assert cfg['install']['install_scripts'] == f'$base/lib/{package}'
    assert (REPO / 'src' / package / 'resource' / package).is_file()


def _entry_points(package):
    tree = ast.parse((REPO / 'src' / package / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values, strict=False):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    return [e.value for e in value.elts]
    raise AssertionError('no console_scripts')


@pytest.mark.parametrize('package', PACKAGES)
def test_every_entry_point_resolves_to_a_main(package):
    for entry in _entry_points(package):
        name, target = (part.strip() for part in entry.split('='))
        module_name, function = target.split(':')
        module = importlib.import_module(module_name)
        assert callable(getattr(module, function)), entry
        executable = REPO / '.venv' / 'lib' / package / name
        assert executable.is_file(), f'{executable} missing: run scripts/setup-venv'


def test_dependencies_point_one_way():
    """model imports neither allocator nor sim; allocator does not import sim."""

    def imported(package):
        names = set()
        for path in (REPO / 'src' / package / package).rglob('*.py'):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and node.module:
                    names.add(node.module.split('.')[0])
                elif isinstance(node, ast.Import):
                    names.update(alias.name.split('.')[0] for alias in node.names)
        return names

    assert not imported('modular_vtol_model') & {'modular_vtol_allocator', 'modular_vtol_sim', 'rclpy'}
    assert 'modular_vtol_sim' not in imported('modular_vtol_allocator')
    for package in ('modular_vtol_allocator', 'modular_vtol_sim'):
        depends = [e.text for e in ET.parse(REPO / 'src' / package / 'package.xml').getroot().findall('exec_depend')]
        assert 'modular_vtol_model' in depends
