"""The joint target as a stage: choose the plan's knob, then run the closed loop.

:func:`plan_joint` turns a joint-target scenario into its closed loop and the ``risk``
section of the run's summary. The final loop runs through
:func:`wdrmpc.simulation.closed_loop` on the planner's warm model, so it checkpoints,
resumes and reports progress like the per-row path.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from wdrmpc.config import Allocation, Guarantee, Method, ScenarioConfig
from wdrmpc.errors import ConfigError
from wdrmpc.joint._conformal import calibrate_knob, per_row_allocation
from wdrmpc.joint._knob import CROSS_VALIDATED_WORDS, fold_stability
from wdrmpc.joint._planner import JointPlanner, PlannerInputs
from wdrmpc.joint._rolling import knob_at
from wdrmpc.joint._union import calibrate_radius
from wdrmpc.mpc import PeriodResult
from wdrmpc.simulation import ClosedLoop, closed_loop

if TYPE_CHECKING:
    from wdrmpc.data import ScenarioData
    from wdrmpc.network import Network, PhaseNetwork

__all__ = ["JointRun", "check_knob", "fixed_radius", "plan_joint"]


@dataclass(frozen=True, eq=False)
class JointRun:
    """The joint target's closed loop, the summary's ``risk`` section, and the scenario
    data the plan was made on (the scenario's own, except for a marginal or confident
    plan deployed from its fit days: their forecast, the test days' errors taken
    against it)."""

    loop: ClosedLoop
    risk: dict[str, Any]
    data: ScenarioData


def _risk(cfg: ScenarioConfig, *, epsilon_used: float, level_used: float | None,
          box: bool) -> dict[str, Any]:
    """The keys every joint run's ``risk`` section starts with."""
    risk = cfg.risk
    return {"target": "joint", "guarantee": risk.guarantee,
            "confidence": risk.confidence if risk.guarantee is Guarantee.CONFIDENT else None,
            "beta": risk.beta, "epsilon": risk.epsilon, "epsilon_used": epsilon_used,
            "level_used": level_used, "box": box}


def _conformal(cfg: ScenarioConfig, planner: JointPlanner | PlannerInputs,
               network: Network | PhaseNetwork, data: ScenarioData,
               progress: Callable[[PeriodResult], None] | None,
               checkpoint: Path | None, t0: float,
               calibration_progress: Callable[[int, int], None] | None) -> JointRun:
    risk = cfg.risk
    cal = calibrate_knob(planner, beta=risk.beta, guarantee=risk.guarantee,
                         confidence=risk.confidence, epsilon=fixed_radius(cfg),
                         folds=risk.folds, calibration_share=risk.calibration_share,
                         seed=cfg.seed, progress=calibration_progress)
    cand = cal.candidate
    deploy: JointPlanner = cal.planner  # the marginal and confident plans: the fit planner's
    alloc = per_row_allocation(deploy, cand.level, cand.epsilon, risk.beta)
    prep = deploy.problem(alloc, cand.epsilon, cal.plan_data)
    loop = closed_loop(cfg, network, cal.plan_data, progress=progress, checkpoint=checkpoint,
                       prepared=prep)
    stability = fold_stability(cal, loop)
    out: dict[str, Any] = {
        **_risk(cfg, epsilon_used=cand.epsilon, level_used=cand.level, box=cand.is_box),
        "allocation": alloc.summary(Allocation.CONFORMAL.value, kept_iterate=alloc.label),
        "estimate_joint": None if cand.is_box else cal.estimate,
        "calibration": cal.summary(stability),
        "planned_on_days": int(np.asarray(cal.plan_data.pv_errors_train).shape[0]),
        "planning_s": time.perf_counter() - t0,
    }
    msgs = []
    if cal.box_reason is not None or cal.warning is not None:
        box = ("the support box schedule" if not deploy.own_tube else
               f"the support box for the PV rows ({cfg.method.value} keeps its own SoC tube)")
        msgs.append(f"the joint target uses {box}: {cal.box_reason}"
                    if cal.box_reason is not None else str(cal.warning))
    if stability is not None:
        gap = ("" if stability.cost_gap is None else
               f"; the fold plans' planned costs differ from the deployed plan's by up to "
               f"{100 * stability.cost_gap:.2f} %, their first-period setpoints by up to "
               f"{stability.dispatch_gap_mw:.4f} MW")
        msgs.append(f"risk.guarantee = 'cross-validated' is {CROSS_VALIDATED_WORDS}: the fold "
                    f"plans' held-out losses at the chosen knob range "
                    f"{stability.fold_loss_min:.4f}-{stability.fold_loss_max:.4f}{gap}")
    if msgs:
        msg = "; ".join(msgs) if len(msgs) == 1 else ". ".join(msgs)
        out["warning"] = msg
        warnings.warn(msg, stacklevel=4)
    return JointRun(loop, out, cal.plan_data)


