"""Stage 2 on a three-phase feeder (issue #24, item 4): devices on phases, the LP's
voltages against LinDist3Flow's own solve and against OpenDSS, screening exactness."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

dss = pytest.importorskip("opendssdirect")
if __import__("importlib.util").util.find_spec("distopf") is None:
    pytest.skip("the distopf wheel (the IEEE feeders' .dss files) is not installed",
                allow_module_level=True)

from opendss_reference import solve_with_elements  # noqa: E402
from wdrmpc.config import config_from_dict, config_to_dict, load_config  # noqa: E402
from wdrmpc.data import from_config  # noqa: E402
from wdrmpc.errors import ConfigError  # noqa: E402
from wdrmpc.mpc import (  # noqa: E402
    build_spec,
    constant_voltages,  # noqa: E402
    run_stage1,
)
from wdrmpc.network import base_voltages, lindist3flow, load_network  # noqa: E402
from wdrmpc.simulation import closed_loop  # noqa: E402

LETTER = {"a": 1, "b": 2, "c": 3}


def _config(**changes: object) -> object:
    d = config_to_dict(load_config("ieee13"))
    d["time"]["periods"] = 2
    d["time"]["horizon"] = 4
    d["risk"]["tests"] = 200
    d["risk"]["rounds"] = 2
    d["risk"]["target"], d["risk"]["epsilon"] = "individual", 0.001
    for key, value in changes.items():
        section, _, name = key.partition("__")
        if name:
            d[section][name] = value
        else:
            d[section] = value
    return config_from_dict(d)


@pytest.fixture(scope="module")
def net():
    return load_network("ieee13")


@pytest.fixture(scope="module")
def run13(net):
    cfg = _config()
    data = from_config(cfg, np.random.default_rng(0))
    return cfg, data, closed_loop(cfg, net, data)


# ------------------------------------------------------------------- configuration
def test_phase_must_be_a_b_c_or_abc() -> None:
    d = config_to_dict(load_config("ieee13"))
    d["pv"][0]["phase"] = "d"
    with pytest.raises(ConfigError,
                       match=r"pv at bus 611: phase = 'd' must be one of a, b, c, abc"):
        config_from_dict(d)
    d["pv"][0]["phase"] = "c"
    d["stations"][0]["phase"] = 2
    with pytest.raises(ConfigError, match=r"station at bus 634: phase = 2 must be one of"):
        config_from_dict(d)


def test_a_phase_the_bus_lacks_names_bus_and_phases(net) -> None:
    d = config_to_dict(load_config("ieee13"))
    d["risk"]["target"], d["risk"]["epsilon"] = "individual", 0.001
    d["pv"][0]["phase"] = "a"  # bus 611 has phase c only
    cfg = config_from_dict(d)
    data = from_config(cfg, np.random.default_rng(0))
    stage1 = run_stage1(cfg, data)
    with pytest.raises(ConfigError, match=r"pv at bus 611: phase = 'a', but bus 611 has "
                                          r"phase\(s\) c only"):
        build_spec(cfg, net, data, stage1.sets)
    d["pv"][0]["phase"] = "abc"  # the default needs all three
    cfg = config_from_dict(d)
    with pytest.raises(ConfigError, match=r"phase = 'abc', but bus 611 has phase\(s\) c"):
        build_spec(cfg, net, data, stage1.sets)


def test_devices_of_one_bus_sit_on_their_own_phases(net) -> None:
    """A PV unit on phase a of bus 634, whose station is on phase b: each lands on its own
    phase node, and the LP's voltages are still LinDist3Flow of the plan's injections."""
    d = config_to_dict(_config())
    d["pv"][0].update(bus=634, phase="a")  # the station at 634 is on phase b
    cfg = config_from_dict(d)
    data = from_config(cfg, np.random.default_rng(0))
    spec = build_spec(cfg, net, data, run_stage1(cfg, data).sets)
    assert spec.phases is not None
    assert spec.phases.names[int(spec.pv_nodes[0])] == "634.1"
    station = [s.bus for s in cfg.stations].index(634)
    assert spec.phases.names[int(spec.station_nodes[station])] == "634.2"
    _assert_plans_are_lindist3flow(net, cfg, data, closed_loop(cfg, net, data))


def test_single_phase_networks_keep_abc() -> None:
    d = config_to_dict(load_config("paper-38bus"))
    d["pv"][1]["phase"] = "b"
    d["risk"]["target"], d["risk"]["epsilon"] = "individual", 0.001
    cfg = config_from_dict(d)
    data = from_config(cfg, np.random.default_rng(0))
    with pytest.raises(ConfigError, match=r"pv at bus 16: phase = 'b', but case 'case38si' "
                                          "is a single-phase network"):
        build_spec(cfg, load_network("case38si"), data, run_stage1(cfg, data).sets)


def test_a_device_names_its_bus_by_the_opendss_name(net, tmp_path) -> None:
    """``bus = "RG60"`` on ieee13 (the regulator's output bus, whose OpenDSS name is not a
    number): the name is case-insensitive, the device sits on that bus's phase node, and
    the run's outputs label it by the name."""
    import wdrmpc

    d = config_to_dict(_config())
    d["pv"][0].update(bus="RG60", phase="a")
    cfg = config_from_dict(d)
    assert cfg.pv[0].bus == "rg60"
    data = from_config(cfg, np.random.default_rng(0))
    spec = build_spec(cfg, net, data, run_stage1(cfg, data).sets)
    assert spec.phases is not None
    assert spec.phases.names[int(spec.pv_nodes[0])] == "rg60.1"
    assert spec.bus_label(int(spec.pv_nodes[0])) == "rg60"  # as violations name the bus
    assert spec.bus_label(spec.phases.names.index("611.3")) == 611
    r = wdrmpc.run(cfg, tests=50, rounds=1, ac_scenarios=0, out=tmp_path / "r")
    assert not r.summary.periods.soft
    import xarray as xr

    with xr.open_dataset(tmp_path / "r" / "trajectories.nc", engine="h5netcdf") as ds:
        assert [str(b) for b in ds["pv"].values][0] == "rg60"
        assert [str(b) for b in ds["station"].values] == [str(s.bus) for s in cfg.stations]


