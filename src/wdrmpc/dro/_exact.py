"""Worst-case expectations and CVaR of piecewise-affine losses over a Wasserstein ball.

Exact: the linear program of Mohajerin Esfahani & Kuhn (2018, Math. Prog. 171,
Cor. 5.1) with a box support ``C xi <= d``, ``C = [I; -I]``, ``d = [hi; -lo]`` (faces
with infinite bounds dropped). Lipschitz: the same with ``gamma = 0`` (the paper's
Prop. 2), computed in closed form.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from wdrmpc._highs import quiet_highs
from wdrmpc.config import Reformulation
from wdrmpc.dro._cvar import empirical_cvar_rows, exact_cvar_columns_1d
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

__all__ = [
    "ek_lp_value",
    "worst_case_cvar",
    "worst_case_cvar_batch",
    "worst_case_expectation",
]


def _ek_lp_data(
    a: FloatArray,
    b: FloatArray,
    bw: FloatArray | None,
    x: FloatArray,
    epsilon: float,
    lo: FloatArray,
    hi: FloatArray,
) -> tuple[sp.csr_array, FloatArray, FloatArray, FloatArray]:
    """Assemble the Esfahani-Kuhn Cor. 5.1 LP as ``min obj^T v, A v <= rhs, bounds``.

    ``min lam*eps + mean(s)`` over ``lam >= 0``, ``s``, ``gamma_ij >= 0`` and, when
    ``bw`` is given, a free scalar ``w`` entering piece ``j`` as ``bw_j * w``::

        bw_j w + b_j + a_j^T x_i + gp_ij^T (hi - x_i) + gm_ij^T (x_i - lo) <= s_i
        | gp_ij - gm_ij - a_j |_k <= lam            for every coordinate k

    Pieces with ``a_j = 0`` get no ``gamma`` (``gamma = 0`` is optimal for them since
    ``d - C x_i >= 0``). Infinite faces have no ``gamma`` either. The matrix depends on
    ``a`` only through which pieces are nonzero; ``a`` and ``b`` enter ``rhs`` alone.
    Returns ``(A, rhs, obj, bounds)`` with ``bounds`` of shape ``(nvar, 2)``.
    """
    n, d = x.shape
    jn = a.shape[0]
    hmask, lmask = np.isfinite(hi), np.isfinite(lo)
    hidx, lidx = np.flatnonzero(hmask), np.flatnonzero(lmask)
    nh, nl = hidx.size, lidx.size
    ng = nh + nl
    pieces = np.flatnonzero(np.any(a != 0.0, axis=1))
    npc = pieces.size
    g0 = 2 + n
    nvar = g0 + npc * n * ng
    rows: list[FloatArray] = []
    cols: list[FloatArray] = []
    vals: list[FloatArray] = []

    def add(r: ArrayLike, c: ArrayLike, v: ArrayLike) -> None:
        r_, c_, v_ = np.broadcast_arrays(np.asarray(r), np.asarray(c), np.asarray(v, dtype=float))
        rows.append(r_.ravel())
        cols.append(c_.ravel())
        vals.append(v_.ravel())

    # (A) rows r = j*n + i
    jj, ii = np.meshgrid(np.arange(jn), np.arange(n), indexing="ij")
    ra = jj * n + ii
    add(ra, 2 + ii, -1.0)
    if bw is not None:
        add(ra, 0, np.broadcast_to(bw[:, None], ra.shape))
    rhs_a = (-b[:, None] - a @ x.T).ravel()
    # gamma blocks
    pp, pi = np.meshgrid(np.arange(npc), np.arange(n), indexing="ij")  # (npc, n)
    gbase = g0 + (pp * n + pi) * ng  # (npc, n)
    rpa = pieces[pp] * n + pi  # row (A) of (piece, sample)
    if nh:
        add(rpa[..., None], gbase[..., None] + np.arange(nh), (hi[hidx] - x[:, hidx])[None])
    if nl:
        add(rpa[..., None], gbase[..., None] + nh + np.arange(nl), (x[:, lidx] - lo[lidx])[None])
    # (B) rows, two per (piece, sample, coordinate)
    rb0 = jn * n
    kk = np.arange(d)
    rb = rb0 + ((pp[..., None] * n + pi[..., None]) * d + kk) * 2  # (npc, n, d)
    add(rb, 1, -1.0)
    add(rb + 1, 1, -1.0)
    posh = np.full(d, -1)
    posh[hidx] = np.arange(nh)
    posl = np.full(d, -1)
    posl[lidx] = np.arange(nl)
    if nh:
        add(rb[..., hidx], gbase[..., None] + posh[hidx], 1.0)
        add(rb[..., hidx] + 1, gbase[..., None] + posh[hidx], -1.0)
    if nl:
        add(rb[..., lidx], gbase[..., None] + nh + posl[lidx], -1.0)
        add(rb[..., lidx] + 1, gbase[..., None] + nh + posl[lidx], 1.0)
    ap = a[pieces]  # (npc, d)
    rhs_b = np.stack([np.broadcast_to(ap[:, None, :], (npc, n, d))] * 2, axis=-1)
    rhs_b[..., 1] *= -1.0
    nrow = rb0 + npc * n * d * 2
    mat = sp.coo_array(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(nrow, nvar)
    ).tocsr()
    rhs = np.concatenate([rhs_a, rhs_b.ravel()])
    obj = np.zeros(nvar)
    obj[1] = epsilon
    obj[2 : 2 + n] = 1.0 / n
    bounds = np.zeros((nvar, 2))
    bounds[:, 1] = np.inf
    bounds[0, 0] = -np.inf if bw is not None else 0.0
    bounds[0, 1] = np.inf if bw is not None else 0.0
    bounds[2 : 2 + n, 0] = -np.inf
    return mat, rhs, obj, bounds


def ek_lp_value(
    a: FloatArray,
    b: FloatArray,
    bw: FloatArray | None,
    x: FloatArray,
    epsilon: float,
    lo: FloatArray,
    hi: FloatArray,
) -> float:
    """Solve the Esfahani-Kuhn Cor. 5.1 LP (see :func:`_ek_lp_data`) with HiGHS."""
    from scipy.optimize import linprog  # here: scipy.optimize's import is slow, rarely needed

    mat, rhs, obj, bounds = _ek_lp_data(a, b, bw, x, epsilon, lo, hi)
    res = linprog(obj, A_ub=mat, b_ub=rhs, bounds=bounds, method="highs")
    if res.status != 0:
        raise RuntimeError(f"Esfahani-Kuhn LP failed: {res.message}")
    return float(res.fun)


class _CvarLPs:
    """One HiGHS model for ``sup CVaR(c^T xi)`` re-solved for many ``c``.

    In the Rockafellar-Uryasev / Esfahani-Kuhn LP the direction ``c`` enters only the
    right-hand side, so the model is passed once and each new ``c`` changes the row
    bounds and warm-starts (dual simplex) from the previous basis.
    """

    def __init__(self, x: FloatArray, beta: float, eps: float, lo: FloatArray, hi: FloatArray):
        import highspy

        self._hs = highspy
        n, d = x.shape
        self.n, self.d, self.beta, self.x = n, d, beta, x
        a, b, bw = _cvar_pieces(np.ones(d), beta)
        mat, rhs, obj, bounds = _ek_lp_data(a, b, bw, x, eps, lo, hi)
        self.nrow = mat.shape[0]
        csc = sp.csc_array(mat)
        lp = highspy.HighsLp()
        lp.num_col_ = mat.shape[1]
        lp.num_row_ = mat.shape[0]
        lp.col_cost_ = obj
        lp.col_lower_ = bounds[:, 0]
        lp.col_upper_ = bounds[:, 1]
        lp.row_lower_ = np.full(self.nrow, -highspy.kHighsInf)
        lp.row_upper_ = rhs
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = csc.indptr
        lp.a_matrix_.index_ = csc.indices
        lp.a_matrix_.value_ = csc.data
        h = quiet_highs()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("log_to_console", False)
        h.passModel(lp)
        self.h = h
        self.rows = np.arange(self.nrow, dtype=np.int32)
        self.lower = np.full(self.nrow, -highspy.kHighsInf)

    def solve(self, c: FloatArray) -> float:
        """Worst-case CVaR of ``c^T xi`` (``c`` nonzero)."""
        n = self.n
        ac = c / (1.0 - self.beta)
        rhs_a = np.concatenate([np.zeros(n), -(self.x @ ac)])
        rb = np.repeat(ac[None, :], n, axis=0)
        rhs_b = np.stack([rb, -rb], axis=-1).ravel()
        upper = np.concatenate([rhs_a, rhs_b])
        self.h.changeRowsBounds(self.nrow, self.rows, self.lower, upper)
        self.h.run()
        if self.h.getModelStatus() != self._hs.HighsModelStatus.kOptimal:
            raise RuntimeError(f"Esfahani-Kuhn LP failed: {self.h.getModelStatus()}")
        return float(self.h.getInfo().objective_function_value)


def worst_case_expectation(
    a: ArrayLike,
    b: ArrayLike,
    samples: ArrayLike,
    epsilon: float,
    support: Support = None,
    method: Reformulation = Reformulation.EXACT,
) -> float:
    """Worst-case expectation of ``max_j (a_j^T xi + b_j)`` over the Wasserstein ball.

    Parameters
    ----------
    a : array_like, shape (J, d)
        Slopes of the affine pieces.
    b : array_like, shape (J,)
        Offsets of the affine pieces.
    samples : array_like, shape (N, d)
        The empirical samples ``xi_hat_i``.
    epsilon : float
        Radius (>= 0) of the type-1 Wasserstein ball (l1 ground metric).
    support : (lo, hi) or None
        Box support, arrays of shape ``(d,)`` (infinite entries allowed).
    method : Reformulation
        ``EXACT``: the LP of Mohajerin Esfahani & Kuhn (2018, Cor. 5.1), solved with
        HiGHS; ``N * J * d``-ish variables. ``LIPSCHITZ``: ``gamma = 0`` (paper Prop. 2),
        ``epsilon * max_j ||a_j||_inf + mean_i max_j (a_j^T xi_i + b_j)``; an upper bound,
        exact for an unbounded support.

    Returns
    -------
    float
        ``sup_{P in B_eps} E_P[max_j (a_j^T xi + b_j)]`` (or its Lipschitz bound).

    Examples
    --------
    >>> import numpy as np
    >>> x = np.array([[0.0], [1.0]])
    >>> worst_case_expectation([[1.0]], [0.0], x, 0.25)
    0.75
    >>> round(worst_case_expectation([[1.0]], [0.0], x, 0.25, support=([0.0], [1.0])), 9)
    0.75
    """
    x = check_samples(samples)
    n, d = x.shape
    aa = check_matrix(a, "a", ndim=2)
    if aa.shape[1] != d:
        raise ValueError(f"a must have shape (J, {d}) to match samples, got {aa.shape}")
    bb = check_matrix(np.ravel(np.asarray(b, dtype=np.float64)), "b", ndim=1)
    if bb.shape != (aa.shape[0],):
        raise ValueError(f"b must have shape ({aa.shape[0]},) to match a, got {bb.shape}")
    e = check_epsilon(epsilon)
    meth = check_method(method)
    lo, hi = check_support(support, d, x)
    x = clip_to_support(x, lo, hi)
    unbounded = not (np.any(np.isfinite(lo)) or np.any(np.isfinite(hi)))
    if meth is Reformulation.LIPSCHITZ or unbounded:
        lam = float(np.abs(aa).max())
        return e * lam + float(np.mean(np.max(x @ aa.T + bb, axis=1)))
    return ek_lp_value(aa, bb, None, x, e, lo, hi)


def _cvar_pieces(c: FloatArray, beta: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rockafellar-Uryasev pieces of ``CVaR_beta(c^T xi)`` with the free variable ``w``."""
    d = c.size
    a = np.vstack([np.zeros(d), c / (1.0 - beta)])
    b = np.zeros(2)
    bw = np.array([1.0, -beta / (1.0 - beta)])
    return a, b, bw


