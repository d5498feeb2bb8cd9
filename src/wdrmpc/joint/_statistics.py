"""The statistics of the joint target's calibration: the thresholds, the p-value, the scan.

Pure functions of per-day losses, with no planner in sight, so that each promise can be
checked on synthetic plan families whose failure curve is known (tests/test_joint_promises.py).

* :func:`crc_allowed_loss`: conformal risk control's threshold (Angelopoulos, Bates,
  Fisch, Lei, Schuster, "Conformal Risk Control", ICLR 2024, Theorem 1): with ``n``
  calibration losses in ``[0, 1]``, non-increasing in conservativeness, the least
  conservative candidate with ``n/(n+1) mean L + 1/(n+1) <= alpha`` has
  ``E L_test <= alpha``.
* :func:`hb_p_value`: the Hoeffding-Bentkus p-value of ``H0: E L > alpha`` (Bates,
  Angelopoulos, Lei, Malik, Jordan, "Distribution-free, risk-controlling prediction
  sets", JACM 2021, Proposition 3), used by Learn then Test (Angelopoulos, Bates, Candes,
  Jordan, Lei, "Learn then Test", 2021, Theorem 1) with fixed-sequence testing.
* :func:`scan`: walks the candidates from the most conservative feasible one and stops at
  the first that fails its guarantee's test.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from wdrmpc.config import Guarantee

__all__ = [
    "ScanResult",
    "crc_allowed_loss",
    "first_feasible",
    "hb_p_value",
    "min_confident_days",
    "min_marginal_days",
    "scan",
]


def crc_allowed_loss(n: int, beta: float) -> float:
    """Largest mean calibration loss conformal risk control accepts with ``n`` days:
    ``((n + 1)(1 - beta) - 1) / n`` (negative: no candidate passes)."""
    out = ((n + 1) * (1.0 - beta) - 1.0) / n
    return 0.0 if abs(out) < 1e-12 else out


def hb_p_value(mean_loss: float, n: int, alpha: float) -> float:
    """Hoeffding-Bentkus p-value of ``H0: E L > alpha`` from ``n`` losses in ``[0, 1]``:
    ``min(exp(-n h1(min(Lbar, alpha), alpha)), e P(Binom(n, alpha) <= ceil(n Lbar)))``
    (Bates et al. 2021, Proposition 3; ``h1`` the Bernoulli relative entropy)."""
    r = min(float(mean_loss), alpha)
    if r <= 0.0:
        hoeffding = (1.0 - alpha) ** n
    else:
        h1 = r * math.log(r / alpha) + (1 - r) * math.log((1 - r) / (1 - alpha))
        hoeffding = math.exp(-n * h1)
    from scipy import stats  # here: only the confident guarantee needs it (slow import)

    bentkus = math.e * float(stats.binom.cdf(math.ceil(n * float(mean_loss) - 1e-9), n, alpha))
    return min(hoeffding, bentkus, 1.0)


def min_marginal_days(beta: float) -> int:
    """Calibration days below which conformal risk control accepts nothing:
    the smallest ``n`` with ``(n + 1)(1 - beta) >= 1``."""
    return max(int(math.ceil(1.0 / (1.0 - beta) - 1.0 - 1e-9)), 1)


def min_confident_days(beta: float, confidence: float) -> int:
    """Calibration days below which Learn then Test rejects nothing:
    the smallest ``n`` with ``beta^n <= 1 - confidence``."""
    return int(math.ceil(math.log(1.0 - confidence) / math.log(beta) - 1e-12))


def first_feasible(soft_at: Callable[[int], bool], n_candidates: int, lo: int = 1) -> int | None:
    """The first candidate from ``lo`` on whose plans need no soft problem, by bisection
    (None: none). Feasibility is monotone in the knob: a less conservative candidate has
    smaller margins in every row, so it is feasible wherever a more conservative one is.
    ``soft_at(lo)`` is asked first: on most grids the search ends there."""
    if n_candidates <= lo:
        return None
    if not soft_at(lo):
        return lo
    hi = n_candidates - 1  # lo soft; hi feasible once checked
    if hi == lo or soft_at(hi):
        return None
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if soft_at(mid):
            lo = mid
        else:
            hi = mid
    return hi


def check_guarantee(guarantee: Guarantee) -> Guarantee:
    """``guarantee`` if it is a :class:`~wdrmpc.config.Guarantee` member (a plain string
    such as ``"marginal"`` is refused: the choice travels as the enum)."""
    if not isinstance(guarantee, Guarantee):
        raise ValueError(f"guarantee = {guarantee!r} must be one of "
                         f"{', '.join(f'Guarantee.{g.name}' for g in Guarantee)}")
    return guarantee


@dataclass(frozen=True)
class ScanResult:
    """What :func:`scan` found.

    ``chosen``: the last candidate that passed (``certified``) or, when none did, the
    most conservative feasible one (``start``; the box when nothing is feasible).
    ``losses`` and ``p_values`` are NaN where the scan did not ask; ``soft`` counts the
    soft answers of the candidates asked before ``start``; ``day_losses`` holds each
    asked candidate's per-day losses as ``losses_at`` gave them."""

    chosen: int
    losses: tuple[float, ...]
    p_values: tuple[float, ...]
    soft: int
    start: int | None
    certified: bool
    day_losses: dict[int, np.ndarray]


