"""Input checks of the model: finite numbers, vectors and arrays, or an error naming the value.

Every public function of the model that takes numbers from a user (a command line, a
YAML file, a ROS message) checks them here, so that NaN, Inf and wrong shapes are
refused with one message format. ``error`` lets a caller raise its own exception type
(it is called with the message); the default is :class:`ModelError`.

>>> finite_vector([1, 2, 3], 3, 'force').tolist()
[1.0, 2.0, 3.0]
>>> finite_vector([1.0, float('nan'), 0.0], 3, 'force')
Traceback (most recent call last):
    ...
modular_vtol_model.errors.ModelError: force must be 3 finite numbers, got [1.0, nan, 0.0]
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import SupportsFloat, SupportsIndex

import numpy as np
from numpy.typing import ArrayLike, NDArray

from modular_vtol_model.errors import ModelError, one_line

#: Longest quotation of a rejected value in a message (characters): enough to show a
#: wrench or a module's inputs, short enough for one log line when a whole array is bad.
MAX_SHOWN_LENGTH = 200

#: What the checks raise: an exception type (or any callable) taking the message.
ErrorFactory = Callable[[str], Exception]

#: What ``float()`` converts; anything else (None, a list) is refused like NaN.
FloatLike = SupportsFloat | SupportsIndex | str | bytes


def finite_number(value: FloatLike, name: str, error: ErrorFactory = ModelError) -> float:
    """``value`` as a finite float.

    >>> finite_number('2.5', 'dt')
    2.5
    >>> finite_number(float('inf'), 'dt', error=ValueError)
    Traceback (most recent call last):
        ...
    ValueError: dt must be a finite number, got inf
    """
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        raise error(f'{name} must be a finite number, got {_shown(value)}') from None
    if not math.isfinite(number):
        raise error(f'{name} must be a finite number, got {_shown(value)}')
    return number


def finite_vector(
    value: ArrayLike, size: int | None, name: str, error: ErrorFactory = ModelError
) -> NDArray[np.float64]:
    """``value`` flattened to a new 1-D float array of finite entries, exactly ``size`` of
    them unless ``size`` is None.

    >>> finite_vector([[0.5], [1.0]], None, 'yaws').tolist()
    [0.5, 1.0]
    >>> finite_vector([0.0, 1.0], 3, 'torque')
    Traceback (most recent call last):
        ...
    modular_vtol_model.errors.ModelError: torque must be 3 finite numbers, got [0.0, 1.0]
    """
    requirement = 'finite numbers' if size is None else f'{size} finite numbers'
    vector = _as_float_array(value, name, requirement, error).reshape(-1)
    if (size is not None and vector.shape != (size,)) or not np.isfinite(vector).all():
        raise error(f'{name} must be {requirement}, got {_shown(value)}')
    return vector


def finite_array(
    value: ArrayLike, shape: tuple[int, ...], name: str, error: ErrorFactory = ModelError
) -> NDArray[np.float64]:
    """``value`` as a new float array of exactly ``shape``, all entries finite.

    >>> finite_array([[1, 0], [0, 1]], (2, 2), 'matrix').tolist()
    [[1.0, 0.0], [0.0, 1.0]]
    >>> finite_array([1, 2], (2, 2), 'matrix')
    Traceback (most recent call last):
        ...
    modular_vtol_model.errors.ModelError: matrix must be finite with shape (2, 2), got [1, 2]
    """
    requirement = f'finite with shape {tuple(shape)}'
    array = _as_float_array(value, name, requirement, error)
    if array.shape != tuple(shape) or not np.isfinite(array).all():
        raise error(f'{name} must be {requirement}, got {_shown(value)}')
    return array


def _as_float_array(value: ArrayLike, name: str, requirement: str, error: ErrorFactory) -> NDArray[np.float64]:
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise error(f'{name} must be {requirement}, got {_shown(value)}') from None


def _shown(value: object) -> str:
    """``value`` quoted for a one-line message: lists for arrays, cut at :data:`MAX_SHOWN_LENGTH`."""
    shown = value.tolist() if isinstance(value, np.ndarray) else value
    return one_line(repr(shown) if isinstance(shown, str) else str(shown), MAX_SHOWN_LENGTH)


__all__ = ['ErrorFactory', 'FloatLike', 'finite_array', 'finite_number', 'finite_vector']
