"""Evaluation throughput: ``wdrmpc.evaluation.evaluate`` and ``fast_violations``.

``python benchmarks/bench_eval.py [--throughput 250000]`` (part of ``make bench``):
realisations per second of ``evaluate`` on the default 38-bus run.

``python benchmarks/bench_eval.py --cases [NAME ...] [--large] [--rev REV] [--tests 5000]
[--repeat 3]`` prints the per-case table: ``fast_violations`` on ``tests`` realisations
(``w`` from the disturbance model, ``xi`` drawn from the test days), best of ``repeat``,
then ``evaluate`` (``tests`` x 1 round, fresh draws, set-up included) with its peak
traced memory (``tracemalloc``, which numpy reports to; a separate call, as tracing slows
it down). The cases are the closed loops of the named cases (:data:`_harness.CASES`,
per-row target at the paper's radius; default ``paper-38bus paper-94bus
simbench-mv-rural``; ``--large`` adds ``simbench-mvlv-rural``, 5,477 nodes, the simbench
extra). With ``--rev REV`` every timing is taken for that revision's
``evaluation/_reliability.py`` too (loaded beside this tree's, :class:`_harness.Revision`),
alternating with this tree's in one process, with the largest difference of the violation
amounts and whether every pass/fail verdict and every rate agrees.
"""

from __future__ import annotations

import argparse
import os
import sys
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _harness import (  # noqa: E402
    Revision,
    alternate,
    best_of,
    markdown_table,
    planned_loop,
    traced_peak_mb,
    write_results,
)

DEFAULT_CASES = ("paper-38bus", "paper-94bus", "simbench-mv-rural")
LARGE_CASE = "simbench-mvlv-rural"


def eval_throughput(tests: int = 250_000) -> dict[str, float]:
    """Run the default 38-bus loop once, then time ``evaluate`` on ``tests`` realisations."""
    import wdrmpc
    from wdrmpc.evaluation import evaluate

    res = wdrmpc.run("paper-38bus", tests=200, ac_scenarios=0)
    dt, _ = best_of(lambda: evaluate(res.loop, res.data, tests=tests, rounds=1,
                                     rng=np.random.default_rng(1)), 1)
    return {"tests": tests, "seconds": dt, "per_second": tests / dt}


def _evaluate(module: Any, loop: Any, data: Any, tests: int) -> Any:
    return module.evaluate(loop, data, tests=tests, rounds=1, rng=np.random.default_rng(1))


def case_row(name: str, tests: int, repeat: int, old: Any | None) -> dict[str, Any]:
    """One case's timings (this tree's and, with ``old``, the other revision's module)."""
    import wdrmpc.evaluation as new

    d = planned_loop(name)
    loop, data = d["loop"], d["data"]
    rng = np.random.default_rng(0)
    w = data.disturbance_model.sample(rng, tests)
    xi = data.sample_pv_errors_test(rng, tests)
    mods = [new] if old is None else [old, new]
    fast = alternate([partial(m.fast_violations, loop, w, xi) for m in mods], repeat)
    row: dict[str, Any] = {
        "case": name, "nodes": int(loop.spec.n_nodes), "pv": int(loop.spec.pv_nodes.size),
        "periods": int(loop.pg.shape[0]), "fast_s": fast[-1],
        "eval_s": best_of(partial(_evaluate, new, loop, data, tests), 1)[0],
        "eval_mb": traced_peak_mb(partial(_evaluate, new, loop, data, tests))[0]}
    if old is not None:
        a, b = old.fast_violations(loop, w, xi), new.fast_violations(loop, w, xi)
        row.update(
            fast_old_s=fast[0], max_diff=max(float(np.abs(a[k] - b[k]).max()) for k in a),
            same_verdicts=all(np.array_equal(a[k] > 1e-7, b[k] > 1e-7) for k in a),
            eval_old_s=best_of(partial(_evaluate, old, loop, data, tests), 1)[0],
            eval_old_mb=traced_peak_mb(partial(_evaluate, old, loop, data, tests))[0],
            same_rates=(_evaluate(old, loop, data, tests).rates
                        == _evaluate(new, loop, data, tests).rates))
    return row


def case_table(rows: list[dict[str, Any]], rev: str | None) -> list[str]:
    """The per-case table; before/after columns with a revision."""
    if rev is None:
        return markdown_table(
            ["case", "nodes", "PV units", "fast_violations ms", "evaluate s", "peak MiB"],
            [[r["case"], r["nodes"], r["pv"], f"{r['fast_s'] * 1e3:.1f}", f"{r['eval_s']:.2f}",
              f"{r['eval_mb']:.0f}"] for r in rows])
    return markdown_table(
        ["case", "nodes", "PV units", f"fast_violations {rev} (ms)", "this tree (ms)",
         "speed-up", "max diff", "same verdicts", f"evaluate {rev} (s)", "this tree (s)",
         f"peak {rev} (MiB)", "this tree (MiB)", "same rates"],
        [[r["case"], r["nodes"], r["pv"], f"{r['fast_old_s'] * 1e3:.1f}",
          f"{r['fast_s'] * 1e3:.1f}", f"{r['fast_old_s'] / r['fast_s']:.1f}x",
          f"{r['max_diff']:.1e}", r["same_verdicts"], f"{r['eval_old_s']:.2f}",
          f"{r['eval_s']:.2f}", f"{r['eval_old_mb']:.0f}", f"{r['eval_mb']:.0f}",
          r["same_rates"]] for r in rows])


def main() -> None:
    """Parse the options; print the throughput or the per-case table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--throughput", type=int, default=250_000, metavar="N",
                    help="realisations of the throughput line (without --cases / --rev)")
    ap.add_argument("--cases", nargs="*", default=None, metavar="NAME",
                    help=f"the per-case table (default {' '.join(DEFAULT_CASES)})")
    ap.add_argument("--large", action="store_true", help=f"add {LARGE_CASE} to the cases")
    ap.add_argument("--rev", default=None, help="also time this git revision's evaluation")
    ap.add_argument("--tests", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=None, help="results folder (default results/bench)")
    args = ap.parse_args()
    if args.cases is None and args.rev is None and not args.large:
        ev = eval_throughput(args.throughput)
        lines = markdown_table(["case", "realisations", "evaluate s", "realisations per s"],
                               [["paper-38bus", f"{ev['tests']:,}", f"{ev['seconds']:.2f}",
                                 f"{ev['per_second']:,.0f}"]])
        write_results("evaluation", {"evaluation": ev}, lines, args.out)
        print("\n".join(lines))
        return
    names = list(args.cases or DEFAULT_CASES) + ([LARGE_CASE] if args.large else [])
    print(f"{args.tests} realisations; {os.cpu_count()} CPUs; OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}", flush=True)
    rows = []
    if args.rev is None:
        rows = [case_row(n, args.tests, args.repeat, None) for n in names]
    else:
        with Revision(args.rev) as rev:
            old = rev.fast_path()
            rows = [case_row(n, args.tests, args.repeat, old) for n in names]
    lines = case_table(rows, args.rev)
    write_results("evaluation-cases", {"rev": args.rev, "cases": rows}, lines, args.out)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
