"""The price of reliability: joint reliability and cost over training draws.

For each case, history (``N30``: 30 training days of June-August; ``N100``: 100 of
April-September) and seed (one training draw of PV days and disturbance sequences), it
runs the joint target at every beta asked under each guarantee (marginal: split conformal
risk control at calibration share 0.5 and 2/3; cross-validated: the K-fold estimate; the
confident guarantee), the robust box schedule, and the paper's per-row runs (WDR-MPC,
SAA-MPC, Normal MPC at ``epsilon = 0.001``, beta 0.95). It prints, per cell, the mean
out-of-sample joint reliability with its standard error over the draws and whether the
variant's promise is met (marginal: the mean against beta itself, missed when more than
1.645 standard errors below; confident: the share of draws at or above beta against
0.9, missed when its Wilson interval lies below), the worst draw, the draws at or above
beta with their Wilson 95 % interval, the certified draws, the soft-fallback periods, the
mean cost, the premium over the per-row WDR-MPC run and over the box (``n/a`` where the
cell has no such run), the radius chosen, the box draws and the planning time. Runs are
kept in ``--out`` as they finish: a rerun resumes.

    .venv/bin/python benchmarks/bench_reliability.py --seeds 20 --jobs 2
    .venv/bin/python benchmarks/bench_reliability.py --cases paper-38bus --histories N100 \\
        --betas 0.8 0.9 0.95 0.99 --seeds 20          # beta as a knob
    .venv/bin/python benchmarks/bench_reliability.py --cases simbench-mvlv-rural \
        --histories config --only "joint at the config's radius beta 0.95"  # own N, months
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

HISTORIES = {"N30": dict(static_samples=30, pv_months=(6, 7, 8)),
             "N100": dict(static_samples=100, pv_months=(4, 5, 6, 7, 8, 9)),
             # the scenario's own training days and months (the MV/LV built-ins: N = 100
             # of April-August); not in the default list
             "config": {}}
PAPER = dict(target="individual", epsilon=0.001, beta=0.95)


def variants(betas: list[float], confident: bool) -> dict[str, dict]:
    """Every variant by name. ``joint marginal``: split conformal risk control with half
    the training days calibrating (a theorem: mean reliability >= beta over draws);
    ``joint marginal share 0.67``: the same with two thirds of the days calibrating;
    ``joint cross-validated``: the K-fold estimate (no guarantee); ``joint confident``:
    Learn then Test (a theorem: reliability >= beta on at least 0.9 of the draws)."""
    out: dict[str, dict] = {}
    for b in betas:
        out[f"joint marginal beta {b:g}"] = dict(target="joint", epsilon="auto", beta=b,
                                                 guarantee="marginal", calibration_share=0.5)
        out[f"joint marginal share 0.67 beta {b:g}"] = dict(
            target="joint", epsilon="auto", beta=b, guarantee="marginal",
            calibration_share=2 / 3)
        out[f"joint cross-validated beta {b:g}"] = dict(
            target="joint", epsilon="auto", beta=b, guarantee="cross-validated")
    if confident:
        for b in sorted({0.95, *betas}):
            out[f"joint confident beta {b:g} (0.9)"] = dict(
                target="joint", epsilon="auto", beta=b, guarantee="confident", confidence=0.9)
    # the joint target with the knob the scenario's config sets (ieee123: the per-row level
    # at its fixed radius), for configs where the radius is not the knob
    out["joint at the config's radius beta 0.95"] = dict(target="joint", beta=0.95)
    out["robust box"] = dict(target="joint", allocation="robust", beta=0.95)
    out["wdr-mpc per row (paper)"] = dict(method="wdr-mpc", **PAPER)
    out["saa-mpc per row"] = dict(method="saa-mpc", **PAPER)
    out["normal-mpc per row"] = dict(method="normal-mpc", **PAPER)
    # the baselines under the joint target, through the same calibration, at each beta
    for b in sorted({0.95, *betas}):
        out[f"saa-mpc joint beta {b:g}"] = dict(method="saa-mpc", target="joint",
                                               epsilon="auto", beta=b)
        out[f"normal-mpc joint beta {b:g}"] = dict(method="normal-mpc", target="joint",
                                                  epsilon="auto", beta=b)
    return out


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval (95 % at ``z = 1.96``) of a share of ``k`` in ``n``."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _promise(word: str, certified: list) -> str:
    """The verdict, marked where some draws certified nothing: those runs made no promise
    of their own (the box or the best-scoring plan, and the run said so), so the verdict
    tests the procedure over draws, not each run's printed promise."""
    if not certified or all(certified) or word.startswith("n/a"):
        return word
    return f"{word} ({sum(bool(c) for c in certified)}/{len(certified)} promised)"


