"""A year of operation: the rolling guarantee against its targets (issue #33, docs/backtest.md).

For every (case, window W, beta) of the grid, one ``wdrmpc.backtest`` over the built-in
year (from the first day with a whole window to 31 December) of the plans given (default:
the rolling guarantee, the paper's per-row plan and the box, on the same days). Prints one
row per grid point with the measured value of each target:

* share of violated days over the span, with its Wilson 95 % interval, against
  ``1 - beta + 0.01``;
* the largest share of violated days in any 60 consecutive days after the first 60,
  against ``1 - beta + 0.1``;
* the rolling plan's premium over the per-row plan on the same days, as a share of the
  box's premium (target <= 0.5);
* soft-fallback days (target 0) and the time of each plan's days over the year (targets
  at W = 30: paper-38bus's rolling plan 5 minutes, its marginal plan 15 minutes,
  simbench-mv-rural's rolling plan 30 minutes: ``--cases simbench-mv-rural --plans
  rolling``; ``--fleet`` measures the fleet's speed-up).

Every backtest keeps its days in ``--out`` (default ``results/bench/backtest``): a killed
benchmark, rerun, resumes. ``--workers`` runs grid points in parallel processes (each
point is one process; compare times only at the same ``--workers``).

    python benchmarks/bench_backtest.py [--cases ...] [--windows 30,100] [--betas 0.9,0.95]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

DEFAULT_CASES = ("paper-38bus", "paper-94bus", "paper-38bus-highpv")


def _point(case: str, window: int, beta: float, plans: tuple[str, ...], out: str,
           end: str | None) -> dict[str, Any]:
    """One grid point's backtest (in a worker process): its summary and comparison."""
    from wdrmpc.backtest import BacktestSettings, backtest

    folder = Path(out) / f"{case}-W{window}-b{beta:g}"
    res = backtest(case, BacktestSettings(window=window, plans=plans, end=end), out=folder,
                   beta=beta)
    comp = res.comparison()
    return {"case": case, "window": window, "beta": beta, "summary": res.summary(),
            "comparison": json.loads(comp.to_json(orient="records"))}


