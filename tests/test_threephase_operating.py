"""LinDist3Flow at a solved operating point, and the regulators and capacitors as OpenDSS's
own control loop runs them hour by hour (``network.operate``), against OpenDSS."""

from __future__ import annotations

import numpy as np
import pytest

from feeder_files import assert_exact_sensitivities, feeder_file, require_feeders

dss = require_feeders()

from wdrmpc.errors import DataError, NetworkError  # noqa: E402
from wdrmpc.network import (  # noqa: E402
    DssFlow,
    LinDist3Flow,
    OperatingPoint,
    daily_load_shape,
    load_network,
    network_at,
    operate,
)
from wdrmpc.network._opendss import feeder_path, read_dss  # noqa: E402
from wdrmpc.network._threephase import build_phase_network  # noqa: E402

D = dss.dss if hasattr(dss, "dss") else dss
IEEE4 = feeder_file("ieee4_dy_unbalanced")
#: a voltage CapControl on IEEE 13's cap1 (bus 675, phase a): off above 1.0 p.u., on below
#: 0.97 (2401.8 V base), which switches it over the day's load shape
CAPCONTROL = ("new capcontrol.cc1 capacitor=cap1 element=line.692675 terminal=2 type=voltage "
              "ptratio=1 ptphase=1 onsetting=2330 offsetting=2402 delay=1 deadtime=0",)


@pytest.fixture(scope="module")
def net13():
    return load_network("ieee13")


@pytest.fixture(scope="module")
def day13(net13):
    return operate(net13, daily_load_shape(net13))


def _error(model: LinDist3Flow, flow: DssFlow, scale: float) -> float:
    """max |model - OpenDSS| over the covered nodes at ``scale`` times the loads (the taps
    and states the flow holds)."""
    v = flow.solve(load_scale=scale)
    p, q = flow.injections(load_scale=scale)
    i = flow.network.dss_node_index
    return float(np.max(np.abs(np.sqrt(model.squared(p, q))[i] - v[i])))


def test_phasors_are_the_solve(net13) -> None:
    flow = DssFlow(net13)
    vm = flow.solve(load_scale=0.8)
    v = flow.phasors()
    np.testing.assert_allclose(np.abs(v), vm, atol=1e-12)
    names = net13.node_names()
    ang = np.degrees(np.angle(v[[names.index("650.1"), names.index("650.2")]]))
    assert abs(ang[0]) < 1.0
    assert abs(ang[1] + 120.0) < 1.0


@pytest.mark.parametrize(("case", "scale"), [("ieee13", 1.2), ("ieee13", 0.5), ("dy", 1.0)])
def test_the_model_is_exact_at_its_operating_point(net13, case, scale) -> None:
    net = net13 if case == "ieee13" else load_network(f"dss:{IEEE4}")
    flow = DssFlow(net)
    op = flow.operating_point(load_scale=scale)
    model = LinDist3Flow(net, op)
    w = model.squared(op.p_inj, op.q_inj)
    np.testing.assert_allclose(np.sqrt(w), np.abs(op.v), atol=1e-9)
    assert _error(LinDist3Flow(net), flow, scale) > 0.001  # the balanced model is not


def test_the_model_is_exact_at_an_operating_point_with_devices(net13) -> None:
    k = [net13.node_names().index("675.1"), net13.node_names().index("634.2")]
    flow = DssFlow(net13, k)
    op = flow.operating_point([300.0, -150.0], [50.0, 0.0], 1.1)
    model = LinDist3Flow(net13, op)
    np.testing.assert_allclose(np.sqrt(model.squared(op.p_inj, op.q_inj)), np.abs(op.v),
                               atol=1e-9)
    # 50 kW more at 675.1: the model's change within 20 % of OpenDSS's (15 % measured, the
    # lossless slope), and no further than the balanced model's (its own change)
    p = op.p_inj.copy()
    p[k[0]] += 0.05
    dv_ac = flow.solve([350.0, -150.0], [50.0, 0.0]) - np.abs(op.v)
    i = net13.dss_node_index
    off = []
    for m in (model, LinDist3Flow(net13)):
        dv = np.sqrt(m.squared(p, op.q_inj)) - np.sqrt(m.squared(op.p_inj, op.q_inj))
        off.append(float(np.max(np.abs(dv[i] - dv_ac[i]))))
    assert off[0] < 0.2 * np.max(np.abs(dv_ac[i]))
    assert off[0] <= off[1]
    lossy = LinDist3Flow(net13, op, loss_slope=True)
    dv = np.sqrt(lossy.squared(p, op.q_inj)) - np.abs(op.v)
    assert np.max(np.abs(dv[i] - dv_ac[i])) < 0.5 * off[0]


