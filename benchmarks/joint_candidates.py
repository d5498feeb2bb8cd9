"""The joint target's plan at chosen candidates, family by family: for a scenario and
each ``level:radius`` pair, the closed loop of ``JointPlanner`` with ``solver.joint_rows``
shared and per-candidate, its reliability per family on held-out test days, its cost,
its voltage rows, and per rule participant the share of tests in which it leaves its
lower limit (a curtailment unit: curtails more than its PV produces).

    .venv/bin/python benchmarks/joint_candidates.py ieee13 --at 0.05:0.005 0.05:0.0143
    .venv/bin/python benchmarks/joint_candidates.py /path/ieee123-joint.toml --at 0.0354:0.001 \\
        --modes per-candidate --tests 200

Prints a table and writes ``results/bench/joint_candidates.json``.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
from _harness import inputs, markdown_table, write_results

from wdrmpc.config import load_config
from wdrmpc.evaluation import evaluate, realise
from wdrmpc.joint import JointPlanner, per_row_allocation


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", help="a built-in name or a TOML path")
    ap.add_argument("--at", nargs="+", default=["0.05:0.001"], help="level:radius pairs")
    ap.add_argument("--modes", nargs="+", default=["shared", "per-candidate"])
    ap.add_argument("--tests", type=int, default=1000)
    args = ap.parse_args()
    base, net, data = inputs(load_config(args.case))
    rows, out = [], []
    for mode in args.modes:
        cfg = dataclasses.replace(base, solver=dataclasses.replace(base.solver, joint_rows=mode))
        planner = JointPlanner(cfg, net, data)
        for pair in args.at:
            level, eps = (float(x) for x in pair.split(":"))
            loop = planner.run(per_row_allocation(planner, level, eps, cfg.risk.beta), eps)
            rel = evaluate(loop, data, tests=args.tests, rounds=1, rng=np.random.default_rng(0))
            fam = {k: v for k, v in rel.as_dict().items() if isinstance(v, float)}
            gen = np.random.default_rng(0)
            test = np.asarray(data.pv_errors_test)
            real = realise(loop, np.asarray(data.disturbance_model.sample(gen, args.tests)),
                           test[gen.integers(0, test.shape[0], args.tests)])
            below = (np.asarray(real.pg) < np.asarray(real.pg_min) - 1e-7).any(axis=1).mean(0)
            cost = loop.applied_cost()["total"]
            out.append({"mode": mode, "level": level, "epsilon": eps, "cost": cost,
                        "voltage_rows": int(loop.spec.row_nodes.size), "families": fam,
                        "below_lower_limit": below.tolist()})
            rows.append([mode, f"{level:g}", f"{eps:g}", f"{cost:.2f}",
                         int(loop.spec.row_nodes.size),
                         ", ".join(f"{k} {v:.3f}" for k, v in fam.items()),
                         " ".join(f"{b:.3f}" for b in below)])
    lines = [f"{args.case}: {args.tests} tests on the held-out days, seed {base.seed}", "",
             *markdown_table(["joint_rows", "level", "radius (MW)", "cost ($)", "voltage rows",
                              "reliability by family",
                              "share below the lower limit, per rule participant"], rows)]
    print("\n".join(lines))
    write_results("joint_candidates", {"case": args.case, "runs": out}, lines)


if __name__ == "__main__":
    main()