def fixed_radius(cfg: ScenarioConfig) -> float | None:
    """The radius the joint target's knob keeps fixed (None: the knob is the radius, at
    ``risk.epsilon = "auto"``); SAA-MPC is empirical throughout, radius 0, its knob the
    per-row level."""
    fixed: float | None = None if cfg.risk.auto_epsilon else cfg.risk.radius
    if fixed is None and cfg.method is Method.SAA_MPC:
        fixed = 0.0
    return fixed


def _at_knob(cfg: ScenarioConfig, planner: JointPlanner, network: Network | PhaseNetwork,
             data: ScenarioData, theta: float,
             progress: Callable[[PeriodResult], None] | None,
             checkpoint: Path | None, t0: float) -> JointRun:
    """The rolling guarantee's day: the plan at the online knob ``theta`` (no calibration:
    the knob comes from the realised days before this one, :mod:`wdrmpc.joint._rolling`)."""
    risk = cfg.risk
    _, cand = knob_at(theta, np.asarray(data.pv_errors_train), risk.beta, fixed_radius(cfg))
    alloc = per_row_allocation(planner, cand.level, cand.epsilon, risk.beta)
    loop = closed_loop(cfg, network, data, progress=progress, checkpoint=checkpoint,
                       prepared=planner.problem(alloc, cand.epsilon))
    return JointRun(loop, {
        **_risk(cfg, epsilon_used=cand.epsilon, level_used=cand.level, box=cand.is_box),
        "allocation": alloc.summary(Guarantee.ROLLING.value, kept_iterate=alloc.label),
        "estimate_joint": None, "calibration": None, "knob": float(theta),
        "planning_s": time.perf_counter() - t0,
    }, data)


def _union(cfg: ScenarioConfig, planner: JointPlanner,
           progress: Callable[[PeriodResult], None] | None, t0: float) -> JointRun:
    cal = None
    if cfg.risk.auto_epsilon:
        cal = calibrate_radius(planner, beta=cfg.risk.beta, folds=cfg.risk.folds,
                               seed=cfg.seed)
        eps = cal.epsilon
    else:
        eps = cfg.risk.radius
    if (cal is not None and eps == cal.floor and cfg.risk.allocation is Allocation.ITERATIVE
            and cal.pilot is not None):
        plan = cal.pilot  # the calibration's own allocation at this radius, same data
    else:
        plan = planner.allocate(eps, method=cfg.risk.allocation)
    loop = plan.loop
    if progress is not None:
        for p in loop.periods:
            progress(p)
    risk: dict[str, Any] = {
        **_risk(cfg, epsilon_used=eps, level_used=None, box=False),
        "allocation": plan.allocation.summary(cfg.risk.allocation.value,
                                              kept_iterate=plan.allocation.label),
        "estimate_joint": cal.estimate if cal is not None else None,
        "calibration": cal.summary() if cal is not None else None,
        "bonferroni_cost": plan.bonferroni_cost,
        "allocation_steps": plan.steps,
        "planning_s": time.perf_counter() - t0,
    }
    if cal is not None and not cal.reached:
        if cal.soft_periods:
            msg = (f"beta = {cfg.risk.beta} cannot be reached because the plans fall back to "
                   f"the soft problem ({cal.soft_periods} soft periods in the calibration folds "
                   f"at radius {cal.epsilon:.4g} MW; held-out estimate "
                   f"{cal.estimates[-1]:.3f}): the grid's limits block it, not the data; see "
                   "wdrmpc check")
        else:
            msg = (f"the training data cannot support beta = {cfg.risk.beta}: the held-out "
                   f"estimate of the joint reliability reaches only {cal.estimates[-1]:.3f} at "
                   f"the largest radius tried ({cal.epsilon:.4g} MW, {cal.heldout_pairs} "
                   "held-out pairs); add training days (risk.static_samples) or lower beta")
        risk["warning"] = msg
        warnings.warn(msg, stacklevel=4)
    return JointRun(loop, risk, planner.data)


