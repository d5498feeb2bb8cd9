"""PV units under a firm setpoint (``control = "setpoint"``): the unit's own error stays at
the unit, its curtailment keeps the DR-CVaR margin of that error, and the evaluation counts
a setpoint the unit cannot produce."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import wdrmpc
from wdrmpc.config import Reformulation, load_config
from wdrmpc.dro import kappa
from wdrmpc.evaluation import fast_violations, realise, violations

FIRM = (1, 3)  # the high-PV case's units at buses 16 and 25


def _setpoint_config(**risk: object):
    cfg = load_config("paper-38bus-highpv")
    pv = tuple(dataclasses.replace(p, control="setpoint") if i in FIRM else p
               for i, p in enumerate(cfg.pv))
    return dataclasses.replace(cfg, pv=pv, risk=dataclasses.replace(cfg.risk, **risk))


@pytest.fixture(scope="module")
def per_row():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return wdrmpc.run(_setpoint_config(target="individual", epsilon=0.001), tests=200,
                          rounds=1, ac_scenarios=0)


def test_a_setpoint_has_no_share_and_keeps_its_margin(per_row) -> None:
    loop = per_row.loop
    spec, cfg = loop.spec, loop.config
    assert list(spec.firm_pv) == list(FIRM)
    g = spec.firm_units
    assert np.all(loop.alpha[:, g] == 0.0)
    assert loop.alpha[:, : spec.n_dg].sum() > 0  # the others still share the error
    # the curtailment keeps sup CVaR(-xi_r) of the unit's own error, by another code path
    from wdrmpc.data import from_config

    data = from_config(cfg, np.random.default_rng(cfg.seed))
    lo, hi = data.pv_error_support
    tl = loop.pg.shape[0]
    curtailed = -loop.pg[:, g]
    for t in range(tl):
        for k, r in enumerate(FIRM):
            need = kappa(data.pv_errors_train[:, t, [r]], cfg.risk.beta, cfg.risk.radius,
                         (lo[t, [r]], hi[t, [r]]), method=Reformulation.EXACT)[1]
            need = min(max(need, 0.0), spec.pv_forecast_mw[t, r])
            assert curtailed[t, k] >= need - 1e-7, (t, r)
            assert curtailed[t, k] <= spec.pv_forecast_mw[t, r] + 1e-7
    assert curtailed.max() > 0.05  # a real margin at noon, not zero


def test_a_setpoint_units_error_stays_at_the_unit(per_row) -> None:
    """The network sees the setpoint, whatever the unit's own error (while it produces
    the setpoint); a unit that cannot produce it is a curtailment violation (its family,
    not the DGs'), by the shortfall, in both evaluation paths."""
    loop = per_row.loop
    spec = loop.spec
    tl = loop.pg.shape[0]
    g = spec.firm_units
    w = np.zeros((3, tl, len(loop.config.stations)))
    xi = np.zeros((3, tl, spec.pv_nodes.size))
    curtailed = -loop.pg[:, g]  # (Tl, 2)
    xi[1][:, list(FIRM)] = -0.5 * curtailed  # the unit still produces its setpoint
    xi[2][:, list(FIRM)] = -spec.pv_forecast_mw[:tl][:, list(FIRM)]  # no PV at those units
    real = realise(loop, w, xi)
    np.testing.assert_allclose(real.v[1], real.v[0], atol=1e-12)
    np.testing.assert_allclose(real.p0[1], real.p0[0], atol=1e-12)
    np.testing.assert_allclose(real.pg[1], real.pg[0], atol=1e-12)
    plain = violations(loop, real)
    fast = fast_violations(loop, w, xi)
    assert plain["curtailment"][0] == pytest.approx(0.0, abs=1e-9)
    assert plain["curtailment"][1] == pytest.approx(0.0, abs=1e-9)
    short = (spec.pv_forecast_mw[:tl][:, list(FIRM)] - curtailed).max()
    assert short > 1e-3
    assert plain["curtailment"][2] == pytest.approx(short, abs=1e-9)
    np.testing.assert_allclose(plain["generator"], 0.0, atol=1e-9)  # the DGs see nothing
    for k in plain:
        np.testing.assert_allclose(fast[k], plain[k], atol=1e-9, err_msg=k)


def test_the_joint_target_calibrates_the_setpoint_rows() -> None:
    """Under the joint target the setpoint margins follow the knob: the run needs no soft
    period, and the calibrated plan holds on its held-out training days."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = wdrmpc.run(_setpoint_config(), tests=500, rounds=1, ac_scenarios=0)
    s = r.summary
    assert not s.periods.soft
    assert s.risk.estimate_joint >= s.risk.beta
    assert np.all(r.loop.alpha[:, r.loop.spec.firm_units] == 0.0)
