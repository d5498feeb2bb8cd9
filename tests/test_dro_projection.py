"""kappa, voltage_cuts, and a stage-2-like LP: per-sample blocks vs projected cuts."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

from wdrmpc.config import Reformulation
from wdrmpc.dro import dr_cvar_block, kappa, voltage_cuts, worst_case_cvar, worst_case_cvar_batch


def _setup(seed: int, nk: int = 4, d: int = 3, n: int = 12, ng: int = 3) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "x": rng.uniform(-1, 1, size=(n, d)),
        "sup": (-np.full(d, 1.5), np.full(d, 1.2)),
        "m_res": rng.uniform(0.0, 1.0, size=(nk, d)),
        "m_g": rng.uniform(0.0, 1.0, size=(nk, ng)),
        "rng": rng,
    }


def test_kappa_and_homogeneity() -> None:
    s = _setup(0)
    x, sup = s["x"], s["sup"]
    kp, km = kappa(x, 0.9, 0.2, support=sup)
    np.testing.assert_allclose(kp, worst_case_cvar(x, np.ones(3), 0.9, 0.2, support=sup))
    np.testing.assert_allclose(km, worst_case_cvar(x, -np.ones(3), 0.9, 0.2, support=sup))
    for alpha in (0.0, 0.3, 2.5):
        np.testing.assert_allclose(
            worst_case_cvar(x, alpha * np.ones(3), 0.9, 0.2, support=sup), alpha * kp, atol=1e-8
        )


@pytest.mark.parametrize("method", [Reformulation.LIPSCHITZ, Reformulation.EXACT])
def test_voltage_cuts_upper_bound_and_gap(method: Reformulation) -> None:
    s = _setup(1)
    x, sup, mr, mg = s["x"], s["sup"], s["m_res"], s["m_g"]
    lo, hi = mg.min(axis=1), mg.max(axis=1)
    vc = voltage_cuts(mr, lo, hi, x, 0.9, 0.3, support=sup, method=method, tol=1e-3)
    assert vc.p_upper.shape == vc.q_upper.shape == vc.p_lower.shape
    assert np.all(vc.gap_upper <= 1e-3)
    assert np.all(vc.gap_lower <= 1e-3)
    ts = np.linspace(0.0, 1.0, 41)
    for t in ts:
        m = lo + t * (hi - lo)
        up = worst_case_cvar_batch(x, mr - m[:, None], 0.9, 0.3, support=sup, method=method)
        dn = worst_case_cvar_batch(x, -(mr - m[:, None]), 0.9, 0.3, support=sup, method=method)
        assert np.all(vc.upper(m) >= up - 1e-7)
        assert np.all(vc.lower(m) >= dn - 1e-7)
        # true gap <= 2 * reported midpoint gap
        assert np.all(vc.upper(m) - up <= 2 * vc.gap_upper + 1e-7)
        assert np.all(vc.lower(m) - dn <= 2 * vc.gap_lower + 1e-7)


def test_voltage_cuts_degenerate_and_max_points() -> None:
    s = _setup(2)
    x, mr = s["x"], s["m_res"]
    lo = np.array([0.2, 0.1, 0.0, 0.5])
    hi = np.array([0.2, 0.9, 1.0, 0.5])
    vc = voltage_cuts(mr, lo, hi, x, 0.9, 0.3, tol=1e-9, max_points=5)
    assert vc.n_cuts_upper[0] == 1
    assert vc.n_cuts_upper[3] == 1
    np.testing.assert_allclose(vc.p_upper[0], 0.0)
    ref = worst_case_cvar(x, mr[0] - 0.2, 0.9, 0.3)
    np.testing.assert_allclose(vc.upper(lo)[0], ref)
    assert max(g.size for g in vc.grid_upper) <= 5
    assert vc.p_upper.shape[1] == int(vc.n_cuts_upper.max())


def _bisection_reference(mr, lo, hi, x, beta, eps, sup, method, tol, max_points):
    """The grids of :func:`voltage_cuts` written one function at a time: start at
    ``{lo, mid, hi}`` and, round by round, bisect the intervals whose midpoint gap exceeds
    ``tol``, largest first, while the grid has room."""
    grids = []
    for k in range(mr.shape[0]):
        for sign in (1.0, -1.0):
            def phi(ms, k=k, sign=sign):
                cm = sign * (mr[k][None, :] - np.asarray(ms)[:, None])
                return worst_case_cvar_batch(x, cm, beta, eps, support=sup, method=method)

            if hi[k] - lo[k] <= 8 * np.finfo(float).eps * max(abs(lo[k]), abs(hi[k])):
                grids.append(np.array([lo[k]]))
                continue
            pts = np.array([lo[k], 0.5 * (lo[k] + hi[k]), hi[k]])
            vals = phi(pts)
            while True:
                mid = 0.5 * (pts[:-1] + pts[1:])
                gap = 0.5 * (vals[:-1] + vals[1:]) - phi(mid)
                room = max_points - pts.size
                bad = np.flatnonzero(gap > tol)
                if bad.size == 0 or room <= 0:
                    break
                bad = bad[np.argsort(-gap[bad], kind="stable")][:room]
                order = np.argsort(np.concatenate([pts, mid[bad]]), kind="stable")
                pts = np.concatenate([pts, mid[bad]])[order]
                vals = np.concatenate([vals, phi(mid[bad])])[order]
            grids.append(pts)
    return grids


@pytest.mark.parametrize(("seed", "method", "tol", "max_points"), [
    (3, Reformulation.LIPSCHITZ, 1e-4, 65), (4, Reformulation.LIPSCHITZ, 1e-7, 6),
    (5, Reformulation.EXACT, 1e-4, 9), (6, Reformulation.LIPSCHITZ, 1e-6, 2),
    (7, Reformulation.LIPSCHITZ, 1e-6, 3)])
def test_voltage_cuts_grids_are_the_per_function_bisection(seed, method, tol, max_points) -> None:
    """All functions are refined in one array per round: the grids, and the cuts through
    them, are those of refining each function on its own."""
    s = _setup(seed, nk=7, d=3, n=15)
    x, sup, mr, mg = s["x"], s["sup"], s["m_res"] - 0.3, s["m_g"]
    lo, hi = mg.min(axis=1), mg.max(axis=1)
    lo[2] = hi[2]  # one node with a single point
    vc = voltage_cuts(mr, lo, hi, x, 0.9, 0.2, support=sup, method=method, tol=tol,
                      max_points=max_points)
    ref = _bisection_reference(mr, lo, hi, x, 0.9, 0.2, sup, method, tol, max_points)
    got = [g for pair in zip(vc.grid_upper, vc.grid_lower, strict=True) for g in pair]
    assert len(got) == len(ref)
    for g, r in zip(got, ref, strict=True):
        np.testing.assert_allclose(g, r, rtol=0, atol=1e-12)
    for k in range(mr.shape[0]):  # each cut is the chord of two neighbouring grid points
        for grid, p, q, sign in ((vc.grid_upper[k], vc.p_upper[k], vc.q_upper[k], 1.0),
                                 (vc.grid_lower[k], vc.p_lower[k], vc.q_lower[k], -1.0)):
            v = worst_case_cvar_batch(x, sign * (mr[k][None, :] - grid[:, None]), 0.9, 0.2,
                                      support=sup, method=method)
            np.testing.assert_allclose(np.max(p[:, None] * grid[None, :] + q[:, None], axis=0),
                                       v, atol=1e-9)


def _solve_stage2(s: dict, method: Reformulation, use_cuts: bool, eps: float, beta: float) -> tuple:
    x, sup, mr, mg = s["x"], s["sup"], s["m_res"], s["m_g"]
    nk, d = mr.shape
    ng = mg.shape[1]
    cost = np.array([1.0, 1.3, 0.8])
    wu = np.array([2.0, 1.0, 3.0, 1.5])  # penalty per unit voltage margin
    ny = ng + nk
    obj_y = np.concatenate([cost, wu])
    a_eq = np.concatenate([np.ones(ng), np.zeros(nk)])[None, :]
    bounds_y = [(0, None)] * ng + [(None, None)] * nk
    if use_cuts:
        vc = voltage_cuts(
            mr, mg.min(axis=1), mg.max(axis=1), x, beta, eps, support=sup, method=method, tol=1e-5
        )
        j = vc.p_upper.shape[1]
        rows = []
        rhs = []
        for k in range(nk):
            for jj in range(j):
                r = np.zeros(ny)
                r[:ng] = vc.p_upper[k, jj] * mg[k]
                r[ng + k] = -1.0
                rows.append(r)
                rhs.append(-vc.q_upper[k, jj])
        res = linprog(
            obj_y,
            A_ub=np.array(rows),
            b_ub=rhs,
            A_eq=a_eq,
            b_eq=[1.0],
            bounds=bounds_y,
            method="highs",
        )
        assert res.status == 0
        return res.x[:ng], res.fun, float(np.max(vc.gap_upper))
    g = np.zeros((nk * d, ny))
    for k in range(nk):
        g[k * d : (k + 1) * d, :ng] = -np.outer(np.ones(d), mg[k])
    blk = dr_cvar_block(sp.csr_array(g), mr, x, beta, eps, support=sup, method=method)
    eu = sp.csr_array((-np.ones(nk), (np.arange(nk), ng + np.arange(nk))), shape=(nk, ny))
    a_ub = sp.vstack(
        [sp.hstack([blk.A_y, blk.A_z]), sp.hstack([blk.value_y + eu, blk.value_z])], format="csr"
    )
    b_ub = np.concatenate([blk.b, -blk.value_const])
    obj = np.concatenate([obj_y, np.zeros(blk.n_aux)])
    bounds = bounds_y + list(zip(blk.aux_lb, blk.aux_ub, strict=True))
    a_eq2 = np.concatenate([a_eq.ravel(), np.zeros(blk.n_aux)])[None, :]
    res = linprog(obj, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq2, b_eq=[1.0], bounds=bounds, method="highs")
    assert res.status == 0
    return res.x[:ng], res.fun, 0.0


@pytest.mark.parametrize("method", [Reformulation.EXACT, Reformulation.LIPSCHITZ])
@pytest.mark.parametrize("seed", [3, 4])
def test_stage2_blocks_vs_projected_cuts(method: Reformulation, seed: int) -> None:
    s = _setup(seed)
    beta, eps = 0.9, 0.15
    a_blk, f_blk, _ = _solve_stage2(s, method, False, eps, beta)
    a_cut, f_cut, gap = _solve_stage2(s, method, True, eps, beta)
    # the cuts are conservative but tight within the grid tolerance
    assert f_cut >= f_blk - 1e-7
    assert f_cut - f_blk <= 2 * gap * 7.5 + 1e-6
    # the cut decision is near-optimal for the true per-sample problem
    mg, mr = s["m_g"], s["m_res"]
    m = mg @ a_cut
    true_phi = worst_case_cvar_batch(
        s["x"], mr - m[:, None], beta, eps, support=s["sup"], method=method
    )
    true_obj = np.array([1.0, 1.3, 0.8]) @ a_cut + np.array([2.0, 1.0, 3.0, 1.5]) @ true_phi
    assert true_obj <= f_cut + 1e-7
    assert true_obj >= f_blk - 1e-7
    np.testing.assert_allclose(a_cut, a_blk, atol=2e-2)