def test_linearised_at_the_base_solve_meets_the_target_at_1_2x(net13) -> None:
    """Issue #35's target: IEEE 13 at 1.2x its loads within 0.005 p.u. (0.0121 with the
    linearisation around balanced 1 p.u.); the taps frozen at the base solve, as the
    model assumes them, in both."""
    flow = DssFlow(net13)
    at_base = LinDist3Flow(net13, flow.operating_point(load_scale=1.0))
    balanced = LinDist3Flow(net13)
    assert _error(balanced, flow, 1.2) > 0.011
    assert _error(at_base, flow, 1.2) <= 0.005
    assert _error(at_base, flow, 1.1) < _error(balanced, flow, 1.1)


@pytest.mark.parametrize("case", ["ieee123", "dy", "ieee34-pq"])
def test_the_loss_slope_is_closer_around_the_operating_point(case) -> None:
    """With every load constant power in OpenDSS (as the model takes them; IEEE 123's and
    the Dy feeder's are, or mostly), the losses' slope at the 1.0x solve brings the model
    nearer OpenDSS at 0.9x and 1.1x than the lossless slope (IEEE 34 with its own
    voltage-dependent loads is the counter-example, docs/network.md); exact at the solve
    either way."""
    if case == "dy":
        net = load_network(f"dss:{IEEE4}")
    elif case == "ieee34-pq":
        net = build_phase_network(read_dss(feeder_path("ieee34"), "ieee34",
                                           ("batchedit load..* model=1",)))
    else:
        net = load_network(case)
    flow = DssFlow(net)
    op = flow.operating_point(load_scale=1.0)
    lossless, lossy = LinDist3Flow(net, op), LinDist3Flow(net, op, loss_slope=True)
    np.testing.assert_allclose(np.sqrt(lossy.squared(op.p_inj, op.q_inj)), np.abs(op.v),
                               atol=1e-9)
    for s in (0.9, 1.1):
        assert _error(lossy, flow, s) < 0.8 * _error(lossless, flow, s)


def test_balanced_operating_point_keeps_the_blocks(net13) -> None:
    a = np.exp(-2j * np.pi / 3 * (net13.node_phase - 1)) * 1.02
    p, q = LinDist3Flow(net13).base_injections
    op = LinDist3Flow(net13, OperatingPoint(a, p, q))
    plain = LinDist3Flow(net13)
    cols = [5, 17, 30]
    for x, y in zip(op.sensitivities(cols), plain.sensitivities(cols), strict=True):
        np.testing.assert_allclose(x, y, atol=1e-13)
    # the offset puts the model at 1.02 p.u. everywhere at those injections
    np.testing.assert_allclose(op.squared(p, q), 1.02**2, atol=1e-12)


@pytest.mark.parametrize(("case", "loss_slope"),
                         [("ieee13", False), ("dy", False), ("ieee13", True), ("dy", True)])
