"""The projected DR unit with a level per row (risk allocation, joint target).

Same LP rows as :class:`~wdrmpc.mpc.ProjectedDR` (``u_g >= kappa alpha_g``, voltage cuts
``u^V_k >= p_j m_k + q_j``), with constants that depend on each row's budget
``delta = 1 - beta_i`` (:mod:`wdrmpc.dro._allocation`):

* generator rows: ``kappa`` per slot *and DG* from the exact, support-aware
  one-dimensional worst case of the total error ``s_t`` (exact for ``c = +-1`` with the
  l1 metric on a box, :func:`wdrmpc.dro._level_cvar.cvar_levels_1d`);
* voltage rows: the convex function ``phi_k(m)`` of each (slot, node, side) is either the
  Lipschitz bound at the row's level or the robust value over the support box (both
  valid upper bounds of the exact worst case, both convex in ``m``); the row uses the
  smaller one at its reference ``m`` (the last plan's, else the interval's midpoint).
  The Lipschitz bound grows like ``eps / delta`` and is the tighter one for rows with a
  real budget; the robust one for rows that got (almost) none.

The grid of ``m`` is fixed per node (the interval's ends, the kinks ``M[k, res]`` of the
robust function inside it, then bisection of the widest gaps up to ``points``), so every
level and every radius gives the same LP pattern: a candidate allocation or radius is a
warm update of the one persistent LP, never a rebuild. On this grid the robust function
is interpolated exactly (its kinks are grid points) and the Lipschitz one from above.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from wdrmpc.dro import RiskAllocation, cvar_levels_1d, lipschitz_levels, robust_rows
from wdrmpc.mpc._dr import ProjectedDR

__all__ = ["LEVEL_GRID_POINTS", "build_level_dr", "level_grid"]

#: Grid points of ``m`` per node (``points - 1`` cuts per node, side and slot).
LEVEL_GRID_POINTS = 9


def level_grid(m_rule: np.ndarray, m_res: np.ndarray, points: int = LEVEL_GRID_POINTS
               ) -> np.ndarray:
    """(L, points) grid of ``m`` per non-root node (repeated point for a degenerate node)."""
    lo, hi = m_rule.min(axis=1), m_rule.max(axis=1)
    out = np.empty((m_rule.shape[0], points))
    for k in range(m_rule.shape[0]):
        if hi[k] - lo[k] <= 1e-15:
            out[k] = lo[k]
            continue
        inner = m_res[k][(m_res[k] > lo[k]) & (m_res[k] < hi[k])]
        pts = np.unique(np.concatenate([[lo[k], hi[k]], inner]))
        if pts.size > points:  # keep the ends and the kinks nearest to even spacing
            keep = np.unique(np.round(np.linspace(0, pts.size - 1, points)).astype(int))
            pts = pts[keep]
        while pts.size < points:
            gaps = np.diff(pts)
            i = int(np.argmax(gaps))
            pts = np.insert(pts, i + 1, 0.5 * (pts[i] + pts[i + 1]))
        out[k] = pts
    return out


#: The radius-free parts of recent voltage rows (:func:`_voltage_parts`): a calibration
#: tries one radius after another on the same samples and levels, and their sorting is
#: most of a build. Keyed by the arrays' identities, each entry holding the arrays (so an
#: identity cannot be reused while its entry lives).
_PARTS: OrderedDict[tuple[object, ...], tuple[tuple[np.ndarray, ...],
                                               tuple[np.ndarray, np.ndarray, np.ndarray]]] = (
    OrderedDict())
_PARTS_MAX = 4096


def _voltage_parts(
    samples: np.ndarray, t: int, m_res: np.ndarray, m: np.ndarray, delta: np.ndarray,
    lo: np.ndarray, hi: np.ndarray, sign: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(CVaR_emp, ||c||_inf, robust)`` of ``sign (M[k,res] - m 1)^T xi`` at slot ``t``,
    each (L, P): everything of :func:`_voltage_values` but the radius.

    ``samples`` (N, H, R); ``m`` (L, P) points; ``delta`` (L,) levels.
    """
    key = (id(samples), t, id(m_res), id(m), float(sign), delta.tobytes(), lo.tobytes(),
           hi.tobytes())
    hit = _PARTS.get(key)
    if hit is not None and hit[0][0] is samples and hit[0][1] is m_res and hit[0][2] is m:
        _PARTS.move_to_end(key)
        return hit[1]
    n_l, n_p = m.shape
    c = sign * (m_res[:, None, :] - m[:, :, None])  # (L, P, R)
    c2 = c.reshape(n_l * n_p, c.shape[-1])
    vals = c2 @ samples[:, t, :].T  # (L P, N)
    d = np.repeat(delta, n_p)
    emp = lipschitz_levels(vals, d, 0.0).reshape(n_l, n_p)
    norm = np.abs(c2).max(axis=1, initial=0.0).reshape(n_l, n_p)
    rob = robust_rows(c2, lo, hi).reshape(n_l, n_p)
    _PARTS[key] = ((samples, m_res, m), (emp, norm, rob))
    if len(_PARTS) > _PARTS_MAX:
        _PARTS.popitem(last=False)
    return emp, norm, rob


