"""The projection that makes the online problem independent of the sample count.

Generator rows use positive homogeneity of CVaR: for ``alpha >= 0``,
``sup_P CVaR(alpha s) = alpha sup_P CVaR(s)``, so one constant ``kappa`` per side
suffices. Voltage rows depend on the participation factors only through a scalar
``m``; ``phi(m) = sup_P CVaR((m_res - m 1)^T xi)`` is convex in ``m`` and is replaced
by the max of the chord lines of its piecewise-linear interpolant on a grid (an upper
bound on the grid's interval, hence still safe).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from wdrmpc.dro._exact import _batch_core
from wdrmpc.dro._validate import (
    FloatArray,
    Support,
    check_beta,
    check_epsilon,
    check_matrix,
    check_method,
    check_samples,
    check_support,
    clip_to_support,
)

__all__ = ["VoltageCuts", "kappa", "voltage_cuts"]


def kappa(
    samples: ArrayLike,
    beta: float,
    epsilon: float,
    support: Support = None,
    method: str = "exact",
) -> tuple[float, float]:
    """Worst-case CVaR of the total and of minus the total of the uncertainty.

    Parameters
    ----------
    samples : array_like, shape (N, d)
        Empirical samples of the forecast errors.
    beta, epsilon, support, method
        As in :func:`wdrmpc.dro.worst_case_cvar`.

    Returns
    -------
    (kappa_plus, kappa_minus) : tuple of float
        ``sup_P CVaR_beta(1^T xi)`` and ``sup_P CVaR_beta(-1^T xi)``. CVaR is positively
        homogeneous, so ``sup_P CVaR(alpha 1^T xi) = alpha * kappa_plus`` for every
        ``alpha >= 0`` (generator rows ``u_g >= kappa * alpha_g``).
    """
    x = check_samples(samples)
    d = x.shape[1]
    b = check_beta(beta)
    e = check_epsilon(epsilon)
    meth = check_method(method)
    lo, hi = check_support(support, d, x)
    x = clip_to_support(x, lo, hi)
    cm = np.vstack([np.ones(d), -np.ones(d)])
    v = _batch_core(x, cm, b, e, lo, hi, meth)
    return float(v[0]), float(v[1])


@dataclass(frozen=True)
class VoltageCuts:
    """Cutting-plane upper bounds of the voltage risk functions, per node and side.

    For node ``k`` and ``m`` in ``[m_lo[k], m_hi[k]]``::

        phi_k(m)   = sup_P CVaR_beta( (m_res[k] - m 1)^T xi) <= max_j p_upper[k,j] m + q_upper[k,j]
        phi_k^-(m) = sup_P CVaR_beta(-(m_res[k] - m 1)^T xi) <= max_j p_lower[k,j] m + q_lower[k,j]

    The lines are the chords of the piecewise-linear interpolant of the (convex)
    function on ``grid_upper[k]`` / ``grid_lower[k]``; on the interval their max *is*
    the interpolant. Outside the interval the extended chords lie *below* the convex
    function, so the cuts are valid only for ``m_lo <= m <= m_hi`` (automatic when
    ``m = sum_g alpha_g M[k, g]`` with ``alpha`` on the simplex and ``m_lo, m_hi`` the
    min/max of ``M[k, g]``). Rows are padded to a common count ``J`` by repeating the
    last cut.

    Attributes
    ----------
    p_upper, q_upper, p_lower, q_lower : numpy.ndarray, shape (n_k, J)
        Slopes and intercepts.
    n_cuts_upper, n_cuts_lower : numpy.ndarray of int, shape (n_k,)
        Distinct cuts per node (before padding).
    gap_upper, gap_lower : numpy.ndarray, shape (n_k,)
        Largest ``interpolant - phi`` at the midpoints of the final grid's intervals. The
        interpolant minus a convex function is concave on each interval and zero at its
        ends, so the true largest gap is at most twice this value.
    grid_upper, grid_lower : tuple of numpy.ndarray
        The final grids of ``m`` per node.
    m_lo, m_hi : numpy.ndarray, shape (n_k,)
        The intervals.
    """

    p_upper: FloatArray
    q_upper: FloatArray
    p_lower: FloatArray
    q_lower: FloatArray
    n_cuts_upper: np.ndarray
    n_cuts_lower: np.ndarray
    gap_upper: FloatArray
    gap_lower: FloatArray
    grid_upper: tuple[FloatArray, ...]
    grid_lower: tuple[FloatArray, ...]
    m_lo: FloatArray
    m_hi: FloatArray

    def upper(self, m: ArrayLike) -> FloatArray:
        """Evaluate ``max_j p_upper[k, j] m_k + q_upper[k, j]`` for ``m`` of shape (n_k,)."""
        mm = np.asarray(m, dtype=np.float64)
        out: FloatArray = np.max(self.p_upper * mm[:, None] + self.q_upper, axis=1)
        return out

    def lower(self, m: ArrayLike) -> FloatArray:
        """Evaluate ``max_j p_lower[k, j] m_k + q_lower[k, j]`` for ``m`` of shape (n_k,)."""
        mm = np.asarray(m, dtype=np.float64)
        out: FloatArray = np.max(self.p_lower * mm[:, None] + self.q_lower, axis=1)
        return out


def voltage_cuts(
    m_res: ArrayLike,
    m_lo: ArrayLike,
    m_hi: ArrayLike,
    samples: ArrayLike,
    beta: float,
    epsilon: float,
    support: Support = None,
    method: str = "lipschitz",
    tol: float = 1e-4,
    max_points: int = 65,
) -> VoltageCuts:
    """Adaptive piecewise-linear upper bounds of the voltage risk functions.

    Parameters
    ----------
    m_res : array_like, shape (n_k, d)
        Row ``k`` holds the sensitivities ``M[k, res]`` of node ``k`` to the ``d``
        uncertain injections.
    m_lo, m_hi : array_like, shape (n_k,)
        Interval of the scalar ``m_k`` (``min_g M[k, g]``, ``max_g M[k, g]``).
    samples : array_like, shape (N, d)
        Empirical samples.
    beta, epsilon, support, method
        As in :func:`wdrmpc.dro.worst_case_cvar_batch` (default ``"lipschitz"``, a sort
        per point; ``"exact"`` solves one LP per point and node).
    tol : float
        Target midpoint gap (absolute, in the units of the loss).
    max_points : int
        Largest grid size per node and side (>= 2).

    Returns
    -------
    VoltageCuts

    Notes
    -----
    The grid starts at ``{m_lo, (m_lo+m_hi)/2, m_hi}``; each round evaluates ``phi`` at
    the midpoints of all new intervals of all nodes in one
    :func:`~wdrmpc.dro.worst_case_cvar_batch` call and bisects the intervals whose
    midpoint gap exceeds ``tol`` (largest first, within ``max_points``). With
    ``m_lo == m_hi`` the node gets one constant cut ``p = 0, q = phi(m_lo)``.
    """
    x = check_samples(samples)
    d = x.shape[1]
    mr = check_matrix(m_res, "m_res", ndim=2)
    if mr.shape[1] != d:
        raise ValueError(f"m_res must have shape (n_k, {d}) to match samples, got {mr.shape}")
    nk = mr.shape[0]
    lo_m = check_matrix(np.ravel(np.asarray(m_lo, dtype=np.float64)), "m_lo", ndim=1)
    hi_m = check_matrix(np.ravel(np.asarray(m_hi, dtype=np.float64)), "m_hi", ndim=1)
    if lo_m.shape != (nk,):
        raise ValueError(f"m_lo must have shape ({nk},), got {lo_m.shape}")
    if hi_m.shape != (nk,):
        raise ValueError(f"m_hi must have shape ({nk},), got {hi_m.shape}")
    if np.any(lo_m > hi_m):
        raise ValueError(f"m_lo > m_hi at node(s) {np.flatnonzero(lo_m > hi_m).tolist()}")
    b = check_beta(beta)
    e = check_epsilon(epsilon)
    meth = check_method(method)
    tl = float(tol)
    if not np.isfinite(tl) or tl <= 0:
        raise ValueError(f"tol must be a finite number > 0, got {tol!r}")
    if int(max_points) != max_points or max_points < 2:
        raise ValueError(f"max_points must be an integer >= 2, got {max_points!r}")
    mp = int(max_points)
    sl, sh = check_support(support, d, x)
    x = clip_to_support(x, sl, sh)

    # one "function" per (side, node): f = 2*k + side, sign +1 (upper) / -1 (lower)
    nf = 2 * nk
    node = np.repeat(np.arange(nk), 2)
    sign = np.tile([1.0, -1.0], nk)

    def evaluate(fs: np.ndarray, ms: np.ndarray) -> FloatArray:
        if fs.size == 0:
            return np.zeros(0)
        cm = sign[fs, None] * (mr[node[fs]] - ms[:, None])
        return _batch_core(x, cm, b, e, sl, sh, meth)

    # a point, or an interval of a few ulps (equal sensitivities up to rounding, as
    # LinDist3Flow's triangular solves give them): its midpoint would repeat an end
    degenerate = hi_m - lo_m <= 8.0 * np.finfo(float).eps * np.maximum(np.abs(lo_m),
                                                                        np.abs(hi_m))
    pts: list[FloatArray] = []
    for f in range(nf):
        k = node[f]
        if degenerate[k]:
            pts.append(np.array([lo_m[k]]))
        else:
            pts.append(np.array([lo_m[k], 0.5 * (lo_m[k] + hi_m[k]), hi_m[k]]))
    fs0 = np.concatenate([np.full(p.size, f) for f, p in enumerate(pts)])
    ms0 = np.concatenate(pts)
    v0 = evaluate(fs0, ms0)
    vals: list[FloatArray] = []
    pos = 0
    for p in pts:
        vals.append(v0[pos : pos + p.size])
        pos += p.size
    mids: list[FloatArray] = [np.zeros(0) for _ in range(nf)]
    pending = [f for f in range(nf) if pts[f].size > 1]
    while pending:
        fs = np.concatenate([np.full(pts[f].size - 1, f) for f in pending])
        ms = np.concatenate([0.5 * (pts[f][:-1] + pts[f][1:]) for f in pending])
        new = evaluate(fs, ms)
        pos = 0
        for f in pending:
            cnt = pts[f].size - 1
            mids[f] = new[pos : pos + cnt]
            pos += cnt
        nxt = []
        for f in pending:
            gap = 0.5 * (vals[f][:-1] + vals[f][1:]) - mids[f]
            room = mp - pts[f].size
            bad = np.flatnonzero(gap > tl)
            if bad.size == 0 or room <= 0:
                continue
            bad = bad[np.argsort(-gap[bad])][:room]
            mid_m = 0.5 * (pts[f][:-1] + pts[f][1:])
            allp = np.concatenate([pts[f], mid_m[bad]])
            allv = np.concatenate([vals[f], mids[f][bad]])
            order = np.argsort(allp, kind="stable")
            pts[f], vals[f] = allp[order], allv[order]
            nxt.append(f)
        pending = nxt

    ncut = np.array([max(p.size - 1, 1) for p in pts])
    jmax = int(ncut.max())
    pmat = np.zeros((nf, jmax))
    qmat = np.zeros((nf, jmax))
    gaps = np.zeros(nf)
    for f in range(nf):
        if pts[f].size == 1:
            pj, qj = np.zeros(1), vals[f].copy()
        else:
            dm = np.diff(pts[f])
            pj = np.diff(vals[f]) / dm
            qj = vals[f][:-1] - pj * pts[f][:-1]
            gaps[f] = max(float(np.max(0.5 * (vals[f][:-1] + vals[f][1:]) - mids[f])), 0.0)
        pmat[f, : pj.size] = pj
        qmat[f, : qj.size] = qj
        pmat[f, pj.size :] = pj[-1]
        qmat[f, qj.size :] = qj[-1]
    up, dn = slice(0, nf, 2), slice(1, nf, 2)
    return VoltageCuts(
        p_upper=pmat[up],
        q_upper=qmat[up],
        p_lower=pmat[dn],
        q_lower=qmat[dn],
        n_cuts_upper=ncut[up],
        n_cuts_lower=ncut[dn],
        gap_upper=gaps[up],
        gap_lower=gaps[dn],
        grid_upper=tuple(pts[0::2]),
        grid_lower=tuple(pts[1::2]),
        m_lo=lo_m,
        m_hi=hi_m,
    )
