"""Three-phase feeders: load time, LinDist3Flow time and its error against OpenDSS.

    .venv/bin/python benchmarks/bench_threephase.py [--feeders ieee13 ieee123 ...] [--repeat 3]

For each shipped feeder (``wdrmpc[threephase]``) it times ``load_feeder`` (OpenDSS
compile and solve, reading the elements, building the PhaseNetwork), the LinDist3Flow
operator (two sparse LU factorisations of triangular matrices) and one voltage solve,
the sensitivities of 100 injection nodes, and prints the largest and mean
``|LinDist3Flow - OpenDSS|`` over the phase nodes at the feeder's own loads (the
``base_voltages`` table), as a markdown table. Times are the best of ``--repeat`` runs.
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
    return {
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
          "(p.u.) | mean error (p.u.) | worst node |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for r in rows:
        print(f"| {r['feeder']} | {r['buses']} | {r['nodes']} | {r['regulators']} | "
              f"{r['load_s']:.3f} | {r['operator_ms']:.2f} | {r['solve_ms']:.2f} | "
              f"{r['sens100_ms']:.2f} | {r['max_err']:.4f} | {r['mean_err']:.4f} | "
              f"{r['worst']} |")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\npeak RSS of this process: {peak:.0f} MB")


if __name__ == "__main__":
    main()
