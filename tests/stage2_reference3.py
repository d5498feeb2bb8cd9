"""An independent stage-2 reference on a three-phase feeder, written plainly in cvxpy.

One period's LP of FORMULATION sections 2-6 and 10, built from the scenario, the
:class:`~wdrmpc.network.PhaseNetwork`'s own blocks (``m_p``, ``m_q``, the tap matrix
``t``, ``parent``) and the data, not from the package's spec, view, sensitivities or DR
units:

* LinDist3Flow with dense inverses: consumption ``c = -injection`` per phase node, flows
  ``F = (I - A^T)^{-1} c``, ``w = (I - T)^{-1} (M_P F_P + M_Q F_Q + w_root)``; the
  magnitude the tangent of ``sqrt(w)`` at the base load's magnitudes ``v_ref``;
* devices placed from the config: ``phase = "a" | "b" | "c"`` on that phase node of the
  bus, ``"abc"`` a third on each phase;
* voltage limits on every non-source phase node, and the unbalance rows
  ``+-(v_phi - mean v) <= u_max (1 - margin / half)`` of every three-phase bus but the
  source, each a DR-CVaR row (per sample, Lipschitz or exact) with the PV errors moving
  the voltages through LinDist3Flow and the decision rule ``alpha``;
* generator DR-CVaR rows, the curtailment of every curtailable PV unit (on its phase,
  in the decision rule after the DGs, its realised curtailment within ``[0, forecast]``),
  the substation import with the battery feedback's tube (and its share, when in the
  rule), the tube-tightened SoC sets and the cost: :func:`stage2_reference.unit_rows`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from stage2_reference import ReferenceResult, _sup_cvar, curtailable, unit_rows

__all__ = ["reference_stage2_3ph"]

_LETTER = {"a": 1, "b": 2, "c": 3}


def _operator(net: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dense ``dw/dp``, ``dw/dq`` of per-unit injections and ``w`` at zero injection."""
    n = net.n_nodes
    a = np.zeros((n, n))
    for k in range(n):
        if net.parent[k] >= 0:
            a[k, net.parent[k]] = 1.0
    flows = np.linalg.inv(np.eye(n) - a.T)
    volts = np.linalg.inv(np.eye(n) - net.t.toarray())
    root = np.zeros(n)
    root[net.parent < 0] = net.v0**2
    return (-volts @ net.m_p.toarray() @ flows, -volts @ net.m_q.toarray() @ flows,
            volts @ root)


def _placement(net: Any, items: Any) -> np.ndarray:
    """``(P, units)``: per-phase share of each device's power."""
    names = np.array([net.buses[b] for b in net.node_bus])
    out = np.zeros((net.n_nodes, len(items)))
    for u, item in enumerate(items):
        at = np.flatnonzero(names == str(item.bus))
        if item.phase != "abc":
            at = at[net.node_phase[at] == _LETTER[item.phase]]
        out[at, u] = 1.0 / at.size
    return out


