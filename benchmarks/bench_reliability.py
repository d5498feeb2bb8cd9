"""Joint reliability and cost across training draws: the evidence for risk.target = "joint".

For each case and seed (one training draw of PV days and disturbance sequences), runs
WDR-MPC with the joint target (calibrated radius, iterative risk allocation), the same
with uniform Bonferroni and with no budget (the robust box schedule), WDR-MPC with the
per-row target at the paper's radius, SAA-MPC and Normal MPC (per-row target), and
prints mean and worst out-of-sample joint reliability, mean cost and the cost premium
over the per-row WDR-MPC run, with the soft-fallback periods.

    .venv/bin/python benchmarks/bench_reliability.py --seeds 10 --tests 5000
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import wdrmpc

METHODS = {
    "wdr joint (auto, iterative)": dict(method="wdr-mpc", target="joint"),
    "wdr joint (auto, bonferroni)": dict(method="wdr-mpc", target="joint", allocation="bonferroni"),
    "robust box": dict(method="wdr-mpc", target="joint", allocation="robust"),
    "wdr individual (eps 0.001)": dict(method="wdr-mpc", target="individual", epsilon=0.001),
    "saa-mpc (individual)": dict(method="saa-mpc", target="individual", epsilon=0.001),
    "normal-mpc (individual)": dict(method="normal-mpc", target="individual", epsilon=0.001),
}


def one(case: str, seed: int, tests: int, opts: dict) -> dict:
    import dataclasses

    from wdrmpc.config import load_config, with_overrides

    opts = dict(opts)
    alloc = opts.pop("allocation", None)
    cfg = with_overrides(load_config(case), seed=seed, tests=tests, rounds=1, **opts)
    if alloc is not None:
        cfg = dataclasses.replace(cfg, risk=dataclasses.replace(cfg.risk, allocation=alloc))
    t0 = time.perf_counter()
    r = wdrmpc.run(cfg)
    s = r.summary
    return {"joint": s["reliability"]["joint"], "cost": s["cost"]["total"],
            "soft": len(s["periods"]["soft"]), "eps": s["risk"]["epsilon_used"],
            "in_sample": s["reliability"]["in_sample_joint"],
            "estimate": s["risk"].get("estimate_joint"), "wall_s": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", nargs="+", default=["paper-38bus", "paper-94bus"])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--tests", type=int, default=5000)
    ap.add_argument("--out", type=Path, default=Path("results/bench_reliability.json"))
    args = ap.parse_args()
    rows = {}
    for case in args.cases:
        for name, opts in METHODS.items():
            res = [one(case, s, args.tests, opts) for s in range(args.seeds)]
            rows[(case, name)] = res
            print(case, name, [round(x["joint"], 3) for x in res], flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({f"{c}|{m}": v for (c, m), v in rows.items()}, indent=1))
    beta = 0.95
    print()
    print(f"| case | method | mean joint | worst joint | seeds >= {beta} | mean cost ($) "
          "| premium | soft periods | mean eps (MW) | mean wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for case in args.cases:
        base = np.mean([x["cost"] for x in rows[(case, "wdr individual (eps 0.001)")]])
        for name in METHODS:
            res = rows[(case, name)]
            j = np.array([x["joint"] for x in res])
            c = np.mean([x["cost"] for x in res])
            print(f"| {case} | {name} | {j.mean():.3f} | {j.min():.3f} | "
                  f"{int((j >= beta).sum())}/{j.size} | {c:.1f} | {100 * (c / base - 1):+.1f} % | "
                  f"{sum(x['soft'] for x in res)} | {np.mean([x['eps'] for x in res]):.4g} | "
                  f"{np.mean([x['wall_s'] for x in res]):.1f} |")


if __name__ == "__main__":
    main()
