"""A vehicle's attainable-set report: Phi_f, Phi_tau (eq. 14), hover (eqs. 21-23), limits.

Pure data for the CLI (``modular-vtol analyze --json``, ``modular-vtol compare``) and
the figures. Units: N for forces, N m for torques, kg for masses; body FRD frame
(disturbance forces inertial NED, equal to body at the level hover attitude).
"""
from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from modular_vtol_model.hover import (
    force_set,
    hover_feasibility,
    max_balanced_payload,
    max_disturbance_force,
    torque_set,
    vt_set,
    wrench_set,
)
from modular_vtol_model.vehicle import Vehicle
from modular_vtol_model.zonotope import Zonotope

#: Directions (inertial NED) of the disturbance-force limits in the report.
DISTURBANCE_DIRECTIONS = {
    '+x': (1.0, 0.0, 0.0), '-x': (-1.0, 0.0, 0.0),
    '+y': (0.0, 1.0, 0.0), '-y': (0.0, -1.0, 0.0),
    '+z': (0.0, 0.0, 1.0), '-z': (0.0, 0.0, -1.0),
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


def attainable_summary(
    vehicle: Vehicle,
    disturbance_force: ArrayLike = (0.0, 0.0, 0.0),
    disturbance_torque: ArrayLike = (0.0, 0.0, 0.0),
    payload_offset_z: float = 0.0,
    payload_search_limit: float | None = None,
) -> dict[str, Any]:
    """Attainable sets, hover feasibility and limits of ``vehicle`` under (f_d, tau_d).

    Keys: ``force_set`` and ``torque_set`` (:func:`set_summary` at the hover wrench),
    ``hover`` (feasibility, eq. 22 flags, the hover wrench), ``wrench_hover_margin``
    (6-D, mixed units; 0 when rank B_FA < 6), ``wrench_hover_margin_relative`` (inside
    the 6-D set's affine hull), ``wrench_set_dimension``, ``wrench_margin_exact``,
    ``vt_hover_margin`` (4-D set of B_VT) and ``vt_margin_exact``, ``max_disturbance_force`` (N per direction of
    :data:`DISTURBANCE_DIRECTIONS`, None if hover is infeasible), ``max_payload_kg``
    (largest balanced payload on the body z axis, ``payload_offset_z`` m below the module
    centroid, None if hover holds up to ``max_payload_search_limit_kg``).
    """
    report = hover_feasibility(vehicle, disturbance_force, disturbance_torque)
    wrench = report.hover_wrench
    joint = wrench_set(vehicle)
    limit = max_balanced_payload(vehicle, payload_offset_z, disturbance_force, disturbance_torque,
                                 search_limit=payload_search_limit)
    limits = {
        key: max_disturbance_force(vehicle, direction, disturbance_torque)
        for key, direction in DISTURBANCE_DIRECTIONS.items()
    }
    return {
        'force_set': set_summary(force_set(vehicle), wrench[:3]),
        'torque_set': set_summary(torque_set(vehicle), wrench[3:]),
        'hover': {
            'feasible': report.feasible,
            'force_in_set': report.force_in_set,
            'torque_in_set': report.torque_in_set,
            'eq22_necessary_condition': report.necessary_condition,
            'disturbance_force': np.asarray(disturbance_force, dtype=float).tolist(),
            'disturbance_torque': np.asarray(disturbance_torque, dtype=float).tolist(),
            'hover_wrench': (wrench + 0.0).tolist(),
        },
        'wrench_hover_margin': report.wrench_margin + 0.0,
        'wrench_hover_margin_relative': report.wrench_margin_relative + 0.0,
        'wrench_set_dimension': report.wrench_dimension,
        'wrench_margin_exact': joint.exact_margin,
        'vt_hover_margin': report.vt_margin + 0.0,
        'vt_margin_exact': vt_set(vehicle).exact_margin,
        'max_disturbance_force': {k: None if v is None else v + 0.0 for k, v in limits.items()},
        'max_payload_kg': limit.mass,
        'max_payload_search_limit_kg': limit.search_limit,
        'max_payload_position': (limit.position + 0.0).tolist(),
    }
