"""Stage 1 (offline): gains, error samples, tube bounds and tightened sets per station."""

from __future__ import annotations

import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wdrmpc.config import Method, Reformulation
from wdrmpc.tube._bounds import check_tube_method, tube_bounds
from wdrmpc.tube._errors import error_support, propagate_errors
from wdrmpc.tube._gain import closed_loop_factor, design_gain, validate_gain
from wdrmpc.tube._sets import TightenedSets, tighten

__all__ = ["Stage1Result", "compute_stage1"]


@dataclass(frozen=True, eq=False)
class Stage1Result:
    """Result of stage 1 for ``S`` stations over ``T`` slots.

    Attributes
    ----------
    gain : numpy.ndarray, shape (S,)
        Feedback gain ``K`` per station (1/h).
    a_cl : numpy.ndarray, shape (S,)
        Closed-loop factor ``1 + dt K``.
    lo, hi : numpy.ndarray, shape (T + 1, S)
        Tube bounds ``a_lo(k), a_hi(k)`` (MWh); step 0 is ``[0, 0]`` (``e(0) = 0``).
    sets : TightenedSets
        Tightened nominal SoC and power sets.
    time_s_per_station : numpy.ndarray, shape (S,)
        Wall time of the per-station work (error propagation and bounds), seconds.
    time_s : float
        Wall time of the whole call, including the gain design and tightening.
    time_s_gain : float
        Wall time of the gain design (0 when the gain was given; cached designs
        are near 0).
    method : Method
        The closed-loop method whose tube this is.
    reformulation : Reformulation
        The WDR reformulation used.
    beta, epsilon, dt_h : float
        Parameters used.
    """

    gain: NDArray[np.float64]
    a_cl: NDArray[np.float64]
    lo: NDArray[np.float64]
    hi: NDArray[np.float64]
    sets: TightenedSets
    time_s_per_station: NDArray[np.float64]
    time_s: float
    time_s_gain: float
    method: Method
    reformulation: Reformulation
    beta: float
    epsilon: float
    dt_h: float

    @property
    def station_names(self) -> tuple[str, ...]:
        """Labels of the stations."""
        return self.sets.station_names

    @property
    def radius(self) -> NDArray[np.float64]:
        """Half-width ``(hi - lo) / 2`` of the tube, shape (T + 1, S)."""
        out: NDArray[np.float64] = 0.5 * (self.hi - self.lo)
        return out


