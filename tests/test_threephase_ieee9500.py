"""The built-in scenario ieee9500: the 9,500-node feeder at scale, single-phase PV units and
stations on every phase, feasible by the pre-flight check and run under the joint target."""

from __future__ import annotations

import pytest

from feeder_files import require_feeders

require_feeders()

from wdrmpc.config import load_config  # noqa: E402


def test_ieee9500_places_single_phase_devices_on_every_phase() -> None:
    cfg = load_config("ieee9500")
    assert cfg.case == "ieee9500"
    assert {s.phase for s in cfg.stations} == {"a", "b", "c"}
    assert sorted(p.phase for p in cfg.pv) == ["a", "a", "b", "b", "c", "c"]
    assert {g.phase for g in cfg.generators} == {"abc"}
    assert cfg.risk.target.value == "joint"
    # wider than ANSI C84.1: the frozen regulator taps span 0.936-1.062 p.u. with no device
    assert (cfg.grid.v_min_pu, cfg.grid.v_max_pu) == (0.92, 1.08)


def test_ieee9500_devices_sit_on_stiff_primary_buses() -> None:
    """The built-in's placement rule: every device phase node within 0.97-1.04 p.u. at the
    base load and on the primary (no split-phase half); the single-phase PV units and
    stations, whose whole power is on one phase, with a self-sensitivity |dw/dp| of at most
    0.1 per MW (a station at 0.29 put its lateral's secondaries 0.018 p.u. below
    LinDist3Flow in AC)."""
    import numpy as np

    from wdrmpc.network import LinDist3Flow, base_voltages, load_feeder

    cfg = load_config("ieee9500")
    net = load_feeder("ieee9500")
    names = net.node_names()
    index = {name: k for k, name in enumerate(names)}
    nodes = [index[f"{d.bus}.{'abc'.index(ph) + 1}"]
             for d in (*cfg.generators, *cfg.pv, *cfg.stations) for ph in d.phase]
    assert not net.node_half[nodes].any()
    v = base_voltages(net)["lindistflow"]
    assert all(0.97 < v[names[k]] < 1.04 for k in nodes)
    single = [index[f"{d.bus}.{'abc'.index(d.phase) + 1}"] for d in (*cfg.pv, *cfg.stations)]
    kp, _ = LinDist3Flow(net).sensitivities(single)  # dense (nodes, len(single))
    assert np.abs(kp[single, np.arange(len(single))]).max() <= 0.1


@pytest.mark.slow
def test_ieee9500_is_feasible_by_the_preflight_check() -> None:
    from wdrmpc.preflight import check

    report = check("ieee9500", fixes=False)
    assert report.feasible, report.lines()


@pytest.mark.slow
def test_ieee9500_runs_under_the_joint_target_with_the_ac_check() -> None:
    """Three periods under the joint target with the AC check by OpenDSS (about two
    minutes): no soft period, the training days hold beta, and every AC flow converges
    (the feeder's voltage-regulating steamgen1 frozen at its base output)."""
    import wdrmpc

    s = wdrmpc.run("ieee9500", periods=3, tests=300, rounds=1, ac_scenarios=50).summary
    assert not s.periods.soft
    assert s.risk.estimate_joint >= 0.95
    assert s.ac.diverged == 0
    assert s.ac.reliability_ac == 1.0
