"""Thermal rows on three-phase feeders: a run with and without them, in one process.

For each case and rating variant, ``wdrmpc.run`` with the built-in config (seed 0), and
the same run with ``grid.thermal = false`` (the family absent, as before it had phase
rows). Prints the cost,
the joint and thermal reliability, the AC check's loading (OpenDSS currents against the
ratings) and the median online time per period, and their ratio on / off.

    PYTHONPATH=src python benchmarks/bench_thermal_phase.py ieee13 --scale 1 0.6 \
        --periods 12 --tests 1000 --ac 200
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import warnings
from typing import Any

import wdrmpc
from wdrmpc.config import load_config


def _one(case: str, scale: float | None, args: argparse.Namespace) -> dict[str, Any]:
    """One run: thermal off (``scale`` None) or on with the ratings times ``scale``."""
    cfg = load_config(case)
    grid = dataclasses.replace(cfg.grid, thermal=scale is not None,
                               thermal_rating_scale=1.0 if scale is None else scale)
    cfg = dataclasses.replace(cfg, grid=grid)
    res = wdrmpc.run(cfg, periods=args.periods, tests=args.tests, rounds=args.rounds,
                     ac_scenarios=args.ac)
    s = res.summary
    ac = s.ac
    rel = s.reliability
    return {
        "cost": s.cost.total,
        "joint": rel.joint, "thermal": getattr(rel, "thermal", None),
        "ac_max_loading": getattr(ac, "max_loading", None) if ac else None,
        "ac_overloaded_share": getattr(ac, "overloaded_share", None) if ac else None,
        "lin_max_loading": getattr(ac, "max_loading_lin", None) if ac else None,
        "ac_voltage_rel": getattr(ac, "reliability_ac", None) if ac else None,
        "online_s_per_period": s.timing.online_s_per_period,
        "soft_periods": len(s.periods.soft),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("cases", nargs="+")
    ap.add_argument("--scale", type=float, nargs="+", default=[1.0])
    ap.add_argument("--periods", type=int, default=12)
    ap.add_argument("--tests", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--ac", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    for case in args.cases:
        for _ in range(args.repeat):  # off and on alternate: a shared machine's load drifts
            off = _one(case, None, args)
            print(json.dumps({"case": case, "variant": "off", **off}), flush=True)
            for scale in args.scale:
                on = _one(case, scale, args)
                ratio = on["online_s_per_period"] / off["online_s_per_period"]
                print(json.dumps({"case": case, "variant": f"scale {scale:g}", **on,
                                  "time_ratio_vs_off": ratio}), flush=True)


if __name__ == "__main__":
    main()
