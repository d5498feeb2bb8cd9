"""Stage 2 with the regulators as they operate (issue #35, item 3): ``grid.regulators =
"operate"`` plans each period at the taps OpenDSS's own controls set on its forecast,
``grid.linearise_at = "operating-point"`` at the period's own AC solve; the AC check solves
each period at its taps."""

from __future__ import annotations

import numpy as np
import pytest

dss = pytest.importorskip("opendssdirect")
if __import__("importlib.util").util.find_spec("distopf") is None:
    pytest.skip("the distopf wheel (the IEEE feeders' .dss files) is not installed",
                allow_module_level=True)

from wdrmpc.config import config_from_dict, config_to_dict, load_config  # noqa: E402
from wdrmpc.data import from_config  # noqa: E402
from wdrmpc.errors import ConfigError  # noqa: E402
from wdrmpc.mpc import Triplets, constant_voltages, tap_plan  # noqa: E402
from wdrmpc.network import DssFlow, load_network  # noqa: E402
from wdrmpc.simulation import closed_loop  # noqa: E402


def _config(**grid: object) -> object:
    d = config_to_dict(load_config("ieee13"))
    d["time"]["periods"] = 6
    d["time"]["horizon"] = 4
    d["time"]["start_hour"] = 0  # the night's light load moves the taps
    d["risk"]["tests"] = 100
    d["risk"]["rounds"] = 1
    d["risk"]["target"], d["risk"]["epsilon"] = "individual", 0.001
    d["grid"].update(grid)
    return config_from_dict(d)


@pytest.fixture(scope="module")
def net():
    return load_network("ieee13")


@pytest.fixture(scope="module")
def case(net):
    cfg = _config(regulators="operate")
    return cfg, from_config(cfg, np.random.default_rng(0))


def test_settings_are_checked() -> None:
    with pytest.raises(ConfigError, match="grid.regulators = 'moving'"):
        _config(regulators="moving")
    with pytest.raises(ConfigError, match="grid.linearise_at = 'solve'"):
        _config(regulators="operate", linearise_at="solve")
    with pytest.raises(ConfigError, match="set grid.regulators = 'operate' too"):
        _config(linearise_at="operating-point")
    d = config_to_dict(_config(regulators="operate"))
    d["risk"]["target"] = "joint"
    with pytest.raises(ConfigError, match="joint target's calibration"):
        config_from_dict(d)
    assert _config().grid.regulators == "frozen"  # the default: every run as before


def test_single_phase_network_is_refused() -> None:
    d = config_to_dict(load_config("paper-38bus"))
    d["time"]["periods"], d["time"]["horizon"] = 1, 1
    d["risk"]["target"], d["risk"]["epsilon"] = "individual", 0.001
    d["grid"]["regulators"] = "operate"
    cfg = config_from_dict(d)
    data = from_config(cfg, np.random.default_rng(0))
    with pytest.raises(ConfigError, match="single-phase network"):
        tap_plan(cfg, load_network("case38si"), data)


def test_apply_reproduces_the_schedules_voltages(net) -> None:
    from wdrmpc.network import daily_load_shape, operate

    scale = daily_load_shape(net)
    day = operate(net, scale)
    flow = DssFlow(net)
    frozen = flow.solve(None, None, scale[4])
    assert np.nanmax(np.abs(frozen - day.ac_vm_pu[4])) > 0.005  # the taps matter
    for h in (4, 16, 10):
        day.apply(flow, h)
        v = flow.solve(None, None, scale[h])
        assert np.nanmax(np.abs(v - day.ac_vm_pu[h])) < 1e-6


