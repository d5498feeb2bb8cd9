"""Stage 2 against the network size: synthetic feeders and real systems, one process each.

Run ``python benchmarks/bench_scaling.py [--quick] [--sizes P ...] [--timeout S]``.

Points (``--sizes`` takes their names; ``--list`` prints them):

* the synthetic series ``syn38, syn149, syn593, syn2369``: ``k = 1, 4, 16, 64`` copies of
  ``case38si``'s feeder on one root with the ``paper-38bus`` built-in's DGs, PV units and
  stations copied per copy (at most 20 stations), ``benchmarks/synthetic_feeder.py``;
  any ``synN`` with ``N = 1 + 37 k`` works. ``Tc = 12, N = 30`` as in issue #15;
* the real systems: ``paper-38bus`` (38 nodes), ``paper-94bus`` (94), ``simbench-mv-rural``
  (95 nodes of a 97-bus grid) at ``Tc = 12, N = 30``, the same grid at ``Tc = 16,
  N = 100`` (``simbench-mv-rural@16``, beside the MV/LV point for the per-node ratio of
  the issue's targets), and the MV/LV built-ins ``simbench-mvlv-rural`` (about 5,500
  nodes) and a ``1-MVLV-urban`` one (about 10,500) at ``Tc = 16, N = 100`` when the
  checkout has them (a missing built-in is skipped with a printed note).

Every point uses the projected formulation and the per-row target with the paper's fixed
radius (``risk.target = individual, epsilon = 0.001``), so that the radius calibration
and the risk allocation of the joint target are not mixed into the per-period time;
``--joint`` times the built-in's own target (the joint planner: calibration and
allocation, as ``wdrmpc run``) separately, in a process of its own, on the points up to
``--joint-max-nodes``.

Each point runs in a fresh subprocess (``--timeout`` seconds at most), so its peak
resident memory (``ru_maxrss``, the kernel's high-water mark) is its own. Measured: the
network, data and stage-1 times, the spec (``build_spec`` + ``feedback_margins``), the
offline precomputation of the DR unit (``build_dr``), the LP build (``Stage2Model``),
the first period and the mean / median / max over the other periods of build update +
solve, LP rows, columns and nonzeros, and the peak RSS after each phase. Then, in another
subprocess capped at ``--cvxpy-timeout`` seconds, the plain cvxpy formulation of
``tests/stage2_reference.py`` for the first period (per-sample Lipschitz form: the
projected optimum lies between it and the same with tightened voltage limits, so the
relative gap is reported, not checked).

Writes ``results/bench/scaling.{json,md}`` and the log-log plot ``docs/scaling.png``
(``--plot``) of per-period time and peak memory against nodes, with the least-squares
exponent of per-period time over the synthetic series in the legend. ``--profile P``
writes a cProfile of the warm periods of point ``P`` to
``results/bench/profile-P.txt``. Exit status 1 when a point raised (timeouts and
missing built-ins are reported in the table, not failures).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _harness import (  # noqa: E402
    PER_ROW,
    REPO,
    RESULTS,
    WHOLE_YEAR_FROM_N,
    commit,
    current_rss_mb,
    emit,
    meta,
    peak_rss_mb,
    reset_peak_rss,
    run_child,
    write_results,
)

sys.path.insert(0, str(REPO / "tests"))

#: Fixed radius of the per-row target (the paper's, as ``bench_stage2.py``).
EPSILON = float(PER_ROW["epsilon"])
SYNTHETIC_BASE = "paper-38bus"
SYNTHETIC_COPIES = (1, 4, 16, 64)
#: MV/LV built-ins looked for in the checkout: the first name of each tuple that exists,
#: else any built-in whose name holds every word of the last entry.
MVLV = (("simbench-mvlv-rural", ("mvlv", "rural")),
        ("simbench-mvlv-urban", "simbench-mvlv-urban-all", ("mvlv", "urban")))


# ----------------------------------------------------------------------------- points
def _points() -> dict[str, dict[str, Any]]:
    """Every known point: name -> description (what to build, Tc, N)."""
    pts: dict[str, dict[str, Any]] = {}
    for k in SYNTHETIC_COPIES:
        n = 1 + 37 * k
        pts[f"syn{n}"] = {"kind": "synthetic", "copies": k, "tc": 12, "n": 30,
                          "series": "synthetic"}
    for name in ("paper-38bus", "paper-94bus", "simbench-mv-rural"):
        pts[name] = {"kind": "builtin", "config": name, "tc": 12, "n": 30, "series": "real"}
    pts["simbench-mv-urban"] = {"kind": "simbench", "code": "1-MV-urban--0-sw", "tc": 12,
                                "n": 30, "series": "real"}
    pts["simbench-mv-rural@16"] = {"kind": "builtin", "config": "simbench-mv-rural", "tc": 16,
                                   "n": 100, "series": "real"}
    for names in MVLV:
        pts[str(names[0])] = {"kind": "builtin", "config": names[0],
                              "alternatives": list(names[:-1]), "words": list(names[-1]),
                              "tc": 16, "n": 100, "series": "real"}
    return pts


def _point(name: str) -> dict[str, Any]:
    pts = _points()
    if name in pts:
        return {"name": name, **pts[name]}
    m = re.fullmatch(r"syn(\d+)", name)
    if m and (int(m.group(1)) - 1) % 37 == 0 and int(m.group(1)) > 1:
        return {"name": name, "kind": "synthetic", "copies": (int(m.group(1)) - 1) // 37,
                "tc": 12, "n": 30, "series": "synthetic"}
    raise SystemExit(f"unknown point {name!r}: one of {', '.join(pts)} or synN with "
                     "N = 1 + 37 k")


def _builtin_name(point: dict[str, Any]) -> str | None:
    from wdrmpc.config import BUILTIN_CONFIGS

    for name in point.get("alternatives", [point["config"]]):
        if name in BUILTIN_CONFIGS:
            return str(name)
    words = point.get("words")
    if words:
        for name in BUILTIN_CONFIGS:
            if all(w in name for w in words):
                return str(name)
    return None


def _base_config(point: dict[str, Any], workdir: Path) -> tuple[Any, dict[str, Any]]:
    """The point's scenario as its source defines it (before the benchmark's overrides)."""
    from wdrmpc.config import load_config
    from wdrmpc.network import load_network

    info: dict[str, Any] = {}
    if point["kind"] == "synthetic":
        from synthetic_feeder import replicate, write_feeder

        base = load_config(SYNTHETIC_BASE)
        feeder = replicate(base, load_network(base.case), int(point["copies"]))
        toml, _ = write_feeder(feeder, workdir)
        info.update(copies=feeder.copies, scaled=list(feeder.scaled), toml=str(toml))
        return load_config(toml), info
    if point["kind"] == "simbench":
        from synthetic_feeder import simbench_mv_config

        info["generated_from"] = "simbench-mv-rural"
        return simbench_mv_config(point["code"]), info
    name = _builtin_name(point)
    if name is None:
        raise LookupError(f"no built-in {' / '.join(point.get('alternatives', []))}")
    info["builtin"] = name
    return load_config(name), info


# ------------------------------------------------------------------------ child: build
def _scenario(point: dict[str, Any], workdir: Path) -> tuple[Any, Any, dict[str, Any]]:
    """The point's config (overrides applied) and network, and what was done to them."""
    from wdrmpc.config import with_overrides
    from wdrmpc.network import load_network

    t = time.perf_counter()
    cfg, info = _base_config(point, workdir)
    try:  # data.pv_units = "simbench": the PV units listed (as a run does)
        from wdrmpc.data import expand_pv_units
    except ImportError:
        pass
    else:
        cfg = expand_pv_units(cfg)
    info["builtin_target"] = {"target": cfg.risk.target, "epsilon": cfg.risk.epsilon}
    cfg = with_overrides(cfg, formulation="projected", horizon=int(point["tc"]),
                         static_samples=int(point["n"]), target="individual", epsilon=EPSILON)
    if cfg.data.profile_source == "builtin" and int(point["n"]) >= WHOLE_YEAR_FROM_N:
        cfg = dataclasses.replace(cfg, data=dataclasses.replace(
            cfg.data, pv_months=tuple(range(1, 13))))
    network = load_network(cfg.case)
    cfg.validate_against(network.bus_ids, int(network.bus_ids[0]))
    info["network_s"] = time.perf_counter() - t
    return cfg, network, info


