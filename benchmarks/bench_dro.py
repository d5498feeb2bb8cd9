"""Benchmarks of the DR-CVaR routines.

Run ``python benchmarks/bench_dro.py [--repeat 3]`` (part of ``make bench``); prints a
table of the best of ``--repeat`` wall times per case and writes
``results/bench/dro.json``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from wdrmpc.config import Reformulation
from wdrmpc.dro import (
    voltage_cuts,
    worst_case_cvar,
    worst_case_cvar_batch,
    worst_case_cvar_columns,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _harness import best_of, write_results  # noqa: E402


def main() -> None:
    """Run all cases and print the table."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=None, help="results folder (default results/bench)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    rows: list[dict[str, object]] = []

    x500 = rng.normal(size=(500, 5))
    c10k = rng.normal(size=(10_000, 5))
    t, _ = best_of(lambda: worst_case_cvar_batch(x500, c10k, 0.95, 0.05), args.repeat)
    rows.append({"case": "lipschitz batch, 10000 vectors, N=500, d=5", "seconds": t})

    cols = rng.normal(size=(500, 120))
    hi = np.full(120, 6.0)
    t, _ = best_of(lambda: worst_case_cvar_columns(cols, 0.95, 0.05, support=(-hi, hi)),
                   args.repeat)
    rows.append({"case": "exact 1-D columns, 120 columns, N=500", "seconds": t})

    box = (-np.ones(5), np.ones(5))
    for n in (30, 100):
        xs = np.clip(rng.normal(scale=0.4, size=(n, 5)), -1, 1)
        c = rng.normal(size=5)
        t, _ = best_of(lambda xs=xs, c=c: worst_case_cvar(xs, c, 0.95, 0.1, support=box),
                       args.repeat)
        rows.append({"case": f"exact worst_case_cvar, d=5, N={n} (one LP)", "seconds": t})
        cm = rng.normal(size=(50, 5))
        t, _ = best_of(
            lambda xs=xs, cm=cm: worst_case_cvar_batch(
                xs, cm, 0.95, 0.1, support=box, method=Reformulation.EXACT
            ),
            1,
        )
        rows.append({"case": f"exact batch, 50 vectors, d=5, N={n} (warm-started)", "seconds": t})

    x30 = np.clip(rng.normal(scale=0.4, size=(30, 5)), -1, 1)
    mr = rng.uniform(0.0, 0.05, size=(38, 5))
    mg = rng.uniform(0.0, 0.05, size=(38, 3))
    for meth in (Reformulation.LIPSCHITZ, Reformulation.EXACT):
        t, vc = best_of(
            lambda meth=meth: voltage_cuts(
                mr,
                mg.min(axis=1),
                mg.max(axis=1),
                x30,
                0.95,
                0.1,
                support=box,
                method=meth,
                tol=1e-4,
            ),
            1 if meth is Reformulation.EXACT else args.repeat,
        )
        rows.append(
            {
                "case": f"voltage_cuts {meth.value}, 38 nodes, d=5, N=30, tol=1e-4",
                "seconds": t,
                "max_cuts_upper": int(vc.n_cuts_upper.max()),  # type: ignore[attr-defined]
                "max_cuts_lower": int(vc.n_cuts_lower.max()),  # type: ignore[attr-defined]
            }
        )

    width = max(len(str(r["case"])) for r in rows)
    print(f"{'case':<{width}}  seconds   extra")
    for r in rows:
        extra = {k: v for k, v in r.items() if k not in ("case", "seconds")}
        print(f"{r['case']!s:<{width}}  {float(r['seconds']):8.4f}  {extra if extra else ''}")  # type: ignore[arg-type]
    write_results("dro", {"repeat": args.repeat, "rows": rows}, out=args.out)


if __name__ == "__main__":
    main()
