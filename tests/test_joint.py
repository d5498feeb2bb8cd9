"""The joint target: per-row DR levels, risk allocation, the union-bound calibration."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wdrmpc.config import Allocation, Reformulation
from wdrmpc.dro import kappa, worst_case_cvar
from wdrmpc.dro._allocation import RiskAllocation, iterative_update
from wdrmpc.dro._level_cvar import (
    Exact1D,
    cvar_levels_1d,
    empirical_cvar_levels,
    lipschitz_levels,
    smallest_budget,
)


# ---------------------------------------------------------------- per-row levels
def _esfahani_kuhn_cvar(x: np.ndarray, beta: float, eps: float, hi: float) -> float:
    """``sup CVaR_beta`` over the W1 ball (support ``x <= hi``) as the Esfahani-Kuhn LP
    (Cor. 5.1) of the two-piece loss ``max(0, x - w)``, written plainly in cvxpy."""
    import cvxpy as cp

    n = x.size
    w, lam = cp.Variable(), cp.Variable(nonneg=True)
    s = cp.Variable(n)
    g0, g1 = cp.Variable(n, nonneg=True), cp.Variable(n, nonneg=True)
    gap = hi - x
    cons = [cp.multiply(g0, gap) <= s,  # piece 0: a = 0, b = 0
            x - w + cp.multiply(g1, gap) <= s,  # piece 1: a = 1, b = -w
            cp.abs(g0) <= lam, cp.abs(g1 - 1) <= lam]
    prob = cp.Problem(cp.Minimize(w + (lam * eps + cp.sum(s) / n) / (1 - beta)), cons)
    prob.solve(solver=cp.CLARABEL)
    return float(prob.value)


def test_levels_match_the_esfahani_kuhn_lp() -> None:
    """The closed-form support-aware worst case at per-column levels against the LP."""
    rng = np.random.default_rng(0)
    x = rng.normal(size=(40, 3))
    hi = 3.0
    for beta in (0.5, 0.9, 0.99):
        d = np.full(3, 1 - beta)
        got = cvar_levels_1d(x, d, 0.02, np.full(3, hi))
        want = [_esfahani_kuhn_cvar(x[:, j], beta, 0.02, hi) for j in range(3)]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)


def test_levels_are_monotone_and_saturate_at_the_support() -> None:
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, size=(30, 1))
    deltas = np.array([0.0, 1e-6, 1e-4, 1e-3, 0.01, 0.05, 0.2, 0.5])
    vals = Exact1D(np.repeat(x, deltas.size, axis=1), 0.01, 1.0).value(deltas)
    assert vals[0] == 1.0  # delta = 0: the support's end
    assert np.all(np.diff(vals) <= 1e-12)  # a lower level never certifies less
    assert vals[1] == pytest.approx(1.0)  # a tiny budget saturates at the support
    assert vals[-1] < 1.0
    # the Lipschitz bound blows up where the support-aware one saturates
    lip = lipschitz_levels(np.repeat(x.T, deltas.size, axis=0), deltas, 0.01)
    assert np.all(lip[1:] >= vals[1:] - 1e-12)
    assert lip[1] > 100.0


def test_total_error_rows_are_exact_in_one_dimension() -> None:
    """For c = +-1 the multivariate Esfahani-Kuhn LP equals the 1-D value of the total."""
    rng = np.random.default_rng(2)
    xi = rng.uniform(-0.2, 0.1, size=(25, 3))
    lo, hi = np.full(3, -0.3), np.full(3, 0.2)
    for beta in (0.9, 0.97):
        lp = worst_case_cvar(xi, np.ones(3), beta, 0.01, support=(lo, hi),
                             method=Reformulation.EXACT)
        one = cvar_levels_1d(xi.sum(axis=1)[:, None], np.array([1 - beta]), 0.01,
                             np.array([hi.sum()]))[0]
        assert one == pytest.approx(lp, rel=1e-7, abs=1e-9)
        kp, _ = kappa(xi, beta, 0.01, support=(lo, hi), method=Reformulation.EXACT)
        assert one == pytest.approx(kp, rel=1e-7, abs=1e-9)


def test_smallest_budget_is_the_smallest_that_fits() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=(50, 5))
    ex = Exact1D(x, 0.01, np.full(5, 4.0))
    margin = np.array([10.0, 2.2, 1.9, 1.5, -3.0])
    cap = np.full(5, 0.2)
    d = smallest_budget(ex.value, margin, cap)
    assert d[0] == 0.0  # holds over the whole support: no budget
    assert d[-1] == cap[-1]  # cannot fit: active at its cap
    inner = (d > 0) & (d < cap)
    assert inner.any()
    assert np.all(ex.value(d)[inner] <= margin[inner] + 1e-12)
    assert np.all(ex.value(d * 0.98)[inner] > margin[inner])


def test_empirical_levels_zero_budget_is_the_max() -> None:
    v = np.array([[1.0, 5.0, 3.0], [2.0, 2.0, -1.0]])
    np.testing.assert_allclose(empirical_cvar_levels(v, np.zeros(2)), [5.0, 2.0])
    np.testing.assert_allclose(empirical_cvar_levels(v, np.ones(2)), v.mean(axis=1))


# ---------------------------------------------------------------- allocation
def test_allocated_rows_hold_jointly_on_an_analytic_case() -> None:
    """Independent U(-1, 1) losses: the joint violation probability, computed exactly from
    the certified margins, is at most 1 - beta for any allocation summing to it."""
    rng = np.random.default_rng(4)
    m, n, beta = 6, 4000, 0.9
    x = rng.uniform(-1, 1, size=(n, m))
    for d in (np.full(m, (1 - beta) / m), rng.dirichlet(np.ones(m)) * (1 - beta)):
        margin = cvar_levels_1d(x, d, 0.005, np.ones(m))
        p_row = np.clip((1 - margin) / 2, 0, 1)  # exact P(X_i > margin_i)
        p_joint = 1 - np.prod(1 - p_row)
        assert p_joint <= 1 - beta
        assert np.all(p_row <= d + 1e-12)


def _alloc(d: float = 0.01) -> RiskAllocation:
    return RiskAllocation.uniform(0.05, slots=4, periods=3, voltage_rows=2, gens=2, stations=1)


def test_uniform_bonferroni_spends_the_budget_on_applied_rows_only() -> None:
    a = _alloc()
    assert a.total() == pytest.approx(0.05)
    assert sum(a.by_family().values()) == pytest.approx(0.05)
    assert sum(a.by_period()) == pytest.approx(0.05)
    assert np.all(a.e_up[0] == 0)  # e(0) = 0 is known


def test_bonferroni_skips_rows_that_cannot_be_violated() -> None:
    night = np.array([True, False, True, True])  # slot 1: the PV support is a point
    a = RiskAllocation.uniform(0.05, slots=4, periods=3, voltage_rows=2, gens=2, stations=1,
                               uncertain_slot=night)
    assert a.total() == pytest.approx(0.05)
    assert np.all(a.v_up[1] == 0)
    assert np.all(a.g_lo[1] == 0)
    assert np.all(a.v_up[0] > 0)
    # 2 uncertain applied slots x 8 static rows + 3 errors x 2 sides
    assert a.v_up[0, 0] == pytest.approx(0.05 / (2 * 8 + 6))


def test_iterative_update_moves_budget_to_active_rows() -> None:
    a = _alloc()
    used = dataclasses.replace(a, v_up=np.zeros_like(a.v_up), v_lo=np.zeros_like(a.v_lo),
                               g_lo=np.zeros_like(a.g_lo), e_up=np.zeros_like(a.e_up),
                               e_lo=np.zeros_like(a.e_lo))  # only g_up uses its budget
    new, n_active = iterative_update(a, used, 0.05)
    assert n_active == a.applied("g_up").size
    assert new.total() == pytest.approx(0.05)
    assert np.all(new.applied("g_up") > a.applied("g_up"))
    assert np.all(new.applied("v_up") < a.applied("v_up"))
    # the tail beyond the run copies the last applied slot
    np.testing.assert_allclose(new.g_up[3], new.g_up[2])


# ---------------------------------------------------------------- the planner
@pytest.fixture(scope="module")
def short_38():
    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.data import from_config
    from wdrmpc.network import load_network

    cfg = with_overrides(load_config("paper-38bus"), periods=4, horizon=4, epsilon=2e-4)
    net = load_network(cfg.case)
    data = from_config(cfg, np.random.default_rng(cfg.seed))
    return cfg, net, data


def test_allocation_spends_at_most_the_budget_and_never_exceeds_the_box(short_38) -> None:
    from wdrmpc.joint import JointPlanner

    cfg, net, data = short_38
    planner = JointPlanner(cfg, net, data)
    plan = planner.allocate(2e-4, max_iter=6)
    robust = planner.allocate(2e-4, method=Allocation.ROBUST)
    cost = plan.loop.applied_cost()["total"]
    assert cost <= robust.loop.applied_cost()["total"] + 1e-9
    assert plan.allocation.total() <= 1 - cfg.risk.beta + 1e-12


def test_reconfigure_equals_a_fresh_model(short_38) -> None:
    from wdrmpc.joint import JointPlanner
    from wdrmpc.mpc import Stage2Model

    cfg, net, data = short_38
    planner = JointPlanner(cfg, net, data)
    planner.run(planner.uniform(0.05), 2e-4)  # the model now holds another allocation
    target = planner.robust()
    prep = planner.problem(target, 5e-4)  # reconfigured in place
    warm = prep.model.solve(0, np.array([cfg.stations[0].soc_init_mwh]))
    dr = prep.model.dr
    fresh = Stage2Model(prep.spec, dr).solve(0, np.array([cfg.stations[0].soc_init_mwh]))
    assert warm.objective == pytest.approx(fresh.objective, rel=1e-9)
    np.testing.assert_allclose(warm.applied["pg"], fresh.applied["pg"], atol=1e-7)


def test_tube_at_uniform_levels_is_the_wdr_tube(short_38) -> None:
    from wdrmpc.joint import JointPlanner
    from wdrmpc.mpc import run_stage1
    from wdrmpc.tube._level_tubes import tube_at_levels

    cfg, net, data = short_38
    planner = JointPlanner(cfg, net, data)
    ref = run_stage1(cfg, data)  # exact WDR tube at beta, radius 2e-4
    d = np.full_like(ref.lo, 1 - cfg.risk.beta)
    st = cfg.stations
    got = tube_at_levels(planner.base_stage1, data.disturbances_train,
                         data.disturbance_model.support(), d, d, 2e-4,
                         soc_min=[s.soc_min_mwh for s in st], soc_max=[s.capacity_mwh for s in st],
                         p_ch_max=[s.p_charge_max_mw for s in st],
                         p_dch_max=[s.p_discharge_max_mw for s in st])
    np.testing.assert_allclose(got.hi, ref.hi, atol=1e-12)
    np.testing.assert_allclose(got.lo, ref.lo, atol=1e-12)


def test_calibration_never_reads_the_test_days(short_38) -> None:
    from wdrmpc.joint import JointPlanner, calibrate_radius

    cfg, net, data = short_38
    a = calibrate_radius(JointPlanner(cfg, net, data), beta=0.95, folds=3, max_doublings=3)
    other = dataclasses.replace(data, pv_errors_test=np.full_like(data.pv_errors_test, 7.0))
    b = calibrate_radius(JointPlanner(cfg, net, other), beta=0.95, folds=3, max_doublings=3)
    assert a.epsilon == b.epsilon
    assert a.estimates == b.estimates
    assert a.candidates[0] == a.floor


def test_substation_counts_in_joint_when_its_limits_are_finite(short_38) -> None:
    from wdrmpc.families import counted_names
    from wdrmpc.joint import JointPlanner

    cfg, net, data = short_38
    planner = JointPlanner(cfg, net, data)
    loop = planner.run(planner.robust(), 2e-4)
    assert "substation" in counted_names(loop.spec)
    free = dataclasses.replace(loop.spec, substation_p_min_mw=-np.inf,
                               substation_p_max_mw=np.inf)
    assert "substation" not in counted_names(free)


# ---------------------------------------------------------------- configuration
def test_config_targets_and_auto_radius() -> None:
    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.errors import ConfigError

    cfg = load_config("paper-38bus")
    assert cfg.risk.target == "joint"
    assert cfg.risk.auto_epsilon
    # every method and form runs under the joint target; the union bound only with WDR-MPC
    assert with_overrides(cfg, formulation="exact").risk.target == "joint"
    assert with_overrides(cfg, method="saa-mpc").risk.target == "joint"
    with pytest.raises(ConfigError, match="risk.allocation = 'conformal'"):
        with_overrides(cfg, method="saa-mpc", allocation="iterative")
    with pytest.raises(ConfigError, match="joint target"):
        with_overrides(cfg, target="individual")  # auto radius without the joint target
    ok = with_overrides(cfg, target="individual", epsilon=0.001, method="saa-mpc")
    assert ok.risk.radius == 0.001
    with pytest.raises(ConfigError, match="risk.target"):
        with_overrides(cfg, target="both")
    with pytest.raises(ConfigError, match="resolved"):
        _ = cfg.risk.radius


def test_individual_target_keeps_the_paper_run() -> None:
    """The per-row target at the paper's radius is today's run (docs/formulation.md)."""
    import wdrmpc

    r = wdrmpc.run("paper-38bus", target="individual", epsilon=0.001, tests=200, rounds=1)
    assert r.summary.risk.target == "individual"
    assert r.summary.cost.total == pytest.approx(1027.8905711577281, rel=1e-9)


def test_a_tube_that_cannot_fit_the_joint_budget_is_named() -> None:
    """The union bound leaves the Poisson tube of the 38-bus battery too little budget."""
    import wdrmpc
    from wdrmpc.errors import TubeError

    with pytest.raises(TubeError, match="joint target cannot fit the tube of station at bus 2"):
        wdrmpc.run("paper-38bus", periods=1, horizon=2, tests=10, rounds=1, ev_model="poisson",
                   epsilon=0.002, beta=0.9, allocation="iterative")


def test_a_battery_too_small_for_its_per_row_tube_is_named() -> None:
    """Under the conformal calibration each tube side keeps the level 1 - beta; a battery
    whose tube does not fit even then is a TubeError naming the station and the fix."""
    import dataclasses

    import wdrmpc
    from wdrmpc.config import load_config
    from wdrmpc.errors import TubeError

    cfg = load_config("paper-38bus")
    small = dataclasses.replace(cfg, stations=tuple(
        dataclasses.replace(s, capacity_mwh=0.04, soc_init_mwh=0.02) for s in cfg.stations))
    with pytest.raises(TubeError, match="station at bus 2.*larger battery"):
        wdrmpc.run(small, periods=2, horizon=3, tests=10, rounds=1, ac_scenarios=0)


def test_level_cuts_stay_finite_at_zero_budget() -> None:
    """A row released to zero budget whose reference point has ``c = 0`` (Lipschitz finite
    there, infinite elsewhere on the grid) gets the robust function's finite cuts."""
    from wdrmpc.mpc._level_dr import build_level_dr, level_grid

    rng = np.random.default_rng(5)
    m_rule = np.array([[0.01, 0.03], [0.02, 0.02]])  # node 1: one point (degenerate)
    m_res = np.array([[0.02], [0.02]])  # node 0's kink inside its interval
    samples = rng.uniform(-0.1, 0.05, size=(20, 2, 1))
    support = (np.full((2, 1), -0.2), np.full((2, 1), 0.1))
    alloc = RiskAllocation.zero(slots=2, periods=2, voltage_rows=2, gens=2, stations=0)
    grid = level_grid(m_rule, m_res)
    dr = build_level_dr(m_rule=m_rule, m_res=m_res, samples=samples, support=support,
                        epsilon=0.01, allocation=alloc, n_gen=2, grid=grid,
                        m_ref=np.full((2, 2), 0.02))  # c = 0 at the reference point
    for a in (dr.up_slope, dr.up_intercept, dr.lo_slope, dr.lo_intercept):
        assert np.all(np.isfinite(a))
    # the robust function over the box at node 0: max over xi of (0.02 - m) xi
    m = grid[0]
    rob = np.maximum((0.02 - m) * -0.2, (0.02 - m) * 0.1)
    cuts = np.max(dr.up_slope[0, 0][None, :] * m[:, None] + dr.up_intercept[0, 0][None, :],
                  axis=1)
    np.testing.assert_allclose(cuts, rob, atol=1e-12)


