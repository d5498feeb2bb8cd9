"""Linear rows that put distributionally robust CVaR constraints into a larger LP.

For constraints ``c = 0 .. n_con - 1`` with affine loss directions
``h_c(y) = h0[c] + G_c y`` the block certifies

    value_c(y, z) >= sup_{P in B_eps} CVaR_beta^P( h_c(y)^T xi )

whenever the auxiliary variables ``z`` satisfy ``aux_lb <= z <= aux_ub`` and
``A_y y + A_z z <= b``; minimising ``value_c`` over ``z`` gives equality (exact
method) or the Lipschitz bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from wdrmpc.config import Reformulation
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

__all__ = ["DRBlock", "dr_cvar_block"]


@dataclass(frozen=True)
class DRBlock:
    """Rows certifying ``value(y, z) >= sup_{P in ball} CVaR_beta(h_c(y)^T xi)``.

    The certificate holds for constraint ``c`` iff there exist auxiliaries ``z`` with
    ``aux_lb <= z <= aux_ub`` and ``A_y @ y + A_z @ z <= b``, where
    ``value(y, z) = value_y @ y + value_z @ z + value_const``. The caller adds its own
    row ``value_y @ y + value_z @ z + value_const - margin(y) <= 0``.

    Attributes
    ----------
    n_aux : int
        Number of auxiliary variables ``z``.
    A_y : scipy.sparse.csr_array, shape (r, n_y)
        Coefficients of the caller's variables.
    A_z : scipy.sparse.csr_array, shape (r, n_aux)
        Coefficients of the auxiliaries.
    b : numpy.ndarray, shape (r,)
        Right-hand side.
    aux_lb, aux_ub : numpy.ndarray, shape (n_aux,)
        Bounds of the auxiliaries (``-inf`` / ``+inf`` where free).
    value_y : scipy.sparse.csr_array, shape (n_con, n_y)
        The certified value's coefficients of ``y`` (zero for both methods).
    value_z : scipy.sparse.csr_array, shape (n_con, n_aux)
        The certified value's coefficients of ``z`` (``epsilon`` on ``lam_c``,
        ``1/N`` on each ``s_ci``).
    value_const : numpy.ndarray, shape (n_con,)
        Constant of the certified value (zero for both methods).
    """

    n_aux: int
    A_y: sp.csr_array  # noqa: N815
    A_z: sp.csr_array  # noqa: N815
    b: FloatArray
    aux_lb: FloatArray
    aux_ub: FloatArray
    value_y: sp.csr_array
    value_z: sp.csr_array
    value_const: FloatArray

    @property
    def n_rows(self) -> int:
        """Number of rows ``r``."""
        return int(self.b.shape[0])


def dr_cvar_block(
    G: ArrayLike | sp.sparray | sp.spmatrix | None,  # noqa: N803
    h0: ArrayLike,
    samples: ArrayLike,
    beta: float,
    epsilon: float,
    support: Support = None,
    method: Reformulation = Reformulation.EXACT,
    n_y: int | None = None,
) -> DRBlock:
    """Build the DR-CVaR certificate rows for affine loss directions.

    Parameters
    ----------
    G : sparse matrix, shape (n_con * d, n_y), or None
        Rows ``c*d .. c*d + d - 1`` hold ``G_c``; ``None`` means ``G = 0`` (then
        ``n_y`` is required).
    h0 : array_like, shape (n_con, d)
        Constant parts of the loss directions.
    samples : array_like, shape (N, d)
        Empirical samples.
    beta : float
        CVaR level in (0, 1).
    epsilon : float
        Ball radius (>= 0).
    support : (lo, hi) or None
        Box support (used by ``EXACT`` only).
    method : Reformulation
        ``EXACT``: Esfahani & Kuhn (2018, Cor. 5.1) applied to the Rockafellar-Uryasev
        loss ``max(w, w + (h^T xi - w)/(1-beta))``; per constraint the auxiliaries are
        ``[w, lam, s_1..s_N, gp_1..gp_N, gm_1..gm_N]`` (``gp_i``/``gm_i`` multiply the
        finite upper/lower box faces; the zero-slope piece needs none) and the rows are
        ``w <= s_i``, ``-beta w/(1-beta) + h^T xi_i/(1-beta) + gp_i^T (hi - xi_i) +
        gm_i^T (xi_i - lo) <= s_i`` and ``|gp_i - gm_i - h/(1-beta)|_k <= lam``:
        ``2N + 2Nd`` rows and ``2 + N + N(#finite faces)`` auxiliaries per constraint.
        ``LIPSCHITZ``: ``gamma = 0``; auxiliaries ``[w, lam, s_1..s_N]``, rows
        ``w <= s_i``, the second piece, and ``|h_k|/(1-beta) <= lam``: ``2N + 2d`` rows.
        With an unbounded support both give the same value.
    n_y : int, optional
        Number of caller variables; must match ``G.shape[1]`` when both are given.

    Returns
    -------
    DRBlock
        The rows; ``value_z`` picks ``epsilon * lam_c + mean_i s_ci``.

    Notes
    -----
    Row order: all ``w <= s_i`` rows (constraint-major, then sample), then all
    second-piece rows, then the ``+`` and the ``-`` dual-norm rows. Assembly is
    vectorised (COO triplets; ``A_y`` of the second-piece rows is
    ``kron(I, xi_hat) @ G / (1 - beta)``).
    """
    x = check_samples(samples)
    n, d = x.shape
    hh = check_matrix(h0, "h0", ndim=2)
    if hh.shape[1] != d:
        raise ValueError(f"h0 must have shape (n_con, {d}) to match samples, got {hh.shape}")
    n_con = hh.shape[0]
    if G is None:
        if n_y is None:
            raise ValueError("n_y is required when G is None")
        if n_y < 0:
            raise ValueError(f"n_y must be >= 0, got {n_y}")
        gm_ = sp.csr_array((n_con * d, int(n_y)))
    else:
        gm_ = sp.csr_array(G, dtype=np.float64)
        if gm_.shape[0] != n_con * d:
            raise ValueError(f"G must have n_con * d = {n_con * d} rows, got {gm_.shape[0]}")
        if n_y is not None and gm_.shape[1] != n_y:
            raise ValueError(f"n_y = {n_y} does not match G.shape[1] = {gm_.shape[1]}")
        if gm_.nnz and not np.all(np.isfinite(gm_.data)):
            raise ValueError("G contains NaN or infinite entries")
    ny = gm_.shape[1]
    b_ = check_beta(beta)
    e = check_epsilon(epsilon)
    meth = check_method(method)
    lo, hi = check_support(support, d, x)
    x = clip_to_support(x, lo, hi)
    inv = 1.0 / (1.0 - b_)

    if meth is Reformulation.EXACT:
        hidx, lidx = np.flatnonzero(np.isfinite(hi)), np.flatnonzero(np.isfinite(lo))
    else:
        hidx, lidx = np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    nh, nl = hidx.size, lidx.size
    ng = nh + nl
    na = 2 + n + n * ng
    n_aux = n_con * na
    off = np.arange(n_con)[:, None] * na  # (n_con, 1)
    ci, ii = np.meshgrid(np.arange(n_con), np.arange(n), indexing="ij")  # (n_con, n)
    col_w = off + 0
    col_lam = off + 1
    col_s = off + 2 + ii  # (n_con, n)

    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[np.ndarray] = []

    def add(r: np.ndarray, c: np.ndarray, v: ArrayLike) -> None:
        r_, c_, v_ = np.broadcast_arrays(r, c, np.asarray(v, dtype=np.float64))
        rows.append(r_.ravel())
        cols.append(c_.ravel())
        vals.append(v_.ravel())

    r0 = ci * n + ii  # (n_con, n)
    add(r0, np.broadcast_to(col_w, r0.shape), 1.0)
    add(r0, col_s, -1.0)
    r1 = n_con * n + r0
    add(r1, np.broadcast_to(col_w, r1.shape), -b_ * inv)
    add(r1, col_s, -1.0)
    gbase = off + 2 + n + ii * ng  # (n_con, n)
    if nh:
        add(r1[..., None], gbase[..., None] + np.arange(nh), (hi[hidx] - x[:, hidx])[None])
    if nl:
        add(r1[..., None], gbase[..., None] + nh + np.arange(nl), (x[:, lidx] - lo[lidx])[None])
    b0 = np.zeros(n_con * n)
    b1 = -(hh @ x.T).ravel() * inv  # (n_con * n,) order c-major
    kron = sp.kron(sp.eye_array(n_con, format="csr"), sp.csr_array(x), format="csr")
    ay1 = (kron @ gm_) * inv
    base2 = 2 * n_con * n
    if meth is Reformulation.EXACT:
        kk = np.arange(d)
        idx = (ci[..., None] * n + ii[..., None]) * d + kk  # (n_con, n, d) -> row in block
        nb = n_con * n * d
        rp = base2 + idx
        rm = base2 + nb + idx
        add(rp, np.broadcast_to(col_lam[..., None], rp.shape), -1.0)
        add(rm, np.broadcast_to(col_lam[..., None], rm.shape), -1.0)
        posh = np.full(d, -1)
        posh[hidx] = np.arange(nh)
        posl = np.full(d, -1)
        posl[lidx] = np.arange(nl)
        if nh:
            add(rp[..., hidx], gbase[..., None] + posh[hidx], 1.0)
            add(rm[..., hidx], gbase[..., None] + posh[hidx], -1.0)
        if nl:
            add(rp[..., lidx], gbase[..., None] + nh + posl[lidx], -1.0)
            add(rm[..., lidx], gbase[..., None] + nh + posl[lidx], 1.0)
        grow = (ci[..., None] * d + kk).ravel()  # G row for each (c, i, k)
        gsel = gm_[grow] * inv
        hsel = (np.broadcast_to(hh[:, None, :], (n_con, n, d)) * inv).ravel()
        ay2 = sp.vstack([-gsel, gsel], format="csr")
        b2 = np.concatenate([hsel, -hsel])
    else:
        nb = n_con * d
        idx = np.arange(n_con)[:, None] * d + np.arange(d)  # (n_con, d)
        rp = base2 + idx
        rm = base2 + nb + idx
        add(rp, np.broadcast_to(col_lam, rp.shape), -1.0)
        add(rm, np.broadcast_to(col_lam, rm.shape), -1.0)
        ay2 = sp.vstack([gm_ * inv, -gm_ * inv], format="csr")
        hv = hh.ravel() * inv
        b2 = np.concatenate([-hv, hv])
    nrow = base2 + 2 * nb
    a_z = sp.coo_array(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(nrow, n_aux)
    ).tocsr()
    a_y = sp.vstack([sp.csr_array((n_con * n, ny)), ay1, ay2], format="csr")
    rhs = np.concatenate([b0, b1, b2])
    lb = np.full(n_aux, -np.inf)
    ub = np.full(n_aux, np.inf)
    lb[col_lam.ravel()] = 0.0
    gam = (off + 2 + n + np.arange(n * ng)).ravel()
    lb[gam] = 0.0
    vz_rows = np.concatenate([np.arange(n_con), np.repeat(np.arange(n_con), n)])
    vz_cols = np.concatenate([col_lam.ravel(), col_s.ravel()])
    vz_vals = np.concatenate([np.full(n_con, e), np.full(n_con * n, 1.0 / n)])
    value_z = sp.csr_array((vz_vals, (vz_rows, vz_cols)), shape=(n_con, n_aux))
    return DRBlock(
        n_aux=n_aux,
        A_y=sp.csr_array(a_y),
        A_z=a_z,
        b=rhs,
        aux_lb=lb,
        aux_ub=ub,
        value_y=sp.csr_array((n_con, ny)),
        value_z=value_z,
        value_const=np.zeros(n_con),
    )
