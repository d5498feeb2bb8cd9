"""``reproduce``: every table and figure of the paper's Sec. V, plus the report."""

from __future__ import annotations

import base64
import html
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd

from wdrmpc._io import prepare_output_dir, write_json_atomic
from wdrmpc.backtest import plot_monthly_reliability
from wdrmpc.experiments import _figures as figs
from wdrmpc.experiments import _tables as tabs
from wdrmpc.experiments._paper import CASES, paper_experiments
from wdrmpc.experiments._runner import run_experiment
from wdrmpc.experiments._spec import Experiment, resolve_config

__all__ = ["exact_coverage", "reproduce"]

TABLE_TITLES = {
    "table1": "Table I: tube radius of dynamic and static uncertainty vs epsilon",
    "table2": "Table II: stage-2 time, exact vs accelerated (Lipschitz) vs projected, Tc = 16",
    "table3": "Table III: reliability and system cost vs beta",
    "table4": "Table IV: offline/online time and reliability vs the number of stations",
    "ac": "AC validation (power-grid-model) of the LinDistFlow voltages",
    "joint": "Joint reliability across training draws: the joint target against the baselines",
    "backtest": "A year of operation (paper-38bus): each day planned on the 30 days before it",
}

FIGURE_TITLES = {
    "fig2": "Fig. 2: applied cost vs the static sample size N",
    "fig3": "Fig. 3: out-of-sample reliability vs the dynamic sample size",
    "fig4": "Fig. 4: Static, Normal MPC, SAA-MPC and WDR-MPC out of sample",
    "fig5": "Fig. 5: demand, generation and PV (38-bus)",
    "fig6": "Fig. 6: SoC with its bounds (94-bus)",
    "fig7": "Fig. 7: charging power with its bounds (94-bus)",
    "fig_frontier": "Cost against out-of-sample joint reliability, each method over its knob",
    "fig_backtest": "Share of days held per month over the year, Wilson 95 % band, the beta line",
}


def _limits(record: dict[str, Any]) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    cfg = resolve_config(record["config"], record["params"])
    soc = [(s.soc_min_mwh, s.capacity_mwh) for s in cfg.stations]
    power = [(-s.p_discharge_max_mw, s.p_charge_max_mw) for s in cfg.stations]
    return soc, power


def reproduce(
    out: str | os.PathLike[str] = "results/reproduce",
    quick: bool = False,
    *,
    progress: Callable[[str], None] | None = None,
    scheduler: str | None = None,
    workers: int = 1,
) -> dict[str, Path]:
    """Run the paper's experiments for both cases and write tables, figures and the report.

    Parameters
    ----------
    out : path, optional
        Output folder. ``points/`` caches each finished point, so a killed run resumes.
    quick : bool, optional
        Small counts (500 tests, 1-6 periods, N <= 10): a smoke run of everything in a
        few minutes. Quick and full points have different ids and never mix.
    progress : callable, optional
        Called with one line per finished experiment or output.
    scheduler : str, optional
        Address of an existing dask scheduler; default: a local cluster.
    workers : int, optional
        Workers of the local cluster (default 1, so that the timing tables measure one
        solve at a time; more workers finish sooner but time each other's contention).

    Returns
    -------
    dict of str to Path
        ``table1``..``table4``, ``ac`` (CSV paths), ``fig2``..``fig7``, ``report_md``,
        ``report_html``.
    """
    t_start = time.perf_counter()
    out_dir = prepare_output_dir(out)
    records: dict[str, list[dict[str, Any]]] = {}
    from wdrmpc.sweep import connect

    experiments = paper_experiments()
    with connect(scheduler, None, workers) as client:
        for exp in experiments:
            res = run_experiment(exp, out_dir, quick=quick, progress=progress, client=client)
            records[exp.name] = res.records()
    backtest, bt_note = _backtest(out_dir, quick)
    if progress is not None:
        progress("backtest finished")
    written: dict[str, Path] = {}
    tables = {
        "table1": tabs.table1(records),
        "table2": tabs.table2(records),
        "table3": tabs.table3(records),
        "table4": tabs.table4(records),
        "ac": tabs.ac_table(records),
        "joint": tabs.joint_table(records),
        "backtest": backtest.comparison()[_BACKTEST_COLUMNS],
    }
    for name, df in tables.items():
        csv = out_dir / f"{name}.csv"
        df.to_csv(csv, index=False)
        (out_dir / f"{name}.md").write_text(
            f"# {TABLE_TITLES[name]}\n\n{tabs.markdown_table(df)}", encoding="utf-8"
        )
        written[name] = csv
    traj94 = records["traj-94"][0]
    soc_lim, p_lim = _limits(traj94)
    figures = {
        "fig2": figs.fig2(tables["table2"]),
        "fig3": figs.fig3(records),
        "fig4": figs.fig4(records),
        "fig5": figs.fig5(records["traj-38"][0]),
        "fig6": figs.fig_soc(traj94, soc_lim),
        "fig7": figs.fig_charging_power(traj94, p_lim),
        "fig_frontier": figs.fig_frontier(records, tables["joint"]),
        "fig_backtest": plot_monthly_reliability(
            {p: backtest.days(p) for p in backtest.plans}, float(backtest.config.risk.beta)),
    }
    for name, fig in figures.items():
        path = out_dir / f"{name}.png"
        fig.savefig(path, dpi=100)
        written[name] = path
    elapsed = time.perf_counter() - t_start
    blocks = _report_blocks(tables, records, quick, elapsed, experiments, bt_note)
    md = out_dir / "report.md"
    md.write_text(_render_md(blocks), encoding="utf-8")
    page = out_dir / "report.html"
    page.write_text(_render_html(blocks, out_dir), encoding="utf-8")
    written["report_md"] = md
    written["report_html"] = page
    write_json_atomic(out_dir / "reproduce.json", {
        "quick": quick, "elapsed_s": elapsed,
        "outputs": {k: v.name for k, v in written.items()},
    })
    if progress is not None:
        progress(f"reproduce finished in {elapsed:.1f} s -> {out_dir}")
    return written


