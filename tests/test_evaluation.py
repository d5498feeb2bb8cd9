"""The vectorised evaluation equals a plain per-realisation loop."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from wdrmpc.evaluation import fast_violations, realise, violations
from wdrmpc.network import lindistflow
from wdrmpc.runner import run


@pytest.fixture(scope="module")
def result():
    # substation in the decision rule, a soft gain and 2 stations: every term is exercised
    import dataclasses

    from wdrmpc.config import load_config, with_overrides

    cfg = with_overrides(load_config("paper-94bus"), periods=3, horizon=3, tests=50,
                         target="individual", epsilon=0.001)
    cfg = dataclasses.replace(
        cfg,
        grid=dataclasses.replace(cfg.grid, substation_in_decision_rule=True),
        stations=tuple(dataclasses.replace(s, gain=-0.5) for s in cfg.stations),
    )
    return run(cfg)


def _plain(loop, data, w, xi):
    """One realisation at a time, from the model's definitions (FORMULATION sections 5, 7)."""
    spec, s1 = loop.spec, loop.stage1
    tl, n_gen = loop.pg.shape
    out = []
    for i in range(w.shape[0]):
        e = np.zeros(w.shape[2])
        worst = dict.fromkeys(("soc", "charging_power", "generator", "curtailment", "voltage",
                               "substation"), 0.0)
        for t in range(tl):
            fb = s1.gain * e
            pb = loop.pb[t] + fb
            e = s1.a_cl * e + w[i, t]
            soc = loop.soc[t + 1] + e
            s = xi[i, t].sum()
            pg = loop.pg[t] - loop.alpha[t, :n_gen] * s
            # a DG within its limits; a PV unit's curtailment (output -curtailed) between 0
            # and what the unit produces
            dg, cut = spec.n_dg, spec.curtail_pv
            g_lo = np.concatenate([[g.p_min_mw for g in loop.config.generators],
                                   -np.maximum(spec.pv_forecast_mw[t, cut] + xi[i, t, cut], 0)])
            g_hi = np.concatenate([[g.p_max_mw for g in loop.config.generators], np.zeros(
                cut.size)])
            assert g_lo.size == pg.size == dg + cut.size
            p = -spec.p_load_mw * spec.demand_multiplier[t]
            np.add.at(p, spec.unit_nodes, pg)
            np.add.at(p, spec.pv_nodes, spec.pv_forecast_mw[t] + xi[i, t])
            np.subtract.at(p, spec.station_nodes, spec.ev_demand_pred_mw[t] + pb)
            q = -spec.q_load_mvar * spec.demand_multiplier[t]
            np.add.at(q, spec.unit_nodes, loop.qg[t])
            p0 = -p.sum()
            net = data["net"].with_loads(spec.p_load_mw, spec.q_load_mvar)
            v = lindistflow(net, p, q, v0=spec.v0_pu)[1:]
            for key, x, lo, hi in (
                ("soc", soc, [st.soc_min_mwh for st in loop.config.stations],
                 [st.capacity_mwh for st in loop.config.stations]),
                ("charging_power", pb, [-st.p_discharge_max_mw for st in loop.config.stations],
                 [st.p_charge_max_mw for st in loop.config.stations]),
                ("generator", pg[:dg], g_lo[:dg], g_hi[:dg]),  # the DGs
                ("curtailment", pg[dg:], g_lo[dg:], g_hi[dg:]),  # the PV units' curtailment
                ("substation", p0, spec.substation_p_min_mw, spec.substation_p_max_mw),
                ("voltage", v, spec.v_min_pu, spec.v_max_pu),
            ):
                amount = np.maximum(np.maximum(np.asarray(lo) - x, x - np.asarray(hi)), 0).max(
                    initial=0.0)
                worst[key] = max(worst[key], float(amount))
        out.append(worst)
    return {k: np.array([o[k] for o in out]) for k in out[0]}


def test_fast_equals_plain_loop_and_vectorised_realise(result) -> None:
    loop, data = result.loop, result.data
    rng = np.random.default_rng(3)
    w = data.disturbance_model.sample(rng, 6) * 8.0  # large errors: violations happen
    xi = data.sample_pv_errors_test(rng, 6) * 3.0
    fast = fast_violations(loop, w, xi)
    vec = violations(loop, realise(loop, w, xi))
    plain = _plain(loop, {"net": result.network}, w, xi)
    for key in fast:
        np.testing.assert_allclose(fast[key], plain[key], atol=1e-9, err_msg=key)
        np.testing.assert_allclose(vec[key], plain[key], atol=1e-9, err_msg=key)
    assert any(fast[k].max() > 0 for k in fast), "the test should exercise violations"
    # chunks that do not divide the count (the last one short) give the same numbers
    for chunk in (1, 4):
        chunked = fast_violations(loop, w, xi, chunk=chunk)
        for key in fast:
            np.testing.assert_allclose(chunked[key], fast[key], atol=1e-12, err_msg=key)
    with pytest.raises(ValueError, match="chunk"):
        fast_violations(loop, w, xi, chunk=0)


