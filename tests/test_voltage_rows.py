"""Voltage rows only where a limit can bind (wdrmpc.mpc._rows): exact against the full model."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wdrmpc.config import load_config, with_overrides
from wdrmpc.data import from_config
from wdrmpc.mpc import MarginCap, build_spec, constant_voltages, run_stage1, voltage_rows
from wdrmpc.mpc._rows import decision_voltage_range
from wdrmpc.network import Network, lindistflow, load_network
from wdrmpc.simulation import closed_loop


def _cfg(name: str, form: str, reformulation: str = "lipschitz", **over: object) -> object:
    base = load_config(name)
    cfg = dataclasses.replace(base, risk=dataclasses.replace(
        base.risk, target="individual", epsilon=0.001))
    cfg = with_overrides(cfg, formulation=form, **over)
    return dataclasses.replace(cfg, solver=dataclasses.replace(
        cfg.solver, dr_reformulation=reformulation))


def _pair(cfg: object) -> tuple[object, object]:
    net = load_network(cfg.case)  # type: ignore[attr-defined]
    loops = []
    for rows in ("all", "screened"):
        c = dataclasses.replace(cfg, solver=dataclasses.replace(
            cfg.solver, voltage_rows=rows))  # type: ignore[attr-defined]
        data = from_config(c, np.random.default_rng(c.seed))
        loops.append(closed_loop(c, net, data))
    return loops[0], loops[1]


@pytest.mark.parametrize(("name", "form", "reformulation", "over"), [
    ("paper-38bus", "projected", "lipschitz", {"periods": 6}),
    ("paper-38bus", "projected", "exact", {"periods": 6}),
    ("paper-94bus", "projected", "lipschitz", {"periods": 4}),
    ("paper-38bus", "exact", "lipschitz", {"periods": 2, "horizon": 4, "static_samples": 10}),
    ("paper-38bus", "lipschitz", "lipschitz",
     {"periods": 2, "horizon": 4, "static_samples": 10}),
    ("simbench-mv-rural", "projected", "lipschitz", {"periods": 4}),
])
def test_screened_rows_give_the_full_models_optimum(name: str, form: str, reformulation: str,
                                                    over: dict[str, int]) -> None:
    """Every period's optimum equals the full model's (rows at every node), while the
    screened LP keeps fewer rows. The plans may differ where the LP is degenerate (the
    reactive dispatch costs nothing), so the objectives are compared, and the screened
    plan is checked against every limit of the full model instead."""
    full, screened = _pair(_cfg(name, form, reformulation, **over))
    assert screened.spec.row_nodes.size < full.spec.row_nodes.size
    a = np.array([p.objective for p in full.periods])
    b = np.array([p.objective for p in screened.periods])
    np.testing.assert_allclose(b, a, rtol=1e-9)
    # the screened plan meets the dropped rows' limits with every margin at its cap
    spec = screened.spec
    v = screened.v[:, 1:]
    assert np.all(v <= spec.v_plan_max_pu + 1e-9)
    assert np.all(v >= spec.v_plan_min_pu - 1e-9)


def test_deterministic_reference_is_screened_exactly() -> None:
    cfg = with_overrides(_cfg("paper-94bus", "projected"), method="deterministic", periods=4)
    full, screened = _pair(cfg)
    assert screened.spec.row_nodes.size < full.spec.row_nodes.size
    np.testing.assert_allclose([p.objective for p in screened.periods],
                               [p.objective for p in full.periods], rtol=1e-9)


def test_plan_voltages_of_every_node_are_lindistflow_of_the_plan() -> None:
    """The plan's voltages (every node, from the sensitivities) equal the LinDistFlow
    recursion of the planned injections on the whole network."""
    cfg = with_overrides(_cfg("paper-38bus", "projected"), periods=3)
    net = load_network(cfg.case)
    data = from_config(cfg, np.random.default_rng(cfg.seed))
    loop = closed_loop(cfg, net, data)
    spec = loop.spec
    for t, period in enumerate(loop.periods):
        plan = period.plan
        p = -np.asarray(spec.load_p_mw[t], dtype=float).copy()
        q = -np.asarray(spec.load_q_mvar[t], dtype=float).copy()
        np.add.at(p, spec.unit_nodes, plan["pg"][0])
        np.add.at(q, spec.unit_nodes, plan["qg"][0])
        np.add.at(p, spec.pv_nodes, spec.pv_forecast_mw[t])
        np.subtract.at(p, spec.station_nodes, spec.ev_demand_pred_mw[t] + plan["pb"][0])
        expect = lindistflow(net.with_loads(np.zeros(net.n_nodes), np.zeros(net.n_nodes)),
                             p, q, v0=spec.v0_pu)
        np.testing.assert_allclose(plan["v"][0], expect[1:], atol=1e-12)
        np.testing.assert_allclose(loop.v[t], expect, atol=1e-12)


def _spec(name: str = "paper-38bus") -> tuple[object, object]:
    cfg = _cfg(name, "projected")
    net = load_network(cfg.case)  # type: ignore[attr-defined]
    data = from_config(cfg, np.random.default_rng(0))
    stage1 = run_stage1(cfg, data)  # type: ignore[arg-type]
    return build_spec(cfg, net, data, stage1.sets), data  # type: ignore[arg-type]


def test_decision_range_contains_every_sampled_decision() -> None:
    """The screen's voltage interval holds the voltage of random decisions in the box."""
    spec, _ = _spec()
    lo, hi = decision_voltage_range(spec)  # type: ignore[arg-type]
    vc = constant_voltages(spec)  # type: ignore[arg-type]
    rng = np.random.default_rng(3)
    mr_g = spec.sensitivity_to(spec.unit_nodes)  # type: ignore[attr-defined]
    mx_g = spec.sensitivity_to(spec.unit_nodes, reactive=True)  # type: ignore[attr-defined]
    mr_s = spec.sensitivity_to(spec.station_nodes)  # type: ignore[attr-defined]
    for _ in range(200):
        t = int(rng.integers(0, spec.n_slots))  # type: ignore[attr-defined]
        pg = rng.uniform(spec.unit_p_min_mw, spec.unit_p_max_mw)  # type: ignore[attr-defined]
        qg = rng.uniform(spec.unit_q_min_mvar, spec.unit_q_max_mvar)  # type: ignore[attr-defined]
        pb = rng.uniform(spec.pb_lo_mw[t], spec.pb_hi_mw[t])  # type: ignore[attr-defined]
        v = vc[t] + mr_g @ pg + mx_g @ qg - mr_s @ pb
        assert np.all(v >= lo[t] - 1e-12)
        assert np.all(v <= hi[t] + 1e-12)


