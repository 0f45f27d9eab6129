"""One module: eq. (2) at the actual thrust and the stacked gain of eq. (3)."""

from __future__ import annotations

import numpy as np

from modular_vtol_model.model.module import ModuleParams, module_wrench, stacked_gain

MODULE = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.25, k_lift_yaw=0.125)


def test_module_wrench_rows_by_hand():
    inputs = np.array([[8.0, 0.2, -0.4, 0.1], [12.0, 0.0, 0.0, -0.3]])
    # kL = 1/4, kL' = 1/8: row 1 is [8, 8*0.2/4, -8*0.4/4, 8*0.1/8]
    expected = [[8.0, 0.4, -0.8, 0.1], [12.0, 0.0, 0.0, -0.45]]
    np.testing.assert_allclose(module_wrench(MODULE, inputs), expected, rtol=1e-15)


def test_module_wrench_equals_linear_gain_only_at_the_linearisation_thrust():
    rng = np.random.default_rng(1)
    alphas = rng.uniform(-0.4, 0.4, size=(5, 3))
    at_hover = np.column_stack([np.full(5, 10.0), alphas])
    gain = stacked_gain(MODULE, 10.0, 5)
    np.testing.assert_allclose(module_wrench(MODULE, at_hover).reshape(-1), gain * at_hover.reshape(-1), rtol=1e-14)
    above = np.column_stack([np.full(5, 11.0), alphas])
    lateral = module_wrench(MODULE, above)[:, 1:]
    np.testing.assert_allclose(lateral, 1.1 * module_wrench(MODULE, at_hover)[:, 1:], rtol=1e-14)


def test_stacked_gain_is_the_block_diagonal_of_k():
    thrust, n = 9.5, 3
    blocks = np.zeros((4 * n, 4 * n))
    for i in range(n):
        blocks[4 * i : 4 * i + 4, 4 * i : 4 * i + 4] = MODULE.gain(thrust)
    np.testing.assert_array_equal(np.diag(stacked_gain(MODULE, thrust, n)), blocks)
    assert stacked_gain(MODULE, thrust, n).tolist()[:4] == [1.0, 0.25 * 9.5, 0.25 * 9.5, 0.125 * 9.5]
