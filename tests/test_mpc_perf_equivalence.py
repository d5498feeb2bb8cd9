"""The fast stage-2 path (ring of blocks, in-place HiGHS updates) solves the same LPs.

Each warm-started period of one persistent :class:`~wdrmpc.mpc.Stage2Model` is
compared with a cold solve of a freshly built model (``passModel``, no basis), and the
projected form with a per-sample Lipschitz reference on a small ``N``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wdrmpc.config import load_config, with_overrides
from wdrmpc.data import from_config
from wdrmpc.mpc import Stage2Model, build_dr, build_spec, run_stage1
from wdrmpc.network import load_network

SMALL = {"periods": 3, "horizon": 6, "tests": 200, "static_samples": 10}


def _pieces(overrides: dict, **solver: object) -> tuple:
    cfg = with_overrides(load_config("paper-38bus"),
                         **{"target": "individual", "epsilon": 0.001, **overrides})
    if solver:
        cfg = dataclasses.replace(cfg, solver=dataclasses.replace(cfg.solver, **solver))
    net = load_network(cfg.case)
    data = from_config(cfg, np.random.default_rng(cfg.seed))
    stage1 = run_stage1(cfg, data)
    spec = build_spec(cfg, net, data, stage1.sets)
    return cfg, spec, build_dr(cfg, spec, data)


@pytest.fixture(scope="module")
def projected() -> tuple:
    return _pieces(SMALL)


def _soc0(cfg: object) -> np.ndarray:
    return np.array([s.soc_init_mwh for s in cfg.stations])  # type: ignore[attr-defined]


def _assert_same(warm: object, cold: object) -> None:
    assert warm.status == cold.status
    assert warm.objective == pytest.approx(cold.objective, rel=1e-7, abs=1e-9)
    for key in ("pg", "alpha", "p0", "pb", "soc_next"):
        np.testing.assert_allclose(warm.applied[key], cold.applied[key], atol=1e-6, rtol=1e-6)


def test_warm_periods_match_cold_solves(projected: tuple) -> None:
    cfg, spec, dr = projected
    model = Stage2Model(spec, dr)
    soc = _soc0(cfg)
    for t0 in range(cfg.time.periods):
        warm = model.solve(t0, soc)
        cold = Stage2Model(spec, dr).solve(t0, soc, warm=False)
        _assert_same(warm, cold)
        # the plan comes back in step order, not ring-block order
        np.testing.assert_allclose(warm.plan["soc"], cold.plan["soc"], atol=1e-6)
        soc = warm.applied["soc_next"]


def test_out_of_order_periods_match_cold_solves(projected: tuple) -> None:
    cfg, spec, dr = projected
    model = Stage2Model(spec, dr)
    soc = _soc0(cfg)
    for t0 in (2, 0, 1, 1, 3):  # jumps rewrite several ring blocks at once
        warm = model.solve(t0, soc)
        _assert_same(warm, Stage2Model(spec, dr).solve(t0, soc, warm=False))


def test_cold_flag_gives_the_same_answer(projected: tuple) -> None:
    cfg, spec, dr = projected
    model = Stage2Model(spec, dr)
    soc = _soc0(cfg)
    first = model.solve(0, soc)
    second = model.solve(1, first.applied["soc_next"], warm=False)
    _assert_same(second, Stage2Model(spec, dr).solve(1, first.applied["soc_next"], warm=False))


def test_projected_matches_per_sample_lipschitz() -> None:
    cfg, spec, dr_proj = _pieces(SMALL, dr_reformulation="lipschitz")
    _, spec_l, dr_lip = _pieces({**SMALL, "formulation": "lipschitz"})
    soc = _soc0(cfg)
    for t0 in range(cfg.time.periods):
        proj = Stage2Model(spec, dr_proj).solve(t0, soc)
        lip = Stage2Model(spec_l, dr_lip).solve(t0, soc)
        # the projection is a convex upper bound (safe): never cheaper, and close
        assert proj.objective >= lip.objective - 1e-6 * abs(lip.objective)
        assert proj.objective == pytest.approx(lip.objective, rel=1e-3)
        soc = lip.applied["soc_next"]


def test_update_rejects_slots_beyond_the_data(projected: tuple) -> None:
    cfg, spec, dr = projected
    model = Stage2Model(spec, dr)
    with pytest.raises(ValueError, match="needs slot"):
        model.solve(spec.n_slots, _soc0(cfg))


def test_pricing_option_does_not_change_the_answer(projected: tuple) -> None:
    # the default Devex pricing (HIGHS_OPTIONS) against HiGHS's dual steepest edge
    cfg, spec, dr = projected
    devex = Stage2Model(spec, dr)
    steepest = Stage2Model(spec, dr, highs_options={"simplex_dual_edge_weight_strategy": 2})
    soc = _soc0(cfg)
    for t0 in range(cfg.time.periods):
        a, b = devex.solve(t0, soc), steepest.solve(t0, soc)
        _assert_same(a, b)
        soc = a.applied["soc_next"]


def test_bad_highs_option_names_it(projected: tuple) -> None:
    _, spec, dr = projected
    with pytest.raises(ValueError, match="no_such_option"):
        Stage2Model(spec, dr, highs_options={"no_such_option": 1})


def test_warm_soft_fallback_matches_cold() -> None:
    # at epsilon = 0.1 the DG margins cannot hold: every period falls back to the elastic
    # LP, which the warm path re-solves from the hard attempt's basis
    cfg, spec, dr = _pieces({**SMALL, "epsilon": 0.1})
    model = Stage2Model(spec, dr)
    soc = _soc0(cfg)
    statuses = []
    for t0 in range(cfg.time.periods):
        warm = model.solve(t0, soc)
        cold = Stage2Model(spec, dr).solve(t0, soc, warm=False)
        assert warm.status == cold.status
        assert warm.objective == pytest.approx(cold.objective, rel=1e-7)
        assert warm.cost_parts["penalty"] == pytest.approx(cold.cost_parts["penalty"], rel=1e-6)
        assert bool(warm.violations) == bool(cold.violations)
        statuses.append(warm.status.value)
        soc = cold.applied["soc_next"]
    assert "soft" in statuses
