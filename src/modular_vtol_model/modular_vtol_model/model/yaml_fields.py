"""Reading YAML files and checking their fields, for every loader of the project.

Vehicle files (:mod:`modular_vtol_model.model.config`), scenarios, controller gains and
MAVLink output maps all fail the same way: :class:`ConfigError` naming the file, the
field (dotted path, ``[k]`` for list items) and the problem, on one line.

>>> number(0.0, 'v.yaml', 'module.mass', positive=True)
Traceback (most recent call last):
  ...
modular_vtol_model.errors.ConfigError: v.yaml: module.mass: must be > 0, got 0
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from modular_vtol_model.errors import ConfigError

#: Largest YAML file read (bytes). The largest vehicle file the loader admits (1000
#: modules, as ``save_vehicle`` writes it) is about 90 kB; parameter, scenario and
#: output-map files are a few kB. 4 MiB leaves a factor of 40 and parses in ~1 s.
MAX_YAML_BYTES = 4 * 1024 * 1024

#: Deepest nesting of lists and mappings. The project's files nest at most 5 levels
#: (vehicle: root, modules, entry, position); 64 is far beyond them and far below
#: Python's recursion limit, which deeper nesting would exhaust.
MAX_YAML_DEPTH = 64

#: Most nodes (scalars, lists, mappings) a document may expand to, each alias counted
#: as a full copy of its anchor. A 1000-module vehicle file has ~10 000; the bound stops
#: alias bombs ("billion laughs": a few lines expanding to 10^9 nodes) before anything
#: walks the expanded tree.
MAX_YAML_NODES = 500_000

#: Most digits of a YAML integer. No field of the project needs more than a 64-bit
#: integer (19 digits); a 400-digit integer overflows every conversion to float.
MAX_INTEGER_DIGITS = 20

_MERGE_TAG = 'tag:yaml.org,2002:merge'


class _StrictLoader(getattr(yaml, 'CSafeLoader', yaml.SafeLoader)):  # type: ignore[misc]  # PyYAML has no stubs: base is Any
    """PyYAML's safe loader (libyaml's parser when present), refusing duplicate keys and
    oversized integers with their line."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        """Refuse a key given twice in one mapping (YAML forbids it; PyYAML would keep the
        last silently). Keys merged in with ``<<`` may be overridden, as YAML says."""
        first_line: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == _MERGE_TAG:
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in first_line
            except TypeError:  # unhashable: the base class reports it with its line
                continue
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    None, None, f'duplicate key {key!r} (first at line {first_line[key] + 1})', key_node.start_mark
                )
            first_line[key] = key_node.start_mark.line
        mapping: dict[Any, Any] = super().construct_mapping(node, deep=deep)
        return mapping

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        """An integer of at most :data:`MAX_INTEGER_DIGITS` digits."""
        digits = sum(c.isdigit() for c in str(node.value))
        if digits > MAX_INTEGER_DIGITS:
            raise yaml.constructor.ConstructorError(
                None, None, f'integer of {digits} digits (at most {MAX_INTEGER_DIGITS})', node.start_mark
            )
        return int(super().construct_yaml_int(node))


_StrictLoader.add_constructor('tag:yaml.org,2002:int', _StrictLoader.construct_yaml_int)


def read_yaml_file(path: str | Path) -> Any:
    """The parsed content of a YAML file (None for an empty file).

    Bounded before anything is built: at most :data:`MAX_YAML_BYTES` bytes,
    :data:`MAX_YAML_DEPTH` levels of nesting and :data:`MAX_YAML_NODES` nodes with
    aliases expanded (no recursive aliases); then no key twice in a mapping and no
    integer beyond :data:`MAX_INTEGER_DIGITS` digits.

    Raises:
        ConfigError: field ``<file>`` (missing, unreadable, not UTF-8 or too large) or
            ``<yaml>`` (syntax, nesting, size, aliases, duplicate keys, values that no
            type can hold; with the line and column where known).
    """
    source = str(path)
    try:
        with open(path, 'rb') as stream:
            raw = stream.read(MAX_YAML_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(source, '<file>', 'no such file') from None
    except OSError as exc:
        raise ConfigError(source, '<file>', f'cannot read: {exc}') from None
    if len(raw) > MAX_YAML_BYTES:
        raise ConfigError(source, '<file>', f'larger than {MAX_YAML_BYTES} bytes')
    try:
        text = raw.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise ConfigError(source, '<file>', f'cannot read: {exc}') from None
    try:
        _check_structure(text, source)
        return yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a safe loader
    except ConfigError:
        raise
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        problem = getattr(exc, 'problem', None) or 'syntax error'
        raise ConfigError(source, '<yaml>', f'invalid YAML{where}: {problem}') from None
    except (ValueError, OverflowError) as exc:  # e.g. a timestamp of month 13
        raise ConfigError(source, '<yaml>', f'invalid value: {exc}') from None
    except (RecursionError, MemoryError):  # the bounds above should make these unreachable
        raise ConfigError(source, '<yaml>', 'too deeply nested or too large to parse') from None


def _check_structure(text: str, source: str) -> None:
    """Refuse a document nested deeper than :data:`MAX_YAML_DEPTH` or expanding to more
    than :data:`MAX_YAML_NODES` nodes, from the parser's event stream (no tree is built,
    so neither recursion nor memory grows with the input)."""
    expanded = 0
    anchor_sizes: dict[str, int | None] = {}  # None while the anchored node is open
    open_nodes: list[tuple[str | None, int]] = []  # (anchor, expanded count at its start)
    for event in yaml.parse(text, Loader=_StrictLoader):
        line = event.start_mark.line + 1
        if isinstance(event, yaml.AliasEvent):
            size = anchor_sizes.get(event.anchor)
            if size is None:
                problem = 'recursive' if event.anchor in anchor_sizes else 'undefined'
                raise ConfigError(source, '<yaml>', f'{problem} alias *{event.anchor} at line {line}')
            expanded += size
        elif isinstance(event, yaml.ScalarEvent):
            expanded += 1
            if event.anchor is not None:
                anchor_sizes[event.anchor] = 1
        elif isinstance(event, yaml.CollectionStartEvent):
            if len(open_nodes) >= MAX_YAML_DEPTH:
                raise ConfigError(source, '<yaml>', f'nested deeper than {MAX_YAML_DEPTH} levels at line {line}')
            if event.anchor is not None:
                anchor_sizes[event.anchor] = None
            open_nodes.append((event.anchor, expanded))
            expanded += 1
        elif isinstance(event, yaml.CollectionEndEvent):
            anchor, start = open_nodes.pop()
            if anchor is not None:
                anchor_sizes[anchor] = expanded - start
        elif isinstance(event, yaml.DocumentEndEvent):
            anchor_sizes.clear()
        if expanded > MAX_YAML_NODES:
            raise ConfigError(source, '<yaml>', f'more than {MAX_YAML_NODES} nodes (aliases expanded) at line {line}')


def mapping(value: Any, source: str, field: str) -> Mapping[str, Any]:
    """``value`` if it is a mapping."""
    if not isinstance(value, Mapping):
        raise ConfigError(source, field, f'must be a mapping, got {type_name(value)}')
    return value


def no_unknown(value: Mapping[str, Any], allowed: set[str], source: str, prefix: str) -> None:
    """Reject keys of ``value`` outside ``allowed``; ``prefix`` is the parent's dotted path
    with its trailing dot (``''`` at the top)."""
    for key in value:
        if key not in allowed:
            raise ConfigError(source, f'{prefix}{key}', f"unknown key (known: {', '.join(sorted(allowed))})")


def number(
    value: Any,
    source: str,
    field: str,
    *,
    positive: bool = False,
    non_negative: bool = False,
    bounds: tuple[float, float] | None = None,
    unit: str = '',
) -> float:
    """A finite float (booleans are not numbers), optionally > 0 or >= 0, and within the
    closed interval ``bounds`` (``unit`` names its unit in the message)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(source, field, f'must be a number, got {type_name(value)}')
    try:
        result = float(value)
    except OverflowError:  # an int beyond float's range (only from Python callers)
        raise ConfigError(source, field, 'must be finite, got an integer beyond the float range') from None
    if not math.isfinite(result):
        raise ConfigError(source, field, f'must be finite, got {result}')
    if positive and result <= 0:
        raise ConfigError(source, field, f'must be > 0, got {result:g}')
    if non_negative and result < 0:
        raise ConfigError(source, field, f'must be >= 0, got {result:g}')
    if bounds is not None and not bounds[0] <= result <= bounds[1]:
        suffix = f' {unit}' if unit else ''
        raise ConfigError(source, field, f'must be in [{bounds[0]:g}, {bounds[1]:g}]{suffix}, got {result:g}')
    return result


def vector3(value: Any, source: str, field: str) -> NDArray[np.float64]:
    """Three finite numbers, (3,)."""
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ConfigError(source, field, f'must be a list of 3 numbers, got {type_name(value)}')
    return np.array([number(v, source, f'{field}[{k}]') for k, v in enumerate(value)])


def type_name(value: Any) -> str:
    """How a YAML value is named in messages."""
    if value is None:
        return 'nothing'
    names = {dict: 'a mapping', list: 'a list', str: 'a string', bool: 'a boolean'}
    return names.get(type(value), type(value).__name__)