Block = tuple[str, Any]


def _first(df: pd.DataFrame, **where: Any) -> pd.Series | None:
    sub = df
    for k, v in where.items():
        sub = sub[sub[k] == v]
    return None if sub.empty else sub.iloc[0]


def exact_coverage(experiments: list[Experiment], quick: bool) -> str:
    """Which sample counts the exact formulation runs in Table II, read off the specs.

    For each ``table2-*`` experiment, the N of its points (``quick`` or full) with the
    exact formulation against the N its sweep holds, so the report states what the specs
    that produced the table ran (skipped points included) and cannot drift from them.
    """
    labels = {config: f"{case}-bus" for case, config in CASES.items()}
    parts = []
    for exp in experiments:
        if not exp.name.startswith("table2-"):
            continue
        points = exp.points(quick)
        swept = sorted({int(p.params["static_samples"]) for p in points})
        exact = sorted({int(p.params["static_samples"]) for p in points
                        if p.params.get("formulation") == "exact"})
        label = labels.get(exp.config, exp.config)
        left_out = [n for n in swept if n not in exact]
        if not exact:
            parts.append(f"not run on {label}")
        elif not left_out:
            parts.append(f"every N of the sweep ({', '.join(map(str, exact))}) on {label}")
        else:
            parts.append(f"N = {', '.join(map(str, exact))} on {label} (N = "
                         f"{', '.join(map(str, left_out))} left out: the exact LP grows with N)")
    return "Exact runs " + "; ".join(parts) + "." if parts else ""


_BACKTEST_COLUMNS = ["label", "days", "held", "share_violated", "ci_low", "ci_high", "cost",
                     "premium_vs_per_row_pct", "premium_share_of_box",
                     "max_rolling_60_violated", "soft_days", "time_s"]


def _backtest(out_dir: Path, quick: bool) -> tuple[Any, str]:
    """The year of operation of docs/backtest.md on paper-38bus (rolling, per-row, box;
    quick: February), resumable in ``out_dir/backtest``, and the report's paragraph."""
    from wdrmpc.backtest import BacktestSettings, backtest

    settings = BacktestSettings(plans=("rolling", "per-row", "box"),
                                end="2025-02-28" if quick else None,
                                ev_draws=20 if quick else 100)
    bt = backtest("paper-38bus", settings, out=out_dir / "backtest")
    s = bt.summary()
    bounds = s["plans"]["rolling"]["bounds"]
    adv = bounds["bound_in_advance"]
    note = (f"Beyond the paper (docs/backtest.md): {s['span'][0]} .. {s['span'][1]}, each day "
            "planned on the 30 days just before it (the forecast their mean) and lived "
            "against its own PV and one EV draw; 'held' counts the days with no violation of "
            "any family. The rolling guarantee moves its knob from the realised days: share "
            f"of violated days {bounds['share_violated']:.4f} <= "
            f"{max(bounds['bound_realised'], 0.0):.4f} by the identity (1) of its update, "
            + ("(2) void: a day at the box failed" if adv != adv else
               f"and <= {adv:.4f} by the bound (2) fixed in advance")
            + ". Intervals: Wilson 95 % over the days. Outputs in backtest/.")
    return bt, note


