"""Three-phase feeders: the OpenDSS reader, the phase-aware network and LinDist3Flow
(FORMULATION section 10), checked against OpenDSS itself."""

from __future__ import annotations

import dataclasses
import os
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from feeder_files import ONE_PHASE, assert_exact_sensitivities, opendss_solve, require_feeders

dss = require_feeders()

from wdrmpc.errors import NetworkError  # noqa: E402
from wdrmpc.network import (  # noqa: E402
    LinDist3Flow,
    PhaseNetwork,
    available_feeders,
    base_voltages,
    lindist3flow,
    load_feeder,
    load_network,
)
from wdrmpc.network import _opendss as odss  # noqa: E402
from wdrmpc.network._threephase import build_phase_network, gamma  # noqa: E402

#: the issue's targets: max |LinDist3Flow - OpenDSS| at the feeder's own loads (p.u.)
TARGETS = {"ieee13": 0.01, "ieee34": 0.02, "ieee123": 0.015, "ieee9500": 0.02}


@pytest.fixture(scope="module")
def feeders() -> dict[str, PhaseNetwork]:
    return {name: load_feeder(name) for name in TARGETS}


def _dss_file(tmp_path: Path, name: str, body: str) -> Path:
    path = tmp_path / f"{name}.dss"
    path.write_text(textwrap.dedent(body))
    return path


def _opendss_solve(path: Path, *commands: str) -> dict[str, float]:
    """An independent OpenDSS solve: node name -> voltage magnitude (p.u.)."""
    solved = opendss_solve(path, *commands)
    return dict(zip(solved.Circuit.AllNodeNames(), solved.Circuit.AllBusMagPu(), strict=True))


# --------------------------------------------------------------- the shipped feeders
@pytest.mark.parametrize("name", list(TARGETS))
def test_lindist3flow_meets_the_accuracy_target(feeders, name) -> None:
    df = base_voltages(feeders[name])
    err = (df["lindistflow"] - df["ac"]).abs()
    assert err.max() <= TARGETS[name], (name, err.idxmax(), err.max())
    assert list(df.columns) == ["lindistflow", "ac"]


@pytest.mark.parametrize("name", list(TARGETS))
def test_ac_column_is_opendss_on_the_original_files(feeders, name) -> None:
    net = feeders[name]
    ref = _opendss_solve(odss.feeder_path(name), *odss.FEEDER_COMMANDS.get(name, ()))
    df = base_voltages(net)
    # every energised phase node OpenDSS names, in its order (neutrals .4 left out)
    phase_nodes = [n for n in ref if n.rpartition(".")[2] in ("1", "2", "3") and ref[n] > 0]
    assert list(df.index) == phase_nodes
    np.testing.assert_allclose(df["ac"], [ref[n] for n in df.index], atol=1e-9)


def test_node_counts_and_regulators(feeders) -> None:
    # 9,501 OpenDSS nodes on IEEE 9500 less its 6 neutrals (.4) and the 2 phase nodes that
    # only the open ties WF586_48332_sw and WD701_48332_sw reach (OpenDSS: 0 V)
    assert {k: v.n_nodes for k, v in feeders.items()} == {
        "ieee13": 41, "ieee34": 95, "ieee123": 274, "ieee9500": 9501 - 6 - 2}
    for net in feeders.values():  # one model node per OpenDSS phase node, halves included
        assert sorted(net.dss_node_index.tolist()) == list(range(net.n_nodes))
    assert len(feeders["ieee13"].regulators) == 3
    assert len(feeders["ieee123"].regulators) == 7
    assert len(feeders["ieee9500"].regulators) == 18


def test_regulators_sit_at_the_taps_opendss_solves(feeders) -> None:
    _opendss_solve(odss.feeder_path("ieee13"))
    taps = {}
    for name in ("reg1", "reg2", "reg3"):
        dss.Transformers.Name(name)
        dss.Transformers.Wdg(2)
        taps[f"transformer.{name}"] = dss.Transformers.Tap()
    assert dict(feeders["ieee13"].regulators) == pytest.approx(taps, abs=1e-12)
    assert all(t > 1.0 for t in taps.values())  # the controls raised them


