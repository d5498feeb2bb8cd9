"""A curtailment unit curtails at most what its PV unit produces: the lower row of each
curtailment unit bounds ``(alpha 1 - e_r)^T xi`` (:func:`wdrmpc.mpc.own_error_cuts`),
not ``alpha 1^T xi`` alone."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wdrmpc.config import load_config, with_overrides
from wdrmpc.data import from_config
from wdrmpc.dro import worst_case_cvar
from wdrmpc.evaluation import realise
from wdrmpc.mpc import own_error_cuts
from wdrmpc.mpc._levels import lower_envelope
from wdrmpc.network import load_network
from wdrmpc.simulation import closed_loop


def _cut_value(cuts: dict[str, np.ndarray], t: int, c: int, a: float) -> float:
    return float(np.max(cuts["own_slope"][t, c] * a + cuts["own_intercept"][t, c]))


@pytest.mark.parametrize("eps", [0.0, 0.001, 0.02])
@pytest.mark.parametrize("delta", [0.05, 0.01])
def test_cuts_bound_the_exact_worst_case_and_stay_below_both_bounds(eps: float,
                                                                    delta: float) -> None:
    rng = np.random.default_rng(3)
    n, h, r = 25, 3, 3
    forecast = np.array([[0.3, 0.2, 0.4], [0.05, 0.0, 0.1], [0.0, 0.0, 0.0]])
    rating = np.full(r, 0.5)
    pv = np.clip(forecast[None] * rng.uniform(0.0, 1.6, (n, h, r)), 0.0, rating)
    xi = pv - forecast[None]
    support = (-forecast, rating[None] - forecast)
    err = np.array([-1, 2, 0])  # a DG, then the curtailment of PV units 2 and 0
    cuts = own_error_cuts(xi, support, err, delta, eps)
    assert cuts["own"].tolist() == [1, 2]
    for t in range(h):
        for c, col in enumerate((2, 0)):
            for a in (0.0, 0.13, 0.5, 0.87, 1.0):
                coef = a * np.ones(r)
                coef[col] -= 1.0
                exact = worst_case_cvar(xi[:, t], coef, 1.0 - delta, eps,
                                        support=(support[0][t], support[1][t]))
                value = _cut_value(cuts, t, c, a)
                assert value >= exact - 1e-7, (t, col, a, value, exact)
                # never above the robust value over the support box
                robust = float(np.maximum(coef * support[0][t], coef * support[1][t]).sum())
                assert value <= robust + 1e-9
    # where the unit cannot produce less than nothing (forecast 0), its own term holds
    # surely: at alpha = 0 the row asks nothing
    assert _cut_value(cuts, 2, 0, 0.0) == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=3, max_size=9))
def test_lower_envelope_is_convex_and_below_the_points(values: list[float]) -> None:
    v = np.array([values])
    m = np.linspace(0.0, 1.0, v.shape[1])[None]
    env = lower_envelope(m, v)
    assert np.all(env <= v + 1e-12)
    slopes = np.diff(env[0]) / np.diff(m[0])
    assert np.all(np.diff(slopes) >= -1e-9)  # convex
    convex = (m - 0.4) ** 2  # a convex function is its own envelope
    assert np.allclose(lower_envelope(m, convex), convex)


@pytest.fixture(scope="module")
def high_pv_loop() -> tuple:
    cfg = with_overrides(load_config("paper-38bus-highpv"), periods=6, horizon=4,
                         static_samples=30, target="individual", epsilon=0.005)
    import dataclasses

    cfg = dataclasses.replace(cfg, time=dataclasses.replace(cfg.time, start_hour=10))
    data = from_config(cfg, np.random.default_rng(cfg.seed))
    loop = closed_loop(cfg, load_network(cfg.case), data)
    return cfg, data, loop


def test_planned_curtailment_fits_the_pv_on_the_training_days(high_pv_loop: tuple) -> None:
    """At midday on the high-PV case the plan curtails; on the training days (where the
    worst case is at least the empirical CVaR, so at most 1 - beta of them may exceed
    the row) its realised curtailment stays within what the units produce."""
    cfg, data, loop = high_pv_loop
    spec = loop.spec
    assert spec.curtail_pv.size
    xi = np.asarray(data.pv_errors_train)
    w = np.zeros((xi.shape[0], *np.shape(data.disturbances_train)[1:]))
    real = realise(loop, w, xi)
    dg = spec.n_dg
    below = real.pg[:, :, dg:] < real.pg_min[:, :, dg:] - 1e-7  # curtails more than PV
    assert np.any(loop.alpha[:, dg:dg + spec.curtail_pv.size] > 1e-6) or np.any(
        loop.pg[:, dg:] < -1e-6)  # the units take part, so the check has teeth
    rate = below.mean(axis=0)  # per slot and unit, over the training days
    assert rate.max() <= 1.0 - cfg.risk.beta + 1e-9, rate
