"""Choosing the Wasserstein radius for the joint target from the training days alone.

``risk.epsilon = "auto"`` (Mohajerin Esfahani & Kuhn 2018, Sec. 7.2, "reliability-driven"
choice, here of the *plan's* joint reliability): the training PV days and the training
disturbance sequences are split into ``k`` folds; for each candidate radius and fold the
joint planner plans on the other folds (forecast = their mean, support from it) and the
plan is tested on every pair (held-out day, held-out disturbance sequence) of the fold.
The estimate is the pooled share of held-out pairs with no violation in any family; the
chosen radius is the smallest candidate whose estimate reaches ``beta``. The held-out
*test* days of the scenario are never read.

Candidates are ``floor * 2^k``. The floor is the a-priori concentration rate of
Mohajerin Esfahani & Kuhn (2018, Thm. 3.4) for a one-dimensional loss, the form every DR
row has (the DG rows see the total error, a voltage row ``c^T xi``):
``eps_min = spread * sqrt(log(1 / (1 - beta)) / N)``, with ``spread`` the mean l1
distance of the training errors to their mean over the slots where they vary (the
theorem's constants are not computable; the spread sets the scale, as in
:func:`wdrmpc.dro.select_radius` with ``method=RadiusRule.CONCENTRATION``). It shrinks like
``N^(-1/2)`` as the history grows. A radius below it certifies the empirical tail of a
few dozen days, which a held-out estimate on the same few days cannot check: on seed 0
of the 38-bus case the 30 training noons miss the 10 driest of the 62 held-out noons,
every fold's estimate reads 1.000, and a radius of ``spread / N`` delivered 0.87 out of
sample on a one-PV feeder.

The allocation used inside the folds is the one iterative risk allocation found on the
whole training set at the floor (the rows that bind do not change with the radius);
the final plan is allocated afresh at the chosen radius.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from wdrmpc._io import KeyedRecord
from wdrmpc.errors import TubeError
from wdrmpc.evaluation import clean_pairs
from wdrmpc.joint._conformal import error_spread, fold_splits
from wdrmpc.mpc import PeriodStatus

if TYPE_CHECKING:
    from wdrmpc.joint._planner import JointPlanner

__all__ = ["RadiusCalibration", "RadiusCalibrationSummary", "calibrate_radius", "radius_floor"]


@dataclass(frozen=True)
class RadiusCalibration:
    """The chosen radius and the estimate of every candidate tried (ascending)."""

    epsilon: float
    floor: float
    candidates: tuple[float, ...]
    estimates: tuple[float, ...]
    folds: int
    heldout_pairs: int
    reached: bool
    #: the plan allocated on the whole training set at the floor (reused by the run when
    #: the floor is the chosen radius)
    pilot: Any = field(default=None, repr=False, compare=False)
    #: soft-fallback periods of the fold plans at the last radius (the scan stops there:
    #: the problem, not the radius, blocks the target)
    soft_periods: int = 0

    @property
    def estimate(self) -> float:
        """The training-only estimate of the joint reliability at the chosen radius."""
        return self.estimates[self.candidates.index(self.epsilon)]

    def summary(self) -> RadiusCalibrationSummary:
        """The run summary's record of this calibration (``risk.calibration``)."""
        return RadiusCalibrationSummary(
            floor=self.floor, candidates=tuple(self.candidates),
            estimates=tuple(self.estimates), folds=self.folds,
            heldout_pairs=self.heldout_pairs, reached=self.reached,
            soft_periods=self.soft_periods)


@dataclass(frozen=True)
class RadiusCalibrationSummary(KeyedRecord):
    """The union bound's radius calibration as the run summary holds it: the floor, every
    radius tried (MW, ascending) with its held-out estimate, the folds and held-out pairs,
    whether beta was reached and the soft periods of the last radius's fold plans."""

    floor: float
    candidates: tuple[float, ...]
    estimates: tuple[float, ...]
    folds: int
    heldout_pairs: int
    reached: bool
    soft_periods: int


def radius_floor(pv_errors_train: np.ndarray, beta: float = 0.95) -> float:
    """``spread * sqrt(log(1 / (1 - beta)) / N)``: see the module docstring (MW, l1)."""
    x = np.asarray(pv_errors_train, dtype=float)
    spread = error_spread(x)
    if spread <= 0:
        return 1e-6
    return spread * float(np.sqrt(np.log(1.0 / (1.0 - beta)) / x.shape[0]))


def calibrate_radius(
    planner: JointPlanner,
    *,
    beta: float,
    folds: int = 5,
    seed: int = 0,
    max_doublings: int = 14,
    max_w_per_fold: int = 100,
) -> RadiusCalibration:
    """The smallest radius ``floor * 2^k`` whose held-out joint estimate reaches ``beta``.

    ``planner`` is a :class:`~wdrmpc.joint.JointPlanner`; only its scenario's
    training sets are read. If no candidate reaches ``beta`` the last one is returned
    with ``reached = False``.
    """
    data = planner.data
    n_days = int(np.asarray(data.pv_errors_train).shape[0])
    n_seq = int(np.asarray(data.disturbances_train).shape[0])
    k = int(min(folds, n_days))
    if k < 2:
        raise ValueError(f"calibrating the radius needs at least 2 training days, got {n_days}")
    gen = np.random.default_rng(seed)
    day_parts = np.array_split(gen.permutation(n_days), k)
    seq_parts = np.array_split(gen.permutation(n_seq), k)
    floor = radius_floor(data.pv_errors_train, beta)
    splits = fold_splits(data, day_parts, seq_parts, max_w_per_fold)
    pilot_plan = planner.allocate(floor)
    pilot = pilot_plan.allocation
    cands: list[float] = []
    ests: list[float] = []
    pairs = 0
    chosen = floor
    reached = False
    blocked = 0
    for j in range(max_doublings + 1):
        eps = floor * 2.0**j
        ok_all = n_all = soft = 0
        for sp in splits:
            try:
                loop = planner.run(pilot, eps, sp.data)
            except TubeError:  # the fold's tube does not fit: no plan, every pair fails
                ok, n = 0, int(sp.held_xi.shape[0] * sp.held_w.shape[0])
                soft += 1
            else:
                ok, n = clean_pairs(loop, sp.held_xi, sp.held_w)
                soft += sum(p.status is PeriodStatus.SOFT for p in loop.periods)
            ok_all += ok
            n_all += n
        pairs = n_all
        cands.append(eps)
        ests.append(ok_all / n_all)
        chosen = eps
        if ok_all / n_all >= beta:
            reached = True
            break
        if soft:  # the plans already fall back to the soft problem: a larger radius only
            blocked = soft  # tightens the margins further; the problem blocks, not the data
            break
    return RadiusCalibration(epsilon=chosen, floor=floor, candidates=tuple(cands),
                             estimates=tuple(ests), folds=k, heldout_pairs=pairs,
                             reached=reached, pilot=pilot_plan, soft_periods=blocked)
