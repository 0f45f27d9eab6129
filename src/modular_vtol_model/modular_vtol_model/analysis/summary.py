"""A vehicle's structural summary: mass, hover thrust, ranks (12)-(13), Assumptions 1-2.

Pure data for reports: the CLI prints it or dumps it as JSON.
"""

from __future__ import annotations

from typing import Any

from modular_vtol_model.model.vehicle import Vehicle


def structural_summary(vehicle: Vehicle) -> dict[str, Any]:
    """Ranks, mass properties and assumptions of ``vehicle`` (SI units, paper frames).

    Keys: ``name``, ``n_modules``, ``total_mass`` (kg), ``center_of_mass`` (m, structure
    frame FRD), ``hover_thrust_per_module`` (N, T_hov = M_m g / N), ``rank_fa``,
    ``rank_vt``, ``fully_actuated`` (12), ``vectored_thrust`` (13), ``assumption1``
    (15), ``assumption2`` (20), ``inertia`` (kg m^2), ``min_module_spacing`` (m),
    ``modules_overlap`` (spacing below the module diameter), ``formation`` (psi, r, h).
    """
    rank_fa, rank_vt = vehicle.ranks()
    f = vehicle.formation
    spacing = vehicle.min_module_spacing()
    return {
        'name': vehicle.name,
        'n_modules': vehicle.n_modules,
        'total_mass': vehicle.total_mass,
        'payload_mass': vehicle.payload.mass if vehicle.payload else 0.0,
        'center_of_mass': (vehicle.center_of_mass + 0.0).tolist(),
        'hover_thrust_per_module': vehicle.hover_thrust,
        'rank_fa': rank_fa,
        'rank_vt': rank_vt,
        'fully_actuated': rank_fa == 6,
        'vectored_thrust': rank_vt == 4,
        'assumption1': vehicle.assumption1(),
        'assumption2': vehicle.assumption2(),
        'inertia': vehicle.inertia.tolist(),
        'min_module_spacing': None if spacing == float('inf') else spacing,
        'modules_overlap': spacing < vehicle.module.diameter,
        'formation': {'psi': (f.psi + 0.0).tolist(), 'r': (f.r + 0.0).tolist(), 'h': (f.h + 0.0).tolist()},
    }