def test_tighter_limits_keep_more_rows_and_none_without_risk() -> None:
    """The screen responds to the limits: a band that the loads alone nearly touch keeps
    rows, a wide band keeps none (and no margins with a tight one keep fewer)."""
    spec, data = _spec()
    sup = data.pv_error_support  # type: ignore[attr-defined]
    base = voltage_rows(spec, sup)  # type: ignore[arg-type]
    b = spec.bounds  # type: ignore[attr-defined]
    band = dataclasses.replace(b, v_lo_pu=np.full_like(b.v_lo_pu, 0.5),
                               v_hi_pu=np.full_like(b.v_hi_pu, 1.5))
    wide = voltage_rows(dataclasses.replace(spec, bounds=band), sup)  # type: ignore[type-var]
    none = voltage_rows(spec, sup, cap=MarginCap.NONE)  # type: ignore[arg-type]
    assert wide.nodes.size == 0
    assert wide.n_screened == wide.n_candidates
    assert 0 < none.nodes.size <= base.nodes.size < base.n_candidates
    assert base.n_screened + base.n_dominated + base.nodes.size == base.n_candidates


def test_dominance_keeps_the_node_nearest_to_the_limit() -> None:
    """A chain from the units' node: every node's path to the units ends at node 1, so all
    share one sensitivity row, and only the end of the chain (the lowest voltage) can
    bind first on the lower side."""
    n = 6  # 0 - 1 - 2 - 3 - 4 - 5, a DG and a PV unit at node 1, loads beyond
    net = Network.from_arrays(np.arange(1, n + 1), [-1, 0, 1, 2, 3, 4], np.r_[0, [0.02] * 5],
                              np.r_[0, [0.01] * 5], [0, 0, .5, .5, .5, .5], [0, 0, .1, .1, .1, .1],
                              base_kv=12.66, base_mva=10.0)
    from wdrmpc.mpc import DGUnits, PlanBounds, Stage2Spec, TreeGrid

    nodes = np.array([0, 1])
    m_r, m_x = net.voltage_sensitivity_to(nodes)
    h = 2
    spec = Stage2Spec(
        grid=TreeGrid.from_network(net), v0_pu=1.0,
        v_min_pu=0.99, v_max_pu=1.1, p_load_mw=net.p_load, q_load_mvar=net.q_load,
        dgs=DGUnits(nodes=np.array([1]), p_min_mw=np.zeros(1), p_max_mw=np.ones(1),
                    q_min_mvar=-np.ones(1), q_max_mvar=np.ones(1), cost_per_mwh=np.ones(1)),
        substation_in_rule=False, substation_cost_per_mwh=1.0, substation_p_min_mw=0.0,
        substation_p_max_mw=10.0, pv_nodes=np.array([1]),
        station_nodes=np.zeros(0, dtype=np.int64), degradation_cost_per_mwh=np.zeros(0),
        dt_h=1.0, horizon=1, demand_multiplier=np.ones(h), pv_forecast_mw=np.zeros((h, 1)),
        ev_demand_pred_mw=np.zeros((h, 0)), price_per_mwh=np.ones(h),
        soc_lo_mwh=np.zeros((h + 1, 0)), soc_hi_mwh=np.zeros((h + 1, 0)),
        pb_lo_mw=np.zeros((h, 0)), pb_hi_mw=np.zeros((h, 0)),
        sensitivity_nodes=nodes, sensitivity_pu_per_mw=m_r, sensitivity_x_pu_per_mvar=m_x,
        bounds=PlanBounds.constant(h, n, unit_lo_mw=np.zeros(1), unit_hi_mw=np.ones(1),
                                   p0_lo_mw=0.0, p0_hi_mw=10.0, v_lo_pu=0.99, v_hi_pu=1.1),
    )
    sup = (np.full((h, 1), -0.2), np.full((h, 1), 0.2))
    rows = voltage_rows(spec, sup)
    assert rows.n_groups == 1
    assert rows.nodes.tolist() == [5]
    assert rows.n_dominated + rows.n_screened == 4
    assert rows.n_dominated >= 1
    # node 4 reaches the lower limit too (it was not screened out): dominance left it out
    lo, _ = decision_voltage_range(spec)
    assert np.any(lo[:, 4] < 0.99)
