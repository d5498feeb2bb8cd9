"""Out-of-sample reliability of a closed-loop run, vectorised over test realisations.

A test realisation is a fresh disturbance sequence ``w`` from the true generator and
a day of PV forecast errors ``xi`` from the held-out test set. Because the nominal
trajectory does not depend on the realisation (FORMULATION section 7), every
realised quantity is an affine function of ``(w, xi)``:

* ``e(t+1) = a_cl e(t) + w(t)``, realised SoC ``z(t+1) + e(t+1)``,
* realised battery power ``v(t) + K e(t)``,
* realised DG output ``P^G_g(t) - alpha_g(t) 1^T xi(t)``,
* realised voltage ``V(t) + M[:, res] xi(t) - M[:, rule] alpha(t) 1^T xi(t) - M[:, st] K e(t)``
  (the feedback ``K e`` changes the station's draw from the grid; the substation
  balances it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from wdrmpc.data import ScenarioData
    from wdrmpc.simulation import ClosedLoop

__all__ = [
    "DIAGNOSTICS",
    "FAMILIES",
    "Realisations",
    "Reliability",
    "evaluate",
    "fast_violations",
    "joint_families",
    "realise",
    "violations",
]

FAMILIES = ("soc", "charging_power", "generator", "voltage")
#: The substation import: the slack bus, which balances the battery feedback ``K e``; the
#: plan keeps its limits with a margin over the feedback's tube
#: (:func:`wdrmpc.simulation.feedback_margins`). Part of ``joint`` whenever one of its
#: limits is finite (:func:`joint_families`), reported on its own otherwise.
DIAGNOSTICS = ("substation",)
_TOL = 1e-7


def joint_families(spec: object) -> tuple[str, ...]:
    """The families whose violations count in ``joint``: every configured limit."""
    lo = float(spec.substation_p_min_mw)  # type: ignore[attr-defined]
    hi = float(spec.substation_p_max_mw)  # type: ignore[attr-defined]
    if np.isfinite(lo) or np.isfinite(hi):
        return (*FAMILIES, "substation")
    return FAMILIES


@dataclass(frozen=True, eq=False)
class Realisations:
    """Realised trajectories of ``n`` test realisations (arrays lead with the test axis)."""

    soc: np.ndarray  # (n, Tl, S): SoC at the end of each slot
    pb: np.ndarray  # (n, Tl, S)
    pg: np.ndarray  # (n, Tl, G)
    v: np.ndarray  # (n, Tl, n_nodes)
    p_inj: np.ndarray  # (n, Tl, n_nodes) realised net active injections (MW)
    p0: np.ndarray  # (n, Tl) realised substation import (MW)


@dataclass(frozen=True, eq=False)
class Reliability:
    """Joint and per-constraint-family reliability (share of tests with no violation).

    ``rates`` maps ``joint`` and each family to the mean over rounds; ``ci95`` to the
    half-width of a 95 % interval (binomial with the effective sample size, see
    :func:`evaluate`); ``max_violation`` to the largest violation seen (MWh, MW, MW,
    p.u.). ``substation`` (realised import within its limits) is reported but not part
    of ``joint`` (see :data:`DIAGNOSTICS`).
    """

    rates: dict[str, float]
    ci95: dict[str, float]
    per_round: dict[str, np.ndarray]
    max_violation: dict[str, float]
    n_tests: int
    n_rounds: int

    def as_dict(self) -> dict[str, object]:
        """Plain-data form for ``summary.json``."""
        return {
            **{k: float(v) for k, v in self.rates.items()},
            "ci95": {k: float(v) for k, v in self.ci95.items()},
            "max_violation": {k: float(v) for k, v in self.max_violation.items()},
            "n_tests": self.n_tests,
            "n_rounds": self.n_rounds,
        }


def realise(loop: ClosedLoop, w: np.ndarray, xi: np.ndarray) -> Realisations:
    """Realised trajectories under disturbances ``w`` (n, >=Tl, S) and PV errors ``xi``.

    ``xi`` has shape (n, >=Tl, R); arrays are cut to the run's Tl periods.
    """
    spec = loop.spec
    stage1 = loop.stage1
    pg, alpha, v_nom = loop.pg, loop.alpha, loop.v
    pb_nom, soc_nom = loop.pb, loop.soc
    tl = pg.shape[0]
    w = np.asarray(w, dtype=float)[:, :tl]
    xi = np.asarray(xi, dtype=float)[:, :tl]
    n = w.shape[0]
    a_cl = np.asarray(stage1.a_cl)
    gain = np.asarray(stage1.gain)
    e = np.zeros((n, tl + 1, w.shape[2]))
    for t in range(tl):
        e[:, t + 1] = a_cl * e[:, t] + w[:, t]
    soc = soc_nom[None, 1:] + e[:, 1:]
    fb = gain * e[:, :-1]  # K e(t), (n, Tl, S)
    pb = pb_nom[None] + fb
    s = xi.sum(axis=2)  # (n, Tl)
    pg_real = pg[None] - alpha[None, :, : pg.shape[1]] * s[:, :, None]
    dv = np.einsum("kr,ntr->ntk", spec.sensitivity_to(spec.pv_nodes), xi)
    m_rule = spec.sensitivity_to(spec.rule_nodes)  # (n_nodes, A)
    dv -= np.einsum("ka,ta,nt->ntk", m_rule, alpha, s)
    if spec.station_nodes.size:
        dv -= np.einsum("ks,nts->ntk", spec.sensitivity_to(spec.station_nodes), fb)
    v = v_nom[None] + dv
    p_inj = _injections(loop, xi, fb, alpha, s)
    p0 = loop.p0[None] - (1.0 - alpha[None, :, : pg.shape[1]].sum(axis=2)) * s + fb.sum(axis=2)
    return Realisations(soc=soc, pb=pb, pg=pg_real, v=v, p_inj=p_inj, p0=p0)


def _injections(
    loop: ClosedLoop, xi: np.ndarray, fb: np.ndarray, alpha: np.ndarray, s: np.ndarray
) -> np.ndarray:
    spec = loop.spec
    pg, pb = loop.pg, loop.pb
    tl = pg.shape[0]
    n = xi.shape[0]
    base = -spec.load_p_mw[:tl]  # (Tl, nodes)
    np.add.at(base.T, spec.gen_nodes, pg.T)
    np.add.at(base.T, spec.pv_nodes, spec.pv_forecast_mw[:tl].T)
    np.subtract.at(base.T, spec.station_nodes, (spec.ev_demand_pred_mw[:tl] + pb).T)
    out = np.broadcast_to(base, (n, *base.shape)).copy()
    out[:, :, spec.pv_nodes] += xi
    g = spec.gen_nodes.size
    out[:, :, spec.gen_nodes] -= alpha[None, :, :g] * s[:, :, None]
    out[:, :, spec.station_nodes] -= fb
    return out


def violations(loop: ClosedLoop, real: Realisations) -> dict[str, np.ndarray]:
    """Largest violation per test and family over the run (0 where none), shape (n,)."""
    cfg = loop.config
    spec = loop.spec
    st = cfg.stations
    lo_soc = np.array([s.soc_min_mwh for s in st])
    hi_soc = np.array([s.capacity_mwh for s in st])
    p_ch = np.array([s.p_charge_max_mw for s in st])
    p_dch = np.array([s.p_discharge_max_mw for s in st])

    def over(x: np.ndarray, lo: np.ndarray | float, hi: np.ndarray | float) -> np.ndarray:
        amount = np.maximum(np.maximum(lo - x, x - hi), 0.0)
        out: np.ndarray = amount.reshape(amount.shape[0], -1).max(axis=1, initial=0.0)
        return out

    return {
        "soc": over(real.soc, lo_soc, hi_soc),
        "charging_power": over(real.pb, -p_dch, p_ch),
        "generator": over(real.pg, spec.gen_p_min_mw, spec.gen_p_max_mw),
        "substation": over(real.p0, spec.substation_p_min_mw, spec.substation_p_max_mw),
        "voltage": over(real.v[:, :, 1:], spec.v_min_pu, spec.v_max_pu),
    }


def fast_violations(
    loop: ClosedLoop, w: np.ndarray, xi: np.ndarray, *, chunk: int = 16384
) -> dict[str, np.ndarray]:
    """:func:`violations` of :func:`realise` without materialising the realisations.

    The same affine model evaluated slot by slot with one small matrix product per slot
    for the voltages; equal to the plain form (tested) and what :func:`evaluate` uses.
    Arrays hold the realisation axis last (contiguous), so every operation streams along
    it and the reductions over nodes and stations combine whole rows: 5000 realisations
    of the default run took 8.6 ms against 24.9 ms with the realisations first, in one
    run (docs/performance.md). ``chunk`` bounds the working memory (about
    ``8 * chunk * (nodes + Tl * (R + S + 1))`` bytes); smaller chunks were slower.
    """
    if chunk < 1:
        raise ValueError(f"chunk = {chunk} must be >= 1")
    spec = loop.spec
    stage1 = loop.stage1
    cfg = loop.config
    pg, alpha, v_nom = loop.pg, loop.alpha, loop.v
    pb_nom, soc_nom, p0_nom = loop.pb, loop.soc, loop.p0
    tl, n_gen = pg.shape
    w = np.asarray(w, dtype=float)[:, :tl]
    xi = np.asarray(xi, dtype=float)[:, :tl]
    n = w.shape[0]
    st = cfg.stations
    col = lambda x: np.asarray(x, dtype=float).reshape(-1, 1)  # noqa: E731
    lo_soc = col([x.soc_min_mwh for x in st])
    hi_soc = col([x.capacity_mwh for x in st])
    p_ch = col([x.p_charge_max_mw for x in st])
    p_dch = col([x.p_discharge_max_mw for x in st])
    a_cl = col(stage1.a_cl)
    gain = col(stage1.gain)
    g_lo, g_hi = col(spec.gen_p_min_mw), col(spec.gen_p_max_mw)
    m_rule = spec.sensitivity_to(spec.rule_nodes)[1:]  # (L, A), non-root rows
    m_res = spec.sensitivity_to(spec.pv_nodes)[1:]
    m_st = spec.sensitivity_to(spec.station_nodes)[1:]
    # V - V_mid = (V_nom - V_mid) + [M_res, -M_rule alpha, -M_st] @ [xi; s; K e], per slot
    weights = [np.hstack([m_res, -(m_rule @ alpha[t])[:, None], -m_st]) for t in range(tl)]
    v_off = [col(v_nom[t, 1:] - 0.5 * (spec.v_min_pu + spec.v_max_pu)) for t in range(tl)]
    v_half = 0.5 * (spec.v_max_pu - spec.v_min_pu)
    share0 = 1.0 - alpha[:, :n_gen].sum(axis=1)  # substation's share of 1^T xi per slot
    out = {k: np.zeros(n) for k in (*FAMILIES, *DIAGNOSTICS)}
    n_res, n_st = xi.shape[2], w.shape[2]
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        c = b - a
        w_c = np.ascontiguousarray(w[a:b].transpose(1, 2, 0))  # (Tl, S, c)
        feats = np.empty((tl, n_res + 1 + n_st, c))  # [xi; s; K e] per slot
        feats[:, :n_res] = xi[a:b].transpose(1, 2, 0)
        feats[:, n_res] = feats[:, :n_res].sum(axis=1)
        e = np.zeros((n_st, c))
        o = {k: v[a:b] for k, v in out.items()}  # views: written in place
        for t in range(tl):
            fb = feats[t, n_res + 1:]
            np.multiply(gain, e, out=fb)  # K e(t)
            s = feats[t, n_res]
            pb = pb_nom[t][:, None] + fb
            np.maximum(o["charging_power"],
                       np.maximum(-p_dch - pb, pb - p_ch).max(axis=0, initial=0.0),
                       out=o["charging_power"])
            e = a_cl * e + w_c[t]
            soc = soc_nom[t + 1][:, None] + e
            np.maximum(o["soc"], np.maximum(lo_soc - soc, soc - hi_soc).max(axis=0, initial=0.0),
                       out=o["soc"])
            pg_t = pg[t][:, None] - alpha[t, :n_gen][:, None] * s
            gen = np.maximum(g_lo - pg_t, pg_t - g_hi).max(axis=0, initial=0.0)
            np.maximum(o["generator"], gen, out=o["generator"])
            p0_t = p0_nom[t] - share0[t] * s + fb.sum(axis=0)
            np.maximum(o["substation"], np.maximum(spec.substation_p_min_mw - p0_t,
                                                   p0_t - spec.substation_p_max_mw),
                       out=o["substation"])
            v = weights[t] @ feats[t]  # (L, c)
            v += v_off[t]
            np.abs(v, out=v)
            np.maximum(o["voltage"], v.max(axis=0) - v_half, out=o["voltage"])
    return {k: np.maximum(v, 0.0) for k, v in out.items()}


def evaluate(
    loop: ClosedLoop,
    data: ScenarioData,
    *,
    tests: int = 5000,
    rounds: int = 50,
    rng: np.random.Generator,
    chunk: int = 25000,
) -> Reliability:
    """Out-of-sample reliability in ``rounds`` x ``tests`` realisations (default 50 x 5000,
    as the paper).

    The confidence interval is honest about the PV test set: the generator and voltage
    families (and so the joint rate) depend on the PV errors only through the held-out
    test days, which are resampled with replacement, so their binomial interval uses
    ``n_eff = min(tests, number of test days)`` instead of ``tests``, and the joint
    interval is at least as wide as theirs. With several rounds
    the interval across rounds is reported when it is wider.
    """
    in_joint = joint_families(loop.spec)  # type: ignore[attr-defined]
    per_round: dict[str, list[float]] = {k: [] for k in ("joint", *FAMILIES, *DIAGNOSTICS)}
    worst = dict.fromkeys((*FAMILIES, *DIAGNOSTICS), 0.0)
    for _ in range(rounds):
        ok = {k: 0 for k in per_round}
        done = 0
        while done < tests:
            n = min(chunk, tests - done)
            w = data.disturbance_model.sample(rng, n)
            xi = data.sample_pv_errors_test(rng, n)
            viol = fast_violations(loop, w, xi)
            joint = np.zeros(n, dtype=bool)
            for k, amount in viol.items():
                bad = amount > _TOL
                ok[k] += int(n - bad.sum())
                if k in in_joint:
                    joint |= bad
                worst[k] = max(worst[k], float(amount.max(initial=0.0)))
            ok["joint"] += int(n - joint.sum())
            done += n
        for k in per_round:
            per_round[k].append(ok[k] / tests)
    arrays = {k: np.array(v) for k, v in per_round.items()}
    rates = {k: float(v.mean()) for k, v in arrays.items()}
    n_days = int(np.asarray(data.pv_errors_test).shape[0])
    n_total = tests * rounds
    n_eff = {k: n_total for k in per_round}
    for k in ("generator", "voltage", "substation"):
        n_eff[k] = min(n_total, n_days)
    ci = {k: float(1.96 * np.sqrt(max(r * (1 - r), 0.0) / n_eff[k])) for k, r in rates.items()}
    ci["joint"] = max(ci["joint"], ci["generator"], ci["voltage"])
    if rounds > 1:
        for k, v in arrays.items():
            ci[k] = max(ci[k], float(1.96 * v.std(ddof=1) / np.sqrt(rounds)))
    return Reliability(rates=rates, ci95=ci, per_round=arrays, max_violation=worst,
                       n_tests=tests, n_rounds=rounds)