def verdict(name: str, joint: np.ndarray, beta: float) -> str:
    """Whether the variant's promise is met on these draws. Marginal: the mean over
    draws against beta itself, missed when it lies more than 1.645 standard errors below
    (one-sided 5 %). Confident: the share of draws at or above beta against 0.9, missed
    when the Wilson interval's top is below it. Others promise nothing over draws."""
    n = joint.size
    if "marginal" in name:
        se = float(joint.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
        if n < 2:
            return "n/a (1 draw)"
        return "missed" if joint.mean() < beta - 1.645 * max(se, 1e-12) else "met"
    if "confident" in name:
        hi = wilson(int((joint >= beta - 1e-12).sum()), n)[1]
        return "missed" if hi < 0.9 else "met"
    return "no promise"


def one(case: str, history: str, seed: int, tests: int, opts: dict) -> dict:
    import dataclasses

    import wdrmpc
    from wdrmpc.config import load_config

    warnings.simplefilter("ignore")
    hist = dict(HISTORIES[history])
    cfg = load_config(case)
    if "pv_months" in hist:
        cfg = dataclasses.replace(cfg, data=dataclasses.replace(
            cfg.data, pv_months=hist.pop("pv_months")))
    t0 = time.perf_counter()
    r = wdrmpc.run(cfg, seed=seed, tests=tests, rounds=1, ac_scenarios=0, **hist, **opts)
    s = r.summary
    risk = s.risk
    cal = risk.calibration
    return {"joint": s.reliability.joint, "cost": s.cost.total,
            "certified": getattr(cal, "certified", None),
            "calibration_days": getattr(cal, "calibration_days", None),
            "soft": len(s.periods.soft), "eps": risk.epsilon_used,
            "level": risk.level_used, "box": bool(risk.box),
            "estimate": risk.estimate_joint, "planning_s": risk.planning_s,
            "online_s": s.timing.online_s_per_period, "wall_s": time.perf_counter() - t0}


def _key(case: str, history: str, name: str, seed: int) -> str:
    return f"{case}|{history}|{name}|{seed}"


def _mean(res: list[dict], key: str) -> float:
    vals = [x[key] for x in res if x.get(key) is not None]
    return float(np.mean(vals)) if vals else float("nan")


def table(done: dict, cases: list[str], hists: list[str], names: list[str],
          seeds: int) -> list[str]:
    """One row per (case, history, method) with kept runs. The premium columns read
    ``n/a`` in a cell without the per-row paper run (or the box) to compare against."""
    lines = ["| case | history | method | draws | mean joint (SE) | promise | worst joint | "
             "draws >= beta (Wilson 95 %) | certified | soft periods | mean cost ($) | "
             "premium vs per-row | premium vs box | share of box premium | mean radius (MW) | "
             "mean level | box draws | planning (s) |",
             "|" + "---|" * 18]
    for case in cases:
        for hist in hists:
            def runs(name: str, case: str = case, hist: str = hist) -> list[dict]:
                return [done[k] for s in range(seeds)
                        if (k := _key(case, hist, name, s)) in done]
            base = runs("wdr-mpc per row (paper)")
            box = runs("robust box")
            c_base = _mean(base, "cost")
            c_box = _mean(box, "cost")
            for name in names:
                res = runs(name)
                if not res:
                    continue
                beta = 0.95
                if "beta" in name:
                    beta = float(name.split("beta ")[1].split()[0])
                j = np.array([x["joint"] for x in res])
                se = j.std(ddof=1) / np.sqrt(j.size) if j.size > 1 else float("nan")
                k = int((j >= beta - 1e-12).sum())
                lo, hi = wilson(k, j.size)
                cert = [x.get("certified") for x in res if x.get("certified") is not None
                        and "cross-validated" not in name]
                c = _mean(res, "cost")
                prem = f"{100 * (c / c_base - 1):+.2f} %" if base else "n/a"
                prem_box = f"{100 * (c / c_box - 1):+.2f} %" if box else "n/a"
                share = (f"{(c - c_base) / (c_box - c_base):.2f}"
                         if base and box and c_box > c_base else "n/a")
                lines.append(
                    f"| {case} | {hist} | {name} | {len(res)} | {j.mean():.3f} ({se:.3f}) | "
                    f"{_promise(verdict(name, j, beta), cert)} | {j.min():.3f} | "
                    f"{k}/{j.size} ({lo:.2f}-{hi:.2f}) | "
                    f"{f'{sum(cert)}/{len(cert)}' if cert else 'n/a'} | "
                    f"{sum(x.get('soft', 0) for x in res)} | {c:.1f} | {prem} | "
                    f"{prem_box} | {share} | {_mean(res, 'eps'):.4f} | "
                    f"{_mean(res, 'level'):.4f} | {sum(x['box'] for x in res)}/{len(res)} | "
                    f"{np.nan_to_num(_mean(res, 'planning_s')):.1f} |")
    return lines


def plot(done: dict, cases: list[str], hists: list[str], path: Path) -> None:
    """Cost against out-of-sample joint reliability: every variant's mean over the draws,
    the joint target's points joined over beta, one panel per case and history."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(cases), len(hists), figsize=(5.2 * len(hists),
                             4.2 * len(cases)), squeeze=False)
    for i, case in enumerate(cases):
        for k, hist in enumerate(hists):
            ax = axes[i][k]
            groups: dict[str, list[dict]] = {}
            for key, x in done.items():
                c, h, name, _ = key.split("|")
                if c == case and h == hist:
                    groups.setdefault(name, []).append(x)
            full = max((len(v) for v in groups.values()), default=0)
            groups = {n: v for n, v in groups.items() if len(v) == full}  # complete cells
            joint = sorted((float(n.split("beta ")[1]), v) for n, v in groups.items()
                           if n.startswith("joint marginal beta"))
            if joint:
                xs = [np.mean([r["joint"] for r in v]) for _, v in joint]
                ys = [np.mean([r["cost"] for r in v]) for _, v in joint]
                ax.plot(xs, ys, "o-", color="C0", label="joint target, marginal (beta)")
                for (b, _), xx, yy in zip(joint, xs, ys, strict=True):
                    ax.annotate(f"{b:g}", (xx, yy), fontsize=7, color="C0",
                                xytext=(-14, 4), textcoords="offset points")
            marks = {"joint confident beta 0.95 (0.9)": ("s", "C1"),
                     "robust box": ("^", "k"), "wdr-mpc per row (paper)": ("D", "C2"),
                     "saa-mpc per row": ("v", "C3"), "normal-mpc per row": ("x", "C4"),
                     "saa-mpc joint beta 0.95": ("1", "C3"),
                     "normal-mpc joint beta 0.95": ("+", "C4")}
            left = 0.5  # points further left are drawn at the edge with their value
            for name, (m, col) in marks.items():
                if name in groups:
                    v = groups[name]
                    xj = float(np.mean([r["joint"] for r in v]))
                    yc = float(np.mean([r["cost"] for r in v]))
                    ax.plot(max(xj, left), yc, m, color=col,
                            label=name if xj >= left else f"{name} (at {xj:.3f}, off scale)")
            ax.set_xlim(left - 0.01, 1.01)
            ax.set_xlabel("out-of-sample joint reliability (mean over draws)")
            ax.set_ylabel("applied cost over the run ($, mean)")
            ax.set_title(f"{case}, {hist} ({full} draws)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="+", default=["paper-38bus", "paper-94bus"])
    ap.add_argument("--histories", nargs="+", default=["N30", "N100"], choices=list(HISTORIES))
    ap.add_argument("--betas", nargs="+", type=float, default=[0.9, 0.95])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--tests", type=int, default=2000)
    ap.add_argument("--periods", type=int, default=None,
                    help="receding-horizon periods (default: the case's; fewer for a quick look)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--no-confident", action="store_true")
    ap.add_argument("--only", nargs="*", default=None, help="run only these method names")
    ap.add_argument("--out", type=Path, default=Path("results/bench/reliability.json"))
    ap.add_argument("--plot", type=Path, default=None, help="write the frontier figure here")
    ap.add_argument("--table-only", action="store_true", help="print the kept runs' table")
    args = ap.parse_args()
    names = variants(args.betas, not args.no_confident)
    if args.only:
        names = {k: v for k, v in names.items() if k in args.only}
    done: dict = json.loads(args.out.read_text()) if args.out.exists() else {}
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    todo = [(c, h, n, s) for c in args.cases for h in args.histories for n in names
            for s in seeds if _key(c, h, n, s) not in done and not args.table_only]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    print(f"{len(todo)} runs to do, {len(done)} kept in {args.out}", flush=True)
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        extra = {} if args.periods is None else {"periods": args.periods}
        futs = {pool.submit(one, c, h, s, args.tests, {**names[n], **extra}): (c, h, n, s)
                for c, h, n, s in todo}
        for i, fut in enumerate(futs):
            c, h, n, s = futs[fut]
            try:
                done[_key(c, h, n, s)] = fut.result()
            except Exception as exc:  # a failed run is reported and skipped, not fatal
                print(f"FAILED {c} {h} {n} seed {s}: {type(exc).__name__}: {exc}", flush=True)
                continue
            args.out.write_text(json.dumps(done, indent=1))
            x = done[_key(c, h, n, s)]
            print(f"[{i + 1}/{len(todo)}] {c} {h} {n} seed {s}: joint {x['joint']:.3f} "
                  f"cost {x['cost']:.1f} eps {x['eps']} wall {x['wall_s']:.1f} s", flush=True)
    print()
    print("\n".join(table(done, args.cases, args.histories, list(names),
                          args.first_seed + args.seeds)))
    if args.plot is not None:
        plot(done, args.cases, args.histories, args.plot)
        print(f"figure: {args.plot}")


if __name__ == "__main__":
    main()