def test_untapped_regulators_are_far_off(feeders) -> None:
    """Reading the regulators before their controls act is what the issue warned of."""
    circuit = odss.read_dss(odss.feeder_path("ieee123"), "ieee123",
                            odss.FEEDER_COMMANDS["ieee123"])
    flat = dataclasses.replace(circuit, branches=tuple(
        dataclasses.replace(b, ratio=np.ones_like(b.ratio)) if b.regulated else b
        for b in circuit.branches))
    df = base_voltages(build_phase_network(flat))
    assert (df["lindistflow"] - df["ac"]).abs().max() > 0.05


def test_load_network_dispatches_names_and_dss_paths(feeders) -> None:
    assert available_feeders() == sorted(TARGETS)
    net = load_network("ieee13")
    assert isinstance(net, PhaseNetwork)
    again = load_network(f"dss:{odss.feeder_path('ieee13')}")
    np.testing.assert_allclose(lindist3flow(again), lindist3flow(net), atol=1e-12)
    # bus numbers per node: numeric OpenDSS names, -1 - position for the others
    names = [net.buses[b] for b in net.node_bus]
    assert [int(n) for n in names if n.isdigit()] == [b for b in net.bus_ids if b >= 0]
    assert net.bus_ids[0] == -1
    assert net.buses[0] == "sourcebus"
    assert set(net.bus_ids[np.array(names) == "rg60"]) == {-1 - net.buses.index("rg60")}


# --------------------------------------------------------------- LinDist3Flow itself
def test_blocks_follow_gamma_o_conj_z(feeders) -> None:
    """M_P = -2 Re(Gamma o conj Z), M_Q = 2 Im(Gamma o conj Z): diagonal -2r, -2x; the
    off-diagonal ab entry of M_P is r_ab - sqrt(3) x_ab."""
    net = feeders["ieee13"]
    circuit = odss.read_dss(odss.feeder_path("ieee13"))
    line = next(b for b in circuit.branches if b.name == "line.632670")
    z = line.z_pu
    k = [i for i, e in enumerate(net.edge) if e == "line.632670"]
    assert [int(net.node_phase[i]) for i in k] == [1, 2, 3]
    mp = net.m_p[np.ix_(k, k)].toarray()
    mq = net.m_q[np.ix_(k, k)].toarray()
    np.testing.assert_allclose(np.diag(mp), -2 * z.real.diagonal(), rtol=1e-12)
    np.testing.assert_allclose(np.diag(mq), -2 * z.imag.diagonal(), rtol=1e-12)
    r, x = z[0, 1].real, z[0, 1].imag
    assert mp[0, 1] == pytest.approx(r - np.sqrt(3) * x, rel=1e-12)
    g = gamma([(1, 0), (2, 0), (3, 0)])
    np.testing.assert_allclose(mp, -2 * (g * z.conj()).real, atol=1e-15)