def _batch_core(
    x: FloatArray,
    cm: FloatArray,
    beta: float,
    eps: float,
    lo: FloatArray,
    hi: FloatArray,
    meth: Reformulation,
) -> FloatArray:
    """Worst-case CVaR of each row of ``cm`` (validated inputs)."""
    m, d = cm.shape
    if meth is Reformulation.LIPSCHITZ or not (np.any(np.isfinite(lo)) or np.any(np.isfinite(hi))):
        vals = cm @ x.T  # (m, N)
        out: FloatArray = empirical_cvar_rows(vals, beta) + eps * np.abs(cm).max(axis=1) / (
            1.0 - beta
        )
        return out
    if d == 1:
        cv = cm[:, 0]
        res = np.zeros(m)
        pos, neg = cv > 0, cv < 0
        if np.any(pos):
            up = exact_cvar_columns_1d(x, beta, eps, hi)[0]
            res[pos] = cv[pos] * up
        if np.any(neg):
            dn = exact_cvar_columns_1d(-x, beta, eps, -lo)[0]
            res[neg] = -cv[neg] * dn
        return res
    res = np.zeros(m)
    solver: _CvarLPs | None = None
    for r in range(m):
        if not np.any(cm[r]):
            continue
        if solver is None:
            solver = _CvarLPs(x, beta, eps, lo, hi)
        res[r] = solver.solve(cm[r])
    return res


