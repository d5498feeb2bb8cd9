"""The whole stage-2 LP against an independent formulation (``stage2_reference.py``).

Every method and formulation on both built-in cases, at a small size (horizon 3, two
periods, 8 PV samples): the persistent :class:`~wdrmpc.mpc.Stage2Model`, updated in
place from one period to the next, against the plain cvxpy problem built straight
from the scenario, the network and the data.

* per-sample forms (Lipschitz, exact) and the deterministic reference: the same LP, so
  the optima agree to ``REL_TOL`` (relative), and the model's first decisions, pinned in
  the reference, leave its optimum unchanged (they are an optimal first action there)
  and give back the model's substation import;
* projected: its voltage cuts over-estimate the per-sample worst-case CVaR by less
  than twice the grid gap the refinement reached (``ProjectedDR.gap``; the docstring of
  :class:`wdrmpc.dro.VoltageCuts` proves the factor) and are exact for the generators,
  so its optimum lies between the reference's and the reference's with both voltage
  limits moved inwards by that bound; its first action is feasible in the reference
  (the projected problem is a restriction of it).

``REL_TOL``: HiGHS solves both to its default primal/dual feasibility tolerance 1e-7;
ten times that, relative, allows for the two problems' different scaling. The measured
differences of the per-sample forms are below 3e-13; the projected optima lie 0.7-1.9e-4
(relative) above the reference's and 2.4e-4 to 3.4e-3 below the upper bound (one run,
every method and form).

The scenarios are the built-in ones with the substation import priced below the DGs
(20 $/MWh) and the lower voltage limit at 0.96 p.u., from 17:00: then the DGs run for
voltage support, so the voltage rows, the generator margins and the decision rule all
move the optimum (checked in ``test_the_scenarios_exercise_every_family``), and on the
94-bus case the exact and Lipschitz forms have different optima.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import numpy as np
import pytest

from stage2_reference import FIRST_ACTION, FIRST_DECISIONS, reference_form, reference_stage2
from wdrmpc.config import Method, load_config, with_overrides
from wdrmpc.data import from_config
from wdrmpc.mpc import (
    PeriodStatus,
    ProjectedDR,
    Stage2Model,
    build_dr,
    build_spec,
    feedback_margins,
    run_stage1,
)
from wdrmpc.network import load_network

REL_TOL = 1e-6
SMALL = {"horizon": 3, "periods": 2, "static_samples": 8, "dynamic_samples": 200,
         "target": "individual", "epsilon": 0.001}
GRID = {"substation_cost_per_mwh": 20.0, "v_min_pu": 0.96}
CASES = {"paper-38bus": {"load_scale": 0.9}, "paper-94bus": {}}
START_HOUR = 17
FORMULATIONS = ("projected", "lipschitz", "exact")
COMBOS = [(m.value, f) for m in Method if m is not Method.DETERMINISTIC for f in FORMULATIONS]
COMBOS.append((Method.DETERMINISTIC.value, "projected"))  # no margins: formulation unused
#: The exact form's reference takes 3-4 s per method on the 38-bus case and about 12 s on
#: the 94-bus case (quiet machine); the methods differ only in the tube sets, so the default
#: run keeps the exact form for WDR-MPC and the other methods' exact runs are slow.
RUNS = [
    pytest.param(case, method, form, marks=[pytest.mark.slow] if (
        form == "exact" and method != "wdr-mpc") else [])
    for case in CASES for method, form in COMBOS
]


def _config(case: str, method: str, formulation: str, **grid: Any) -> Any:
    cfg = with_overrides(load_config(case), method=method, formulation=formulation, **SMALL)
    return dataclasses.replace(
        cfg, time=dataclasses.replace(cfg.time, start_hour=START_HOUR),
        grid=dataclasses.replace(cfg.grid, **{**GRID, **CASES[case], **grid}))


@functools.cache
def _network_and_data(case: str) -> tuple[Any, Any]:
    # the data depend on the time, load, PV, station and sample settings, not the method
    cfg = _config(case, "wdr-mpc", "projected")
    return load_network(cfg.case), from_config(cfg, np.random.default_rng(cfg.seed))


@functools.cache
def _stage1(case: str, method: str) -> Any:
    return run_stage1(_config(case, method, "projected"), _network_and_data(case)[1])


@functools.cache
def _reference(case: str, method: str, form: str | None, t0: int, v_tighten: float = 0.0) -> Any:
    """The reference optimum of period ``t0`` along the reference's own SoC trajectory."""
    cfg = _config(case, method, "projected")
    net, data = _network_and_data(case)
    soc = _soc(case, method, form, t0)
    s1 = _stage1(case, method)
    return reference_stage2(cfg, net, data, s1.sets, t0, soc, form=form,
                            v_tighten=v_tighten, feedback=s1)


def _soc(case: str, method: str, form: str | None, t0: int) -> np.ndarray:
    """Start SoC of period ``t0``: the initial SoC, then the reference's first steps."""
    if t0 == 0:
        cfg = _config(case, method, "projected")
        return np.array([s.soc_init_mwh for s in cfg.stations])
    return _reference(case, method, form, t0 - 1).first["soc"]


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1.0)


