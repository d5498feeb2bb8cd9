"""The ``thermal`` family on three-phase feeders (FORMULATION section 11): per rated branch
phase, the octagon of ``|S_phi| <= V_min kV_LN I_max`` on LinDist3Flow's flows, the
ratings and settings per phase, the plan it gives, and the AC check's loading from
OpenDSS's branch currents."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp

from feeder_files import feeder_file, require_feeders

dss = require_feeders()

import wdrmpc  # noqa: E402
from wdrmpc.config import load_config, with_overrides  # noqa: E402
from wdrmpc.families import THERMAL, present_names  # noqa: E402
from wdrmpc.mpc._phase_flows import phase_branches  # noqa: E402
from wdrmpc.mpc._phase_view import grid_source  # noqa: E402
from wdrmpc.mpc._rows import balance_loads  # noqa: E402
from wdrmpc.network import DssFlow, LinDist3Flow, load_network  # noqa: E402
from wdrmpc.plots import plot_thermal  # noqa: E402

#: IEEE 13's transformers, kVA per phase: the substation, the three regulators, XFM1
_IEEE13_KVA = {"650": 5000 / 3, "rg60": 1666.0, "634": 500 / 3}


def _grid(cfg: Any, **grid: Any) -> Any:
    return dataclasses.replace(cfg, grid=dataclasses.replace(cfg.grid, **grid))


@functools.cache
def _ieee13() -> Any:
    return load_network("ieee13")


def _rows(cfg: Any) -> Any:
    src = grid_source(_ieee13(), cfg)
    return src, THERMAL.readout_of(src.grid)


def test_rows_are_lindist3flow_flows_and_the_ratings_v_min_times_i_max() -> None:
    cfg = _grid(load_config("ieee13"), thermal=True)
    src, ro = _rows(cfg)
    assert ro is not None
    net = _ieee13()
    names = net.node_names()
    rated = [names[k] for k in ro.element_node]
    assert sorted(rated) == sorted(f"{b}.{p}" for b in _IEEE13_KVA for p in (1, 2, 3))
    # lines rate none (OpenDSS defaults); a transformer's S = V_min kV_LN (kVA / kV_LN)
    want = [0.95 * _IEEE13_KVA[n.rpartition(".")[0]] / 1e3 for n in rated]
    np.testing.assert_allclose(ro.limit, want, rtol=1e-12)
    # the rows' P and Q (rows 0 and 2 of a branch) are LinDist3Flow's flows, MW per MW
    rng = np.random.default_rng(1)
    n = src.n_base
    p, q = rng.normal(0, 0.05, (3, n)), rng.normal(0, 0.05, (3, n))
    ph = src.phases
    mw = ph.mw_per_pu
    fp, fq = LinDist3Flow(net).flows((ph.spread @ p.T).T / mw, (ph.spread @ q.T).T / mw)
    x = ro.rows.values(np.zeros((3, n)), p, q)
    k = ro.element_node
    np.testing.assert_allclose(x[:, 0::4], fp[:, k] * mw, atol=1e-12)
    np.testing.assert_allclose(x[:, 2::4], fq[:, k] * mw, atol=1e-12)
    h = np.sqrt(0.5)
    np.testing.assert_allclose(x[:, 1::4], h * (fp[:, k] + fq[:, k]) * mw, atol=1e-12)
    assert ro.rows.words[0] == "phase a of the branch to bus"


def test_flows_behind_a_delta_wye_transformer_are_the_spread_ones() -> None:
    """IEEE 4-node Dy feeder: the primary phases carry the secondary's flows spread over
    their winding pairs (a complex spread); the rows' maps are LinDist3Flow's."""
    net = load_network(f"dss:{feeder_file('ieee4_dy_unbalanced')}")
    assert np.any(np.asarray(sp.csr_matrix(net.up).data).imag)
    br = phase_branches(net, sp.identity(net.n_nodes, format="csr"))
    pp, pq, qp, qq = br.flows(np.arange(br.node.size))
    rng = np.random.default_rng(2)
    p, q = rng.normal(0, 0.1, net.n_nodes), rng.normal(0, 0.1, net.n_nodes)
    fp, fq = LinDist3Flow(net).flows(p, q)
    np.testing.assert_allclose(pp @ p + pq @ q, fp[br.node], atol=1e-12)
    np.testing.assert_allclose(qp @ p + qq @ q, fq[br.node], atol=1e-12)
    assert pq.nnz > 0  # the 30 degree shift mixes P and Q on the primary


def test_the_settings_per_phase() -> None:
    base = _grid(load_config("ieee13"), thermal=True)
    assert _rows(_grid(base, thermal=False))[1] is None  # off: the family is absent
    _, ro = _rows(_grid(base, thermal_rating_scale=0.5))
    _, full = _rows(base)
    assert ro is not None
    assert full is not None
    np.testing.assert_allclose(ro.limit, 0.5 * full.limit, rtol=1e-12)
    # a default rates every unrated branch phase at a third of it (a balanced three-phase
    # branch of that MVA at the base voltage), times V_min; the ratings read stay
    _, dflt = _rows(_grid(base, thermal_default_mva=3.0))
    assert dflt is not None
    net = _ieee13()
    assert dflt.limit.size == int((np.asarray(net.parent) >= 0).sum())
    names = net.node_names()
    trafo = np.array([names[k].rpartition(".")[0] in _IEEE13_KVA for k in dflt.element_node])
    np.testing.assert_allclose(dflt.limit[~trafo], 0.95 * 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.sort(dflt.limit[trafo]), np.sort(full.limit), rtol=1e-12)


def test_ieee13_xfm1_phase_a_is_over_its_rating_at_the_base_load() -> None:
    """Why the built-in ieee13 runs without thermal rows: the feeder's own load overloads
    XFM1 on phase a, in LinDist3Flow and in OpenDSS."""
    net = _ieee13()
    cfg = _grid(load_config("ieee13"), thermal=True)
    _, ro = _rows(cfg)
    assert ro is not None
    k = net.node_names().index("634.1")
    e = int(np.flatnonzero(ro.element_node == k)[0])
    fp, fq = LinDist3Flow(net).flows(*LinDist3Flow(net).base_injections)
    lin = np.hypot(fp[k], fq[k]) * net.base_kva_phase / 1e3 / ro.limit[e]
    flow = DssFlow(net)
    flow.solve()
    amps = flow.branch_currents()[k]
    i_max = (500 / 3) / net.kv_base_ln[net.node_bus[k]]
    assert lin == pytest.approx(1.226, abs=0.002)
    assert amps / i_max == pytest.approx(1.180, abs=0.002)


@functools.cache
def _run13() -> Any:
    cfg = _grid(with_overrides(load_config("ieee13"), periods=2, horizon=4, tests=100,
                               rounds=1, target="individual", epsilon=0.001), thermal=True)
    return wdrmpc.run(cfg, ac_scenarios=8)


def test_an_overloaded_run_is_judged_and_reported_per_phase(tmp_path: Path) -> None:
    res = _run13()
    assert "thermal" in present_names(res.loop.spec)
    assert res.summary.periods.soft  # XFM1 phase a: the soft problem names it
    assert any("phase a of the branch to bus 634" in v
               for p in res.summary.periods.soft for v in p.violations)
    rel = res.summary.reliability
    assert rel.thermal == 0.0
    shares = {e.element: e.share for e in rel.violated_per_element["thermal"]}
    assert shares["phase a of the branch to bus 634"] == 1.0
    assert shares["phase a of the branch to bus 650"] == 0.0
    ac = res.summary.ac
    assert ac is not None
    assert ac.max_loading is not None
    assert ac.max_loading_lin is not None
    assert ac.overloaded_share == 1.0
    assert ac.overloaded_share_lin == 1.0
    # OpenDSS's current on XFM1 phase a against LinDist3Flow's |S| / V_min: within the
    # voltage's departure from V_min and the losses, a few per cent
    assert ac.max_loading == pytest.approx(ac.max_loading_lin, rel=0.06)
    fig = plot_thermal(res)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels[0].startswith("phase a of the branch to bus 634 (0.158 MVA per phase)")
    assert "LinDist3Flow" in fig.axes[0].get_title()
    written = {p.name for p in res.save(tmp_path / "out")}
    assert "thermal.png" in written  # with the run's figures


def _plan_rows(loop: Any, ro: Any) -> np.ndarray:
    """``(M, Tl)`` a plan's loading of each rated branch phase, ``|S| / S_max``, from its
    nominal injections written out here (loads and shunts, the PV forecast, the predicted
    charging, the DGs' and batteries' set-points) through ``ro``'s rows."""
    spec = loop.spec
    tl = np.asarray(loop.pg).shape[0]
    n = spec.grid.n_base
    p_fix, q_fix = balance_loads(spec)
    p, q = -p_fix[:tl, :n].copy(), -q_fix[:tl, :n].copy()
    np.add.at(p.T, spec.unit_nodes, np.asarray(loop.pg).T)
    np.add.at(q.T, spec.unit_nodes, np.asarray(loop.qg).T)
    np.subtract.at(p.T, spec.station_nodes, np.asarray(loop.pb).T)
    x = ro.rows.values(np.zeros_like(p), p, q).T  # (E, Tl)
    judge = THERMAL.judge
    assert judge is not None
    out: np.ndarray = judge(ro.rows, x) / ro.limit[:, None] + 1.0
    return out


