"""Calibrating the joint target on the closed loop itself, one scalar knob at a time.

The union bound (:mod:`wdrmpc.joint._union`) spends ``1 - beta`` over a thousand rows and
ends at the support box. Here every uncertain row keeps the per-row level ``1 - beta``
(the paper's plan) and one scalar knob moves the plan from that per-row plan towards the
box: the Wasserstein radius (``risk.epsilon = "auto"``) or, with a fixed radius, the
per-row level. The knob is chosen from the *closed loop's own outcome* on training days
it was not planned on (FORMULATION 8b), so the receding horizon's many rows and periods
need no union bound.

Losses. A calibration day ``d`` is paired with its own block of held-out disturbance
sequences; its loss ``L_d(theta)`` is the share of those pairs on which the closed loop
planned at knob value ``theta`` (on the other days) violates any limit of the run. The
knob's candidates are ordered from the box (loss 0: the support holds) down to the
per-row plan, and each loss is made non-increasing in conservativeness by a running
maximum from the box end.

* ``guarantee = "marginal"`` (conformal risk control, Angelopoulos et al. 2024):
  the least conservative candidate with ``n/(n+1) mean_d L_d + 1/(n+1) <= 1 - beta``
  holds with probability ``>= beta`` on average over the draw of the training days and
  the test day (days exchangeable). Cross-validated over ``folds`` folds, so all ``n = N``
  days are calibration days and the deployed plan is planned on all ``N``: the fold plans
  differ from it by a fifth of the days, which the exact split guarantee does not cover
  (a CV+ reading; the benchmark measures what it delivers). Reachable only when
  ``(n + 1)(1 - beta) >= 1``: 19 days at beta 0.95 (then with no failing day at all).
* ``guarantee = "confident"`` (Learn then Test, Angelopoulos et al. 2021, with the
  Hoeffding-Bentkus p-value of Bates et al. 2021): on a split (the plan is planned on the
  fit days and deployed as such, the other days calibrate; the candidates are scaled
  from the fit days), candidates are tested in order from the box,
  ``H0: E L(theta) > 1 - beta``, and the run uses the last rejected one. The run then
  holds with probability ``>= beta`` for at least ``confidence`` of training draws.
  With ``n`` calibration days nothing is rejected unless
  ``beta^n <= 1 - confidence`` (45 days at beta 0.95, confidence 0.9): with fewer days
  only the support certifies, and the run uses the box and says so.

The held-out *test* days of the scenario are never read. Every candidate is a warm update
of the planner's one persistent LP.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING, Any

import numpy as np

from wdrmpc._io import KeyedRecord
from wdrmpc.config import Guarantee
from wdrmpc.dro import RiskAllocation
from wdrmpc.errors import ConfigError, HardInfeasibleError, TubeError
from wdrmpc.evaluation import joint_failures

if TYPE_CHECKING:
    from wdrmpc.data import ScenarioData
    from wdrmpc.joint._planner import JointPlanner
    from wdrmpc.simulation import ClosedLoop

__all__ = [
    "GUARANTEES",
    "Candidate",
    "Knob",
    "KnobCalibration",
    "KnobCalibrationSummary",
    "calibrate_knob",
    "crc_allowed_loss",
    "fold_data",
    "first_feasible",
    "fold_splits",
    "hb_p_value",
    "knob_candidates",
    "min_confident_days",
    "min_marginal_days",
    "per_row_allocation",
    "scan",
]

GUARANTEES = tuple(g.value for g in Guarantee)


class Knob(Enum):
    """The scalar the calibration moves: the radius (``risk.epsilon = "auto"``) or, at a
    fixed radius, the per-row level."""

    RADIUS = "radius"
    LEVEL = "level"

#: radii of the knob, relative to ``level * spread`` (``spread``: the mean l1 distance of
#: the training errors to their mean): the largest plans at the box on both paper cases
_RADIUS_TOP = 8.0
#: steps of ``1 / sqrt(2)`` below the top (down to ``2^-10`` of it), then radius 0
_RADIUS_STEPS = 20
_RATIO = 2.0**-0.5


@dataclass(frozen=True)
class Candidate:
    """One knob value: every uncertain row at ``level`` (0: the box) and radius ``epsilon``."""

    level: float
    epsilon: float

    @property
    def is_box(self) -> bool:
        return self.level == 0.0


@dataclass(frozen=True)
class KnobCalibration:
    """The knob chosen for the joint target, with every candidate tried.

    ``candidates`` run from the box (index 0) to the least conservative; ``losses`` and
    ``p_values`` are NaN for the candidates the scan did not reach.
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
    #: the scenario data the deployed plan is planned and evaluated on: the scenario's own
    #: for marginal and for the box; for confident, the fit days' (forecast = their mean,
    #: the test days' errors taken against it)
    plan_data: Any = field(default=None, repr=False, compare=False)

    @property
    def candidate(self) -> Candidate:
        return self.candidates[self.chosen]

    @property
    def estimate(self) -> float:
        """Training-only estimate of the joint reliability at the chosen candidate."""
        loss = self.losses[self.chosen]
        return float("nan") if math.isnan(loss) else 1.0 - loss

    def summary(self) -> KnobCalibrationSummary:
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
            folds=self.folds)