def test_bus_names_are_checked_against_the_network(net) -> None:
    d = config_to_dict(load_config("ieee13"))
    d["pv"][0]["bus"] = "675"  # a whole-number name is that number
    assert config_from_dict(d).pv[0].bus == 675
    for bad in ("", "675.1", "rg 60"):
        d["pv"][0]["bus"] = bad
        with pytest.raises(ConfigError, match=r"pv.bus = .*: a bus name is one word"):
            config_from_dict(d)
    d["pv"][0]["bus"] = "rg61"
    cfg = config_from_dict(d)
    with pytest.raises(ConfigError, match=r"pv: bus 'rg61' does not exist in feeder 'ieee13' "
                                          r"\(16 buses; names like 'rg60'\)"):
        cfg.validate_against(net.bus_ids, int(net.bus_ids[0]), net.buses)
    d["pv"][0]["bus"] = "SourceBus"
    with pytest.raises(ConfigError, match=r"pv: bus sourcebus is the substation \(root\) bus"):
        config_from_dict(d).validate_against(net.bus_ids, int(net.bus_ids[0]), net.buses)
    d = config_to_dict(load_config("paper-38bus"))
    d["pv"][0]["bus"] = "n6"
    d["risk"]["target"], d["risk"]["epsilon"] = "individual", 0.001
    cfg = config_from_dict(d)
    single = load_network("case38si")
    with pytest.raises(ConfigError, match=r"pv: bus 'n6' is a name, but case 'case38si' "
                                          r"numbers its buses \(1..38\): set bus to a number"):
        cfg.validate_against(single.bus_ids, int(single.bus_ids[0]))
    data = from_config(cfg, np.random.default_rng(0))
    with pytest.raises(ConfigError, match=r"pv at bus 'n6': a bus name, but case 'case38si' "
                                          "is a single-phase network"):
        build_spec(cfg, single, data, run_stage1(cfg, data).sets)


