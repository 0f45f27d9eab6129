"""The parameter declarations of every node, and the check of a node's parameter files.

Each node lists its parameters as :class:`ParameterSpec` (name, default, a description
with the unit, the allowed range, read-only or not) and declares them with
:func:`declare`. rclpy then describes them (``ros2 param describe``, the
``describe_parameters`` service) and refuses, before the node's own validation runs, a
run-time value outside the range and any change of a read-only parameter.

Ranges are inclusive (as ROS 2 defines them), so a float that must be "finite and > 0"
has the range [smallest positive double, largest double] and "finite and >= 0" has
[0, largest double]: NaN and Inf are outside both. A start-up value outside the range
stops the node with one line in the node's own words (``NAME must be finite and > 0,
got VALUE``).

Unknown keys: rclpy hands a node the overrides its parameter files and ``-p`` arguments
give it, and silently ignores those it never declares. :func:`unknown_parameters`
finds them once the node is built; :func:`report_unknown` (called by
:func:`.node_main.run_node`) logs one WARN line per key naming the key and the file it
came from, and with the parameter ``strict_parameters: true`` (every node declares it)
raises :class:`UnknownParameterError` instead: the node stops with exit status 2.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

#: The key of a node's parameters inside a ROS 2 parameter file.
ROS_PARAMETERS = 'ros__parameters'

#: Name of the parameter every node declares: unknown keys are an error (exit 2), not a warning.
STRICT_PARAMETERS = 'strict_parameters'

#: Largest value of a ROS integer parameter (int64).
INT64_MAX = 2**63 - 1


@dataclass(frozen=True)
class Range:
    """Inclusive bounds [low, high] of a numeric parameter and how the node words them."""

    low: float
    high: float
    text: str


#: Finite and > 0 (timeouts, periods, rates that must run).
POSITIVE = Range(math.ulp(0.0), sys.float_info.max, 'finite and > 0')
#: Finite and >= 0 (limits where 0 means none, holds that may be 0).
NON_NEGATIVE = Range(0.0, sys.float_info.max, 'finite and >= 0')
#: Integers >= 0 (counts).
COUNT = Range(0, INT64_MAX, '>= 0')


def closed(low: float, high: float) -> Range:
    """The range [low, high] (integers if both are ints)."""
    return Range(low, high, f'in [{low:g}, {high:g}]')


@dataclass(frozen=True)
class ParameterSpec:
    """One ROS parameter of a node.

    Attributes:
        name: the parameter name (dotted for nested keys).
        default: the default value; it fixes the parameter's type.
        description: what it is, with its unit.
        range: allowed values of a number (inclusive), or None.
        read_only: fixed once the node has started.
    """

    name: str
    default: Any
    description: str
    range: Range | None = None
    read_only: bool = False

    @property
    def type(self) -> Parameter.Type:
        """The ROS parameter type of :attr:`default`."""
        return Parameter.Type.from_parameter_value(self.default)

    def descriptor(self) -> ParameterDescriptor:
        """The ParameterDescriptor rclpy describes and enforces."""
        kind = self.type
        descriptor = ParameterDescriptor(
            name=self.name, type=kind.value, description=self.description, read_only=self.read_only
        )
        if self.range is not None:
            descriptor.additional_constraints = f'{self.range.text}'
            if kind is Parameter.Type.DOUBLE:
                bounds = FloatingPointRange(from_value=float(self.range.low), to_value=float(self.range.high), step=0.0)
                descriptor.floating_point_range = [bounds]
            elif kind is Parameter.Type.INTEGER:
                descriptor.integer_range = [
                    IntegerRange(from_value=int(self.range.low), to_value=int(self.range.high), step=1)
                ]
            else:
                raise TypeError(f'parameter {self.name}: a range needs a number default, got {self.default!r}')
        return descriptor


#: The parameter every node has besides its own (see the module docstring).
STRICT_SPEC = ParameterSpec(
    STRICT_PARAMETERS,
    False,
    'true: a key of the parameter files that is not a parameter of this node stops it (exit 2); false: a WARN line',
    read_only=True,
)


def declare(node: Node, specs: Iterable[ParameterSpec]) -> dict[str, Any]:
    """Declare ``specs`` (and :data:`STRICT_SPEC`) on ``node``; their values by name.

    Raises:
        ValueError: a parameter file or ``-p`` gives a value outside a range
            (``NAME must be finite and > 0, got VALUE``).
        rclpy.exceptions.InvalidParameterTypeException: a value of the wrong type.
    """
    values: dict[str, Any] = {}
    for spec in (*specs, STRICT_SPEC):
        try:
            values[spec.name] = node.declare_parameter(spec.name, spec.default, spec.descriptor()).value
        except InvalidParameterValueException:
            if spec.range is None:  # only a range makes a value of the right type invalid
                raise
            value = parameter_overrides(node)[spec.name].value
            raise ValueError(f'{spec.name} must be {spec.range.text}, got {value}') from None
    return values


def parameter_overrides(node: Node) -> dict[str, Parameter]:
    """The initial values the node was given (parameter files, ``-p``, the constructor's
    ``parameter_overrides``), by name. rclpy 7.1 keeps them in ``Node._parameter_overrides``
    and offers no public accessor."""
    return dict(getattr(node, '_parameter_overrides', {}))


def unknown_parameters(node: Node) -> list[str]:
    """Overrides given to ``node`` that it did not declare, sorted."""
    return sorted(name for name in parameter_overrides(node) if not node.has_parameter(name))


def file_parameter_names(data: Any) -> set[str]:
    """The parameter names (dotted) a parsed parameter file sets, over all its node entries."""
    names: set[str] = set()
    if not isinstance(data, Mapping):
        return names
    for entry in data.values():
        if isinstance(entry, Mapping):
            parameters = entry.get(ROS_PARAMETERS)
            if isinstance(parameters, Mapping):
                names.update(_flat_names(parameters))
            else:  # a nested namespace: {ns: {node: {ros__parameters: ...}}}
                names.update(file_parameter_names(entry))
    return names


def _flat_names(data: Mapping[str, Any], prefix: str = '') -> set[str]:
    names: set[str] = set()
    for key, value in data.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            names.update(_flat_names(value, f'{name}.'))
        else:
            names.add(name)
    return names


class UnknownParameterError(ValueError):
    """Keys of the parameter files that are not parameters of the node (strict mode)."""


def report_unknown(node: Node, files: Mapping[str, set[str]]) -> list[str]:
    """WARN once per key the node was given but did not declare, naming the key and the
    file that set it (``files``: path -> the names it sets; a key in none came from a
    ``-p`` argument). Returns the unknown keys.

    Raises:
        UnknownParameterError: some key is unknown and ``strict_parameters`` is true.
    """
    unknown = unknown_parameters(node)
    strict = node.has_parameter(STRICT_PARAMETERS) and bool(node.get_parameter(STRICT_PARAMETERS).value)
    problems = [f"unknown parameter '{name}' in {source_of(name, files)}" for name in unknown]
    if strict and problems:
        raise UnknownParameterError(f"{'; '.join(problems)} ({STRICT_PARAMETERS} is true)")
    for problem in problems:
        node.get_logger().warn(f'{problem}: not a parameter of {node.get_name()}, ignored')
    return unknown


def source_of(name: str, files: Mapping[str, set[str]]) -> str:
    """Where parameter ``name`` was set: the first file that sets it, else the command line."""
    for path, names in files.items():
        if name in names:
            return path
    return 'the command line (-p)'


def params_file_arguments(argv: Sequence[str]) -> list[str]:
    """The ``--params-file FILE`` paths among the ROS arguments of ``argv`` (those between
    ``--ros-args`` and ``--`` or the next ``--ros-args``)."""
    paths: list[str] = []
    in_ros_args = False
    items = list(argv)
    for index, item in enumerate(items):
        if item == '--ros-args':
            in_ros_args = True
        elif item == '--':
            in_ros_args = False
        elif in_ros_args and item == '--params-file' and index + 1 < len(items):
            paths.append(items[index + 1])
    return paths


def read_params_files(paths: Iterable[str]) -> dict[str, set[str]]:
    """Each parameter file's path -> the parameter names it sets.

    Raises:
        ValueError: a file is missing, unreadable or not YAML (one line naming it).
    """
    import yaml

    files: dict[str, set[str]] = {}
    for path in paths:
        try:
            text = Path(path).read_text(encoding='utf-8')
        except (OSError, UnicodeDecodeError) as exc:
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise ValueError(f'cannot read parameter file {path}: {reason.lower()}') from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            where = getattr(exc, 'problem_mark', None)
            line = f', line {where.line + 1}' if where is not None else ''
            raise ValueError(f'parameter file {path}{line}: not valid YAML') from None
        files[path] = file_parameter_names(data)
    return files