def check_knob(cfg: ScenarioConfig, knob: float | None) -> bool:
    """Whether the run plans at the rolling guarantee's online ``knob``; a ConfigError if a
    rolling run has none (a single run cannot learn from days before it) or another run
    has one."""
    from wdrmpc.config import Target

    rolling = (cfg.risk.target is Target.JOINT and cfg.risk.guarantee is Guarantee.ROLLING
               and cfg.risk.allocation is Allocation.CONFORMAL
               and cfg.method is not Method.DETERMINISTIC)
    if rolling and knob is None:
        raise ConfigError("risk.guarantee = 'rolling' adapts the knob from day to day on the "
                          "realised days: run it with wdrmpc backtest, or choose 'marginal', "
                          "'confident' or 'cross-validated' for a single run")
    if knob is not None and not rolling:
        raise ConfigError("a knob value is the rolling guarantee's: set risk.target = "
                          "'joint', risk.guarantee = 'rolling' and risk.allocation = "
                          "'conformal', with a method that has margins (not "
                          f"{cfg.method.value!r})" if cfg.method is Method.DETERMINISTIC else
                          "a knob value is the rolling guarantee's: set risk.target = "
                          "'joint', risk.guarantee = 'rolling' and risk.allocation = "
                          "'conformal'")
    return rolling


def plan_joint(
    cfg: ScenarioConfig,
    network: Network | PhaseNetwork,
    data: ScenarioData,
    *,
    progress: Callable[[PeriodResult], None] | None = None,
    checkpoint: str | Path | None = None,
    calibration_progress: Callable[[int, int], None] | None = None,
    knob: float | None = None,
) -> JointRun:
    """The closed loop of a joint-target scenario and the summary's ``risk`` section.

    ``risk.allocation = "conformal"`` (default) calibrates the knob
    (:func:`~wdrmpc.joint.calibrate_knob`) and runs the final loop through
    :func:`~wdrmpc.simulation.closed_loop` (``checkpoint`` resumes a killed run);
    ``"robust"`` is the support box schedule; ``"iterative"`` and ``"bonferroni"`` the
    union-bound allocation (:meth:`~wdrmpc.joint.JointPlanner.allocate`).
    ``calibration_progress(j, n)``: after each calibration candidate scored.
    ``risk.guarantee = "rolling"`` plans at the online ``knob`` (required there, refused
    elsewhere): the backtest's day (:class:`~wdrmpc.joint.RollingRiskControl`).
    The marginal and confident guarantees plan on their fit days only: no planner of all
    the training days is built for them (:class:`~wdrmpc.joint.PlannerInputs`).
    """
    t0 = time.perf_counter()
    rolling = check_knob(cfg, knob)
    ckpt = Path(checkpoint) if checkpoint is not None else None
    if (cfg.risk.allocation is Allocation.CONFORMAL and not rolling
            and cfg.risk.guarantee in (Guarantee.MARGINAL, Guarantee.CONFIDENT)):
        # the split guarantees plan on their fit days alone (their own planner): the
        # planner of all the training days is never built
        return _conformal(cfg, PlannerInputs(cfg, network, data), network, data, progress,
                          ckpt, t0, calibration_progress)
    planner = JointPlanner(cfg, network, data)
    if cfg.risk.allocation is Allocation.ROBUST:
        eps = 0.0 if cfg.risk.auto_epsilon else cfg.risk.radius
        alloc = per_row_allocation(planner, 0.0, eps, cfg.risk.beta)
        loop = closed_loop(cfg, network, data, progress=progress, checkpoint=ckpt,
                           prepared=planner.problem(alloc, eps))
        return JointRun(loop, {
            **_risk(cfg, epsilon_used=eps, level_used=0.0, box=True),
            "allocation": alloc.summary(Allocation.ROBUST.value, kept_iterate="robust"),
            "estimate_joint": None, "calibration": None,
            "planning_s": time.perf_counter() - t0,
        }, data)
    if rolling and knob is not None:
        return _at_knob(cfg, planner, network, data, float(knob), progress, ckpt, t0)
    if cfg.risk.allocation is Allocation.CONFORMAL:
        return _conformal(cfg, planner, network, data, progress, ckpt, t0,
                          calibration_progress)
    return _union(cfg, planner, progress, t0)