def _station_bounds(
    w: NDArray[np.float64],
    w_lo: NDArray[np.float64],
    w_hi: NDArray[np.float64],
    a_cl: float,
    beta: float,
    epsilon: float,
    method: Method,
    reformulation: Reformulation,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Bounds of one station; ``w`` is (N, T), ``w_lo/w_hi`` (T,). Top level for pickling."""
    t0 = time.perf_counter()
    t = w.shape[1]
    if method is Method.STATIC:
        lo, hi = tube_bounds(w, beta, epsilon, (w_lo, w_hi), Method.STATIC, reformulation)
    else:
        e = propagate_errors(w[:, :, None], np.array([a_cl]))[:, 1:, 0]  # (N, T)
        e_lo, e_hi = error_support(w_lo[:, None], w_hi[:, None], np.array([a_cl]))
        sup = (e_lo[1:, 0], e_hi[1:, 0])
        lo_k, hi_k = tube_bounds(e, beta, epsilon, sup, method, reformulation)
        lo = np.concatenate([[0.0], lo_k])  # e(0) = 0 is known exactly
        hi = np.concatenate([[0.0], hi_k])
    if lo.shape != (t + 1,):
        raise RuntimeError("internal error: tube of wrong length")
    return lo, hi, time.perf_counter() - t0


def compute_stage1(
    w_train: ArrayLike,
    w_support: tuple[ArrayLike, ArrayLike],
    *,
    dt_h: float,
    beta: float,
    epsilon: float,
    method: Method,
    reformulation: Reformulation = Reformulation.EXACT,
    soc_min: ArrayLike,
    soc_max: ArrayLike,
    p_ch_max: ArrayLike,
    p_dch_max: ArrayLike,
    gain: ArrayLike | None = None,
    station_names: Sequence[str] | None = None,
    n_jobs: int = 1,
    feedback: bool = True,
) -> Stage1Result:
    """Run stage 1: gain, error samples, tube bounds and tightened sets.

    Stations are independent (diagonal ``A``, ``B``): each one's tube is computed
    from its own column of ``w_train``, serially or in a process pool.

    Parameters
    ----------
    w_train : array_like, shape (N, T, S)
        Training disturbance sequences (MWh per slot), ``T`` slots of absolute
        time (``Tl + Tc`` in the default closed-loop mode), ``S`` stations.
    w_support : (lo, hi)
        Disturbance support, each of shape (T, S).
    dt_h : float
        Slot length (h).
    beta, epsilon : float
        CVaR level in (0, 1) and Wasserstein radius (MWh) >= 0.
    method : Method
        The closed-loop method whose tube is built (see :func:`tube_bounds`).
    reformulation : Reformulation
        WDR evaluation.
    soc_min, soc_max, p_ch_max, p_dch_max : array_like, scalar or (S,)
        Battery limits (MWh, MW).
    gain : array_like or None
        Feedback gain, scalar or (S,); ``None`` (or a NaN entry, for that station only)
        designs it with :func:`design_gain` (per station, ``w_max`` the largest ``|w|``
        of its support).
    station_names : sequence of str, optional
        Labels for error messages and plots.
    n_jobs : int, default 1
        Worker processes; 1 runs serially in this process.
    feedback : bool, default True
        ``False``: no SoC feedback (``K = 0``, ``a_cl = 1``, ``gain`` must be None); the
        error then accumulates and the power set is not tightened. The Static method
        uses this.

    Returns
    -------
    Stage1Result

    Raises
    ------
    ValueError
        On malformed input (naming the argument).
    TubeError
        If a given gain is not stabilising or a tube does not fit its station.
    """
    t_start = time.perf_counter()
    check_tube_method(method)
    w, w_lo, w_hi = _checked_disturbances(w_train, w_support)
    if int(n_jobs) != n_jobs or n_jobs < 1:
        raise ValueError(f"n_jobs must be a positive integer, got {n_jobs!r}")
    k, a_cl, time_gain = _gains(gain, dt_h, w_lo, w_hi, feedback=feedback)
    lo, hi, times = _all_station_bounds(w, w_lo, w_hi, a_cl, beta, epsilon, method,
                                        reformulation, int(n_jobs))
    sets = tighten(lo, hi, k, soc_min, soc_max, p_dch_max, p_ch_max, station_names)
    return Stage1Result(
        gain=k,
        a_cl=a_cl,
        lo=lo,
        hi=hi,
        sets=sets,
        time_s_per_station=times,
        time_s=time.perf_counter() - t_start,
        time_s_gain=time_gain,
        method=method,
        reformulation=reformulation,
        beta=float(beta),
        epsilon=float(epsilon),
        dt_h=float(dt_h),
    )


def _checked_disturbances(
    w_train: ArrayLike, w_support: tuple[ArrayLike, ArrayLike]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The training disturbances (N, T, S) and their support, each (T, S), validated."""
    w = np.asarray(w_train, dtype=float)
    if w.ndim != 3 or w.shape[0] < 1 or w.shape[1] < 1:  # S = 0: a grid without stations
        raise ValueError(f"w_train must have shape (N, T, S), got shape {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("w_train contains NaN or infinite values")
    _, t, s = w.shape
    try:
        wlo_raw, whi_raw = w_support
    except (TypeError, ValueError) as exc:
        raise ValueError("w_support must be a pair (lo, hi) of arrays of shape (T, S)") from exc
    w_lo = np.broadcast_to(np.asarray(wlo_raw, dtype=float), (t, s)).copy()
    w_hi = np.broadcast_to(np.asarray(whi_raw, dtype=float), (t, s)).copy()
    if not (np.all(np.isfinite(w_lo)) and np.all(np.isfinite(w_hi))):
        raise ValueError("w_support must be finite (a bounded box) for the error support")
    if np.any(w_lo > w_hi):
        raise ValueError("w_support: lo > hi somewhere")
    return w, w_lo, w_hi


def _gains(
    gain: ArrayLike | None, dt_h: float, w_lo: NDArray[np.float64], w_hi: NDArray[np.float64],
    *, feedback: bool,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Feedback gain and closed-loop factor per station, and the design's wall time.

    Without feedback ``K = 0`` and ``a_cl = 1``. Otherwise a given gain is validated and a
    missing one (``None``, or NaN for one station) is designed with ``w_max`` the largest
    ``|w|`` of that station's support.
    """
    s = w_lo.shape[1]
    if not feedback:
        if gain is not None:
            raise ValueError("gain must be None when feedback=False (the gain is then 0)")
        return np.zeros(s), np.ones(s), 0.0
    t_gain = time.perf_counter()
    given = np.full(s, np.nan) if gain is None else np.asarray(gain, dtype=float).ravel()
    if given.shape == (1,):
        given = np.full(s, float(given[0]))
    if given.shape != (s,):
        raise ValueError(f"gain must be a scalar or have shape ({s},), got {given.shape}")
    missing = np.isnan(given)
    if missing.any():  # designed per station, w_max the largest |w| of its support
        w_max = np.maximum(np.abs(w_lo), np.abs(w_hi)).max(axis=0)
        given = given.copy()
        given[missing] = [design_gain(dt_h, w_max=float(max(w_max[j], 1e-12)))
                          for j in np.flatnonzero(missing)]
    k = validate_gain(given, dt_h)
    time_gain = time.perf_counter() - t_gain
    return k, closed_loop_factor(k, dt_h), time_gain


def _all_station_bounds(
    w: NDArray[np.float64], w_lo: NDArray[np.float64], w_hi: NDArray[np.float64],
    a_cl: NDArray[np.float64], beta: float, epsilon: float, method: Method,
    reformulation: Reformulation, n_jobs: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Tube bounds (T + 1, S) of every station, serially or in a process pool, and times."""
    s = w.shape[2]
    args = [
        (w[:, :, j], w_lo[:, j], w_hi[:, j], float(a_cl[j]), beta, epsilon, method, reformulation)
        for j in range(s)
    ]
    if n_jobs == 1 or s == 1:
        results = [_station_bounds(*a) for a in args]
    else:
        with ProcessPoolExecutor(max_workers=min(n_jobs, s)) as pool:
            futures = [pool.submit(_station_bounds, *a) for a in args]
            results = [f.result() for f in futures]
    empty = np.zeros((w.shape[1] + 1, 0))
    lo = np.column_stack([r[0] for r in results]) if results else empty
    hi = np.column_stack([r[1] for r in results]) if results else empty
    return lo, hi, np.array([r[2] for r in results])