_PEAK = [0.0]


def _rss_mb() -> float:
    """The process's peak resident memory so far, MiB: the kernel's high-water mark, and
    the largest value read before a :func:`_harness.reset_peak_rss`."""
    _PEAK[0] = max(_PEAK[0], peak_rss_mb())
    return _PEAK[0]


def lp_size(model: Any) -> dict[str, int | None]:
    """Rows, columns and nonzeros of a stage-2 model's LP (template or HiGHS)."""
    lp = getattr(model, "lp", None)
    if lp is not None and hasattr(lp, "n_row"):
        return {"rows": int(lp.n_row), "cols": int(lp.n_col),
                "nnz": int(lp.nnz) if hasattr(lp, "nnz") else None}
    h = model.highs
    return {"rows": int(h.getNumRow()), "cols": int(h.getNumCol()),
            "nnz": int(h.getNumNz()) if hasattr(h, "getNumNz") else None}


def _prepare(cfg: Any, network: Any) -> tuple[dict[str, Any], dict[str, float], dict[str, float]]:
    """Data, stage 1, spec and DR unit of the point, with their times and peak RSS."""
    from wdrmpc.data import from_config
    from wdrmpc.mpc import build_dr, build_spec, feedback_margins, run_stage1

    try:  # the voltage rows that can bind (issue 15); absent before it
        from wdrmpc.mpc import select_voltage_rows
    except ImportError:
        select_voltage_rows = None

    times: dict[str, float] = {}
    rss: dict[str, float] = {}
    t = time.perf_counter()
    data = from_config(cfg, np.random.default_rng(cfg.seed))
    times["data_s"] = time.perf_counter() - t
    t = time.perf_counter()
    stage1 = run_stage1(cfg, data)
    times["stage1_s"] = time.perf_counter() - t
    rss["after_data_stage1"] = _rss_mb()
    t = time.perf_counter()
    spec = feedback_margins(build_spec(cfg, network, data, stage1.sets), stage1)
    times["spec_s"] = time.perf_counter() - t
    rss["after_spec"] = _rss_mb()
    rss["current_after_spec"] = current_rss_mb()
    rss["hwm_reset"] = float(reset_peak_rss())  # stage 2's own peak from here on
    t = time.perf_counter()
    if select_voltage_rows is not None:
        spec = select_voltage_rows(cfg, spec, data)
    times["screen_s"] = time.perf_counter() - t
    dr = build_dr(cfg, spec, data)
    times["precompute_s"] = time.perf_counter() - t
    rss["after_precompute"] = _rss_mb()
    return {"data": data, "stage1": stage1, "spec": spec, "dr": dr}, times, rss


