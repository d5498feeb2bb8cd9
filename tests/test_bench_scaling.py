"""The scaling benchmark's synthetic feeder (``benchmarks/synthetic_feeder.py``) and its fit.

Fast (about a second): the feeder is built and read back, nothing is solved.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from wdrmpc.config import load_config
from wdrmpc.network import lindistflow, load_network

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"
ARRAYS = ("bus_ids", "parent", "r", "x", "p_load", "q_load", "voltage_limited")


@pytest.fixture(scope="module")
def feeder_module() -> Any:
    sys.path.insert(0, str(BENCH))
    try:
        import synthetic_feeder

        yield synthetic_feeder
    finally:
        sys.path.remove(str(BENCH))


@pytest.fixture(scope="module")
def base() -> tuple[Any, Any]:
    cfg = load_config("paper-38bus")
    return cfg, load_network(cfg.case)


def test_one_copy_is_the_case_itself(feeder_module: Any, base: tuple[Any, Any]) -> None:
    cfg, net = base
    f = feeder_module.replicate(cfg, net, 1)
    assert f.n_nodes == net.n_nodes == 38
    for name in ARRAYS:
        assert np.array_equal(getattr(f.network, name), getattr(net, name)), name
    assert f.config.generators == cfg.generators
    assert f.config.pv == cfg.pv
    assert f.config.stations == cfg.stations


@pytest.mark.parametrize("copies", [4, 16])
def test_copies_keep_the_feeder_and_its_devices(feeder_module: Any, base: tuple[Any, Any],
                                                copies: int, tmp_path: Path) -> None:
    cfg, net = base
    f = feeder_module.replicate(cfg, net, copies)
    assert f.n_nodes == feeder_module.feeder_nodes(38, copies) == 1 + 37 * copies
    assert f.offset == 100
    assert len(f.config.generators) == 3 * copies
    assert len(f.config.pv) == 5 * copies
    assert len(f.config.stations) == min(copies, feeder_module.MAX_STATIONS)
    assert f.scaled == ()  # paper-38bus: p_min = 0, p_max = 1000 MW, nothing to scale
    # every copy hangs on the root and has the case's voltage profile at its own loads
    assert np.sum(f.network.parent == 0) == copies * np.sum(net.parent == 0)
    v = lindistflow(f.network, -f.network.p_load, -f.network.q_load)
    v1 = lindistflow(net, -net.p_load, -net.q_load)
    assert np.abs(v[1:].reshape(copies, -1) - v1[1:]).max() < 1e-12
    assert f.network.p_load.sum() == pytest.approx(copies * net.p_load.sum())
    # written as a MATPOWER case + TOML, read back by the ordinary entry points unchanged
    toml, case = feeder_module.write_feeder(f, tmp_path)
    back, back_cfg = load_network(case), load_config(toml)
    for name in ARRAYS:
        assert np.array_equal(getattr(back, name), getattr(f.network, name)), name
    back_cfg.validate_against(back.bus_ids, int(back.bus_ids[0]))
    assert back_cfg.generators == f.config.generators
    assert back_cfg.stations == f.config.stations
    assert Path(back_cfg.case) == case


def test_station_cap_and_substation_scaling(feeder_module: Any, base: tuple[Any, Any]) -> None:
    import dataclasses

    cfg, net = base
    assert len(feeder_module.replicate(cfg, net, 64).config.stations) == 20
    tight = dataclasses.replace(cfg, grid=dataclasses.replace(cfg.grid, substation_p_max_mw=5.0))
    f = feeder_module.replicate(tight, net, 4)
    assert f.config.grid.substation_p_max_mw == 20.0
    assert f.scaled == ("grid.substation_p_max_mw x 4",)


def test_fit_recovers_the_exponent(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(BENCH))
    import bench_scaling

    rows = [{"series": "synthetic", "nodes": n, "t": 2e-4 * n ** 1.5} for n in (38, 149, 593)]
    rows.append({"series": "real", "nodes": 94, "t": 1.0})  # not in the fit
    b, c = bench_scaling._fit(rows, "t")
    assert b == pytest.approx(1.5)
    assert c == pytest.approx(2e-4)
    assert bench_scaling._point("syn2369")["copies"] == 64
    assert bench_scaling._point("syn75")["copies"] == 2
