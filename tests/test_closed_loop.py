"""Stage 2 and the closed loop: balance, formulations agree, limits, reproducibility."""

from __future__ import annotations

import dataclasses
import json
import re
import warnings

import numpy as np
import pytest

from wdrmpc.config import load_config, with_overrides
from wdrmpc.data import from_config
from wdrmpc.network import lindistflow, load_network
from wdrmpc.runner import run
from wdrmpc.simulation import closed_loop
from wdrmpc.summary import RunSummary

# the per-row target at the paper's radius: what these tests check (the joint target has
# its own tests in test_joint.py)
PAPER = {"target": "individual", "epsilon": 0.001}
SMALL = {"periods": 3, "horizon": 4, "tests": 300, "static_samples": 10, **PAPER}


@pytest.fixture(scope="module")
def net38():
    return load_network("case38si")


def _loop(overrides: dict, net, data_edit=None):
    cfg = with_overrides(load_config("paper-38bus"), **{**PAPER, **overrides})
    data = from_config(cfg, np.random.default_rng(cfg.seed))
    if data_edit is not None:
        data = data_edit(data)
    return cfg, data, closed_loop(cfg, net, data)


def test_plan_satisfies_lindistflow_balance(net38) -> None:
    cfg, data, loop = _loop(SMALL, net38)
    spec = loop.spec
    for t, period in enumerate(loop.periods):
        assert period.status.value == "optimal"
        p = -spec.p_load_mw * spec.demand_multiplier[t]
        q = -spec.q_load_mvar * spec.demand_multiplier[t]
        np.add.at(p, spec.unit_nodes, loop.pg[t])
        np.add.at(q, spec.unit_nodes, loop.qg[t])
        np.add.at(p, spec.pv_nodes, spec.pv_forecast_mw[t])
        np.subtract.at(p, spec.station_nodes, spec.ev_demand_pred_mw[t] + loop.pb[t])
        # the substation balances the rest (LinDistFlow is lossless)
        assert loop.p0[t] == pytest.approx(-p[1:].sum() - p[0], abs=1e-6)
        scaled = net38.with_loads(spec.p_load_mw, spec.q_load_mvar)
        v = lindistflow(scaled, p, q, v0=spec.v0_pu)
        np.testing.assert_allclose(loop.v[t], v, atol=1e-7)
        # the decision rule shares sum to one
        assert loop.alpha[t].sum() == pytest.approx(1.0)


def test_nominal_soc_follows_dynamics_and_tightened_sets(net38) -> None:
    _, _, loop = _loop(SMALL, net38)
    spec, dt = loop.spec, loop.spec.dt_h
    np.testing.assert_allclose(loop.soc[1:], loop.soc[:-1] + dt * loop.pb, atol=1e-9)
    tl = loop.pb.shape[0]
    assert np.all(loop.soc[1:] >= spec.soc_lo_mwh[1: tl + 1] - 1e-9)
    assert np.all(loop.soc[1:] <= spec.soc_hi_mwh[1: tl + 1] + 1e-9)
    assert np.all(loop.pb >= spec.pb_lo_mw[:tl] - 1e-9)
    assert np.all(loop.pb <= spec.pb_hi_mw[:tl] + 1e-9)


def test_projected_matches_lipschitz_per_sample(net38) -> None:
    base = {**SMALL, "epsilon": 0.01}
    _, _, proj = _loop({**base, "formulation": "projected"}, net38)
    _, _, lips = _loop({**base, "formulation": "lipschitz"}, net38)
    for a, b in zip(proj.periods, lips.periods, strict=True):
        # the projection is a convex upper bound: never cheaper, close within its tolerance
        assert a.objective >= b.objective - 1e-6
        assert a.objective == pytest.approx(b.objective, rel=2e-3)
    np.testing.assert_allclose(proj.pg, lips.pg, atol=5e-3)
    np.testing.assert_allclose(proj.pb, lips.pb, atol=5e-3)


def test_epsilon_zero_forms_reduce_to_sample_average(net38) -> None:
    """At radius 0 every DR form is the empirical (SAA) CVaR; exact and Lipschitz coincide."""
    base = {**SMALL, "epsilon": 0.0, "periods": 2, "static_samples": 8}
    _, _, exact = _loop({**base, "formulation": "exact"}, net38)
    _, _, lips = _loop({**base, "formulation": "lipschitz"}, net38)
    for a, b in zip(exact.periods, lips.periods, strict=True):
        assert a.objective == pytest.approx(b.objective, rel=1e-6, abs=1e-6)


def test_no_uncertainty_gives_the_perfect_forecast_solution(net38) -> None:
    def no_uncertainty(data):
        zeros = np.zeros_like(data.pv_errors_train)
        return dataclasses.replace(data, pv_errors_train=zeros,
                                   disturbances_train=np.zeros_like(data.disturbances_train))

    base = {**SMALL, "epsilon": 0.0}
    _, _, wdr = _loop({**base, "formulation": "exact"}, net38, no_uncertainty)
    _, _, det = _loop({**base, "method": "deterministic"}, net38, no_uncertainty)
    for a, b in zip(wdr.periods, det.periods, strict=True):
        assert a.objective == pytest.approx(b.objective, rel=1e-7, abs=1e-7)
    np.testing.assert_allclose(wdr.pb, det.pb, atol=1e-7)