def _child_lp(point: dict[str, Any], workdir: Path, profile: Path | None) -> dict[str, Any]:
    from wdrmpc.mpc import PeriodStatus, Stage2Model

    out: dict[str, Any] = {"rss_mb": {"start": _rss_mb()}}
    cfg, network, info = _scenario(point, workdir)
    out.update(info)
    out.update(nodes=int(network.n_nodes), dgs=len(cfg.generators), pv=len(cfg.pv),
               stations=len(cfg.stations), tc=cfg.time.horizon, n=cfg.risk.static_samples,
               periods=cfg.time.periods)
    out["rss_mb"]["after_network"] = _rss_mb()
    parts, times, rss = _prepare(cfg, network)
    out.update(times)
    out["rss_mb"].update(rss)
    t = time.perf_counter()
    model = Stage2Model(parts["spec"], parts["dr"], time_limit_s=cfg.solver.time_limit_s)
    out["build_s"] = time.perf_counter() - t
    out["model_build_s"] = float(getattr(model, "build_s", out["build_s"]))
    out["rss_mb"]["after_build"] = _rss_mb()
    out.update(lp_size(model))
    out["voltage_rows"] = int(np.asarray(getattr(parts["spec"], "row_nodes", np.arange(
        network.n_nodes - 1))).size)
    soc = np.array([s.soc_init_mwh for s in cfg.stations])
    res = []
    prof = None
    for t0 in range(cfg.time.periods):
        if t0 == 1 and profile is not None:
            import cProfile

            prof = cProfile.Profile()
            prof.enable()
        t = time.perf_counter()
        r = model.solve(t0, soc)
        wall = time.perf_counter() - t
        res.append((r, wall))
        soc = r.applied["soc_next"]
        if t0 == 0:
            out["rss_mb"]["after_first_period"] = _rss_mb()
    if prof is not None and profile is not None:
        prof.disable()
        _write_profile(prof, profile, f"{point['name']}: periods 1..{cfg.time.periods - 1}")
    out["rss_mb"]["after_periods"] = _rss_mb()
    online = np.array([r.online_s for r, _ in res])
    warm = online[1:] if online.size > 1 else online
    out.update(
        first_s=float(online[0]), first_wall_s=float(res[0][1]),
        per_period_mean_s=float(warm.mean()), per_period_median_s=float(np.median(warm)),
        per_period_max_s=float(warm.max()),
        update_mean_s=float(np.mean([r.update_s for r, _ in res[1:] or res])),
        solve_mean_s=float(np.mean([r.solve_s for r, _ in res[1:] or res])),
        wall_mean_s=float(np.mean([w for _, w in res[1:] or res])),
        iterations=[int(r.iterations) for r, _ in res],
        objective=[float(r.objective) for r, _ in res],
        soft_periods=[int(r.t0) for r, _ in res if r.status is not PeriodStatus.OPTIMAL],
        peak_rss_mb=_rss_mb())
    # the peak of the precomputation, the LP and its solves above what the process held
    # when they started (data, stage 1, spec, imports), with the peak mark reset there
    if out["rss_mb"]["hwm_reset"]:
        out["stage2_rss_mb"] = peak_rss_mb() - out["rss_mb"]["current_after_spec"]
    return out


