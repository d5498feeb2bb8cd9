"""The AC check of three-phase runs by OpenDSS: one compiled circuit re-solved
(``network.DssFlow``) against plain OpenDSS solves of the feeders' own files, and the
run's check (``evaluation.ac_validate`` on a three-phase loop) against OpenDSS built
independently from the config and the realised trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from feeder_files import require_feeders

dss = require_feeders()

from opendss_reference import D, node_voltages, solve_with_elements  # noqa: E402
from opendss_reference import plain_solve as _plain  # noqa: E402
from wdrmpc.config import config_from_dict, config_to_dict, load_config  # noqa: E402
from wdrmpc.data import from_config  # noqa: E402
from wdrmpc.errors import NetworkError  # noqa: E402
from wdrmpc.evaluation import ac_validate, realise  # noqa: E402
from wdrmpc.network import DssFlow, load_network  # noqa: E402
from wdrmpc.simulation import closed_loop  # noqa: E402


@pytest.fixture(scope="module", params=["ieee13", "ieee123"])
def feeder(request):
    return request.param, load_network(request.param)


def test_base_load_without_devices_is_opendss_of_the_file(feeder) -> None:
    """Issue target: the project's AC voltages equal an OpenDSS solve of the original
    file to 1e-4 p.u., with no added element and with added elements at zero power."""
    case, net = feeder
    ref = _plain(case)
    want = np.array([ref[n] for n in net.dss_nodes])
    for nodes in ([], np.flatnonzero(net.parent >= 0)[::7]):
        v = DssFlow(net, nodes=nodes).solve()
        assert not np.isnan(v).any()
        assert float(np.abs(v[net.dss_node_index] - want).max()) < 1e-4


def test_load_scale_is_opendss_with_the_load_multiplier(feeder) -> None:
    """Every load of the file at 0.6 x nominal, regulators held at the base solve's taps:
    OpenDSS's own ``loadmult`` (all the files' loads are variable) to 1e-4; the voltages
    did move."""
    case, net = feeder
    flow = DssFlow(net)
    v = flow.solve(load_scale=0.6)
    ref = _plain(case, loadmult=0.6)
    want = np.array([ref[n] for n in net.dss_nodes])
    assert float(np.abs(v[net.dss_node_index] - want).max()) < 1e-4
    assert float(np.abs(v[net.dss_node_index] - net.ac_vm_pu).max()) > 0.005
    np.testing.assert_allclose(flow.solve(load_scale=1.0)[net.dss_node_index], net.ac_vm_pu,
                               atol=1e-4)  # and back


def test_added_injections_are_opendss_generators(feeder) -> None:
    """Injections at single phase nodes are OpenDSS generators of the same constant power
    (built in a plain solve); re-solving the one circuit in any order gives each case's."""
    case, net = feeder
    rng = np.random.default_rng(1)
    nodes = rng.choice(np.flatnonzero(net.parent >= 0), size=3, replace=False)
    flow = DssFlow(net, nodes=nodes)
    cases = [rng.uniform(-150.0, 150.0, size=(2, 3)) for _ in range(3)]
    got = [flow.solve(p, q) for p, q in cases]
    for (p, q), v in zip(cases, got, strict=True):
        _plain(case)
        D.Text.Command("set controlmode=off")
        for j, k in enumerate(nodes):
            b = int(net.node_bus[k])
            D.Text.Command(
                f"new generator.g{j} bus1={net.buses[b]}.{int(net.node_phase[k])} phases=1 "
                f"kv={net.kv_base_ln[b]:.12g} kw={p[j]:.12g} kvar={q[j]:.12g} model=1 "
                "vminpu=0.5 vmaxpu=1.5")
        D.Solution.Solve()
        ref = node_voltages()
        want = np.array([ref[n] for n in net.dss_nodes])
        assert float(np.abs(v[net.dss_node_index] - want).max()) < 1e-4
    assert float(np.abs(got[0] - got[1]).max()) > 1e-3  # the injections do move voltages


def test_bad_nodes_are_named() -> None:
    net = load_network("ieee13")
    with pytest.raises(NetworkError, match=r"nodes \[41\] are not phase nodes \(0 .. 40\)"):
        DssFlow(net, nodes=[3, 41])
    with pytest.raises(NetworkError, match="nodes repeat"):
        DssFlow(net, nodes=[3, 3])


# ------------------------------------------------------------------- the run's AC check
def _config() -> object:
    d = config_to_dict(load_config("ieee13"))
    d["time"]["periods"], d["time"]["horizon"] = 2, 4
    d["risk"]["tests"], d["risk"]["rounds"] = 200, 2
    d["risk"]["target"], d["risk"]["epsilon"] = "individual", 0.001
    return config_from_dict(d)


@pytest.fixture(scope="module")
def run13():
    cfg = _config()
    net = load_network("ieee13")
    data = from_config(cfg, np.random.default_rng(0))
    return cfg, net, data, closed_loop(cfg, net, data)


