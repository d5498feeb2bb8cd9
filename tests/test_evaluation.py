"""The vectorised evaluation equals a plain per-realisation loop."""

from __future__ import annotations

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
        worst = dict.fromkeys(("soc", "charging_power", "generator", "voltage", "substation"),
                              0.0)
        for t in range(tl):
            fb = s1.gain * e
            pb = loop.pb[t] + fb
            e = s1.a_cl * e + w[i, t]
            soc = loop.soc[t + 1] + e
            s = xi[i, t].sum()
            pg = loop.pg[t] - loop.alpha[t, :n_gen] * s
            p = -spec.p_load_mw * spec.demand_multiplier[t]
            np.add.at(p, spec.gen_nodes, pg)
            np.add.at(p, spec.pv_nodes, spec.pv_forecast_mw[t] + xi[i, t])
            np.subtract.at(p, spec.station_nodes, spec.ev_demand_pred_mw[t] + pb)
            q = -spec.q_load_mvar * spec.demand_multiplier[t]
            np.add.at(q, spec.gen_nodes, loop.qg[t])
            p0 = -p.sum()
            net = data["net"].with_loads(spec.p_load_mw, spec.q_load_mvar)
            v = lindistflow(net, p, q, v0=spec.v0_pu)[1:]
            for key, x, lo, hi in (
                ("soc", soc, [st.soc_min_mwh for st in loop.config.stations],
                 [st.capacity_mwh for st in loop.config.stations]),
                ("charging_power", pb, [-st.p_discharge_max_mw for st in loop.config.stations],
                 [st.p_charge_max_mw for st in loop.config.stations]),
                ("generator", pg, spec.gen_p_min_mw, spec.gen_p_max_mw),
                ("substation", p0, spec.substation_p_min_mw, spec.substation_p_max_mw),
                ("voltage", v, spec.v_min_pu, spec.v_max_pu),
            ):
                amount = np.maximum(np.maximum(np.asarray(lo) - x, x - np.asarray(hi)), 0).max()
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
    is 0.7, and the reported interval must cover it in about 95 % of replications. An
    interval sized by the number of resampled tests (800) instead of the number of days
    (62) would cover it in about 40 %.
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
        covered += abs(rel.rates["voltage"] - (1 - p_bad)) <= rel.ci95["voltage"]
        assert rel.ci95["joint"] >= rel.ci95["voltage"]
    # the Wald interval at n = 62, p = 0.7 covers about 94 %; 200 replications: +-3.4 %
    assert covered / reps >= 0.85