def worst_case_cvar(
    samples: ArrayLike,
    c: ArrayLike,
    beta: float,
    epsilon: float,
    support: Support = None,
    method: Reformulation = Reformulation.EXACT,
) -> float:
    """Worst-case CVaR of the linear loss ``c^T xi`` over the Wasserstein ball.

    ``sup_{P in B_eps} CVaR_beta^P(c^T xi) = min_w sup_P E_P[max(w, w + (c^T xi - w) /
    (1 - beta))]``, a two-piece loss whose first piece has zero slope. ``EXACT``
    solves the Esfahani-Kuhn LP with ``w`` as an extra variable (one LP, ``N (2 + 2d)``
    rows; closed form when ``d = 1``; for an unbounded support the Lipschitz value,
    which is then exact). ``LIPSCHITZ`` returns
    ``CVaR_emp(c^T xi_hat) + epsilon * ||c||_inf / (1 - beta)``.

    Parameters
    ----------
    samples : array_like, shape (N, d)
        Empirical samples.
    c : array_like, shape (d,)
        Loss direction.
    beta : float
        CVaR level in (0, 1).
    epsilon : float
        Ball radius (>= 0).
    support : (lo, hi) or None
        Box support.
    method : Reformulation
        The reformulation.

    Returns
    -------
    float
        The worst-case CVaR. CVaR is positively homogeneous, so the value for
        ``alpha * c`` with ``alpha >= 0`` is ``alpha`` times this one.
    """
    x = check_samples(samples)
    d = x.shape[1]
    cv = check_matrix(np.ravel(np.asarray(c, dtype=np.float64)), "c", ndim=1)
    if cv.shape != (d,):
        raise ValueError(f"c must have shape ({d},) to match samples, got {cv.shape}")
    b = check_beta(beta)
    e = check_epsilon(epsilon)
    meth = check_method(method)
    lo, hi = check_support(support, d, x)
    x = clip_to_support(x, lo, hi)
    return float(_batch_core(x, cv[None, :], b, e, lo, hi, meth)[0])