@pytest.mark.slow
def test_the_plan_holds_a_binding_rating_on_ieee123() -> None:
    """ieee123 at 0.9 of its ratings: the plan without rows exceeds one, with them it keeps
    every rated branch phase within its rating (LinDist3Flow) and OpenDSS judges it."""
    cfg = with_overrides(load_config("ieee123"), tests=100, rounds=1,
                         target="individual", epsilon=0.001)
    free = wdrmpc.run(_grid(cfg, thermal=False), ac_scenarios=0)
    held = wdrmpc.run(_grid(cfg, thermal_rating_scale=0.9), ac_scenarios=20)
    assert not held.summary.periods.soft
    ro = THERMAL.readout_of(held.loop.spec)
    assert ro is not None
    assert THERMAL.measure is not None
    loading = THERMAL.measure(ro, np.asarray(held.loop.v)[:, ro.nodes].T) / ro.limit[:, None]
    assert loading.max() <= 1e-6
    # the free plan's flows through the same rows: over a rating's octagon
    assert _plan_rows(free.loop, ro).max() > 1.0 + 1e-3
    np.testing.assert_allclose(_plan_rows(held.loop, ro), loading + 1.0, atol=1e-9)
    assert np.abs(np.asarray(held.loop.qg) - np.asarray(free.loop.qg)).max() > 1e-4
    ac = held.summary.ac
    assert ac is not None
    assert ac.max_loading_lin is not None
    assert ac.max_loading_lin <= 1.0 + 1e-6
    assert ac.max_loading is not None
    assert ac.max_loading > 0.5