@pytest.mark.parametrize(("case", "method", "formulation"), RUNS)
def test_model_matches_the_independent_formulation(case: str, method: str,
                                                   formulation: str) -> None:
    cfg = _config(case, method, formulation)
    net, data = _network_and_data(case)
    s1 = _stage1(case, method)
    sets = s1.sets
    spec = feedback_margins(build_spec(cfg, net, data, sets), s1)  # as the closed loop runs
    dr = build_dr(cfg, spec, data)
    model = Stage2Model(spec, dr)  # one persistent model: period 1 is an in-place update
    form = reference_form(cfg)
    for t0 in range(cfg.time.periods):
        soc = _soc(case, method, form, t0)
        res = model.solve(t0, soc)
        assert res.status is PeriodStatus.OPTIMAL
        ref = _reference(case, method, form, t0)
        decisions = {k: res.applied[k] for k in FIRST_DECISIONS}
        pinned = reference_stage2(cfg, net, data, sets, t0, soc, form=form, fix_first=decisions,
                                  feedback=s1)
        if formulation == "projected" and form is not None:
            assert isinstance(dr, ProjectedDR)
            bound = 2.0 * float(dr.gap[t0:t0 + cfg.time.horizon].max())
            upper = _reference(case, method, form, t0, v_tighten=bound).objective
            assert ref.objective * (1 - REL_TOL) <= res.objective <= upper * (1 + REL_TOL), (
                t0, ref.objective, res.objective, upper)
            # the projected plan is feasible in the reference, so its first action is too
            # and the rest of the reference's horizon can do at least as well
            assert pinned.objective <= res.objective * (1 + REL_TOL)
        else:
            assert _rel(res.objective, ref.objective) <= REL_TOL, (t0, res.objective,
                                                                  ref.objective)
            assert _rel(pinned.objective, ref.objective) <= REL_TOL, (t0, pinned.objective,
                                                                     ref.objective)
        for key in FIRST_ACTION:  # p0, q0 follow from the decisions through the balance
            np.testing.assert_allclose(pinned.first[key], res.applied[key], atol=1e-6,
                                       err_msg=key)


@pytest.mark.parametrize("case", list(CASES))
def test_the_scenarios_exercise_every_family(case: str) -> None:
    """Without margins, without voltage limits or with the other form the optimum moves.

    Otherwise the comparison above would not see a wrong DR row, voltage row or form.
    """
    base = _reference(case, "wdr-mpc", "lipschitz", 0).objective
    assert _reference(case, "wdr-mpc", None, 0).objective < base * (1 - 1e-4)
    assert _reference(case, "wdr-mpc", "lipschitz", 0, v_tighten=-0.5).objective < base * (
        1 - 1e-4)
    if case == "paper-94bus":
        exact = _reference(case, "wdr-mpc", "exact", 0).objective
        assert exact < base * (1 - 10 * REL_TOL)


def test_substation_in_the_decision_rule_matches() -> None:
    """The substation as a decision-rule participant (last ``alpha``) on the 38-bus case."""
    case, method = "paper-38bus", "wdr-mpc"
    cfg = _config(case, method, "lipschitz", substation_in_decision_rule=True)
    net, data = _network_and_data(case)
    s1 = _stage1(case, method)
    sets = s1.sets
    spec = feedback_margins(build_spec(cfg, net, data, sets), s1)
    model = Stage2Model(spec, build_dr(cfg, spec, data))
    soc = np.array([s.soc_init_mwh for s in cfg.stations])
    for t0 in range(cfg.time.periods):
        res = model.solve(t0, soc)
        ref = reference_stage2(cfg, net, data, sets, t0, soc, feedback=s1)
        assert ref.first["alpha"].size == spec.unit_nodes.size + 1
        assert _rel(res.objective, ref.objective) <= REL_TOL
        soc = res.applied["soc_next"]


def test_curtailment_and_substation_margins_match_on_high_pv() -> None:
    """paper-38bus-highpv at midday: the PV units' curtailment and the substation's import
    take part in the decision rule, each with its DR-CVaR limit rows, against the
    reference's own rows; without them the optimum is costlier (or the problem infeasible),
    so the comparison sees a wrong row of either."""
    cfg = with_overrides(load_config("paper-38bus-highpv"), formulation="lipschitz",
                         **{**SMALL, "epsilon": 0.01})
    cfg = dataclasses.replace(cfg, time=dataclasses.replace(cfg.time, start_hour=11))
    net = load_network(cfg.case)
    data = from_config(cfg, np.random.default_rng(cfg.seed))
    s1 = run_stage1(cfg, data)
    spec = feedback_margins(build_spec(cfg, net, data, s1.sets), s1)
    assert spec.curtail_pv.size == len(cfg.pv)
    assert spec.n_margin == spec.unit_nodes.size + 1
    model = Stage2Model(spec, build_dr(cfg, spec, data))
    soc = np.array([s.soc_init_mwh for s in cfg.stations])
    for t0 in range(cfg.time.periods):
        res = model.solve(t0, soc)
        assert res.status is PeriodStatus.OPTIMAL
        ref = reference_stage2(cfg, net, data, s1.sets, t0, soc, feedback=s1)
        assert _rel(res.objective, ref.objective) <= REL_TOL, (t0, res.objective, ref.objective)
        pinned = reference_stage2(cfg, net, data, s1.sets, t0, soc, feedback=s1,
                                  fix_first={k: res.applied[k] for k in FIRST_DECISIONS})
        assert _rel(pinned.objective, ref.objective) <= REL_TOL
        soc = res.applied["soc_next"]
    rigid = dataclasses.replace(cfg, pv=tuple(dataclasses.replace(p, curtailable=False)
                                             for p in cfg.pv),
                                grid=dataclasses.replace(cfg.grid,
                                                         substation_in_decision_rule=False))
    soc0 = np.array([s.soc_init_mwh for s in cfg.stations])
    flexible = reference_stage2(cfg, net, data, s1.sets, 0, soc0, feedback=s1).objective
    try:
        rigid_cost = reference_stage2(rigid, net, data, s1.sets, 0, soc0, feedback=s1).objective
    except RuntimeError:  # infeasible without them
        rigid_cost = float("inf")
    assert rigid_cost > flexible * (1 + 1e-4), (rigid_cost, flexible)