def _report_blocks(tables: dict[str, pd.DataFrame], records: dict[str, list[dict[str, Any]]],
                   quick: bool, elapsed: float, experiments: list[Experiment],
                   backtest_note: str = "") -> list[Block]:
    mode = ("QUICK mode (small counts: 500 tests, 1-6 periods, N <= 10; numbers are a "
            "smoke test, not estimates)" if quick else "full mode")
    b: list[Block] = [
        ("h1", "WDR-MPC: reproduction of the paper's Sec. V"),
        ("p", f"Generated by `wdrmpc reproduce` in {mode}; wall time {elapsed:.0f} s "
              "(including cached points). Paper numbers sit beside ours in each table "
              "(columns `paper_*`; '-' where the paper reports nothing for that case)."),
        ("h2", "What differs from the paper, and why"),
        ("ul", [
            "Data: the New York demand (29 June 2019), the Finnish prices (22 June 2022) and "
            "the solar set of Pulazza et al. are not available offline; demand, price and PV "
            "are the offline/synthetic profiles of docs/data.md. Costs are therefore not "
            "comparable in absolute value; trends are.",
            "Risk model: the paper's penalised CVaR objective (Prop. 1, OPT2) is ill-posed "
            "(linear in the margins, unbounded or zero-width). We enforce each uncertain "
            "constraint as a distributionally robust CVaR constraint (FORMULATION section 3), "
            "with the 1/N the paper's stage-1/2 sums omit (section 4).",
            "Formulations: 'exact' is the per-sample Mohajerin Esfahani-Kuhn LP (the paper's "
            "WDR-MPC), 'lipschitz' the paper's Prop. 2 bound (its accelerated WDR-MPC), and "
            "'projected' our N-independent projection (FORMULATION section 4), the default.",
            "Feedback gain: the LMI design of Limon et al. gives, for this scalar integrator "
            "SoC(t+1) = SoC(t) + dt P^B + w, the deadbeat K = -1/dt (docs/tube.md): the error "
            "does not accumulate, e(k) = w(k-1), so our dynamic tube radius is the one-step "
            "DR-CVaR of the disturbance, far below the paper's 0.82.",
            "Table I trend: the worst-case CVaR over a Wasserstein ball can only grow with "
            "its radius, so our radii are non-decreasing in epsilon. The paper's shrinking "
            "radii contradict that definition; we cannot reproduce them. 'Static tube "
            "radius' is not defined in the paper: ours is the largest hourly half-width "
            "(kappa+ + kappa-)/2 of the DR-CVaR interval of the total PV forecast error (MW).",
            "Static method (Guo et al. 2018): implemented with K = 0 (no SoC feedback) and the "
            "SoC set tightened by the one-step bound only; physics still accumulates the "
            "error, which is why it loses SoC reliability.",
            "Hardware and solver: HiGHS (LP) from Python on a 2-core machine vs MATLAB + CVX + "
            "MOSEK on a 4-core laptop. Our stage-2 times are seconds, the paper's thousands of "
            "seconds; only the ratio exact/accelerated is comparable. "
            + exact_coverage(experiments, quick)
            + " The paper's exact at N = 100 did not finish (its '50000+ s').",
            "Fig. 3's x-axis: the paper's text is ambiguous; we sweep the dynamic (tube) sample "
            "size with 30 static samples, as its text describes.",
            "Tables I, III and IV are produced for both cases; the paper reports Table I for the "
            "38-bus case and Tables III-IV for the 94-bus case only.",
            "AC check: the paper does not validate LinDistFlow; we re-solve every realised "
            "(scenario, period) with power-grid-model (losses included), see below.",
        ]),
    ]
    b += [("h2", TABLE_TITLES["table1"]), ("table", tables["table1"])]
    b += [("h2", TABLE_TITLES["table2"]),
          ("p", "Times are per period (median); `build_s` is the one-off LP assembly. The "
                "paper's times (MATLAB/CVX/MOSEK) are totals of its stage-2 solves."),
          ("table", tables["table2"]), ("img", "fig2"), ("img", "fig3")]
    b += [("h2", "Method comparison"), ("img", "fig4")]
    b += [("h2", TABLE_TITLES["table3"]), ("table", tables["table3"])]
    b += [("h2", TABLE_TITLES["table4"]), ("table", tables["table4"])]
    b += [("h2", "Trajectories"), ("img", "fig5"), ("img", "fig6"), ("img", "fig7")]
    b += [("h2", TABLE_TITLES["joint"]),
          ("p", "Beyond the paper (docs/reliability.md): each seed is a training draw of PV "
                "days and disturbance sequences; `joint` is the share of out-of-sample tests "
                "with no violation in any family over the whole run; `premium_pct` is the "
                "mean cost over the per-row WDR-MPC at the paper's radius."),
          ("table", tables["joint"]), ("img", "fig_frontier")]
    if "backtest" in tables:
        b += [("h2", TABLE_TITLES["backtest"]), ("p", backtest_note),
              ("table", tables["backtest"]), ("img", "fig_backtest")]
    ac = tables["ac"]
    b += [("h2", TABLE_TITLES["ac"]), ("table", ac)]
    notes = []
    for _, row in ac.iterrows():
        notes.append(
            f"{row['case']}: voltage reliability {row['voltage_rel_lindistflow']:.4f} under "
            f"LinDistFlow vs {row['voltage_rel_ac']:.4f} under AC; {int(row['lin_ok_ac_violated'])}"
            f" of {int(row['scenarios'])} LinDistFlow-feasible realisations violate a voltage "
            f"limit under AC (largest by {row['max_ac_violation_pu']:.4f} p.u.); "
            f"max |V_ac - V_lin| = {row['max_abs_dv_pu']:.4f} p.u."
        )
    b += [("ul", notes),
          ("p", "LinDistFlow ignores losses, so it overestimates voltages on loaded feeders. "
                "Plans whose voltage constraint is active at v_min are then slightly "
                "infeasible under AC: the LinDistFlow reliability is an upper bound on the "
                "AC one. A voltage margin of max |V_ac - V_lin| on v_min would close the gap.")]
    return b


