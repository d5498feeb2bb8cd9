"""The ``thermal`` family: branch ratings from the sources, the inscribed octagon, its rows
in the stage-2 LP against an independent cvxpy formulation, the plan it gives, the
evaluation's two paths and the AC check's loading (FORMULATION section 11)."""

from __future__ import annotations

import dataclasses
import functools
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from wdrmpc.config import load_config, with_overrides
from wdrmpc.data import from_config
from wdrmpc.errors import ConfigError, NetworkValidationError
from wdrmpc.evaluation import ac_validate, fast_violations, realise, violations
from wdrmpc.families import POLYGON_GAP, THERMAL, branch_ratings, present_names
from wdrmpc.mpc import (
    PeriodStatus,
    Stage2Model,
    TreeSource,
    build_dr,
    build_spec,
    feedback_margins,
    place_rows,
    run_stage1,
)
from wdrmpc.network import Network, ac_power_flow, from_pandapower, load_network
from wdrmpc.simulation import closed_loop

sys.path.insert(0, str(Path(__file__).resolve().parent))
from stage2_reference import reference_stage2  # noqa: E402

_CASE = """function mpc = tiny
mpc.version = '2';
mpc.baseMVA = 10;
mpc.bus = [
    1 3 0 0 0 0 1 1 0 12.66 1 1.1 0.9;
    2 1 1.0 0.5 0 0 1 1 0 12.66 1 1.1 0.9;
    3 1 0.5 0.2 0 0 1 1 0 12.66 1 1.1 0.9;
];
mpc.gen = [1 0 0 10 -10 1 10 1 10 0];
mpc.branch = [
    1 2 0.01 0.02 0 {rate} 0 0 0 0 1 -360 360;
    2 3 0.01 0.02 0 0 0 0 0 0 1 -360 360;
];
"""


def _tiny(tmp_path: Path, rate: str) -> Path:
    path = tmp_path / "tiny.m"
    path.write_text(_CASE.format(rate=rate), encoding="utf-8")
    return path


def test_ratings_from_matpower_rate_a_zero_is_unrated(tmp_path: Path) -> None:
    net = load_network(str(_tiny(tmp_path, "4.5")))
    np.testing.assert_array_equal(np.isnan(net.rating_mva), [True, False, True])
    assert net.rating_mva[1] == 4.5
    assert net.rated
    assert not load_network("case38si").rated  # the built-in cases: rateA = 0 everywhere
    assert not load_network("case94pi").rated
    with pytest.raises(NetworkValidationError, match=r"line 1-2 \(branch row 1\) has rating -2"):
        load_network(str(_tiny(tmp_path, "-2")))


def test_ratings_from_pandapower_lines_and_transformers() -> None:
    pp = pytest.importorskip("pandapower")
    pnet = pp.create_empty_network(sn_mva=1.0)
    hv, lv, b2 = (pp.create_bus(pnet, vn_kv=kv) for kv in (110.0, 20.0, 20.0))
    pp.create_ext_grid(pnet, hv)
    pp.create_transformer_from_parameters(pnet, hv, lv, sn_mva=25.0, vn_hv_kv=110.0,
                                          vn_lv_kv=20.0, vkr_percent=0.4, vk_percent=12.0,
                                          pfe_kw=0.0, i0_percent=0.0)
    pp.create_line_from_parameters(pnet, lv, b2, length_km=2.0, r_ohm_per_km=0.2,
                                   x_ohm_per_km=0.3, c_nf_per_km=0.0, max_i_ka=0.3,
                                   parallel=2)
    pp.create_load(pnet, b2, p_mw=1.0, q_mvar=0.2)
    net = from_pandapower(pnet)
    node = {int(b): k for k, b in enumerate(net.bus_ids)}
    assert net.rating_mva[node[lv]] == pytest.approx(25.0)
    # S = sqrt(3) vn max_i_ka per line, two in parallel
    assert net.rating_mva[node[b2]] == pytest.approx(2 * np.sqrt(3) * 20.0 * 0.3)
    with pytest.raises(NetworkValidationError, match="feeding bus 2.*rating -1"):
        Network.from_arrays([0, 1, 2], [-1, 0, 1], [0, 0.01, 0.01], [0, 0.01, 0.01],
                            [0, 1, 1], [0, 0, 0], base_kv=20.0, base_mva=1.0,
                            rating_mva=[np.nan, 3.0, -1.0])


