"""Online time per period of the deployed plan under the joint target against the per-row
run, on a large grid: the per-row plan (``--target individual``) and the joint target's
plan at a given candidate (``solver.joint_rows`` of the scenario), taking turns in one
process so that a burst of load hits both.

    .venv/bin/python benchmarks/bench_joint_online.py simbench-mvlv-rural --level 0.05 \\
        --epsilon 0.001 --repeat 3

Prints a table (median online time per period of each closed loop, best of the repeats)
and the process's peak RSS (loading, data, both plans), and writes
``results/bench/joint_online.json``. ``ieee9500 --level 0.0125`` is the row for the
9,500-node feeder's targets (at most 1 s per period, 6 GiB).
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
                cfg, net, data, prepared=planner.prepare(alloc, args.epsilon)))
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


if __name__ == "__main__":
    main()