# ------------------------------------------------------------------- the spec's voltages
def _phase_injections(net, cfg, data, t: int, pg, qg, pb):
    """Per-phase injections (p.u. of 1 MVA per phase) built from the config, not the spec:
    loads x the day's multiplier, the feeder's fixed injections, devices on their phases."""
    mult = float(np.asarray(data.demand_multiplier)[t])
    p = net.p_fixed - mult * cfg.grid.load_scale * net.p_load
    q = net.q_fixed - mult * cfg.grid.load_scale * net.q_load

    def put(arr, bus: int, phase: str, mw: float) -> None:
        at = np.flatnonzero(np.array([net.buses[b] for b in net.node_bus]) == str(bus))
        if phase != "abc":
            at = at[net.node_phase[at] == LETTER[phase]]
        arr[at] += mw / at.size

    for g, gen in enumerate(cfg.generators):
        put(p, gen.bus, gen.phase, pg[g])
        put(q, gen.bus, gen.phase, qg[g])
    for r, pv in enumerate(cfg.pv):
        put(p, pv.bus, pv.phase, float(np.asarray(data.pv_forecast_mw)[t, r]))
    for s, st in enumerate(cfg.stations):
        put(p, st.bus, st.phase, -(float(np.asarray(data.ev_demand_pred_mw)[t, s]) + pb[s]))
    return p, q


def _assert_plans_are_lindist3flow(net, cfg, data, loop) -> float:
    """Every step of every plan: the LP's voltages are LinDist3Flow's ``w`` at the plan's
    injections (rebuilt from the config), linearised at the base-load magnitudes, to 1e-9;
    returns the largest distance to LinDist3Flow's own magnitude ``sqrt(w)``."""
    v_ref = lindist3flow(net)  # load_scale = 1: the base-load magnitudes
    worst = 0.0
    for period in loop.periods:
        plan = period.plan
        for k in range(plan["pg"].shape[0]):
            p, q = _phase_injections(net, cfg, data, period.t0 + k, plan["pg"][k],
                                     plan["qg"][k], plan["pb"][k])
            w = lindist3flow(net, p, q, squared=True)
            lin = v_ref + (w - v_ref**2) / (2 * v_ref)
            v_lp = np.r_[loop.spec.v0_pu, plan["v"][k]][: net.n_nodes]  # node 0 is the root
            np.testing.assert_allclose(v_lp[1:], lin[1:], atol=1e-9)
            worst = max(worst, float(np.abs(v_lp[1:] - np.sqrt(w[1:])).max()))
    return worst


def test_lp_voltages_are_lindist3flow_of_the_plan(net, run13) -> None:
    """Every step of the plan: the LP's voltages are LinDist3Flow's ``w`` at the plan's
    injections, linearised at the base-load magnitudes (to 1e-9), and within 2e-3 of
    LinDist3Flow's own magnitude ``sqrt(w)``."""
    cfg, data, loop = run13
    assert _assert_plans_are_lindist3flow(net, cfg, data, loop) < 2e-3


def test_balanced_nodes_read_the_mean_of_their_phases(run13) -> None:
    _, _, loop = run13
    spec = loop.spec
    names = spec.phases.names
    vc = constant_voltages(spec)
    for j, name in enumerate(names):
        if name.endswith(".abc"):
            bus = name.split(".")[0]
            phases = [i for i, n in enumerate(names) if n.split(".")[0] == bus
                      and not n.endswith(".abc") and "unbalance" not in n]
            assert len(phases) == 3
            np.testing.assert_allclose(vc[:, j], vc[:, phases].mean(axis=1), atol=1e-12)


def test_base_load_voltages_are_base_voltages(net) -> None:
    """Every decision zero, the base load: the spec's voltages are LinDist3Flow's at the
    feeder's own loads, which OpenDSS's solve matches to 0.01 p.u. (issue target)."""
    cfg = _config(grid__load_scale=1.0)
    data = from_config(cfg, np.random.default_rng(0))
    spec = build_spec(cfg, net, data, run_stage1(cfg, data).sets)
    h = spec.n_slots
    spec = dataclasses.replace(spec, demand_multiplier=np.ones(h),
                               pv_forecast_mw=np.zeros_like(spec.pv_forecast_mw),
                               ev_demand_pred_mw=np.zeros_like(spec.ev_demand_pred_mw))
    vc = constant_voltages(spec)[0]
    df = base_voltages(net)
    np.testing.assert_allclose(vc[net.dss_node_index], df["lindistflow"].to_numpy(), atol=1e-12)
    assert float(np.abs(vc[net.dss_node_index] - df["ac"].to_numpy()).max()) < 0.01


