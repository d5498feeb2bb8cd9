"""Stage-2 time per period, and the plain cvxpy formulation for comparison.

Run ``python benchmarks/bench_stage2.py [--quick]`` (part of ``make bench``): the table of
median warm-period times (build update, solve, total) of the projected, Lipschitz and
exact per-sample forms on the named cases ``paper-38bus`` and ``paper-94bus``, and of the
projected form on the three-phase ``ieee13`` and ``ieee123`` (per-row target at the
paper's radius, :data:`_harness.PER_ROW`); the projected rows again with HiGHS's dual
steepest-edge pricing and with the other matrix scaling (single-phase: max-value scaling;
three-phase: HiGHS's own choice, see :data:`wdrmpc.mpc.HIGHS_OPTIONS_PHASE`), and the
plain cvxpy formulation beside the Lipschitz row at one sample count. Writes
``results/bench/stage2.{json,md}``; exits 1 when the objectives differ by more than
:data:`CVXPY_REL_TOL`. Paper Table II (MATLAB+CVX+MOSEK, 4-core laptop), seconds: exact
733 / 5144 / 13842 / >50000 and accelerated 136 / 463 / 897 / 2661 for N = 10 / 30 / 50 / 100.

The plain formulation is ``tests/stage2_reference.py`` (:func:`reference_stage2`): the
stage-2 problem written the plain way from the scenario, the network and the data
(FORMULATION sections 1-6), one CVaR row per sample, rebuilt every period. The test
suite checks it against :class:`wdrmpc.mpc.Stage2Model` at a small size; here it is
timed, and its objective must equal the model's.

PV history: the default months (June-August, 92 days, split into training and test days)
hold fewer than 60 training days, so points with ``N >= 60`` samples use the whole TMY
year (``pv_months = 1..12``): their samples come from a different set of days, and the
row says so (``PV history``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from wdrmpc.data import from_config
from wdrmpc.mpc import (
    PeriodStatus,
    Stage2Model,
    Stage2Spec,
    build_dr,
    build_spec,
    feedback_margins,
    run_stage1,
)
from wdrmpc.network import load_network

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from _harness import WHOLE_YEAR_FROM_N, pv_history, scenario, write_results  # noqa: E402

from stage2_reference import reference_stage2  # noqa: E402

__all__ = [
    "CVXPY_REL_TOL", "WHOLE_YEAR_FROM_N", "Point", "cvxpy_difference", "pieces", "pv_history",
    "time_cvxpy", "time_model",
]

#: Largest relative objective difference between the model and the plain cvxpy problem
#: (the tolerance of ``tests/test_stage2_reference.py``: HiGHS's feasibility tolerance
#: 1e-7 on both, times ten).
CVXPY_REL_TOL = 1e-6
PAPER = {10: (733, 136), 30: (5144, 463), 50: (13842, 897), 100: (">50000", 2661)}


class Point(NamedTuple):
    """Everything one benchmark point needs."""

    cfg: Any
    spec: Stage2Spec
    dr: Any
    data: Any
    precompute_s: float
    network: Any
    sets: Any
    stage1: Any


def pieces(case: str, formulation: str, horizon: int, samples: int, periods: int) -> Point:
    """Config, stage-2 spec, DR unit, data, network and tube sets for one benchmark point."""
    cfg = scenario(case, formulation=formulation, horizon=horizon, static_samples=samples,
                   periods=periods)
    net = load_network(cfg.case)
    data = from_config(cfg, np.random.default_rng(cfg.seed))
    stage1 = run_stage1(cfg, data)
    spec = feedback_margins(build_spec(cfg, net, data, stage1.sets), stage1)  # as the loop
    t = time.perf_counter()
    dr = build_dr(cfg, spec, data)
    return Point(cfg, spec, dr, data, time.perf_counter() - t, net, stage1.sets, stage1)


def time_model(cfg: Any, spec: Stage2Spec, dr: Any, *, time_limit_s: float = 600.0,
               highs_options: dict | None = None) -> dict:
    """Closed-loop periods of one persistent model: median update/solve/total (s)."""
    model = Stage2Model(spec, dr, time_limit_s=time_limit_s, highs_options=highs_options)
    soc = np.array([s.soc_init_mwh for s in cfg.stations])
    res = []
    for t0 in range(cfg.time.periods):
        r = model.solve(t0, soc)
        if r.status is not PeriodStatus.OPTIMAL:  # a soft fallback solves another problem
            raise RuntimeError(f"{cfg.name} period {t0}: status {r.status.value}, not optimal "
                               f"({'; '.join(r.violations[:3])})")
        res.append(r)
        soc = r.applied["soc_next"]
    warm = res[1:] if len(res) > 1 else res  # the first period is a cold solve
    return {
        "update_s": float(np.median([r.update_s for r in warm])),
        "solve_s": float(np.median([r.solve_s for r in warm])),
        "total_s": float(np.median([r.online_s for r in warm])),
        "first_s": res[0].online_s,
        "iterations": [r.iterations for r in res],
        "objective": [r.objective for r in res],
        "soc": [r.applied["soc_next"] for r in res],
        "rows": model.lp.n_row, "cols": model.lp.n_col, "nnz": model.lp.nnz,
    }


def cvxpy_difference(case: str, tc: int, n: int, model: list[float],
                     cvxpy: list[float]) -> tuple[float, str | None]:
    """Largest relative objective difference over the periods, and a failure line if it
    exceeds :data:`CVXPY_REL_TOL` (or is not a number)."""
    rel = max(abs(a - b) / abs(b) for a, b in zip(model, cvxpy, strict=True))
    if rel <= CVXPY_REL_TOL:
        return rel, None
    return rel, (f"{case} Tc={tc} N={n}: the model's objective differs from the plain cvxpy "
                 f"problem's by {rel:.3g} relative (tolerance {CVXPY_REL_TOL:g})")


def time_cvxpy(point: Point, socs: list[np.ndarray]) -> dict:
    """Rebuild and solve each period in cvxpy from the given start SoCs; median seconds."""
    times, objs = [], []
    for t0, soc in enumerate(socs):
        t = time.perf_counter()
        ref = reference_stage2(point.cfg, point.network, point.data, point.sets, t0, soc,
                               feedback=point.stage1)
        objs.append(ref.objective)
        times.append(time.perf_counter() - t)
    return {"total_s": float(np.median(times)), "objective": objs}


def grid(quick: bool) -> tuple[list[tuple[str, int, str, int]], list[int]]:
    """The benchmark points ``(case, Tc, formulation, N)`` and the N of the cvxpy check."""
    if quick:
        points = [("paper-38bus", 16, "projected", n) for n in (10, 30, 100)]
        points += [("paper-38bus", 16, "lipschitz", 10), ("paper-94bus", 8, "projected", 30),
                   ("ieee13", 12, "projected", 30)]
        return points, [10]
    # per-sample forms grow with N (the paper's formulation): they stop at N = 100
    # N = 1000 is out of reach: one TMY year holds 365 PV days (train + test)
    points = [("paper-38bus", 16, "projected", n) for n in (10, 30, 50, 100, 300)]
    points += [("paper-38bus", 16, f, n) for f in ("lipschitz", "exact")
               for n in (10, 30, 50, 100)]
    points += [("paper-94bus", 8, f, n) for f in ("projected", "lipschitz") for n in (30, 100)]
    points += [(c, 12, "projected", 30) for c in ("ieee13", "ieee123")]
    return points, [100]


def measure(case: str, tc: int, form: str, n: int, cvx_n: list[int],
            failures: list[str]) -> dict[str, Any]:
    """One row of the table; a cvxpy disagreement is appended to ``failures``."""
    # per-sample rows: 2 periods (one cold, one warm re-solve) keep the run in hours
    point = pieces(case, form, tc, n, 3 if form == "projected" else 2)
    cfg, spec, dr = point.cfg, point.spec, point.dr
    r = time_model(cfg, spec, dr)
    row = {"case": case, "Tc": tc, "form": form, "N": n, "pv_history": pv_history(cfg),
           "precompute_s": point.precompute_s,
           **{k: r[k] for k in ("update_s", "solve_s", "total_s", "rows", "cols")}}
    if form == "projected":
        # the same periods with HiGHS's dual steepest-edge pricing instead of the default
        # Devex (wdrmpc.mpc._model.HIGHS_OPTIONS), same run
        d = time_model(cfg, spec, dr, highs_options={"simplex_dual_edge_weight_strategy": 2})
        row["steepest_edge_total_s"] = d["total_s"]
        # the other matrix scaling: max-value (4) where HiGHS chooses (1), and back
        other = 1 if spec.phases is not None else 4
        o = time_model(cfg, spec, dr, highs_options={"simplex_scale_strategy": other})
        row.update(other_scaling=other, other_scaling_total_s=o["total_s"],
                   iterations=int(np.median(r["iterations"][1:] or r["iterations"])),
                   other_scaling_iterations=int(np.median(o["iterations"][1:]
                                                          or o["iterations"])))
    if form == "lipschitz" and n in cvx_n:
        soc0 = np.array([s.soc_init_mwh for s in cfg.stations])
        c = time_cvxpy(point, [soc0, *r["soc"][:-1]])
        rel, failure = cvxpy_difference(case, tc, n, r["objective"], c["objective"])
        row.update(cvxpy_s=c["total_s"], cvxpy_rel_obj_diff=rel, cvxpy_rel_tol=CVXPY_REL_TOL)
        if failure is not None:
            failures.append(failure)
    return row


def table(rows: list[dict[str, Any]]) -> list[str]:
    """The markdown table of the rows, with the PV-history note."""
    lines = ["| case | Tc | form | N | PV history | LP rows | update ms | solve ms | total ms | "
             "steepest-edge total ms | other scaling: total ms (iterations / default's) | "
             "cvxpy s | cvxpy rel. obj. diff |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        dse = r.get("steepest_edge_total_s")
        osc = r.get("other_scaling_total_s")
        other = ("" if osc is None else f"{osc * 1e3:.1f} (strategy {r['other_scaling']}: "
                 f"{r['other_scaling_iterations']} / {r['iterations']})")
        diff = r.get("cvxpy_rel_obj_diff")
        cvx = r.get("cvxpy_s")
        lines.append(f"| {r['case']} | {r['Tc']} | {r['form']} | {r['N']} | {r['pv_history']} | "
                     f"{r['rows']:,} | {r['update_s'] * 1e3:.1f} | {r['solve_s'] * 1e3:.1f} | "
                     f"{r['total_s'] * 1e3:.1f} | {'' if dse is None else f'{dse * 1e3:.1f}'} | "
                     f"{other} | {'' if cvx is None else f'{cvx:.3g}'} | "
                     f"{'' if diff is None else f'{diff:.2g}'} |")
    lines.append("\nOther scaling: the same periods with HiGHS's matrix scaling switched, "
                 "same run (single-phase rows: max-value scaling, strategy 4, instead of "
                 "HiGHS's choice; three-phase rows: HiGHS's choice, strategy 1, instead of "
                 "the max-value scaling wdrmpc.mpc.HIGHS_OPTIONS_PHASE sets); iterations "
                 "are the median over the warm periods.")
    lines.append(f"\nPV history: the default months for N < {WHOLE_YEAR_FROM_N}; the whole TMY "
                 "year from there on (the default months hold too few training days), so the "
                 "rows before and after use different days.")
    return lines


def main() -> None:
    """Time every point, print and write the table; exit 1 on a cvxpy disagreement."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small subset (minutes)")
    ap.add_argument("--out", default=None, help="results folder (default results/bench)")
    args = ap.parse_args()
    points, cvx_n = grid(args.quick)
    rows: list[dict[str, Any]] = []
    failures: list[str] = []
    for point in points:
        rows.append(measure(*point, cvx_n, failures))
        print(json.dumps(rows[-1]), flush=True)
    lines = table(rows)
    write_results("stage2", {"stage2": rows, "paper_table2": PAPER}, lines, args.out)
    print("\n".join(lines), flush=True)
    if failures:
        print("\nFAILED:\n" + "\n".join(f"* {f}" for f in failures), file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
