"""Batch AC power-flow throughput of :func:`wdrmpc.network.ac_power_flow`.

Times ``ac_power_flow`` on ``S`` random load scenarios (each node's load scaled by
an independent U(0, 1.2) factor) for case38si and case94pi, per calculation
method and thread count. The time includes wdrmpc's own batch preparation
(input checks, sign/unit conversion, building the update dataset) and the
power-grid-model solve; the static model is cached, so a warm-up call builds it
first. Best of ``--repeat`` runs. Writes ``results/bench/ac.json``.

With ``--deviation`` it instead prints max |V_lin - V_ac| (p.u.) at uniform load
levels 0.1/0.25/0.5/0.75/1.0 x the case load (the table in docs/network.md).

With ``--large N`` it times the whole AC check (``ac_validate``, ``N`` realisations x the
applied periods) of the planned closed loop of the named case ``simbench-mvlv-rural`` (5,477
nodes; the simbench extra), one child process per ``--chunk-mb`` value, with its peak RSS;
``--rev REV`` adds that git revision's ``evaluation/_ac.py`` (``--rev-scenarios``
realisations) and this tree's at the same count. Writes ``results/bench/ac-large.json``.

Usage::

    .venv/bin/python benchmarks/bench_ac.py [--scenarios 10000] [--repeat 3]
    .venv/bin/python benchmarks/bench_ac.py --deviation
    .venv/bin/python benchmarks/bench_ac.py --large 1000 --chunk-mb 256 512 1024 [--rev REV]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

from wdrmpc.network import ac_power_flow, lindistflow, load_network

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _harness import (  # noqa: E402
    Revision,
    best_of,
    emit,
    peak_rss_mb,
    planned_loop,
    run_child,
    write_results,
)

LARGE_CASE = "simbench-mvlv-rural"


def deviation_table(cases: list[str]) -> None:
    """Print max |V_lin - V_ac| per case and load level."""
    levels = (0.1, 0.25, 0.5, 0.75, 1.0)
    print("| case | " + " | ".join(f"{lv:g} x load" for lv in levels) + " |")
    print("|---" * (len(levels) + 1) + "|")
    for case in cases:
        net = load_network(case)
        devs = []
        for lv in levels:
            p, q = -lv * net.p_load, -lv * net.q_load
            v_ac = ac_power_flow(net, p, q, method="newton_raphson", tolerance=1e-12)
            devs.append(float(np.max(np.abs(lindistflow(net, p, q) - v_ac))))
        print(f"| {case} | " + " | ".join(f"{d:.3e}" for d in devs) + " |")


def _large_child(spec: dict) -> None:
    """One configuration of ``--large`` (in its own process): emit its measurement."""
    from wdrmpc.evaluation import ac_validate

    d = planned_loop(LARGE_CASE)
    rss0 = peak_rss_mb()
    kw: dict = {"n_scenarios": spec["n"], "rng": 7}
    if spec["rev"]:
        with Revision(spec["rev"]) as rev:
            fn = rev.module("evaluation/_ac.py").ac_validate
    else:
        fn = ac_validate
        kw["max_chunk_mb"] = spec["mb"]
    t = time.perf_counter()
    ac = fn(d["loop"], d["data"], d["network"], **kw)
    wall = time.perf_counter() - t
    emit({**spec, "wall_s": wall, "ac_s": ac.ac_s, "flows": ac.n_scenarios * ac.n_periods,
          "rss_plan_mb": rss0, "rss_peak_mb": peak_rss_mb(), "rel_lin": ac.reliability_lin,
          "rel_ac": ac.reliability_ac, "max_dv": ac.max_abs_dv_pu, "diverged": ac.diverged})


def large_table(n: int, chunk_mb: list[float], rev: str | None, old_n: int) -> None:
    """The ``--large`` table (see the module doc)."""
    runs = [{"n": n, "mb": mb, "rev": None} for mb in chunk_mb]
    if rev:
        runs.append({"n": old_n, "mb": None, "rev": rev})
        runs.append({"n": old_n, "mb": 512.0, "rev": None})
    print(f"{LARGE_CASE} (5,477 nodes), its planned closed loop; {os.cpu_count()} CPUs")
    print("| code | realisations | power flows | max_chunk_mb | wall (s) | AC (s) | flows/s | "
          "peak RSS after plan (MiB) | peak RSS after check (MiB) | AC / lin reliability | "
          "max abs V_ac - V_lin (p.u.) |")
    print("|---" * 11 + "|")
    rows = []
    for spec in runs:
        r = run_child([sys.executable, __file__, "--large-child", json.dumps(spec)])
        if r["status"] != "ok":
            print(f"| {spec} | failed: {r['note']} |", flush=True)
            continue
        rows.append(r)
        code = f"{rev}" if r["rev"] else "this tree"
        mb = "-" if r["mb"] is None else f"{r['mb']:g}"
        print(f"| {code} | {r['n']} | {r['flows']} | {mb} | {r['wall_s']:.1f} | "
              f"{r['ac_s']:.1f} | {r['flows'] / r['wall_s']:.0f} | {r['rss_plan_mb']:.0f} | "
              f"{r['rss_peak_mb']:.0f} | {r['rel_ac']:.4f} / {r['rel_lin']:.4f} | "
              f"{r['max_dv']:.2e} |", flush=True)
    write_results("ac-large", {"rev": rev, "runs": rows})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", type=int, default=10_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--cases", nargs="+", default=["case38si", "case94pi"])
    parser.add_argument("--deviation", action="store_true", help="print the AC deviation table")
    parser.add_argument("--large", type=int, default=0, metavar="N",
                        help=f"ac_validate on {LARGE_CASE}'s planned loop, N realisations")
    parser.add_argument("--chunk-mb", type=float, nargs="+", default=[512.0])
    parser.add_argument("--rev", default=None, help="--large: also this git revision's _ac.py")
    parser.add_argument("--rev-scenarios", type=int, default=200)
    parser.add_argument("--large-child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.large_child:
        _large_child(json.loads(args.large_child))
        return
    if args.large:
        large_table(args.large, args.chunk_mb, args.rev, args.rev_scenarios)
        return
    if args.deviation:
        deviation_table(args.cases)
        return

    throughput_table(args.cases, args.scenarios, args.repeat)


def throughput_table(cases: list[str], scenarios: int, repeat: int) -> None:
    """Print and write the flows-per-second table (see the module doc)."""
    rng = np.random.default_rng(0)
    print(f"{scenarios} scenarios, best of {repeat}, {os.cpu_count()} CPUs")
    header = f"{'case':<10} {'method':<18} {'threads':>7} {'time_s':>8} {'scenarios/s':>12}"
    print(header)
    print("-" * len(header))
    rows = []
    for case in cases:
        net = load_network(case)
        f = rng.uniform(0.0, 1.2, (scenarios, net.n_nodes))
        p, q = -f * net.p_load, -f * net.q_load
        ac_power_flow(net, p[:10], q[:10])  # build and cache the static model
        for method in ("iterative_current", "newton_raphson"):
            for threads in (-1, 2, 0):
                best, _ = best_of(partial(ac_power_flow, net, p, q, threading=threads,
                                          method=method), repeat)
                rows.append({"case": case, "method": method, "threads": threads, "s": best})
        rows.append({"case": case, "method": "lindistflow", "threads": 1,
                     "s": best_of(partial(lindistflow, net, p, q), 1)[0]})
        for r in rows[-7:]:
            label = {-1: "1 (seq)", 0: "all"}.get(r["threads"], str(r["threads"]))
            print(f"{case:<10} {r['method']:<18} {label:>7} {r['s']:8.3f} "
                  f"{scenarios / r['s']:12.0f}", flush=True)
    write_results("ac", {"scenarios": scenarios, "repeat": repeat, "rows": rows})

if __name__ == "__main__":
    main()
