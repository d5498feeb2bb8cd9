"""Stage-2 time per period, and the plain cvxpy formulation for comparison.

The plain formulation is ``tests/stage2_reference.py`` (:func:`reference_stage2`): the
stage-2 problem written the plain way from the scenario, the network and the data
(FORMULATION sections 1-6), one CVaR row per sample, rebuilt every period. The test
suite checks it against :class:`wdrmpc.mpc.Stage2Model` at a small size; here it is
timed, and its objective must equal the model's to :data:`CVXPY_REL_TOL` or
``benchmarks/run.py`` fails.

PV history: the default months (June-August, 92 days, split into training and test days)
hold fewer than 60 training days, so points with ``N >= 60`` samples use the whole TMY
year (``pv_months = 1..12``): their samples come from a different set of days, and the
row says so (``pv_months``).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from wdrmpc.config import load_config, with_overrides
from wdrmpc.data import from_config
from wdrmpc.mpc import PeriodStatus, Stage2Model, Stage2Spec
from wdrmpc.network import load_network
from wdrmpc.simulation import build_dr, build_spec, feedback_margins, run_stage1

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from stage2_reference import reference_stage2  # noqa: E402

__all__ = [
    "CVXPY_REL_TOL", "WHOLE_YEAR_FROM_N", "Point", "cvxpy_difference", "pieces", "pv_history",
    "time_cvxpy", "time_model",
]

#: Largest relative objective difference between the model and the plain cvxpy problem
#: (the tolerance of ``tests/test_stage2_reference.py``: HiGHS's feasibility tolerance
#: 1e-7 on both, times ten).
CVXPY_REL_TOL = 1e-6
#: From this sample count on, the PV history is the whole year instead of the default months.
WHOLE_YEAR_FROM_N = 60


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
    # the per-row target at the paper's radius: the paper's Table II problem
    cfg = with_overrides(load_config(case), formulation=formulation, horizon=horizon,
                         static_samples=samples, periods=periods, target="individual",
                         epsilon=0.001)
    if samples >= WHOLE_YEAR_FROM_N:  # more PV history than the default months hold
        cfg = dataclasses.replace(cfg, data=dataclasses.replace(
            cfg.data, pv_months=tuple(range(1, 13))))
    net = load_network(cfg.case)
    data = from_config(cfg, np.random.default_rng(cfg.seed))
    stage1 = run_stage1(cfg, data)
    spec = feedback_margins(build_spec(cfg, net, data, stage1.sets), stage1)  # as the loop
    t = time.perf_counter()
    dr = build_dr(cfg, spec, data)
    return Point(cfg, spec, dr, data, time.perf_counter() - t, net, stage1.sets, stage1)


def pv_history(cfg: Any) -> str:
    """The PV history a point's samples come from, for the tables."""
    months = tuple(cfg.data.pv_months)
    if months == tuple(range(1, 13)):
        return "whole year"
    return "months " + ",".join(str(m) for m in months)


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
