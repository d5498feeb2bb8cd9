"""pandapower / SimBench reader (wdrmpc.network._pandapower) against pandapower itself."""

from __future__ import annotations

import copy
import sys
import warnings

import numpy as np
import pytest

pp = pytest.importorskip("pandapower")
pytest.importorskip("simbench")

from wdrmpc.errors import NetworkError  # noqa: E402
from wdrmpc.network import _pandapower as ppr  # noqa: E402
from wdrmpc.network import (  # noqa: E402
    ac_power_flow,
    bus_map,
    from_pandapower,
    lindistflow,
    load_network,
)

# (code, nodes after merging, pandapower buses, LinDistFlow-vs-AC bound at full load)
GRIDS = [
    ("1-MV-rural--0-sw", 95, 97, 6e-3),
    ("1-MV-semiurb--0-sw", 115, 117, 7e-3),
    ("1-MV-urban--0-sw", 139, 144, 9e-3),
    ("1-MV-comm--0-sw", 104, 107, 7e-3),
]


def _pp_loads_only(net: object, **kw: object) -> object:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ppr.run_pandapower_loads_only(net, **kw)


@pytest.fixture(scope="module", params=GRIDS, ids=[g[0] for g in GRIDS])
def grid(request: pytest.FixtureRequest) -> tuple:
    code, n_nodes, n_buses, lin_bound = request.param
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        net = ppr.simbench_net(code)
        conv = load_network(f"simbench:{code}")
    # the urban grid's transformers sit at tap -1; load_network models them at neutral
    ref = copy.deepcopy(net)
    ref.trafo["tap_pos"] = ref.trafo["tap_neutral"]
    return code, net, ref, conv, n_nodes, n_buses, lin_bound


def test_simbench_mv_grids_load(grid: tuple) -> None:
    code, net, _, conv, n_nodes, n_buses, _ = grid
    assert len(net.bus) == n_buses
    assert conv.n_nodes == n_nodes
    assert conv.name == f"simbench:{code}"
    ext_bus = int(net.ext_grid.bus.iloc[0])
    assert int(conv.bus_ids[0]) == bus_map(net)[ext_bus]  # the ext_grid bus is the root
    assert set(conv.bus_ids.tolist()) <= set(net.bus.index.tolist())
    # the HV bus is the root at 110 kV, the rest is MV and voltage-limited
    assert conv.rated_kv[0] == pytest.approx(110.0)
    assert not conv.voltage_limited[0]
    assert np.all(conv.voltage_limited[1:])
    assert np.all(conv.rated_kv[1:] == conv.base_kv)
    assert conv.p_load.sum() == pytest.approx(float((net.load.p_mw * net.load.scaling).sum()))
    assert conv.base_mva == float(net.sn_mva)


def test_merged_buses_keep_lowest_index(grid: tuple) -> None:
    _, net, _, conv, *_ = grid
    bm = bus_map(net)
    bb = net.switch[(net.switch.et == "b") & net.switch.closed]
    for a, b in zip(bb.bus, bb.element, strict=True):
        assert bm[int(a)] == bm[int(b)] == min(bm[int(a)], bm[int(b)], int(a), int(b))
    # every merged group is represented by its lowest member
    for b, rep in bm.items():
        assert rep <= b
        assert int(conv.bus_ids[conv.node_index(rep)]) == rep


def test_ac_matches_pandapower_loads_only(grid: tuple) -> None:
    """power-grid-model on the converted Network vs pandapower on the net: every bus."""
    code, _, ref, conv, *_ = grid
    res = _pp_loads_only(ref)
    v0 = float(ref.ext_grid.vm_pu.iloc[0])
    v = ac_power_flow(conv, -conv.p_load, -conv.q_load, v0=v0, method="newton_raphson",
                      tolerance=1e-12)
    bm = bus_map(ref)
    buses = sorted(bm)
    idx = conv.node_indices([bm[b] for b in buses])
    err = np.abs(v[idx] - res.res_bus.vm_pu.loc[buses].to_numpy())
    assert err.max() < 1e-5, (code, float(err.max()))  # measured 1.0e-6; the issue asks 1e-3
    # the same with pandapower's pi transformer model (our magnetising split): ~3e-10
    res_pi = _pp_loads_only(ref, trafo_model="pi")
    err_pi = np.abs(v[idx] - res_pi.res_bus.vm_pu.loc[buses].to_numpy())
    assert err_pi.max() < 1e-8


