"""Random module parameters around the prototype's, for the allocator's property tests."""

from __future__ import annotations

import numpy as np

from modular_vtol_model.model.module import ModuleParams


def random_module(rng: np.random.Generator) -> ModuleParams:
    """Mass 1-2 kg, thrust range 0.6-2.5 N, vane limit 0.2-0.5 rad, lift gains and a
    centre-of-pressure offset drawn uniformly (six draws from ``rng``, in this order)."""
    return ModuleParams(
        mass=float(rng.uniform(1.0, 2.0)),
        thrust_range=float(rng.uniform(0.6, 2.5)),
        vane_limit=float(rng.uniform(0.2, 0.5)),
        k_lift=float(rng.uniform(0.1, 0.3)),
        k_lift_yaw=float(rng.uniform(0.04, 0.12)),
        cop_offset=float(rng.uniform(0.0, 0.2)),
    )
