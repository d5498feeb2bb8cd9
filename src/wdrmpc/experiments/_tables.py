"""Tables I-IV and the AC table from the cached point records (pandas DataFrames)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from wdrmpc.experiments._paper import PAPER
from wdrmpc.summary import ACSection, RunSummary

__all__ = ["ac_table", "joint_table", "markdown_table", "summary_of", "table1", "table2",
           "table3", "table4"]

Records = Mapping[str, Sequence[Mapping[str, Any]]]


def _paper_at(values: Sequence[Any], keys: Sequence[Any], key: Any) -> Any:
    for k, v in zip(keys, values, strict=True):
        if k == key:
            return v
    return None


def summary_of(rec: Mapping[str, Any]) -> RunSummary:
    """The run summary of a point's record (``result.summary``)."""
    return RunSummary.from_dict(rec["result"]["summary"],
                                f"point {rec.get('id')}: result.summary")


def table1(records: Records) -> pd.DataFrame:
    """Tube radius of dynamic and static uncertainty vs epsilon, both cases."""
    p = PAPER["table1"]
    rows = []
    for case in ("38", "94"):
        for rec in records.get(f"table1-{case}", ()):
            eps = rec["swept"]["epsilon"]
            res = rec["result"]
            paper_case = case == "38"
            rows.append({
                "case": f"{case}-bus",
                "epsilon": eps,
                "dynamic_radius_mwh": res["dynamic_radius_mwh"],
                "paper_dynamic": _paper_at(p["dynamic"], p["epsilon"], eps) if paper_case
                else None,
                "static_radius_mw": res["static_radius_mw"],
                "paper_static": _paper_at(p["static"], p["epsilon"], eps) if paper_case
                else None,
            })
    return pd.DataFrame(rows)


def table2(records: Records) -> pd.DataFrame:
    """Stage-2 time per period (and cost, reliability) vs N for the three formulations."""
    p = PAPER["table2"]
    rows = []
    for case in ("38", "94"):
        for rec in records.get(f"table2-{case}", ()):
            s = summary_of(rec)
            n = int(rec["swept"]["static_samples"])
            form = rec["swept"]["formulation"]
            t = s.timing
            paper = None
            if case == "38" and form in ("exact", "lipschitz"):
                paper = _paper_at(p[form], p["N"], n)
                if paper is None and form == "exact" and n in p["N"]:
                    paper = ">50000"
            rows.append({
                "case": f"{case}-bus",
                "N": n,
                "formulation": form,
                "horizon": rec["params"].get("horizon"),
                "periods": s.periods.count,
                "build_s": t.build_s,
                "online_s_per_period": t.online_s_per_period,
                "solve_s_per_period": t.solve_s_per_period,
                "paper_s": paper,
                "cost_total": s.cost.total,
                "reliability": s.reliability.joint,
            })
    return pd.DataFrame(rows)


def table3(records: Records) -> pd.DataFrame:
    """Reliability and system cost vs beta."""
    p = PAPER["table3"]
    rows = []
    for case in ("38", "94"):
        for rec in records.get(f"table3-{case}", ()):
            s = summary_of(rec)
            beta = rec["swept"]["beta"]
            paper_case = case == "94"
            rows.append({
                "case": f"{case}-bus",
                "beta": beta,
                "reliability": s.reliability.joint,
                "ci95": s.reliability.ci95["joint"],
                "paper_reliability": _paper_at(p["reliability"], p["beta"], beta)
                if paper_case else None,
                "cost_total": s.cost.total,
                "paper_cost": _paper_at(p["cost"], p["beta"], beta) if paper_case else None,
                "n_tests": s.n_tests,
            })
    return pd.DataFrame(rows)


def table4(records: Records) -> pd.DataFrame:
    """Offline time, online time and reliability vs the number of charging stations."""
    p = PAPER["table4"]
    rows = []
    for case in ("38", "94"):
        for rec in records.get(f"table4-{case}", ()):
            s = summary_of(rec)
            buses = tuple(rec["swept"]["stations"])
            paper_case = case == "94"

            def pp(key: str, b: tuple[int, ...] = buses, ok: bool = paper_case) -> Any:
                return _paper_at(p[key], p["stations"], b) if ok else None

            rows.append({
                "case": f"{case}-bus",
                "stations": " ".join(map(str, buses)),
                "n_stations": len(buses),
                "offline_s": s.timing.offline_s,
                "paper_offline_s": pp("offline_s"),
                "online_s_per_period": s.timing.online_s_per_period,
                "paper_online_s": pp("online_s"),
                "reliability": s.reliability.joint,
                "paper_reliability": pp("reliability"),
            })
    return pd.DataFrame(rows)


def joint_table(records: Records, beta: float = 0.95) -> pd.DataFrame:
    """Joint reliability over training draws: mean, worst, seeds reaching beta, cost."""
    rows = []
    for case in ("38", "94"):
        by_variant: dict[str, list[RunSummary]] = {}
        for rec in records.get(f"joint-{case}", ()):
            by_variant.setdefault(rec["swept"]["variant"], []).append(summary_of(rec))
        base = by_variant.get("wdr-individual")
        base_cost = float(np.mean([s.cost.total for s in base])) if base else np.nan
        for variant, sums in by_variant.items():
            joint = np.array([s.reliability.joint for s in sums])
            cost = float(np.mean([s.cost.total for s in sums]))
            eps = [s.risk.epsilon_used for s in sums]
            rows.append({
                "case": f"{case}-bus",
                "variant": variant,
                "seeds": joint.size,
                "mean_joint": float(joint.mean()),
                "worst_joint": float(joint.min()),
                "seeds_at_beta": int((joint >= beta).sum()),
                "mean_cost": cost,
                "premium_pct": 100.0 * (cost / base_cost - 1.0),
                "soft_periods": int(sum(len(s.periods.soft) for s in sums)),
                "mean_epsilon": float(np.mean([e for e in eps if e is not None]))
                if any(e is not None for e in eps) else None,
            })
    return pd.DataFrame(rows)


def ac_table(records: Records) -> pd.DataFrame:
    """AC validation of both cases."""
    rows = []
    for case in ("38", "94"):
        for rec in records.get(f"ac-{case}", ()):
            ac = ACSection.from_dict(rec["result"]["ac"], f"point {rec.get('id')}: result.ac")
            rows.append({
                "case": f"{case}-bus",
                "scenarios": ac.n_scenarios,
                "periods": ac.n_periods,
                "voltage_rel_lindistflow": ac.reliability_lin,
                "voltage_rel_ac": ac.reliability_ac,
                "lin_ok_ac_violated": ac.lin_ok_ac_violated,
                "max_abs_dv_pu": ac.max_abs_dv_pu,
                "v_ac_min_pu": ac.v_ac_min_pu,
                "v_lin_min_pu": ac.v_lin_min_pu,
                "max_ac_violation_pu": ac.max_violation_ac_pu,
                "power_flows_per_s": ac.power_flows_per_s,
            })
    return pd.DataFrame(rows)


def _fmt(value: Any) -> str:
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return "-"
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
            return f"{v:.3g}"
        return f"{v:.4g}"
    return str(value)


def markdown_table(df: pd.DataFrame) -> str:
    """A GitHub-flavoured Markdown table (no optional dependency)."""
    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in df.itertuples(index=False):
        lines.append("| " + " | ".join(_fmt(v) for v in row) + " |")
    return "\n".join(lines) + "\n"