def test_interval_covers_the_rate_of_the_pv_day_distribution(result) -> None:
    """The PV families' interval is honest about the finite set of test days.

    The voltage family depends on the PV errors only through the held-out days, which
    the tests resample. Replace them by days that are "bad" (every PV unit 2 MW above
    its forecast: the voltage limit is violated) with probability 0.3 and harmless
    otherwise (zero error: no violation), drawn afresh each replication: the true rate
    is 0.7, and the reported Wilson interval must cover it in about 95 % of replications.
    An interval sized by the number of resampled tests (800) instead of the number of
    days (62) would cover it in about 40 %.
    """
    import dataclasses

    from wdrmpc.evaluation import evaluate

    loop, data = result.loop, result.data
    n_days, h, r = data.pv_errors_test.shape
    rng = np.random.default_rng(5)
    w = data.disturbance_model.sample(rng, 2)
    check = fast_violations(loop, w, np.stack([np.zeros((h, r)), np.full((h, r), 2.0)]))
    assert check["voltage"][0] == 0.0  # a harmless day violates nothing ...
    assert check["voltage"][1] > 1e-3  # ... a bad one the voltage limit
    p_bad, reps, covered = 0.3, 200, 0
    for _ in range(reps):
        bad = rng.random(n_days) < p_bad
        days = np.where(bad[:, None, None], 2.0, 0.0) * np.ones((n_days, h, r))
        rel = evaluate(loop, dataclasses.replace(data, pv_errors_test=days), tests=400,
                       rounds=2, rng=rng)
        lo, hi = rel.interval95["voltage"]
        covered += lo <= 1 - p_bad <= hi
        # the days are the independent draws, of the joint rate too: 800 pairs over 62 days
        # are worth floor(800 * 62 / 861) = 57 draws
        assert rel.interval_draws["voltage"] == rel.interval_draws["joint"] == 57
        assert rel.ci95["voltage"] == pytest.approx(max(rel.rates["voltage"] - lo,
                                                        hi - rel.rates["voltage"]))
    # the Wilson interval at n = 57, p = 0.7 covers about 95 %; 200 replications: +-3.4 %
    assert covered / reps >= 0.85


# --- the reductions at scale (docs/performance.md, "Evaluation and AC check at scale") ---