def test_a_target_the_data_cannot_support_warns_with_the_numbers(monkeypatch) -> None:
    """Union bound: if no radius's held-out estimate reaches beta, the run says so.

    The held-out check is made to fail every pair (as a history too short or too unlike
    its own held-out days would), with one candidate radius only."""
    import wdrmpc
    from wdrmpc.joint import _target, _union

    real = _union.calibrate_radius
    monkeypatch.setattr(_union, "clean_pairs", lambda loop, xi, w: (0, xi.shape[0]))
    monkeypatch.setattr(_target, "calibrate_radius",
                        lambda planner, **kw: real(planner, **{**kw, "max_doublings": 0}))
    with pytest.warns(UserWarning, match="cannot support beta = 0.95"):
        r = wdrmpc.run("paper-38bus", periods=2, horizon=3, tests=50, rounds=1, ac_scenarios=0,
                       allocation="iterative")
    risk = r.summary.risk
    assert risk.calibration["reached"] is False
    assert risk.estimate_joint == 0.0
    assert "held-out pairs" in risk.warning


def test_a_knob_the_data_cannot_support_ends_at_the_box_with_the_numbers(monkeypatch) -> None:
    """Conformal: when every candidate, the box included, fails the calibration days, the
    run uses the box, certifies nothing, and the summary and the warning say why, with
    the numbers (the box is scored like every candidate: issue #34, item 4)."""
    import wdrmpc
    from wdrmpc.joint import _conformal

    monkeypatch.setattr(_conformal, "_day_losses",
                        lambda loop, xi, w, blocks, tally=None: np.ones(len(blocks)))
    with pytest.warns(UserWarning, match="support box schedule: no candidate can be "
                                         "certified: even the box fails the test"):
        r = wdrmpc.run("paper-38bus", periods=2, horizon=3, tests=50, rounds=1, ac_scenarios=0)
    risk = r.summary.risk
    assert risk.box is True
    assert risk.level_used == 0.0
    cal = risk.calibration
    assert cal["losses"][0] == 1.0
    assert cal["certified"] is False
    assert cal["promise"].startswith("no guarantee")
    assert "0.0025" in risk.warning  # the loss 20 calibration days allow at beta 0.95
    assert "the box itself fails on 20 of 20 calibration days" in risk.warning


