"""WDR-CVaR tubes with a level per step, station and side (risk allocation).

``a_hi(k, j) = sup_Q CVaR_{1 - delta_up(k, j)}(e(k, j))`` and
``a_lo(k, j) = -sup_Q CVaR_{1 - delta_lo(k, j)}(-e(k, j))`` over the one-dimensional
Wasserstein balls of the error samples, evaluated exactly with the error's support
(:func:`wdrmpc.dro._level_cvar.cvar_levels_1d`; ``delta = 0`` gives the support's end, the
robust tube). The gain is that of a stage-1 result already computed (the LMI design
does not depend on the levels), and so is the method the tube serves.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike

from wdrmpc.config import Reformulation
from wdrmpc.dro import cvar_levels_1d
from wdrmpc.tube._errors import error_support, propagate_errors
from wdrmpc.tube._sets import tighten
from wdrmpc.tube._stage1 import Stage1Result

__all__ = ["tube_at_levels"]


def tube_at_levels(
    base: Stage1Result,
    w_train: ArrayLike,
    w_support: tuple[ArrayLike, ArrayLike],
    delta_up: np.ndarray,
    delta_lo: np.ndarray,
    epsilon: float,
    *,
    soc_min: ArrayLike,
    soc_max: ArrayLike,
    p_ch_max: ArrayLike,
    p_dch_max: ArrayLike,
) -> Stage1Result:
    """Stage 1 of ``base`` with tube bounds at the given levels (each (T + 1, S))."""
    w = np.asarray(w_train, dtype=float)
    _, t, s = w.shape
    w_lo = np.broadcast_to(np.asarray(w_support[0], dtype=float), (t, s))
    w_hi = np.broadcast_to(np.asarray(w_support[1], dtype=float), (t, s))
    e = propagate_errors(w, base.a_cl)[:, 1:]  # (N, T, S): e(1..T)
    e_lo, e_hi = error_support(w_lo, w_hi, base.a_cl)  # (T + 1, S)
    n = e.shape[0]
    x = e.reshape(n, t * s)
    hi = cvar_levels_1d(x, np.asarray(delta_up)[1 : t + 1].ravel(), epsilon,
                        e_hi[1:].ravel()).reshape(t, s)
    lo = -cvar_levels_1d(-x, np.asarray(delta_lo)[1 : t + 1].ravel(), epsilon,
                         -e_lo[1:].ravel()).reshape(t, s)
    hi = np.clip(hi, e_lo[1:], e_hi[1:])
    lo = np.clip(lo, e_lo[1:], e_hi[1:])
    lo = np.minimum(lo, hi)
    a_lo = np.vstack([np.zeros((1, s)), lo])
    a_hi = np.vstack([np.zeros((1, s)), hi])
    sets = tighten(a_lo, a_hi, base.gain, soc_min, soc_max, p_dch_max, p_ch_max,
                   base.sets.station_names)
    return replace(base, lo=a_lo, hi=a_hi, sets=sets, reformulation=Reformulation.EXACT,
                   epsilon=float(epsilon))