def worst_case_cvar_batch(
    samples: ArrayLike,
    C: ArrayLike,  # noqa: N803
    beta: float,
    epsilon: float,
    support: Support = None,
    method: Reformulation = Reformulation.LIPSCHITZ,
) -> FloatArray:
    """Worst-case CVaR of ``c^T xi`` for every row ``c`` of ``C`` at once.

    Parameters
    ----------
    samples : array_like, shape (N, d)
        Empirical samples.
    C : array_like, shape (m, d)
        One loss direction per row.
    beta, epsilon, support
        As in :func:`worst_case_cvar`.
    method : Reformulation
        ``LIPSCHITZ`` (default): one matrix product ``C @ xi_hat^T`` and a partial
        sort of the top ``floor((1 - beta) N) + 1`` values per row, plus
        ``epsilon ||c||_inf / (1 - beta)``; about 30-60 ms for 10,000 rows, N = 500.
        ``EXACT``: one Esfahani-Kuhn LP per row (a few ms to ~0.1 s each for
        N = 30..100, d = 5), or the closed form when ``d = 1`` or the support is
        unbounded.

    Returns
    -------
    numpy.ndarray, shape (m,)
    """
    x = check_samples(samples)
    d = x.shape[1]
    cm = check_matrix(C, "C", ndim=2)
    if cm.shape[1] != d:
        raise ValueError(f"C must have shape (m, {d}) to match samples, got {cm.shape}")
    b = check_beta(beta)
    e = check_epsilon(epsilon)
    meth = check_method(method)
    lo, hi = check_support(support, d, x)
    x = clip_to_support(x, lo, hi)
    return _batch_core(x, cm, b, e, lo, hi, meth)
