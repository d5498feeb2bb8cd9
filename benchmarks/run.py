"""Benchmarks of every stage: stage 2, stage 1, DR engine, evaluation, AC, sweeps, memory.

``python benchmarks/run.py [--quick]`` (``make bench``) prints each table and writes JSON
and markdown to ``benchmarks/results/``: the stage-2 table here, then the stage-1
(``bench_tube.py``), DR-engine (``bench_dro.py``), AC (``bench_ac.py``) and sweep
(``bench_sweep.py``) tables from their scripts, run as subprocesses, and the peak memory
of ``wdrmpc reproduce --quick`` (``--full-reproduction``: the full one). Paper Table II
(MATLAB+CVX+MOSEK, 4-core laptop), seconds: exact 733 / 5144 / 13842 / >50000 and
accelerated 136 / 463 / 897 / 2661 for N = 10 / 30 / 50 / 100.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from bench_eval import eval_throughput  # noqa: E402
from bench_stage2 import (  # noqa: E402
    CVXPY_REL_TOL,
    WHOLE_YEAR_FROM_N,
    cvxpy_difference,
    pieces,
    pv_history,
    time_cvxpy,
    time_model,
)

PAPER = {10: (733, 136), 30: (5144, 463), 50: (13842, 897), 100: (">50000", 2661)}


def main() -> None:
    """Run the selected benchmarks and write the results."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="small subset (minutes)")
    ap.add_argument("--skip-stage2", action="store_true",
                    help="only the evaluation, the other stages and the memory probe")
    ap.add_argument("--full-reproduction", action="store_true",
                    help="memory probe on the full `wdrmpc reproduce` (tens of minutes) "
                         "instead of --quick")
    args = ap.parse_args()
    if args.quick:
        grid = [("paper-38bus", 16, "projected", n) for n in (10, 30, 100)]
        grid += [("paper-38bus", 16, "lipschitz", 10), ("paper-94bus", 8, "projected", 30)]
        cvx_n = [10]
    else:
        # per-sample forms grow with N (the paper's formulation): they stop at N = 100
        # N = 1000 is out of reach: one TMY year holds 365 PV days (train + test)
        grid = [("paper-38bus", 16, "projected", n) for n in (10, 30, 50, 100, 300)]
        grid += [("paper-38bus", 16, f, n) for f in ("lipschitz", "exact")
                 for n in (10, 30, 50, 100)]
        grid += [("paper-94bus", 8, f, n) for f in ("projected", "lipschitz") for n in (30, 100)]
        cvx_n = [100]
    rows = []
    failures: list[str] = []
    if args.skip_stage2:
        grid = []
    for case, tc, form, n in grid:
        # per-sample rows: 2 periods (one cold, one warm re-solve) keep the run in hours
        periods = 3 if form == "projected" else 2
        point = pieces(case, form, tc, n, periods)
        cfg, spec, dr = point.cfg, point.spec, point.dr
        r = time_model(cfg, spec, dr)
        row = {"case": case, "Tc": tc, "form": form, "N": n, "pv_history": pv_history(cfg),
               "precompute_s": point.precompute_s,
               **{k: r[k] for k in ("update_s", "solve_s", "total_s", "rows", "cols")}}
        if form == "projected":
            # the same periods with HiGHS's dual steepest-edge pricing instead of the
            # default Devex (wdrmpc.mpc._model.HIGHS_OPTIONS), same run
            d = time_model(cfg, spec, dr, highs_options={"simplex_dual_edge_weight_strategy": 2})
            row["steepest_edge_total_s"] = d["total_s"]
        if form == "lipschitz" and n in cvx_n:
            soc0 = np.array([s.soc_init_mwh for s in cfg.stations])
            c = time_cvxpy(point, [soc0, *r["soc"][:-1]])
            rel, failure = cvxpy_difference(case, tc, n, r["objective"], c["objective"])
            row["cvxpy_s"] = c["total_s"]
            row["cvxpy_rel_obj_diff"] = rel
            row["cvxpy_rel_tol"] = CVXPY_REL_TOL
            if failure is not None:
                failures.append(failure)
        rows.append(row)
        print(json.dumps(row), flush=True)
    t = time.perf_counter()
    ev = eval_throughput(50_000 if args.quick else 250_000)
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out = {"stage2": rows, "evaluation": ev, "peak_rss_mb": rss_mb,
           "wall_s": time.perf_counter() - t, "paper_table2": PAPER}
    res_dir = Path(__file__).parent / "results"
    res_dir.mkdir(exist_ok=True)
    name = "evaluation" if args.skip_stage2 else "results"
    (res_dir / f"{name}.json").write_text(json.dumps(out, indent=1))
    lines = ["| case | Tc | form | N | PV history | LP rows | update ms | solve ms | total ms | "
             "steepest-edge total ms | cvxpy s | cvxpy rel. obj. diff |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        dse = r.get("steepest_edge_total_s")
        diff = r.get("cvxpy_rel_obj_diff")
        lines.append(f"| {r['case']} | {r['Tc']} | {r['form']} | {r['N']} | {r['pv_history']} | "
                     f"{r['rows']:,} | {r['update_s'] * 1e3:.1f} | {r['solve_s'] * 1e3:.1f} | "
                     f"{r['total_s'] * 1e3:.1f} | {'' if dse is None else f'{dse * 1e3:.1f}'} | "
                     f"{r.get('cvxpy_s', '')} | {'' if diff is None else f'{diff:.2g}'} |")
    lines.append(f"\nPV history: the default months for N < {WHOLE_YEAR_FROM_N}; the whole TMY "
                 "year from there on (the default months hold too few training days), so the "
                 "rows before and after use different days.")
    lines.append(f"\nevaluation: {ev['per_second']:.0f} realisations/s; "
                 f"peak RSS {rss_mb:.0f} MiB")
    (res_dir / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines), flush=True)
    failures += _other_benchmarks(res_dir, quick=args.quick,
                                  full_reproduction=args.full_reproduction)
    if failures:
        print("\nFAILED:\n" + "\n".join(f"* {f}" for f in failures), file=sys.stderr, flush=True)
        sys.exit(1)