def test_the_grid_settings_scale_and_default_the_ratings(tmp_path: Path) -> None:
    net = load_network(str(_tiny(tmp_path, "4.5")))
    grid = load_config("paper-38bus").grid
    s = branch_ratings(net, dataclasses.replace(grid, thermal_rating_scale=0.5,
                                                thermal_default_mva=2.0))
    np.testing.assert_allclose(s[1:], [2.25, 2.0])
    assert np.isnan(branch_ratings(net, grid)[2])
    with pytest.raises(ConfigError, match="thermal_default_mva = -1.0 must be > 0 MVA"):
        dataclasses.replace(grid, thermal_default_mva=-1.0)
    # grid.thermal = false: no rows, whatever the ratings
    tree = TreeSource(net)
    assert [r.family for r in place_rows(tree, grid, net.n_nodes)] == ["thermal"]
    assert place_rows(tree, dataclasses.replace(grid, thermal=False), net.n_nodes) == ()
    with pytest.raises(ConfigError, match="grid.thermal = 1 must be true or false"):
        dataclasses.replace(grid, thermal=1)


def test_the_octagon_is_inside_the_circle_and_gives_up_at_most_7_6_percent(
        tmp_path: Path) -> None:
    """The family's rows on a one-branch grid: a flow inside the rows' plan interval (in
    MVA, and so every placed reading within the voltage rows' band) never exceeds the
    rating, one within ``cos(pi/8)`` of it always holds, and at each side's midpoint the
    octagon gives up exactly 7.6 %."""
    net = load_network(str(_tiny(tmp_path, "4.5")))
    grid = load_config("paper-38bus").grid
    source = TreeSource(net)
    rows = THERMAL.declare(source, grid)  # type: ignore[misc]
    assert rows is not None
    assert rows.limit.tolist() == [4.5]
    np.testing.assert_array_equal(rows.margin, 0.0)  # the octagon is the plan's
    (ro,) = place_rows(source, grid, net.n_nodes)
    assert ro.nodes.tolist() == [3, 4, 5, 6]
    lo, hi = grid.v_min_pu + grid.voltage_margin_pu, grid.v_max_pu - grid.voltage_margin_pu
    assert POLYGON_GAP == pytest.approx(1 - np.cos(np.pi / 8))
    assert 0.076 < POLYGON_GAP < 0.077
    angle = np.linspace(0.0, 2 * np.pi, 2001)
    none = np.zeros((angle.size, 3))
    for radius in np.linspace(0.2, 1.2, 26) * 4.5:
        p, q = radius * np.cos(angle), radius * np.sin(angle)
        inj_p = np.zeros((angle.size, 3))
        inj_q = np.zeros((angle.size, 3))
        inj_p[:, 2], inj_q[:, 2] = -p, -q  # drawn at bus 3: the flow into bus 2 is (p, q)
        x = rows.values(none, inj_p, inj_q)[:, :4]  # branch 1-2's four rows, MVA
        inside = ((x >= rows.lo[:4] - 1e-12) & (x <= rows.hi[:4] + 1e-12)).all(axis=1)
        r = ro.readings(none, inj_p, inj_q)[:, :4]  # as the LP holds them
        in_band = ((r >= lo - 1e-12) & (r <= hi + 1e-12)).all(axis=1)
        np.testing.assert_array_equal(inside, in_band)
        np.testing.assert_allclose(ro.unit_values(r.T).T, x, atol=1e-12)
        if radius <= 4.5 * np.cos(np.pi / 8) - 1e-9:
            assert inside.all()
        if radius > 4.5 + 1e-9:
            assert not inside.any()
        # the circle measure reads the flow back exactly
        np.testing.assert_allclose(THERMAL.judge(rows, x.T)[0], radius - 4.5,  # type: ignore[misc]
                                   atol=1e-9)
        np.testing.assert_allclose(THERMAL.measure(ro, r.T)[0], radius - 4.5,  # type: ignore[misc]
                                   atol=1e-9)
    mid = np.pi / 8  # a side's midpoint: the octagon's inner radius
    p, q = 4.5 * np.cos(mid) * 1.0001, 4.5 * np.sin(mid) * 1.0001
    x = rows.values(np.zeros(3), np.array([0.0, 0.0, -p]), np.array([0.0, 0.0, -q]))[:4]
    assert not ((x >= rows.lo[:4]) & (x <= rows.hi[:4])).all()