def _random_feeder_loop(result, seed: int = 11, n: int = 80):
    """The 94-bus fixture's plan moved onto a random radial feeder built to exercise every
    reduction: long unit-free laterals (nodes with identical sensitivity rows), PV units on
    three shared profiles (one with a negative factor), two units of their own and one
    with no error, and a nominal voltage that is LinDistFlow of the nominal injections."""
    import dataclasses
    from types import SimpleNamespace

    from wdrmpc.mpc import TreeGrid
    from wdrmpc.network import Network

    loop, data = result.loop, result.data
    spec = loop.spec
    rng = np.random.default_rng(seed)
    parent = np.r_[-1, [rng.integers(max(0, j - 4), j) for j in range(1, n)]]
    net = Network.from_arrays(
        bus_ids=np.arange(n), parent=parent, r=np.r_[0.0, rng.uniform(1e-3, 2e-2, n - 1)],
        x=np.r_[0.0, rng.uniform(1e-3, 2e-2, n - 1)], p_load=rng.uniform(0, 0.05, n),
        q_load=rng.uniform(0, 0.02, n), base_kv=12.66, base_mva=10.0, name="random")
    g, s = spec.unit_nodes.size, spec.station_nodes.size
    # units on the first half of the nodes only: the second half's laterals share rows
    nodes = rng.choice(np.arange(1, n // 2), size=g + s + 12, replace=False)
    unit_nodes, st_nodes, pv_nodes = nodes[:g], nodes[g:g + s], nodes[g + s:]
    pv_nodes[1] = pv_nodes[0]  # two units on one node
    r_pv = pv_nodes.size
    profile = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 4, 5])  # 3, 4: own; 5: no error
    rating = rng.uniform(0.05, 0.3, r_pv) * np.where(np.arange(r_pv) == 8, -1.0, 1.0)
    h = spec.pv_forecast_mw.shape[0]
    n_days = 25
    per_unit = rng.normal(0.0, 0.15, (n_days, h, 6))
    per_unit[:, :, 5] = 0.0
    days = per_unit[:, :, profile] * rating  # (D, H, R)
    cols = np.unique(np.r_[0, nodes])
    m_r, m_x = net.voltage_sensitivity_to(cols, spec.v0_pu)
    spec2 = dataclasses.replace(
        spec, grid=TreeGrid.from_network(net), p_load_mw=np.asarray(net.p_load),
        q_load_mvar=np.asarray(net.q_load), pv_nodes=pv_nodes,
        dgs=dataclasses.replace(spec.dgs, nodes=unit_nodes[:spec.n_dg]),
        station_nodes=st_nodes, pv_forecast_mw=np.abs(rng.normal(0.1, 0.05, (h, r_pv))),
        sensitivity_nodes=cols, sensitivity_pu_per_mw=m_r, sensitivity_x_pu_per_mvar=m_x,
        shunt_p_mw=None,
        shunt_q_mvar=None, demand_multiplier=np.asarray(spec.demand_multiplier))
    unit_nodes = spec2.unit_nodes  # the DGs at random nodes, the curtailment at its PV
    tl = loop.pg.shape[0]
    p = -spec2.load_p_mw[:tl].copy()
    np.add.at(p.T, unit_nodes, loop.pg.T)
    np.add.at(p.T, pv_nodes, spec2.pv_forecast_mw[:tl].T)
    np.subtract.at(p.T, st_nodes, (spec2.ev_demand_pred_mw[:tl] + loop.pb).T)
    q = -spec2.load_q_mvar[:tl].copy()
    np.add.at(q.T, unit_nodes, loop.qg.T)
    v = lindistflow(net, p, q, v0=spec2.v0_pu)
    # limits just outside the nominal range: PV errors and the feedback push over them
    spec2 = dataclasses.replace(spec2, v_min_pu=float(v[:, 1:].min()) - 0.0005,
                                v_max_pu=float(v[:, 1:].max()) + 0.0005)
    fake = SimpleNamespace(config=loop.config, spec=spec2, stage1=loop.stage1, pg=loop.pg,
                           qg=loop.qg, alpha=loop.alpha, p0=-p.sum(axis=1), v=v,
                           pb=loop.pb, soc=loop.soc)
    return fake, net, days, data


def _same(a: dict, b: dict, atol: float = 1e-12) -> None:
    for key in b:
        np.testing.assert_allclose(a[key], b[key], rtol=0, atol=atol, err_msg=key)
        np.testing.assert_array_equal(a[key] > 1e-7, b[key] > 1e-7, err_msg=key)


def test_reductions_equal_the_plain_form_on_a_random_feeder(result) -> None:
    from wdrmpc.evaluation._fast import fold_days, voltage_groups

    loop, net, days, data = _random_feeder_loop(result)
    rng = np.random.default_rng(4)
    n = 400
    w = data.disturbance_model.sample(rng, n) * 4.0
    day_of = rng.integers(0, days.shape[0], size=n)
    xi = days[day_of]
    plain = violations(loop, realise(loop, w, xi))
    assert plain["voltage"].max() > 1e-4
    assert (plain["voltage"] == 0).mean() > 0.05
    fast = fast_violations(loop, w, xi)
    _same(fast, plain)
    _same(fast_violations(loop, w, days, day_of=day_of), plain)
    _same(fast_violations(loop, w, xi, chunk=7), plain)
    # and against one realisation at a time from the definitions (LinDistFlow per slot)
    few = _plain(loop, {"net": net}, w[:12], xi[:12])
    _same(fast_violations(loop, w[:12], xi[:12]), few, atol=1e-9)
    # the test does exercise the reductions: folded units and grouped nodes
    fold = fold_days(days[:, :loop.pg.shape[0]])
    assert fold.refs.size == 5  # 3 shared profiles + 2 units of their own
    assert fold.weight[11] == 0.0
    assert fold.weight[8] < 0
    groups = voltage_groups(loop, fold)
    assert groups.n_groups < (net.n_nodes - 1) * 0.8