def _rows(net: Any, u_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The voltage rows (every non-source phase node) and the unbalance rows
    ``e_phi - mean`` of the three-phase buses, as ``(rows, P)`` maps of the magnitudes."""
    n = net.n_nodes
    volt = np.eye(n)[net.parent >= 0]
    unb = []
    for b in range(net.n_buses):
        at = np.flatnonzero(net.node_bus == b)
        if at.size == 3 and net.parent[at[0]] >= 0 and not np.any(net.node_half[at]):
            for k in at:
                row = np.zeros(n)
                row[at] = -1.0 / 3.0
                row[k] += 1.0
                unb.append(row)
    return volt, np.array(unb).reshape(-1, n)


def reference_stage2_3ph(config: Any, net: Any, data: Any, sets: Any, t0: int,
                         soc0: np.ndarray, *, form: str | None, feedback: Any = None
                         ) -> ReferenceResult:
    """Solve period ``t0`` of a three-phase scenario from nominal SoC ``soc0``."""
    import cvxpy as cp

    grid, risk = config.grid, config.risk
    tc = config.time.horizon
    gens, pvs, stations = config.generators, config.pv, config.stations
    kp, kq, w0 = _operator(net)
    mw = net.base_kva_phase / 1000.0
    base_p = net.p_fixed - grid.load_scale * net.p_load
    base_q = net.q_fixed - grid.load_scale * net.q_load
    v_ref = np.sqrt(w0 + kp @ base_p + kq @ base_q)
    dv_p = kp / (2.0 * v_ref[:, None]) / mw  # d|V| per MW of a phase injection
    pl_g, pl_r, pl_s = _placement(net, gens), _placement(net, pvs), _placement(net, stations)
    volt, unb = _rows(net, grid.voltage_unbalance_max_pu)
    rows = np.vstack([volt, unb])
    n_v = volt.shape[0]
    half = 0.5 * (grid.v_max_pu - grid.v_min_pu)
    band = grid.voltage_unbalance_max_pu * (1.0 - grid.voltage_margin_pu / half)
    hi = np.r_[np.full(n_v, grid.v_max_pu - grid.voltage_margin_pu), np.full(len(unb), band)]
    lo = np.r_[np.full(n_v, grid.v_min_pu + grid.voltage_margin_pu), np.full(len(unb), -band)]
    cut = curtailable(config)
    pl_c = pl_r[:, cut]
    # (rows, A): DGs, then curtailment, then the substation (at the source: no voltage)
    n_sub = 1 if grid.substation_in_decision_rule else 0
    m_rule = np.hstack([rows @ dv_p @ np.hstack([pl_g, pl_c]), np.zeros((rows.shape[0], n_sub))])
    m_res = rows @ dv_p @ pl_r  # (rows, R)
    xi_all = np.asarray(data.pv_errors_train)
    sup_lo, sup_hi = (np.asarray(x) for x in data.pv_error_support)
    cons: list[Any] = []
    cost: Any = 0.0
    soc_prev: Any = np.asarray(soc0, dtype=float)
    first: dict[str, Any] = {}
    for k in range(tc):
        t = t0 + k
        pg, qg = cp.Variable(len(gens)), cp.Variable(len(gens))
        alpha, curt = cp.Variable(m_rule.shape[1]), cp.Variable(len(cut))
        p0, q0 = cp.Variable(1), cp.Variable(1)
        pb, soc = cp.Variable(len(stations)), cp.Variable(len(stations))
        mult = float(data.demand_multiplier[t])
        fixed_p = (net.p_fixed - mult * grid.load_scale * net.p_load) * mw
        fixed_p = fixed_p + pl_r @ data.pv_forecast_mw[t] - pl_s @ data.ev_demand_pred_mw[t]
        fixed_q = (net.q_fixed - mult * grid.load_scale * net.q_load) * mw
        inj_p = fixed_p + pl_g @ pg - pl_s @ pb - pl_c @ curt
        inj_q = fixed_q + pl_g @ qg
        # the tangent at v_ref of sqrt(w), w = w0 + kp p + kq q (p.u. of the phase base)
        w = w0 + kp @ (inj_p / mw) + kq @ (inj_q / mw)
        v = v_ref + (w - v_ref**2) / (2.0 * v_ref)
        cons += [p0 + cp.sum(inj_p) == 0, q0 + cp.sum(inj_q) == 0]  # lossless balance
        bound = None
        up_v: Any = 0.0
        lo_v: Any = 0.0
        if form is not None:
            xi = xi_all[:, t, :]
            ones_r = np.ones((xi.shape[1], 1))
            mk = cp.reshape(m_rule @ alpha, (1, rows.shape[0]), order="C")
            coef_v = m_res.T - ones_r @ mk
            bound = lambda c: _sup_cvar(cp, c, xi, sup_lo[t], sup_hi[t], risk.beta,  # noqa: E731,B023
                                        risk.epsilon, form)
            (up_v, c1), (lo_v, c2) = bound(coef_v), bound(-coef_v)
            cons += c1 + c2
        cons += [rows @ v + up_v <= hi, rows @ v - lo_v >= lo]
        step, step_cost = unit_rows(cp, config, data, sets, t, pg=pg, qg=qg, alpha=alpha,
                                    p0=p0, pb=pb, soc=soc, soc_prev=soc_prev, curt=curt,
                                    feedback=feedback, bound=bound)
        cons += step
        cost = cost + step_cost
        soc_prev = soc
        if k == 0:
            first = {"pg": pg, "qg": qg, "alpha": alpha, "p0": p0, "pb": pb, "soc": soc}
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=cp.HIGHS)
    if prob.status != "optimal":
        raise RuntimeError(f"cvxpy three-phase reference, period t0 = {t0}: {prob.status}")
    return ReferenceResult(
        objective=float(prob.value),
        first={name: np.atleast_1d(np.asarray(var.value, dtype=float))
               for name, var in first.items()},
    )
