"""The runner finds the parameter files from any working folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from modular_vtol_sim.ros.runner import default_params_dir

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
