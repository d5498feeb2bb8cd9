"""Feeders as utilities export them (issue #35, item 5) and branch ratings (item 1's
OpenDSS part): elements with no power-flow effect read and listed as ignored, a line with
an open conductor keeping its closed ones, loads that are not constant power named with
their share, controls that change P and Q refused by name; ``normamps``, ``emergamps`` and
transformer kVA per phase node, and the AC branch currents of :class:`DssFlow`; each checked
against OpenDSS."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from feeder_files import feeder_file, opendss_solve, require_feeders

dss = require_feeders()

from wdrmpc.errors import NetworkValidationError  # noqa: E402
from wdrmpc.network import DssFlow, base_voltages, load_feeder, load_network  # noqa: E402

EXPORT = feeder_file("utility_export")
#: the export's lines without its protection, meters and controls
_IGNORED_LINE = re.compile(r"^new (fuse|recloser|relay|swtcontrol|energymeter|monitor|sensor)\.",
                           re.IGNORECASE | re.MULTILINE)


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / f"{name}.dss"
    path.write_text(text)
    return path


def _load(path: Path) -> tuple[object, list[str]]:
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        net = load_network(f"dss:{path}")
    return net, [str(w.message) for w in seen if issubclass(w.category, UserWarning)]


def _opendss(path: Path) -> dict[str, float]:
    solved = opendss_solve(path)
    return dict(zip((n.lower() for n in solved.Circuit.AllNodeNames()),
                    solved.Circuit.AllBusMagPu(), strict=True))


# ------------------------------------------------------------ no power-flow effect
def test_protection_meters_and_sensors_are_read_and_listed_as_ignored(tmp_path) -> None:
    net, seen = _load(EXPORT)
    bare, bare_seen = _load(_write(tmp_path, "bare",
                                   "\n".join(line for line in EXPORT.read_text().splitlines()
                                             if not _IGNORED_LINE.match(line))))
    assert net.ignored == ("fuse.f1", "fuse.f2", "recloser.r1", "relay.rl1", "swtcontrol.sc1",
                           "energymeter.m1", "monitor.mon1", "sensor.s1")
    assert bare.ignored == ()
    assert bare_seen == []
    # one warning, by class and count
    assert seen == ["feeder 'export': 8 element(s) with no power-flow effect read and "
                    "ignored: 2 Fuse, 1 Recloser, 1 Relay, 1 SwtControl, 1 EnergyMeter, "
                    "1 Monitor, 1 Sensor (PhaseNetwork.ignored names them)"]
    # the same network as without them, and OpenDSS's voltages
    np.testing.assert_array_equal(net.p_load, bare.p_load)
    np.testing.assert_array_equal(net.m_p.toarray(), bare.m_p.toarray())
    df = base_voltages(net)
    assert (df["lindistflow"] - df["ac"]).abs().max() < 1e-3
    assert base_voltages(bare)["ac"].to_dict() == pytest.approx(df["ac"].to_dict(), abs=1e-9)


# ------------------------------------------------------------ an open conductor
def test_a_line_with_an_open_conductor_keeps_its_closed_ones(tmp_path) -> None:
    """``open line.l2 1 2``: phase b of bus q, and of r behind it, are de-energised (OpenDSS
    0.0006 p.u.); phases a and c stay, with their loads (the line was dropped whole before,
    and every load behind it reported as not connected)."""
    text = "\n".join(line for line in EXPORT.read_text().splitlines()
                     if not line.startswith(("new transformer.t1", "~ kvas", "new load.s ")))
    path = _write(tmp_path, "open", text.replace("set voltagebases",
                                                 "open line.l2 1 2\nset voltagebases"))
    net, seen = _load(path)
    names = net.node_names()
    assert {"q.1", "q.3", "r.1", "r.3"} <= set(names)
    assert "q.2" not in names
    assert "r.2" not in names
    assert net.dead_nodes == ("q.2", "r.2")
    assert net.dead_elements == ("load.qb",)
    assert seen[-1] == ("feeder 'export': 2 node(s) de-energised by an open line conductor: "
                        "q.2, r.2; left out on them: load.qb")
    # line l2 keeps the a-c block of its impedance
    k = [names.index(f"q.{i}") for i in (1, 3)]
    assert set(net.edge[i] for i in k) == {"line.l2"}
    ref = _opendss(path)
    assert ref["q.2"] < 0.01
    assert ref["r.2"] < 0.01
    df = base_voltages(net)
    assert list(df.index) == [n for n, v in ref.items() if v > 0.01]
    assert (df["lindistflow"] - df["ac"]).abs().max() < 1e-3
    # the AC check re-solves the same file on the energised nodes
    flow = DssFlow(net)
    np.testing.assert_allclose(flow.solve()[net.dss_node_index], df["ac"], atol=1e-5)
    assert np.all(np.isfinite(flow.branch_currents()[k]))


def test_a_transformer_behind_a_dead_phase_is_named(tmp_path) -> None:
    path = _write(tmp_path, "open", EXPORT.read_text().replace(
        "set voltagebases", "open line.l2 1 2\nset voltagebases"))
    with pytest.raises(NetworkValidationError, match=r"transformer\.t1: node\(s\) \[2\] of its "
                                                     r"bus are de-energised by an open line"):
        load_network(f"dss:{path}")


# ------------------------------------------------------------ loads and controls
LOADS = """\
clear
new circuit.zip basekv=12.47 pu=1.0 phases=3 bus1=src MVAsc3=2000000 MVAsc1=2000000
new linecode.lc nphases=3 r1=0.2 x1=0.4 r0=0.4 x0=1.2 units=km
new line.l1 bus1=src bus2=p phases=3 linecode=lc length=2 units=km
new load.pa bus1=p.1 phases=1 kv=7.2 kw=200 kvar=50 model=2
new load.pb bus1=p.2 phases=1 kv=7.2 kw=100 kvar=50 model=5
new load.pc bus1=p.3 phases=1 kv=7.2 kw=650 kvar=50 model=1
new load.pz bus1=p phases=3 kv=12.47 kw=50 kvar=10 model=8 zipv=[0.5 0.3 0.2 0.5 0.3 0.2 0.7]
{extra}
set voltagebases=[12.47]
calcvoltagebases
"""


def test_loads_that_are_not_constant_power_are_named_with_their_share(tmp_path) -> None:
    net, seen = _load(_write(tmp_path, "zip", LOADS.format(extra="")))
    assert sorted(net.voltage_dependent_loads) == [
        ("load.pa", 2, pytest.approx(200.0)), ("load.pb", 5, pytest.approx(100.0)),
        ("load.pz", 8, pytest.approx(50.0))]
    (msg,) = seen
    # of the feeder's 1000 kW: 20 % constant impedance, 10 % constant current, 5 % ZIP
    assert msg.startswith("feeder 'zip': 3 load(s), 35.0% of the feeder's load (kW), are not "
                          "constant power in OpenDSS; the model takes them at their nominal "
                          "P and Q")
    assert "model=2 (constant impedance) 1 load(s), 20.0%: load.pa" in msg
    assert "model=5 (constant current) 1 load(s), 10.0%: load.pb" in msg
    assert "model=8 (ZIP) 1 load(s), 5.0%: load.pz" in msg
    assert msg.endswith("Set model=1 on them in the file for constant power in both")
    constant, none = _load(_write(tmp_path, "pq", re.sub(r"model=\d", "model=1",
                                                          LOADS.format(extra=""))))
    assert constant.voltage_dependent_loads == ()
    assert none == []


def test_controls_that_change_p_and_q_are_refused_together_by_name(tmp_path) -> None:
    extra = """\
