"""Reading YAML files and checking their fields, for every loader of the project.

Vehicle files (:mod:`modular_vtol_model.config`), scenarios, controller gains and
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


def read_yaml_file(path: str | Path) -> Any:
    """The parsed content of a YAML file (None for an empty file).

    Raises:
        ConfigError: field ``<file>`` (missing or unreadable) or ``<yaml>`` (syntax, with
            the line and column).
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding='utf-8')
    except FileNotFoundError:
        raise ConfigError(source, '<file>', 'no such file') from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(source, '<file>', f'cannot read: {exc}') from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        problem = getattr(exc, 'problem', None) or 'syntax error'
        raise ConfigError(source, '<yaml>', f'invalid YAML{where}: {problem}') from None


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


def number(value: Any, source: str, field: str, *, positive: bool = False, non_negative: bool = False) -> float:
    """A finite float (booleans are not numbers), optionally > 0 or >= 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(source, field, f'must be a number, got {type_name(value)}')
    result = float(value)
    if not math.isfinite(result):
        raise ConfigError(source, field, f'must be finite, got {result}')
    if positive and result <= 0:
        raise ConfigError(source, field, f'must be > 0, got {result:g}')
    if non_negative and result < 0:
        raise ConfigError(source, field, f'must be >= 0, got {result:g}')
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