@pytest.mark.parametrize("allocation", ["iterative", "conformal"])
def test_an_infeasible_grid_does_not_inflate_the_knob(allocation: str) -> None:
    """When the calibration's plans fall back to the soft problem, a more conservative
    knob cannot help: the union bound stops there; the conformal scan passes over every
    soft candidate (a looser one might fit the grid) and, when all are soft, the warning
    names the grid, not the data."""
    import dataclasses

    import wdrmpc
    from wdrmpc.config import load_config

    cfg = load_config("paper-38bus")
    heavy = dataclasses.replace(cfg, grid=dataclasses.replace(cfg.grid, load_scale=2.5))
    with pytest.warns(UserWarning, match="fall back to the soft problem"):
        r = wdrmpc.run(heavy, periods=2, horizon=3, tests=50, rounds=1, ac_scenarios=0,
                       allocation=allocation)
    cal = r.summary.risk.calibration
    assert r.summary.risk.allocation["method"] == allocation
    if allocation == "iterative":
        assert cal.candidates == (cal.floor,)  # no doubling
        assert cal["soft_periods"] > 0
    else:  # the most and the least conservative candidate below the box are soft, so
        # (feasibility being monotone in the knob) every one between is: the box, with
        # the reason, and none of those between was planned
        assert cal["chosen"] == 0
        assert cal["losses"][1] == cal["losses"][-1] == 1.0
        assert all(x is None for x in cal["losses"][2:-1])
        assert "at every candidate" in cal["box_reason"]