@pytest.mark.parametrize(("level", "lo", "hi"), [(0.0, 0.0, 1e-4), (0.5, 5e-4, 2.5e-3),
                                                 (1.0, 2e-3, None)])
def test_lindistflow_within_documented_error(
    grid: tuple, level: float, lo: float, hi: float | None
) -> None:
    """docs/network.md: 1e-6..3e-5 without load, 1.2e-3..1.8e-3 at half, 5.1e-3..7.8e-3 full."""
    _, _, ref, conv, _, _, bound = grid
    v0 = float(ref.ext_grid.vm_pu.iloc[0])
    p, q = -level * conv.p_load, -level * conv.q_load
    v_ac = ac_power_flow(conv, p, q, v0=v0, method="newton_raphson", tolerance=1e-12)
    v_lin = lindistflow(conv, p, q, v0=v0)
    gap = np.abs(v_lin - v_ac).max()
    assert lo <= gap < (bound if hi is None else hi)


def test_per_unit_impedances_equal_pandapower(grid: tuple) -> None:
    """r, x (and line charging) against pandapower's own branch table ``net._ppc``."""
    _, _, ref, conv, *_ = grid
    res = _pp_loads_only(ref, trafo_model="pi")
    ppc, lookup = res._ppc, res._pd2ppc_lookups
    bm = bus_map(ref)
    ppc_of = {b: int(lookup["bus"][b]) for b in bm}
    node_of_ppc = {ppc_of[b]: conv.node_index(bm[b]) for b in bm}
    on = ppc["branch"][:, 10].real > 0  # BR_STATUS
    groups: dict[int, complex] = {}
    for row in ppc["branch"][on]:
        f, t = node_of_ppc.get(int(row[0].real)), node_of_ppc.get(int(row[1].real))
        if f is None or t is None:
            continue  # auxiliary bus of a line with an open end switch
        child = t if conv.parent[t] == f else f
        assert conv.parent[child] in (f, t)
        groups[child] = groups.get(child, 0j) + 1.0 / complex(row[2].real, row[3].real)
    assert len(groups) == conv.n_lines
    for child, y in groups.items():
        z = 1.0 / y
        assert conv.r[child] == pytest.approx(z.real, rel=1e-9)
        assert conv.x[child] == pytest.approx(z.imag, rel=1e-9)


# ------------------------------------------------------------------ small handmade nets
def _small_net() -> object:
    net = pp.create_empty_network(sn_mva=1.0)
    b = [pp.create_bus(net, vn_kv=20.0) for _ in range(6)]
    hv = pp.create_bus(net, vn_kv=110.0)
    pp.create_ext_grid(net, hv, vm_pu=1.02)
    pp.create_transformer_from_parameters(net, hv, b[0], sn_mva=10, vn_hv_kv=110, vn_lv_kv=20,
                                          vk_percent=10, vkr_percent=0.5, pfe_kw=0,
                                          i0_percent=0)
    pp.create_line_from_parameters(net, b[0], b[1], 1.0, 0.4, 0.3, 0, 0.3)
    pp.create_line_from_parameters(net, b[1], b[2], 2.0, 0.4, 0.3, 0, 0.3)
    pp.create_line_from_parameters(net, b[1], b[2], 2.0, 0.4, 0.3, 0, 0.3)  # parallel
    pp.create_switch(net, b[2], b[3], et="b", closed=True)  # merges 2 and 3
    pp.create_line_from_parameters(net, b[3], b[4], 1.0, 0.4, 0.3, 0, 0.3)
    ln = pp.create_line_from_parameters(net, b[4], b[5], 1.0, 0.4, 0.3, 0, 0.3)
    pp.create_switch(net, b[5], ln, et="l", closed=False)  # bus 5 drops out with the line
    net.bus.loc[b[5], "in_service"] = False
    pp.create_load(net, b[2], p_mw=0.5, q_mvar=0.1)
    pp.create_load(net, b[3], p_mw=0.25, q_mvar=0.05)
    pp.create_load(net, b[4], p_mw=1.0, q_mvar=0.2, in_service=False)
    return net