# ---------------------------------------------------------------- the LP against cvxpy
SMALL = {"horizon": 3, "periods": 2, "static_samples": 8, "dynamic_samples": 200,
         "target": "individual", "epsilon": 0.001, "formulation": "lipschitz"}
_RATING = 1.6  # MVA, every branch: the head of the 38-bus feeder binds at 17:00


@functools.cache
def _small(rating: float | None) -> tuple[Any, Any, Any, Any]:
    cfg = with_overrides(load_config("paper-38bus"), **SMALL)
    cfg = dataclasses.replace(
        cfg, time=dataclasses.replace(cfg.time, start_hour=17),
        grid=dataclasses.replace(cfg.grid, substation_cost_per_mwh=20.0, v_min_pu=0.96,
                                 load_scale=0.9, thermal_default_mva=rating))
    net = load_network(cfg.case)
    data = from_config(cfg, np.random.default_rng(cfg.seed))
    return cfg, net, data, run_stage1(cfg, data)


def _reference(rating: float | None, t0: int, soc: np.ndarray) -> float:
    cfg, net, data, s1 = _small(rating)
    thermal = None if rating is None else {j: rating for j in range(1, net.n_nodes)}
    return reference_stage2(cfg, net, data, s1.sets, t0, soc, form="lipschitz",
                            feedback=s1, thermal=thermal).objective


def test_the_rows_match_an_independent_cvxpy_formulation() -> None:
    cfg, net, data, s1 = _small(_RATING)
    spec = feedback_margins(build_spec(cfg, net, data, s1.sets), s1)
    assert "thermal" in present_names(spec)
    assert spec.n_nodes == net.n_nodes + 4 * (net.n_nodes - 1)
    model = Stage2Model(spec, build_dr(cfg, spec, data))
    soc = np.array([s.soc_init_mwh for s in cfg.stations])
    for t0 in range(cfg.time.periods):
        res = model.solve(t0, soc)
        assert res.status is PeriodStatus.OPTIMAL
        ref = _reference(_RATING, t0, soc)
        assert abs(res.objective - ref) <= 1e-6 * max(abs(ref), 1.0), (t0, res.objective, ref)
        if t0 == 0:  # the rows bind: without them the optimum is cheaper
            assert _reference(None, t0, soc) < ref * (1 - 1e-4)
        soc = res.applied["soc_next"]


# ---------------------------------------------------------------- closed loops
@functools.cache
def _loop(rating: float | None, method: str = "wdr-mpc") -> Any:
    cfg = with_overrides(load_config("paper-38bus"), periods=6, static_samples=20,
                         dynamic_samples=200, target="individual", epsilon=0.001,
                         method=method)
    cfg = dataclasses.replace(cfg, grid=dataclasses.replace(cfg.grid,
                                                            thermal_default_mva=rating))
    net = load_network(cfg.case)
    data = from_config(cfg, np.random.default_rng(cfg.seed))
    return closed_loop(cfg, net, data), data, net


def _plan_flows(loop: Any, net: Network) -> np.ndarray:
    """``(Tl, n)`` the plan's apparent power into each node (MVA), from its injections:
    the lossless sum of the consumption below, written out here."""
    spec = loop.spec
    tl = loop.pg.shape[0]
    p = -np.asarray(spec.load_p_mw)[:tl, :net.n_nodes]
    np.add.at(p.T, spec.unit_nodes, loop.pg.T)
    np.add.at(p.T, spec.pv_nodes, spec.pv_forecast_mw[:tl].T)
    np.subtract.at(p.T, spec.station_nodes, (spec.ev_demand_pred_mw[:tl] + loop.pb).T)
    q = -np.asarray(spec.load_q_mvar)[:tl, :net.n_nodes]
    np.add.at(q.T, spec.unit_nodes, loop.qg.T)
    below = net.path_matrix()  # (n - 1, n)
    return np.hstack([np.zeros((tl, 1)), np.hypot(p @ below.T, q @ below.T)])


