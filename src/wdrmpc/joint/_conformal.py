"""Calibrating the joint target on the closed loop itself, one scalar knob at a time.

The union bound (:mod:`wdrmpc.joint._union`) spends ``1 - beta`` over a thousand rows and
ends at the support box. Here every uncertain row keeps the per-row level ``1 - beta``
(the paper's plan) and one scalar knob moves the plan from that per-row plan towards the
box: the Wasserstein radius (``risk.epsilon = "auto"``) or, with a fixed radius, the
per-row level. The knob is chosen from the *closed loop's own outcome* on training days
it was not planned on (FORMULATION 8b), so the receding horizon's many rows and periods
need no union bound.

Losses. A calibration day ``d`` is paired with its own block of held-out disturbance
sequences; its loss ``L_d(theta)`` in ``[0, 1]`` is the share of those pairs on which the
closed loop planned at knob value ``theta`` violates any limit of the run. The candidates
are ordered from the box (index 0) to the per-row plan; the box is scored like every
other candidate (its tube may sit at a CVaR level, the tube floor, and its plan may need
the soft problem, so its loss need not be 0).

* ``guarantee = "marginal"``: split conformal risk control (Angelopoulos, Bates, Fisch,
  Lei, Schuster, "Conformal Risk Control", ICLR 2024, Theorem 1). The training days and
  sequences are split once (seeded): ``risk.calibration_share`` of the days calibrate,
  the others *fit*. Every candidate is planned on the fit days and fit sequences only
  (a :class:`~wdrmpc.joint.JointPlanner` built on them: its gain, tube floor and row
  screening read nothing else), and that fit plan is the one deployed. The scan starts
  at the most conservative candidate whose fit plan needs no soft problem (found from
  the fit plans alone, so it is fixed given the fit set) and takes the envelope
  ``Lt_d(j) = max_{start <= k <= j} L_d(k)``: monotone in the knob, as the theorem needs,
  and ``>= L_d(j)``, so a bound on it bounds the real loss. Given the fit set, the
  calibration days and a test day are exchangeable and the envelope is a fixed function
  of each, so the least conservative candidate with
  ``n/(n+1) mean_d Lt_d + 1/(n+1) <= 1 - beta`` has ``E L_test <= 1 - beta``, marginally
  over the calibration and test days, conditional on the fit days. The theorem covers a
  run that certifies a candidate; when none passes (or fewer than
  ``min_marginal_days(beta)`` days calibrate, ``(n + 1)(1 - beta) < 1``) the run makes no
  promise and says so with the numbers.
* ``guarantee = "confident"``: Learn then Test (Angelopoulos, Bates, Candes, Jordan, Lei
  2021, Theorem 1) with the Hoeffding-Bentkus p-value (Bates et al. 2021) on the same
  split: candidates tested in the fixed order from the start,
  ``H0: E L(theta) > 1 - beta`` at level ``1 - confidence``, the last rejected one
  deployed as planned on the fit days. It holds with probability ``>= beta`` for at
  least ``confidence`` of the draws of the calibration days. Nothing is rejected unless
  ``beta^n <= 1 - confidence`` (45 calibration days at beta 0.95, confidence 0.9).
* ``guarantee = "cross-validated"``: the K-fold calibration (``risk.folds``): every
  training day calibrates once, scored on the plan made on the other folds, with the
  marginal rule on the envelope, and the plan refitted on *all* days is deployed. That
  plan is not the one scored, so no finite-sample guarantee covers it (the K-fold form
  of the jackknife; Barber, Candes, Ramdas, Tibshirani 2021 show none exists in the worst
  case): a cross-validated estimate, valid when the plan is stable across folds. Each
  run records the folds' spread and their gap to the deployed plan
  (:class:`~wdrmpc.joint.FoldStability`).

The held-out *test* days of the scenario are never read. Every candidate is a warm update
of the planner's one persistent LP.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from wdrmpc.config import Guarantee
from wdrmpc.dro import RiskAllocation
from wdrmpc.errors import ConfigError, HardInfeasibleError, TubeError
from wdrmpc.joint._causes import FailureCauses, add_no_plan, tally_failures
from wdrmpc.joint._knob import Candidate, Knob, KnobCalibration, plan_point
from wdrmpc.joint._statistics import (
    check_guarantee,
    crc_allowed_loss,
    scan,
)
from wdrmpc.joint._uncertified import crc_premise, explain_uncertified, short_reason

if TYPE_CHECKING:
    from wdrmpc.data import ScenarioData
    from wdrmpc.joint._planner import JointPlanner, PlannerInputs
    from wdrmpc.simulation import ClosedLoop

__all__ = [
    "GUARANTEES",
    "calibrate_knob",
    "fold_data",
    "fold_splits",
    "knob_candidates",
    "per_row_allocation",
    "split_days",
]

GUARANTEES = tuple(g.value for g in Guarantee)

#: radii of the knob, relative to ``level * spread`` (``spread``: the mean l1 distance of
#: the training errors to their mean): the largest plans at the box on both paper cases
_RADIUS_TOP = 8.0
#: steps of ``1 / sqrt(2)`` below the top (down to ``2^-10`` of it), then radius 0
_RADIUS_STEPS = 20
_RATIO = 2.0**-0.5


# --------------------------------------------------------------------------- the knob
def per_row_allocation(planner: JointPlanner, level: float, epsilon: float = 0.0,
                       beta: float | None = None) -> RiskAllocation:
    """Every uncertain row of every slot at ``level`` (no union bound; 0: the box).

    With ``beta``, each tube side gets at least the level its step's tube needs to fit
    its battery (:meth:`~wdrmpc.joint.JointPlanner.tube_floor`, at most ``1 - beta``; a
    TubeError naming the station when even that does not fit): the box's tube is then
    the widest that fits, not the error's whole support.
    """
    zero = planner.robust()
    fill = {n: np.full_like(getattr(zero, n), level) for n in ("v_up", "v_lo", "g_up", "g_lo")}
    e = np.full_like(zero.e_up, level)
    if beta is not None and planner.n_st:
        e = np.maximum(e, planner.tube_floor(2.0 * (1.0 - beta), epsilon))
    e[0] = 0.0  # e(0) = 0 is known
    return dataclasses.replace(zero, **fill, e_up=e, e_lo=e.copy(),
                               label="box" if level == 0 else "per-row")


def error_spread(pv_errors_train: np.ndarray) -> float:
    """Mean l1 distance of the training errors to their mean, over the slots where they
    vary (MW): the scale of the radius."""
    x = np.asarray(pv_errors_train, dtype=float)
    dist = np.abs(x - x.mean(axis=0, keepdims=True)).sum(axis=2).mean(axis=0)
    varying = dist > 1e-9
    return float(dist[varying].mean()) if np.any(varying) else 0.0


def knob_candidates(pv_errors_train: np.ndarray, beta: float,
                    epsilon: float | None) -> tuple[Knob, tuple[Candidate, ...]]:
    """The knob and its candidates, from the box to the least conservative.

    ``epsilon = None`` (``"auto"``): the radius at level ``1 - beta``, from
    ``8 (1 - beta) spread`` down in steps of ``1/sqrt(2)`` to ``2^-10`` of that, then 0. A
    fixed radius: the per-row level from ``2^-10 (1 - beta)`` up to ``1 - beta`` in steps
    of ``sqrt(2)``, after the box.
    """
    level = round(1.0 - beta, 12)
    box = Candidate(0.0, 0.0 if epsilon is None else float(epsilon))
    if epsilon is None:
        top = _RADIUS_TOP * level * max(error_spread(pv_errors_train), 1e-6)
        radii = [top * _RATIO**k for k in range(_RADIUS_STEPS + 1)] + [0.0]
        return Knob.RADIUS, (box, *(Candidate(level, r) for r in radii))
    levels = [level * _RATIO**k for k in range(_RADIUS_STEPS, -1, -1)]
    return Knob.LEVEL, (box, *(Candidate(d, float(epsilon)) for d in levels))


def fold_data(data: ScenarioData, train_days: np.ndarray, held_days: np.ndarray,
              train_w: np.ndarray) -> Any:
    """The scenario data of one fold: forecast, errors and support from its training days."""
    actual = np.asarray(data.pv_forecast_mw)[None] + np.asarray(data.pv_errors_train)
    fc = actual[train_days].mean(axis=0)
    rating = np.asarray(data.pv_rating_mw, dtype=float)[None, :]
    return dataclasses.replace(
        data, pv_forecast_mw=fc, pv_errors_train=actual[train_days] - fc[None],
        pv_errors_test=actual[held_days] - fc[None], pv_error_support=(-fc, rating - fc),
        disturbances_train=np.asarray(data.disturbances_train)[train_w],
    )


def _day_losses(loop: ClosedLoop, xi_days: np.ndarray, w: np.ndarray,
                blocks: list[np.ndarray], tally: dict[str, int] | None = None) -> np.ndarray:
    """Per day ``d``, the share of its block of sequences on which the run fails;
    ``tally`` (if given) gets the failing pairs per family (:mod:`wdrmpc.joint._causes`)."""
    day_of = np.concatenate([np.full(b.size, d) for d, b in enumerate(blocks)])
    bad = tally_failures(loop, w[np.concatenate(blocks)], xi_days, day_of, tally)
    return np.array([bad[day_of == d].mean() for d in range(len(blocks))])


@dataclass
class _Split:
    """One fold: the days and sequences it plans on and those it is scored on."""

    data: ScenarioData
    held_xi: np.ndarray
    held_w: np.ndarray
    blocks: list[np.ndarray]


def _check_folds(parts: list[np.ndarray], seq_parts: list[np.ndarray], *, n_seq: int,
                 n_days: int) -> None:
    """Every held-out day of a fold is scored on held-out disturbance sequences of its own:
    a fold with fewer sequences than days would leave days with none (their loss
    undefined). Raises :class:`~wdrmpc.errors.ConfigError` with the fix."""
    for held_d, held_s in zip(parts, seq_parts, strict=True):
        if held_s.size >= held_d.size:
            continue
        raise ConfigError(
            f"each of the {len(parts)} folds holds out about {held_d.size} training days, and "
            f"scores each on held-out EV disturbance sequences of its own, but there are "
            f"{held_s.size} for them: set risk.dynamic_samples >= {n_days} (now {n_seq}), or "
            "use fewer training days (risk.static_samples; in a backtest, --window)")


def fold_splits(data: ScenarioData, parts: list[np.ndarray], seq_parts: list[np.ndarray],
                max_w: int) -> list[_Split]:
    """Per fold (held-out days ``parts[f]``, held-out sequences ``seq_parts[f]``): the data
    planned on the other days and sequences, the held-out days' errors against its
    forecast, at most ``max(max_w, days)`` held-out sequences, split into one block per
    day (never empty: a fold has at least as many held-out sequences as days)."""
    n_days = int(np.asarray(data.pv_errors_train).shape[0])
    n_seq = int(np.asarray(data.disturbances_train).shape[0])
    out = []
    for held_d, held_s in zip(parts, seq_parts, strict=True):
        if held_s.size < held_d.size:
            raise ValueError(f"a fold holds out {held_d.size} days but only {held_s.size} "
                             "sequences: some day would have no block")
        tr_d = np.setdiff1d(np.arange(n_days), held_d)
        tr_w = np.setdiff1d(np.arange(n_seq), held_s)
        fd = fold_data(data, tr_d, held_d, tr_w)
        w = np.asarray(data.disturbances_train)[held_s[:max(max_w, held_d.size)]]
        idx = np.arange(w.shape[0])
        out.append(_Split(fd, np.asarray(fd.pv_errors_test), w,
                          list(np.array_split(idx, held_d.size))))
    return out


def split_days(n_days: int, n_seq: int, share: float, perm_d: np.ndarray,
               perm_s: np.ndarray, guarantee: Guarantee) -> tuple[np.ndarray, np.ndarray]:
    """The calibration days and calibration sequences of the marginal and confident split:
    ``round(share * n_days)`` days (at least 1, at most ``n_days - 1``), and
    ``max(n_seq // 5, days)`` sequences so that every calibration day has one of its
    own, leaving at least a fifth of them to plan the tube; a ConfigError with the
    number needed otherwise."""
    if n_days < 2:
        raise ConfigError(f"the {guarantee.value} guarantee splits the training days into fit "
                          f"and calibration days and needs at least 2, got {n_days}: raise "
                          "risk.static_samples")
    n_cal = min(max(int(round(share * n_days)), 1), n_days - 1)
    n_hold = max(n_seq // 5, n_cal)
    if n_hold > n_seq - n_seq // 5:
        need = n_cal
        while need - need // 5 < n_cal:
            need += 1
        raise ConfigError(
            f"the {guarantee.value} guarantee calibrates on {n_cal} training days "
            f"(risk.calibration_share = {share:g} of {n_days}) and scores each on held-out EV "
            f"disturbance sequences of its own, leaving at least a fifth of the {n_seq} "
            f"sequences to plan the tube: set risk.dynamic_samples >= {need} (now {n_seq}), "
            "or lower risk.calibration_share or risk.static_samples (in a backtest, --window)")
    return perm_d[n_days - n_cal:], perm_s[n_seq - n_hold:]


def _losses_at(planner: JointPlanner, cand: Candidate, splits: list[_Split], beta: float,
               plans: list[tuple[float, np.ndarray] | None] | None = None,
               tally: dict[str, int] | None = None) -> tuple[np.ndarray, int]:
    """Per calibration day (folds concatenated), the loss of the plan at ``cand``, and
    whether a fold plan needed the soft problem (0 or 1); ``plans`` (if given) gets each
    fold plan's planned cost and first-period setpoints (None: no plan), ``tally`` the
    failing pairs per family.

    A plan that needs slack in some period breaks a limit nominally, so its candidate
    fails every day: the fold plans stop at the first such period, without solving the
    soft problem, and the remaining folds are not planned."""
    n_days = sum(len(sp.blocks) for sp in splits)
    out = []
    try:
        alloc = per_row_allocation(planner, cand.level, cand.epsilon, beta)
    except TubeError:  # the tube does not fit its battery at this radius: no plan
        return np.ones(n_days), 0
    for sp in splits:
        try:
            loop = planner.run(alloc, cand.epsilon, sp.data, fallback=False)
        except HardInfeasibleError:  # too conservative for the grid's limits
            return np.ones(n_days), 1
        except TubeError:  # the fold's tube does not fit its battery: every pair fails
            out.append(np.ones(len(sp.blocks)))
            add_no_plan(tally, sum(b.size for b in sp.blocks))
            if plans is not None:
                plans.append(None)
            continue
        out.append(_day_losses(loop, sp.held_xi, sp.held_w, sp.blocks, tally))
        if plans is not None:
            plans.append(plan_point(loop))
    return np.concatenate(out), 0


def _box_tube_level(planner: JointPlanner, cand: Candidate, beta: float) -> float:
    """The largest level the box's SoC tube sits at over the applied steps (0: the tube
    is the disturbance's whole support; NaN: the tube does not fit at all)."""
    try:
        alloc = per_row_allocation(planner, 0.0, cand.epsilon, beta)
    except TubeError:
        return float("nan")
    tl = planner.config.time.periods
    return float(max(np.max(alloc.e_up[1 : tl + 1], initial=0.0),
                     np.max(alloc.e_lo[1 : tl + 1], initial=0.0)))


@dataclass
class _Setup:
    """How the training days are used: the folds (cross-validated) or the one split, the
    planner that plans the candidates and the data the deployed plan is planned on."""

    folds: int
    n_cal: int
    n_fit: int
    share: float | None
    splits: list[_Split]
    fitted: JointPlanner
    plan_data: Any


def _setup(planner: JointPlanner | PlannerInputs, guarantee: Guarantee, *, folds: int,
           calibration_share: float, seed: int, max_w_per_fold: int) -> _Setup:
    """The folds or the split of the training days and sequences (seeded), and the planner
    that plans the candidates: the given one for the cross-validated run, one built on the
    fit days and sequences only for the split guarantees."""
    from wdrmpc.joint._planner import JointPlanner

    data = planner.data
    n_days = int(np.asarray(data.pv_errors_train).shape[0])
    n_seq = int(np.asarray(data.disturbances_train).shape[0])
    gen = np.random.default_rng(seed)
    perm_d, perm_s = gen.permutation(n_days), gen.permutation(n_seq)
    if guarantee is Guarantee.CROSS_VALIDATED:
        k = int(min(folds, n_days))
        if k < 2:
            raise ConfigError(f"the cross-validated calibration needs at least 2 training "
                              f"days, got {n_days}: raise risk.static_samples")
        parts, seq_parts = np.array_split(perm_d, k), np.array_split(perm_s, k)
        _check_folds(parts, seq_parts, n_seq=n_seq, n_days=n_days)
        fitted = planner if isinstance(planner, JointPlanner) else planner.build()
        return _Setup(k, n_days, n_days - n_days // k, None,
                      fold_splits(data, parts, seq_parts, max_w_per_fold), fitted, data)
    share = float(calibration_share)
    cal_d, cal_s = split_days(n_days, n_seq, share, perm_d, perm_s, guarantee)
    splits = fold_splits(data, [cal_d], [cal_s], max_w_per_fold)
    fit = splits[0].data  # the plan reads the fit days and sequences only
    fitted = JointPlanner(planner.config, planner.network, fit)
    # deployed as certified: the test days' errors taken against the fit forecast
    actual = np.asarray(data.pv_forecast_mw)[None] + np.asarray(data.pv_errors_test)
    plan_data = dataclasses.replace(
        fit, pv_errors_test=actual - np.asarray(fit.pv_forecast_mw)[None])
    return _Setup(1, cal_d.size, n_days - cal_d.size, share, splits, fitted, plan_data)


def _per_fold(day: np.ndarray, plans: list[tuple[float, np.ndarray] | None],
              splits: list[_Split], k: int
              ) -> tuple[tuple[float, tuple[float, np.ndarray] | None], ...]:
    """Per fold, its mean held-out loss at the chosen candidate and its plan (the
    cross-validated run's stability record; empty unless every fold planned)."""
    if len(plans) != k:
        return ()
    ends = np.cumsum([len(sp.blocks) for sp in splits])[:-1]
    return tuple((float(d.mean()), p) for d, p in zip(np.split(day, ends), plans, strict=True))


def calibrate_knob(
    planner: JointPlanner | PlannerInputs,
    *,
    beta: float,
    guarantee: Guarantee = Guarantee.MARGINAL,
    confidence: float = 0.9,
    epsilon: float | None = None,
    folds: int = 5,
    calibration_share: float = 2 / 3,
    seed: int = 0,
    max_w_per_fold: int = 100,
    progress: Callable[[int, int], None] | None = None,
) -> KnobCalibration:
    """Choose the joint target's knob from the training days (see the module docstring).

    ``planner`` is a :class:`~wdrmpc.joint.JointPlanner` on the scenario's training data,
    or the :class:`~wdrmpc.joint.PlannerInputs` of one (built only where it is used: the
    cross-validated calibration plans on it; the marginal and confident guarantees build
    their own on the fit days and sequences, ``calibration_share`` of the days
    calibrating, and return it as ``KnobCalibration.planner``: the deployed plan is its
    plan). ``epsilon = None``
    calibrates the radius, a number fixes it and calibrates the per-row level.
    ``progress(j, n)`` is called after candidate ``j`` of ``n`` has been scored.
    """

    check_guarantee(guarantee)
    if guarantee is Guarantee.ROLLING:
        raise ValueError("the rolling guarantee moves its knob online (RollingRiskControl); "
                         "calibrate_knob makes the marginal, confident or cross-validated one")
    cv = guarantee is Guarantee.CROSS_VALIDATED
    data = planner.data
    n_days = int(np.asarray(data.pv_errors_train).shape[0])
    alpha = 1.0 - beta
    setup = _setup(planner, guarantee, folds=folds, calibration_share=calibration_share,
                   seed=seed, max_w_per_fold=max_w_per_fold)
    k, n_cal, n_fit, share = setup.folds, setup.n_cal, setup.n_fit, setup.share
    splits, fitted, plan_data = setup.splits, setup.fitted, setup.plan_data
    allowed = alpha if guarantee is Guarantee.CONFIDENT else crc_allowed_loss(n_cal, beta)
    # the candidates are fixed before any calibration day is scored, from the fit days
    # alone (the cross-validated run: from all of them)
    knob, cands = knob_candidates(splits[0].data.pv_errors_train if not cv
                                  else data.pv_errors_train, beta, epsilon)
    fold_plans: dict[int, list[tuple[float, np.ndarray] | None]] = {}

    scored: dict[int, tuple[np.ndarray, int]] = {}
    tallies: dict[int, dict[str, int]] = {}

    def losses_at(j: int) -> tuple[np.ndarray, int]:
        fold_plans[j] = []
        tallies[j] = {}
        scored[j] = _losses_at(fitted, cands[j], splits, beta, fold_plans[j], tallies[j])
        if progress is not None:
            progress(j, len(cands) - 1)
        return scored[j]

    short = short_reason(guarantee, n_days=n_days, n_cal=n_cal, share=share or 0.0,
                          beta=beta, confidence=confidence,
                          n_test=int(np.asarray(data.pv_errors_test).shape[0]))
    if short is None:
        res = scan(losses_at, len(cands), guarantee=guarantee, allowed=allowed, alpha=alpha,
                   delta=1.0 - confidence)
        chosen, certified, start = res.chosen, res.certified, res.start
        losses, pvals, day_losses = list(res.losses), list(res.p_values), res.day_losses
    else:  # nothing can pass: the box is scored all the same, to say what it is
        box_day, box_soft = losses_at(0)
        chosen, certified, start = 0, False, (None if box_soft else 0)
        losses = [float(box_day.mean())] + [float("nan")] * (len(cands) - 1)
        pvals = [float("nan")] * len(cands)
        day_losses = {0: box_day}
    # the box's tube level: for the marginal premise and for the words of a run that
    # certifies nothing (a certified confident or cross-validated run needs none)
    box_level = (_box_tube_level(fitted, cands[0], beta)
                 if guarantee is Guarantee.MARGINAL or not certified else math.nan)
    if certified and guarantee is Guarantee.MARGINAL:
        short = crc_premise(start, day_losses.get(0), box_level, alpha)
        certified = short is None
    reason, warning = None, None
    causes: FailureCauses | None = None
    if not certified:
        chosen, losses, reason, warning, causes = explain_uncertified(
            guarantee, chosen=chosen, start=start, losses=losses, pvals=pvals,
            day_losses=day_losses, scored=scored, tallies=tallies, losses_at=losses_at,
            cands=cands, knob=knob, box_level=box_level,
            n_cal=n_cal, allowed=allowed,
            confidence=confidence, short=short)
    seq_per_day = int(np.median([b.size for sp in splits for b in sp.blocks]))
    per_fold = (_per_fold(day_losses[chosen], fold_plans.get(chosen, []), splits, k)
                if cv and chosen in day_losses else ())
    return KnobCalibration(
        guarantee=guarantee, knob=knob, beta=beta,
        confidence=float(confidence) if guarantee is Guarantee.CONFIDENT else None,
        candidates=cands, losses=tuple(losses), p_values=tuple(pvals), chosen=chosen,
        allowed_loss=allowed, calibration_days=n_cal, fit_days=n_fit,
        sequences_per_day=seq_per_day, folds=k, box_reason=reason, warning=warning,
        certified=certified, calibration_share=share, plan_data=plan_data, planner=fitted,
        fold_plans=per_fold, causes=causes)