def _fmt(x: float, spec: str = ".4f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def _mark(ok: bool | None, judged: bool) -> str:
    """A target's verdict, on the rolling plan's rows only."""
    if not judged or ok is None:
        return "-"
    return "met" if ok else "MISSED"


def table(points: list[dict[str, Any]]) -> str:
    """The benchmark's table, one row per grid point and plan."""
    head = ("case", "W", "beta", "plan", "days", "violated [95 %]", "target", "max 60-day",
            "target", "premium/box", "target", "soft", "year (s)")
    rows = [head]
    for p in points:
        beta = p["beta"]
        for r in p["comparison"]:
            plan = r["label"]
            viol = r["share_violated"]
            rec = p["summary"]["plans"][plan]
            is_rolling = plan == "rolling"
            ok1 = viol <= 1 - beta + 0.01 + 1e-12
            ok2 = (r["max_rolling_60_violated"] <= 1 - beta + 0.1 + 1e-12
                   if not math.isnan(r["max_rolling_60_violated"] or math.nan) else None)
            share = r.get("premium_share_of_box")
            ok3 = None if share is None or math.isnan(share) else share <= 0.5
            rows.append((
                p["case"], str(p["window"]), f"{beta:g}", plan, str(r["days"]),
                f"{_fmt(viol)} [{_fmt(1 - r['ci_high'], '.3f')}, {_fmt(1 - r['ci_low'], '.3f')}]",
                _mark(ok1, is_rolling), _fmt(r["max_rolling_60_violated"]),
                _mark(ok2, is_rolling), _fmt(share, ".3f"), _mark(ok3, is_rolling),
                str(r["soft_days"]),
                f"{rec['time_s']:.0f}"))
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def fleet_speedup(feeders: list[str], days: int, workers: int = 2) -> str:
    """A fleet of ``feeders`` (the rolling plan over ``days`` days from 1 June) on one dask
    worker and on ``workers``, each into a fresh folder: the wall times and their ratio
    (target: 4 feeders at least 1.7x faster on 2 workers)."""
    import datetime as dt
    import tempfile
    import time

    from wdrmpc.backtest import BacktestSettings
    from wdrmpc.sweep import FleetSpec, run_fleet

    end = str(dt.date(2025, 6, 1) + dt.timedelta(days=days - 1))
    times: dict[int, float] = {}
    spec = FleetSpec(feeders=tuple(feeders), settings=BacktestSettings(
        start="2025-06-01", end=end, plans=("rolling",), theta_start=10.0))
    for n in (1, workers, 1, workers):  # alternating, the best of two each
        with tempfile.TemporaryDirectory(prefix="bench_fleet_") as tmp:
            t0 = time.perf_counter()
            run_fleet(spec, Path(tmp), n_workers=n)
            times[n] = min(times.get(n, float("inf")), time.perf_counter() - t0)
    ratio = times[1] / times[workers]
    verdict = "met" if ratio >= 1.7 else "MISSED"
    return (f"fleet of {len(feeders)} feeders x {days} days (rolling): 1 worker "
            f"{times[1]:.1f} s, {workers} workers {times[workers]:.1f} s, speed-up "
            f"{ratio:.2f}x (target >= 1.7x: {verdict})")


#: (case, plan) -> the longest a year at W = 30 may take on 2 cores (s), issue #33
SPEED_TARGETS = {("paper-38bus", "rolling"): 300.0, ("paper-38bus", "marginal"): 900.0,
                 ("simbench-mv-rural", "rolling"): 1800.0}


def speed_lines(points: list[dict[str, Any]]) -> list[str]:
    """The speed targets the grid's points measure (W = 30 only)."""
    out = []
    for p in points:
        if p["window"] != 30:
            continue
        for plan, rec in p["summary"]["plans"].items():
            limit = SPEED_TARGETS.get((p["case"], plan))
            if limit is None:
                continue
            took = float(rec["time_s"])
            out.append(f"speed: {p['case']} {plan}, a year at W = 30, beta {p['beta']:g}: "
                       f"{took:.0f} s of days (target <= {limit:.0f} s: "
                       f"{'met' if took <= limit else 'MISSED'})")
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(DEFAULT_CASES))
    ap.add_argument("--windows", default="30,100")
    ap.add_argument("--betas", default="0.9,0.95")
    ap.add_argument("--plans", default="rolling,per-row,box")
    ap.add_argument("--end", default=None, help="last day (ISO); unset: 31 December")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default="results/bench/backtest")
    ap.add_argument("--json", default=None, help="also write the points as JSON here")
    ap.add_argument("--fleet", default=None,
                    help="comma-separated feeders: measure only the fleet's speed-up")
    ap.add_argument("--fleet-days", type=int, default=20)
    a = ap.parse_args(argv)
    if a.fleet:
        print(fleet_speedup(a.fleet.split(","), a.fleet_days))
        return
    plans = tuple(a.plans.split(","))
    grid = [(c, int(w), float(b)) for c in a.cases.split(",") for w in a.windows.split(",")
            for b in a.betas.split(",")]
    if a.workers > 1:
        with ProcessPoolExecutor(a.workers) as pool:
            futures = [pool.submit(_point, c, w, b, plans, a.out, a.end) for c, w, b in grid]
            points = [f.result() for f in futures]
    else:
        points = [_point(c, w, b, plans, a.out, a.end) for c, w, b in grid]
    print(table(points))
    for line in speed_lines(points):
        print(line)
    if a.json:
        Path(a.json).write_text(json.dumps(points, indent=1, default=str))
    missed = [p for p in points for r in p["comparison"]
              if r["label"] == "rolling" and r["share_violated"] > 1 - p["beta"] + 0.01 + 1e-12]
    if missed:
        print(f"\n{len(missed)} grid point(s) miss the year's target", file=sys.stderr)


if __name__ == "__main__":
    main()
