"""Rolling risk control: the joint target's knob adapted online from the realised days.

FORMULATION section 12. A backtest (or an operator) plans day ``d`` at the knob value
``theta_d`` and, once the day has happened, sees its loss ``l_d`` in ``[0, 1]`` (1: the
day had a violation). The update (Feldman, Ringel, Bates and Romano, "Achieving risk
control in online learning settings", TMLR 2023; adaptive conformal inference, Gibbs and
Candes 2021, is the same step on a quantile)

    theta_{d+1} = max(theta_min, theta_d + gamma (l_d - (1 - beta)))

reads nothing but the realised losses before ``d + 1``.

**The theorem it rests on.** Clipping at ``theta_min`` only raises ``theta``, so
``theta_{d+1} >= theta_d + gamma (l_d - alpha)`` with ``alpha = 1 - beta``; summed over
``T`` days it telescopes to, for *every* sequence of days (no assumption on how they are
distributed, seasons and drift included),

    (1/T) sum_d l_d  <=  alpha + (theta_{T+1} - theta_1) / (gamma T).          (1)

(1) is an identity of the update: :meth:`RollingRiskControl.realised_bound` evaluates
it on a run's own record. A bound fixed in advance needs ``theta`` to stay bounded: if
every day planned at ``theta >= theta_box`` (the support box) holds, ``theta`` falls on
each such day, and it can rise by at most ``gamma (1 - alpha)`` from below ``theta_box``,
so ``theta_{T+1} <= max(theta_1, theta_box + gamma beta)`` and

    (1/T) sum_d l_d  <=  alpha + (max(theta_1, theta_box + gamma beta) - theta_1) / (gamma T).  (2)

(:meth:`RollingRiskControl.bound`). It promises nothing about one day or one month, and
where the box itself fails (a soft-fallback period, a tube at a CVaR level) (2) does not
hold and the backtest says so; (1) still does.

**The knob.** ``theta`` counts steps of ``1/sqrt(2)`` in the joint target's ladder of
candidates (:func:`~wdrmpc.joint.knob_candidates`), from the least conservative
(``theta = 0``: the radius ``2^-10`` of the top one, or the per-row level ``1 - beta``
at a fixed radius) to the most conservative below the box (``theta = 20``), and the box
at ``theta >= THETA_BOX = 21``. Between steps it is continuous (the radius or level at
``2^{-(20 - theta)/2}`` of the top / ``2^{-theta/2}`` of ``1 - beta``). The ladder is
scaled from the day's own training window, as a single run's is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wdrmpc.errors import ConfigError
from wdrmpc.joint._conformal import knob_candidates
from wdrmpc.joint._knob import Candidate, Knob

__all__ = ["THETA_BOX", "RollingRiskControl", "knob_at", "theta_of"]

#: the knob's value from which the plan is the support box
THETA_BOX = 21.0
#: the most conservative value below the box (the ladder's top candidate)
_THETA_TOP = THETA_BOX - 1.0


def knob_at(theta: float, pv_errors_train: np.ndarray, beta: float,
            epsilon: float | None) -> tuple[Knob, Candidate]:
    """The candidate the online knob ``theta`` plans at, on a day's training errors.

    ``epsilon = None`` moves the radius at level ``1 - beta``; a number fixes the radius
    and moves the per-row level. ``theta >= THETA_BOX`` is the box.
    """
    if not math.isfinite(theta):
        raise ConfigError(f"the online knob theta = {theta!r} must be a finite number")
    knob, cands = knob_candidates(pv_errors_train, beta, epsilon)
    if theta >= THETA_BOX:
        return knob, cands[0]
    t = min(max(float(theta), 0.0), _THETA_TOP)
    level = round(1.0 - beta, 12)
    if knob is Knob.RADIUS:
        top = cands[1].epsilon  # the ladder's largest radius, 8 (1 - beta) spread
        return knob, Candidate(level, top * 2.0 ** ((t - _THETA_TOP) / 2.0))
    return knob, Candidate(level * 2.0 ** (-t / 2.0), float(epsilon or 0.0))


def theta_of(chosen: int) -> float:
    """The knob value of candidate ``chosen`` of the ladder (0: the box; 1: the top; the
    ladder's last, radius 0, at ``theta = 0`` as the least conservative)."""
    if chosen <= 0:
        return THETA_BOX
    return float(max(THETA_BOX - chosen, 0.0))


@dataclass(frozen=True)
class RollingRiskControl:
    """The online update of the knob and its two bounds (module docstring).

    Attributes
    ----------
    beta : float
        Target share of days that hold over a long stretch.
    step : float
        ``gamma``, in steps of the knob's ladder per unit of loss: a violated day raises
        ``theta`` by ``gamma beta``, a day that holds lowers it by ``gamma (1 - beta)``.
    theta_min : float
        Lower clip (0: the least conservative candidate).
    """

    beta: float
    step: float = 2.0
    theta_min: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 < self.beta < 1.0:
            raise ConfigError(f"beta = {self.beta!r} must be in (0, 1)")
        if not (math.isfinite(self.step) and self.step > 0):
            raise ConfigError(f"the rolling step gamma = {self.step!r} must be a number > 0 "
                              "(--step; 2 is the default)")
        if not (math.isfinite(self.theta_min) and 0.0 <= self.theta_min < THETA_BOX):
            raise ConfigError(f"theta_min = {self.theta_min!r} must be in [0, {THETA_BOX:g})")

    @property
    def alpha(self) -> float:
        return 1.0 - self.beta

    def update(self, theta: float, loss: float) -> float:
        """``theta_{d+1}`` from ``theta_d`` and the day's realised loss in ``[0, 1]``."""
        if not 0.0 <= loss <= 1.0:
            raise ValueError(f"a day's loss must be in [0, 1], got {loss!r}")
        return max(self.theta_min, float(theta) + self.step * (float(loss) - self.alpha))

    def realised_bound(self, days: int, theta_first: float, theta_last: float) -> float:
        """(1): the bound on the share of violated days over ``days`` days that the record
        itself proves, from the knob before the first day and after the last."""
        if days < 1:
            return float("nan")
        return self.alpha + (float(theta_last) - float(theta_first)) / (self.step * days)

    def bound(self, days: int, theta_first: float) -> float:
        """(2): the bound fixed in advance, valid if every day planned at the box holds."""
        if days < 1:
            return float("nan")
        top = max(float(theta_first), THETA_BOX + self.step * self.beta)
        return self.alpha + (top - float(theta_first)) / (self.step * days)
