"""Empirical CVaR, the Lipschitz bound and the exact one-dimensional worst case.

Conventions: ``CVaR_beta(X) = min_w w + E[(X - w)_+] / (1 - beta)`` (the upper tail);
the ambiguity set is the type-1 Wasserstein ball of radius ``epsilon`` around the
empirical distribution of ``N`` samples with the l1 ground metric.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from wdrmpc.config import Reformulation
from wdrmpc.dro._level_cvar import Exact1D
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
    "empirical_cvar",
    "empirical_cvar_rows",
    "exact_cvar_columns_1d",
    "worst_case_cvar_columns",
]


def empirical_cvar_rows(values: FloatArray, beta: float) -> FloatArray:
    """Empirical CVaR of each row of ``values`` (shape ``(m, N)``), no validation.

    With ``nu = (1 - beta) N`` and ``k = floor(nu)`` the CVaR of the uniform
    distribution on a row is ``(sum of the k largest + (nu - k) * (k+1)-th largest) / nu``.
    Only the top ``k + 1`` entries are partitioned out and sorted.
    """
    m, n = values.shape
    nu = (1.0 - beta) * n
    k = min(int(np.floor(nu)), n - 1)
    if k + 1 >= n:
        top = np.sort(values, axis=1)[:, ::-1]
    else:
        part = np.partition(values, n - k - 1, axis=1)[:, n - k - 1 :]
        top = -np.sort(-part, axis=1)
    head = top[:, :k].sum(axis=1) if k > 0 else np.zeros(m)
    out: FloatArray = (head + (nu - k) * top[:, k]) / nu
    return out


def empirical_cvar(values: ArrayLike, beta: float) -> float:
    """Empirical CVaR at level ``beta`` of equally weighted ``values``.

    Parameters
    ----------
    values : array_like, shape (N,)
        Sample values of a scalar loss.
    beta : float
        Level in (0, 1); ``beta = 0.95`` averages the worst 5 %.

    Returns
    -------
    float
        ``min_w w + mean((values - w)_+) / (1 - beta)``.

    Examples
    --------
    >>> empirical_cvar([1.0, 2.0, 3.0, 4.0], 0.5)
    3.5
    """
    b = check_beta(beta)
    v = check_matrix(np.ravel(np.asarray(values, dtype=np.float64)), "values", ndim=1)
    return float(empirical_cvar_rows(v.reshape(1, -1), b)[0])


def exact_cvar_columns_1d(x: FloatArray, beta: float, epsilon: float, hi: FloatArray) -> FloatArray:
    """Exact worst-case CVaR of each column of ``x`` (shape ``(N, m)``), no validation.

    Derivation (1-D, l1 cost, support upper bound ``hi``; the lower bound is irrelevant
    for the upper tail). ``sup_P CVaR = min_w w + sup_P E_P[(X - w)_+] / (1 - beta)``
    (the sup/min swap is the one behind Mohajerin Esfahani & Kuhn 2018, Sec. 5). For a
    fixed ``w`` the inner sup is a fractional knapsack with budget ``B = N epsilon``:
    moving sample mass from ``x_i`` to ``y`` gains ``(y - w)_+ - (x_i - w)_+``; samples
    ``>= w`` gain at rate 1 up to capacity ``hi - x_i``; a sample below ``w`` moved
    wholly to ``hi`` gains ``hi - w`` for cost ``hi - x_i`` (moving a fraction of its
    mass gives the same rate, any partial move less), so these are used in descending
    order of ``x_i``. For a fixed set of samples above ``w`` the result is affine in
    ``w``, hence the objective is convex piecewise linear in ``w`` with kinks only at
    the samples, and the minimum is attained at a sample or at ``w = hi`` (value
    ``hi``). With the samples sorted in descending order, ``c_(i) = hi - x_(i)`` and
    ``S_t = c_(1) + ... + c_(t)``, let ``t`` be the largest index with ``S_t <= B`` and
    ``f = (B - S_t) / c_(t+1)`` (0 if ``t = N``). Then at ``w = x_(k)``::

        N * sup E[(X - w)_+] = sum_{i<=k} (x_(i) - w) + G_k,
        G_k = S_k + (hi - w) * (t - k + f)   if k <= t,   else B.

    Everything is a cumulative sum over the sorted columns: ``O(N log N)`` per column
    and fully vectorised. Columns with ``hi = +inf`` get the Lipschitz value
    ``CVaR_emp + epsilon / (1 - beta)``, which is then exact.
    """
    m = x.shape[1]
    out = np.empty(m)
    fin = np.isfinite(hi)
    if np.any(~fin):
        out[~fin] = empirical_cvar_rows(x[:, ~fin].T, beta) + epsilon / (1.0 - beta)
    if np.any(fin):  # the knapsack formula, one implementation for every level
        out[fin] = Exact1D(x[:, fin], epsilon, hi[fin]).value(1.0 - beta)
    return out


def worst_case_cvar_columns(
    samples: ArrayLike,
    beta: float,
    epsilon: float,
    support: Support = None,
    method: Reformulation = Reformulation.EXACT,
) -> FloatArray:
    """Worst-case CVaR of many independent scalar variables at once.

    Parameters
    ----------
    samples : array_like, shape (N, m)
        Column ``j`` holds the ``N`` samples of the ``j``-th scalar variable (a 1-D
        input is one column).
    beta : float
        CVaR level in (0, 1).
    epsilon : float
        Radius (>= 0) of each one-dimensional type-1 Wasserstein ball.
    support : (lo, hi) or None
        Per-column support interval, arrays of shape ``(m,)`` (entries may be
        infinite); ``None`` is unbounded.
    method : Reformulation
        ``EXACT``: the exact supremum using the support (see
        :func:`exact_cvar_columns_1d` for the closed form; ``O(N log N)`` per column).
        ``LIPSCHITZ``: ``CVaR_emp + epsilon / (1 - beta)``, which ignores the box and is
        an upper bound of the exact value (equal when ``hi = +inf``).

    Returns
    -------
    numpy.ndarray, shape (m,)
        Entry ``j`` is ``sup_{W1(P, P_hat_j) <= epsilon} CVaR_beta^P(X_j)``.

    Notes
    -----
    For the lower side of a tube use ``-worst_case_cvar_columns(-samples, ...,
    support=(-hi, -lo))``.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.array([[0.0], [1.0], [2.0], [3.0]])
    >>> float(worst_case_cvar_columns(x, 0.5, 0.0)[0])
    2.5
    >>> float(worst_case_cvar_columns(x, 0.5, 10.0, support=([0.0], [4.0]))[0])
    4.0
    """
    b = check_beta(beta)
    e = check_epsilon(epsilon)
    meth = check_method(method)
    x = check_samples(samples)
    lo, hi = check_support(support, x.shape[1], x)
    x = clip_to_support(x, lo, hi)
    if meth is Reformulation.LIPSCHITZ:
        out: FloatArray = empirical_cvar_rows(x.T, b) + e / (1.0 - b)
        return out
    return exact_cvar_columns_1d(x, b, e, hi)
