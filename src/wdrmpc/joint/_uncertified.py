"""When the calibration certifies nothing: which plan the run deploys instead (the
best-scoring one it evaluated, never worse on the calibration days than its own per-row
starting point) and the words that say why (the box's failures, the soft problem, the
dominant family of failures), and the messages of a calibration with too few days."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from wdrmpc.config import Guarantee
from wdrmpc.joint._causes import FailureCauses, failure_causes
from wdrmpc.joint._knob import Candidate, Knob
from wdrmpc.joint._statistics import min_confident_days, min_marginal_days

__all__ = ["best_scored", "crc_premise", "explain_uncertified", "plan_name", "short_reason",
           "why_box_fails"]


def crc_premise(start: int | None, box_days: np.ndarray | None, box_level: float,
                alpha: float) -> str | None:
    """Why conformal risk control's premise fails (None: it holds). Its theorem
    (Angelopoulos et al. 2024, Theorem 1) needs the most conservative candidate's loss at
    most ``1 - beta`` on *every* day, the test day included, which no calibration day can
    show: it holds by construction only for a box that the grid carries (no soft
    problem), whose SoC tube is the disturbance's whole support (level 0) and which held
    on every calibration day. Otherwise the scan's choice has no finite-sample guarantee,
    however well it scored."""
    if start != 0:
        why = "the grid cannot carry the box (its plan needs the soft problem)"
    elif box_level > 0 or math.isnan(box_level):
        why = (f"the box's SoC tube sits at level {box_level:.3g}, not the disturbance's "
               "whole support (the tube floor)")
    elif box_days is not None and np.any(box_days > 0):
        why = (f"the box itself fails on {int(np.count_nonzero(box_days))} of "
               f"{box_days.size} calibration days")
    else:
        return None
    return (f"conformal risk control's premise fails: its theorem (Angelopoulos et al. "
            f"2024, Theorem 1) needs the most conservative plan to hold with loss at most "
            f"{alpha:g} on every day, and {why}")


def why_box_fails(box_loss: float, box_days: np.ndarray, tube_level: float,
                   soft: bool) -> str:
    """Why the box is not certain, in words (empty: it held on every calibration day)."""
    if soft:
        return ("the box's plan needs the soft problem (the grid's limits cannot carry it: "
                "see wdrmpc check), so even the box is not certain")
    if box_loss <= 0.0:
        return ""
    where = (f"its SoC tube sits at level {tube_level:.3g}, not the disturbance's whole "
             "support (the tube floor: the batteries cannot carry every EV sequence)"
             if tube_level > 0 else "the grid's limits (see wdrmpc check)")
    return (f"the box itself fails on {int(np.count_nonzero(box_days))} of {box_days.size} "
            f"calibration days (mean loss {box_loss:.4f}): {where}")


def plan_name(j: int, knob: Knob, cands: tuple[Candidate, ...]) -> str:
    """Candidate ``j`` in words: the box, or its knob value (the last: the per-row plan)."""
    if cands[j].is_box:
        return "the box"
    value = cands[j].epsilon if knob is Knob.RADIUS else cands[j].level
    return f"{knob.value} {value:.4g}" + (" (the per-row plan)" if j == len(cands) - 1 else "")


def best_scored(chosen: int, scored: dict[int, tuple[np.ndarray, int]],
                 losses_at: Callable[[int], tuple[np.ndarray, int]], n_cand: int,
                 knob: Knob, cands: tuple[Candidate, ...]) -> tuple[int, str]:
    """When nothing is certified: the candidate that scored best on the calibration days
    (lowest mean loss, the more conservative on a tie) among those planned without the
    soft problem, the per-row plan (the last candidate) scored first if the scan did not
    reach it, so the run is never worse on those days than its own starting point; and
    the words saying which (empty: ``chosen`` kept, no feasible candidate)."""
    if chosen not in scored or scored[chosen][1]:
        return chosen, ""  # nothing feasible was scored: keep the scan's choice
    if n_cand - 1 not in scored:
        losses_at(n_cand - 1)
    feasible = [j for j, (_, soft) in scored.items() if not soft]
    best = min(feasible, key=lambda j: (float(scored[j][0].mean()), j))

    def name(j: int) -> str:
        return plan_name(j, knob, cands)

    mean = {j: float(scored[j][0].mean()) for j in feasible}
    if best == chosen:
        tail = ("" if n_cand - 1 == chosen or n_cand - 1 not in mean else
                f", against {mean[n_cand - 1]:.4f} for {name(n_cand - 1)}")
        return chosen, (f"{name(chosen)}, the most conservative feasible plan and the "
                        f"best-scoring one it evaluated (mean held-out loss "
                        f"{mean[chosen]:.4f}{tail}; no guarantee)")
    return best, (f"{name(best)}, the best-scoring plan it evaluated (mean held-out loss "
                  f"{mean[best]:.4f}, against {mean[chosen]:.4f} for the most conservative "
                  f"feasible plan, {name(chosen)}; no guarantee)")


def short_reason(guarantee: Guarantee, *, n_days: int, n_cal: int, share: float,
                  beta: float, confidence: float, n_test: int | None = None) -> str | None:
    """Why the calibration days are too few for anything to pass, with the numbers and
    the share and days that would allow more (None: enough). A day count is suggested
    only where the scenario's PV history (``n_days`` training plus ``n_test`` test days;
    None: not known) holds it with at least one test day left; otherwise the words say
    the history cannot, and name what can (a lower confidence or beta, the marginal
    guarantee)."""
    if guarantee is Guarantee.CONFIDENT:
        need = min_confident_days(beta, confidence)
        rule = (f"a confident guarantee (beta = {beta:g} for {confidence:.0%} of training "
                f"draws) needs at least {need} calibration days with no failure "
                "(beta^n <= 1 - confidence)")
    else:
        need = min_marginal_days(beta)
        rule = (f"conformal risk control needs (n + 1)(1 - beta) >= 1, i.e. at least {need} "
                f"calibration days at beta = {beta:g} (then with no failing day)")
    if n_cal >= need:
        return None
    if guarantee is Guarantee.CROSS_VALIDATED:
        return f"{rule}; the data have {n_days} training days"
    fix = []
    days = math.ceil(need / share)
    history = None if n_test is None else n_days + n_test
    if history is None or days <= history - 1:
        fix.append(f"{days} training days at this share (risk.static_samples)")
    if need <= n_days - 2:
        fix.append(f"risk.calibration_share >= {math.ceil(100 * need / n_days) / 100:.2f} "
                   f"with these {n_days} days (fewer fit days)")
    head = (f"{rule}; {n_days} training days give {n_cal} (risk.calibration_share = "
            f"{share:g}; the other {n_days - n_cal} fit the plan)")
    if fix:
        return f"{head}. {' or '.join(fix)} would allow more"
    most = "" if history is None else (
        f"the PV history holds {history} days ({n_days} training, {n_test} test), fewer "
        f"than the {days} training days this share needs plus a test day")
    other = ("lower risk.confidence or beta, or use risk.guarantee = 'marginal' (it needs "
             f"{min_marginal_days(beta)} calibration days at beta = {beta:g})"
             if guarantee is Guarantee.CONFIDENT else
             "lower beta, or give the PV history more months (data.pv_months)")
    return f"{head}. {most}: {other}"


def explain_uncertified(
    guarantee: Guarantee, *, chosen: int, start: int | None, losses: list[float],
    pvals: list[float], day_losses: dict[int, np.ndarray],
    scored: dict[int, tuple[np.ndarray, int]], tallies: dict[int, dict[str, int]],
    losses_at: Callable[[int], tuple[np.ndarray, int]], cands: tuple[Candidate, ...],
    knob: Knob, box_level: float, n_cal: int, allowed: float,
    confidence: float, short: str | None,
) -> tuple[int, list[float], str | None, str | None, FailureCauses | None]:
    """When no candidate is certified: the best-scoring plan to deploy, the losses with
    those scored on the way filled in, the reason (the box's run) or the warning (another
    plan's run) in words that name the cause, and the failures by family."""
    reason: str | None
    warning: str | None = None
    box_day = day_losses.get(0, np.ones(n_cal))
    box_soft = start != 0
    level = box_level
    why_box = why_box_fails(float(box_day.mean()), box_day, level, box_soft)
    if not why_box:
        why_box = (f"the box held on all {box_day.size} calibration days" + (
            f", but its SoC tube sits at level {level:.3g} (the tube floor), so it is "
            "not certain either" if level > 0 else
            " and its tube is the disturbance's whole support"))
    if short is not None:
        reason = short
    elif start is None:
        last = cands[-1].epsilon if knob is Knob.RADIUS else cands[-1].level
        reason = (f"the plans fall back to the soft problem at every candidate, down to "
                  f"the least conservative ({knob.value} {last:.4g}): the grid's limits "
                  "block the target, not the data; see wdrmpc check")
    else:
        what = "Hoeffding-Bentkus p-value" if guarantee is Guarantee.CONFIDENT else \
            "mean held-out loss"
        got = pvals[start] if guarantee is Guarantee.CONFIDENT else losses[start]
        lim = 1.0 - confidence if guarantee is Guarantee.CONFIDENT else allowed
        value = cands[start].epsilon if knob is Knob.RADIUS else cands[start].level
        name = "the box" if start == 0 else f"the most conservative feasible plan " \
            f"({knob.value} {value:.4g}; the {start} before it need the soft problem)"
        reason = (f"even {name} fails the test on the calibration days ({what} "
                  f"{got:.4f} > {lim:.4f})")
    reason = f"no candidate can be certified: {reason}" + (f"; {why_box}" if why_box else "")
    chosen, used = best_scored(chosen, scored, losses_at, len(cands), knob, cands)
    losses = [float(scored[j][0].mean()) if math.isnan(x) and j in scored else x
              for j, x in enumerate(losses)]
    feasible = {j: t for j, t in tallies.items() if j in scored and not scored[j][1]}
    causes = failure_causes(chosen if chosen in feasible else None, start, feasible,
                            {j: plan_name(j, knob, cands) for j in feasible},
                            0.0 if math.isnan(level) else level)
    # the soft problem blocks the more conservative plans (the grid's limits); the
    # feasible ones fail for the cause the breakdown names
    soft_words = ("" if start == 0 or start is None else
                  f". The {start} most conservative plans need the soft problem: the "
                  "grid's limits stand in their way (see wdrmpc check)")
    cause = "" if causes is None else f". {causes.cause[0].upper()}{causes.cause[1:]}"
    if chosen > 0:
        warning = (f"the joint target is not met on the training days: {reason}; the run "
                   f"uses {used}{soft_words}{cause}")
        reason = None
    else:
        reason = f"{reason}; the run uses {used}{cause}" if used else f"{reason}{cause}"
    return chosen, losses, reason, warning, causes
