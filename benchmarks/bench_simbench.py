"""SimBench MV grids: load time, memory, and the converted network against pandapower.

Run: ``.venv/bin/python benchmarks/bench_simbench.py [code ...]`` (needs the simbench extra).
For each grid: time of ``simbench.get_simbench_net`` and of the conversion, the process's
peak RSS after loading it, max |V| difference at every pandapower bus between
power-grid-model on the converted Network and pandapower's own power flow (loads only,
generators off; default and pi transformer model), and LinDistFlow against the AC power
flow at 0 / 0.5 / 1.0 x the nominal loads. The numbers in docs/network.md come from it.
"""

from __future__ import annotations

import copy
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from wdrmpc.network import (
    SIMBENCH_MV_CODES,
    ac_power_flow,
    bus_map,
    lindistflow,
    load_network,
    run_pandapower_loads_only,
    simbench_net,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _harness import markdown_table, peak_rss_mb  # noqa: E402


def main(codes: list[str]) -> None:
    warnings.simplefilter("ignore")
    print("\n".join(markdown_table(
        ["code", "pandapower buses", "nodes", "get_simbench_net", "conversion", "peak RSS",
         "max |dV| vs pandapower (t model)", "(pi model)", "LinDistFlow gap 0 x load",
         "0.5 x load", "1.0 x load", "min V p.u."], [])), flush=True)
    for code in codes:
        t0 = time.perf_counter()
        net = simbench_net(code)
        t_sb = time.perf_counter() - t0
        rss = peak_rss_mb()
        t0 = time.perf_counter()
        conv = load_network(f"simbench:{code}")
        t_conv = time.perf_counter() - t0
        ref = copy.deepcopy(net)
        ref.trafo["tap_pos"] = ref.trafo["tap_neutral"]
        v0 = float(ref.ext_grid.vm_pu.iloc[0])
        bm = bus_map(ref)
        buses = sorted(bm)
        idx = conv.node_indices([bm[b] for b in buses])
        v = ac_power_flow(conv, -conv.p_load, -conv.q_load, v0=v0, method="newton_raphson",
                          tolerance=1e-12)
        errs = []
        for model in ("t", "pi"):
            res = run_pandapower_loads_only(ref, trafo_model=model)
            errs.append(np.abs(v[idx] - res.res_bus.vm_pu.loc[buses].to_numpy()).max())
        gaps = []
        for lev in (0.0, 0.5, 1.0):
            p, q = -lev * conv.p_load, -lev * conv.q_load
            va = ac_power_flow(conv, p, q, v0=v0, method="newton_raphson", tolerance=1e-12)
            gaps.append(np.abs(lindistflow(conv, p, q, v0=v0) - va).max())
        print(f"| {code} | {len(net.bus)} | {conv.n_nodes} | {t_sb:.1f} s | {t_conv * 1e3:.0f} ms "
              f"| {rss:.0f} MiB | {errs[0]:.1e} | {errs[1]:.1e} | "
              + " | ".join(f"{g:.1e}" for g in gaps) + f" | {v[1:].min():.4f} |")


if __name__ == "__main__":
    main(sys.argv[1:] or list(SIMBENCH_MV_CODES))