def _voltage_values(
    samples: np.ndarray, t: int, m_res: np.ndarray, m: np.ndarray, delta: np.ndarray,
    eps: float, lo: np.ndarray, hi: np.ndarray, sign: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Lipschitz and robust values of ``sign (M[k,res] - m 1)^T xi`` at slot ``t``:
    ``CVaR_emp,{1-delta} + eps ||c||_inf / delta`` (``+inf`` at ``delta = 0`` unless
    ``eps ||c||_inf = 0``) and the support box's worst case, two (L, P) arrays."""
    emp, norm, rob = _voltage_parts(samples, t, m_res, m, delta, lo, hi, sign)
    en = eps * norm
    d = np.broadcast_to(np.asarray(delta, dtype=float)[:, None], en.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        extra = np.where(en > 0, en / d, 0.0)
    return emp + extra, rob


#: The grids' midpoints (the rows' default reference), one array per grid so that the
#: cache of :func:`_voltage_parts` sees the same points again
_MIDS: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()


def _midpoints(grid: np.ndarray) -> np.ndarray:
    hit = _MIDS.get(id(grid))
    if hit is not None and hit[0] is grid:
        return hit[1]
    mid = (0.5 * (grid[:, 0] + grid[:, -1]))[:, None]
    _MIDS[id(grid)] = (grid, mid)
    if len(_MIDS) > 64:
        _MIDS.popitem(last=False)
    return mid


def build_level_dr(
    *,
    m_rule: np.ndarray,
    m_res: np.ndarray,
    samples: np.ndarray,
    support: tuple[np.ndarray, np.ndarray],
    epsilon: float,
    allocation: RiskAllocation,
    n_gen: int,
    grid: np.ndarray,
    m_ref: np.ndarray | None = None,
    sides: np.ndarray | None = None,
) -> ProjectedDR:
    """Projected DR rows for every slot at the allocation's levels.

    ``samples`` (N, H, R) PV errors, ``support`` each (H, R), ``grid`` from
    :func:`level_grid`, ``m_ref`` (H, L) the reference ``m`` of each row (default: the
    midpoint of its interval), ``sides`` (H, 2, L) which limits can bind in each slot
    (free cut rows where one cannot).
    """
    lo_s, hi_s = support
    n, h, _ = samples.shape
    n_l = m_rule.shape[0]
    tot = samples.sum(axis=2)  # (N, H)
    s_lo, s_hi = lo_s.sum(axis=1), hi_s.sum(axis=1)
    # generator rows: columns (t, g)
    x_plus = np.repeat(tot, n_gen, axis=1)  # (N, H G)
    kp = cvar_levels_1d(x_plus, allocation.g_lo[:h].ravel(), epsilon,
                        np.repeat(s_hi, n_gen)).reshape(h, n_gen)
    km = cvar_levels_1d(-x_plus, allocation.g_up[:h].ravel(), epsilon,
                        np.repeat(-s_lo, n_gen)).reshape(h, n_gen)
    n_p = grid.shape[1]
    dm = np.diff(grid, axis=1)  # (L, P-1)
    flat = dm <= 1e-15
    slopes = np.zeros((2, h, n_l, n_p - 1))
    inter = np.zeros((2, h, n_l, n_p - 1))
    for t in range(h):
        m_t = (_midpoints(grid) if m_ref is None
               else np.clip(m_ref[t], grid[:, 0], grid[:, -1])[:, None])
        for side, (sign, delta) in enumerate(((1.0, allocation.v_up[t]),
                                              (-1.0, allocation.v_lo[t]))):
            delta = np.ascontiguousarray(delta, dtype=float)
            lip, rob = _voltage_values(samples, t, m_res, grid, delta, epsilon, lo_s[t],
                                       hi_s[t], sign)
            lip_r, rob_r = _voltage_values(samples, t, m_res, m_t, delta, epsilon,
                                           lo_s[t], hi_s[t], sign)
            # one choice per row; the Lipschitz bound only where it is finite on the whole
            # grid (at delta = 0 it is infinite wherever ||c||_inf > 0)
            use_lip = (lip_r <= rob_r) & np.all(np.isfinite(lip), axis=1, keepdims=True)
            phi = np.where(use_lip, lip, rob)  # (L, P)
            with np.errstate(divide="ignore", invalid="ignore"):
                p = np.where(flat, 0.0, np.diff(phi, axis=1) / np.where(flat, 1.0, dm))
            q = phi[:, :-1] - p * grid[:, :-1]
            # a degenerate node: one constant cut (the value at its single point)
            q = np.where(flat, phi[:, :1], q)
            slopes[side, t], inter[side, t] = p, q
    return ProjectedDR(
        m_rule=m_rule, kappa_plus=kp, kappa_minus=km,
        up_slope=slopes[0], up_intercept=inter[0], lo_slope=slopes[1], lo_intercept=inter[1],
        gap=np.zeros((h, n_l)), n_gen=n_gen,
        active=None if sides is None else np.broadcast_to(
            np.asarray(sides, dtype=bool)[:h, :, :, None], (h, 2, n_l, n_p - 1)).copy(),
    )
