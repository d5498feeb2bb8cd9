"""The reliability estimator on a known answer, and AC validation against LinDistFlow."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from wdrmpc.evaluation import evaluate, realise
from wdrmpc.evaluation._ac import ac_validate, reactive_injections


def _toy_loop(soc_nominal: list[float], a_cl: float) -> SimpleNamespace:
    """One station on a 2-node feeder, no generator or PV effect, Tl = len(soc) - 1."""
    tl = len(soc_nominal) - 1
    spec = SimpleNamespace(
        sensitivity_to=lambda nodes, **_: np.zeros((2, np.size(nodes))), pv_nodes=np.array([1]),
        rule_nodes=np.array([1]), station_nodes=np.array([1]), unit_nodes=np.array([1]),
        demand_multiplier=np.ones(tl), p_load_mw=np.zeros(2),
        pv_forecast_mw=np.zeros((tl, 1)), ev_demand_pred_mw=np.zeros((tl, 1)),
        unit_p_min_mw=np.array([-10.0]), unit_p_max_mw=np.array([10.0]),
        unit_limits=lambda: (np.full((tl, 1), -10.0), np.full((tl, 1), 10.0)),
        curtail_pv=np.zeros(0, dtype=np.int64), n_dg=1, n_curtailment=0, n_nodes=2,
        bus_label=lambda node: int(node),
        firm_pv=np.zeros(0, dtype=np.int64), firm_units=np.zeros(0, dtype=np.int64),
        network_errors=lambda xi: np.asarray(xi, dtype=float),
        substation_p_min_mw=-10.0, substation_p_max_mw=10.0,
        v_min_pu=0.9, v_max_pu=1.1,
    )
    station = SimpleNamespace(soc_min_mwh=0.0, capacity_mwh=1.0, p_charge_max_mw=1.0,
                              p_discharge_max_mw=1.0)
    return SimpleNamespace(
        spec=spec, config=SimpleNamespace(stations=[station]),
        stage1=SimpleNamespace(a_cl=np.array([a_cl]), gain=np.array([0.0])),
        pg=np.zeros((tl, 1)), alpha=np.zeros((tl, 1)), v=np.ones((tl, 2)),
        pb=np.zeros((tl, 1)), soc=np.array(soc_nominal, dtype=float)[:, None],
        p0=np.zeros(tl),
    )


def _uniform_data(radius: float, tl: int) -> SimpleNamespace:
    return SimpleNamespace(
        disturbance_model=SimpleNamespace(
            sample=lambda rng, n: rng.uniform(-radius, radius, size=(n, tl, 1))),
        sample_pv_errors_test=lambda rng, n: np.zeros((n, tl, 1)),
        pv_errors_test=np.zeros((1, tl, 1)),
        pv_errors_train=np.zeros((30, tl, 1)),
    )


def test_reliability_one_step_uniform_matches_analytic() -> None:
    # z(1) = 0.9, cap 1, w ~ U(-0.2, 0.2): P(violation) = P(w > 0.1) = 0.25
    loop = _toy_loop([0.5, 0.9], a_cl=0.0)
    n = 200_000
    from wdrmpc.evaluation import FewTestDaysWarning

    with pytest.warns(FewTestDaysWarning, match="1 held-out PV test day "):
        rel = evaluate(loop, _uniform_data(0.2, 1), tests=n, rounds=1,
                       rng=np.random.default_rng(3))
    sigma = np.sqrt(0.25 * 0.75 / n)
    assert abs(rel.rates["soc"] - 0.75) < 5 * sigma
    assert rel.rates["joint"] == rel.rates["soc"]
    assert rel.rates["voltage"] == 1.0
    assert rel.rates["charging_power"] == 1.0
    # the SoC family reads the fresh disturbances alone: n independent draws, whose Wilson
    # interval is Wald's at this n
    assert rel.interval_draws["soc"] == n
    assert rel.ci95["soc"] == pytest.approx(1.96 * sigma, rel=0.05)
    # the joint counts the PV families too, which stand on the one test day: not +/- 0
    # (the PV families' rate 1 on one day read +/- 0 under Wald)
    assert rel.interval_draws["joint"] == rel.interval_draws["voltage"] == 1
    assert rel.interval95["voltage"] == (pytest.approx(0.20655, abs=1e-5), 1.0)
    assert rel.ci95["joint"] > 0.3


def test_reliability_accumulated_error_triangular() -> None:
    # a_cl = 1 (no feedback): e(2) = w0 + w1 is triangular on [-0.4, 0.4];
    # z(2) = 0.9 so P(violation) = P(w0 + w1 > 0.1) = 0.3^2 / (2 * 0.4^2) = 0.28125
    loop = _toy_loop([0.5, 0.5, 0.9], a_cl=1.0)
    n = 200_000
    rel = evaluate(loop, _uniform_data(0.2, 2), tests=n, rounds=4,
                   rng=np.random.default_rng(5))
    expected = 1 - 0.28125
    sigma = np.sqrt(expected * (1 - expected) / (4 * n))
    assert abs(rel.rates["soc"] - expected) < 5 * sigma
    assert rel.per_round["soc"].shape == (4,)
    assert rel.max_violation["soc"] == pytest.approx(0.3, abs=2e-3)


@pytest.fixture(scope="module")
def run38() -> object:
    import wdrmpc

    return wdrmpc.run("paper-38bus", periods=2, tests=100)


def _light(result: object, f: float) -> tuple[object, SimpleNamespace]:
    """The run's loop with every injection scaled by ``f`` and a consistent nominal V."""
    from wdrmpc.network import lindistflow

    loop = result.loop  # type: ignore[attr-defined]
    data = result.data  # type: ignore[attr-defined]
    spec = dataclasses.replace(
        loop.spec, p_load_mw=loop.spec.p_load_mw * f, q_load_mvar=loop.spec.q_load_mvar * f,
        pv_forecast_mw=loop.spec.pv_forecast_mw * f,
        ev_demand_pred_mw=loop.spec.ev_demand_pred_mw * f,
    )
    light = dataclasses.replace(loop, spec=spec, pg=loop.pg * f, qg=loop.qg * f,
                                pb=loop.pb * f)
    tl = loop.pg.shape[0]
    s = loop.soc.shape[1]
    r = loop.spec.pv_nodes.size
    nominal = realise(light, np.zeros((1, tl, s)), np.zeros((1, tl, r))).p_inj[0]
    v_nom = lindistflow(result.network, nominal, reactive_injections(light),  # type: ignore[attr-defined]
                        v0=spec.v0_pu)
    light = dataclasses.replace(light, v=v_nom)
    scaled = SimpleNamespace(
        disturbance_model=SimpleNamespace(
            sample=lambda rng, n: f * data.disturbance_model.sample(rng, n)),
        sample_pv_errors_test=lambda rng, n: f * data.sample_pv_errors_test(rng, n),
    )
    return light, scaled


