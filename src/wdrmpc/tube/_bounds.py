"""Tube bounds ``[a_lo(k), a_hi(k)]`` of the error per step and station.

Four tubes, differing only in how the interval is built (FORMULATION.md Sec. 5), keyed
on the closed-loop :class:`~wdrmpc.config.Method` they serve:

``Method.WDR_MPC`` (WDR)
    ``a_hi = sup_Q CVaR_beta(e)``, ``a_lo = -sup_Q CVaR_beta(-e)`` over the type-1
    Wasserstein ball of radius ``epsilon`` around the empirical distribution of the
    samples of each ``(k, j)`` separately (one-dimensional balls), evaluated by
    :func:`wdrmpc.dro.worst_case_cvar_columns` with ``reformulation``
    ``Reformulation.EXACT`` (uses the support) or ``Reformulation.LIPSCHITZ``
    (``CVaR_emp + epsilon / (1 - beta)``).
    When a support is given the bounds are clipped into it: the error cannot leave
    its support, so a bound outside it only adds conservatism.
``Method.SAA_MPC`` (SAA)
    Empirical one-sided ``beta``-quantiles on each side ("two-sided" = each tail
    has mass at most ``1 - beta``): ``a_hi`` is the smallest sample with empirical
    CDF ``>= beta`` (numpy's ``inverted_cdf``), ``a_lo`` the mirror image,
    ``-quantile_beta(-e)``. Each one-sided constraint is then met with empirical
    probability ``>= beta``, as with the CVaR tube; both together with ``>= 2 beta - 1``.
    Requires ``beta > 0.5`` (otherwise ``a_lo > a_hi`` is possible).
``Method.NORMAL_MPC``, ``Method.DETERMINISTIC`` (none)
    Zeros (normal MPC on the mean forecast).
``Method.STATIC`` (static)
    Guo et al. (2018): the disturbance is a per-slot static uncertainty, bounded
    without accumulation. The input is the **disturbance** array ``w`` of shape
    ``(N, T, ...)``; the output is indexed like the error, ``(T + 1, ...)``, with
    step 0 equal to 0 and step ``k`` the WDR-CVaR bounds of ``w[:, k - 1]``
    (with ``support`` the support of ``w``, shape ``(T, ...)``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wdrmpc.config import Method, Reformulation
from wdrmpc.dro import check_beta, check_epsilon

__all__ = ["TUBE_METHODS", "check_tube_method", "tube_bounds"]

#: The closed-loop methods with a tube here (every one: a new ``Method`` needs its branch
#: in :func:`tube_bounds` and its entry here).
TUBE_METHODS: tuple[Method, ...] = (Method.WDR_MPC, Method.SAA_MPC, Method.NORMAL_MPC,
                                    Method.STATIC, Method.DETERMINISTIC)
#: The methods without a tube (zeros): normal MPC and the deterministic reference.
_NO_TUBE = (Method.NORMAL_MPC, Method.DETERMINISTIC)


def check_tube_method(method: Method) -> Method:
    """Return ``method`` if it is a :data:`TUBE_METHODS` member (a plain string such as
    ``"wdr-mpc"`` is refused: the choice travels as the enum)."""
    if not isinstance(method, Method) or method not in TUBE_METHODS:
        choices = ", ".join(f"Method.{m.name}" for m in TUBE_METHODS)
        raise ValueError(f"method must be one of {choices}, got {method!r}")
    return method


def _check_reformulation(reformulation: Reformulation) -> Reformulation:
    if not isinstance(reformulation, Reformulation):
        choices = ", ".join(f"Reformulation.{m.name}" for m in Reformulation)
        raise ValueError(f"reformulation must be one of {choices}, got {reformulation!r}")
    return reformulation


def tube_bounds(
    errors: ArrayLike,
    beta: float,
    epsilon: float,
    support: tuple[ArrayLike, ArrayLike] | None = None,
    method: Method = Method.WDR_MPC,
    reformulation: Reformulation = Reformulation.EXACT,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Lower and upper tube bounds per step (and station) from samples.

    Parameters
    ----------
    errors : array_like, shape (N, T) or (N, T, d)
        ``N`` samples of the error at each of ``T`` steps (and ``d`` stations).
        For ``Method.STATIC`` this is the disturbance array ``w`` instead.
    beta : float
        Level in (0, 1); each side is violated with (worst-case) probability at
        most ``1 - beta``.
    epsilon : float
        Wasserstein radius (>= 0, same unit as the samples); ignored by SAA and none.
    support : (lo, hi) or None
        Box support of the samples, each of the samples' trailing shape
        (``(T,)`` or ``(T, d)``), entries may be infinite; ``None`` is unbounded.
    method : Method
        The closed-loop method whose tube is built; see the module docstring.
    reformulation : Reformulation
        WDR evaluation for WDR-MPC and Static.

    Returns
    -------
    lo, hi : numpy.ndarray
        Of the trailing shape of ``errors`` (``(T + 1, ...)`` for Static).

    Raises
    ------
    ValueError
        Naming the argument: ``beta`` outside (0, 1), ``epsilon < 0``, NaN in the
        samples or support, a shape mismatch, samples outside the support, an
        unknown ``method`` or ``reformulation``.

    Examples
    --------
    >>> e = np.array([[0.0], [1.0], [2.0], [3.0]])
    >>> lo, hi = tube_bounds(e, 0.5, 0.0)
    >>> float(lo[0]), float(hi[0])
    (0.5, 2.5)
    """
    check_tube_method(method)
    _check_reformulation(reformulation)
    b = check_beta(beta)
    eps = check_epsilon(epsilon)
    x = np.asarray(errors, dtype=float)
    if x.ndim < 2:
        raise ValueError(f"errors must have shape (N, T) or (N, T, d), got shape {x.shape}")
    if x.shape[0] < 1 or x.size == 0:
        raise ValueError(f"errors must hold at least one sample, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("errors contains NaN or infinite values")
    trailing = x.shape[1:]
    sup = _check_support(support, trailing)
    cols = x.reshape(x.shape[0], -1)
    if sup is not None:
        slo, shi = sup[0].ravel(), sup[1].ravel()
        tol = 1e-9 * (1.0 + np.abs(np.where(np.isfinite(shi), shi, 0.0)))
        tol_lo = 1e-9 * (1.0 + np.abs(np.where(np.isfinite(slo), slo, 0.0)))
        if np.any(cols > shi + tol) or np.any(cols < slo - tol_lo):
            raise ValueError("errors: some samples lie outside support; widen the support")
        cols = np.clip(cols, slo, shi)

    if method in _NO_TUBE:
        z = np.zeros(trailing)
        return z, z.copy()
    if method is Method.SAA_MPC:
        if b <= 0.5:
            raise ValueError(f"beta must be > 0.5 for method SAA-MPC (each tail 1 - beta), got {b}")
        hi = np.quantile(cols, b, axis=0, method="inverted_cdf")
        lo = -np.quantile(-cols, b, axis=0, method="inverted_cdf")
        return lo.reshape(trailing), hi.reshape(trailing)

    lo, hi = _wdr_columns(cols, b, eps, sup, reformulation)
    lo, hi = lo.reshape(trailing), hi.reshape(trailing)
    if method is Method.STATIC:
        pad = np.zeros((1, *trailing[1:]))
        return np.concatenate([pad, lo]), np.concatenate([pad, hi])
    return lo, hi


def _wdr_columns(
    cols: NDArray[np.float64],
    beta: float,
    eps: float,
    sup: tuple[NDArray[np.float64], NDArray[np.float64]] | None,
    reformulation: Reformulation,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    from wdrmpc.dro import worst_case_cvar_columns

    if sup is None:
        hi = worst_case_cvar_columns(cols, beta, eps, None, reformulation)
        lo = -worst_case_cvar_columns(-cols, beta, eps, None, reformulation)
        return np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    slo, shi = sup[0].ravel(), sup[1].ravel()
    hi = worst_case_cvar_columns(cols, beta, eps, (slo, shi), reformulation)
    lo = -worst_case_cvar_columns(-cols, beta, eps, (-shi, -slo), reformulation)
    hi = np.minimum(np.asarray(hi, dtype=float), shi)
    lo = np.maximum(np.asarray(lo, dtype=float), slo)
    return lo, hi


def _check_support(
    support: tuple[ArrayLike, ArrayLike] | None, shape: tuple[int, ...]
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    if support is None:
        return None
    try:
        lo_raw, hi_raw = support
    except (TypeError, ValueError) as exc:
        raise ValueError("support must be None or a pair (lo, hi)") from exc
    parts = []
    for raw, label in ((lo_raw, "lo"), (hi_raw, "hi")):
        arr = np.asarray(raw, dtype=float)
        if arr.ndim == 0:
            arr = np.full(shape, float(arr))
        if arr.shape != shape:
            raise ValueError(
                f"support {label} must have the samples' trailing shape {shape}, got {arr.shape}"
            )
        if np.any(np.isnan(arr)):
            raise ValueError(f"support {label} contains NaN")
        parts.append(arr)
    lo, hi = parts
    if np.any(lo > hi):
        idx = tuple(int(i) for i in np.argwhere(lo > hi)[0])
        raise ValueError(f"support lo > hi at index {idx}")
    return lo, hi
