"""Reading the nodes' ``--params-file`` arguments: which files, which keys each sets, and
one line for a file that cannot be read (no ROS)."""

from __future__ import annotations

import pytest

from modular_vtol_allocator.ros.parameters import file_parameter_names, params_file_arguments, read_params_files


def test_params_files_are_taken_from_the_ros_arguments_only() -> None:
    argv = ['node', '--params-file', 'not-ros.yaml', '--ros-args', '-r', '__ns:=/vtol', '--params-file', 'a.yaml']
    argv += ['-p', 'x:=1', '--', '--params-file', 'user.yaml', '--ros-args', '--params-file', 'b.yaml']
    assert params_file_arguments(argv) == ['a.yaml', 'b.yaml']


def test_file_names_are_flattened_over_every_node_entry() -> None:
    data = {
        '/**': {'ros__parameters': {'mode': 'fa', 'position': {'kp': [1.0], 'ki': 2.0}}},
        'vtol': {'allocator_node': {'ros__parameters': {'mdoe': 'vt'}}},
    }
    assert file_parameter_names(data) == {'mode', 'position.kp', 'position.ki', 'mdoe'}


def test_a_missing_or_bad_file_is_one_line_naming_it(tmp_path) -> None:
    missing = tmp_path / 'missing.yaml'
    with pytest.raises(ValueError, match=f'cannot read parameter file {missing}: no such file or directory'):
        read_params_files([str(missing)])
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters: [unclosed\n')
    with pytest.raises(ValueError, match=f'parameter file {bad}, line 3: not valid YAML'):
        read_params_files([str(bad)])
    good = tmp_path / 'good.yaml'
    good.write_text('/**:\n  ros__parameters:\n    mdoe: vt\n')
    assert read_params_files([str(good)]) == {str(good): {'mdoe'}}