def _write_profile(prof: Any, path: Path, title: str) -> None:
    import io
    import pstats

    buf = io.StringIO()
    buf.write(f"# cProfile of {title}\n\n## cumulative\n")
    pstats.Stats(prof, stream=buf).sort_stats("cumulative").print_stats(40)
    buf.write("\n## self time\n")
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(30)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(buf.getvalue())


def _child_cvxpy(point: dict[str, Any], workdir: Path) -> dict[str, Any]:
    from stage2_reference import reference_stage2

    cfg, network, _ = _scenario(point, workdir)
    parts, _, _ = _prepare(cfg, network)
    soc0 = np.array([s.soc_init_mwh for s in cfg.stations])
    t = time.perf_counter()
    ref = reference_stage2(cfg, network, parts["data"], parts["stage1"].sets, 0, soc0,
                           feedback=parts["stage1"])
    return {"cvxpy_s": time.perf_counter() - t, "cvxpy_objective": ref.objective,
            "cvxpy_peak_rss_mb": _rss_mb()}


def _child_joint(point: dict[str, Any], workdir: Path) -> dict[str, Any]:
    """The built-in's own risk target (joint, calibrated radius) as ``wdrmpc run`` plans it."""
    import wdrmpc
    from wdrmpc.config import with_overrides

    cfg, _, info = _scenario(point, workdir)
    target = info["builtin_target"]
    if target["target"] != "joint":
        return {"joint_note": f"built-in target {target['target']}"}
    base, _ = _base_config(point, workdir)
    joint = with_overrides(base, formulation="projected", horizon=cfg.time.horizon,
                           static_samples=cfg.risk.static_samples)
    joint = dataclasses.replace(joint, data=cfg.data)  # the same PV history as the LP point
    t = time.perf_counter()
    res = wdrmpc.run(joint, tests=100, ac_scenarios=0)  # the evaluation kept small
    risk = res.summary.risk
    return {"joint_s": time.perf_counter() - t, "joint_planning_s": risk.planning_s,
            "joint_epsilon": risk.epsilon_used,
            "joint_per_period_median_s": float(np.median(res.loop.online_s[1:])),
            "joint_peak_rss_mb": _rss_mb()}


