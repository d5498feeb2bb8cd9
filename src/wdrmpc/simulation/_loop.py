"""The receding-horizon loop (Algorithm 1): stage 1 once, then stage 2 per period.

:func:`closed_loop` builds the problem with :func:`wdrmpc.mpc.prepare` (or takes a
:class:`~wdrmpc.mpc.Prepared` one, as the joint target's planner hands in), solves the
periods with :func:`run_periods` (the one period loop), checkpoints each finished period
and stacks the applied actions into a :class:`ClosedLoop`.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wdrmpc.config import Regulators, ScenarioConfig
from wdrmpc.mpc import (
    PeriodResult,
    PeriodStatus,
    Prepared,
    Stage2Model,
    Stage2Spec,
    TapPlan,
    cost_parts,
    prepare,
    tap_plan,
)
from wdrmpc.simulation._checkpoint import load_basis, load_periods, save_periods
from wdrmpc.tube import Stage1Result

if TYPE_CHECKING:
    from wdrmpc.data import ScenarioData
    from wdrmpc.network import Network, PhaseNetwork

__all__ = [
    "ClosedLoop",
    "assemble",
    "closed_loop",
    "run_periods",
    "soft_periods",
]


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """Applied actions and nominal states of a closed-loop run, plus its timings.

    Arrays are indexed by period ``t = 0..Tl-1`` (``soc`` by ``t = 0..Tl``: nominal SoC
    at the start of each slot and after the last one).
    """

    config: ScenarioConfig
    spec: Stage2Spec
    stage1: Stage1Result
    periods: tuple[PeriodResult, ...]
    pg: np.ndarray
    qg: np.ndarray
    alpha: np.ndarray
    p0: np.ndarray
    q0: np.ndarray
    v: np.ndarray
    pb: np.ndarray
    soc: np.ndarray
    offline_s: float
    stage1_s: float
    precompute_s: float
    build_s: float
    #: the period a resumed run started solving at (0: not resumed)
    resumed_from: int = 0
    #: how the finished periods came back: "restored" (with the basis) or "re-solved"
    resume_mode: str = ""
    #: ``grid.regulators = "operate"``: the regulators' schedule and the problem (``spec``
    #: is then the first slot's; each slot's plan voltages are its own taps')
    taps: TapPlan | None = None

    @property
    def online_s(self) -> np.ndarray:
        """Build update + solve time per period (s)."""
        return np.array([p.online_s for p in self.periods])

    def applied_cost(self) -> dict[str, float]:
        """Cost of the applied first steps over the run, by part ($)."""
        spec = self.spec
        n = self.pg.shape[0]
        parts = cost_parts(spec, self.pg, self.p0, self.pb, np.abs(self.pb),
                           spec.price_per_mwh[:n])
        parts["total"] = float(sum(parts.values()))
        return parts


def closed_loop(
    config: ScenarioConfig,
    network: Network | PhaseNetwork,
    data: ScenarioData,
    *,
    progress: Callable[[PeriodResult], None] | None = None,
    checkpoint: str | os.PathLike[str] | None = None,
    prepared: Prepared | None = None,
) -> ClosedLoop:
    """Run Algorithm 1: stage 1 once, then ``periods`` stage-2 solves.

    Each period applies the first action and advances the nominal SoC
    (``z(t+1) = z(t) + dt v(t)``); the tube is indexed by absolute time
    (FORMULATION section 7, default mode), so the nominal trajectory does not depend
    on the realisation and out-of-sample tests can be evaluated afterwards in batch.

    With ``checkpoint`` (a JSON path), every finished period is saved atomically, and a
    rerun of the same configuration resumes with results identical to an uninterrupted
    run: the per-sample forms restore the finished periods and the solver basis after
    the last one; the projected form and the deterministic reference (milliseconds per
    period, whose solver state is more than a basis) solve the finished periods again.
    ``ClosedLoop.resumed_from`` says where it resumed. ``progress`` is called for every
    period, restored ones included. ``prepared`` supplies stage 1, the spec and a model
    already built (the joint target's planner); otherwise they are built here.
    """
    if config.grid.regulators is Regulators.OPERATE:
        return _operated_loop(config, network, data, progress=progress, prepared=prepared)
    if prepared is None:
        prepared = prepare(config, network, data)
    stage1, spec, model = prepared.stage1, prepared.spec, prepared.model
    stage1_s, precompute_s, offline_s = (prepared.stage1_s, prepared.precompute_s,
                                         prepared.offline_s)
    ckpt = Path(checkpoint) if checkpoint is not None else None
    restored: list[PeriodResult] = load_periods(ckpt, config) if ckpt is not None else []
    resumed_from = len(restored)
    basis = None
    if restored and model.history_free and ckpt is not None:
        basis = load_basis(ckpt, config, restored[-1].t0)
    if basis is not None:
        # the per-sample forms: each period's solve depends only on its LP and the basis
        # it starts from, so the finished periods are restored and the next one starts
        # from the saved basis, exactly as the uninterrupted run
        model.resume_from(basis)
    else:
        # the incremental forms carry HiGHS's factors and pricing weights from period to
        # period: the finished periods are solved again (milliseconds each) so that the
        # remaining ones see the same solver state as in the uninterrupted run
        restored = []

    def save(results: list[PeriodResult]) -> None:
        if ckpt is not None:
            save_periods(ckpt, config, results,
                         model.basis_state() if model.history_free else None)

    results, soc = run_periods(model, config, restored=restored, progress=progress,
                               on_period=save)
    mode = "" if not resumed_from else "restored" if basis is not None else "re-solved"
    return assemble(config, spec, stage1, results, soc, offline_s=offline_s, stage1_s=stage1_s,
                    precompute_s=precompute_s, build_s=model.build_s,
                    resumed_from=resumed_from, resume_mode=mode)


def _operated_loop(
    config: ScenarioConfig, network: Network | PhaseNetwork, data: ScenarioData, *,
    progress: Callable[[PeriodResult], None] | None, prepared: Prepared | None,
) -> ClosedLoop:
    """``grid.regulators = "operate"``: the one LP with each slot at its taps
    (:func:`~wdrmpc.mpc.tap_plan`); not checkpointed (a rerun solves every period
    again)."""
    plan = tap_plan(config, network, data,
                    stage1=None if prepared is None else prepared.stage1)
    prep = plan.prepared
    results, soc = run_periods(prep.model, config, progress=progress)
    loop = assemble(config, prep.spec, prep.stage1, results, soc, offline_s=prep.offline_s,
                    stage1_s=prep.stage1_s, precompute_s=prep.precompute_s,
                    build_s=prep.model.build_s)
    return dataclasses.replace(loop, taps=plan)


def run_periods(
    model: Stage2Model,
    config: ScenarioConfig,
    *,
    restored: list[PeriodResult] | None = None,
    progress: Callable[[PeriodResult], None] | None = None,
    on_period: Callable[[list[PeriodResult]], None] | None = None,
    fallback: bool = True,
) -> tuple[list[PeriodResult], np.ndarray]:
    """Solve the periods after ``restored`` on ``model``; the nominal SoC per slot edge.

    ``fallback = False``: a period whose hard problem is infeasible raises
    :class:`~wdrmpc.errors.HardInfeasibleError` instead of solving the soft problem."""
    tl = config.time.periods
    soc = np.zeros((tl + 1, len(config.stations)))
    soc[0] = [s.soc_init_mwh for s in config.stations]
    results = list(restored or [])
    for r in results:
        soc[r.t0 + 1] = r.applied["soc_next"]
        if progress is not None:
            progress(r)
    for t0 in range(len(results), tl):
        res = model.solve(t0, soc[t0], fallback=fallback)
        results.append(res)
        soc[t0 + 1] = res.applied["soc_next"]
        if on_period is not None:
            on_period(results)
        if progress is not None:
            progress(res)
    return results, soc


def assemble(
    config: ScenarioConfig, spec: Stage2Spec, stage1: Stage1Result,
    results: list[PeriodResult], soc: np.ndarray, *, offline_s: float = 0.0,
    stage1_s: float = 0.0, precompute_s: float = 0.0, build_s: float = 0.0,
    resumed_from: int = 0, resume_mode: str = "",
) -> ClosedLoop:
    """Stack the periods' applied actions into a :class:`ClosedLoop`."""
    stack = lambda key: np.array([r.applied[key] for r in results])  # noqa: E731
    v_full = np.array([np.concatenate([[spec.v0_pu], r.plan["v"][0]]) for r in results])
    return ClosedLoop(
        config=config, spec=spec, stage1=stage1, periods=tuple(results),
        pg=stack("pg"), qg=stack("qg"), alpha=stack("alpha"), p0=stack("p0")[:, 0],
        q0=stack("q0")[:, 0], v=v_full, pb=stack("pb"), soc=soc, offline_s=offline_s,
        stage1_s=stage1_s, precompute_s=precompute_s, build_s=build_s,
        resumed_from=resumed_from, resume_mode=resume_mode,
    )


def soft_periods(loop: ClosedLoop) -> list[PeriodResult]:
    """Periods where the hard problem was infeasible and the soft fallback was applied."""
    return [p for p in loop.periods if p.status is PeriodStatus.SOFT]



