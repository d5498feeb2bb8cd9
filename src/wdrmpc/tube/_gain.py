"""Ancillary feedback gain of the error dynamics ``e(t+1) = (A + B K) e(t) + w(t)``.

The design is the standard LMI for the smallest ellipsoidal robust positively
invariant (RPI) set of the closed loop under a bounded additive disturbance
(the construction used in tube MPC to pick ``K``, cf. Limon et al. 2010, Sec. 7.2,
and Alvarado's tube-MPC examples; the matrix algebra is that of Kothare,
Balakrishnan & Morari 1996 and Boyd et al. 1994, Ch. 5-6). See :func:`design_gain`.
"""

from __future__ import annotations

import math
import warnings
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wdrmpc.errors import TubeError, shown

__all__ = ["closed_loop_factor", "design_gain", "stabilising_gain_range", "validate_gain"]

_DEFAULT_N_LAMBDA = 49


def stabilising_gain_range(dt_h: float) -> tuple[float, float]:
    """Open interval of scalar gains ``K`` with ``|1 + dt K| < 1``.

    Parameters
    ----------
    dt_h : float
        Slot length in hours (``B = dt``), strictly positive.

    Returns
    -------
    tuple of float
        ``(-2 / dt_h, 0)``; every ``K`` strictly inside makes ``A + B K`` Schur.

    Examples
    --------
    >>> stabilising_gain_range(1.0)
    (-2.0, 0.0)
    """
    dt = _check_dt(dt_h)
    return (-2.0 / dt, 0.0)


def closed_loop_factor(gain: ArrayLike, dt_h: float) -> NDArray[np.float64]:
    """Closed-loop factor ``a_cl = A + B K = 1 + dt K`` (elementwise).

    Parameters
    ----------
    gain : array_like
        Scalar gain(s) ``K`` in MW per MWh (1/h).
    dt_h : float
        Slot length in hours.

    Returns
    -------
    numpy.ndarray
        ``1 + dt_h * gain`` with the shape of ``gain``.
    """
    dt = _check_dt(dt_h)
    return 1.0 + dt * np.asarray(gain, dtype=float)


def validate_gain(gain: ArrayLike, dt_h: float) -> NDArray[np.float64]:
    """Accept a user-supplied gain if it makes ``A + B K`` Schur stable.

    Parameters
    ----------
    gain : array_like
        Scalar or one gain per station.
    dt_h : float
        Slot length in hours.

    Returns
    -------
    numpy.ndarray
        The gain as a float array (at least 1-D).

    Raises
    ------
    TubeError
        If some ``|1 + dt K| >= 1`` (or the gain is not finite), naming the
        offending entry and the stabilising range ``-2/dt < K < 0``.

    Examples
    --------
    >>> validate_gain(-0.5, 1.0)
    array([-0.5])
    """
    dt = _check_dt(dt_h)
    k = np.atleast_1d(np.asarray(gain, dtype=float))
    if k.ndim != 1:
        raise TubeError(
            f"gain must be a scalar or a 1-D array (one per station), got shape {k.shape}"
        )
    lo, hi = stabilising_gain_range(dt)
    for idx, kj in enumerate(k):
        a = 1.0 + dt * kj
        if not np.isfinite(kj) or abs(a) >= 1.0:
            raise TubeError(
                f"gain[{idx}] = {shown(kj)} does not stabilise the error dynamics: "
                f"|1 + dt*K| = |1 + {dt:g}*{kj:g}| = {abs(a):.6g} >= 1 "
                f"(A + B K must be Schur). Stabilising gains for dt = {dt:g} h are "
                f"{lo:g} < K < {hi:g}; K = {-1.0 / dt:g} is deadbeat."
            )
    return k