def test_tightening_makes_wdr_no_cheaper_than_normal_mpc(net38) -> None:
    _, _, wdr = _loop({**SMALL, "method": "wdr-mpc"}, net38)
    _, _, normal = _loop({**SMALL, "method": "normal-mpc"}, net38)
    assert wdr.periods[0].objective >= normal.periods[0].objective - 1e-9


def test_same_seed_same_summary(tmp_path) -> None:
    a = run("paper-38bus", **SMALL)
    b = run("paper-38bus", **SMALL)
    strip = lambda s: {k: v for k, v in s.as_dict().items() if k != "timing"}  # noqa: E731
    assert strip(a.summary) == strip(b.summary)
    c = run("paper-38bus", **{**SMALL, "seed": 7})
    assert strip(c.summary) != strip(a.summary)


def test_summary_schema_and_outputs(tmp_path) -> None:
    result = run("paper-38bus", out=tmp_path, **SMALL)
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("case", "method", "formulation", "seed", "n_tests", "reliability", "cost",
                "timing", "config"):
        assert key in summary
    rel = summary["reliability"]
    for key in ("joint", "soc", "charging_power", "generator", "voltage"):
        assert 0.0 <= rel[key] <= 1.0
    assert rel["joint"] <= min(rel[k] for k in ("soc", "charging_power", "generator", "voltage"))
    assert summary["cost"]["total"] == pytest.approx(
        sum(v for k, v in summary["cost"].items() if k != "total"))
    assert summary["timing"]["online_s_per_period"] > 0
    assert summary["config"]["time"]["periods"] == 3
    for name in ("trajectories.nc", "soc.png", "charging_power.png", "power.png"):
        assert (tmp_path / name).stat().st_size > 0
    ds = result.trajectories
    assert set(ds["soc_mwh"].dims) == {"time_edge", "station"}
    assert ds.sizes["node"] == 38


def test_infeasible_period_is_named_and_soft_fallback_applied(net38) -> None:
    """A DG floor above what the network can absorb: the period reports the blocking family.

    The PV units are not curtailable here: their curtailment would take the decision
    rule's share off the DGs (what curtailment is for)."""
    cfg = with_overrides(load_config("paper-38bus"), **SMALL)
    gens = tuple(dataclasses.replace(g, p_min_mw=0.74) for g in cfg.generators)
    pv = tuple(dataclasses.replace(p, curtailable=False) for p in cfg.pv)
    cfg = dataclasses.replace(cfg, generators=gens, pv=pv)
    data = from_config(cfg, np.random.default_rng(0))
    loop = closed_loop(cfg, net38, data)
    soft = [p for p in loop.periods if p.status.value == "soft"]
    assert soft, "the DG margins cannot hold with p_min so close to p_max"
    assert any("generator" in v and "at bus" in v for v in soft[0].violations)


def test_static_method_has_no_feedback_and_one_step_tightening(net38) -> None:
    cfg, data, loop = _loop({**SMALL, "method": "static"}, net38)
    st = cfg.stations[0]
    np.testing.assert_array_equal(loop.stage1.gain, 0.0)
    np.testing.assert_array_equal(loop.stage1.a_cl, 1.0)
    np.testing.assert_allclose(loop.spec.pb_lo_mw, -st.p_discharge_max_mw)
    np.testing.assert_allclose(loop.spec.pb_hi_mw, st.p_charge_max_mw)
    # one-step bound: the SoC tube at step k only covers w(k-1), never more than its support
    w_lo, w_hi = data.disturbance_model.support()
    assert np.all(loop.stage1.hi[1:] <= w_hi + 1e-12)
    assert np.all(loop.stage1.lo[1:] >= w_lo - 1e-12)


def _without_timing(summary: RunSummary) -> dict:
    return {k: v for k, v in summary.as_dict().items() if k != "timing"}


@pytest.mark.parametrize(("formulation", "mode"), [("projected", "re-solved"),
                                                   ("exact", "restored")])
def test_killed_run_resumes_identically(tmp_path, formulation, mode) -> None:
    import json as _json

    small = {**SMALL, "periods": 3, "horizon": 3, "static_samples": 4,
             "formulation": formulation}
    full = run("paper-38bus", out=tmp_path / "full", **small)
    assert full.loop.resumed_from == 0
    # a run killed after its second period: its checkpoint holds two periods
    out = tmp_path / "killed"
    out.mkdir()
    ckpt = _json.loads((tmp_path / "full" / "periods.json").read_text())
    ckpt["periods"] = ckpt["periods"][:2]
    if "basis" in ckpt:  # the basis the killed run had saved after its second period
        killed = run("paper-38bus", out=tmp_path / "two", **{**small, "periods": 2})
        ckpt["basis"] = _json.loads((tmp_path / "two" / "periods.json").read_text())["basis"]
        assert killed.loop.periods[1].objective == full.loop.periods[1].objective
    (out / "periods.json").write_text(_json.dumps(ckpt))
    resumed = run("paper-38bus", out=out, **small)
    assert resumed.loop.resumed_from == 2
    assert resumed.loop.resume_mode == mode
    if mode == "restored":
        assert resumed.loop.periods[0].solve_s == full.loop.periods[0].solve_s
    # the same solves: the same iterations (a cold restart takes hundreds more) and a
    # bit-identical summary, timing aside
    assert ([p.iterations for p in resumed.loop.periods]
            == [p.iterations for p in full.loop.periods])
    assert _without_timing(resumed.summary) == _without_timing(full.summary)
    if mode == "re-solved":  # another configuration ignores the checkpoint, and says so
        with pytest.warns(RuntimeWarning, match="periods.json: written by another config"):
            other = run("paper-38bus", out=out, **{**small, "beta": 0.9})
        assert other.loop.resumed_from == 0



