"""The ``grid.unbalance`` setting and the LVUR and VUF rows of the ``voltage_unbalance``
family (docs/network.md, "Voltage unbalance"): the rows read the linearised measures, and
at the base load of IEEE 13 and IEEE 123 the model's rows holding at a limit means
OpenDSS's measure is within it (the margin covers the model's error)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wdrmpc.config import UNBALANCE_DEFAULT_MAX, Unbalance, load_config
from wdrmpc.errors import ConfigError
from wdrmpc.families import line_magnitudes, lvur, vuf
from wdrmpc.mpc import linear_phasors
from wdrmpc.mpc._phase_view import grid_source
from wdrmpc.network import DssFlow, load_network

pytestmark = pytest.mark.filterwarnings("ignore:feeder .* not constant power")


def _grid(case: str, **kw):
    cfg = load_config(case)
    return dataclasses.replace(cfg, grid=dataclasses.replace(cfg.grid, **kw))


def test_the_setting_names_the_measure_and_its_standard_s_limit() -> None:
    grid = load_config("paper-38bus").grid
    assert grid.unbalance is Unbalance.LVUR  # the default: ANSI C84.1 on these feeders
    assert grid.unbalance_max_pu == 0.03
    for name, limit in (("vuf", 0.02), ("pvur", 0.02), ("LVUR", 0.03)):
        g = dataclasses.replace(grid, unbalance=name)
        assert g.unbalance_max_pu == limit == UNBALANCE_DEFAULT_MAX[g.unbalance]
    assert dataclasses.replace(grid, unbalance="vuf",
                               voltage_unbalance_max_pu=0.01).unbalance_max_pu == 0.01
    assert grid.unbalance_row_margin_pu == 0.005
    with pytest.raises(ConfigError, match=r"grid\.unbalance = 'nema' is not one of"):
        dataclasses.replace(grid, unbalance="nema")
    with pytest.raises(ConfigError, match="grid.unbalance_margin_pu = 0.03 must be below"):
        dataclasses.replace(grid, unbalance_margin_pu=0.03)
    with pytest.raises(ConfigError, match="grid.voltage_unbalance_max_pu = -0.01 must be > 0"):
        dataclasses.replace(grid, voltage_unbalance_max_pu=-0.01)
    # the built-ins say which measure their numbers are of
    for case in ("ieee13", "ieee123", "ieee9500"):
        assert load_config(case).grid.unbalance is Unbalance.PVUR


def _base(case: str, measure: str, margin: float):
    """The rows of ``measure`` (limit 1: the rows' limit is read off their values) at the
    feeder's base load, their bus nodes (a, b, c) and the network."""
    cfg = _grid(case, unbalance=measure, voltage_unbalance_max_pu=1.0,
                unbalance_margin_pu=margin, thermal=False)  # the unbalance rows alone
    net = load_network(case)
    src = grid_source(net, cfg)
    (ro,) = src.readouts
    rows = ro.rows
    mw = net.base_kva_phase / 1000.0
    n = src.n_base
    pad = np.zeros(n - net.n_nodes)
    p = np.r_[(net.p_fixed - net.p_load) * mw, pad]
    q = np.r_[(net.q_fixed - net.q_load) * mw, pad]
    x = rows.values(src.grid.voltages(p, q, 1.0)[:n], p, q)
    nodes = []
    for b in src.phase_buses():
        nodes.append(b.nodes[np.argsort(net.node_phase[b.nodes])])
    return x, np.array(nodes), net, cfg.grid


@pytest.mark.parametrize("measure", ["lvur", "vuf"])
def test_the_rows_read_the_linearised_measure_at_the_reference(measure: str) -> None:
    x, nodes, net, grid = _base("ieee13", measure, 0.0)
    v = linear_phasors(net)[nodes]
    if measure == "lvur":  # (L_k - mean L) / (sqrt 3 v_min)
        ll = line_magnitudes(v)
        want = (ll - ll.mean(axis=1, keepdims=True)) / (np.sqrt(3.0) * grid.v_min_pu)
        np.testing.assert_allclose(x.reshape(-1, 3), want, atol=1e-12)
    else:  # Re(e^{-j phi_k} V2) - cos(pi / 16) |V1| (limit 1)
        xx = x.reshape(-1, 16)
        c = np.cos(np.pi / 16)
        v2 = 0.5 * (xx[:, 0] - xx[:, 8]) + 0.5j * (xx[:, 4] - xx[:, 12])
        v1 = -0.5 * (xx[:, 0] + xx[:, 8]) / c
        np.testing.assert_allclose(np.abs(v2) / v1, vuf(v), atol=1e-12)
    assert lvur(v).max() > 0.01  # IEEE 13 is unbalanced: the test reads something


def _tightest_limit(measure: str, x: np.ndarray, margin: float) -> np.ndarray:
    """Per bus, the smallest limit at which every row of the bus holds (rows declared at
    limit 1 with ``margin``)."""
    if measure == "lvur":  # |x_k| <= u - m, x_k not depending on u
        return np.abs(x.reshape(-1, 3)).max(axis=1) + margin
    # x_k(u) = a_k - u c l + m <= 0 (a_k + a_{k+8} = 0); at u = 1: x_k = a_k - c l + m
    xx = x.reshape(-1, 16)
    cl = -0.5 * (xx[:, 0] + xx[:, 8]) + margin
    return 1.0 + xx.max(axis=1) / cl  # (max a_k + m) / (c l)


@pytest.mark.parametrize("case", ["ieee13", "ieee123"])
@pytest.mark.parametrize("measure", ["lvur", "vuf"])
def test_where_the_rows_hold_opendss_s_measure_is_within_the_limit(case: str,
                                                                   measure: str) -> None:
    """At the base load: for each three-phase bus, the smallest limit at which its rows
    hold (with the default margin) is at or above OpenDSS's measure there; without the
    margin it is not everywhere for LVUR on IEEE 13 (the margin is what covers it)."""
    margin = load_config("paper-38bus").grid.unbalance_row_margin_pu
    x, nodes, net, _ = _base(case, measure, margin)
    flow = DssFlow(net)
    flow.solve(load_scale=1.0)
    ac = (lvur if measure == "lvur" else vuf)(flow.phasors()[nodes])
    assert not np.isnan(ac).any()
    u_star = _tightest_limit(measure, x, margin)
    assert np.all(ac <= u_star), (case, measure, float((ac - u_star).max()))
    x0, _, _, _ = _base(case, measure, 0.0)
    bare = _tightest_limit(measure, x0, 0.0)
    gap = float((ac - bare).max())  # the model's error the margin covers
    assert gap < margin
    if case == "ieee13":
        assert gap > 0.0  # without the margin the rows would let OpenDSS exceed the limit


@pytest.fixture(scope="module")
def run13_lvur():
    from feeder_files import require_feeders

    require_feeders()
    from test_threephase_ac import _config
    from wdrmpc.config import config_from_dict, config_to_dict
    from wdrmpc.data import from_config
    from wdrmpc.simulation import closed_loop

    d = config_to_dict(_config())
    d["grid"]["unbalance"] = "lvur"
    d["grid"].pop("voltage_unbalance_max_pu")  # the standard's 3 %
    cfg = config_from_dict(d)
    net = load_network("ieee13")
    data = from_config(cfg, np.random.default_rng(0))
    return cfg, net, data, closed_loop(cfg, net, data)


def test_the_ac_check_judges_the_chosen_measure_from_opendss_phasors(run13_lvur) -> None:
    """The AC check's largest LVUR is that of OpenDSS built independently per realisation
    and period from the config (complex voltages, every three-phase bus), to 1e-5, and a
    limit just below it fails the realisations that reach it."""
    from opendss_reference import D
    from test_threephase_ac import _independent
    from wdrmpc.evaluation import ac_validate, realise

    cfg, net, data, loop = run13_lvur
    assert loop.spec.family_readout("voltage_unbalance").rows.names[0].endswith("lvur_ab")
    n = 3
    val = ac_validate(loop, data, net, n_scenarios=n, rng=7)
    assert val.unbalance_measure == "lvur"
    rng = np.random.default_rng(7)
    w = data.disturbance_model.sample(rng, n)
    xi = data.sample_pv_errors_test(rng, n)
    real = realise(loop, w, xi)
    nodes = [b.nodes[np.argsort(net.node_phase[b.nodes])]
             for b in grid_source(net, cfg).phase_buses()]
    want = 0.0
    for i in range(n):
        for t in range(loop.pg.shape[0]):
            _independent(net, cfg, loop, data, real, xi, i, t)
            names = [s.lower() for s in D.Circuit.AllNodeNames()]
            volts = np.asarray(D.Circuit.AllBusVolts(), dtype=float).reshape(-1, 2)
            pos = {s: k for k, s in enumerate(names)}
            vc = np.full(net.n_nodes, np.nan + 0j)
            at = np.array([pos[s] for s in net.dss_nodes])
            vc[np.asarray(net.dss_node_index)] = volts[at, 0] + 1j * volts[at, 1]
            want = max(want, float(lvur(vc[np.array(nodes)]).max()))
    assert val.unbalance_max_ac == pytest.approx(want, abs=1e-5)
    assert val.unbalance_reliability_ac == 1.0  # within 3 %
    assert 0.001 < want < 0.03  # the run's early hours: lighter loads than the base
    grid = dataclasses.replace(cfg.grid, voltage_unbalance_max_pu=want - 1e-4)
    tight = dataclasses.replace(loop, config=dataclasses.replace(cfg, grid=grid))
    val2 = ac_validate(tight, data, net, n_scenarios=n, rng=7)
    assert val2.unbalance_reliability_ac < 1.0


def test_a_feeder_too_large_for_the_dense_angle_rows_is_refused_by_name(monkeypatch) -> None:
    """Above ``MAX_ANGLE_ENTRIES`` (IEEE 9500: 23.4 million) the LVUR and VUF rows are
    refused with an error naming the feeder and the fix; PVUR still builds."""
    from wdrmpc.mpc import _phasors

    net = load_network("ieee13")
    monkeypatch.setattr(_phasors, "MAX_ANGLE_ENTRIES", 100)
    with pytest.raises(ConfigError, match=r"feeder 'ieee13'.*set grid.unbalance = 'pvur'"):
        grid_source(net, _grid("ieee13", unbalance="vuf", voltage_unbalance_max_pu=None))
    (ro,) = grid_source(net, _grid("ieee13", unbalance="pvur")).readouts
    assert ro.size == 30