def test_the_equality_check_fails_on_a_wrong_reduction(result, monkeypatch) -> None:
    """The comparison above can fail: folding units that are not proportional, or skipping
    groups that can violate, or judging a group of nodes by anything but its extremes,
    changes the numbers it compares."""
    import dataclasses

    import wdrmpc.evaluation._fast as rel

    loop, _, days, data = _random_feeder_loop(result)
    rng = np.random.default_rng(4)
    w = data.disturbance_model.sample(rng, 400) * 4.0
    xi = days[rng.integers(0, days.shape[0], size=400)]
    plain = violations(loop, realise(loop, w, xi))
    _same(fast_violations(loop, w, xi), plain)
    r = xi.shape[2]
    with monkeypatch.context() as m:  # every unit folded into the first one's feature
        m.setattr(rel, "fold_days", lambda x: rel._Fold(
            refs=np.zeros(1, dtype=np.int64), cls=np.zeros(r, dtype=np.int64),
            weight=np.ones(r)))
        with pytest.raises(AssertionError):
            _same(fast_violations(loop, w, xi), plain)
    with monkeypatch.context() as m:  # a skip test that drops every group
        m.setattr(rel, "_SKIP_PU", -1.0)
        with pytest.raises(AssertionError):
            _same(fast_violations(loop, w, xi), plain)
    real_groups = rel.voltage_groups
    with monkeypatch.context() as m:  # each group judged by its mean nominal voltage
        def mean_voltage(lp, fold):
            g = real_groups(lp, fold)
            mid = 0.5 * (g.v_hi + g.v_lo)
            return dataclasses.replace(g, v_hi=mid, v_lo=mid)

        m.setattr(rel, "voltage_groups", mean_voltage)
        with pytest.raises(AssertionError):
            _same(fast_violations(loop, w, xi), plain)


def test_fast_equals_plain_on_the_builtins() -> None:
    """Default-sized runs of the two paper cases: the same violations as ``realise`` +
    ``violations``, at the errors the tests draw and at 3x (violations in every family)."""
    from wdrmpc.config import load_config, with_overrides

    for case in ("paper-38bus", "paper-94bus"):
        res = run(with_overrides(load_config(case), periods=4, tests=50, target="individual",
                                 epsilon=0.001))
        rng = np.random.default_rng(8)
        w = res.data.disturbance_model.sample(rng, 300)
        xi = res.data.sample_pv_errors_test(rng, 300)
        for k in (1.0, 3.0):
            _same(fast_violations(res.loop, w * k, xi * k),
                  violations(res.loop, realise(res.loop, w * k, xi * k)))


def test_test_days_are_drawn_as_sample_pv_errors_test(result) -> None:
    from wdrmpc.evaluation._reliability import _test_days

    data = result.data
    a = data.sample_pv_errors_test(np.random.default_rng(9), 333)
    idx = _test_days(data, np.random.default_rng(9), 333)
    np.testing.assert_array_equal(a, np.asarray(data.pv_errors_test)[idx])


def test_evaluate_equals_plain_realisations(result) -> None:
    """``evaluate`` (day indices, folded and grouped) gives the rates and worst violations
    of drawing the same realisations and judging them with ``realise`` + ``violations``."""
    import dataclasses

    from wdrmpc.evaluation import evaluate
    from wdrmpc.families import counted_names

    feeder, _, days, _ = _random_feeder_loop(result)
    cases = [(result.loop, result.data),
             (feeder, dataclasses.replace(result.data, pv_errors_test=days))]
    for loop, data in cases:
        rel = evaluate(loop, data, tests=250, rounds=2, rng=np.random.default_rng(12),
                       chunk=100)
        assert rel.n_test_days == np.asarray(data.pv_errors_test).shape[0]  # what it stands on
        rng = np.random.default_rng(12)
        ok: dict[str, list[float]] = {}
        worst: dict[str, float] = {}
        for _ in range(2):
            bad: dict[str, np.ndarray] = {}
            for n in (100, 100, 50):
                w = data.disturbance_model.sample(rng, n)
                xi = data.sample_pv_errors_test(rng, n)
                for k, v in violations(loop, realise(loop, w, xi)).items():
                    bad[k] = np.r_[bad.get(k, np.zeros(0, dtype=bool)), v > 1e-7]
                    worst[k] = max(worst.get(k, 0.0), float(v.max()))
            joint = np.zeros(250, dtype=bool)
            for k in counted_names(loop.spec):
                joint |= bad[k]
            bad["joint"] = joint
            for k, v in bad.items():
                ok.setdefault(k, []).append(1.0 - v.mean())
        if loop is feeder:  # the feeder's plan is at its voltage limits
            assert 0.2 < rel.rates["voltage"] < 0.8
        for k, v in ok.items():
            assert rel.rates[k] == pytest.approx(float(np.mean(v)), abs=1e-15), k
        for k, v in worst.items():
            assert rel.max_violation[k] == pytest.approx(v, abs=1e-12), k