def _child(args: argparse.Namespace) -> None:
    point = json.loads(args.child)
    with tempfile.TemporaryDirectory(prefix="wdrmpc_scaling_") as tmp:
        work = Path(args.workdir) / point["name"] if args.workdir else Path(tmp)
        if args.mode == "lp":
            out = _child_lp(point, work, Path(args.profile_out) if args.profile_out else None)
        elif args.mode == "cvxpy":
            out = _child_cvxpy(point, work)
        else:
            out = _child_joint(point, work)
    emit(out)


# ------------------------------------------------------------------------------ parent
def _run_child(point: dict[str, Any], mode: str, timeout: float, extra: list[str]
               ) -> dict[str, Any]:
    """Run one measurement in a fresh interpreter; its JSON, or an error / timeout note."""
    res = run_child([sys.executable, str(Path(__file__).resolve()), "--child",
                     json.dumps(point), "--mode", mode, *extra], timeout)
    if res["status"] != "ok":
        res["note"] = f"{mode}: {res['note']}"
    return res


def _fit(rows: list[dict[str, Any]], key: str) -> tuple[float, float] | None:
    """Least-squares ``log y = a + b log nodes`` over the synthetic rows: (b, exp a)."""
    pts = [(r["nodes"], r[key]) for r in rows
           if r.get("series") == "synthetic" and r.get(key) and r.get("nodes")]
    if len(pts) < 2:
        return None
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    b, a = np.polyfit(x, y, 1)
    return float(b), float(np.exp(a))


def _fmt(v: Any, scale: float = 1.0, digits: int = 1) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return ""
    if isinstance(v, int):
        return f"{v:,}"
    return f"{v * scale:,.{digits}f}"