def _dense_reference(net: PhaseNetwork, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The recursion node by node, in breadth-first order, without any factorisation."""
    n = net.n_nodes
    f = -(p + 1j * q)
    up = net.up.tocsc()
    for k in range(n - 1, -1, -1):  # children come after their parents
        # the parent phase (two primary phases behind a delta-wye transformer) and the
        # share of the flow each carries
        for j, share in zip(up[:, k].indices, up[:, k].data, strict=True):
            f[j] += share * f[k]
    fp, fq = f.real, f.imag
    w = np.zeros(n)
    t = net.t.toarray()
    mp, mq = net.m_p.toarray(), net.m_q.toarray()
    for k in range(n):
        if net.parent[k] < 0:
            w[k] = net.v0[0] ** 2
        else:
            w[k] = t[k] @ w + mp[k] @ fp + mq[k] @ fq
    return w


def test_sparse_solve_equals_the_plain_recursion(feeders) -> None:
    net = feeders["ieee123"]
    op = LinDist3Flow(net)
    p, q = op.base_injections
    np.testing.assert_allclose(op.squared(p, q), _dense_reference(net, p, q), atol=1e-12)


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), scale=st.floats(0.0, 3.0))
def test_sparse_solve_equals_the_recursion_for_any_injections(feeders, seed, scale) -> None:
    net = feeders["ieee13"]
    rng = np.random.default_rng(seed)
    p = scale * rng.normal(0.0, 0.3, net.n_nodes)
    q = scale * rng.normal(0.0, 0.3, net.n_nodes)
    np.testing.assert_allclose(LinDist3Flow(net).squared(p, q), _dense_reference(net, p, q),
                               atol=1e-11)


def test_sensitivities_are_the_exact_derivatives(feeders) -> None:
    net = feeders["ieee123"]
    op = LinDist3Flow(net)
    p, q = op.base_injections
    nodes = np.array([5, 50, 150, net.n_nodes - 1])
    kp, _ = assert_exact_sensitivities(op, p, q, nodes)
    assert kp.shape == (net.n_nodes, 4)
    # an injection raises its own voltage and leaves the source's alone
    assert np.all(kp[nodes, np.arange(4)] > 0)
    assert np.allclose(kp[net.root_nodes], 0.0)


def test_batched_injections(feeders) -> None:
    net = feeders["ieee13"]
    op = LinDist3Flow(net)
    p, q = op.base_injections
    batch = op.squared(np.stack([p, 0.5 * p]), np.stack([q, 0.5 * q]))
    np.testing.assert_allclose(batch[0], op.squared(p, q))
    np.testing.assert_allclose(batch[1], op.squared(0.5 * p, 0.5 * q))


def test_scales_to_the_9500_node_feeder(feeders) -> None:
    net = feeders["ieee9500"]
    assert net.m_p.nnz < 10 * net.n_nodes  # 3 x 3 blocks at most, nothing nodes^2
    op = LinDist3Flow(net)
    kp, _ = op.sensitivities(np.arange(0, net.n_nodes, 500))
    assert np.all(np.isfinite(kp))


def test_dss_flow_converges_on_the_9500_node_feeder(feeders) -> None:
    """IEEE 9500's base solve stalls above the AC check's 1e-6 tolerance; DssFlow takes the
    tightest 10x step that converges (1e-5) and reproduces OpenDSS's own solve there."""
    from wdrmpc.network import DssFlow, base_voltages

    net = feeders["ieee9500"]
    flow = DssFlow(net)
    assert flow.tolerance == 1e-5
    v = flow.solve(load_scale=1.0)
    ac = base_voltages(net)["ac"].to_numpy()
    np.testing.assert_allclose(v[net.dss_node_index], ac, atol=1e-4)
    assert DssFlow(feeders["ieee13"]).tolerance == 1e-6  # where it converges, as asked


VOLTAGE_GENERATOR = """\
    clear
    new circuit.gen basekv=12.47 pu=1.0 phases=3 bus1=src MVAsc3=2000000 MVAsc1=2000000
    new linecode.lc nphases=3 r1=0.3 x1=0.6 r0=0.6 x0=1.8 units=km
    new line.l1 bus1=src bus2=a phases=3 linecode=lc length=4 units=km
    new line.l2 bus1=a bus2=b phases=3 linecode=lc length=4 units=km
    new load.la bus1=a phases=3 kv=12.47 kw=900 kvar=300 model=1 vminpu=0.8
    new load.lb bus1=b phases=3 kv=12.47 kw=600 kvar=200 model=1 vminpu=0.8
    new generator.g bus1=b phases=3 kv=12.47 kw=500 model=3 minkvar=-800 maxkvar=800
    set voltagebases=[12.47]
    calcvoltagebases
"""


def test_voltage_regulating_generator_is_frozen_at_its_solved_output(tmp_path) -> None:
    """A ``model=3`` generator re-balances its kvar inside every solve (IEEE 9500's
    ``steamgen1`` cycles at its limit and never converges): the AC check holds it at its
    base-solve kW and kvar, as LinDist3Flow does, and reproduces the base solve."""
    from wdrmpc.network import DssFlow, base_voltages

    net = load_network(f"dss:{_dss_file(tmp_path, 'gen', VOLTAGE_GENERATOR)}")
    flow = DssFlow(net)
    assert flow.frozen_generators == ("g",)
    np.testing.assert_allclose(flow.solve(load_scale=1.0)[net.dss_node_index],
                               base_voltages(net)["ac"].to_numpy(), atol=1e-5)
    dss = flow._dss
    dss.Circuit.SetActiveElement("generator.g")
    q_base = dss.CktElement.TotalPowers()[1]
    flow.solve(load_scale=0.5)  # a regulating generator would absorb less at half load
    dss.Circuit.SetActiveElement("generator.g")
    assert dss.Generators.Model() == 1
    assert dss.CktElement.TotalPowers()[1] == pytest.approx(q_base, rel=1e-6)


# --------------------------------------------------------------- small feeders of our own

def test_single_phase_feeder_is_distflow_with_gamma_one(tmp_path) -> None:
    net = load_network(f"dss:{_dss_file(tmp_path, 'one', ONE_PHASE)}")
    w = lindist3flow(net, squared=True)
    names = net.node_names()
    zb = (12.47e3 / np.sqrt(3)) ** 2 / 1e6  # ohm: the 7.2 kV line-to-neutral base, 1 MVA
    r, x = 0.4 * 2 / zb, 0.8 * 2 / zb
    p_a, q_a, p_b, q_b = 0.3, 0.1, 0.2, 0.05  # MW per phase = p.u.
    w_a = 1.02**2 - 2 * (r * (p_a + p_b) + x * (q_a + q_b))
    w_b = w_a - 2 * (r * p_b + x * q_b)
    assert w[names.index("a.2")] == pytest.approx(w_a, abs=1e-9)
    assert w[names.index("b.2")] == pytest.approx(w_b, abs=1e-9)
    df = base_voltages(net)
    assert (df["lindistflow"] - df["ac"]).abs().max() < 1e-3


SPLIT_PHASE = """\
    clear
    new circuit.split basekv=12.47 pu=1.0 phases=3 bus1=src MVAsc3=2000000 MVAsc1=2000000
    new linecode.lc nphases=3 r1=0.2 x1=0.4 r0=0.4 x0=1.2 units=km
    new line.l1 bus1=src bus2=p phases=3 linecode=lc length=3 units=km
    new transformer.ct phases=1 windings=3 buses=[p.3.0, s.1.0, s.0.2] conns=[wye, wye, wye]
    ~ kvs=[7.2, 0.12, 0.12] kvas=[50, 50, 50] %rs=[0.6, 1.2, 1.2] xhl=2.04 xht=2.04 xlt=1.36
    new linecode.tpx nphases=2 rmatrix=[0.5 | 0.15 0.5] xmatrix=[0.2 | 0.15 0.2]
    ~ cmatrix=[0 | 0 0] units=kft
    new line.tx bus1=s.1.2 bus2=h.1.2 phases=2 linecode=tpx length=0.1 units=kft
    new load.h1 bus1=h.1 phases=1 kv=0.12 kw=8 kvar=2 model=1 vminpu=0.8
    new load.h2 bus1=h.2 phases=1 kv=0.12 kw=2 kvar=0.5 model=1 vminpu=0.8
    new load.h12 bus1=h.1.2 phases=1 kv=0.24 kw=10 kvar=3 model=1 vminpu=0.8
    new load.pa bus1=p.1 phases=1 kv=7.2 kw=400 kvar=100 model=1 vminpu=0.8
    set voltagebases=[12.47, 0.208]
    calcvoltagebases
"""


def test_split_phase_secondary_has_two_opposed_halves(tmp_path) -> None:
    net = load_network(f"dss:{_dss_file(tmp_path, 'split', SPLIT_PHASE)}")
    df = base_voltages(net)
    halves = ["s.1", "s.2", "h.1", "h.2"]
    assert set(halves) <= set(df.index)
    assert (df["lindistflow"] - df["ac"]).abs().max() < 2e-3
    # the heavier 120 V load on half 1 pulls half 1 lower than half 2, as in OpenDSS
    assert df.loc["h.1", "lindistflow"] < df.loc["h.2", "lindistflow"]
    assert df.loc["h.1", "ac"] < df.loc["h.2", "ac"]
    # the 240 V load is split evenly onto the halves: the secondary's load is all on phase c
    k = [net.node_names().index(f"h.{i}") for i in (1, 2)]
    assert net.p_load[k].sum() * 1e3 == pytest.approx(20.0)
    assert net.node_phase[k].tolist() == [3, 3]


DELTA = """\
    clear
    new circuit.delta basekv=4.16 pu=1.0 phases=3 bus1=src MVAsc3=2000000 MVAsc1=2000000
    new linecode.lc nphases=3 r1=0.2 x1=0.4 r0=0.4 x0=1.2 units=km
    new line.l1 bus1=src bus2=p phases=3 linecode=lc length=2 units=km
    new load.ab bus1=p.1.2 phases=1 conn=delta kv=4.16 kw=400 kvar=150 model=1 vminpu=0.8
    new load.abc bus1=p phases=3 conn=delta kv=4.16 kw=300 kvar=100 model=1 vminpu=0.8
    new capacitor.c bus1=p phases=3 kvar=150 kv=4.16
    set voltagebases=[4.16]
    calcvoltagebases
"""


def test_delta_loads_are_split_with_the_balanced_rotation(tmp_path) -> None:
    net = load_network(f"dss:{_dss_file(tmp_path, 'delta', DELTA)}")
    k = [net.node_names().index(f"p.{i}") for i in (1, 2, 3)]
    s = (net.p_load[k] + 1j * net.q_load[k]) * 1e3  # kVA per phase
    assert s.sum() == pytest.approx(700 + 250j)  # the split keeps the total
    rot = np.exp(1j * np.pi / 6) / np.sqrt(3)
    leg_ab, leg3 = (400 + 150j), (300 + 100j) / 3
    assert s[0] == pytest.approx(leg_ab * rot.conjugate() + leg3 * (rot.conjugate() + rot))
    assert s[2] == pytest.approx(leg3 * (rot.conjugate() + rot))
    assert net.q_fixed[k] * 1e3 == pytest.approx([50.0] * 3)  # the capacitor, 1 p.u.
    df = base_voltages(net)
    assert (df["lindistflow"] - df["ac"]).abs().max() < 3e-3


DELTA_WYE = """\
    clear
    new circuit.dy basekv=12.47 pu=1.0 phases=3 bus1=src MVAsc3=200000 MVAsc1=200000
    new linecode.lc nphases=3 r1=0.3 x1=0.6 r0=0.6 x0=1.8 units=km
    new line.l1 bus1=src bus2=p phases=3 linecode=lc length=2 units=km
    new load.pa bus1=p.1 phases=1 kv=7.2 kw=600 kvar=200 model=1 vminpu=0.7
    new transformer.t phases=3 windings=2 buses=[p, s] conns=[delta, wye] kvs=[12.47, 0.48]
    ~ kvas=[3000, 3000] xhl=2 %loadloss=1
    new load.s bus1=s phases=3 kv=0.48 kw=300 kvar=100 model=1 vminpu=0.7
    set voltagebases=[12.47, 0.48]
    calcvoltagebases
"""


def test_delta_wye_secondary_follows_the_ansi_lagging_phase_pair(tmp_path) -> None:
    """OpenDSS's default (LeadLag=Lag, Dy1): secondary phase k sees primary phases k, k-1.
    Pairing them so fits OpenDSS better than the other pair or none."""
    circuit = odss.read_dss(_dss_file(tmp_path, "dy", DELTA_WYE))
    assert [b.mix for b in circuit.branches if b.kind == "transformer"] == [-1]
    errors = {}
    for mix in (-1, 1, 0):
        c = dataclasses.replace(circuit, branches=tuple(
            dataclasses.replace(b, mix=mix) if b.kind == "transformer" else b
            for b in circuit.branches))
        df = base_voltages(build_phase_network(c))
        errors[mix] = (df["lindistflow"] - df["ac"]).abs().max()
    assert errors[-1] < errors[1]
    assert errors[-1] < errors[0]


FOUR_WIRE = """\
    clear
    new circuit.four basekv=4.16 pu=1.0 phases=3 bus1=src MVAsc3=2000000 MVAsc1=2000000
    new linecode.lc4 nphases=4 units=km kron=no
    ~ rmatrix=[0.3 | 0.1 0.3 | 0.1 0.1 0.3 | 0.1 0.1 0.1 0.5]
    ~ xmatrix=[0.8 | 0.3 0.8 | 0.3 0.3 0.8 | 0.3 0.3 0.3 0.9]
    ~ cmatrix=[0 | 0 0 | 0 0 0 | 0 0 0 0]
    new line.l4 bus1=src.1.2.3.0 bus2=b.1.2.3.4 phases=4 linecode=lc4 length=1.5 units=km
    new reactor.gnd bus1=b.4 bus2=b.0 phases=1 r=0.01 x=0
    new load.a bus1=b.1.4 phases=1 kv=2.4 kw=400 kvar=150 model=1 vminpu=0.8
    new load.b bus1=b.2.4 phases=1 kv=2.4 kw=150 kvar=50 model=1 vminpu=0.8
    set voltagebases=[4.16]
    calcvoltagebases
"""


def test_four_wire_line_is_kron_reduced_onto_its_phases(tmp_path) -> None:
    """An explicit neutral (node 4, grounded through a reactor) is taken at ground: the
    line is its 3 x 3 Kron reduction and loads to the neutral are wye legs."""
    net = load_network(f"dss:{_dss_file(tmp_path, 'four', FOUR_WIRE)}")
    df = base_voltages(net)
    assert "b.4" not in df.index
    assert (df["lindistflow"] - df["ac"]).abs().max() < 5e-3
    k = [net.node_names().index(f"b.{i}") for i in (1, 2, 3)]
    assert net.p_load[k].tolist() == pytest.approx([0.4, 0.15, 0.0])


# --------------------------------------------------------------- bad input
def test_missing_file_and_failed_redirect_are_named(tmp_path) -> None:
    with pytest.raises(NetworkError, match="does not exist"):
        load_network(f"dss:{tmp_path / 'nothere.dss'}")
    bad = _dss_file(tmp_path, "bad", "clear\nnew circuit.x\nredirect lines_missing.dss\n")
    with pytest.raises(NetworkError, match="lines_missing.dss"):
        load_network(f"dss:{bad}")
    with pytest.raises(NetworkError, match="needs a path"):
        load_network("dss:")


def test_cwd_is_restored_after_a_compile(tmp_path) -> None:
    cwd = os.getcwd()
    load_network(f"dss:{_dss_file(tmp_path, 'one', ONE_PHASE)}")
    assert os.getcwd() == cwd


def test_meshed_feeder_names_its_loop() -> None:
    # the distopf copy of IEEE 123 with its normally open tie Sw8 closed
    with pytest.raises(NetworkError, match=r"not radial: .*closes the loop .*54 - 94 - 93"):
        load_network(f"dss:{odss.feeder_path('ieee123')}")


def test_unsupported_element_names_itself_and_its_need(tmp_path) -> None:
    body = ONE_PHASE.replace(
        "    set voltagebases",
        "    new isource.inj bus1=b.2 phases=1 amps=5\n    set voltagebases")
    with pytest.raises(NetworkError, match=r"isource\.inj.*would need .*Load or Generator"):
        load_network(f"dss:{_dss_file(tmp_path, 'isrc', body)}")


def test_load_on_a_phase_its_bus_lacks(tmp_path) -> None:
    body = ONE_PHASE.replace(
        "    set voltagebases",
        "    new load.wrong bus1=b.3 phases=1 kv=7.2 kw=10 kvar=1\n    set voltagebases")
    with pytest.raises(NetworkError, match=r"load\.wrong: node 3 of bus 'b' is not fed"):
        load_network(f"dss:{_dss_file(tmp_path, 'wrong', body)}")


def test_missing_extra_names_it(monkeypatch) -> None:
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "distopf" else real(name, *a))
    with pytest.raises(NetworkError, match=r"wdrmpc\[threephase\]"):
        load_network("ieee13")
    monkeypatch.setitem(__import__("sys").modules, "opendssdirect", None)
    with pytest.raises(NetworkError, match=r"wdrmpc\[threephase\]"):
        odss.read_dss("x.dss")


def test_cli_exit_2_for_a_bad_dss_case(tmp_path) -> None:
    from typer.testing import CliRunner

    import wdrmpc.config
    from wdrmpc.cli import app

    base = (Path(wdrmpc.config.__file__).parent / "builtin" / "paper-38bus.toml").read_text()
    for case, msg in ((f"dss:{tmp_path / 'missing.dss'}", "does not exist"),
                      # the 38-bus devices: a bus the feeder lacks, named, and the
                      # feeder's own bus names listed (not a range of internal numbers)
                      ("ieee13", "generators: bus 2 does not exist in feeder 'ieee13' "
                                 "(16 buses; names like 650, 'rg60', 632")):
        text = "\n".join(f'case = "{case}"' if line.startswith("case =") else line
                         for line in base.splitlines())
        cfg = tmp_path / "s.toml"
        cfg.write_text(text)
        res = CliRunner().invoke(app, ["check", str(cfg)])
        assert res.exit_code == 2, res.output
        assert msg in res.output
        assert "Traceback" not in res.output