def test_small_net_conversion() -> None:
    net = _small_net()
    conv = from_pandapower(net, name="small")
    assert conv.bus_ids.tolist() == [6, 0, 1, 2, 4]  # root (HV) first, bus 3 merged into 2
    j2 = conv.node_index(2)
    assert conv.p_load[j2] == pytest.approx(0.75)  # loads of merged buses add up
    assert conv.q_load[j2] == pytest.approx(0.15)
    assert conv.p_load[conv.node_index(4)] == 0.0  # out-of-service load
    z_base = 20.0**2 / 1.0
    assert conv.r[j2] == pytest.approx(0.4 * 2.0 / 2 / z_base)  # two parallel lines
    assert conv.x[conv.node_index(1)] == pytest.approx(0.3 / z_base)
    tr = conv.node_index(0)
    assert conv.r[tr] == pytest.approx(0.005 / 10)
    assert conv.x[tr] == pytest.approx(np.sqrt(0.1**2 - 0.005**2) / 10)
    with pytest.raises(NetworkError, match="bus 7"):
        conv.node_index(7)


def test_loop_names_pandapower_buses() -> None:
    net = _small_net()
    pp.create_line_from_parameters(net, 0, 4, 1.0, 0.4, 0.3, 0, 0.3)
    with pytest.raises(NetworkError, match=r"not radial.*loop through buses .*Open a switch"):
        from_pandapower(net)


def test_off_nominal_tap_refused_or_neutral() -> None:
    net = _small_net()
    net.trafo.loc[0, ["tap_side", "tap_neutral", "tap_pos", "tap_step_percent"]] = [
        "hv", 0, 2, 1.5]
    with pytest.raises(NetworkError, match="trafo 0 .*off-nominal ratio"):
        from_pandapower(net)
    with pytest.warns(UserWarning, match="neutral tap"):
        conv = from_pandapower(net, taps="neutral")
    assert conv.n_nodes == 5


def test_unsupported_elements_refused() -> None:
    net = _small_net()
    pp.create_shunt(net, 1, q_mvar=0.1)
    with pytest.raises(NetworkError, match="shunt"):
        from_pandapower(net)


def test_missing_extra_names_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "simbench", None)
    monkeypatch.setattr(ppr, "_NET_CACHE", {})
    with pytest.raises(NetworkError, match=r"wdrmpc\[simbench\]"):
        load_network("simbench:1-MV-rural--0-sw")


def test_unknown_simbench_code() -> None:
    with pytest.raises(NetworkError, match="unknown SimBench code"):
        load_network("simbench:1-MV-rurall--0-sw")


def test_pandapower_json_file(tmp_path: object) -> None:
    net = _small_net()
    path = tmp_path / "small.json"  # type: ignore[operator]
    pp.to_json(net, str(path))
    conv = load_network(path)
    assert conv.name == "small"
    assert conv.bus_ids.tolist() == [6, 0, 1, 2, 4]
    with pytest.raises(NetworkError, match="does not exist"):
        load_network(tmp_path / "missing.json")  # type: ignore[operator]


@pytest.mark.slow
def test_simbench_mvlv_rural_three_levels_match_pandapower() -> None:
    """1-MVLV-rural-all-0-sw: 5,479 buses at 110/20/0.4 kV (15 s, 0.9 GB to load)."""
    code = "1-MVLV-rural-all-0-sw"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        net = ppr.simbench_net(code)
        conv = load_network(f"simbench:{code}")
    assert conv.n_nodes == 5477
    assert sorted(np.unique(conv.rated_kv).tolist()) == [0.4, 20.0, 110.0]
    assert int(conv.voltage_limited.sum()) == conv.n_nodes - 1
    res = _pp_loads_only(net)
    v0 = float(net.ext_grid.vm_pu.iloc[0])
    v = ac_power_flow(conv, -conv.p_load, -conv.q_load, v0=v0, method="newton_raphson",
                      tolerance=1e-12)
    bm = bus_map(net)
    buses = sorted(bm)
    idx = conv.node_indices([bm[b] for b in buses])
    assert np.abs(v[idx] - res.res_bus.vm_pu.loc[buses].to_numpy()).max() < 1e-5  # 2.7e-6