def _table(rows: list[dict[str, Any]]) -> list[str]:
    lines = ["| point | nodes | DGs / PV / stations | Tc | N | precompute s | build s | "
             "first period s | per period mean ms | max ms | voltage rows | LP rows | cols | "
             "nonzeros | "
             "peak RSS MiB | stage-2 MiB | cvxpy 1 period s | cvxpy gap | joint planner s | note |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        units = (f"{r['dgs']} / {r['pv']} / {r['stations']}" if "dgs" in r else "")
        gap = r.get("cvxpy_gap")
        cvx = _fmt(r.get("cvxpy_s"), digits=2) or r.get("cvxpy_note", "")
        lines.append(
            f"| {r['name']} | {_fmt(r.get('nodes'))} | {units} | {r.get('tc', '')} | "
            f"{r.get('n', '')} | {_fmt(r.get('precompute_s'), digits=2)} | "
            f"{_fmt(r.get('build_s'), digits=2)} | {_fmt(r.get('first_s'), digits=2)} | "
            f"{_fmt(r.get('per_period_mean_s'), 1e3)} | {_fmt(r.get('per_period_max_s'), 1e3)} "
            f"| {_fmt(r.get('voltage_rows'))} | {_fmt(r.get('rows'))} | {_fmt(r.get('cols'))} | "
            f"{_fmt(r.get('nnz'))} | "
            f"{_fmt(r.get('peak_rss_mb'), digits=0)} | "
            f"{_fmt(r.get('stage2_rss_mb'), digits=0)} | {cvx} | "
            f"{'' if gap is None else f'{gap:.1e}'} | "
            f"{_fmt(r.get('joint_planning_s'), digits=1)} | {r.get('note', '')} |")
    return lines


def _plot(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(11, 4.6))
    done = [r for r in rows if r.get("per_period_mean_s")]
    syn = [r for r in done if r.get("series") == "synthetic"]
    if syn:
        x = [r["nodes"] for r in syn]
        ax_t.loglog(x, [r["per_period_mean_s"] for r in syn], "o-", color="C0",
                    label="synthetic: case38si copies on one root")
        ax_m.loglog(x, [r["peak_rss_mb"] for r in syn], "o-", color="C0",
                    label="synthetic: case38si copies on one root")
    markers = "sD^vP*Xh"
    for i, r in enumerate(r for r in done if r.get("series") != "synthetic"):
        style = {"marker": markers[i % len(markers)], "ls": "none", "color": f"C{i + 1}",
                 "label": f"{r['name']} (Tc = {r['tc']}, N = {r['n']})"}
        ax_t.loglog([r["nodes"]], [r["per_period_mean_s"]], **style)
        ax_m.loglog([r["nodes"]], [r["peak_rss_mb"]], **style)
    fit = _fit(rows, "per_period_mean_s")
    if fit is not None:
        b, c = fit
        xs = np.array([30, max(r["nodes"] for r in done) * 1.2])
        ax_t.loglog(xs, c * xs ** b, "k:", lw=1,
                    label=f"least-squares fit, synthetic series: time ~ n^{b:.2f}")
    ax_t.set_ylabel("stage 2 per period (update + solve, mean), s")
    ax_m.set_ylabel("peak RSS of the point's process, MiB")
    for ax in (ax_t, ax_m):
        ax.set_xlabel("nodes")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="+", help="points to run (default: all; see --list)")
    ap.add_argument("--quick", action="store_true",
                    help="small points only: " + ", ".join(QUICK))
    ap.add_argument("--list", action="store_true", help="print the known points and exit")
    ap.add_argument("--timeout", type=float, default=600.0,
                    help="seconds per point's LP measurement (default 600)")
    ap.add_argument("--cvxpy-timeout", type=float, default=120.0,
                    help="seconds for the plain cvxpy period (default 120; 0 skips it)")
    ap.add_argument("--cvxpy-max-nodes", type=int, default=10**9,
                    help="skip the cvxpy reference above this many nodes")
    ap.add_argument("--joint", action="store_true",
                    help="also time the built-in's joint planner (calibration + allocation)")
    ap.add_argument("--joint-max-nodes", type=int, default=600)
    ap.add_argument("--profile", nargs="*", default=[], metavar="POINT",
                    help="cProfile the warm periods of these points")
    ap.add_argument("--plot", default=str(REPO / "docs" / "scaling.png"),
                    help="the log-log plot ('' for none)")
    ap.add_argument("--out", default=str(RESULTS), help="folder of scaling.{json,md}")
    ap.add_argument("--workdir", help="keep the synthetic feeders' files here")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--mode", default="lp", help=argparse.SUPPRESS)
    ap.add_argument("--profile-out", help=argparse.SUPPRESS)
    return ap


#: The points of ``--quick``.
QUICK = ("syn38", "syn149", "paper-38bus", "paper-94bus", "simbench-mv-rural",
         "simbench-mv-urban")


def _note(row: dict[str, Any], name: str, note: str) -> None:
    row["note"] = note
    print(f"NOTE {name}: {note}", flush=True)


def _measure(p: dict[str, Any], args: argparse.Namespace, out_dir: Path,
             failed: list[str]) -> dict[str, Any]:
    """One point's row: the LP measurement, then the cvxpy period and the joint planner."""
    row: dict[str, Any] = {"name": p["name"], "series": p["series"], "tc": p["tc"],
                           "n": p["n"]}
    if p["kind"] == "builtin" and _builtin_name(p) is None:
        _note(row, p["name"], f"skipped: no built-in {' / '.join(p.get('alternatives', []))} "
              "in this checkout")
        return row
    extra = ["--workdir", args.workdir] if args.workdir else []
    if p["name"] in args.profile:
        extra += ["--profile-out", str(out_dir / f"profile-{p['name']}.txt")]
    res = _run_child(p, "lp", args.timeout, extra)
    if res["status"] != "ok":
        if res["status"] == "error":
            failed.append(p["name"])
            print(res.get("stderr", ""), file=sys.stderr, flush=True)
        _note(row, p["name"], res["note"])
        return row
    row.update({k: v for k, v in res.items() if k != "status"})
    if row["soft_periods"]:
        row["note"] = f"soft periods {row['soft_periods']}"
    if args.cvxpy_timeout > 0 and row["nodes"] <= args.cvxpy_max_nodes:
        _cvxpy(row, p, args.cvxpy_timeout, extra)
    if args.joint and row["nodes"] <= args.joint_max_nodes:
        j = _run_child(p, "joint", args.timeout, extra)
        if j["status"] == "ok":
            row.update({k: v for k, v in j.items() if k.startswith("joint")})
        else:
            row["joint_note"] = j["note"]
            print(f"NOTE {p['name']}: joint {j['note']}", flush=True)
    return row