def scan(
    losses_at: Callable[[int], tuple[np.ndarray, int]],
    n_candidates: int,
    *,
    guarantee: Guarantee,
    allowed: float,
    alpha: float,
    delta: float,
) -> ScanResult:
    """Walk the candidates from the most conservative feasible one (index 0 is the box)
    towards the least conservative, and stop at the first that fails.

    ``losses_at(j)`` gives the per-day losses in ``[0, 1]`` at candidate ``j`` and the
    number of its plans that needed the soft problem (0: none). The box is asked first,
    like every candidate. If its plan is soft, the candidates that are soft before the
    first feasible one (found by bisection, :func:`first_feasible`) are passed over:
    the grid's limits cannot carry so conservative a plan, so more conservatism buys
    nothing there. The start depends only on whether plans are soft, not on any
    held-out loss.

    Marginal and cross-validated: the losses are made non-increasing in
    conservativeness by a running maximum from the start (the envelope
    ``max_{start <= k <= j} L_d(k)`` is at least the loss ``L_d(j)`` itself and is
    monotone, as conformal risk control needs), and a candidate passes while the
    envelope's mean is at most ``allowed``. Confident: fixed-sequence testing in the
    same order, a candidate passes while the Hoeffding-Bentkus p-value of
    ``H0: E L > alpha`` is at most ``delta``.
    """
    check_guarantee(guarantee)
    losses = [float("nan")] * n_candidates
    pvals = [float("nan")] * n_candidates
    asked: dict[int, tuple[np.ndarray, int]] = {}

    def ask(j: int) -> tuple[np.ndarray, int]:
        if j not in asked:
            asked[j] = losses_at(j)
        return asked[j]

    start: int | None = 0
    if ask(0)[1]:
        start = first_feasible(lambda j: bool(ask(j)[1]), n_candidates)
    soft = 0
    for j, (day, soft_j) in asked.items():
        if soft_j and (start is None or j < start):
            soft += soft_j
            losses[j] = float(day.mean())
    chosen, certified = (0 if start is None else start), False
    running: np.ndarray | None = None
    for j in range(n_candidates if start is None else start, n_candidates):
        day, _ = ask(j)
        running = day if running is None else np.maximum(running, day)
        if guarantee is Guarantee.CONFIDENT:
            losses[j] = float(day.mean())
            pvals[j] = hb_p_value(losses[j], day.size, alpha)
            ok = pvals[j] <= delta
        else:
            losses[j] = float(running.mean())
            ok = losses[j] <= allowed + 1e-12
        if not ok:
            break
        chosen, certified = j, True
    return ScanResult(chosen=chosen, losses=tuple(losses), p_values=tuple(pvals), soft=soft,
                      start=start, certified=certified,
                      day_losses={j: d for j, (d, _) in asked.items()})
