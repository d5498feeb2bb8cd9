"""Evaluation throughput: ``wdrmpc.evaluation.evaluate`` and ``fast_violations``.

``eval_throughput`` (used by ``run.py``): realisations per second of ``evaluate`` on the
default 38-bus run.

``python benchmarks/bench_eval.py [--rev 55d5af9] [--tests 5000] [--repeat 3]`` prints the
before/after table: ``fast_violations`` of commit ``REV`` (its ``_reliability.py`` loaded
by file path beside the current one) against this tree, on the same ``tests``
realisations (``w`` from the disturbance model, ``xi`` drawn from the test days), best of
``repeat``, alternating, in one process; the largest difference of the violation amounts
and whether every pass/fail verdict agrees; then ``evaluate`` (``tests`` x 1 round, fresh
draws, set-up included) old and new, with its peak traced memory (``tracemalloc``, which
numpy reports to; a separate call, as tracing slows it down). Cases: the 12-period runs of
``paper-38bus`` and ``paper-94bus`` (per-row target, paper radius), ``simbench-mv-rural``
(the same) and the made-up plan on the 5,477-node SimBench MV/LV system
(``benchmarks/mvlv_plan.py``; ``--no-large`` leaves it out).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
import tracemalloc
from functools import partial
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))


def eval_throughput(tests: int = 250_000) -> dict:
    """Run the default 38-bus loop once, then time ``evaluate`` on ``tests`` realisations."""
    import wdrmpc
    from wdrmpc.evaluation import evaluate

    res = wdrmpc.run("paper-38bus", tests=200)
    t = time.perf_counter()
    evaluate(res.loop, res.data, tests=tests, rounds=1, rng=np.random.default_rng(1))
    dt = time.perf_counter() - t
    return {"tests": tests, "seconds": dt, "per_second": tests / dt}


def _old_module(rev: str) -> ModuleType:
    root = Path(__file__).resolve().parent.parent
    text = subprocess.run(["git", "show", f"{rev}:src/wdrmpc/evaluation/_reliability.py"],
                          cwd=root, check=True, capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp()) / "old_reliability.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("old_reliability", path)
    if spec is None or spec.loader is None:
        raise ImportError(path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["old_reliability"] = module
    spec.loader.exec_module(module)
    return module


def _cases(large: bool) -> list[tuple[str, Any, Any]]:
    from wdrmpc.config import load_config, with_overrides
    from wdrmpc.data import from_config
    from wdrmpc.network import load_network
    from wdrmpc.simulation import closed_loop

    out = []
    for case in ("paper-38bus", "paper-94bus", "simbench-mv-rural"):
        cfg = with_overrides(load_config(case), target="individual", epsilon=0.001)
        data = from_config(cfg, np.random.default_rng(cfg.seed))
        loop = closed_loop(cfg, load_network(cfg.case), data)
        out.append((case, loop, data))
    if large:
        from mvlv_plan import mvlv_plan

        d = mvlv_plan()
        out.append(("mvlv-rural (made-up plan)", d["loop"], d["data"]))
    return out


def _best(f: Any, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t)
    return best


def _alternate(fs: list[Any], repeat: int) -> list[float]:
    """Best wall time of each call, the calls alternating ``repeat`` times."""
    best = [np.inf] * len(fs)
    for _ in range(repeat):
        for i, f in enumerate(fs):
            best[i] = min(best[i], _best(f, 1))
    return best


def _peak_mb(f: Any) -> float:
    tracemalloc.start()
    f()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


def compare(rev: str, tests: int, repeat: int, large: bool) -> list[dict]:
    """The before/after rows (see the module doc)."""
    from wdrmpc.evaluation import evaluate, fast_violations

    old = _old_module(rev)
    rows = []
    for name, loop, data in _cases(large):
        rng = np.random.default_rng(0)
        w = data.disturbance_model.sample(rng, tests)
        xi = data.sample_pv_errors_test(rng, tests)
        a, b = old.fast_violations(loop, w, xi), fast_violations(loop, w, xi)
        diff = max(float(np.abs(a[k] - b[k]).max()) for k in a)
        same = all(np.array_equal(a[k] > 1e-7, b[k] > 1e-7) for k in a)
        t_old, t_new = _alternate([partial(old.fast_violations, loop, w, xi),
                                   partial(fast_violations, loop, w, xi)], repeat)
        del xi

        def ev(mod: Any, loop: Any = loop, data: Any = data) -> Any:
            return mod.evaluate(loop, data, tests=tests, rounds=1,
                                rng=np.random.default_rng(1))

        e_old = _best(lambda: ev(old), 1)
        e_new = _best(lambda: ev(sys.modules["wdrmpc.evaluation._reliability"]), 1)
        r_old = ev(old).rates
        r_new = evaluate(loop, data, tests=tests, rounds=1, rng=np.random.default_rng(1)).rates
        rows.append({
            "case": name, "nodes": int(loop.spec.n_nodes), "pv": int(loop.spec.pv_nodes.size),
            "stations": int(loop.spec.station_nodes.size), "periods": int(loop.pg.shape[0]),
            "fast_old_s": t_old, "fast_new_s": t_new, "max_diff": diff, "same_verdicts": same,
            "eval_old_s": e_old, "eval_new_s": e_new, "same_rates": r_old == r_new,
            "eval_old_mb": _peak_mb(lambda: ev(old)),
            "eval_new_mb": _peak_mb(lambda: ev(sys.modules["wdrmpc.evaluation._reliability"])),
        })
        r = rows[-1]
        print(f"| {name} | {r['nodes']} | {r['pv']} | {t_old * 1e3:.1f} | {t_new * 1e3:.1f} | "
              f"{t_old / t_new:.1f}x | {diff:.1e} | {same} | {e_old:.2f} | {e_new:.2f} | "
              f"{r['eval_old_mb']:.0f} | {r['eval_new_mb']:.0f} | {r['same_rates']} |",
              flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default="55d5af9", help="the 'before' commit")
    ap.add_argument("--tests", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-large", action="store_true", help="leave out the MV/LV plan")
    args = ap.parse_args()
    print(f"{args.tests} realisations; before = {args.rev}; {os.cpu_count()} CPUs; "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    print("| case | nodes | PV units | fast_violations before (ms) | after (ms) | speed-up | "
          "max diff | same verdicts | evaluate before (s) | after (s) | "
          "peak before (MiB) | after (MiB) | same rates |")
    print("|---" * 13 + "|")
    compare(args.rev, args.tests, args.repeat, not args.no_large)


if __name__ == "__main__":
    main()
