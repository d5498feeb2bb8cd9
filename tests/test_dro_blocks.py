"""dr_cvar_block embedded in a tiny LP equals worst_case_cvar."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

from wdrmpc.config import Reformulation
from wdrmpc.dro import DRBlock, dr_cvar_block, worst_case_cvar


def _min_values(block: DRBlock, y0: np.ndarray) -> np.ndarray:
    """Minimise sum of the certified values with y fixed at y0; return each value."""
    ny = block.A_y.shape[1]
    nz = block.n_aux
    n_con = block.value_z.shape[0]
    a = sp.hstack([block.A_y, block.A_z], format="csr")
    obj = np.concatenate(
        [
            np.asarray(block.value_y.sum(axis=0)).ravel(),
            np.asarray(block.value_z.sum(axis=0)).ravel(),
        ]
    )
    bounds = np.vstack([np.column_stack([y0, y0]), np.column_stack([block.aux_lb, block.aux_ub])])
    res = linprog(obj, A_ub=a, b_ub=block.b, bounds=bounds, method="highs")
    assert res.status == 0, res.message
    y, z = res.x[:ny], res.x[ny:]
    assert z.shape == (nz,)
    vals = block.value_y @ y + block.value_z @ z + block.value_const
    assert vals.shape == (n_con,)
    return np.asarray(vals)


@pytest.mark.parametrize("method", [Reformulation.EXACT, Reformulation.LIPSCHITZ])
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("bounded", [True, False])
def test_block_certificate_equals_worst_case_cvar(method: Reformulation, seed: int,
                                                  bounded: bool) -> None:
    rng = np.random.default_rng(seed)
    n, d, n_con, ny = int(rng.integers(3, 12)), int(rng.integers(1, 4)), 3, 4
    x = rng.uniform(-1, 1, size=(n, d))
    lo, hi = -rng.uniform(1, 2, size=d), rng.uniform(1, 2, size=d)
    if bounded and seed % 2:
        lo[0] = -np.inf  # half-bounded coordinate
    support = (lo, hi) if bounded else None
    h0 = rng.normal(size=(n_con, d))
    g = sp.random_array((n_con * d, ny), density=0.5, random_state=seed, format="csr")
    y0 = rng.normal(size=ny)
    beta, eps = 0.85, float(rng.uniform(0.0, 0.6))
    block = dr_cvar_block(g, h0, x, beta, eps, support=support, method=method)
    got = _min_values(block, y0)
    h = h0 + (g @ y0).reshape(n_con, d)
    ref = [
        worst_case_cvar(x, h[c], beta, eps, support=support, method=method) for c in range(n_con)
    ]
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-7)
    # G = 0 path
    block0 = dr_cvar_block(None, h0, x, beta, eps, support=support, method=method, n_y=2)
    got0 = _min_values(block0, np.zeros(2))
    ref0 = [
        worst_case_cvar(x, h0[c], beta, eps, support=support, method=method) for c in range(n_con)
    ]
    np.testing.assert_allclose(got0, ref0, rtol=1e-6, atol=1e-7)


def test_block_shapes() -> None:
    x = np.zeros((5, 2))
    blk = dr_cvar_block(
        None, np.ones((3, 2)), x, 0.9, 0.1, support=(-np.ones(2), np.ones(2)), n_y=7
    )
    assert blk.A_y.shape == (blk.n_rows, 7)
    assert blk.A_z.shape == (blk.n_rows, blk.n_aux)
    assert blk.n_aux == 3 * (2 + 5 + 5 * 4)
    assert blk.n_rows == 3 * (2 * 5 + 2 * 5 * 2)
    lip = dr_cvar_block(None, np.ones((3, 2)), x, 0.9, 0.1, method=Reformulation.LIPSCHITZ, n_y=7)
    assert lip.n_rows == 3 * (2 * 5 + 2 * 2)