def test_the_plan_keeps_the_rating_the_unconstrained_plan_exceeds() -> None:
    rating = 1.5
    free, _, net = _loop(None)
    held, data, _ = _loop(rating)
    assert "thermal" not in present_names(free.spec)
    assert _plan_flows(free, net)[:, 1].max() > rating * 1.05  # the head branch
    flows = _plan_flows(held, net)
    assert flows.max() <= rating * (1 + 1e-6)
    # the model's own readout agrees with the flows written out above
    ro = THERMAL.readout_of(held.spec)
    assert ro is not None
    rows = np.asarray(held.v)[:, ro.nodes].T
    np.testing.assert_allclose(THERMAL.measure(ro, rows).T + ro.limit,  # type: ignore[misc]
                               flows[:, 1:], atol=1e-9)
    assert all(r.status is PeriodStatus.OPTIMAL for r in held.periods)
    # the plan moved to hold it: here the DGs' reactive power, which costs nothing, so the
    # head branch's apparent power falls at the same cost
    assert np.abs(held.qg - free.qg).max() > 1e-3


def test_the_fast_evaluation_equals_the_plain_one_with_thermal_violations() -> None:
    loop, data, _ = _loop(1.5, "deterministic")  # no margins: the ratings are exceeded
    rng = np.random.default_rng(5)
    n = 400
    w = data.disturbance_model.sample(rng, n)
    xi = np.asarray(data.pv_errors_test)[rng.integers(0, len(data.pv_errors_test), n)]
    plain = violations(loop, realise(loop, w, xi))
    fast = fast_violations(loop, w, xi)
    assert set(plain) == set(fast)
    assert "thermal" in plain
    assert (plain["thermal"] > 1e-7).any()  # some realisations exceed a rating
    for k in plain:
        np.testing.assert_allclose(fast[k], plain[k], atol=1e-9, err_msg=k)


def test_the_ac_check_reports_the_branches_loading() -> None:
    loop, data, net = _loop(1.5)
    ac = ac_validate(loop, data, net, n_scenarios=40, rng=3)
    assert ac.max_loading is not None
    assert ac.max_loading_lin is not None
    # the plan holds the octagon under LinDistFlow; AC adds the losses to the flow
    assert ac.max_loading_lin <= 1.0 + 1e-6
    assert ac.max_loading > ac.max_loading_lin
    assert 0.0 <= ac.overloaded_share <= 1.0
    assert ac.overloaded_share_lin == 0.0
    free, data_f, net_f = _loop(None)
    plain = ac_validate(free, data_f, net_f, n_scenarios=40, rng=3).as_dict()
    assert "max_loading" not in plain  # no rating: the AC check's keys as before


def test_power_grid_model_branch_flows_are_the_sending_end_power() -> None:
    """One line feeding a load: the larger end's apparent power is the load's plus the
    line's losses ``|I|^2 (r + j x)``, which the AC voltages give back."""
    net = Network.from_arrays([1, 2], [-1, 0], [0, 0.02], [0, 0.04], [0, 0], [0, 0],
                              base_kv=12.66, base_mva=1.0, rating_mva=[np.nan, 2.0])
    p, q = np.array([0.0, -1.5]), np.array([0.0, -0.5])
    v, s = ac_power_flow(net, p, q, branch_flows=True, tolerance=1e-12)
    i2 = (1.5**2 + 0.5**2) / v[1] ** 2  # p.u. on 1 MVA
    want = abs(complex(1.5 + i2 * 0.02, 0.5 + i2 * 0.04))
    assert s[1] == pytest.approx(want, rel=1e-6)
    assert s[0] == 0.0