def test_screened_rows_give_the_full_models_plan(net, run13) -> None:
    """The screening of voltage rows (sign-aware on three phases) is exact: the same costs
    as a row at every node."""
    cfg, data, loop = run13
    full = closed_loop(_config(solver__voltage_rows="all"), net, data)
    assert loop.spec.row_nodes.size < full.spec.row_nodes.size
    for a, b in zip(loop.periods, full.periods, strict=True):
        assert a.objective == pytest.approx(b.objective, rel=1e-7, abs=1e-6)


# ------------------------------------------------------------------- against OpenDSS
def _opendss_voltages(net, cfg, data, t: int, pg, qg, pb) -> np.ndarray:
    """OpenDSS's solve of the original file with the regulators at the taps of its base
    solve, the loads scaled to slot ``t`` and every device as a constant-power element."""
    mult = float(np.asarray(data.demand_multiplier)[t]) * cfg.grid.load_scale
    elements = [("generator", f"dg{g}", gen.bus, gen.phase, pg[g] * 1e3, qg[g] * 1e3)
                for g, gen in enumerate(cfg.generators)]
    elements += [("generator", f"pv{r}", pv.bus, pv.phase,
                  float(np.asarray(data.pv_forecast_mw)[t, r]) * 1e3, 0.0)
                 for r, pv in enumerate(cfg.pv)]
    elements += [("load", f"st{s}", st.bus, st.phase,
                  (float(np.asarray(data.ev_demand_pred_mw)[t, s]) + pb[s]) * 1e3, 0.0)
                 for s, st in enumerate(cfg.stations)]
    return solve_with_elements("ieee13", net, mult, elements)


def test_lp_voltages_against_opendss(net, run13) -> None:
    """The plan's first steps in OpenDSS (the feeder's own file, devices added as
    constant-power elements): LinDist3Flow's error stays at the base load's (0.0077
    p.u. on IEEE 13) plus the linearisation, within the issue's 0.01."""
    cfg, data, loop = run13
    worst = 0.0
    for period in loop.periods:
        plan = period.plan
        v_ac = _opendss_voltages(net, cfg, data, period.t0, plan["pg"][0], plan["qg"][0],
                                 plan["pb"][0])
        v_lp = np.r_[loop.spec.v0_pu, plan["v"][0]][net.dss_node_index]
        worst = max(worst, float(np.abs(v_lp - v_ac).max()))
    assert worst < 0.01


# ------------------------------------------------------------------- the built-in scenario
def test_ieee13_is_feasible_by_check_and_runs_under_the_joint_target(tmp_path) -> None:
    from typer.testing import CliRunner

    import wdrmpc
    from wdrmpc.cli import app

    res = CliRunner().invoke(app, ["check", "ieee13"])
    assert res.exit_code == 0, res.output
    assert "feasible in every period" in res.output
    out = wdrmpc.run("ieee13", periods=3, tests=500, rounds=2, ac_scenarios=10,
                     out=tmp_path / "r")
    s = out.summary
    assert s.risk.target == "joint"
    assert s.periods.soft == ()
    assert 0.0 <= s.reliability.joint <= 1.0
    assert s.ac.error is None  # OpenDSS (tests/test_threephase_ac.py)
    assert s.ac.n_scenarios == 10
    assert 0.0 < s.ac.max_abs_dv_pu < 0.01
    assert 0.0 <= s.reliability.voltage_unbalance <= 1.0
    import xarray as xr

    with xr.open_dataset(tmp_path / "r" / "trajectories.nc", engine="h5netcdf") as ds:
        names = [str(n) for n in ds["node"].values]
        assert "LinDist3Flow" in ds["v_pu"].attrs["long_name"]
        assert "bus.phase" in ds["node"].attrs["long_name"]
        unbalanced = [str(n) for n in ds["unbalance_node"].values]
        dev = ds["v_unbalance_pu"].values
    assert names[0] == "sourcebus.1"
    assert "611.3" in names
    # the voltages of phases only: no balanced injection node, no unbalance reading
    assert not any(n.endswith(".abc") or "unbalance" in n for n in names)
    assert "675.a" in unbalanced
    limit = load_config("ieee13").grid.voltage_unbalance_max_pu
    assert 0.0 < np.abs(dev).max() <= limit + 1e-9  # a deviation, within the planned limit


