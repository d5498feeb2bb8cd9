"""The records of the joint target's knob calibration: the candidates, the choice, its promise.

:class:`KnobCalibration` is what :func:`~wdrmpc.joint.calibrate_knob` returns;
:class:`KnobCalibrationSummary` and :class:`FoldStability` are what the run summary holds
(docs/summary-schema.md, ``risk.calibration``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from wdrmpc._io import KeyedRecord
from wdrmpc.config import Guarantee
from wdrmpc.joint._causes import FailureCauses

__all__ = ["Candidate", "FoldStability", "Knob", "KnobCalibration", "KnobCalibrationSummary",
           "fold_stability", "promise_words"]

#: what a cross-validated run promises, word for word wherever it is printed
CROSS_VALIDATED_WORDS = ("a cross-validated estimate of the plan's reliability; no "
                         "finite-sample guarantee; valid when the plan is stable across folds")


class Knob(Enum):
    """The scalar the calibration moves: the radius (``risk.epsilon = "auto"``) or, at a
    fixed radius, the per-row level."""

    RADIUS = "radius"
    LEVEL = "level"


@dataclass(frozen=True)
class Candidate:
    """One knob value: every uncertain row at ``level`` (0: the box) and radius ``epsilon``."""

    level: float
    epsilon: float

    @property
    def is_box(self) -> bool:
        return self.level == 0.0


@dataclass(frozen=True, kw_only=True)
class FoldStability(KeyedRecord):
    """A cross-validated run's stability diagnostic at the chosen knob (no guarantee rests
    on it: it shows whether the folds agree, which the estimate needs).

    ``fold_losses``: each fold plan's mean held-out loss (its days' share of failing
    pairs); ``fold_costs``: each fold plan's planned cost over the run ($, applied first
    steps at the fold's forecast); ``deployed_cost``: the same for the plan refitted on
    all days; ``cost_gap``: the largest ``|fold cost - deployed cost| / deployed cost``;
    ``dispatch_gap_mw``: the largest difference between a fold plan's and the deployed
    plan's first-period DG and battery setpoints (MW). Null where a fold plan did not
    exist (its tube did not fit, or it needed the soft problem)."""

    fold_losses: tuple[float, ...]
    fold_loss_min: float
    fold_loss_max: float
    fold_costs: tuple[float | None, ...]
    deployed_cost: float
    cost_gap: float | None
    dispatch_gap_mw: float | None


@dataclass(frozen=True, kw_only=True)
class KnobCalibrationSummary(KeyedRecord):
    """The conformal calibration as the run summary holds it (docs/summary-schema.md,
    ``risk.calibration``): every candidate from the box to the least conservative with
    its held-out loss or p-value (null where the scan did not reach it), the one chosen,
    the days it stands on, and the promise it makes in words."""

    guarantee: Guarantee
    knob: str
    beta: float
    confidence: float | None
    candidates: tuple[Candidate, ...]
    losses: tuple[float | None, ...]
    p_values: tuple[float | None, ...]
    chosen: int
    level_used: float
    epsilon_used: float
    box: bool
    box_reason: str | None
    #: written as null when none; a file from before it has no such key
    warning: str | None = field(default=None, metadata={"null": True})
    allowed_loss: float
    calibration_days: int
    fit_days: int
    sequences_per_day: int
    folds: int
    #: whether the chosen candidate passed its guarantee's test and is certified by it;
    #: null for cross-validated (its test certifies nothing); absent in older files
    certified: bool | None = field(default=None, metadata={"null": True})
    #: the promise the run made, in words (absent in older files)
    promise: str | None = None
    #: marginal and confident: the share of training days that calibrate
    calibration_share: float | None = None
    #: cross-validated: the folds' agreement at the chosen knob
    stability: FoldStability | None = None
    #: when nothing was certified: the calibration-day failures by family of the deployed
    #: and the most conservative feasible candidate, and the dominant cause
    causes: FailureCauses | None = None


def promise_words(guarantee: Guarantee, *, certified: bool, beta: float,
                  confidence: float | None, n_fit: int, n_cal: int) -> str:
    """The promise a calibration made, in words a user cannot misread."""
    if guarantee is Guarantee.CROSS_VALIDATED:
        return CROSS_VALIDATED_WORDS
    if not certified:
        return ("no guarantee: no candidate passed the test on the calibration days (see "
                "the warning)")
    if guarantee is Guarantee.CONFIDENT:
        return (f"Learn then Test (Angelopoulos et al. 2021, Theorem 1; Hoeffding-Bentkus "
                f"p-value): the plan fitted on {n_fit} training days holds with probability "
                f">= {beta:g} on at least {confidence:.0%} of the draws of the {n_cal} "
                "calibration days (a theorem; days exchangeable)")
    return (f"split conformal risk control (Angelopoulos et al. 2024, Theorem 1): the plan "
            f"fitted on {n_fit} training days holds with probability >= {beta:g} on average "
            f"over the draw of the {n_cal} calibration days and the test day (a theorem; "
            "days exchangeable)")


@dataclass(frozen=True)
class KnobCalibration:
    """The knob chosen for the joint target, with every candidate tried.

    ``candidates`` run from the box (index 0) to the least conservative; ``losses`` and
    ``p_values`` are NaN for the candidates the scan did not reach. ``certified``: the
    chosen candidate passed its guarantee's test (otherwise the run makes no promise and
    ``box_reason`` or ``warning`` says why).
    """

    guarantee: Guarantee
    knob: Knob
    beta: float
    confidence: float | None
    candidates: tuple[Candidate, ...]
    losses: tuple[float, ...]
    p_values: tuple[float, ...]
    chosen: int
    allowed_loss: float
    calibration_days: int
    fit_days: int
    sequences_per_day: int
    folds: int
    box_reason: str | None = None
    #: why the chosen plan does not meet the test (the grid blocks every plan that would)
    warning: str | None = None
    certified: bool = False
    calibration_share: float | None = None
    #: the scenario data the deployed plan is planned and evaluated on: for marginal and
    #: confident the fit days' (forecast = their mean, the test days' errors taken against
    #: it); for cross-validated the scenario's own
    plan_data: Any = field(default=None, repr=False, compare=False)
    #: the planner that plans the deployed plan (built on ``plan_data``'s training part)
    planner: Any = field(default=None, repr=False, compare=False)
    #: cross-validated: per fold, its held-out loss at the chosen candidate and the fold
    #: plan's (planned cost, first-period setpoints), None where the plan did not exist
    fold_plans: tuple[tuple[float, tuple[float, np.ndarray] | None], ...] = field(
        default=(), repr=False, compare=False)
    #: when nothing was certified: why, by family (None: certified, or no feasible plan)
    causes: FailureCauses | None = None

    @property
    def candidate(self) -> Candidate:
        return self.candidates[self.chosen]

    @property
    def estimate(self) -> float:
        """Training-only estimate of the joint reliability at the chosen candidate."""
        loss = self.losses[self.chosen]
        return float("nan") if math.isnan(loss) else 1.0 - loss

    @property
    def promise(self) -> str:
        return promise_words(self.guarantee, certified=self.certified, beta=self.beta,
                             confidence=self.confidence, n_fit=self.fit_days,
                             n_cal=self.calibration_days)

    def summary(self, stability: FoldStability | None = None) -> KnobCalibrationSummary:
        """The run summary's record of this calibration (``risk.calibration``): NaN (a
        candidate the scan did not reach) is null there."""
        def num(x: float) -> float | None:
            return None if math.isnan(x) else float(x)

        return KnobCalibrationSummary(
            guarantee=self.guarantee, knob=self.knob.value, beta=self.beta,
            confidence=self.confidence, candidates=self.candidates,
            losses=tuple(num(x) for x in self.losses),
            p_values=tuple(num(x) for x in self.p_values), chosen=self.chosen,
            level_used=self.candidate.level, epsilon_used=self.candidate.epsilon,
            box=self.candidate.is_box, box_reason=self.box_reason, warning=self.warning,
            allowed_loss=self.allowed_loss, calibration_days=self.calibration_days,
            fit_days=self.fit_days, sequences_per_day=self.sequences_per_day,
            folds=self.folds,
            certified=None if self.guarantee is Guarantee.CROSS_VALIDATED else self.certified,
            promise=self.promise,
            calibration_share=self.calibration_share, stability=stability,
            causes=self.causes)


def plan_point(loop: Any) -> tuple[float, np.ndarray]:
    """A closed loop's planned cost ($) and first-period DG and battery setpoints (MW)."""
    first = np.concatenate([np.ravel(np.asarray(loop.pg)[0]), np.ravel(np.asarray(loop.pb)[0])])
    return float(loop.applied_cost()["total"]), first


def fold_stability(cal: KnobCalibration, deployed: Any) -> FoldStability | None:
    """The cross-validated run's stability diagnostic: the fold plans at the chosen knob
    against the ``deployed`` closed loop (None for another guarantee)."""
    if cal.guarantee is not Guarantee.CROSS_VALIDATED or not cal.fold_plans:
        return None
    cost, first = plan_point(deployed)
    losses = tuple(float(x) for x, _ in cal.fold_plans)
    costs = tuple(None if p is None else p[0] for _, p in cal.fold_plans)
    have = [p for _, p in cal.fold_plans if p is not None and p[1].shape == first.shape]
    full = len(have) == len(cal.fold_plans)
    return FoldStability(
        fold_losses=losses, fold_loss_min=min(losses), fold_loss_max=max(losses),
        fold_costs=costs, deployed_cost=cost,
        cost_gap=(max(abs(c - cost) for c, _ in have) / max(abs(cost), 1e-9)
                  if full else None),
        dispatch_gap_mw=(max(float(np.max(np.abs(f - first), initial=0.0)) for _, f in have)
                         if full else None))
