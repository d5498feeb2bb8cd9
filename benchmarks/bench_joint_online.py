"""Online time per period of the deployed plan under the joint target against the per-row
run, on a large grid: the per-row plan (``--target individual``) and the joint target's
plan at a given candidate (``solver.joint_rows`` of the scenario), taking turns in one
process so that a burst of load hits both.

    .venv/bin/python benchmarks/bench_joint_online.py simbench-mvlv-rural --level 0.05 \\
        --epsilon 0.001 --repeat 3

Prints a table (median online time per period of each closed loop, best of the repeats)
and the process's peak RSS (loading, data, both plans), and writes
``results/bench/joint_online.json``. ``--max-s`` and ``--max-gib`` make it exit 1 when the
joint plan's best median time per period or the peak RSS is above them: ``ieee9500 --level
0.0125 --max-s 1 --max-gib 6`` is the row for the 9,500-node feeder's targets.
"""

from __future__ import annotations

import argparse
import dataclasses
import resource

import numpy as np
from _harness import inputs, markdown_table, write_results

from wdrmpc.config import Target, load_config
from wdrmpc.joint import JointPlanner, per_row_allocation
from wdrmpc.simulation import closed_loop


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", nargs="?", default="simbench-mvlv-rural")
    ap.add_argument("--level", type=float, default=0.05, help="the joint candidate's level")
    ap.add_argument("--epsilon", type=float, default=0.001, help="its radius (MW)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--max-s", type=float, default=None,
                    help="exit 1 if the joint plan's time per period is above this (s)")
    ap.add_argument("--max-gib", type=float, default=None,
                    help="exit 1 if the process's peak RSS is above this (GiB)")
    args = ap.parse_args()
    cfg, net, data = inputs(load_config(args.case))
    row_cfg = dataclasses.replace(cfg, risk=dataclasses.replace(
        cfg.risk, target=Target.INDIVIDUAL, epsilon=args.epsilon))
    planner = JointPlanner(cfg, net, data)
    alloc = per_row_allocation(planner, args.level, args.epsilon, cfg.risk.beta)
    times: dict[str, list[float]] = {"per-row": [], "joint": []}
    info: dict[str, tuple[int, float]] = {}
    for _ in range(args.repeat):
        for name in times:
            loop = (closed_loop(row_cfg, net, data) if name == "per-row" else closed_loop(
                cfg, net, data, prepared=planner.problem(alloc, args.epsilon)))
            times[name].append(float(np.median(loop.online_s)))
            info[name] = (int(loop.spec.row_nodes.size),
                          float(sum(p.objective for p in loop.periods)))
    best = {k: min(v) for k, v in times.items()}
    rows = [[name, info[name][0], f"{info[name][1]:.3f}", f"{best[name] * 1e3:.1f}",
             f"{best[name] / best['per-row']:.2f}"] for name in times]
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    lines = [f"{args.case}: joint candidate level {args.level:g}, radius {args.epsilon:g} MW, "
             f"best of {args.repeat}", "",
             *markdown_table(["plan", "voltage rows", "sum of objectives ($)",
                              "online per period (ms)", "ratio"], rows),
             "", f"peak RSS of this process: {peak_mib:.0f} MiB"]
    print("\n".join(lines))
    write_results("joint_online", {"case": args.case, "level": args.level,
                                   "epsilon": args.epsilon, "times_s": times,
                                   "peak_rss_mib": peak_mib}, lines)
    over = []
    if args.max_s is not None and best["joint"] > args.max_s:
        over.append(f"joint plan {best['joint']:.3f} s per period > {args.max_s:g} s")
    if args.max_gib is not None and peak_mib / 1024 > args.max_gib:
        over.append(f"peak RSS {peak_mib / 1024:.2f} GiB > {args.max_gib:g} GiB")
    if over:
        raise SystemExit("target missed: " + "; ".join(over))


if __name__ == "__main__":
    main()
