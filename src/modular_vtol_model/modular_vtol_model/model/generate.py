"""Standard formations: rings (planar, eq. 18 generalised) and vertical stacks (eq. 16).

Both stay within the vehicle file's bounds (:data:`modular_vtol_model.model.config.MAX_MODULES`
modules, lengths up to :data:`modular_vtol_model.model.config.MAX_DISTANCE`), so what
``modular-vtol generate`` writes the loader reads back. :func:`check_spacing` refuses a
formation whose modules overlap: centres closer than the module diameter (3-D distance,
as constraint (5) measures it; a stack's modules share one vertical axis).

>>> try:
...     check_spacing(stack(PROTOTYPE_MODULE, 3, 0.3))
... except ModelError as exc:
...     print(exc)
modules 0 and 1 overlap: centres 0.3 m apart, closer than the module diameter 0.4 m
"""

from __future__ import annotations

import numpy as np

from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.config import MAX_DISTANCE, MAX_MODULES
from modular_vtol_model.model.module import ModuleParams
from modular_vtol_model.model.vehicle import GEOMETRY_TOLERANCE, Vehicle, closest_pair

#: The prototype module of Section V-A (d = 0.1 m assumed, see docs/model.md).
PROTOTYPE_MODULE = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.204, k_lift_yaw=0.082)


def ring(module: ModuleParams, n_modules: int, radius: float, first_yaw: float = 0.0) -> Vehicle:
    """N modules evenly spaced on a horizontal circle, x axes at the centre.

    N = 2 is eq. (17) and N = 3 is eq. (18); N = 1 is a single module at the centre.
    """
    _check_count(n_modules, 'ring')
    if n_modules > 1 and not 0 < radius <= MAX_DISTANCE:
        raise ModelError(f'a ring of more than one module needs a radius in (0, {MAX_DISTANCE:g}] m, got {radius:g}')
    psi = first_yaw + 2 * np.pi * np.arange(n_modules) / n_modules
    r = np.full(n_modules, radius if n_modules > 1 else 0.0)
    return Vehicle.from_formation(module, psi, r, np.zeros(n_modules), name=f'ring{n_modules}')


def stack(module: ModuleParams, n_modules: int, spacing: float) -> Vehicle:
    """N modules on one vertical axis, ``spacing`` apart, centred on the centroid (eq. 16)."""
    _check_count(n_modules, 'stack')
    half_height = spacing * (n_modules - 1) / 2
    if n_modules > 1 and not (spacing > 0 and half_height <= MAX_DISTANCE):
        raise ModelError(
            f'a stack of more than one module needs spacing > 0 and its ends within '
            f'{MAX_DISTANCE:g} m of the centre, got spacing {spacing:g} m'
        )
    h = spacing * ((n_modules - 1) / 2 - np.arange(n_modules))
    return Vehicle.from_formation(module, np.zeros(n_modules), np.zeros(n_modules), h, name=f'stack{n_modules}')


def check_spacing(vehicle: Vehicle) -> None:
    """Refuse modules closer than the module diameter (3-D centre distance, as in (5)).

    Raises:
        ModelError: naming the closest pair (indices i < j) and their distance.
    """
    pair = closest_pair(vehicle.positions)
    diameter = vehicle.module.diameter
    if pair is not None and pair[2] < diameter - GEOMETRY_TOLERANCE:
        i, j, distance = pair
        raise ModelError(
            f'modules {i} and {j} overlap: centres {distance:.4g} m apart, '
            f'closer than the module diameter {diameter:.4g} m'
        )


def _check_count(n_modules: int, shape: str) -> None:
    if not 1 <= n_modules <= MAX_MODULES:
        raise ModelError(f'a {shape} needs 1 to {MAX_MODULES} modules, got {n_modules}')