@pytest.mark.parametrize(("method", "formulation"), [
    ("saa-mpc", "projected"), ("normal-mpc", "projected"), ("static", "projected"),
    ("deterministic", "projected"), ("wdr-mpc", "lipschitz"),
    pytest.param("wdr-mpc", "exact", marks=pytest.mark.slow)])  # ~1 min: an LP per fold
def test_every_method_and_form_runs_under_the_joint_target(method: str,
                                                           formulation: str) -> None:
    """The same calibration for every method: SAA-MPC's knob is the per-row level (radius
    0 throughout), Normal MPC and the Static method keep their own tube, a per-sample form
    gets its rows at each candidate; the deterministic reference has nothing to calibrate."""
    import warnings

    import wdrmpc

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = wdrmpc.run("paper-38bus", method=method, formulation=formulation, periods=2,
                       horizon=3, tests=50, rounds=1, ac_scenarios=0)
    risk = r.summary.risk
    assert risk.target == "joint"
    if method == "deterministic":
        assert "calibration" not in risk.as_dict()
        return
    cal = risk.calibration
    assert cal["knob"] == ("level" if method == "saa-mpc" else "radius")
    if method == "saa-mpc":
        assert {c.epsilon for c in cal.candidates} == {0.0}
    if method in ("normal-mpc", "static"):  # their own stage 1, whatever the candidate
        from wdrmpc.mpc import run_stage1

        cfg = r.loop.config
        own = run_stage1(dataclasses.replace(cfg, risk=dataclasses.replace(
            cfg.risk, epsilon=0.0, target="individual")), r.data)
        np.testing.assert_allclose(r.loop.stage1.hi, own.hi)
        np.testing.assert_allclose(r.loop.stage1.lo, own.lo)