def _independent(net, cfg, loop, data, real, xi, i: int, t: int) -> np.ndarray:
    """OpenDSS of realisation ``i`` in period ``t`` built from the config: the file's loads
    at the slot's multiplier, each DG (realised output, planned kvar), PV unit (forecast
    plus error) and station (predicted demand plus realised charging) one constant-power
    element on its own phase(s)."""
    mult = float(np.asarray(data.demand_multiplier)[t]) * cfg.grid.load_scale
    elements = [("generator", f"dg{g}", gen.bus, gen.phase, real.pg[i, t, g] * 1e3,
                 float(loop.qg[t, g]) * 1e3) for g, gen in enumerate(cfg.generators)]
    for r, pv in enumerate(cfg.pv):
        pv_mw = float(loop.spec.pv_forecast_mw[t, r]) + xi[i, t, r]
        elements.append(("generator", f"pv{r}", pv.bus, pv.phase, pv_mw * 1e3, 0.0))
    for s, st in enumerate(cfg.stations):
        kw = (float(loop.spec.ev_demand_pred_mw[t, s]) + real.pb[i, t, s]) * 1e3
        elements.append(("load", f"st{s}", st.bus, st.phase, kw, 0.0))
    return solve_with_elements("ieee13", net, mult, elements)


def _opendss_extremes(net, cfg, loop, data, draws) -> tuple[float, float, float]:
    """Largest |V_ac - V_lin|, lowest and highest AC voltage over every realisation and
    period of ``draws`` (``(realisation, PV errors, count)`` each), OpenDSS built
    independently for each."""
    judged = net.parent[net.dss_node_index] >= 0
    dv, lo, hi = 0.0, np.inf, -np.inf
    for real, xi, count in draws:
        for i in range(count):
            for t in range(loop.pg.shape[0]):
                v_ac = _independent(net, cfg, loop, data, real, xi, i, t)[judged]
                v_lin = real.v[i, t, net.dss_node_index][judged]
                dv = max(dv, float(np.abs(v_ac - v_lin).max()))
                lo, hi = min(lo, float(v_ac.min())), max(hi, float(v_ac.max()))
    return dv, lo, hi


def test_run_check_is_opendss_of_the_realisations(run13) -> None:
    """ac_validate's largest |V_ac - V_lin| and AC extremes equal those of OpenDSS built
    independently per realisation and period (same random stream), to 1e-5."""
    cfg, net, data, loop = run13
    n = 4
    val = ac_validate(loop, data, net, n_scenarios=n, rng=7)
    rng = np.random.default_rng(7)
    w = data.disturbance_model.sample(rng, n)
    xi = data.sample_pv_errors_test(rng, n)
    tl = loop.pg.shape[0]
    dv, lo, hi = _opendss_extremes(net, cfg, loop, data, [(realise(loop, w, xi), xi, n)])
    assert (val.n_scenarios, val.n_periods, val.diverged) == (n, tl, 0)
    assert val.max_abs_dv_pu == pytest.approx(dv, abs=1e-5)
    assert val.v_ac_min_pu == pytest.approx(lo, abs=1e-5)
    assert val.v_ac_max_pu == pytest.approx(hi, abs=1e-5)
    assert 1e-3 < val.max_abs_dv_pu < 0.01  # LinDist3Flow's error (0.0077 at base load)


def test_run_check_counts_ac_violations(run13) -> None:
    """With the upper limit just below the highest AC voltage, every realisation that
    reaches it is AC-violated; the envelope has the run's node axis and holds the
    extremes."""
    import dataclasses

    cfg, net, data, loop = run13
    val = ac_validate(loop, data, net, n_scenarios=20, rng=3)
    assert (val.reliability_ac, val.lin_ok_ac_violated) == (1.0, 0)
    assert val.v_node_min_pu.shape == (loop.pg.shape[0], loop.spec.n_nodes)
    phase = slice(1, loop.spec.phases.n_phase_nodes)
    assert np.nanmin(val.v_node_min_pu[:, phase]) == pytest.approx(val.v_ac_min_pu, abs=1e-12)
    assert np.nanmax(val.v_node_max_pu[:, phase]) == pytest.approx(val.v_ac_max_pu, abs=1e-12)
    cut = val.v_ac_max_pu - 1e-4
    tight = dataclasses.replace(loop, spec=dataclasses.replace(loop.spec, v_max_pu=cut))
    val2 = ac_validate(tight, data, net, n_scenarios=20, rng=3)
    assert val2.reliability_ac < 1.0
    assert val2.max_violation_ac_pu == pytest.approx(1e-4, abs=1e-9)
    assert val2.max_abs_dv_pu == val.max_abs_dv_pu


def test_run_check_in_chunks_is_opendss_of_every_realisation(run13, monkeypatch) -> None:
    """A feeder large enough to split the check into chunks (forced here: a chunk holds one
    realisation, so each draws its own disturbance and PV day in turn) checks every
    realisation: its largest |V_ac - V_lin| and AC extremes are OpenDSS's, built
    independently per realisation and period from the same draws, to 1e-5."""
    from wdrmpc.evaluation import _ac_phase

    cfg, net, data, loop = run13
    tl, nodes = loop.pg.shape[0], loop.spec.n_nodes
    monkeypatch.setattr(_ac_phase, "_CHUNK_VALUES", tl * nodes)
    n = 3
    val = ac_validate(loop, data, net, n_scenarios=n, rng=5)
    rng = np.random.default_rng(5)
    draws = []
    for _ in range(n):
        w = data.disturbance_model.sample(rng, 1)
        xi = data.sample_pv_errors_test(rng, 1)
        draws.append((realise(loop, w, xi), xi, 1))
    dv, lo, hi = _opendss_extremes(net, cfg, loop, data, draws)
    assert (val.n_scenarios, val.n_periods, val.diverged) == (n, tl, 0)
    assert val.max_abs_dv_pu == pytest.approx(dv, abs=1e-5)
    assert val.v_ac_min_pu == pytest.approx(lo, abs=1e-5)
    assert val.v_ac_max_pu == pytest.approx(hi, abs=1e-5)
