"""Three-phase feeders: load time, LinDist3Flow time and its error against OpenDSS.

    .venv/bin/python benchmarks/bench_threephase.py [--feeders ieee13 ieee123 ...] [--repeat 3]

For each shipped feeder (``wdrmpc[threephase]``) it times ``load_feeder`` (OpenDSS
compile and solve, reading the elements, building the PhaseNetwork), the LinDist3Flow
operator (two sparse LU factorisations of triangular matrices) and one voltage solve,
the sensitivities of 100 injection nodes, and prints the largest and mean
``|LinDist3Flow - OpenDSS|`` over the phase nodes at the feeder's own loads (the
``base_voltages`` table), as a markdown table. Times are the best of ``--repeat`` runs.

Two diagnostic columns split the error: ``max err, solved loads`` puts each load at the power
OpenDSS's solve gives it (voltage-dependent load models, delta legs as OpenDSS splits them),
so what is left is LinDist3Flow's own (lossless lines, balanced angles); ``|sqrt(w) -
(1+w)/2|`` is the largest difference between the magnitude ``base_voltages`` reports and
FORMULATION's linearisation of it around 1 p.u.
"""

from __future__ import annotations

import argparse
import resource
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def _best(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def _solved_loads(net: Any) -> tuple[np.ndarray, np.ndarray]:
    """Per-unit load per model node at the power OpenDSS's solve gives each load (the engine
    still holds ``net``'s feeder, solved)."""
    import opendssdirect as dss

    index = dict(zip(net.dss_nodes, net.dss_node_index.tolist(), strict=True))
    s = np.zeros(net.n_nodes, dtype=complex)
    ok = dss.Loads.First()
    while ok:
        ce = dss.CktElement
        bus = ce.BusNames()[0].split(".")[0].lower()
        pw = np.asarray(ce.Powers(), dtype=float)
        for k, node in enumerate(ce.NodeOrder()[: ce.NumConductors()]):
            if node:
                s[index[f"{bus}.{node}"]] += complex(pw[2 * k], pw[2 * k + 1])
        ok = dss.Loads.Next()
    return s.real / net.base_kva_phase, s.imag / net.base_kva_phase


def measure(name: str, repeat: int) -> dict[str, Any]:
    from wdrmpc.network import LinDist3Flow, base_voltages, load_feeder

    load_s, net = _best(lambda: load_feeder(name), repeat)
    op_s, op = _best(lambda: LinDist3Flow(net), repeat)
    p, q = op.base_injections
    solve_s, _ = _best(lambda: op.squared(p, q), repeat)
    cols = np.linspace(0, net.n_nodes - 1, min(100, net.n_nodes)).astype(int)
    sens_s, _ = _best(lambda: op.sensitivities(cols), repeat)
    df = base_voltages(net)
    err = (df["lindistflow"] - df["ac"]).abs()
    lp, lq = _solved_loads(net)
    w = op.squared(net.p_fixed - lp, net.q_fixed - lq)[net.dss_node_index]
    solved_err = float(np.abs(np.sqrt(w) - net.ac_vm_pu).max())
    w0 = op.squared(p, q)
    lin = float(np.abs(np.sqrt(w0) - (1 + w0) / 2).max())
    return {
        "solved_err": solved_err, "lin": lin,
        "feeder": name, "buses": net.n_buses, "nodes": net.n_nodes,
        "regulators": len(net.regulators), "load_s": load_s, "operator_ms": 1e3 * op_s,
        "solve_ms": 1e3 * solve_s, "sens100_ms": 1e3 * sens_s,
        "max_err": float(err.max()), "mean_err": float(err.mean()), "worst": str(err.idxmax()),
    }


def main() -> None:
    from wdrmpc.network import available_feeders

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--feeders", nargs="+", default=available_feeders())
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    rows = [measure(name, args.repeat) for name in args.feeders]
    print("| feeder | buses | phase nodes | regulated windings | load (s) | LinDist3Flow "
          "operator (ms) | voltage solve (ms) | 100 sensitivity columns (ms) | max error "
          "(p.u.) | mean error (p.u.) | worst node | max err, solved loads | "
          "\\|sqrt(w) - (1+w)/2\\| |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|")
    for r in rows:
        print(f"| {r['feeder']} | {r['buses']} | {r['nodes']} | {r['regulators']} | "
              f"{r['load_s']:.3f} | {r['operator_ms']:.2f} | {r['solve_ms']:.2f} | "
              f"{r['sens100_ms']:.2f} | {r['max_err']:.4f} | {r['mean_err']:.4f} | "
              f"{r['worst']} | {r['solved_err']:.4f} | {r['lin']:.4f} |")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\npeak RSS of this process: {peak:.0f} MB")


if __name__ == "__main__":
    main()