@dataclass(frozen=True, kw_only=True)
class KnobCalibrationSummary(KeyedRecord):
    """The conformal calibration as the run summary holds it (docs/summary-schema.md,
    ``risk.calibration``): every candidate from the box to the least conservative with
    its held-out loss or p-value (null where the scan did not reach it), the one chosen,
    and the days it stands on."""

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


# --------------------------------------------------------------------------- statistics
def crc_allowed_loss(n: int, beta: float) -> float:
    """Largest mean calibration loss conformal risk control accepts with ``n`` days:
    ``((n + 1)(1 - beta) - 1) / n`` (negative: no candidate but the box)."""
    out = ((n + 1) * (1.0 - beta) - 1.0) / n
    return 0.0 if abs(out) < 1e-12 else out


def hb_p_value(mean_loss: float, n: int, alpha: float) -> float:
    """Hoeffding-Bentkus p-value of ``H0: E L > alpha`` from ``n`` losses in ``[0, 1]``."""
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
    """Training days below which conformal risk control accepts nothing but the box:
    the smallest ``n`` with ``(n + 1)(1 - beta) >= 1``."""
    return max(int(math.ceil(1.0 / (1.0 - beta) - 1.0 - 1e-9)), 1)


def min_confident_days(beta: float, confidence: float) -> int:
    """Calibration days below which no plan but the box can be certified:
    the smallest ``n`` with ``beta^n <= 1 - confidence``."""
    return int(math.ceil(math.log(1.0 - confidence) / math.log(beta) - 1e-12))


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
                blocks: list[np.ndarray]) -> np.ndarray:
    """Per day ``d``, the share of its block of sequences on which the run fails."""
    day_of = np.concatenate([np.full(b.size, d) for d, b in enumerate(blocks)])
    bad = joint_failures(loop, w[np.concatenate(blocks)], xi_days, day_of=day_of)
    return np.array([bad[day_of == d].mean() for d in range(len(blocks))])


@dataclass
class _Split:
    """One fold: the days and sequences it plans on and those it is scored on."""

    data: ScenarioData
    held_xi: np.ndarray
    held_w: np.ndarray
    blocks: list[np.ndarray]