def test_each_element_s_failure_share_is_its_own_and_bounds_the_family_s(result) -> None:
    """Per element (a station, a DG, a PV unit, the substation): the share of realisations
    in which it is violated, from the same draws as ``realise`` + the families' own limits;
    a family fails where some element does, so its failure share lies between the largest
    element's and their sum."""
    from wdrmpc.evaluation import evaluate
    from wdrmpc.families import REGISTRY

    loop, data = result.loop, result.data
    big = dataclasses.replace(data, disturbance_model=_Scaled(data.disturbance_model, 6.0))
    rel = evaluate(loop, big, tests=300, rounds=1, rng=np.random.default_rng(8), chunk=120)
    rng = np.random.default_rng(8)
    st = loop.config.stations
    parts = []
    for n in (120, 120, 60):  # evaluate's chunks, drawn as it draws them
        w = big.disturbance_model.sample(rng, n)
        xi = np.asarray(big.pv_errors_test)[rng.integers(0, len(big.pv_errors_test), n)]
        soc = realise(loop, w, xi).soc
        parts.append(((soc < np.array([s.soc_min_mwh for s in st]) - 1e-7)
                      | (soc > np.array([s.capacity_mwh for s in st]) + 1e-7)).any(axis=1))
    soc_bad = np.concatenate(parts)
    shares = [e.share for e in rel.per_element["soc"]]
    np.testing.assert_allclose(shares, soc_bad.mean(axis=0), atol=1e-15)
    assert max(shares) > 0.01, "the test should see some element fail"
    assert [e.element for e in rel.per_element["soc"]] == [
        f"station at bus {s.bus}" for s in st]
    devices = [f.name for f in REGISTRY if f.name in rel.per_element]
    assert devices == [f.name for f in REGISTRY if f.units is not None
                       and f.name in rel.rates]
    for k in devices:
        each = [e.share for e in rel.per_element[k]]
        missed = 1.0 - rel.rates[k]
        assert max(each, default=0.0) <= missed + 1e-12 <= sum(each) + 2e-12, k


class _Scaled:
    """A disturbance model with every draw scaled (larger errors: violations happen)."""

    def __init__(self, base: Any, factor: float) -> None:
        self.base, self.factor = base, factor

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self.base.sample(rng, n) * self.factor


def test_a_curtailment_beyond_production_is_a_curtailment_violation() -> None:
    """The plan bounds a PV unit's curtailment by the forecast; the evaluation by what the
    unit produces: with the PV gone (xi = -forecast) a planned curtailment cannot happen,
    and both evaluation paths count it, by the amount the plan curtails."""
    import warnings

    import wdrmpc

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = wdrmpc.run("paper-38bus-highpv", allocation="robust", tests=20, rounds=1,
                       ac_scenarios=0)
    loop, spec = r.loop, r.loop.spec
    tl = loop.pg.shape[0]
    curtailed = -loop.pg[:, spec.n_dg:]  # (Tl, units)
    assert curtailed.max() > 1e-3, "the high-PV plan should curtail"
    w = np.zeros((2, tl, len(r.loop.config.stations)))
    xi = np.zeros((2, tl, spec.pv_nodes.size))
    xi[1] = -spec.pv_forecast_mw[:tl]  # realisation 1: no PV at all
    real = realise(loop, w, xi)
    plain = violations(loop, real)
    fast = fast_violations(loop, w, xi)
    assert plain["curtailment"][0] == pytest.approx(0.0, abs=1e-7)
    # with no PV, s = -sum(forecast) and every participant's realised share follows; the
    # curtailment units' realised curtailment c + alpha s can only be 0
    alpha_c = loop.alpha[:, spec.n_dg:spec.unit_nodes.size]
    s = xi[1].sum(axis=1)[:, None]
    want = np.maximum(curtailed + alpha_c * s, 0.0).max()
    assert plain["curtailment"][1] >= want - 1e-9  # the curtailment family, not the DGs'
    assert fast["curtailment"][1] == pytest.approx(plain["curtailment"][1], abs=1e-9)