def _other_benchmarks(res_dir: Path, *, quick: bool, full_reproduction: bool = False) -> list[str]:
    """Run the other stages' benchmark scripts and the memory probe; save their output.

    Returns one line per failure (a script's or the probed command's non-zero exit status).
    """
    here = Path(__file__).parent
    py = sys.executable
    runs = {
        "stage1": [py, str(here / "bench_tube.py"), "--repeat", "1" if quick else "3"],
        "dro": [py, str(here / "bench_dro.py"), "--repeat", "1" if quick else "3"],
        "ac": [py, str(here / "bench_ac.py"), "--scenarios", "2000" if quick else "10000"],
        "sweep": [py, str(here / "bench_sweep.py"), *(
            ["--points", "4", "--periods", "3", "--tests", "500", "--repeat", "1"]
            if quick else [])],
    }
    failures = []
    for name, cmd in runs.items():
        # check=False: a failing script is reported (its output saved) and fails the run at
        # the end, after the remaining benchmarks
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        text = proc.stdout if proc.returncode == 0 else proc.stdout + proc.stderr
        (res_dir / f"{name}.txt").write_text(text)
        print(f"\n## {name}\n{text}", flush=True)
        if proc.returncode != 0:
            failures.append(f"{name} benchmark ({' '.join(cmd[1:])}) exited with "
                            f"{proc.returncode}")
    # peak memory of the reproduction, summed over its process tree (dask workers too)
    from peak_memory import measure

    with tempfile.TemporaryDirectory() as tmp:
        cmd = [str(Path(py).parent / "wdrmpc"), "reproduce", "--out", tmp]
        if not full_reproduction:
            cmd.append("--quick")
        r = measure(cmd, quiet=True)
        label = "wdrmpc reproduce" + ("" if full_reproduction else " --quick")
        line = (f"{label}: exit {int(r['returncode'])}, {r['wall_s']:.0f} s wall, peak RSS "
                f"of the process tree {r['peak_tree_mb']:.0f} MiB (largest process "
                f"{r['peak_process_mb']:.0f} MiB)")
    (res_dir / "memory.txt").write_text(line + "\n")
    print(f"\n## memory\n{line}", flush=True)
    if int(r["returncode"]) != 0:
        failures.append(f"memory probe: {label} exited with {int(r['returncode'])}")
    return failures

if __name__ == "__main__":
    main()
