"""Sweep speed-up: the same points serially in-process vs on a 2-worker local dask cluster.

Run ``python benchmarks/bench_sweep.py [--case paper-38bus] [--points 16] [--periods N]
[--tests 5000]``.
The target on a 2-core machine is a cluster wall time of at most 0.6x the serial one.
The serial loop runs in a fresh process and pays the imports and first-call set-up once;
the cluster pays its start and the same set-up once per worker, all included in
"cluster total". The machine may be
shared with other jobs, so repeat and read the load average printed with the table.
Writes ``results/bench/sweep.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _harness import write_results  # noqa: E402


def _tasks(n: int, periods: int | None, tests: int, case: str = "paper-38bus"
           ) -> list[tuple[str, str, dict[str, Any]]]:
    from wdrmpc.sweep import point_id

    epsilons = [0.0, 0.005, 0.01, 0.02, 0.03, 0.05, 0.08, 0.1]
    tasks = []
    for i in range(n):
        params: dict[str, Any] = {"epsilon": epsilons[i % len(epsilons)], "tests": tests}
        if periods is not None:
            params["periods"] = periods
        seed = i // len(epsilons)
        tasks.append((point_id(params, seed), case, {**params, "seed": seed}))
    return tasks


def _serial_here(tasks: list[tuple[str, str, dict[str, Any]]]) -> tuple[float, float]:
    t0 = time.perf_counter()
    from wdrmpc.sweep import run_summary

    first = 0.0
    for i, (_pid, config, overrides) in enumerate(tasks):
        run_summary(config, overrides)
        if i == 0:
            first = time.perf_counter() - t0
    return time.perf_counter() - t0, first


def _serial(tasks: list[tuple[str, str, dict[str, Any]]]) -> tuple[float, float]:
    """The points one after another in a fresh process (its imports and caches cold, like a
    fresh worker's), timed from before the imports."""
    code = ("import json, sys; sys.path.insert(0, sys.argv[1]); import bench_sweep; "
            "print(json.dumps(bench_sweep._serial_here(json.loads(sys.argv[2]))))")
    proc = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent),
                           json.dumps(tasks)], capture_output=True, text=True, check=True)
    total, first = json.loads(proc.stdout.strip().splitlines()[-1])
    return float(total), float(first)


def _cluster(tasks: list[tuple[str, str, dict[str, Any]]], workers: int) -> tuple[float, float]:
    from wdrmpc.sweep import connect, run_points

    out = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    try:
        t0 = time.perf_counter()
        with connect(None, None, workers) as client:  # the local cluster `wdrmpc sweep` starts
            start = time.perf_counter() - t0
            report = run_points(tasks, out, client=client)
            total = time.perf_counter() - t0
        if report.errors or len(report.computed) != len(tasks):
            raise RuntimeError(f"cluster run incomplete: {report.errors}")
        return total, start
    finally:
        shutil.rmtree(out, ignore_errors=True)


def main() -> None:
    """Measure and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="paper-38bus", help="built-in config of the points")
    parser.add_argument("--points", type=int, default=16)
    parser.add_argument("--periods", type=int, default=None,
                        help="closed-loop periods per point (default: the config's own)")
    parser.add_argument("--tests", type=int, default=5000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=2,
                        help="alternate serial and cluster runs this often; keep the fastest")
    args = parser.parse_args()
    tasks = _tasks(args.points, args.periods, args.tests, args.case)
    load0 = os.getloadavg()[0]
    serial: list[tuple[float, float]] = []
    cluster: list[tuple[float, float]] = []
    for _ in range(args.repeat):  # alternate, so a burst of load from others hits both
        cluster.append(_cluster(tasks, args.workers))
        serial.append(_serial(tasks))
    serial_s, first_s = min(serial)
    cluster_s, start_s = min(cluster)
    load1 = os.getloadavg()[0]
    print(f"{args.points} points ({args.case}, periods={args.periods}, tests={args.tests}), "
          f"{os.cpu_count()} CPUs, load average {load0:.1f} -> {load1:.1f} (shared machine), "
          f"fastest of {args.repeat}")
    print("all runs (s): serial " + ", ".join(f"{s:.2f}" for s, _ in serial)
          + "; cluster " + ", ".join(f"{c:.2f}" for c, _ in cluster))
    print(f"{'run':<34}{'wall (s)':>10}{'ratio':>8}")
    print(f"{'serial loop, one fresh process':<34}{serial_s:>10.2f}{1.0:>8.2f}")
    print(f"{'  of which first point (set-up)':<34}{first_s:>10.2f}")
    print(f"{f'{args.workers}-worker local cluster, total':<34}{cluster_s:>10.2f}"
          f"{cluster_s / serial_s:>8.2f}")
    print(f"{'  of which cluster start':<34}{start_s:>10.2f}")
    print(f"{'  points only (total - start)':<34}{cluster_s - start_s:>10.2f}"
          f"{(cluster_s - start_s) / serial_s:>8.2f}")
    verdict = "meets" if cluster_s <= 0.6 * serial_s else "misses"
    print(f"target cluster total <= 0.6 x serial: {verdict}")
    write_results("sweep", {"case": args.case, "points": args.points, "periods": args.periods,
                            "tests": args.tests, "workers": args.workers,
                            "serial_runs": serial, "cluster_runs": cluster,
                            "load_average": [load0, load1], "meets_target": verdict == "meets"})


if __name__ == "__main__":
    main()