def _check_sequences(parts: list[np.ndarray], seq_parts: list[np.ndarray], max_w: int, *,
                     marginal: bool, n_seq: int, n_days: int) -> None:
    """Every held-out day is scored on held-out disturbance sequences of its own: a fold
    (or the confident half) with fewer sequences than days would leave days with none
    (their loss undefined). Raises :class:`~wdrmpc.errors.ConfigError` with the fix."""
    for held_d, held_s in zip(parts, seq_parts, strict=True):
        have = min(held_s.size, max_w)
        if have >= held_d.size:
            continue
        where = (f"each of the {len(parts)} folds holds out about {held_d.size} training days"
                 if marginal else f"the confident guarantee calibrates on {held_d.size} "
                 "training days (half of them)")
        if held_s.size > max_w:  # the cap, not the samples: fewer days per fold
            fix = (f"use at most {max_w * len(parts)} training days (risk.static_samples, "
                   f"now {n_days}; in a backtest, --window)")
        elif marginal:
            fix = (f"set risk.dynamic_samples >= {n_days} (now {n_seq}), or use fewer "
                   "training days (risk.static_samples; in a backtest, --window)")
        else:  # the confident half holds out a fifth of the sequences
            fix = (f"set risk.dynamic_samples >= {5 * held_d.size} (now {n_seq}: a fifth is "
                   "held out for the calibration days), or use fewer training days "
                   "(risk.static_samples; in a backtest, --window)")
        raise ConfigError(
            f"{where}, and scores each on held-out EV disturbance sequences of its own, but "
            f"there are {have} for them: {fix}")


def fold_splits(data: ScenarioData, parts: list[np.ndarray], seq_parts: list[np.ndarray],
                max_w: int) -> list[_Split]:
    """Per fold (held-out days ``parts[f]``, held-out sequences ``seq_parts[f]``): the data
    planned on the other days and sequences, the held-out days' errors against its
    forecast, at most ``max_w`` held-out sequences, split into one block per day."""
    n_days = int(np.asarray(data.pv_errors_train).shape[0])
    n_seq = int(np.asarray(data.disturbances_train).shape[0])
    out = []
    for held_d, held_s in zip(parts, seq_parts, strict=True):
        tr_d = np.setdiff1d(np.arange(n_days), held_d)
        tr_w = np.setdiff1d(np.arange(n_seq), held_s)
        fd = fold_data(data, tr_d, held_d, tr_w)
        w = np.asarray(data.disturbances_train)[held_s[:max_w]]
        idx = np.arange(w.shape[0])
        out.append(_Split(fd, np.asarray(fd.pv_errors_test), w,
                          list(np.array_split(idx, held_d.size))))
    return out


