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

from wdrmpc.config import Reformulation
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
    method: Reformulation = Reformulation.EXACT,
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
    method: Reformulation = Reformulation.LIPSCHITZ,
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
        As in :func:`wdrmpc.dro.worst_case_cvar_batch` (default ``LIPSCHITZ``, a sort
        per point; ``EXACT`` solves one LP per point and node).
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
    the midpoints of every interval of the functions still being refined, all nodes and
    sides in one :func:`~wdrmpc.dro.worst_case_cvar_batch` call, and bisects the intervals
    whose midpoint gap exceeds ``tol`` (largest first, ties to the left, within
    ``max_points``); the bookkeeping is one padded array per round, not a loop over nodes. With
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
    # every function's grid in one padded array: row f holds its cnt[f] points, sorted,
    # then +inf (values: nan); one round bisects every pending row at once
    deg_f = degenerate[node]
    cnt = np.where(deg_f, 1, 3)
    width = max(mp, 3)  # the first grid has 3 points even where max_points is 2
    pts = np.full((nf, width), np.inf)
    pts[:, 0] = lo_m[node]
    pts[~deg_f, 1] = 0.5 * (lo_m[node] + hi_m[node])[~deg_f]
    pts[~deg_f, 2] = hi_m[node][~deg_f]
    vals = np.full((nf, width), np.nan)
    first = np.arange(width)[None, :] < cnt[:, None]
    vals[first] = evaluate(np.nonzero(first)[0], pts[first])
    mids = np.full((nf, width - 1), np.nan)
    cols = np.arange(width - 1)[None, :]
    pending = cnt > 1
    while pending.any():
        live = pending[:, None] & (cols < (cnt - 1)[:, None])  # the intervals of pending rows
        mid_m = 0.5 * (pts[:, :-1] + pts[:, 1:])
        mids[live] = evaluate(np.nonzero(live)[0], mid_m[live])
        gap = np.where(live, 0.5 * (vals[:, :-1] + vals[:, 1:]) - mids, -np.inf)
        room = mp - cnt
        bad = (gap > tl) & (room > 0)[:, None]
        # the `room` largest gaps of each row (ties: the left interval first)
        order = np.argsort(np.where(bad, -gap, np.inf), axis=1, kind="stable")
        rank = np.empty_like(order)
        np.put_along_axis(rank, order, np.arange(width - 1)[None, :].repeat(nf, axis=0), axis=1)
        add = bad & (rank < room[:, None])
        pending = np.asarray(add.any(axis=1))
        if not pending.any():
            break
        grown = np.concatenate([pts, np.where(add, mid_m, np.inf)], axis=1)
        grown_v = np.concatenate([vals, np.where(add, mids, np.nan)], axis=1)
        order = np.argsort(grown, axis=1, kind="stable")[:, :width]
        pts = np.take_along_axis(grown, order, axis=1)
        vals = np.take_along_axis(grown_v, order, axis=1)
        cnt = cnt + add.sum(axis=1)

    ncut = np.maximum(cnt - 1, 1)
    jmax = int(ncut.max())
    inner = cols < (cnt - 1)[:, None]  # the intervals of each row's final grid
    with np.errstate(invalid="ignore"):
        slope = np.diff(vals, axis=1) / np.diff(pts, axis=1)
        icpt = vals[:, :-1] - slope * pts[:, :-1]
    single = cnt == 1
    slope[single, 0], icpt[single, 0] = 0.0, vals[single, 0]
    last = ncut - 1
    keep = cols < ncut[:, None]
    pmat = np.where(keep, slope, np.take_along_axis(slope, last[:, None], axis=1))[:, :jmax]
    qmat = np.where(keep, icpt, np.take_along_axis(icpt, last[:, None], axis=1))[:, :jmax]
    gaps = np.maximum(np.max(np.where(inner, 0.5 * (vals[:, :-1] + vals[:, 1:]) - mids,
                                      -np.inf), axis=1, initial=0.0), 0.0)
    grids = [pts[f, : cnt[f]] for f in range(nf)]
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
        grid_upper=tuple(grids[0::2]),
        grid_lower=tuple(grids[1::2]),
        m_lo=lo_m,
        m_hi=hi_m,
    )