def test_wilson_interval_at_the_ends_and_against_its_formula() -> None:
    """Wilson's score interval: one day at a rate of 1 gives [0.2065, 1], not +/- 0; it
    is the set of p whose score statistic |rate - p| / sqrt(p (1 - p) / n) <= z."""
    from wdrmpc.evaluation import wilson

    assert wilson(1.0, 1) == (pytest.approx(0.20655, abs=1e-5), 1.0)
    assert wilson(0.0, 10) == (0.0, pytest.approx(0.27753, abs=1e-5))
    assert wilson(0.5, 0) == (0.0, 1.0)
    z = 1.959963984540054
    for rate, n in ((0.7, 57), (0.95, 30), (0.999, 5000), (0.1, 19)):
        lo, hi = wilson(rate, n)
        assert lo < rate < hi
        for end in (lo, hi):  # each end is a root of the score equation
            assert abs(rate - end) == pytest.approx(z * np.sqrt(end * (1 - end) / n),
                                                    rel=1e-9)


def test_day_draws_bound_the_variance_of_resampled_pairs() -> None:
    """The draws a rate of N pairs over D resampled days is worth: the variance of the
    share over the draw of the days and pairs, at days that hold or fail whole (the worst
    case), is r (1 - r) / (N D / (N + D - 1)), measured."""
    from wdrmpc.evaluation._reliability import _day_draws

    assert _day_draws(800, 62) == 57
    assert _day_draws(5000, 1) == 1
    assert _day_draws(1, 62) == 1
    assert _day_draws(250_000, 62) == 61
    rng = np.random.default_rng(3)
    r, n_pairs, n_days, reps = 0.7, 40, 10, 40_000
    good = rng.random((reps, n_days)) < r  # each day holds (all its pairs) or fails
    pick = rng.integers(0, n_days, size=(reps, n_pairs))
    share = np.take_along_axis(good, pick, axis=1).mean(axis=1)
    exact = r * (1 - r) * (n_pairs + n_days - 1) / (n_pairs * n_days)
    assert share.var() == pytest.approx(exact, rel=0.03)
    assert share.var() > r * (1 - r) / n_days  # more than D draws' worth: not min(N, D)


def test_few_test_days_warn_with_what_the_history_holds(result) -> None:
    """Fewer than 20 test days: one warning naming the count and a training-day count the
    PV history can hold; the interval of one day is Wilson's [0.21, 1] at a rate of 1."""
    import dataclasses

    from wdrmpc.evaluation import FewTestDaysWarning, evaluate

    loop, data = result.loop, result.data
    n_train = np.asarray(data.pv_errors_train).shape[0]
    few = dataclasses.replace(data, pv_errors_test=np.zeros_like(data.pv_errors_test[:3]))
    with pytest.warns(FewTestDaysWarning) as seen:
        rel = evaluate(loop, few, tests=200, rounds=1, rng=np.random.default_rng(0))
    assert len(seen) == 1
    text = str(seen[0].message)
    assert "stands on 3 held-out PV test days (fewer than 20)" in text
    most = n_train + 3 - 20
    assert (f"at most {most} training days (risk.static_samples, --static-samples; now "
            f"{n_train}, the PV history holds {n_train + 3} days; fewer training days also "
            "leave the joint target's calibration fewer days, which can force the box)") in text
    assert rel.warning == text
    assert rel.as_dict()["warning"] == text
    # a history too short for 20 test days at any training count: only more months help
    short = dataclasses.replace(few, pv_errors_train=data.pv_errors_train[:5])
    with pytest.warns(FewTestDaysWarning) as seen:
        evaluate(loop, short, tests=50, rounds=1, rng=np.random.default_rng(0))
    text = str(seen[0].message)
    assert text.endswith("more months of PV history (data.pv_months, --pv-months; it holds "
                         "8 days) give more")
    assert "training days" not in text
    one = dataclasses.replace(data, pv_errors_test=np.zeros_like(data.pv_errors_test[:1]))
    with pytest.warns(FewTestDaysWarning, match="1 held-out PV test day "):
        rel = evaluate(loop, one, tests=200, rounds=2, rng=np.random.default_rng(0))
    assert rel.rates["joint"] == 1.0  # no PV error: the plan holds
    assert rel.interval95["joint"] == (pytest.approx(0.20655, abs=1e-5), 1.0)
    assert rel.interval_draws["joint"] == 1
    assert rel.ci95["joint"] > 0.2
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", FewTestDaysWarning)  # enough days: no warning
        assert evaluate(loop, data, tests=50, rounds=1,
                        rng=np.random.default_rng(0)).warning is None