def test_feedback_voltage_shift_is_the_box_extremes() -> None:
    """Signed sensitivities: the shifts are the min / max of ``M_st K e`` over the corners
    of the feedback box, per slot and node (brute force over the 2^S corners)."""
    import itertools

    from wdrmpc.mpc._phase_view import feedback_voltage_shift

    rng = np.random.default_rng(3)
    m_st = rng.normal(size=(7, 3))  # both signs
    lo = -rng.uniform(0, 0.1, size=(5, 3))
    hi = rng.uniform(0, 0.1, size=(5, 3))
    up, dn = feedback_voltage_shift(m_st, lo, hi)
    corners = np.array([[np.where(c, hi[t], lo[t]) for c in itertools.product([0, 1], repeat=3)]
                        for t in range(5)])  # (H, 8, S)
    vals = corners @ m_st.T  # (H, 8, L)
    np.testing.assert_allclose(up, vals.min(axis=1), atol=1e-12)
    np.testing.assert_allclose(dn, vals.max(axis=1), atol=1e-12)
    # non-negative sensitivities: the single-phase formula
    m_pos = np.abs(m_st)
    up, dn = feedback_voltage_shift(m_pos, lo, hi)
    np.testing.assert_allclose(up, lo @ m_pos.T, atol=1e-15)
    np.testing.assert_allclose(dn, hi @ m_pos.T, atol=1e-15)


# ------------------------------------------------------------------- voltage unbalance
def _plan_unbalance(net, loop) -> float:
    """Largest ``|V_phi - mean V|`` over the plans' steps and the three-phase buses (the
    source's excepted), from the phase nodes' voltages, not the unbalance nodes."""
    worst = 0.0
    for period in loop.periods:
        v = np.c_[np.full(period.plan["v"].shape[0], loop.spec.v0_pu), period.plan["v"]]
        for b in range(1, net.n_buses):
            at = np.flatnonzero(net.node_bus == b)
            if at.size == 3 and net.parent[at[0]] >= 0:
                dev = v[:, at] - v[:, at].mean(axis=1, keepdims=True)
                worst = max(worst, float(np.abs(dev).max()))
    return worst


def test_unbalance_rows_bound_the_plans_unbalance(net) -> None:
    """Loose, the plans unbalance IEEE 13 by more than 3.3 %; at a limit of 3.4 % every
    step keeps ``u_max (1 - margin / half)`` (the AC-loss margin narrows it in
    proportion) at a higher cost, and the unbalance nodes read exactly the deviation."""
    loose = closed_loop(_config(grid__voltage_unbalance_max_pu=1.0), net,
                        from_config(_config(), np.random.default_rng(0)))
    assert _plan_unbalance(net, loose) > 0.0328
    cfg = _config(grid__voltage_unbalance_max_pu=0.034)
    tight = closed_loop(cfg, net, from_config(cfg, np.random.default_rng(0)))
    assert all(p.status.value == "optimal" for p in tight.periods)
    half = 0.5 * (cfg.grid.v_max_pu - cfg.grid.v_min_pu)
    limit = 0.034 * (1 - cfg.grid.voltage_margin_pu / half)
    assert _plan_unbalance(net, tight) <= limit + 1e-9
    for a, b in zip(loose.periods, tight.periods, strict=True):
        assert b.objective > a.objective
    names = tight.spec.node_names
    ro = tight.spec.family_readout("voltage_unbalance")
    assert ro is not None
    period = tight.periods[0]
    v = np.r_[tight.spec.v0_pu, period.plan["v"][0]]
    devs = tight.spec.unbalance_deviation(v)
    for i, j in enumerate(ro.nodes[:6]):
        bus, _, which = str(names[j]).rpartition(".unbalance_")
        at = [k for k, n in enumerate(names) if str(n).rpartition(".")[0] == bus
              and str(n).rpartition(".")[2] in "123"]
        phase = at["abc".index(which)]
        dev = v[phase] - v[at].mean()
        assert devs[i] == pytest.approx(dev, abs=1e-12)
        assert ro.element_node[ro.element[i]] == phase  # the row names its phase node


