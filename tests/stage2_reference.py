"""An independent stage-2 reference: one period's LP written plainly in cvxpy.

The problem of FORMULATION.md sections 1-6 for the period starting at absolute slot
``t0``, built straight from the scenario, the network, the data and the tube sets, not
from :class:`wdrmpc.mpc.Stage2Spec` or any of the package's DR units, so a mistake in
the spec assembly, the ring of step blocks, the DR rows or the per-period updates of
:class:`wdrmpc.mpc.Stage2Model` shows up as a different optimum:

* LinDistFlow (section 1): flow into each non-root node ``pl_j``, balance at every node,
  ``v_j = v_parent - (r_j pl_j + x_j ql_j) / (V0 S_base)``, ``v_root = V0``;
* the decision rule ``alpha`` on the simplex (section 2), its participants the DGs, the
  curtailment of every curtailable PV unit and, when configured, the substation (last);
  a PV unit's curtailment ``c`` lies in ``[0, forecast]`` and its realised curtailment
  ``c + alpha s`` too (docs/formulation.md, item 15), priced at its curtailment cost;
* each generator, curtailment, substation-import (when in the rule) and voltage limit as
  a DR-CVaR constraint (section 3)
  ``x + sup_P CVaR_beta(loss(xi)) <= limit`` with the worst case over the type-1
  Wasserstein ball (l1 ground metric, so the l_inf dual norm) in one of the two forms of
  section 4, one row per sample (the paper's formulation):
  ``"lipschitz"`` (Prop. 2, ``gamma = 0``) or ``"exact"`` (Mohajerin Esfahani & Kuhn
  2018, Cor. 5.1, with the box support of the PV errors); the voltage limits are the
  plan's (``v_min + margin``, ``v_max - margin``);
* the tube-tightened SoC and battery-power sets of the stations and the nominal SoC
  dynamics (section 5), indexed by absolute slot (section 7, default mode);
* the cost of section 6: generation and substation import, charging at the price
  ``c_B(t)``, battery degradation ``C^B B1 exp(B2 I_c) |P^B| dt / (1 - eta_end)``;
* optionally (``thermal``) branch thermal limits (section 11) as the eight rows of the
  inscribed octagon on the flows ``pl_j, ql_j``, each a DR-CVaR row in MVA.

It is used by ``tests/test_stage2_reference.py`` and by ``benchmarks/bench_stage2.py``
(the plain formulation the benchmark times and checks the model against).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "FIRST_ACTION", "FIRST_DECISIONS", "ReferenceResult", "curtailable", "degradation_cost",
    "reference_form", "reference_stage2", "unit_rows",
]

#: The applied first action of a period (what :class:`wdrmpc.mpc.PeriodResult` applies).
FIRST_ACTION = ("pg", "qg", "alpha", "p0", "q0", "pb")
#: The decisions among it that determine the rest (the substation balances the nodes).
FIRST_DECISIONS = ("pg", "qg", "alpha", "pb")


@dataclass(frozen=True)
class ReferenceResult:
    """Optimum of the reference LP and its first step (``soc`` after the first slot)."""

    objective: float
    first: dict[str, np.ndarray]


def reference_form(config: Any) -> str | None:
    """The per-sample form the reference should use for ``config`` (None: no margins).

    The projected formulation evaluates its constants with ``solver.dr_reformulation``;
    its optimum is compared with the per-sample problem of that form.
    """
    if config.method.value == "deterministic":
        return None
    form = config.solver.formulation.value
    return str(config.solver.dr_reformulation) if form == "projected" else str(form)


def curtailable(config: Any) -> list[int]:
    """Indices of the PV units whose curtailment takes part (none with
    ``grid.pv_curtailment = false``)."""
    return [i for i, p in enumerate(config.pv) if p.curtailable and config.grid.pv_curtailment]


def degradation_cost(config: Any) -> np.ndarray:
    """$/MWh of battery throughput per station, ``C^B B1 exp(B2 I_c) / (1 - eta_end)``."""
    deg = config.degradation
    return np.array([s.battery_cost_per_kwh * s.capacity_mwh * 1e3 * deg.b1
                     * np.exp(deg.b2 * deg.i_c) / (1.0 - s.eta_end) for s in config.stations])


def unit_rows(cp: Any, config: Any, data: Any, sets: Any, t: int, *, pg: Any, qg: Any,
              alpha: Any, p0: Any, pb: Any, soc: Any, soc_prev: Any, curt: Any,
              feedback: Any, bound: Any) -> tuple[list[Any], Any]:
    """The rows and cost of slot ``t`` that do not depend on the network model: the DG,
    import and rule limits, the curtailment in ``[0, forecast]``, the import kept clear of
    the battery feedback's tube, each participant's DR-CVaR limit rows (``bound(coef)``:
    ``(sup CVaR, rows)`` of ``coef^T xi``, None for no margins), the SoC dynamics and sets,
    and the slot's cost. ``alpha``: the DGs, then the curtailment units, then the
    substation when it takes part."""
    grid, gens = config.grid, config.generators
    cut = curtailable(config)
    in_rule = grid.substation_in_decision_rule
    p_min = np.array([g.p_min_mw for g in gens])
    p_max = np.array([g.p_max_mw for g in gens])
    cons = [pg >= p_min, pg <= p_max,
            qg >= [g.q_min_mvar for g in gens], qg <= [g.q_max_mvar for g in gens],
            p0 >= grid.substation_p_min_mw, p0 <= grid.substation_p_max_mw,
            alpha >= 0, cp.sum(alpha) == 1]
    forecast = np.asarray(data.pv_forecast_mw[t])[cut]
    if cut:
        cons += [curt >= 0, curt <= forecast]
    k_lo = k_hi = 0.0
    if feedback is not None and config.stations:
        # the realised import p0 + sum_k K_k e_k(t) within its limits for every error in
        # the tube [lo(t), hi(t)] (``feedback``: the stage-1 result)
        ka = np.asarray(feedback.gain) * np.asarray(feedback.lo)[t]
        kb = np.asarray(feedback.gain) * np.asarray(feedback.hi)[t]
        k_lo, k_hi = float(np.minimum(ka, kb).sum()), float(np.maximum(ka, kb).sum())
        cons += [p0 + k_hi <= grid.substation_p_max_mw, p0 + k_lo >= grid.substation_p_min_mw]
    up_g: Any = 0.0
    lo_g: Any = 0.0
    if bound is not None:
        ones_r = np.ones((np.shape(data.pv_errors_train)[2], 1))
        coef_g = -ones_r @ cp.reshape(alpha, (1, alpha.size), order="C")  # -alpha_a 1^T xi
        (up_g, c1), (lo_g, c2) = bound(coef_g), bound(-coef_g)
        cons += c1 + c2
    # realised output of each participant: pg - alpha s (a DG), -(curt + alpha s) (a PV
    # unit's curtailment, output minus the curtailed power), p0 - alpha s + K e (the
    # substation, in the rule)
    units = cp.hstack([pg, -curt] + ([p0] if in_rule else []))
    u_max = np.concatenate([p_max, np.zeros(len(cut))] + (
        [[grid.substation_p_max_mw - k_hi]] if in_rule else []))
    u_min = np.concatenate([p_min, -forecast] + (
        [[grid.substation_p_min_mw - k_lo]] if in_rule else []))
    cons += [units + up_g <= u_max, units - lo_g >= u_min]
    cons += [soc == soc_prev + config.time.dt_h * pb, soc >= sets.z_lo[t + 1],
             soc <= sets.z_hi[t + 1], pb >= sets.v_lo[t], pb <= sets.v_hi[t]]
    cut_cost = np.array([config.pv[i].curtailment_cost_per_mwh for i in cut])
    cost = config.time.dt_h * (np.array([g.cost_per_mwh for g in gens]) @ pg
                               + grid.substation_cost_per_mwh * cp.sum(p0)
                               + data.price_per_mwh[t] * cp.sum(pb)
                               + degradation_cost(config) @ cp.abs(pb)
                               + (cut_cost @ curt if cut else 0.0))
    return cons, cost


def _path_matrix(parent: np.ndarray) -> np.ndarray:
    """``B[l, j] = 1`` when line ``l`` (the line into node ``l + 1``) is on root -> ``j``."""
    n = parent.size
    path = np.zeros((n - 1, n))
    for j in range(1, n):
        k = j
        while k > 0:
            path[k - 1, j] = 1.0
            k = int(parent[k])
    return path


def _sup_cvar(cp: Any, coef: Any, xi: np.ndarray, lo: np.ndarray, hi: np.ndarray,
              beta: float, eps: float, form: str) -> tuple[Any, list[Any]]:
    """``sup_{P in B_eps} CVaR_beta(xi^T coef[:, j])`` for every column ``j``, per sample.

    ``coef`` (R, m) is affine in the decisions, ``xi`` (N, R) the samples, ``[lo, hi]``
    the box support. CVaR in Rockafellar-Uryasev form with ``omega`` outside the
    supremum: ``omega + sup E[l]``, ``l(xi) = max(0, (xi^T c - omega) / (1 - beta))``,
    two affine pieces ``a_1 = 0, b_1 = 0`` and ``a_2 = c / (1 - beta)``,
    ``b_2 = -omega / (1 - beta)``; dual ``lam eps + mean_i s_i`` (section 4). In the
    exact form piece 1 takes ``gamma = 0``: every sample lies in the support
    (``d - C xi_i >= 0``), so a positive ``gamma`` only adds to ``s_i``. Returns the
    bound (m,) as an expression and its constraints.
    """
    n, r_dim = xi.shape
    m = coef.shape[1]
    omega, lam = cp.Variable(m), cp.Variable(m)
    s = cp.Variable((n, m))
    row = lambda x: cp.reshape(x, (1, m), order="C")  # noqa: E731
    ones_n = np.ones((n, 1))
    piece2 = (xi @ coef - ones_n @ row(omega)) / (1.0 - beta)  # (N, m)
    cons: list[Any] = [s >= 0]
    if form == "lipschitz":
        # ||a_2||_inf <= lam: lam >= |c_r| / (1 - beta) for every unit r
        cons += [s >= piece2, np.ones((r_dim, 1)) @ row(lam) >= coef / (1.0 - beta),
                 np.ones((r_dim, 1)) @ row(lam) >= -coef / (1.0 - beta)]
    elif form == "exact":
        # support C xi <= d with C = [I; -I], d = [hi; -lo]: gamma = (g_up, g_lo) >= 0,
        # gamma^T (d - C xi_i) = g_up (hi - xi_i) + g_lo (xi_i - lo),
        # C^T gamma - a_2 = g_up - g_lo - c / (1 - beta), its l_inf norm <= lam
        slack = piece2
        for r in range(r_dim):
            g_up, g_lo = cp.Variable((n, m), nonneg=True), cp.Variable((n, m), nonneg=True)
            room_up = np.repeat((hi[r] - xi[:, r])[:, None], m, axis=1)
            room_lo = np.repeat((xi[:, r] - lo[r])[:, None], m, axis=1)
            slack = slack + cp.multiply(g_up, room_up) + cp.multiply(g_lo, room_lo)
            dev = g_up - g_lo - ones_n @ row(coef[r, :]) / (1.0 - beta)
            cons += [dev <= ones_n @ row(lam), dev >= -(ones_n @ row(lam))]
        cons += [s >= slack, lam >= 0]
    else:
        raise ValueError(f"unknown form {form!r}")
    return omega + eps * lam + cp.sum(s, axis=0) / n, cons


def reference_stage2(
    config: Any,
    network: Any,
    data: Any,
    sets: Any,
    t0: int,
    soc0: np.ndarray,
    *,
    form: str | None = "default",
    v_tighten: np.ndarray | float = 0.0,
    fix_first: dict[str, np.ndarray] | None = None,
    feedback: Any = None,
    thermal: dict[int, float] | None = None,
) -> ReferenceResult:
    """Solve period ``t0`` from nominal SoC ``soc0`` (MWh) with cvxpy + HiGHS.

    ``form``: ``"lipschitz"``, ``"exact"``, None (no DR margins: the deterministic
    reference) or ``"default"`` (:func:`reference_form` of ``config``). ``v_tighten``
    (p.u., scalar or ``(H, n - 1)`` per absolute slot and non-root node) moves both
    voltage limits inwards. ``fix_first`` pins first-step variables (names of
    :data:`FIRST_ACTION`) to the given values. ``thermal`` maps a node to the rating
    (MVA) of the line feeding it: ``cos(2 pi k / 8) P + sin(2 pi k / 8) Q + margin_k <=
    S cos(pi / 8)`` for ``k = 0..7``, ``P = pl_j - B[j, res] xi + B[j, rule] alpha 1^T xi``
    realised (``B`` the path matrix: the PV units and rule units below ``j``). Raises
    RuntimeError when the LP is not solved to optimality (infeasible included).
    """
    import cvxpy as cp

    if form == "default":
        form = reference_form(config)
    grid, risk = config.grid, config.risk
    tc = config.time.horizon
    parent = np.asarray(network.parent)
    n = parent.size
    lines = n - 1
    node = network.node_indices
    gens, stations = config.generators, config.stations
    unit_nodes = np.asarray(node([g.bus for g in gens]), dtype=int)
    pv_nodes = np.asarray(node([p.bus for p in config.pv]), dtype=int)
    st_nodes = np.asarray(node([s.bus for s in stations]), dtype=int)
    cut = curtailable(config)
    cut_nodes = pv_nodes[cut]
    rule_nodes = np.concatenate([unit_nodes, cut_nodes] + (
        [[0]] if grid.substation_in_decision_rule else [])).astype(int)
    g_n, s_n, a_n, c_n = unit_nodes.size, st_nodes.size, rule_nodes.size, len(cut)
    at = lambda nodes: np.eye(n)[:, nodes]  # noqa: E731  (n, units) placement
    # incidence of the flows: + at the node a line feeds, - at its parent
    inc = np.zeros((n, lines))
    for j in range(1, n):
        inc[j, j - 1] += 1.0
        inc[int(parent[j]), j - 1] -= 1.0
    path = _path_matrix(parent)
    inv = 1.0 / (grid.v0_pu * network.base_mva)
    r_line = np.asarray(network.r)[1:] * inv
    x_line = np.asarray(network.x)[1:] * inv
    # dV/dp (p.u. per MW) of the non-root nodes: M = B^T R B / (V0 S_base)
    sens = (path.T @ (np.asarray(network.r)[1:, None] * path) * inv)[1:]
    m_res, m_rule = sens[:, pv_nodes], sens[:, rule_nodes]  # (L, R), (L, A)
    p_load = np.asarray(network.p_load) * grid.load_scale
    q_load = np.asarray(network.q_load) * grid.load_scale
    v_hi = grid.v_max_pu - grid.voltage_margin_pu - np.broadcast_to(
        np.asarray(v_tighten, dtype=float), (data.demand_multiplier.size, lines))
    v_lo = grid.v_min_pu + grid.voltage_margin_pu + np.broadcast_to(
        np.asarray(v_tighten, dtype=float), (data.demand_multiplier.size, lines))
    xi_all = np.asarray(data.pv_errors_train)
    sup_lo, sup_hi = (np.asarray(a) for a in data.pv_error_support)

    cons: list[Any] = []
    cost: Any = 0.0
    soc_prev: Any = np.asarray(soc0, dtype=float)
    first: dict[str, Any] = {}
    for k in range(tc):
        t = t0 + k
        pg, qg, alpha = cp.Variable(g_n), cp.Variable(g_n), cp.Variable(a_n)
        p0, q0 = cp.Variable(1), cp.Variable(1)
        pl, ql, v = cp.Variable(lines), cp.Variable(lines), cp.Variable(lines)
        pb, soc = cp.Variable(s_n), cp.Variable(s_n)
        curt = cp.Variable(c_n)  # curtailed MW below the forecast
        mult = data.demand_multiplier[t]
        p_net = p_load * mult - at(pv_nodes) @ data.pv_forecast_mw[t]
        if s_n:
            p_net = p_net + at(st_nodes) @ data.ev_demand_pred_mw[t]
        root = np.eye(n)[:, [0]]
        cons += [inc @ pl + root @ p0 + at(unit_nodes) @ pg - at(st_nodes) @ pb
                 - at(cut_nodes) @ curt == p_net,
                 inc @ ql + root @ q0 + at(unit_nodes) @ qg == q_load * mult,
                 v == grid.v0_pu - path[:, 1:].T @ (cp.multiply(r_line, pl)
                                                    + cp.multiply(x_line, ql))]
        bound = None
        up_v: Any = 0.0
        lo_v: Any = 0.0
        if form is not None:
            xi = xi_all[:, t, :]
            lo, hi = sup_lo[t], sup_hi[t]
            if np.any(xi < lo - 1e-9) or np.any(xi > hi + 1e-9):
                raise ValueError(f"slot {t}: a PV error sample lies outside its support")
            ones_r = np.ones((xi.shape[1], 1))
            mk = cp.reshape(m_rule @ alpha, (1, lines), order="C")
            coef_v = m_res.T - ones_r @ mk  # (R, L): c_j(alpha) = M[j, res] - m_j 1
            bound = lambda c: _sup_cvar(cp, c, xi, lo, hi, risk.beta, risk.epsilon, form)  # noqa: E731,B023
            (up_v, c1), (lo_v, c2) = bound(coef_v), bound(-coef_v)
            cons += c1 + c2
        cons += [v + up_v <= v_hi[t], v - lo_v >= v_lo[t]]
        for j, rating in (thermal or {}).items():
            below = path[j - 1]  # 1 at the nodes below line j
            for k in range(8):
                c, sn = np.cos(2 * np.pi * k / 8), np.sin(2 * np.pi * k / 8)
                margin: Any = 0.0
                if form is not None:  # P's error: -sum of the PV errors below, + the rule's
                    share = cp.reshape(below[rule_nodes] @ alpha, (1, 1), order="C")
                    coef = c * (-below[pv_nodes][:, None] + ones_r @ share)  # (R, 1)
                    margin, c3 = bound(coef)
                    cons += c3
                cons.append(c * pl[j - 1] + sn * ql[j - 1] + margin
                            <= rating * np.cos(np.pi / 8))
        rows, step_cost = unit_rows(cp, config, data, sets, t, pg=pg, qg=qg, alpha=alpha,
                                    p0=p0, pb=pb, soc=soc, soc_prev=soc_prev, curt=curt,
                                    feedback=feedback, bound=bound)
        cons += rows
        cost = cost + step_cost
        soc_prev = soc
        if k == 0:
            # the model's generators: the DGs, then the curtailment units (output -curt)
            first = {"pg": cp.hstack([pg, -curt]) if c_n else pg,
                     "qg": cp.hstack([qg, np.zeros(c_n)]) if c_n else qg,
                     "alpha": alpha, "p0": p0, "q0": q0, "pb": pb, "soc": soc}
    for name, value in (fix_first or {}).items():
        cons.append(first[name] == np.asarray(value, dtype=float))
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=cp.HIGHS)
    if prob.status != "optimal":
        raise RuntimeError(f"cvxpy reference, period t0 = {t0}: status {prob.status}")
    return ReferenceResult(
        objective=float(prob.value),
        first={name: np.atleast_1d(np.asarray(var.value, dtype=float))
               for name, var in first.items()},
    )