def _periods(n: int) -> list:
    from wdrmpc.mpc import PeriodResult, PeriodStatus

    return [PeriodResult(t0=t, status=PeriodStatus.OPTIMAL, objective=1.0 + t,
                         cost_parts={"total": 1.0 + t}, update_s=0.0, solve_s=0.0, iterations=1,
                         applied={"pb": np.array([0.1 * t]), "soc_next": np.array([0.2])},
                         plan={"v": np.ones((1, 3))}) for t in range(n)]


@pytest.mark.parametrize(("damage", "why"), [
    (lambda p: p.write_text('{"version": 1, "peri'), "unreadable"),
    (lambda p: p.write_text("[1, 2]"), "not a checkpoint"),
    (lambda p: p.write_text(json.dumps({**json.loads(p.read_text()), "version": 99})),
     "format version 99"),
    (lambda p: p.write_text(json.dumps({**json.loads(p.read_text()), "config_hash": "x"})),
     "another configuration"),
    (lambda p: p.write_text(json.dumps({**json.loads(p.read_text()), "periods": [
        {"t0": 0}]})), "malformed period record"),
    (lambda p: p.write_text(json.dumps({**json.loads(p.read_text()), "periods": [
        json.loads(p.read_text())["periods"][1]]})), "are not 0, 1, 2"),
])
def test_an_unusable_checkpoint_is_ignored_with_a_warning(tmp_path, damage, why) -> None:
    from wdrmpc.simulation._checkpoint import load_periods, save_periods

    cfg = with_overrides(load_config("paper-38bus"), **SMALL)
    path = tmp_path / "periods.json"
    save_periods(path, cfg, _periods(2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an intact checkpoint loads without a word
        assert [p.t0 for p in load_periods(path, cfg)] == [0, 1]
        assert load_periods(tmp_path / "missing.json", cfg) == []  # a fresh run: no warning
    damage(path)
    with pytest.warns(RuntimeWarning, match=f"checkpoint {re.escape(str(path))}: .*{why}"):
        assert load_periods(path, cfg) == []


def test_grid_without_charging_stations_runs(tmp_path) -> None:
    cfg = load_config("paper-38bus")
    no_ev = dataclasses.replace(cfg, stations=())
    res = run(no_ev, out=tmp_path, periods=2, horizon=3, tests=50, rounds=1,
              static_samples=6, **PAPER)
    assert res.loop.pb.shape == (2, 0)
    assert not res.summary.periods.soft
    assert res.summary.reliability.soc == 1.0
    assert res.summary.cost.charging == 0.0
    assert (tmp_path / "power.png").is_file()
    assert not (tmp_path / "soc.png").exists()  # no station, no SoC figure


def test_grid_without_pv_runs_with_zero_margins() -> None:
    cfg = load_config("paper-38bus")
    no_pv = dataclasses.replace(cfg, pv=())
    res = run(no_pv, periods=2, horizon=3, tests=50, rounds=1, static_samples=6, **PAPER)
    assert not res.summary.periods.soft
    # no static uncertainty: the DR-CVaR margins vanish, so the generators and voltages
    # hold in every realisation
    for p in res.loop.periods:
        for key in ("uV", "dV", "uG", "dG"):
            assert np.all(p.plan[key] == 0.0)
    assert res.summary.reliability.generator == 1.0


def test_ac_violations_the_plan_does_not_see_are_named(tmp_path) -> None:
    """case33bw without an AC-loss margin: LinDistFlow holds, AC does not; the run says so
    and suggests the margin (the user guide's feeder uses 0.006 p.u.)."""
    toml = tmp_path / "feeder.toml"
    toml.write_text(
        'case = "case33bw"\n[time]\nstart_hour = 8\nperiods = 3\nhorizon = 4\n'
        "[grid]\nload_scale = 0.9\n[[generators]]\nbus = 18\n[[generators]]\nbus = 33\n"
        "[[pv]]\nbus = 6\n[[stations]]\nbus = 10\n", encoding="utf-8")
    with pytest.warns(UserWarning, match="raise it to about 0.006"):
        res = run(str(toml), tests=200, rounds=1, ac_scenarios=200, **PAPER)
    ac = res.summary.ac
    assert ac.reliability_ac < ac.reliability_lin
    assert "voltage_margin_pu" in ac.warning