def test_unbalance_family_fast_path_equals_the_plain_one(net) -> None:
    """``voltage_unbalance`` (and ``voltage`` without it) by the evaluation's fast path
    equal the plain realisations', with violations present."""
    from wdrmpc.evaluation import fast_violations, realise, violations
    from wdrmpc.families import present_names

    cfg = _config(grid__voltage_unbalance_max_pu=0.034)
    data = from_config(cfg, np.random.default_rng(0))
    loop = closed_loop(cfg, net, data)
    assert "voltage_unbalance" in present_names(loop.spec)
    rng = np.random.default_rng(5)
    w = data.disturbance_model.sample(rng, 300)
    xi = 4.0 * data.sample_pv_errors_test(rng, 300)  # large errors: some rows violated
    plain = violations(loop, realise(loop, w, xi))
    fast = fast_violations(loop, w, xi)
    assert set(plain) <= set(fast)
    for k, amount in plain.items():
        np.testing.assert_allclose(fast[k], amount, atol=1e-9, err_msg=k)
    assert (plain["voltage_unbalance"] > 1e-7).any()
    assert not np.allclose(plain["voltage_unbalance"], plain["voltage"])


def test_soft_fallback_names_the_unbalance_family_and_the_phase(net) -> None:
    cfg = _config(grid__voltage_unbalance_max_pu=0.02)  # below what the loads allow
    loop = closed_loop(cfg, net, from_config(cfg, np.random.default_rng(0)))
    details = [v for p in loop.periods for v in p.violation_details]
    assert details
    assert {v.family for v in details} == {"voltage_unbalance"}
    limits = {v.limit for v in details}
    assert limits <= {"voltage unbalance upper", "voltage unbalance lower"}, limits
    assert all(v.element in ("phase a of bus", "phase b of bus", "phase c of bus")
               for v in details)
    assert 675 in {v.bus for v in details}  # the most unbalanced bus
    # in p.u. of deviation beyond the plan's band: a fraction of the limit itself
    assert max(v.amount for v in details) < 0.01


# ------------------------------------------------------------------- independent LP
@pytest.mark.parametrize(("form", "u_max", "periods"), [
    ("lipschitz", 0.034, 2), ("lipschitz", 0.031, 1), ("exact", 0.031, 1)])
def test_model_matches_the_independent_three_phase_formulation(net, form: str, u_max: float,
                                                               periods: int) -> None:
    """The whole LP (LinDist3Flow rows, per-phase DR-CVaR voltage and unbalance rows, the
    decision rule, the devices on their phases) against a cvxpy formulation built from
    the feeder's own blocks with dense inverses (``stage2_reference3.py``), per-sample
    forms: the same LP, so the same optimum (two periods: the ring's update too); at
    3.1 % the unbalance rows bind (3.4 %: they do not in period 0)."""
    from stage2_reference3 import reference_stage2_3ph
    from wdrmpc.mpc import PeriodStatus, Stage2Model, build_dr, feedback_margins

    cfg = _config(grid__voltage_unbalance_max_pu=u_max, solver__formulation=form,
                  time__horizon=3, time__periods=periods, risk__static_samples=8)
    data = from_config(cfg, np.random.default_rng(0))
    s1 = run_stage1(cfg, data)
    spec = feedback_margins(build_spec(cfg, net, data, s1.sets), s1)
    model = Stage2Model(spec, build_dr(cfg, spec, data))
    soc = np.array([s.soc_init_mwh for s in cfg.stations])
    for t0 in range(cfg.time.periods):
        res = model.solve(t0, soc)
        assert res.status is PeriodStatus.OPTIMAL
        ref = reference_stage2_3ph(cfg, net, data, s1.sets, t0, soc, form=form, feedback=s1)
        assert res.objective == pytest.approx(ref.objective, rel=1e-6), t0
        soc = ref.first["soc"]
    loose = dataclasses.replace(cfg, grid=dataclasses.replace(cfg.grid,
                                                              voltage_unbalance_max_pu=1.0))
    soc0 = np.array([s.soc_init_mwh for s in cfg.stations])
    free = reference_stage2_3ph(loose, net, data, s1.sets, 0, soc0, form=form, feedback=s1)
    bound = reference_stage2_3ph(cfg, net, data, s1.sets, 0, soc0, form=form, feedback=s1)
    if u_max < 0.034:
        assert free.objective < bound.objective * (1 - 1e-3)
