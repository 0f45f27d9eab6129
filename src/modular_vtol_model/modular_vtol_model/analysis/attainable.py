"""A vehicle's attainable-set report: Phi_f, Phi_tau (eq. 14), hover (eqs. 21-23), limits.

Pure data for the CLI (``modular-vtol analyze --json``, ``modular-vtol compare``) and
the figures. Units: N for forces, N m for torques, kg for masses; body FRD frame
(disturbance forces inertial NED, equal to body at the level hover attitude).

Cost: hover feasibility, the disturbance limits and the payload search are LPs over the
4N module wrenches, seconds even for 1000 modules. The exact set geometry (facets,
vertices, volume, margins) grows with the cube of the number of generators and is
computed up to :data:`MAX_EXACT_SET_MODULES` modules; beyond, those keys are None,
``exact_sets`` is False and membership is decided by LPs, so every value is still exact
and finite, or absent.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from modular_vtol_model.analysis.hover import (
    force_attainable,
    force_set,
    hover_feasibility,
    hover_feasible,
    max_balanced_payload,
    max_disturbance_force,
    torque_attainable,
    torque_set,
    vt_set,
    wrench_set,
)
from modular_vtol_model.analysis.zonotope import Zonotope
from modular_vtol_model.model.effectiveness import matrix_rank
from modular_vtol_model.model.vehicle import Vehicle

#: Most modules for which the report computes the exact set geometry. Measured on this
#: project's 2-core machine, idle, vehicles of random geometry (no generators merged, the
#: worst case): Phi_tau's facets take 0.01 s at N = 16, 0.3 s at N = 64 and 2 s at
#: N = 128 (385 generators, cost ~ m^3), and would take ~16 s at N = 256; a 1000-module
#: ring's 1500 torque generators need ~1.1e6 planes x 1500 dot products (~13 GB). The
#: 6-D and 4-D margins are bounded by :data:`~modular_vtol_model.analysis.zonotope.MAX_FACET_CANDIDATES`.
MAX_EXACT_SET_MODULES = 128

#: Directions (inertial NED) of the disturbance-force limits in the report.
DISTURBANCE_DIRECTIONS = {
    '+x': (1.0, 0.0, 0.0),
    '-x': (-1.0, 0.0, 0.0),
    '+y': (0.0, 1.0, 0.0),
    '-y': (0.0, -1.0, 0.0),
    '+z': (0.0, 0.0, 1.0),
    '-z': (0.0, 0.0, -1.0),
}


def set_summary(z: Zonotope, point: ArrayLike) -> dict[str, Any]:
    """Size and shape of a 3-D attainable set and the margin of ``point`` in it.

    Keys: ``dimension``, ``n_generators``, ``volume``, ``n_vertices``, ``n_facets``,
    ``bounds`` ([lower (3,), upper (3,)] of the bounding box), ``hover_margin``
    (signed distance of ``point`` to the boundary; positive inside).
    """
    faces = z.faces3d()
    return {
        'dimension': z.dimension,
        'n_generators': z.n_generators,
        'volume': faces.volume,
        'n_vertices': faces.n_vertices,
        'n_facets': faces.n_facets,
        'bounds': [(faces.vertices.min(axis=0) + 0.0).tolist(), (faces.vertices.max(axis=0) + 0.0).tolist()],
        'hover_margin': z.signed_distance(point) + 0.0,
    }


def bounds_only_summary(
    matrix: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]
) -> dict[str, Any]:
    """The keys of :func:`set_summary` for a set too large for exact geometry:
    ``dimension`` (rank of the generators, ``A diag(upper - lower)``) and the exact ``bounds`` (support function along
    the axes: centre +/- |A| half-widths); the others None."""
    centre = matrix @ ((lower + upper) / 2.0)
    half = np.abs(matrix) @ ((upper - lower) / 2.0)
    return {
        'dimension': matrix_rank(matrix * (upper - lower)),
        'n_generators': None,
        'volume': None,
        'n_vertices': None,
        'n_facets': None,
        'bounds': [(centre - half + 0.0).tolist(), (centre + half + 0.0).tolist()],
        'hover_margin': None,
    }


def exact_sets_affordable(vehicle: Vehicle) -> bool:
    """Whether the report computes the exact set geometry (N <= :data:`MAX_EXACT_SET_MODULES`)."""
    return vehicle.n_modules <= MAX_EXACT_SET_MODULES


def attainable_summary(
    vehicle: Vehicle,
    disturbance_force: ArrayLike = (0.0, 0.0, 0.0),
    disturbance_torque: ArrayLike = (0.0, 0.0, 0.0),
    payload_offset_z: float = 0.0,
    payload_search_limit: float | None = None,
) -> dict[str, Any]:
    """Attainable sets, hover feasibility and limits of ``vehicle`` under (f_d, tau_d).

    Keys: ``exact_sets`` (:func:`exact_sets_affordable`), ``force_set`` and
    ``torque_set`` (:func:`set_summary` at the hover wrench, or
    :func:`bounds_only_summary`), ``hover`` (feasibility, eq. 22 flags, the hover
    wrench), ``wrench_hover_margin`` (6-D, mixed units; 0 when rank B_FA < 6), ``wrench_hover_margin_relative`` (inside
    the 6-D set's affine hull), ``wrench_set_dimension``, ``wrench_margin_exact``,
    ``vt_hover_margin`` (4-D set of B_VT) and ``vt_margin_exact`` (margins None without
    exact sets), ``max_disturbance_force`` (N per direction of
    :data:`DISTURBANCE_DIRECTIONS`, None if hover is infeasible), ``max_payload_kg``
    (largest balanced payload on the body z axis, ``payload_offset_z`` m below the module
    centroid, None if hover holds up to ``max_payload_search_limit_kg``).
    """
    exact = exact_sets_affordable(vehicle)
    sets = (_exact_sets if exact else _lp_sets)(vehicle, disturbance_force, disturbance_torque)
    limit = max_balanced_payload(
        vehicle, payload_offset_z, disturbance_force, disturbance_torque, search_limit=payload_search_limit
    )
    limits = {
        key: max_disturbance_force(vehicle, direction, disturbance_torque)
        for key, direction in DISTURBANCE_DIRECTIONS.items()
    }
    return {
        'exact_sets': exact,
        **sets,
        'max_disturbance_force': {k: None if v is None else v + 0.0 for k, v in limits.items()},
        'max_payload_kg': limit.mass,
        'max_payload_search_limit_kg': limit.search_limit,
        'max_payload_position': (limit.position + 0.0).tolist(),
    }


def _hover_section(
    feasible: bool,
    force_in: bool,
    torque_in: bool,
    disturbance_force: ArrayLike,
    disturbance_torque: ArrayLike,
    wrench: NDArray[np.float64],
) -> dict[str, Any]:
    return {
        'feasible': feasible,
        'force_in_set': force_in,
        'torque_in_set': torque_in,
        'eq22_necessary_condition': force_in and torque_in,
        'disturbance_force': np.asarray(disturbance_force, dtype=float).tolist(),
        'disturbance_torque': np.asarray(disturbance_torque, dtype=float).tolist(),
        'hover_wrench': (wrench + 0.0).tolist(),
    }


def _exact_sets(vehicle: Vehicle, disturbance_force: ArrayLike, disturbance_torque: ArrayLike) -> dict[str, Any]:
    """Set geometry and every margin, from the exact facets (eqs. 14, 21-23)."""
    report = hover_feasibility(vehicle, disturbance_force, disturbance_torque)
    wrench = report.hover_wrench
    return {
        'force_set': set_summary(force_set(vehicle), wrench[:3]),
        'torque_set': set_summary(torque_set(vehicle), wrench[3:]),
        'hover': _hover_section(
            report.feasible, report.force_in_set, report.torque_in_set, disturbance_force, disturbance_torque, wrench
        ),
        'wrench_hover_margin': report.wrench_margin + 0.0,
        'wrench_hover_margin_relative': report.wrench_margin_relative + 0.0,
        'wrench_set_dimension': report.wrench_dimension,
        'wrench_margin_exact': wrench_set(vehicle).exact_margin,
        'vt_hover_margin': report.vt_margin + 0.0,
        'vt_margin_exact': vt_set(vehicle).exact_margin,
    }


def _lp_sets(vehicle: Vehicle, disturbance_force: ArrayLike, disturbance_torque: ArrayLike) -> dict[str, Any]:
    """The same keys without facets: memberships by LP (exact), bounds, no margins."""
    wrench = vehicle.hover_wrench(
        np.asarray(disturbance_force, dtype=float), np.asarray(disturbance_torque, dtype=float)
    )
    lower, upper = vehicle.wrench_box()
    feasible = hover_feasible(vehicle, disturbance_force, disturbance_torque)
    return {
        'force_set': bounds_only_summary(vehicle.force_matrix, lower, upper),
        'torque_set': bounds_only_summary(vehicle.torque_matrix, lower, upper),
        'hover': _hover_section(
            feasible,
            force_attainable(vehicle, wrench[:3]),
            torque_attainable(vehicle, wrench[3:]),
            disturbance_force,
            disturbance_torque,
            wrench,
        ),
        'wrench_hover_margin': None,
        'wrench_hover_margin_relative': None,
        'wrench_set_dimension': matrix_rank(vehicle.fa_matrix * (upper - lower)),
        'wrench_margin_exact': False,
        'vt_hover_margin': None,
        'vt_margin_exact': False,
    }
