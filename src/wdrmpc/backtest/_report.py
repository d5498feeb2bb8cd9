"""The backtest's page: ``report.html``, one self-contained file (tables and figures)."""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["render_report"]

_STYLE = ("body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}"
          "table{border-collapse:collapse;font-size:13px}td,th{padding:2px 6px}")


def _cell(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if v is None:
        return "-"
    if isinstance(v, float):
        if math.isnan(v):
            return "-"
        return f"{v:.4f}" if abs(v) < 10 else f"{v:.2f}"
    return str(v)


def _table(frame: pd.DataFrame) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in frame.columns)
    rows = "".join("<tr>" + "".join(f"<td>{html.escape(_cell(v))}</td>" for v in row)
                   + "</tr>" for row in frame.itertuples(index=False))
    return f"<table border=\"1\"><tr>{head}</tr>{rows}</table>"


def _img(path: Path, title: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    t = html.escape(title)
    return (f'<figure><img alt="{t}" src="data:image/png;base64,{data}" '
            f'style="max-width:100%"><figcaption>{t}</figcaption></figure>')


def render_report(summary: dict[str, Any], comparison: pd.DataFrame,
                  monthly: dict[str, pd.DataFrame], figures: dict[str, Path]) -> str:
    """The page: what ran, the comparison on common days, each plan's months, figures."""
    s = summary
    body = [f"<h1>Backtest of {html.escape(str(s['scenario']))} "
            f"({html.escape(str(s['case']))})</h1>",
            f"<p>{html.escape(s['span'][0])} .. {html.escape(s['span'][1])}, training "
            f"window {s['settings']['window']} days, beta = {s['config']['risk']['beta']}. "
            "Each day is planned on the days just before it and lived against its own PV "
            "and one EV draw (docs/backtest.md). A day held if no family counted in the "
            "joint target was violated, judged on the plan's network model. Intervals are "
            "Wilson 95 % over the days as if they were independent (nominal: violations "
            "cluster with the weather, and the rolling knob reacts to past days).</p>",
            "<h2>What each plan promises</h2><ul>" + "".join(
                f"<li><b>{html.escape(p)}</b>: {html.escape(str(r['promise']))}</li>"
                for p, r in s["plans"].items()) + "</ul>",
            "<h2>Data</h2><ul>" + "".join(
                f"<li><b>{html.escape(k)}</b>: {html.escape(v)}</li>"
                for k, v in s["sources"].items()) + "</ul>",
            "<h2>Every plan on the same days</h2>", _table(comparison)]
    bounds = s["plans"].get("rolling", {}).get("bounds")
    if bounds:
        adv = bounds.get("bound_in_advance")
        adv = math.nan if adv is None else float(adv)  # null in the JSON: void
        body.append(
            "<p>Rolling guarantee (a theorem about the deployed knob, docs/backtest.md): "
            f"share of violated days {bounds['share_violated']:.4f} &le; "
            f"{max(bounds['bound_realised'], 0.0):.4f} (bound (1), from the knob's own "
            "record); bound (2), fixed in advance: "
            + ("void, a day planned at the box failed" if math.isnan(adv) else f"{adv:.4f}")
            + f". Days planned at the box that failed: {bounds['box_days_failed']}.</p>")
    for plan, frame in monthly.items():
        body += [f"<h2>{html.escape(plan)}: month by month</h2>", _table(frame)]
    for name, path in figures.items():
        body.append(_img(path, name.removesuffix(".png").replace("_", " ")))
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>wdrmpc backtest</title><style>{_STYLE}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")