def _render_md(blocks: list[Block]) -> str:
    parts = []
    for kind, value in blocks:
        if kind == "h1":
            parts.append(f"# {value}\n")
        elif kind == "h2":
            parts.append(f"## {value}\n")
        elif kind == "p":
            parts.append(f"{value}\n")
        elif kind == "ul":
            parts.append("\n".join(f"- {v}" for v in value) + "\n")
        elif kind == "table":
            parts.append(tabs.markdown_table(value))
        elif kind == "img":
            parts.append(f"![{FIGURE_TITLES[value]}]({value}.png)\n\n*{FIGURE_TITLES[value]}*\n")
    return "\n".join(parts)


def _render_html(blocks: list[Block], out_dir: Path) -> str:
    body = []
    for kind, value in blocks:
        if kind in ("h1", "h2"):
            body.append(f"<{kind}>{html.escape(value)}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{html.escape(value)}</p>")
        elif kind == "ul":
            body.append("<ul>" + "".join(f"<li>{html.escape(v)}</li>" for v in value) + "</ul>")
        elif kind == "table":
            df = value.copy()
            for col in df.columns:
                df[col] = [tabs._fmt(v) for v in df[col]]
            body.append(df.to_html(index=False, border=1, escape=True))
        elif kind == "img":
            data = base64.b64encode((out_dir / f"{value}.png").read_bytes()).decode("ascii")
            title = html.escape(FIGURE_TITLES[value])
            body.append(f'<figure><img id="{value}" alt="{title}" '
                        f'src="data:image/png;base64,{data}" style="max-width:100%">'
                        f"<figcaption>{title}</figcaption></figure>")
    style = ("body{font-family:sans-serif;max-width:1000px;margin:auto;padding:1em}"
             "table{border-collapse:collapse;font-size:13px}td,th{padding:2px 6px}")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>WDR-MPC reproduction</title><style>{style}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")

