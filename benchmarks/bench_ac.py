"""Batch AC power-flow throughput of :func:`wdrmpc.network.ac_power_flow`.

Times ``ac_power_flow`` on ``S`` random load scenarios (each node's load scaled by
an independent U(0, 1.2) factor) for case38si and case94pi, per calculation
method and thread count. The time includes wdrmpc's own batch preparation
(input checks, sign/unit conversion, building the update dataset) and the
power-grid-model solve; the static model is cached, so a warm-up call builds it
first. Best of ``--repeat`` runs.

With ``--deviation`` it instead prints max |V_lin - V_ac| (p.u.) at uniform load
levels 0.1/0.25/0.5/0.75/1.0 x the case load (the table in docs/network.md).

Usage::

    .venv/bin/python benchmarks/bench_ac.py [--scenarios 10000] [--repeat 3]
    .venv/bin/python benchmarks/bench_ac.py --deviation
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from wdrmpc.network import ac_power_flow, lindistflow, load_network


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
    """One configuration of ``--large`` (in its own process): print a JSON line."""
    sys.path.insert(0, str(Path(__file__).parent))
    from mvlv_plan import mvlv_plan

    from wdrmpc.evaluation import ac_validate

    d = mvlv_plan()
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kw: dict = {"n_scenarios": spec["n"], "rng": 7}
    if spec["rev"]:
        import importlib.util

        text = subprocess.run(["git", "show", f"{spec['rev']}:src/wdrmpc/evaluation/_ac.py"],
                              cwd=Path(__file__).resolve().parent.parent, check=True,
                              capture_output=True, text=True).stdout
        path = Path(os.environ.get("TMPDIR", "/tmp")) / f"old_ac_{os.getpid()}.py"
        path.write_text(text)
        mspec = importlib.util.spec_from_file_location("old_ac", path)
        assert mspec is not None
        assert mspec.loader is not None
        old = importlib.util.module_from_spec(mspec)
        sys.modules["old_ac"] = old
        mspec.loader.exec_module(old)
        fn = old.ac_validate
    else:
        fn = ac_validate
        kw["max_chunk_mb"] = spec["mb"]
    t = time.perf_counter()
    ac = fn(d["loop"], d["data"], d["network"], **kw)
    wall = time.perf_counter() - t
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({**spec, "wall_s": wall, "ac_s": ac.ac_s, "flows": ac.n_scenarios *
                      ac.n_periods, "rss_plan_mb": rss0, "rss_peak_mb": rss1,
                      "rel_lin": ac.reliability_lin, "rel_ac": ac.reliability_ac,
                      "max_dv": ac.max_abs_dv_pu, "diverged": ac.diverged}))


def large_table(n: int, chunk_mb: list[float], rev: str | None, old_n: int) -> None:
    """The ``--large`` table (see the module doc)."""
    runs = [{"n": n, "mb": mb, "rev": None} for mb in chunk_mb]
    if rev:
        runs.append({"n": old_n, "mb": None, "rev": rev})
        runs.append({"n": old_n, "mb": 512.0, "rev": None})
    print(f"simbench:1-MVLV-rural-all-0-sw (5,477 nodes), made-up plan, 12 periods; "
          f"{os.cpu_count()} CPUs")
    print("| code | realisations | power flows | max_chunk_mb | wall (s) | AC (s) | flows/s | "
          "peak RSS after plan (MiB) | peak RSS after check (MiB) | AC / lin reliability | "
          "max abs V_ac - V_lin (p.u.) |")
    print("|---" * 11 + "|")
    for spec in runs:
        out = subprocess.run([sys.executable, __file__, "--large-child", json.dumps(spec)],
                             capture_output=True, text=True, env={**os.environ})
        if out.returncode != 0:
            print(f"| {spec} | failed: {out.stderr.strip().splitlines()[-1:]} |")
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        code = f"before ({rev})" if r["rev"] else "after"
        mb = "-" if r["mb"] is None else f"{r['mb']:g}"
        print(f"| {code} | {r['n']} | {r['flows']} | {mb} | {r['wall_s']:.1f} | "
              f"{r['ac_s']:.1f} | {r['flows'] / r['wall_s']:.0f} | {r['rss_plan_mb']:.0f} | "
              f"{r['rss_peak_mb']:.0f} | {r['rel_ac']:.4f} / {r['rel_lin']:.4f} | "
              f"{r['max_dv']:.2e} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", type=int, default=10_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--cases", nargs="+", default=["case38si", "case94pi"])
    parser.add_argument("--deviation", action="store_true", help="print the AC deviation table")
    parser.add_argument("--large", type=int, default=0, metavar="N",
                        help="ac_validate on the 5,477-node MV/LV plan, N realisations")
    parser.add_argument("--chunk-mb", type=float, nargs="+", default=[512.0])
    parser.add_argument("--old", default=None, metavar="REV", help="before/after with REV")
    parser.add_argument("--old-scenarios", type=int, default=200)
    parser.add_argument("--large-child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.large_child:
        _large_child(json.loads(args.large_child))
        return
    if args.large:
        large_table(args.large, args.chunk_mb, args.old, args.old_scenarios)
        return
    if args.deviation:
        deviation_table(args.cases)
        return

    rng = np.random.default_rng(0)
    print(f"{args.scenarios} scenarios, best of {args.repeat}, {os.cpu_count()} CPUs")
    header = f"{'case':<10} {'method':<18} {'threads':>7} {'time_s':>8} {'scenarios/s':>12}"
    print(header)
    print("-" * len(header))
    for case in args.cases:
        net = load_network(case)
        f = rng.uniform(0.0, 1.2, (args.scenarios, net.n_nodes))
        p, q = -f * net.p_load, -f * net.q_load
        ac_power_flow(net, p[:10], q[:10])  # build and cache the static model
        for method in ("iterative_current", "newton_raphson"):
            for threads in (-1, 2, 0):
                best = np.inf
                for _ in range(args.repeat):
                    t0 = time.perf_counter()
                    ac_power_flow(net, p, q, threading=threads, method=method)
                    best = min(best, time.perf_counter() - t0)
                label = {-1: "1 (seq)", 0: "all"}.get(threads, str(threads))
                print(
                    f"{case:<10} {method:<18} {label:>7} {best:8.3f} {args.scenarios / best:12.0f}"
                )
        t0 = time.perf_counter()
        lindistflow(net, p, q)
        dt = time.perf_counter() - t0
        print(f"{case:<10} {'lindistflow':<18} {'1':>7} {dt:8.3f} {args.scenarios / dt:12.0f}")


if __name__ == "__main__":
    main()