def test_realised_voltage_is_lindistflow_of_realised_injections(run38: object) -> None:
    from wdrmpc.network import lindistflow

    loop, data, net = run38.loop, run38.data, run38.network  # type: ignore[attr-defined]
    rng = np.random.default_rng(0)
    real = realise(loop, data.disturbance_model.sample(rng, 5),
                   data.sample_pv_errors_test(rng, 5))
    q = np.broadcast_to(reactive_injections(loop), real.p_inj.shape)
    nodes = real.p_inj.shape[-1]
    v = lindistflow(net, real.p_inj.reshape(-1, nodes), q.reshape(-1, nodes),
                    v0=loop.spec.v0_pu)
    np.testing.assert_allclose(v.reshape(real.v.shape), real.v, atol=1e-9)


def test_ac_agrees_with_lindistflow_at_light_load(run38: object) -> None:
    light, data = _light(run38, 1e-3)
    ac = ac_validate(light, data, run38.network, n_scenarios=300,  # type: ignore[attr-defined]
                     rng=np.random.default_rng(1))
    assert ac.n_periods == 2
    assert ac.max_abs_dv_pu < 1e-5
    assert ac.reliability_ac == ac.reliability_lin == 1.0
    assert ac.lin_ok_ac_violated == 0
    assert ac.diverged == 0


def test_ac_deviation_grows_with_load(run38: object) -> None:
    light, data = _light(run38, 0.1)
    low = ac_validate(light, data, run38.network, n_scenarios=200, rng=2)  # type: ignore[attr-defined]
    full = ac_validate(run38, n_scenarios=200, rng=2)
    # losses scale with the square of the flows: the gap grows faster than the load
    assert full.max_abs_dv_pu > 20 * low.max_abs_dv_pu
    # LinDistFlow ignores losses, so it overestimates the lowest voltage
    assert full.v_ac_min_pu <= full.v_lin_min_pu + 1e-9
    d = full.as_dict()
    assert d["n_scenarios"] == 200
    assert d["power_flows_per_s"] > 0


def test_ac_validate_input_errors(run38: object) -> None:
    with pytest.raises(TypeError, match="needs the scenario data"):
        ac_validate(run38.loop, n_scenarios=10)  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="n_scenarios"):
        ac_validate(run38, n_scenarios=0)


def test_ac_result_does_not_depend_on_the_memory_bound(run38: object) -> None:
    """Batches bounded by ``max_chunk_mb`` (here one realisation each) give the numbers of
    one batch per block: same draws, same verdicts, same statistics; with lower limits
    just under the plan's range, where LinDistFlow (0.1 mV under) and AC (2 mV, its
    losses) see some realisations violate."""
    loop = run38.loop  # type: ignore[attr-defined]
    lo = float(loop.v[:, 1:].min())
    seen = {"reliability_lin": [], "reliability_ac": []}
    for below in (1e-4, 2e-3):
        tight = dataclasses.replace(loop, spec=dataclasses.replace(
            loop.spec, v_min_pu=lo - below))
        args = (tight, run38.data, run38.network)  # type: ignore[attr-defined]
        one = ac_validate(*args, n_scenarios=150, rng=4).as_dict()
        many = ac_validate(*args, n_scenarios=150, rng=4, max_chunk_mb=0.01).as_dict()
        for key, value in one.items():
            if not (key.endswith("_s") or key.endswith("per_s")):
                assert many[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
        for key, rates in seen.items():
            rates.append(one[key])
    assert any(0.0 < r < 1.0 for r in seen["reliability_lin"])
    assert any(0.0 < r < 1.0 for r in seen["reliability_ac"])
    with pytest.raises(ValueError, match="max_chunk_mb"):
        ac_validate(run38, n_scenarios=10, max_chunk_mb=0)
