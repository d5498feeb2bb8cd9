"""Every reader reports all the problems of its input at once (issue #32, item 6).

MATPOWER files, pandapower nets, OpenDSS feeders and the phase network built from them
collect what they find into one :class:`~wdrmpc.errors.NetworkValidationError` (the
error :class:`~wdrmpc.network.Network` raises), each problem naming its element.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from feeder_files import ONE_PHASE as FEEDER_ONE_PHASE
from wdrmpc.errors import NetworkError, NetworkValidationError
from wdrmpc.network import from_pandapower, load_network


def _problems(call: Any, *args: Any, **kwargs: Any) -> NetworkValidationError:
    with pytest.raises(NetworkValidationError) as info:
        call(*args, **kwargs)
    err = info.value
    assert isinstance(err, NetworkError)  # callers catching NetworkError still do
    return err


def _assert_lists(err: NetworkValidationError, texts: list[str]) -> None:
    """The error holds exactly these problems, in order, and its message lists them."""
    msg = str(err)
    assert msg.startswith(f"network {err.network!r} has {len(texts)} problems:"), msg
    assert len(err.problems) == len(texts), msg
    for i, (problem, text) in enumerate(zip(err.problems, texts, strict=True), 1):
        assert text in problem.message, (text, problem.message)
        assert f"  {i}. {problem.message}" in msg


# ------------------------------------------------------------------------ MATPOWER
def _case(tmp_path: Path, buses: list[tuple[Any, ...]], branches: list[tuple[Any, ...]],
          trailer: str = "", name: str = "bad", base_mva: float = 1.0) -> Path:
    """A MATPOWER file: buses ``(BUS_I, BUS_TYPE, PD, GS)``, branches ``(F_BUS, T_BUS,
    BR_R, BR_X, BR_B, TAP)``."""
    bus_rows = "\n".join(f"\t{b}\t{t}\t{pd}\t5\t{gs}\t0\t1\t1\t0\t12.66\t1\t1.1\t0.9;"
                         for b, t, pd, gs in buses)
    br_rows = "\n".join(f"\t{f}\t{t}\t{r}\t{x}\t{bb}\t0\t0\t0\t{tap}\t0\t1\t-360\t360;"
                        for f, t, r, x, bb, tap in branches)
    path = tmp_path / f"{name}.m"
    path.write_text(f"function mpc = {name}\nmpc.version = '2';\nmpc.baseMVA = {base_mva};\n"
                    f"mpc.bus = [\n{bus_rows}\n];\n"
                    "mpc.gen = [\n\t1\t0\t0\t10\t-10\t1\t100\t1\t10\t0;\n];\n"
                    f"mpc.branch = [\n{br_rows}\n];\n{trailer}\n")
    return path


def _buses(n: int) -> list[tuple[Any, ...]]:
    return [(1, 3, 0, 0)] + [(k, 1, 10, 0) for k in range(2, n + 1)]


def test_matpower_bus_and_branch_problems_together(tmp_path: Path) -> None:
    buses = [(1, 3, 0, 0), (2, 1, 10, 0), (3, 1, 10, 0.1), (4, 1, "NaN", 0), (5, 1, 10, 0)]
    branches = [(1, 2, 0.1, 0.1, 0, 0), (2, 3, 0.1, 0.1, 0, 1.05), (3, 4, -0.1, 0.1, 0, 0),
                (4, 5, 0.1, 0.1, 0.02, 0), (2, 9, 0.1, 0.1, 0, 0)]
    err = _problems(load_network, _case(tmp_path, buses, branches))
    _assert_lists(err, [
        "bad: PD is NaN at buses [4]",
        "bad: bus shunts (GS/BS) at buses [3] are not supported",
        "bad: line 2-3 is a transformer (ratio 1.05, shift 0)",
        "bad: line 3-4 has zero or negative impedance (r = -0.1, x = 0.1)",
        "bad: line 4-5 has line charging BR_B = 0.02",
        "bad: line 2-9 (branch row 5) ends at bus 9, which is not an in-service bus",
    ])
    assert [(p.element, p.field, p.ids) for p in err.problems][:3] == [
        ("bus", "PD", (4,)), ("bus", "GS, BS", (3,)), ("line", "TAP, SHIFT", (2, 3))]
    # the NaN load and the bad line are not reported a second time by the array checks,
    # and no island is reported behind the branch that could not be placed
    assert "not finite" not in str(err)
    assert "not connected" not in str(err)


def test_matpower_every_loop_and_the_island(tmp_path: Path) -> None:
    branches = [(1, 2, 0.1, 0.1, 0, 0), (2, 3, 0.1, 0.1, 0, 0), (3, 1, 0.1, 0.1, 0, 0),
                (3, 4, 0, 0, 0, 0), (4, 2, 0.1, 0.1, 0, 0), (5, 6, 0.1, 0.1, 0, 0)]
    err = _problems(load_network, _case(tmp_path, _buses(6), branches))
    _assert_lists(err, [
        "bad: line 3-4 has zero or negative impedance",
        "bus 3 would have two parents (buses 1 and 2); branches form a loop through buses "
        "1-2-3-1",
        "bus 4 would have two parents (buses 2 and 3); branches form a loop through buses "
        "1-3-4-2-1",
        "bad: buses [5, 6] are not connected to the root bus 1 (an island)",
    ])
    assert [p.ids for p in err.problems[1:]] == [(1, 2, 3), (1, 3, 4, 2), (5, 6)]


def test_matpower_reader_and_array_problems_together(tmp_path: Path) -> None:
    # no reference bus (the tree is not checked) beside a transformer; and a transformer
    # beside a base the array checks refuse
    no_ref = [(1, 1, 0, 0)] + _buses(3)[1:]
    branches = [(1, 2, 0.1, 0.1, 0, 0), (2, 3, 0.1, 0.1, 0, 1.05)]
    _assert_lists(_problems(load_network, _case(tmp_path, no_ref, branches, name="noref")), [
        "noref: a radial feeder needs exactly one reference bus (BUS_TYPE 3), found none",
        "noref: line 2-3 is a transformer",
    ])
    err = _problems(load_network, _case(tmp_path, _buses(3), branches, base_mva=-1))
    _assert_lists(err, ["bad: line 2-3 is a transformer",
                        "base_mva must be a positive number, got -1.0"])


def test_matpower_code_and_missing_columns_together(tmp_path: Path) -> None:
    path = tmp_path / "short.m"
    path.write_text(
        "function mpc = short\nmpc.version = '2';\nmpc.baseMVA = 1;\n"
        "mpc.bus = [\n\t1\t3\t0\t0;\n\t2\t1\t1\t1;\n];\n"
        "mpc.gen = [\n\t1\t0\t0\t10\t-10\t1\t100\t1\t10\t0;\n];\n"
        "mpc.branch = [\n\t1\t2\t0.1\t0.1;\n];\n"
        "mpc.branch(:, BR_R) = 2 * mpc.branch(:, BR_R);\n"
        "mpc.bus(:, PD) = 3 * mpc.bus(:, PD);\n")
    _assert_lists(_problems(load_network, path), [
        "short: the case modifies its data in MATLAB code that wdrmpc does not understand: "
        "'mpc.branch(:,BR_R)=2*mpc.branch(:,BR_R);'",
        "does not understand: 'mpc.bus(:,PD)=3*mpc.bus(:,PD);'",
        "short: mpc.bus has no column BASE_KV",
    ])


def test_matpower_every_short_row_of_both_matrices(tmp_path: Path) -> None:
    path = _case(tmp_path, _buses(4), [(1, 2, 0.1, 0.1, 0, 0), (2, 3, 0.1, 0.1, 0, 0),
                                       (3, 4, 0.1, 0.1, 0, 0)])
    text = path.read_text().replace("\t3\t1\t10\t5\t0", "\t3\t1", 1)
    text = text.replace("\t3\t4\t0.1\t0.1\t0\t0\t0\t0\t0\t0\t1\t-360\t360;", "\t3\t4\t0.1;")
    path.write_text(text)
    _assert_lists(_problems(load_network, path), [
        "bad: mpc.bus row 3 has 10 columns, the other rows 13",
        "bad: mpc.branch row 3 has 3 columns, the other rows 13",
    ])


def test_the_cli_lists_every_problem_and_exits_2(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    import wdrmpc.config
    from wdrmpc.cli import app

    buses = [(1, 3, 0, 0), (2, 1, 10, 0.1), (3, 1, 10, 0)]
    case = _case(tmp_path, buses, [(1, 2, 0.1, 0.1, 0, 0), (2, 3, 0.1, 0.1, 0.02, 1.05)])
    base = (Path(wdrmpc.config.__file__).parent / "builtin" / "paper-38bus.toml").read_text()
    cfg = tmp_path / "s.toml"
    cfg.write_text("\n".join(f'case = "{case}"' if line.startswith("case =") else line
                             for line in base.splitlines()))
    res = CliRunner().invoke(app, ["check", str(cfg)])
    assert res.exit_code == 2, res.output
    assert "network 'bad' has 3 problems:" in res.output
    for text in ("bus shunts (GS/BS) at buses [2]", "line 2-3 is a transformer",
                 "line 2-3 has line charging"):
        assert text in res.output
    assert "Traceback" not in res.output


# ------------------------------------------------------------------------ pandapower
def _pandapower_net() -> Any:
    pp = pytest.importorskip("pandapower")
    net = pp.create_empty_network(sn_mva=1.0)
    b = [pp.create_bus(net, vn_kv=20.0) for _ in range(5)]
    hv = pp.create_bus(net, vn_kv=110.0)
    pp.create_ext_grid(net, hv, vm_pu=1.02)
    pp.create_transformer_from_parameters(net, hv, b[0], sn_mva=10, vn_hv_kv=110, vn_lv_kv=20,
                                          vk_percent=10, vkr_percent=0.5, pfe_kw=0,
                                          i0_percent=0)
    for f, t in ((0, 1), (1, 2), (2, 3), (3, 4)):
        pp.create_line_from_parameters(net, b[f], b[t], 1.0, 0.4, 0.3, 0, 0.3)
    pp.create_load(net, b[2], p_mw=0.5, q_mvar=0.1)
    return pp, net


def test_pandapower_every_problem_of_the_net() -> None:
    pp, net = _pandapower_net()
    assert from_pandapower(net).n_nodes == 6
    pp.create_shunt(net, 1, q_mvar=0.1)  # not representable
    pp.create_ext_grid(net, 0)  # a second source
    net.trafo.loc[0, ["tap_side", "tap_neutral", "tap_pos", "tap_step_percent"]] = [
        "hv", 0, 2, 1.5]  # off-nominal
    pp.create_line_from_parameters(net, 0, 4, 1.0, 0.4, 0.3, 0, 0.3)  # a loop
    pp.create_line_from_parameters(net, 1, 3, 1.0, -0.4, 0.3, 0, 0.3)  # a second, negative r
    net.load.loc[0, "p_mw"] = float("nan")  # the array checks' problem
    err = _problems(from_pandapower, net, name="small")
    _assert_lists(err, [
        "small: the net has in-service shunt elements (indices [0])",
        "small: a radial feeder needs exactly one in-service ext_grid, found 2",
        "small: trafo 0 (bus 5-0) has an off-nominal ratio 1.03",
        "small: line 5 (bus 1-3) has zero or negative impedance",
        "not radial: bus 3 would have two parents (buses 1 and 4); branches form a loop "
        "through buses 0-4-3-1-0",
        "not radial: bus 3 would have two parents (buses 1 and 2); branches form a loop "
        "through buses 1-2-3-1",
        "p_load is not finite at buses [2]",
    ])
    assert [(p.element, p.field) for p in err.problems[:3]] == [
        ("shunt", "in_service"), ("ext_grid", "bus"), ("trafo", "tap_pos")]
    assert all("Open a switch or set a line out of service." in p.message
               for p in err.problems[4:6])


def test_pandapower_switches_and_voltage_levels_together() -> None:
    pp, net = _pandapower_net()
    other = pp.create_bus(net, vn_kv=10.0)
    pp.create_switch(net, 4, other, et="b", closed=True)  # merges 10 kV into 20 kV
    pp.create_switch(net, 2, 3, et="b", closed=True, z_ohm=0.5)  # not ideal
    pp.create_line_from_parameters(net, 0, 1, 1.0, 0.4, 0.3, 0, 0.3)  # parallel: combined
    net.line.loc[3, "r_ohm_per_km"] = float("nan")
    _assert_lists(_problems(from_pandapower, net, name="sw"), [
        "switch 1 (bus 2-3) is closed with z_ohm = 0.5",
        "sw: a closed switch merges bus 6 (10 kV) into bus 4 (20 kV)",
        "sw: line 2 (bus 2-3) connects buses that closed bus-bus switches merge into bus 2",
        "sw: line 3 (bus 3-4) has a NaN resistance or reactance",
    ])


# ------------------------------------------------------------------------ OpenDSS
#: the shared one-phase feeder (feeder_files.ONE_PHASE) with room for extra elements
ONE_PHASE = FEEDER_ONE_PHASE.replace("    set voltagebases", "{extra}\n    set voltagebases")
LINE = "phases=1 r1=0.4 x1=0.8 r0=0.4 x0=0.8 c1=0 c0=0 length=2 units=km"
BAD = f"""\
    new isource.inj bus1=b.2 phases=1 amps=5
    new fault.f1 bus1=a.2 phases=1 r=1000
    new load.wrong bus1=b.3 phases=1 kv=7.2 kw=10 kvar=1
    new line.l3 bus1=src.2 bus2=b.2 {LINE}
    new line.l4 bus1=a.1 bus2=c.1 {LINE}
    new load.lc bus1=c.1 phases=1 kv=7.2 kw=10 kvar=1"""


def _dss(tmp_path: Path, extra: str) -> Path:
    pytest.importorskip("opendssdirect")
    path = tmp_path / f"feeder{len(list(tmp_path.iterdir()))}.dss"
    path.write_text(textwrap.dedent(ONE_PHASE.format(extra=extra)))
    return path


def test_opendss_reader_and_phase_network_problems_together(tmp_path: Path) -> None:
    path = _dss(tmp_path, BAD)
    assert load_network(f"dss:{_dss(tmp_path, '')}").n_buses == 3
    err = _problems(load_network, f"dss:{path}")
    _assert_lists(err, [
        "isource.inj: OpenDSS class 'isource' is not covered",
        "fault.f1: OpenDSS class 'fault' is not covered",
        "the feeder is not radial: line.l2 closes the loop src - a - b - src",
        "line.l4: node(s) [1] of bus 'a' are not fed from the source",
        "load.wrong: node 3 of bus 'b' is not fed",
    ])
    assert err.network == "one"
    assert [p.element for p in err.problems] == ["isource", "fault", "line", "line", "load"]
    # load.lc sits below line.l4, already reported: not reported again
    assert "load.lc" not in str(err)


def test_protection_devices_load_as_the_elements_they_watch(tmp_path: Path) -> None:
    """A utility export's fuses, reclosers and relays have no power-flow effect until they
    operate: the feeder reads as without them (they were refused at the first one). One
    that operates in the solve opens its line, and the reader names what that strands."""
    plain = load_network(f"dss:{_dss(tmp_path, '')}")
    extra = """\
    new fuse.f1 monitoredobj=line.l2 monitoredterm=1 ratedcurrent=100
    new recloser.r1 monitoredobj=line.l1 monitoredterm=1 phasetrip=400 groundtrip=400
    new relay.rl1 monitoredobj=line.l1 monitoredterm=1 type=current phasetrip=400 groundtrip=400"""
    guarded = load_network(f"dss:{_dss(tmp_path, extra)}")
    assert guarded.n_buses == plain.n_buses == 3
    np.testing.assert_array_equal(guarded.p_load, plain.p_load)
    np.testing.assert_allclose(guarded.m_p.toarray(), plain.m_p.toarray(), rtol=0, atol=0)
    # OpenDSS's default recloser settings trip on this load: the solve opens line.l1
    tripped = "\n    new recloser.r1 monitoredobj=line.l1 monitoredterm=1"
    with pytest.raises(NetworkValidationError, match=r"load.la on bus 'a' is not connected "
                                                     r"to the source"):
        load_network(f"dss:{_dss(tmp_path, tripped)}")


def test_read_dss_alone_raises_every_element_problem(tmp_path: Path) -> None:
    from wdrmpc.network import _opendss as odss

    err = _problems(odss.read_dss, _dss(tmp_path, BAD))
    _assert_lists(err, ["isource.inj: OpenDSS class 'isource'",
                        "fault.f1: OpenDSS class 'fault'"])


def test_opendss_a_left_out_series_element_hides_no_load(tmp_path: Path) -> None:
    # the shunt reactor is refused; the series capacitor too, and the load behind it is
    # not reported as unconnected (it would be connected through the capacitor)
    extra = """\
    new reactor.shunt bus1=a.2 phases=1 kvar=50
    new capacitor.series bus1=b.2 bus2=d.2 phases=1 kvar=100 kv=7.2
    new load.ld bus1=d.2 phases=1 kv=7.2 kw=10 kvar=1"""
    _assert_lists(_problems(load_network, f"dss:{_dss(tmp_path, extra)}"), [
        "reactor.shunt: a shunt reactor is not covered",
        "capacitor.series: a series capacitor is not covered",
    ])


def test_a_long_list_is_cut_in_the_message_not_in_problems() -> None:
    from wdrmpc.errors import ValidationProblem

    many = [ValidationProblem("line", "BR_B", (k, k + 1), f"problem {k}") for k in range(1, 103)]
    err = NetworkValidationError(many, network="big")
    msg = str(err)
    assert msg.startswith("network 'big' has 102 problems:")
    assert "  100. problem 100" in msg
    assert "problem 101" not in msg
    assert msg.endswith("... and 2 more (every one is in the error's problems)")
    assert len(err.problems) == 102
