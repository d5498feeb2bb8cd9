"""Data and stage 1 of whole SimBench MV/LV systems (issue 15): time and memory per step.

Run: ``.venv/bin/python benchmarks/bench_mvlv.py [--trace] [CONFIG_OR_CODE ...]`` (needs
the simbench extra; default ``simbench-mvlv-rural``). A SimBench code
(``1-MVLV-urban-all-0-sw``) runs the built-in's settings on that grid with its PV sites
and no stations. Per step: wall time, the process's peak RSS after it and, with
``--trace``, the peak of Python/numpy allocations during it (``tracemalloc``, which slows
the step down: run once without it for the times). Steps: the grid (``load_network``:
SimBench load and conversion), its relative profiles (``simbench_year``), the PV sites
(``expand_pv_units``), the scenario data (``from_config``: demand, PV samples, EV), the
same PV samples through the full-year ``(T, R)`` profile array (``unit_profiles``, for
comparison), and stage 1 (tubes and
gains). Numbers in docs/network.md ("simbench-mvlv-rural") come from it.
"""

from __future__ import annotations

import dataclasses
import sys
import warnings
from pathlib import Path

import numpy as np

from wdrmpc.config import load_config
from wdrmpc.data import expand_pv_units, from_config, simbench_year, unit_profiles
from wdrmpc.mpc import run_stage1
from wdrmpc.network import load_network

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _harness import best_of, peak_rss_mb, traced_peak_mb  # noqa: E402


def _step(name: str, fn, trace: bool):  # type: ignore[no-untyped-def]
    # one call (the steps cache their results): traced, its time includes the tracing
    if trace:
        mb, (dt, out) = traced_peak_mb(lambda: best_of(fn, 1))
        peak = f", allocations peak {mb:.0f} MiB"
    else:
        (dt, out), peak = best_of(fn, 1), ""
    print(f"  {name}: {dt:.2f} s, peak RSS {peak_rss_mb():.0f} MiB{peak}", flush=True)
    return out


def main(names: list[str], trace: bool) -> None:
    warnings.simplefilter("ignore")
    for name in names:
        _one(name, trace)


def _one(name: str, trace: bool) -> None:
    if name.startswith("1-"):
        base = load_config("simbench-mvlv-rural")
        cfg = dataclasses.replace(base, name=name, case=f"simbench:{name}", generators=(),
                                  stations=(),
                                  grid=dataclasses.replace(
                                      base.grid, substation_in_decision_rule=True),
                                  risk=dataclasses.replace(base.risk, target="individual",
                                                           epsilon=0.001))
    else:
        cfg = load_config(name)
    print(f"{cfg.name} ({cfg.case})", flush=True)
    net = _step("load_network", lambda: load_network(cfg.case), trace)
    _step("simbench_year", lambda: simbench_year(cfg.case), trace)
    full = _step("expand_pv_units", lambda: expand_pv_units(cfg), trace)
    full = dataclasses.replace(full, risk=dataclasses.replace(
        full.risk, target="individual", epsilon=0.001))  # stage 1 needs a radius
    data = _step("from_config", lambda: from_config(full, np.random.default_rng(0)), trace)
    _step("(T, R) profiles", lambda: unit_profiles(simbench_year(cfg.case),
                                                   [u.bus for u in full.pv]), trace)
    if full.stations:
        _step("stage 1", lambda: run_stage1(full, data), trace)
    print(f"  nodes {net.n_nodes}, PV units {len(full.pv)}, profiles "
          f"{int(data.pv_profile_index.max()) + 1}, stations {len(full.stations)}, "
          f"pv_errors_train {data.pv_errors_train.shape} "
          f"({data.pv_errors_train.nbytes / 2**20:.1f} MiB), demand_multiplier "
          f"{data.demand_multiplier.shape}", flush=True)


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--trace"]
    main(args or ["simbench-mvlv-rural"], trace="--trace" in sys.argv[1:])
