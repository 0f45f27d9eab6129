"""3-vectors and 3x3 matrices inside numba kernels, shared by the controller and the plant.

A vector is a tuple of three floats and a matrix the tuple of its three rows: numba keeps
tuples in registers, where each 3-element array would be a heap allocation. Every sum
of products starts from +0.0, as numpy's matrix product does, so a zero entry is never
-0.0 (which would flip the sign of an ``atan2`` or a ``copysign`` downstream) and a
kernel agrees bit for bit with the numpy expression it replaces.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

#: A 3-vector (the frame is the caller's to name).
Vector = tuple[float, float, float]
#: A 3x3 matrix as its three rows.
Matrix = tuple[Vector, Vector, Vector]


@njit(cache=True)
def add_scaled(x: Vector, scale: float, y: Vector) -> Vector:
    """``x + scale y`` for two 3-vectors in the same frame."""
    return (x[0] + scale * y[0], x[1] + scale * y[1], x[2] + scale * y[2])


@njit(cache=True)
def cross(a: Vector, b: Vector) -> Vector:
    """``a x b = skew(a) b`` for two 3-vectors in the same frame."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True)
def apply(matrix: Matrix, x: Vector) -> Vector:
    """``matrix x``: x in the matrix's source frame, the result in its target frame."""
    return (
        0.0 + matrix[0][0] * x[0] + matrix[0][1] * x[1] + matrix[0][2] * x[2],
        0.0 + matrix[1][0] * x[0] + matrix[1][1] * x[1] + matrix[1][2] * x[2],
        0.0 + matrix[2][0] * x[0] + matrix[2][1] * x[1] + matrix[2][2] * x[2],
    )


@njit(cache=True)
def apply_transposed(matrix: Matrix, x: Vector) -> Vector:
    """``matrix^T x``: x in the matrix's target frame, the result in its source frame."""
    return (
        0.0 + matrix[0][0] * x[0] + matrix[1][0] * x[1] + matrix[2][0] * x[2],
        0.0 + matrix[0][1] * x[0] + matrix[1][1] * x[1] + matrix[2][1] * x[2],
        0.0 + matrix[0][2] * x[0] + matrix[1][2] * x[1] + matrix[2][2] * x[2],
    )


@njit(cache=True)
def product(a: Matrix, b: Matrix) -> Matrix:
    """``a b``."""
    columns = ((b[0][0], b[1][0], b[2][0]), (b[0][1], b[1][1], b[2][1]), (b[0][2], b[1][2], b[2][2]))
    return (apply(columns, a[0]), apply(columns, a[1]), apply(columns, a[2]))


@njit(cache=True, inline='always')
def rows(flat: NDArray[np.float64], offset: int) -> Matrix:
    """The 3x3 matrix stored row-major in the 1-D ``flat`` from ``offset``."""
    return (
        (flat[offset], flat[offset + 1], flat[offset + 2]),
        (flat[offset + 3], flat[offset + 4], flat[offset + 5]),
        (flat[offset + 6], flat[offset + 7], flat[offset + 8]),
    )


@njit(cache=True, inline='always')
def matrix(array: NDArray[np.float64]) -> Matrix:
    """The (3, 3) ``array`` as a matrix (no view of it is made: a view counts a reference)."""
    return (
        (array[0, 0], array[0, 1], array[0, 2]),
        (array[1, 0], array[1, 1], array[1, 2]),
        (array[2, 0], array[2, 1], array[2, 2]),
    )


@njit(cache=True, inline='always')
def store(array: NDArray[np.float64], offset: int, x: Vector) -> None:
    """Write ``x`` into ``array[offset:offset + 3]``."""
    for i in range(3):
        array[offset + i] = x[i]


@njit(cache=True)
def is_finite(x: Vector) -> bool:
    """Whether no entry is NaN or +-Inf (the sum also overflows only past 1e308: divergence too)."""
    return math.isfinite(x[0] + x[1] + x[2])