def _cvxpy(row: dict[str, Any], p: dict[str, Any], timeout: float, extra: list[str]) -> None:
    """The plain cvxpy period of a point, into its row."""
    c = _run_child(p, "cvxpy", timeout, extra)
    if c["status"] == "ok":
        row.update(cvxpy_s=c["cvxpy_s"], cvxpy_objective=c["cvxpy_objective"],
                   cvxpy_peak_rss_mb=c["cvxpy_peak_rss_mb"],
                   cvxpy_gap=(row["objective"][0] - c["cvxpy_objective"])
                   / abs(c["cvxpy_objective"]))
    else:
        row["cvxpy_note"] = ("timeout" if c["status"] == "timeout" else "error")
        row["cvxpy_detail"] = c["note"]
        print(f"NOTE {p['name']}: cvxpy {c['note']}", flush=True)


def _report(rows: list[dict[str, Any]], head: str, out_dir: Path) -> list[str]:
    """Write ``scaling.{json,md}``; the table's lines."""
    fit_t, fit_m = _fit(rows, "per_period_mean_s"), _fit(rows, "peak_rss_mb")
    info = {**meta(), "epsilon": EPSILON, "formulation": "projected",
            "target": "individual", "fit_per_period_exponent": fit_t and fit_t[0],
            "fit_peak_rss_exponent": fit_m and fit_m[0]}
    lines = _table(rows)
    lines.append(f"\ncommit {head}, {info['date']}, {info['cpus']} CPUs; projected "
                 f"formulation, per-row target at epsilon = {EPSILON}; per period = build "
                 "update + solve, mean and max over the periods after the first; peak RSS: "
                 "the point's own process (ru_maxrss); cvxpy: the plain per-sample Lipschitz "
                 "problem of tests/stage2_reference.py for the first period, gap = (LP - "
                 "cvxpy) / |cvxpy|.")
    if fit_t is not None:
        lines.append(f"Least-squares fit over the synthetic series: per period ~ "
                     f"n^{fit_t[0]:.2f}" + ("" if fit_m is None else
                                             f", peak RSS ~ n^{fit_m[0]:.2f}") + ".")
    write_results("scaling", {"meta": info, "points": rows}, lines, out_dir)
    return lines


def main() -> None:
    """Parse the options; run every point (or, with ``--child``, one measurement)."""
    args = _parser().parse_args()
    if args.child:
        _child(args)
        return
    if args.list:
        for name, p in _points().items():
            print(f"{name}: {p}")
        return
    names = args.sizes or (list(QUICK) if args.quick else list(_points()))
    points = [_point(n) for n in names]
    out_dir = Path(args.out)
    failed: list[str] = []
    head = commit()
    print(f"commit {head}; {len(points)} points, {args.timeout:.0f} s each at most",
          flush=True)
    rows = []
    for p in points:
        rows.append(_measure(p, args, out_dir, failed))
        print(json.dumps({k: v for k, v in rows[-1].items()
                          if k not in ("objective", "iterations", "rss_mb")}), flush=True)
    print("\n".join(_report(rows, head, out_dir)), flush=True)
    if any(r.get("per_period_mean_s") for r in rows) and args.plot:
        _plot(rows, Path(args.plot), f"wdrmpc stage 2 (projected) against nodes; commit {head}")
        print(f"plot: {args.plot}", flush=True)
    if failed:
        print(f"FAILED: {', '.join(failed)}", file=sys.stderr, flush=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