new xycurve.vv npts=4 xarray=[0.5 0.95 1.05 1.5] yarray=[1 0 0 -1]
new pvsystem.pv bus1=p phases=3 kv=12.47 kva=100 pmpp=80 irradiance=1
new storage.st bus1=p phases=3 kv=12.47 kwrated=50 kwhrated=100
new invcontrol.ic mode=voltvar vvc_curve1=vv
new expcontrol.ec pvsystemlist=[pv]
new storagecontroller.sc element=line.l1 terminal=1 elementlist=[st]
new fuse.f1 monitoredobj=line.l1 monitoredterm=1 ratedcurrent=200"""
    with pytest.raises(NetworkValidationError) as info:
        load_network(f"dss:{_write(tmp_path, 'ctl', LOADS.format(extra=extra))}")
    problems = [p.message for p in info.value.problems]
    assert len(problems) == 3  # the fuse is no problem
    assert problems[0].startswith("invcontrol.ic: OpenDSS class 'invcontrol' is not covered")
    assert "remove it and give its PVSystems a fixed kvar or pf" in problems[0]
    assert problems[1].startswith("expcontrol.ec:")
    assert "fixed kvar or pf" in problems[1]
    assert problems[2].startswith("storagecontroller.sc:")
    assert "set each Storage's kW" in problems[2]


# ------------------------------------------------------------ ratings and currents
def test_ratings_per_phase_node(tmp_path) -> None:
    net, _ = _load(EXPORT)
    names = net.node_names()
    at = {n: k for k, n in enumerate(names)}
    # line code lc rates l1 and l2 (300 A, 450 A); l3 has OpenDSS's defaults: unrated
    assert [net.rating_amps[at[f"q.{i}"]] for i in (1, 2, 3)] == [300.0] * 3
    assert [net.emerg_amps[at[f"p.{i}"]] for i in (1, 2, 3)] == [450.0] * 3
    assert np.isnan(net.rating_amps[at["r.1"]])
    assert np.isnan(net.emerg_amps[at["r.1"]])
    # the 750 kVA three-phase transformer: 250 kVA per phase; lines have no kVA
    assert [net.rating_kva[at[f"s.{i}"]] for i in (1, 2, 3)] == [250.0] * 3
    assert np.isnan(net.rating_kva[at["q.1"]])
    assert np.all(np.isnan(net.rating_amps[net.root_nodes]))
    # S = V_min I_max per phase: 0.95 x 7.1996 kV x 300 A
    s = net.rating_kva_at(0.95)
    assert s[at["q.1"]] == pytest.approx(0.95 * 12.47 / np.sqrt(3) * 300.0)
    assert s[at["s.2"]] == 250.0
    assert np.isnan(s[at["r.3"]])
    assert net.rating_kva_at(0.95, emergency=True)[at["p.1"]] == pytest.approx(
        0.95 * 12.47 / np.sqrt(3) * 450.0)
    # the IEEE 4-node feeder's lines take their wire's ampacity (530 A) through the geometry
    ieee4, _ = _load(feeder_file("ieee4_dy_unbalanced"))
    assert ieee4.rating_amps[ieee4.node_names().index("n2.1")] == 530.0
    assert ieee4.rating_kva[ieee4.node_names().index("n3.1")] == 2000.0


def test_ieee13_ratings_are_its_transformers() -> None:
    """IEEE 13 rates no line (every line has OpenDSS's defaults) and its transformers by
    their kVA: the 5000 kVA substation, the three 1666 kVA regulators, the 500 kVA XFM1."""
    net = load_feeder("ieee13")
    assert np.all(np.isnan(net.rating_amps))
    rated = {net.edge[k]: float(net.rating_kva[k]) for k in np.flatnonzero(
        np.isfinite(net.rating_kva))}
    assert rated == pytest.approx({"transformer.sub": 5000 / 3, "transformer.reg1": 1666.0,
                                   "transformer.reg2": 1666.0, "transformer.reg3": 1666.0,
                                   "transformer.xfm1": 500 / 3})


def test_dss_flow_branch_currents_are_opendss_own() -> None:
    net = load_feeder("ieee13")
    flow = DssFlow(net)
    flow.solve(load_scale=0.7)
    amps = flow.branch_currents()
    assert np.all(np.isnan(amps[net.root_nodes]))
    assert np.all(np.isfinite(np.delete(amps, net.root_nodes)))
    # OpenDSS's own per-element currents, read element by element from the same circuit
    d = flow._dss
    names = net.node_names()
    for k in np.flatnonzero(net.parent >= 0):
        d.Circuit.SetActiveElement(net.edge[k])
        ce = d.CktElement
        n_c = ce.NumConductors()
        mag = np.asarray(ce.CurrentsMagAng(), dtype=float)[0::2]
        bus, _, node = names[k].rpartition(".")
        order = list(ce.NodeOrder())
        buses = [b.lower().split(".")[0] for b in ce.BusNames()]
        t = buses.index(bus)
        c = order[t * n_c:(t + 1) * n_c].index(int(node))
        ends = [mag[c], mag[n_c + c]] if net.edge[k].startswith("line.") else [mag[t * n_c + c]]
        assert amps[k] == pytest.approx(max(ends), rel=1e-9), names[k]
    # the currents follow the load: the substation's at 0.7 x, then at 1.0 x
    sub = [names.index(f"650.{i}") for i in (1, 2, 3)]
    flow.solve(load_scale=1.0)
    full = flow.branch_currents()
    assert np.all(full[sub] > amps[sub] * 1.3)
    # at the base load, the 650-632 line's phase a carries IEEE 13's published 558 A
    assert full[names.index("632.1")] == pytest.approx(558.4, rel=0.01)