def test_sensitivities_are_the_models_own(net13, case, loss_slope) -> None:
    """The columns are the differences of the model's voltages (the delta-wye feeder takes
    the complex flow spread)."""
    net = net13 if case == "ieee13" else load_network(f"dss:{IEEE4}")
    model = LinDist3Flow(net, DssFlow(net).operating_point(load_scale=0.9),
                         loss_slope=loss_slope)
    p, q = model.base_injections
    cols = np.arange(3, net.n_nodes, max(1, net.n_nodes // 6))
    assert_exact_sensitivities(model, p, q, cols)


def test_a_bad_operating_point_is_named(net13) -> None:
    p, q = LinDist3Flow(net13).base_injections
    v = np.ones(net13.n_nodes, dtype=complex)
    with pytest.raises(DataError, match="has 41 phase nodes"):
        LinDist3Flow(net13, OperatingPoint(v[:5], p, q, label="x"))
    v[3] = np.nan
    with pytest.raises(DataError, match="did not converge"):
        LinDist3Flow(net13, OperatingPoint(v, p, q))
    with pytest.raises(DataError, match="loss_slope needs an operating_point"):
        LinDist3Flow(net13, loss_slope=True)


def _plain_day(case: str, shape: np.ndarray, commands: tuple[str, ...] = ()) -> np.ndarray:
    """OpenDSS alone: the file solved with its controls, then each hour at its load
    multiplier with the static control loop; each RegControl's TapNumber per hour."""
    D.Text.Command(f'compile "{feeder_path(case)}"')
    for c in commands:
        D.Text.Command(c)
    D.Solution.Solve()
    names = D.RegControls.AllNames()
    out = []
    for mult in shape:
        D.Text.Command("set controlmode=static")
        D.Text.Command(f"set loadmult={mult:.12g}")
        D.Solution.Solve()
        assert D.Solution.Converged()
        row = []
        for name in names:
            D.RegControls.Name(name)
            row.append(D.RegControls.TapNumber())
        out.append(row)
    return np.array(out)


def test_taps_are_opendss_own_control_loop(day13) -> None:
    shape = daily_load_shape("ieee13")
    np.testing.assert_array_equal(day13.taps, _plain_day("ieee13", shape))
    assert day13.regulators == ("reg1", "reg2", "reg3")
    np.testing.assert_array_equal(day13.tap_operations,
                                  np.abs(np.diff(day13.taps, axis=0)).sum(axis=0))
    assert day13.tap_operations.sum() > 0
    assert day13.converged.all()


def test_ratios_at_the_taps_are_a_fresh_read_at_those_taps(day13, net13) -> None:
    h = int(np.argmax(np.abs(day13.taps - day13.initial_taps).sum(axis=1)))
    taps = [f"transformer.{r}.taps=[1.0 {1.0 + 0.00625 * int(n):.12g}]"
            for r, n in zip(day13.regulators, day13.taps[h], strict=True)]
    fresh = build_phase_network(read_dss(feeder_path("ieee13"), "ieee13",
                                         (*taps, "set controlmode=off")))
    built = day13.network_at(h)
    assert not np.allclose(built.ratio, net13.ratio)
    np.testing.assert_allclose(built.ratio, fresh.ratio, atol=1e-12)
    np.testing.assert_allclose(built.t.toarray(), fresh.t.toarray(), atol=1e-12)
    np.testing.assert_allclose(built.q_fixed, fresh.q_fixed, atol=1e-12)
    same = network_at(net13, net13.ratio, net13.q_fixed)
    np.testing.assert_allclose(same.t.toarray(), net13.t.toarray(), atol=1e-15)


@pytest.mark.parametrize(("case", "frozen_above", "rebuilt_below"),
                         [("ieee13", 0.015, 0.008), ("ieee123", 0.03, 0.004)])
def test_the_rebuilt_model_follows_the_controls(case, frozen_above, rebuilt_below) -> None:
    """Over the feeder's own day, against OpenDSS with its controls acting: the model at
    each hour's taps stays within its base-load accuracy; at the taps of the base solve it
    does not (IEEE 123's light hours: 0.04 p.u.)."""
    net = load_network(case)
    day = operate(net, daily_load_shape(net))
    frozen = LinDist3Flow(net)
    i = net.dss_node_index
    worst_frozen, worst_rebuilt = 0.0, 0.0
    for h in range(day.hours):
        ac = day.ac_vm_pu[h][i]
        s = day.load_scale[h]
        v_f = np.sqrt(frozen.squared(net.p_fixed - s * net.p_load, net.q_fixed - s * net.q_load))
        v_r = np.sqrt(day.model(h).squared(day.p_inj[h], day.q_inj[h]))
        worst_frozen = max(worst_frozen, float(np.max(np.abs(v_f[i] - ac))))
        worst_rebuilt = max(worst_rebuilt, float(np.max(np.abs(v_r[i] - ac))))
        for op in (day.model(h, at_operating_point=True), day.model(h, loss_slope=True)):
            np.testing.assert_allclose(np.sqrt(op.squared(day.p_inj[h], day.q_inj[h]))[i],
                                       ac, atol=1e-9)
    assert worst_frozen > frozen_above
    assert worst_rebuilt < rebuilt_below


def test_capacitor_states_enter_the_fixed_injections() -> None:
    net = build_phase_network(read_dss(feeder_path("ieee13"), "ieee13cc", CAPCONTROL))
    day = operate(net, daily_load_shape("ieee13"))
    assert day.capacitors == ("cap1", "cap2")
    assert day.capacitor_switchings[0] >= 1
    assert day.capacitor_switchings[1] == 0
    h = int(np.flatnonzero(day.capacitor_states[:, 0] == 0)[0])
    off = build_phase_network(read_dss(feeder_path("ieee13"), "ieee13",
                                       ("capacitor.cap1.states=[0]", "set controlmode=off")))
    np.testing.assert_allclose(day.network_at(h).q_fixed, off.q_fixed, atol=1e-12)
    assert not np.allclose(day.network_at(h).q_fixed, net.q_fixed)
    i = net.dss_node_index
    rebuilt = np.sqrt(day.model(h).squared(day.p_inj[h], day.q_inj[h]))[i]
    assert np.max(np.abs(rebuilt - day.ac_vm_pu[h][i])) < 0.005


def test_device_forecasts_go_into_the_solve(net13) -> None:
    k = net13.node_names().index("675.1")
    day = operate(net13, [0.9, 0.9], nodes=[k], p_kw=[[0.0], [300.0]], q_kvar=[[0.0], [0.0]])
    flow = DssFlow(net13, [k])
    flow.solve_with_controls([300.0], [0.0], 0.9)
    np.testing.assert_allclose(day.ac_vm_pu[1], flow.solve([300.0], [0.0], 0.9), atol=1e-5)
    assert day.p_inj[1][k] - day.p_inj[0][k] == pytest.approx(0.3)


def test_bad_schedules_are_named(net13, day13) -> None:
    with pytest.raises(NetworkError, match="load_scale needs one finite positive"):
        operate(net13, [1.0, -1.0])
    with pytest.raises(NetworkError, match=r"p_kw needs shape \(2, 1\)"):
        operate(net13, [1.0, 0.9], nodes=[10], p_kw=[1.0, 2.0])
    with pytest.raises(NetworkError, match="outside the schedule's 0 .. 23"):
        day13.network_at(24)
    with pytest.raises(NetworkError, match="ratio and q_fixed need 41 finite values"):
        network_at(net13, net13.ratio[:3], net13.q_fixed)
    with pytest.raises(NetworkError, match="ratios positive"):
        network_at(net13, -net13.ratio, net13.q_fixed)


@pytest.mark.slow
def test_ieee9500_over_its_day() -> None:
    """IEEE 9500 over its own day (about 20 s): every hour converges, the regulators move,
    and the model rebuilt at each hour's taps is within its base-load accuracy."""
    net = load_network("ieee9500")
    day = operate(net, daily_load_shape(net))
    assert day.converged.all()
    assert day.tap_operations.sum() > 0
    i = net.dss_node_index
    frozen = LinDist3Flow(net)
    for h in (4, 16):
        s = day.load_scale[h]
        v_f = np.sqrt(frozen.squared(net.p_fixed - s * net.p_load, net.q_fixed - s * net.q_load))
        v_r = np.sqrt(day.model(h).squared(day.p_inj[h], day.q_inj[h]))
        assert np.max(np.abs(v_r[i] - day.ac_vm_pu[h][i])) < 0.016
        assert np.max(np.abs(v_r[i] - day.ac_vm_pu[h][i])) <= \
            np.max(np.abs(v_f[i] - day.ac_vm_pu[h][i])) + 1e-12


def test_a_feeder_without_controls() -> None:
    net = load_network(f"dss:{IEEE4}")
    day = operate(net, [0.5, 1.0])
    assert day.taps.shape == (2, 0)
    assert day.capacitor_states.shape == (2, 0)
    assert day.tap_operations.size == 0
    np.testing.assert_allclose(day.network_at(1).t.toarray(), net.t.toarray(), atol=0)
    np.testing.assert_allclose(day.ac_vm_pu[1], DssFlow(net).solve(load_scale=1.0), atol=1e-5)


def test_controls_that_do_not_settle_read_as_not_converged(net13, monkeypatch) -> None:
    flow = DssFlow(net13)
    flow._dss.Text.Command("set maxcontroliter=1")
    assert np.isnan(flow.solve_with_controls(load_scale=0.6)).all()
    assert np.isnan(flow.phasors()).all()
    # and in a schedule: the hour is marked, its taps refused
    real = DssFlow.solve_with_controls

    def capped(self, *args):
        self._dss.Text.Command("set maxcontroliter=1")
        return real(self, *args)

    monkeypatch.setattr(DssFlow, "solve_with_controls", capped)
    day = operate(net13, [0.6, 1.0])
    assert not day.converged[0]
    with pytest.raises(NetworkError, match="did not converge at hour 0"):
        day.network_at(0)
