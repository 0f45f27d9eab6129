"""The model's input checks: finite numbers, vectors and arrays, with the value named."""

from __future__ import annotations

import math

import numpy as np
import pytest

from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.validation import finite_array, finite_number, finite_vector


class OwnError(ValueError):
    """A caller's own exception type."""


def test_finite_number_accepts_numbers_and_numeric_text():
    assert finite_number(3, 'dt') == 3.0 and isinstance(finite_number(3, 'dt'), float)
    assert finite_number(np.float32(0.5), 'dt') == 0.5
    assert finite_number('-1.25', 'dt') == -1.25


@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf, 'abc', None, [1.0], 10**400])
def test_finite_number_refuses_the_rest_naming_it(value):
    with pytest.raises(ModelError, match='^dt must be a finite number, got '):
        finite_number(value, 'dt')


def test_finite_vector_flattens_copies_and_checks_size():
    source = np.array([[1.0], [2.0], [3.0]])
    vector = finite_vector(source, 3, 'force')
    assert vector.shape == (3,) and vector.dtype == np.float64
    vector[0] = 9.0
    assert source[0, 0] == 1.0  # a new array: the caller's data stays untouched
    assert finite_vector([1, 2, 3, 4, 5], None, 'yaws').tolist() == [1.0, 2.0, 3.0, 4.0, 5.0]


@pytest.mark.parametrize('value', [[1.0, 2.0], [1.0, 2.0, 3.0, 4.0], [1.0, np.nan, 3.0], [np.inf, 0, 0], ['a', 0, 0]])
def test_finite_vector_refuses_wrong_size_or_non_finite(value):
    with pytest.raises(ModelError, match='^torque must be 3 finite numbers, got '):
        finite_vector(value, 3, 'torque')


def test_finite_array_needs_the_exact_shape():
    assert finite_array([[1, 2, 3, 4]], (1, 4), 'commands').tolist() == [[1.0, 2.0, 3.0, 4.0]]
    for bad in ([1, 2, 3, 4], [[1, 2, 3, 4], [5, 6, 7, 8]], [[1, 2, 3, np.nan]], [[1, 2], [3]]):
        with pytest.raises(ModelError, match=r'^commands must be finite with shape \(1, 4\), got '):
            finite_array(bad, (1, 4), 'commands')


def test_caller_chooses_the_exception_type():
    with pytest.raises(OwnError, match='rate must be a finite number'):
        finite_number(math.nan, 'rate', error=OwnError)
    with pytest.raises(OwnError, match='wrench must be 6 finite numbers'):
        finite_vector([0.0] * 5, 6, 'wrench', error=OwnError)
    with pytest.raises(OwnError, match='attitude must be finite with shape'):
        finite_array(np.full((3, 3), np.nan), (3, 3), 'attitude', error=OwnError)


def test_message_is_one_short_line_for_huge_or_hostile_values():
    with pytest.raises(ModelError) as caught:
        finite_vector(np.full(10_000, np.nan), 3, 'force')
    assert len(str(caught.value)) < 300
    with pytest.raises(ModelError) as caught:
        finite_number('1\n2', 'dt')
    assert '\n' not in str(caught.value)
