"""Stage-2 time per period, and the plain cvxpy formulation for comparison.

:func:`cvxpy_stage2` writes the stage-2 problem the plain way (FORMULATION section 6):
LinDistFlow, generator and voltage DR-CVaR margins with one Lipschitz CVaR row per
sample (section 4, the paper's Prop. 2), the affine decision rule ``alpha``, the
tube-tightened SoC sets and the cost; it is rebuilt every period. Its objective is
checked against :class:`wdrmpc.mpc.Stage2Model` with the per-sample Lipschitz unit.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from wdrmpc.config import load_config, with_overrides
from wdrmpc.data import from_config
from wdrmpc.mpc import Stage2Model, Stage2Spec
from wdrmpc.network import load_network
from wdrmpc.simulation import build_dr, build_spec, run_stage1

__all__ = ["cvxpy_stage2", "pieces", "time_cvxpy", "time_model"]


def pieces(case: str, formulation: str, horizon: int, samples: int, periods: int) -> tuple:
    """Config, stage-2 spec, DR unit and the data for one benchmark point."""
    cfg = with_overrides(load_config(case), formulation=formulation, horizon=horizon,
                         static_samples=samples, periods=periods)
    if samples >= 60:  # more PV history than the default months hold
        cfg = dataclasses.replace(cfg, data=dataclasses.replace(
            cfg.data, pv_months=tuple(range(1, 13))))
    net = load_network(cfg.case)
    data = from_config(cfg, np.random.default_rng(cfg.seed))
    stage1 = run_stage1(cfg, data)
    spec = build_spec(cfg, net, data, stage1.sets)
    t = time.perf_counter()
    dr = build_dr(cfg, spec, data)
    return cfg, spec, dr, data, time.perf_counter() - t


def time_model(cfg: Any, spec: Stage2Spec, dr: Any, *, time_limit_s: float = 600.0,
               highs_options: dict | None = None) -> dict:
    """Closed-loop periods of one persistent model: median update/solve/total (s)."""
    model = Stage2Model(spec, dr, time_limit_s=time_limit_s, highs_options=highs_options)
    soc = np.array([s.soc_init_mwh for s in cfg.stations])
    res = []
    for t0 in range(cfg.time.periods):
        r = model.solve(t0, soc)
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


def _cvar_lipschitz(cp: Any, loss: Any, lip: Any, n: int, beta: float, eps: float) -> tuple:
    """Per-sample rows of ``sup CVaR_beta(loss)`` (Lipschitz bound), one column each.

    ``loss`` is (N, m): sample i of constraint j; ``lip`` (R, m) the loss's coefficients
    on ``xi``. Returns (bound (m,), constraints).
    """
    m = loss.shape[1]
    omega = cp.Variable(m)
    s = cp.Variable((n, m))
    lam = cp.Variable(m)
    ones = np.ones((n, 1))
    cons = [
        s >= ones @ cp.reshape(omega, (1, m), order="C"),
        s >= ones @ cp.reshape(omega, (1, m), order="C")
        + (loss - ones @ cp.reshape(omega, (1, m), order="C")) / (1 - beta),
        cp.reshape(lam, (1, m), order="C") >= lip / (1 - beta),
        cp.reshape(lam, (1, m), order="C") >= -lip / (1 - beta),
    ]
    return eps * lam + cp.sum(s, axis=0) / n, cons


def cvxpy_stage2(cfg: Any, spec: Stage2Spec, data: Any, t0: int, soc0: np.ndarray) -> float:
    """Build and solve period ``t0`` in cvxpy (HiGHS); returns the optimal objective ($)."""
    import cvxpy as cp

    n, tc, dt = spec.n_nodes, spec.horizon, spec.dt_h
    lines = n - 1
    beta, eps = cfg.risk.beta, cfg.risk.epsilon
    xi_all = np.asarray(data.pv_errors_train)  # (N, H, R)
    n_s = xi_all.shape[0]
    m_full = spec.sensitivity()
    m_rule = m_full[1:][:, spec.rule_nodes]  # (L, A)
    m_res = m_full[1:][:, spec.pv_nodes]  # (L, R)
    g, s_n, a_n = spec.gen_nodes.size, spec.station_nodes.size, spec.rule_nodes.size
    # incidence: line l (into node l+1) leaves parent[l+1]
    inc = np.zeros((n, lines))
    for j in range(1, n):
        inc[j, j - 1] += 1.0
        inc[int(spec.parent[j]), j - 1] -= 1.0
    at = lambda nodes, k: np.eye(n)[:, nodes] if k else np.zeros((n, 0))  # noqa: E731
    gen_at, st_at = at(spec.gen_nodes, g), at(spec.station_nodes, s_n)
    path = np.zeros((lines, lines))  # v = v0 - path @ (r pl + x ql) / (V0 S)
    for j in range(1, n):
        k = j
        while k > 0:
            path[j - 1, k - 1] = 1.0
            k = int(spec.parent[k])
    inv = 1.0 / (spec.v0_pu * spec.base_mva)
    cons: list[Any] = []
    cost = 0.0
    soc_prev: Any = soc0
    for k in range(tc):
        t = t0 + k
        pg, qg, alpha = cp.Variable(g), cp.Variable(g), cp.Variable(a_n)
        p0, q0 = cp.Variable(), cp.Variable()
        pl, ql, v = cp.Variable(lines), cp.Variable(lines), cp.Variable(lines)
        pb, soc = cp.Variable(s_n), cp.Variable(s_n)
        p_rhs = spec.p_load_mw * spec.demand_multiplier[t]
        p_rhs = p_rhs + st_at @ spec.ev_demand_pred_mw[t] - np.eye(n)[:, spec.pv_nodes] @ (
            spec.pv_forecast_mw[t])
        q_rhs = spec.q_load_mvar * spec.demand_multiplier[t]
        e0 = np.eye(n)[:, 0]
        # LinDistFlow balance (inflow minus outflow plus injections = load) and voltage
        cons += [inc @ pl + p0 * e0 + gen_at @ pg - st_at @ pb == p_rhs,
                 inc @ ql + q0 * e0 + gen_at @ qg == q_rhs,
                 v == spec.v0_pu - path @ (cp.multiply(spec.r_pu[1:] * inv, pl)
                                           + cp.multiply(spec.x_pu[1:] * inv, ql))]
        cons += [pg >= spec.gen_p_min_mw, pg <= spec.gen_p_max_mw,
                 qg >= spec.gen_q_min_mvar, qg <= spec.gen_q_max_mvar,
                 p0 >= spec.substation_p_min_mw, p0 <= spec.substation_p_max_mw,
                 alpha >= 0, alpha <= 1, cp.sum(alpha) == 1]
        # DR-CVaR margins, one Lipschitz row per sample
        xi = xi_all[:, t, :]  # (N, R)
        tot = xi.sum(axis=1, keepdims=True)  # (N, 1)
        mk = m_rule @ alpha  # (L,)
        coef = m_res.T - np.ones((m_res.shape[1], 1)) @ cp.reshape(mk, (1, lines), order="C")
        loss_v = xi @ m_res.T - tot @ cp.reshape(mk, (1, lines), order="C")  # c_j(alpha)^T xi
        u_v, c1 = _cvar_lipschitz(cp, loss_v, coef, n_s, beta, eps)
        d_v, c2 = _cvar_lipschitz(cp, -loss_v, -coef, n_s, beta, eps)
        ag = cp.reshape(alpha[:g], (1, g), order="C")
        ones_r = np.ones((xi.shape[1], 1))
        u_g, c3 = _cvar_lipschitz(cp, -tot @ ag, -ones_r @ ag, n_s, beta, eps)
        d_g, c4 = _cvar_lipschitz(cp, tot @ ag, ones_r @ ag, n_s, beta, eps)
        cons += c1 + c2 + c3 + c4
        cons += [v + u_v <= spec.v_max_pu, v - d_v >= spec.v_min_pu,
                 pg + u_g <= spec.gen_p_max_mw, pg - d_g >= spec.gen_p_min_mw]
        # nominal SoC dynamics and the tube-tightened sets
        cons += [soc == soc_prev + dt * pb, soc >= spec.z_lo[t + 1], soc <= spec.z_hi[t + 1],
                 pb >= spec.v_lo[t], pb <= spec.v_hi[t]]
        soc_prev = soc
        cost = cost + dt * (spec.gen_cost_per_mwh @ pg + spec.substation_cost_per_mwh * p0
                            + spec.price_per_mwh[t] * cp.sum(pb)
                            + spec.degradation_cost_per_mwh @ cp.abs(pb))
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=cp.HIGHS)
    if prob.status != "optimal":
        raise RuntimeError(f"cvxpy reference: status {prob.status}")
    return float(prob.value)


def time_cvxpy(cfg: Any, spec: Stage2Spec, data: Any, socs: list[np.ndarray]) -> dict:
    """Rebuild and solve each period in cvxpy from the given start SoCs; median seconds."""
    times, objs = [], []
    for t0, soc in enumerate(socs):
        t = time.perf_counter()
        objs.append(cvxpy_stage2(cfg, spec, data, t0, soc))
        times.append(time.perf_counter() - t)
    return {"total_s": float(np.median(times)), "objective": objs}
