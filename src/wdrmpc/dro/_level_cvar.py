"""Worst-case CVaR with a level of its own per row: what risk allocation needs.

A row ``i`` with budget ``delta_i = 1 - beta_i`` is certified by
``sup_{P in B_eps} CVaR_{1 - delta_i}(loss_i) <= margin_i``, which bounds its violation
probability by ``delta_i`` for every ``P`` in the ball. Under a joint target the budgets
are small (a union bound splits ``1 - beta`` over hundreds of rows), and there the
Lipschitz bound ``CVaR_emp + eps ||c||_inf / delta`` blows up while the support-aware
worst case saturates at the support's worst case. These functions take the level per
row (vectorised), and ``delta = 0`` means the robust value (the support's worst case),
which is what ``delta -> 0`` converges to whenever ``eps > 0``.

* :func:`cvar_levels_1d`: the exact one-dimensional worst case (Mohajerin Esfahani &
  Kuhn's LP in closed form, as :func:`wdrmpc.dro._cvar.exact_cvar_columns_1d`), per
  column level and radius. For a loss ``c^T xi`` with ``c = +-1`` (the generator rows'
  total PV error) and an l1 ground metric on a box, the multivariate worst case equals
  the one-dimensional one of the pushed-forward samples (moving the total by ``d`` costs
  exactly ``d`` in l1 while the box allows it), so the value is exact there.
* :func:`lipschitz_levels`: the Lipschitz (Prop. 2) bound per row level.
* :func:`robust_rows`: ``max_{xi in box} c^T xi`` per row.
* :func:`smallest_budget`: the smallest budget whose bound fits a given margin (the
  risk a row *uses* at a given plan; iterative risk allocation needs it).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from wdrmpc.dro._validate import FloatArray

__all__ = [
    "Exact1D",
    "LipschitzRows",
    "SortedTail",
    "cvar_levels_1d",
    "empirical_cvar_levels",
    "lipschitz_levels",
    "robust_rows",
    "smallest_budget",
]


class SortedTail:
    """Rows of ``values`` (m, N) sorted once; :meth:`cvar` at any per-row level after."""

    def __init__(self, values: FloatArray) -> None:
        vals = np.asarray(values, dtype=float)
        self.m, self.n = vals.shape
        self.top = -np.sort(-vals, axis=1)  # descending
        self.csum = np.concatenate([np.zeros((self.m, 1)), np.cumsum(self.top, axis=1)], axis=1)
        self.mean = vals.mean(axis=1)
        self.rows = np.arange(self.m)

    def cvar(self, delta: ArrayLike) -> FloatArray:
        """Empirical ``CVaR_{1 - delta_i}`` per row; ``delta = 0``: the row's max."""
        n = self.n
        d = np.broadcast_to(np.asarray(delta, dtype=float), (self.m,))
        nu = d * n
        k = np.clip(np.floor(nu).astype(np.int64), 0, n - 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = (self.csum[self.rows, k] + (nu - k) * self.top[self.rows, k]) / nu
        out = np.where(nu >= n, self.mean, out)
        res: FloatArray = np.where(d <= 0, self.top[:, 0], out)
        return res


def empirical_cvar_levels(values: FloatArray, delta: ArrayLike) -> FloatArray:
    """Empirical ``CVaR_{1 - delta_i}`` of each row of ``values`` (m, N); ``delta = 0``: max.

    With ``nu = delta N`` and ``k = floor(nu)``: ``(sum of the k largest + (nu - k) (k+1)-th
    largest) / nu``, the same formula as :func:`~wdrmpc.dro._cvar.empirical_cvar_rows`
    with the level per row.
    """
    return SortedTail(values).cvar(delta)


def lipschitz_levels(values: FloatArray, delta: ArrayLike, eps_norm: ArrayLike) -> FloatArray:
    """``CVaR_emp,{1-delta} + eps ||c||_inf / delta`` per row (``+inf`` at ``delta = 0``
    unless ``eps ||c||_inf = 0``). ``eps_norm`` is ``eps * ||c_i||_inf`` per row."""
    return LipschitzRows(values, eps_norm).value(delta)


class LipschitzRows:
    """The Lipschitz bound of fixed rows at any per-row level (samples sorted once)."""

    def __init__(self, values: FloatArray, eps_norm: ArrayLike) -> None:
        self.tail = SortedTail(values)
        self.en = np.broadcast_to(np.asarray(eps_norm, dtype=float), (self.tail.m,))

    def value(self, delta: ArrayLike) -> FloatArray:
        d = np.broadcast_to(np.asarray(delta, dtype=float), (self.tail.m,))
        with np.errstate(divide="ignore", invalid="ignore"):
            extra = np.where(self.en > 0, self.en / d, 0.0)
        out: FloatArray = self.tail.cvar(d) + extra
        return out


class Exact1D:
    """Exact 1-D worst-case CVaR of fixed columns at any per-column level.

    Column ``j`` of ``x`` (N, m) has radius ``eps[j]`` and support upper end ``hi[j]``;
    everything but the level is computed once (see :func:`cvar_levels_1d`).
    """

    def __init__(self, x: FloatArray, eps: ArrayLike, hi: ArrayLike) -> None:
        xx = np.asarray(x, dtype=float)
        n, m = xx.shape
        self.n, self.m = n, m
        e = np.broadcast_to(np.asarray(eps, dtype=float), (m,))
        h = np.broadcast_to(np.asarray(hi, dtype=float), (m,))
        self.fin = np.isfinite(h)
        self.lip = LipschitzRows(xx[:, ~self.fin].T, e[~self.fin]) if np.any(~self.fin) else None
        xs = -np.sort(-xx[:, self.fin], axis=0)
        hf, ef = h[self.fin], e[self.fin]
        mf = xs.shape[1]
        cap = np.maximum(hf - xs, 0.0)
        s_cum = np.vstack([np.zeros((1, mf)), np.cumsum(cap, axis=0)])
        budget = n * ef
        t = np.count_nonzero(s_cum <= budget[None, :], axis=0) - 1
        cols = np.arange(mf)
        t_safe = np.minimum(t, n - 1)
        cap_next = cap[t_safe, cols]
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(t < n, (budget - s_cum[t, cols])
                            / np.where(cap_next > 0, cap_next, 1.0), 0.0)
        k = np.arange(1, n + 1)[:, None]
        top = np.cumsum(xs, axis=0) - k * xs
        gain = np.where(k <= t, s_cum[1:] + (hf - xs) * (t - k + frac), budget)
        self.xs = xs
        self.top_gain = top + gain  # vals = xs + top_gain / (N delta)
        self.hf = hf

    def value(self, delta: ArrayLike) -> FloatArray:
        d = np.broadcast_to(np.asarray(delta, dtype=float), (self.m,))
        out = np.empty(self.m)
        if self.lip is not None:
            out[~self.fin] = self.lip.value(d[~self.fin])
        if np.any(self.fin):
            df = d[self.fin]
            safe = np.where(df > 0, df, 1.0)
            vals = self.xs + self.top_gain / (self.n * safe[None, :])
            res = np.minimum(vals.min(axis=0), self.hf)
            out[self.fin] = np.where(df > 0, res, self.hf)
        return out


def cvar_levels_1d(x: FloatArray, delta: ArrayLike, eps: ArrayLike, hi: ArrayLike) -> FloatArray:
    """Exact 1-D worst-case ``CVaR_{1 - delta_j}`` of each column of ``x`` (N, m).

    Column ``j`` uses radius ``eps[j]`` and support upper end ``hi[j]`` (the lower end
    does not matter for the upper tail). ``delta[j] = 0`` gives the robust value
    ``hi[j]`` (the limit of the worst case as ``delta -> 0`` for ``eps > 0``; the support
    is the only bound that holds for every distribution on it). The derivation is the one
    of :func:`~wdrmpc.dro._cvar.exact_cvar_columns_1d` (a fractional knapsack per
    candidate ``w`` at the samples), with the level and the budget per column.
    """
    return Exact1D(x, eps, hi).value(delta)


def robust_rows(c: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """``max_{lo <= xi <= hi} c_i^T xi`` for each row of ``c`` (m, d); the box ``lo, hi``
    is (d,) for every row or (m, d) per row."""
    cc = np.asarray(c, dtype=float)
    out: FloatArray = np.maximum(cc * lo, cc * hi).sum(axis=1)
    return out


def smallest_budget(
    bound: Callable[[FloatArray], FloatArray],
    margin: FloatArray,
    cap: FloatArray,
    *,
    iters: int = 40,
    floor: float = 1e-9,
) -> FloatArray:
    """Smallest ``delta in [0, cap]`` per row with ``bound(delta) <= margin`` (vectorised).

    ``bound`` maps an array of budgets (one per row) to the rows' worst-case CVaR; it is
    nonincreasing in ``delta`` (a lower level averages a wider tail). Rows whose robust
    value (``delta = 0``) already fits get 0 (they cannot be violated within the support);
    rows that do not fit even at ``cap`` get ``cap`` (the constraint is active). Bisection
    on ``log delta`` between ``floor`` and ``cap``.
    """
    mg = np.asarray(margin, dtype=float)
    cp = np.broadcast_to(np.asarray(cap, dtype=float), mg.shape).copy()
    out = cp.copy()
    if mg.size == 0:
        return out
    zero_ok = bound(np.zeros_like(mg)) <= mg
    cap_ok = bound(cp) <= mg
    todo = cap_ok & ~zero_ok & (cp > floor)
    lo = np.full(mg.shape, np.log(floor))
    hi = np.log(np.maximum(cp, floor))
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        fits = bound(np.exp(mid)) <= mg
        hi = np.where(todo & fits, mid, hi)
        lo = np.where(todo & ~fits, mid, lo)
    out[todo] = np.exp(hi[todo])
    out[zero_ok] = 0.0
    return out
