"""The runner finds the parameter files from any working folder, and the Fast DDS profile
beside them that its nodes get when the user has set none."""

from __future__ import annotations

from pathlib import Path

import pytest

from modular_vtol_sim.ros.runner import default_params_dir, node_environment

REPO = Path(__file__).resolve().parents[2]


def test_parameter_files_are_found_from_another_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    found = default_params_dir()
    for name in ('allocator.yaml', 'controller.yaml', 'sim.yaml'):
        assert (found / name).read_bytes() == (REPO / 'config' / 'params' / name).read_bytes()


def test_a_config_folder_in_the_working_folder_comes_first(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / 'config' / 'params').mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    assert default_params_dir() == tmp_path / 'config' / 'params'


def test_the_nodes_get_the_writer_profile_when_none_is_set(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    shipped = str((REPO / 'config' / 'dds' / 'fastdds_writers.xml').resolve())
    nodes = node_environment({'ROS_DOMAIN_ID': '7'}, default_params_dir())
    assert nodes == {
        'ROS_DOMAIN_ID': '7',
        'FASTRTPS_DEFAULT_PROFILES_FILE': shipped,
        'FASTDDS_DEFAULT_PROFILES_FILE': shipped,
    }
    # an empty variable names nothing
    assert (
        node_environment({'FASTDDS_DEFAULT_PROFILES_FILE': ''}, default_params_dir())['FASTRTPS_DEFAULT_PROFILES_FILE']
        == shipped
    )


@pytest.mark.parametrize('variable', ['FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE'])
def test_a_profile_of_the_users_is_left_as_it_is(variable: str) -> None:
    users = {variable: '/etc/lab/fastdds.xml'}
    assert node_environment(users, REPO / 'config' / 'params') == users


def test_no_profile_is_set_when_none_lies_beside_the_parameter_files(tmp_path: Path) -> None:
    (tmp_path / 'config' / 'params').mkdir(parents=True)
    assert node_environment({'HOME': '/root'}, tmp_path / 'config' / 'params') == {'HOME': '/root'}