def design_gain(
    dt_h: float,
    *,
    w_max: float = 1.0,
    u_max: float | None = None,
    e_max: float | None = None,
    n_lambda: int = _DEFAULT_N_LAMBDA,
    solver: str = "closed-form",
) -> float:
    r"""Design ``K`` by the minimal invariant-ellipsoid LMI.

    For ``e(t+1) = (A + B K) e(t) + w(t)`` with ``w`` in the polytope ``W`` with
    vertices ``w_i`` (here ``A = 1``, ``B = dt``, ``W = [-w_max, w_max]``), the
    ellipsoid ``E = {e : e^T P^{-1} e <= 1}`` is robust positively invariant,
    ``(A + B K) E + W ⊆ E``, if there is ``lambda in (0, 1)`` with (S-procedure,
    congruence with ``diag(P, 1, I)``, Schur complement, ``Y = K P``)

    .. math::

        \begin{bmatrix}
          \lambda P & 0 & (A P + B Y)^\top \\
          0 & 1 - \lambda & w_i^\top \\
          A P + B Y & w_i & P
        \end{bmatrix} \succeq 0 \quad \forall i .

    The design solves, for each ``lambda`` on a fixed grid
    ``linspace(0.01, 0.99, n_lambda)``,

    ``minimise trace(P)`` over ``P > 0, Y`` subject to the LMIs above and, when
    given, ``[[u_max^2, Y], [Y^T, P]] >= 0`` (``|K e| <= u_max`` on ``E``) and
    ``[[e_max^2, P], [P, P]] >= 0`` (``E ⊆ [-e_max, e_max]``),

    keeps the ``lambda`` with the smallest trace and returns ``K = Y P^{-1}``.
    The disturbance is scaled to ``w_max = 1`` before solving (and ``u_max``,
    ``e_max`` with it), so the problem is well conditioned for MWh-sized data.

    For the scalar integrator each ``lambda``'s problem is one-dimensional and is
    solved exactly (``solver="closed-form"``, the default; no SDP solver): with
    ``w_max = 1`` and ``a = a_cl``, the LMIs hold iff ``a^2 < lambda`` and
    ``P >= lambda / ((lambda - a^2) (1 - lambda))``, the input bound iff
    ``K^2 P <= u_max^2`` and the error bound iff ``P <= e_max^2``. The smallest
    ``P`` is at ``a = 0``: the deadbeat ``K = -1/dt`` with ``P = 1 / (1 - lambda)``,
    unless ``u_max`` excludes it at that ``lambda`` (``u_max^2 dt^2 < 1 / (1 - lambda)``);
    then ``a`` is the smallest root of ``(1 - a)^2 = c (lambda - a^2)``,
    ``c = u_max^2 dt^2 (1 - lambda) / lambda``, feasible iff ``u_max >= w_max / dt``.
    ``solver="CLARABEL"`` or ``"SCS"`` solves the same LMIs with cvxpy and returns
    ``K`` to the solver's tolerance (the tests check both agree).

    Parameters
    ----------
    dt_h : float
        Slot length in hours (``B = dt``).
    w_max : float, default 1.0
        Disturbance bound ``|w| <= w_max`` (MWh per slot), strictly positive.
    u_max : float or None
        Optional bound on the feedback action ``|K e|`` (MW) over the ellipsoid.
    e_max : float or None
        Optional bound on the error set, ``E ⊆ [-e_max, e_max]`` (MWh).
    n_lambda : int, default 49
        Number of grid points for the S-procedure multiplier ``lambda``.
    solver : str, default "closed-form"
        ``"closed-form"`` (the exact scalar optimum per ``lambda``), or a cvxpy SDP
        solver for the LMIs (``"CLARABEL"`` or ``"SCS"``).

    Returns
    -------
    float
        The gain ``K`` (1/h) with ``|1 + dt K| < 1``.

    Raises
    ------
    TubeError
        If the LMIs are infeasible for every ``lambda`` (e.g. ``u_max < w_max/dt``)
        or the result is not Schur stable.
    ValueError
        If an argument is out of range.

    Notes
    -----
    The result is deterministic (fixed grid, fixed solver) and cached on its
    arguments; cvxpy is imported only when a design is solved with an SDP solver.

    Examples
    --------
    >>> k = design_gain(1.0)
    >>> k
    -1.0
    """
    dt = _check_dt(dt_h)
    if not (np.isfinite(w_max) and w_max > 0):
        raise ValueError(f"w_max must be a positive finite number, got {w_max!r}")
    for name, val in (("u_max", u_max), ("e_max", e_max)):
        if val is not None and not (np.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be None or a positive finite number, got {val!r}")
    if int(n_lambda) != n_lambda or n_lambda < 1:
        raise ValueError(f"n_lambda must be a positive integer, got {n_lambda!r}")
    solver_u = str(solver).upper()
    if solver_u not in ("CLOSED-FORM", "CLARABEL", "SCS"):
        raise ValueError(f"solver must be 'closed-form', 'CLARABEL' or 'SCS', got {solver!r}")
    u_scaled = None if u_max is None else float(u_max) / float(w_max)
    e_scaled = None if e_max is None else float(e_max) / float(w_max)
    k = _design_scalar_cached(float(dt), u_scaled, e_scaled, int(n_lambda), solver_u)
    validate_gain(k, dt)
    return k


@lru_cache(maxsize=128)
def _design_scalar_cached(
    dt: float, u_max: float | None, e_max: float | None, n_lambda: int, solver: str
) -> float:
    if solver == "CLOSED-FORM":
        return _design_scalar_exact(dt, u_max=u_max, e_max=e_max, n_lambda=n_lambda)[0]
    a = np.array([[1.0]])
    b = np.array([[dt]])
    w_vertices = np.array([[-1.0], [1.0]])
    k, _ = _design_lmi(a, b, w_vertices, u_max=u_max, e_max=e_max, n_lambda=n_lambda,
                       solver=solver)
    return float(k[0, 0])


def _lambda_grid(n_lambda: int) -> NDArray[np.float64]:
    return np.linspace(0.01, 0.99, n_lambda) if n_lambda > 1 else np.array([0.5])


def _infeasible() -> TubeError:
    return TubeError(
        "the invariant-ellipsoid LMI for the feedback gain is infeasible for every "
        "lambda on the grid; relax u_max / e_max (a scalar integrator needs "
        "u_max >= w_max / dt) or pass a gain explicitly"
    )


def _design_scalar_exact(
    dt: float, *, u_max: float | None, e_max: float | None, n_lambda: int
) -> tuple[float, float, float]:
    """The LMI design for ``A = 1``, ``B = dt``, ``w_max = 1``, solved exactly per lambda
    (see :func:`design_gain`) with the same selection over the grid as :func:`_design_lmi`:
    ``(K, P, lambda)`` of the smallest ``P``."""
    best_val = np.inf
    best: tuple[float, float, float] | None = None
    for lv in _lambda_grid(n_lambda):
        lam = float(lv)
        a_cl = 0.0
        if u_max is not None:
            c = (u_max * dt) ** 2 * (1.0 - lam) / lam
            if c * lam < 1.0:  # the deadbeat gain exceeds the input bound at this lambda
                disc = 1.0 - (1.0 + c) * (1.0 - c * lam)
                if disc < 0.0:  # u_max < 1 / dt: no a_cl meets it
                    continue
                a_cl = (1.0 - c * lam) / (1.0 + math.sqrt(disc))  # the smaller root
        p = lam / ((lam - a_cl * a_cl) * (1.0 - lam))
        if e_max is not None and p > e_max * e_max:
            continue
        if p < best_val - 1e-12:
            best_val = p
            best = ((a_cl - 1.0) / dt, p, lam)
    if best is None:
        raise _infeasible()
    return best


def _design_lmi(
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    w_vertices: NDArray[np.float64],
    *,
    u_max: float | None,
    e_max: float | None,
    n_lambda: int,
    solver: str,
) -> tuple[NDArray[np.float64], float]:
    """Solve the invariant-ellipsoid LMI for general ``(A, B)``: ``K`` (m, n) and the
    smallest ``trace(P)`` over the grid."""
    import cvxpy as cp  # lazy: slow import

    n, m = b.shape
    p_var = cp.Variable((n, n), symmetric=True)
    y_var = cp.Variable((m, n))
    lam = cp.Parameter(nonneg=True)
    one_minus = cp.Parameter(nonneg=True)
    acl = a @ p_var + b @ y_var
    cons: list[Any] = [p_var >> 1e-9 * np.eye(n)]
    for w in w_vertices:
        wc = w.reshape(n, 1)
        blk = cp.bmat(
            [
                [lam * p_var, np.zeros((n, 1)), acl.T],
                [np.zeros((1, n)), cp.reshape(one_minus, (1, 1), order="F"), wc.T],
                [acl, wc, p_var],
            ]
        )
        cons.append(0.5 * (blk + blk.T) >> 0)
    if u_max is not None:
        for r in range(m):
            blk_u = cp.bmat(
                [[np.array([[u_max**2]]), y_var[r : r + 1, :]], [y_var[r : r + 1, :].T, p_var]]
            )
            cons.append(0.5 * (blk_u + blk_u.T) >> 0)
    if e_max is not None:
        for r in range(n):
            row = p_var[r : r + 1, :]
            blk_e = cp.bmat([[np.array([[e_max**2]]), row], [row.T, p_var]])
            cons.append(0.5 * (blk_e + blk_e.T) >> 0)
    prob = cp.Problem(cp.Minimize(cp.trace(p_var)), cons)
    best_val = np.inf
    best_k: NDArray[np.float64] | None = None
    for lv in _lambda_grid(n_lambda):
        lam.value = float(lv)
        one_minus.value = float(1.0 - lv)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(solver=solver)
        except cp.error.SolverError:
            continue
        if prob.status not in ("optimal", "optimal_inaccurate") or p_var.value is None:
            continue
        val = float(np.trace(p_var.value))
        if val < best_val - 1e-12:
            best_val = val
            best_k = np.asarray(y_var.value @ np.linalg.inv(p_var.value), dtype=float)
    if best_k is None:
        raise _infeasible()
    return best_k, best_val


def _check_dt(dt_h: float) -> float:
    dt = float(dt_h)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt_h must be a positive finite number of hours, got {dt_h!r}")
    return dt