def _losses_at(planner: JointPlanner, cand: Candidate, splits: list[_Split], beta: float
               ) -> tuple[np.ndarray, int]:
    """Per calibration day (folds concatenated), the loss of the plan at ``cand``, and
    whether a fold plan needed the soft problem (0 or 1).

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
            continue
        out.append(_day_losses(loop, sp.held_xi, sp.held_w, sp.blocks))
    return np.concatenate(out), 0


def first_feasible(soft_at: Callable[[int], bool], n_candidates: int) -> int | None:
    """The first candidate after the box whose plans need no soft problem, by bisection
    (None: none). Feasibility is monotone in the knob: a less conservative candidate has
    smaller margins in every row, so it is feasible wherever a more conservative one is.
    ``soft_at(1)`` is asked first: on most grids the search ends there."""
    if n_candidates < 2:
        return None
    if not soft_at(1):
        return 1
    lo, hi = 1, n_candidates - 1  # lo soft; hi feasible once checked
    if soft_at(hi):
        return None
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if soft_at(mid):
            lo = mid
        else:
            hi = mid
    return hi


def _check_guarantee(guarantee: Guarantee) -> Guarantee:
    """``guarantee`` if it is a :class:`~wdrmpc.config.Guarantee` member (a plain string
    such as ``"marginal"`` is refused: the choice travels as the enum)."""
    if not isinstance(guarantee, Guarantee):
        raise ValueError(f"guarantee = {guarantee!r} must be one of "
                         f"{', '.join(f'Guarantee.{g.name}' for g in Guarantee)}")
    return guarantee


def scan(
    losses_at: Callable[[int], tuple[np.ndarray, int]],
    n_candidates: int,
    *,
    guarantee: Guarantee,
    allowed: float,
    alpha: float,
    delta: float,
) -> tuple[int, list[float], list[float], int, int | None]:
    """Walk the candidates from the box (index 0, never evaluated) towards the least
    conservative and return ``(chosen, losses, p_values, soft, start)``.

    ``losses_at(j)`` gives the per-day losses at candidate ``j`` and the soft fold plans
    of its plans (0: none). The candidates whose plans fall back to the soft problem
    before the first one that does not (the grid's limits cannot carry so conservative
    a plan) are passed over: more conservatism does not buy reliability there, so the
    walk starts at the first feasible candidate, found by bisection
    (:func:`first_feasible`; the candidates it passes over without asking keep a NaN
    loss). Marginal: the losses are made non-increasing in conservativeness by a running
    maximum from there, and the walk goes on while their mean is at most ``allowed``.
    Confident: fixed-sequence testing, on while the Hoeffding-Bentkus p-value of
    ``H0: E L > alpha`` is at most ``delta``. The last accepted candidate is chosen;
    ``soft`` counts the soft answers of the candidates asked before the start (0: none)
    and ``start`` is the first feasible candidate (None: none was found).
    """
    _check_guarantee(guarantee)
    losses = [float("nan")] * n_candidates
    pvals = [float("nan")] * n_candidates
    asked: dict[int, tuple[np.ndarray, int]] = {}

    def ask(j: int) -> tuple[np.ndarray, int]:
        if j not in asked:
            asked[j] = losses_at(j)
        return asked[j]

    start = first_feasible(lambda j: bool(ask(j)[1]), n_candidates)
    soft = 0
    for j, (day, soft_j) in asked.items():
        if soft_j and (start is None or j < start):
            soft += soft_j
            losses[j] = float(day.mean())
    chosen = 0
    running: np.ndarray | None = None
    for j in range(n_candidates if start is None else start, n_candidates):
        day, soft_j = ask(j)
        running = day if running is None else np.maximum(running, day)
        if guarantee is Guarantee.MARGINAL:
            losses[j] = float(running.mean())
            ok = losses[j] <= allowed + 1e-12
        else:
            losses[j] = float(day.mean())
            pvals[j] = hb_p_value(losses[j], day.size, alpha)
            ok = pvals[j] <= delta
        if not ok:
            break
        chosen = j
    return chosen, losses, pvals, soft, start


def calibrate_knob(
    planner: JointPlanner,
    *,
    beta: float,
    guarantee: Guarantee = Guarantee.MARGINAL,
    confidence: float = 0.9,
    epsilon: float | None = None,
    folds: int = 5,
    seed: int = 0,
    max_w_per_fold: int = 100,
    progress: Callable[[int, int], None] | None = None,
) -> KnobCalibration:
    """Choose the joint target's knob from the training days (see the module docstring).

    ``planner`` is a :class:`~wdrmpc.joint.JointPlanner`; ``epsilon = None`` calibrates
    the radius, a number fixes it and calibrates the per-row level. ``progress(j, n)`` is
    called after candidate ``j`` of ``n`` has been scored (the scan may stop early).
    """
    marginal = _check_guarantee(guarantee) is Guarantee.MARGINAL
    data = planner.data
    n_days = int(np.asarray(data.pv_errors_train).shape[0])
    n_seq = int(np.asarray(data.disturbances_train).shape[0])
    gen = np.random.default_rng(seed)
    perm_d, perm_s = gen.permutation(n_days), gen.permutation(n_seq)
    alpha = 1.0 - beta
    if marginal:
        k = int(min(folds, n_days))
        if k < 2:
            raise ValueError(f"calibrating the joint target needs at least 2 training days, "
                             f"got {n_days}")
        parts, seq_parts = np.array_split(perm_d, k), np.array_split(perm_s, k)
        n_cal, n_fit, conf = n_days, n_days - n_days // k, None
        allowed = crc_allowed_loss(n_cal, beta)
        short = (None if allowed >= 0 else
                 f"conformal risk control needs (n + 1)(1 - beta) >= 1, i.e. at least "
                 f"{min_marginal_days(beta)} training days at beta = {beta:g}; the data have "
                 f"{n_days}")
    else:
        n_cal = n_days - n_days // 2
        n_fit = n_days - n_cal
        parts, seq_parts = [perm_d[n_fit:]], [perm_s[n_seq - max(n_seq // 5, 1):]]
        k, conf, allowed = 1, float(confidence), alpha
        need = min_confident_days(beta, confidence)
        short = (None if n_cal >= need else
                 f"a confident guarantee (beta = {beta:g} for {confidence:.0%} of training "
                 f"draws) needs at least {need} calibration days with no failure "
                 f"(beta^n <= 1 - confidence); {n_days} training days give {n_cal} (half "
                 f"calibrate, half plan): only the support certifies, so the plan is the box. "
                 f"{2 * need} training days or guarantee = 'marginal' would allow more")
    _check_sequences(parts, seq_parts, max_w_per_fold, marginal=marginal, n_seq=n_seq,
                     n_days=n_days)
    splits = fold_splits(data, parts, seq_parts, max_w_per_fold)
    # the candidates are fixed before any calibration day is scored: for the confident
    # split from the fit days alone (Learn then Test needs an order set in advance)
    scale_from = data if marginal else splits[0].data
    knob, cands = knob_candidates(scale_from.pv_errors_train, beta, epsilon)
    losses = [float("nan")] * len(cands)
    pvals = [float("nan")] * len(cands)
    chosen, soft, passed = 0, 0, None
    if short is None:
        def losses_at(j: int) -> tuple[np.ndarray, int]:
            out = _losses_at(planner, cands[j], splits, beta)
            if progress is not None:
                progress(j, len(cands) - 1)
            return out

        chosen, losses, pvals, soft, passed = scan(
            losses_at, len(cands),
            guarantee=guarantee, allowed=allowed, alpha=alpha, delta=1.0 - confidence)
    reason, warning = short, None
    if chosen == 0 and reason is None and soft and passed is None:
        last = cands[-1].epsilon if knob is Knob.RADIUS else cands[-1].level
        reason = (f"the fold plans fall back to the soft problem at every candidate, down to "
                  f"the least conservative ({knob.value} {last:.4g}): the grid's limits block "
                  "the target, not the data; see wdrmpc check")
    elif chosen == 0 and reason is None:
        first = 1 if passed is None else passed
        what = "mean held-out loss" if marginal else "Hoeffding-Bentkus p-value"
        got = losses[first] if marginal else pvals[first]
        lim = allowed if marginal else 1.0 - confidence
        value = cands[first].epsilon if knob is Knob.RADIUS else cands[first].level
        reason = (f"even the most conservative {'feasible ' if soft else ''}plan below the box "
                  f"fails the test on the training days ({what} {got:.4f} > {lim:.4f} at "
                  f"{knob.value} {value:.4g})")
        if soft and passed is not None:  # the box and the plans near it are soft: the most
            chosen = passed  # conservative feasible plan is the safer one to deploy
            warning = (f"the joint target is not met on the training days: the plans at the "
                       f"{passed - 1} most conservative {knob.value} candidates fall back to the "
                       f"soft problem and {reason}; the run uses that plan. "
                       "The grid's limits, not the data, stand in the way: see wdrmpc check")
    seq_per_day = int(np.median([b.size for sp in splits for b in sp.blocks]))
    plan_data = data
    if guarantee is Guarantee.CONFIDENT and chosen > 0:  # deployed as certified: planned on
        fit = splits[0].data  # the fit days, so the test days' errors are taken against its
        # forecast
        actual = np.asarray(data.pv_forecast_mw)[None] + np.asarray(data.pv_errors_test)
        plan_data = dataclasses.replace(
            fit, pv_errors_test=actual - np.asarray(fit.pv_forecast_mw)[None])
    return KnobCalibration(
        guarantee=guarantee, knob=knob, beta=beta, confidence=conf, candidates=cands,
        losses=tuple(losses), p_values=tuple(pvals), chosen=chosen, allowed_loss=allowed,
        calibration_days=n_cal, fit_days=n_fit, sequences_per_day=seq_per_day, folds=k,
        box_reason=reason if chosen == 0 else None, warning=warning, plan_data=plan_data)