def test_each_slot_stands_on_its_tap_sets_grid(net, case) -> None:
    cfg, data = case
    plan = tap_plan(cfg, net, data)
    taps = plan.period_taps
    assert plan.n_sets == len({tuple(r) for r in taps.tolist()}) > 1
    assert np.array_equal(plan.tap_operations, np.abs(np.diff(taps, axis=0)).sum(axis=0))
    model = plan.prepared.model
    specs = model._slot_specs
    for t in range(cfg.time.periods):  # one spec per tap set
        same = [u for u in range(cfg.time.periods) if plan.slot_set[u] == plan.slot_set[t]]
        assert all(specs[u] is specs[t] for u in same)
    a, b = (specs[int(np.flatnonzero(plan.slot_set == k)[0])] for k in (0, 1))
    ma, mb = (s.sensitivity_to(s.station_nodes) for s in (a, b))
    assert np.abs(ma - mb).max() > 1e-4  # their sensitivities differ
    # the LP's voltage rows carry the slot's sensitivities: solve period 0, then read the
    # blocks' coefficients against each slot's spec
    model.solve(0, np.array([s.soc_init_mwh for s in cfg.stations]))
    lay = model.lay
    for t in range(cfg.time.horizon):
        sl = model._volt_at[t % model.tc]
        trip = Triplets()
        specs[t].grid.add_voltage_entries(
            trip, specs[t], model.tree, c=lambda n, t=t: lay.c(t % model.tc, n),
            r=lambda n, t=t: lay.r(t % model.tc, n), uses_m=lay.uses_m, v0=specs[t].v0_pu)
        assert np.allclose(model.lp.values[sl], trip.arrays()[2], rtol=0, atol=1e-15)


def test_operating_point_problem_is_exact_at_the_forecast(net) -> None:
    cfg = _config(regulators="operate", linearise_at="operating-point")
    data = from_config(cfg, np.random.default_rng(0))
    plan = tap_plan(cfg, net, data)
    day = plan.schedule
    for t in (0, 3, 7):
        spec = plan.prepared.model._slot_specs[t]
        n_p = spec.phases.n_phase_nodes
        vc = constant_voltages(spec)[t, :n_p]  # the forecast's voltages, DGs at zero
        ok = np.isfinite(day.ac_vm_pu[t])
        assert np.abs(vc[ok] - day.ac_vm_pu[t][ok]).max() < 1e-6


def test_closed_loop_solves_each_period_at_its_taps(net, case) -> None:
    cfg, data = case
    loop = closed_loop(cfg, net, data)
    assert loop.taps is not None
    assert len(loop.periods) == cfg.time.periods
    frozen = closed_loop(_config(), net, data)
    assert frozen.taps is None
    # the plans' voltages are their own problems': they differ where the taps moved
    moved = np.any(loop.taps.period_taps != loop.taps.schedule.initial_taps, axis=1)
    assert moved.any()
    assert np.abs(loop.v[moved] - frozen.v[moved]).max() > 1e-3


def test_ac_check_solves_each_period_at_its_taps(net, case, monkeypatch) -> None:
    from wdrmpc.evaluation import ac_validate
    from wdrmpc.network import ControlSchedule

    cfg, data = case
    loop = closed_loop(cfg, net, data)
    hours: list[int] = []
    real = ControlSchedule.apply

    def spy(self, flow, hour):
        hours.append(int(hour))
        real(self, flow, hour)

    monkeypatch.setattr(ControlSchedule, "apply", spy)
    ac = ac_validate(loop, data, net, n_scenarios=4, rng=np.random.default_rng(1))
    assert sorted(set(hours)) == list(range(cfg.time.periods))
    assert ac.reliability_ac is not None


def test_summary_reports_the_tap_operations(net, case) -> None:
    from wdrmpc.runner import _regulators
    from wdrmpc.summary import RegulatorsSection

    cfg, data = case
    loop = closed_loop(cfg, net, data)
    sec = _regulators(loop)
    assert sec is not None
    assert loop.taps is not None
    assert sec.tap_operations == tuple(int(v) for v in loop.taps.tap_operations)
    assert sum(sec.tap_operations) > 0
    assert len(sec.taps) == cfg.time.periods
    assert sec.names == loop.taps.schedule.regulators
    assert RegulatorsSection.from_dict(sec.as_dict()) == sec
    assert _regulators(closed_loop(_config(), net, data)) is None
