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

from wdrmpc.evaluation import _unbalance as _ub

if TYPE_CHECKING:
    from wdrmpc.data import ScenarioData
    from wdrmpc.mpc import Stage2Spec
    from wdrmpc.simulation import ClosedLoop

__all__ = [
    "DIAGNOSTICS",
    "FAMILIES",
    "families",
    "Realisations",
    "Reliability",
    "evaluate",
    "clean_pairs",
    "fast_violations",
    "in_sample_joint",
    "joint_failures",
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


def families(spec: object) -> tuple[str, ...]:
    """:data:`FAMILIES`, and ``voltage_unbalance`` on a three-phase feeder with unbalance
    rows (:class:`~wdrmpc.mpc.PhaseSpec`)."""
    return (*FAMILIES, "voltage_unbalance") if _ub.unbalance_nodes(spec).size else FAMILIES


def joint_families(spec: Stage2Spec) -> tuple[str, ...]:
    """The families whose violations count in ``joint``: every configured limit."""
    lo = float(spec.substation_p_min_mw)
    hi = float(spec.substation_p_max_mw)
    if np.isfinite(lo) or np.isfinite(hi):
        return (*families(spec), "substation")
    return families(spec)


@dataclass(frozen=True, eq=False)
class Realisations:
    """Realised trajectories of ``n`` test realisations (arrays lead with the test axis)."""

    soc: np.ndarray  # (n, Tl, S): SoC at the end of each slot
    pb: np.ndarray  # (n, Tl, S)
    pg: np.ndarray  # (n, Tl, G)
    v: np.ndarray  # (n, Tl, n_nodes)
    p_inj: np.ndarray  # (n, Tl, n_nodes) realised net active injections (MW)
    p0: np.ndarray  # (n, Tl) realised substation import (MW)
    #: (n, Tl, G) realised lower limit of each generator: a PV curtailment unit cannot
    #: curtail more than the PV unit produces, ``-max(forecast + xi, 0)``
    pg_min: np.ndarray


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
    #: per family and ``joint``: the share of realisations violating it in each applied
    #: slot (the SoC at the slot's end), ``(Tl,)`` each
    per_slot: dict[str, np.ndarray] | None = None

    def as_dict(self) -> dict[str, object]:
        """Plain-data form for ``summary.json``."""
        out: dict[str, object] = {
            **{k: float(v) for k, v in self.rates.items()},
            "ci95": {k: float(v) for k, v in self.ci95.items()},
            "max_violation": {k: float(v) for k, v in self.max_violation.items()},
            "n_tests": self.n_tests,
            "n_rounds": self.n_rounds,
        }
        if self.per_slot is not None:
            out["violated_per_slot"] = {k: [float(x) for x in v]
                                        for k, v in self.per_slot.items()}
        return out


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
    # one BLAS product per term over the units' columns: (n Tl, units) @ (units, nodes)
    def times(x: np.ndarray, nodes: np.ndarray) -> np.ndarray:
        flat = np.ascontiguousarray(x).reshape(n * tl, x.shape[-1])
        out: np.ndarray = (flat @ spec.sensitivity_to(nodes).T).reshape(n, tl, -1)
        return out

    v = times(xi, spec.pv_nodes)
    v -= times(s[:, :, None] * alpha[None], spec.rule_nodes)
    if spec.station_nodes.size:
        v -= times(fb, spec.station_nodes)
    v += v_nom[None]
    p_inj = _injections(loop, xi, fb, alpha, s)
    p0 = loop.p0[None] - (1.0 - alpha[None, :, : pg.shape[1]].sum(axis=2)) * s + fb.sum(axis=2)
    lo = np.broadcast_to(spec.gen_limits()[0][:tl], pg_real.shape).copy()
    cut = spec.curtail_pv
    if cut.size:
        lo[:, :, spec.n_dg:] = -np.maximum(spec.pv_forecast_mw[None, :tl, cut] + xi[:, :, cut],
                                           0.0)
    return Realisations(soc=soc, pb=pb, pg=pg_real, v=v, p_inj=p_inj, p0=p0, pg_min=lo)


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
        "generator": over(real.pg, real.pg_min, spec.gen_limits()[1][: real.pg.shape[1]]),
        "substation": over(real.p0, spec.substation_p_min_mw, spec.substation_p_max_mw),
        **_ub.voltage_families(spec, real.v, over),
    }


def _test_days(data: ScenarioData, rng: np.random.Generator, n: int) -> np.ndarray:
    """The test-day index of each of ``n`` realisations, drawn exactly as
    :meth:`~wdrmpc.data.ScenarioData.sample_pv_errors_test` draws them (same stream:
    ``sample_pv_errors_test(rng, n) == pv_errors_test[_test_days(rng, n)]``, tested), so
    that :func:`evaluate` never materialises the ``(n, H, R)`` errors."""
    out: np.ndarray = rng.integers(0, np.asarray(data.pv_errors_test).shape[0], size=int(n))
    return out


@dataclass(frozen=True, eq=False)
class _Fold:
    """PV units whose errors are proportional folded into one feature per class.

    ``xi[..., r] = weight[r] * xi[..., refs[cls[r]]]`` on every row of the errors the fold
    was found on (within ``_FOLD_RTOL`` of the column's largest entry); units with an
    all-zero error column have weight 0.
    """

    refs: np.ndarray  # (P,) representative unit of each class
    cls: np.ndarray  # (R,) class of each unit
    weight: np.ndarray  # (R,)

    def matrix(self) -> np.ndarray:
        """``(R, P)``: ``xi @ matrix() ~= xi[..., refs] `` expanded to every unit."""
        out = np.zeros((self.cls.size, self.refs.size))
        out[np.arange(self.cls.size), self.cls] = self.weight
        return out


#: Two error columns fold into one when they are proportional to within this share of
#: the column's largest entry on every row (float rounding of ``rating * per-unit`` is
#: 1e-16; the voltage error of folding is below ``_FOLD_RTOL * |M| * |xi|``).
_FOLD_RTOL = 1e-12


def _fold(x: np.ndarray) -> _Fold:
    """Find the classes of proportional units of errors ``x`` ``(N, T, R)`` (days or
    realisations, slots, units), in blocks of realisations (three passes over ``x``)."""
    n, r = x.shape[0], x.shape[2]
    step = max(1, (1 << 22) // max(x.shape[1] * r, 1))
    blocks = [slice(a, min(n, a + step)) for a in range(0, n, step)]
    # along a random direction, proportional units have equal |projection| / norm
    g = np.random.default_rng(0x5EED).standard_normal(x.shape[:2])
    peak, proj, norm2 = np.zeros(r), np.zeros(r), np.zeros(r)
    for blk in blocks:
        xb = x[blk]
        np.maximum(peak, np.abs(xb).max(axis=(0, 1), initial=0.0), out=peak)
        proj += np.einsum("ntr,nt->r", xb, g[blk])
        norm2 += np.einsum("ntr,ntr->r", xb, xb)
    cls = np.zeros(r, dtype=np.int64)
    weight = np.zeros(r)
    live = np.flatnonzero(peak > 0)
    if live.size == 0:  # no unit has an error: one (zero) feature keeps the shapes simple
        return _Fold(refs=np.zeros(min(r, 1), dtype=np.int64), cls=cls, weight=weight)
    key = np.abs(proj[live]) / np.sqrt(norm2[live])
    order = np.argsort(key, kind="stable")
    cut = np.flatnonzero(np.diff(key[order]) > 1e-9 * (1.0 + key[order][1:]))
    ref_of = np.empty(r, dtype=np.int64)
    runs = np.split(live[order], cut + 1)
    refs = np.array([run[np.argmax(peak[run])] for run in runs], dtype=np.int64)
    for k, run in enumerate(runs):
        ref_of[run] = refs[k]
        cls[run] = k
    ref_of_live = ref_of[live]
    dot = np.zeros(live.size)
    every = live.size == r
    for blk in blocks:
        xb = x[blk] if every else x[blk][:, :, live]
        dot += np.einsum("ntr,ntr->r", xb, np.take(x[blk], ref_of_live, axis=2))
    c = dot / norm2[ref_of_live]
    c[live == ref_of_live] = 1.0
    resid = np.zeros(live.size)
    for blk in blocks:
        xb = np.array(x[blk]) if every else x[blk][:, :, live]
        xb -= np.take(x[blk], ref_of_live, axis=2) * c
        np.maximum(resid, np.abs(xb).max(axis=(0, 1), initial=0.0), out=resid)
    ok = (resid <= _FOLD_RTOL * peak[live]) | (live == ref_of_live)
    weight[live[ok]] = c[ok]
    bad = live[~ok]
    if bad.size == 0:
        return _Fold(refs=refs, cls=cls, weight=weight)
    # units proportional to nothing they were sorted next to: fold them among themselves
    sub = _fold(np.take(x, bad, axis=2))
    cls[bad] = sub.cls + refs.size
    weight[bad] = sub.weight
    return _Fold(refs=np.concatenate([refs, bad[sub.refs]]), cls=cls, weight=weight)


@dataclass(frozen=True, eq=False)
class _VoltageGroups:
    """Non-root nodes grouped by identical rows of ``[M_res F | M_rule | M_st]``.

    Nodes of one group have the same voltage deviation in every realisation, so only the
    highest and lowest nominal voltage of each group and slot can be the worst.
    """

    w_res: np.ndarray  # (G, P) folded PV sensitivity
    w_rule: np.ndarray  # (G, A)
    w_st: np.ndarray  # (G, S)
    v_hi: np.ndarray  # (Tl, G) highest nominal voltage of the group per slot
    v_lo: np.ndarray  # (Tl, G)
    label: np.ndarray  # (L,) group of each non-root node
    unbalance: np.ndarray | None = None  # (G,) whether a group is of unbalance nodes

    @property
    def n_groups(self) -> int:
        return int(self.w_res.shape[0])


def _voltage_groups(loop: ClosedLoop, fold: _Fold) -> _VoltageGroups:
    spec = loop.spec
    tl = loop.pg.shape[0]
    m_res = spec.sensitivity_to(spec.pv_nodes)[1:] @ fold.matrix()  # (L, P)
    m_rule = spec.sensitivity_to(spec.rule_nodes)[1:]
    m_st = spec.sensitivity_to(spec.station_nodes)[1:]
    rows = np.hstack([m_res, m_rule, m_st])
    kind = np.isin(np.arange(1, rows.shape[0] + 1), _ub.unbalance_nodes(spec))
    if kind.any():  # three phases: an unbalance node never groups with a voltage node
        rows = np.hstack([rows, kind[:, None]])
    if rows.shape[0] == 0:
        label = np.zeros(0, dtype=np.int64)
        first = np.zeros(0, dtype=np.int64)
    else:
        _, first, label = np.unique(rows, axis=0, return_index=True, return_inverse=True)
        label = label.reshape(-1)
    g = first.size
    v = np.asarray(loop.v, dtype=float)[:tl, 1:]
    v_hi = np.full((tl, g), -np.inf)
    v_lo = np.full((tl, g), np.inf)
    np.maximum.at(v_hi.T, label, v.T)
    np.minimum.at(v_lo.T, label, v.T)
    return _VoltageGroups(w_res=m_res[first], w_rule=m_rule[first], w_st=m_st[first],
                          v_hi=v_hi, v_lo=v_lo, label=label, unbalance=kind[first])


#: A group whose bound over the chunk keeps it this far (p.u.) inside both limits cannot
#: violate (float rounding of the bound is ~1e-16) and is skipped.
_SKIP_PU = 1e-9
#: Elements of one block of group voltages ``(groups, realisations)``.
_BLOCK = 1 << 21


def fast_violations(
    loop: ClosedLoop, w: np.ndarray, xi: np.ndarray, *, chunk: int = 16384,
    day_of: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """:func:`violations` of :func:`realise` without materialising the realisations.

    ``xi`` is ``(n, >=Tl, R)``, one PV error sequence per realisation; or, with
    ``day_of`` ``(n,)``, ``(D, >=Tl, R)`` days of which realisation ``i`` has day
    ``day_of[i]`` (what :func:`evaluate` passes: the test days and the drawn indices).

    The same affine model, slot by slot, with the realisation axis last (contiguous),
    reduced exactly for large networks (docs/performance.md, "Evaluation and AC check at scale"):

    * PV units whose errors are proportional on every given row (units sharing a profile:
      ``rating * the same per-unit error``; found by testing, not assumed) are one
      feature, their sensitivity columns summed with the ratios as weights;
    * non-root nodes with identical rows of ``[M_res F | M_rule | M_st]`` have identical
      deviations: each group keeps its highest and lowest nominal voltage per slot;
    * a group whose deviation, bounded over the chunk's realisations feature by feature,
      cannot bring it within ``1e-9`` p.u. of a limit is skipped (it adds 0).

    Equal to the plain form to float rounding (tested); working memory about
    ``8 * chunk * Tl * (P + S + 2)`` bytes plus blocks of ``2**21`` group voltages.
    """
    if chunk < 1:
        raise ValueError(f"chunk = {chunk} must be >= 1")
    tl = loop.pg.shape[0]
    xi = np.asarray(xi, dtype=float)[:, :tl]
    if day_of is None:
        xi, day_of = _distinct(xi)
    fold = _fold(xi)
    groups = _voltage_groups(loop, fold)
    return _violations(loop, w, xi, day_of, fold, groups, chunk)


def _distinct(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(days, day_of)`` with ``xi == days[day_of]`` exactly: the distinct error sequences
    (realisations drawn from a set of test days repeat them)."""
    n = xi.shape[0]
    if n == 0:
        return xi, np.zeros(0, dtype=np.int64)
    g = np.random.default_rng(0xDA7).standard_normal(xi.shape[1:])
    key = np.einsum("ntr,tr->n", xi, g)
    _, first, day_of = np.unique(key, return_index=True, return_inverse=True)
    day_of = day_of.reshape(-1)
    days = xi[first]
    step = max(1, (1 << 22) // max(xi[0].size, 1))
    same = np.concatenate([(xi[a:a + step] == days[day_of[a:a + step]]).all(axis=(1, 2))
                           for a in range(0, n, step)])
    if not same.all():  # equal keys of different sequences: those become days of their own
        odd = np.flatnonzero(~same)
        day_of[odd] = first.size + np.arange(odd.size)
        days = np.concatenate([days, xi[odd]])
    return days, day_of


def _violations(
    loop: ClosedLoop, w: np.ndarray, xi: np.ndarray, day_of: np.ndarray | None,
    fold: _Fold, groups: _VoltageGroups, chunk: int,
    per_slot: dict[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """Largest violation of each family per realisation; with ``per_slot`` (family and
    ``joint`` -> ``(Tl,)`` counts), also add the realisations violating it in each slot."""
    spec = loop.spec
    stage1 = loop.stage1
    cfg = loop.config
    pg, alpha = loop.pg, loop.alpha
    pb_nom, soc_nom, p0_nom = loop.pb, loop.soc, loop.p0
    tl, n_gen = pg.shape
    w = np.asarray(w, dtype=float)[:, :tl]
    n = w.shape[0]
    xi = np.asarray(xi, dtype=float)[:, :tl]
    # per row of xi (a day, or a realisation): the folded features and 1^T xi
    u_rows = xi[:, :, fold.refs]  # (D, Tl, P)
    s_rows = xi.sum(axis=2)  # (D, Tl)
    rows = np.arange(n) if day_of is None else np.asarray(day_of, dtype=np.int64)
    if rows.shape != (n,):
        raise ValueError(f"day_of has shape {rows.shape}; expected ({n},)")
    st = cfg.stations
    col = lambda x: np.asarray(x, dtype=float).reshape(-1, 1)  # noqa: E731
    lo_soc = col([x.soc_min_mwh for x in st])
    hi_soc = col([x.capacity_mwh for x in st])
    p_ch = col([x.p_charge_max_mw for x in st])
    p_dch = col([x.p_discharge_max_mw for x in st])
    a_cl = col(stage1.a_cl)
    gain = col(stage1.gain)
    g_lims = spec.gen_limits()
    g_lo_all, g_hi_all = g_lims[0][:tl], g_lims[1][:tl]  # (Tl, G)
    cut, n_dg = spec.curtail_pv, spec.n_dg
    pv_f = spec.pv_forecast_mw[:tl]
    n_p, n_st = fold.refs.size, w.shape[2]
    # dV of a group = [W_res, -W_rule alpha(t), -W_st] @ [u; s; K e], per slot
    weights = [np.hstack([groups.w_res, -(groups.w_rule @ alpha[t])[:, None], -groups.w_st])
               for t in range(tl)]
    up = groups.v_hi - spec.v_max_pu  # (Tl, G): violation above = up + dV
    dn = spec.v_min_pu - groups.v_lo  # below = dn - dV
    share0 = 1.0 - alpha[:, :n_gen].sum(axis=1)  # substation's share of 1^T xi per slot
    out = {k: np.zeros(n) for k in (*families(spec), *DIAGNOSTICS)}
    kinds = _ub.group_kinds(groups.unbalance)  # per family: "voltage" (and "..._unbalance")
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        c = b - a
        idx = rows[a:b]
        w_c = np.ascontiguousarray(w[a:b].transpose(1, 2, 0))  # (Tl, S, c)
        feats = np.empty((tl, n_p + 1 + n_st, c))  # [u; s; K e] per slot
        feats[:, :n_p] = u_rows[idx].transpose(1, 2, 0)
        feats[:, n_p] = s_rows[idx].T
        e = np.zeros((n_st, c))
        o = {k: v[a:b] for k, v in out.items()}  # views: written in place
        for t in range(tl):
            fb = feats[t, n_p + 1:]
            np.multiply(gain, e, out=fb)  # K e(t)
            s = feats[t, n_p]
            pb = pb_nom[t][:, None] + fb
            slot = {"charging_power": np.maximum(-p_dch - pb, pb - p_ch).max(axis=0,
                                                                            initial=0.0)}
            e = a_cl * e + w_c[t]
            soc = soc_nom[t + 1][:, None] + e
            slot["soc"] = np.maximum(lo_soc - soc, soc - hi_soc).max(axis=0, initial=0.0)
            pg_t = pg[t][:, None] - alpha[t, :n_gen][:, None] * s
            g_lo = np.broadcast_to(g_lo_all[t][:, None], pg_t.shape)
            if cut.size:  # a curtailment unit curtails at most what its PV unit produces
                g_lo = g_lo.copy()
                g_lo[n_dg:] = -np.maximum(pv_f[t, cut][:, None] + xi[idx, t][:, cut].T, 0.0)
            slot["generator"] = np.maximum(g_lo - pg_t, pg_t - g_hi_all[t][:, None]).max(
                axis=0, initial=0.0)
            p0_t = p0_nom[t] - share0[t] * s + fb.sum(axis=0)
            slot["substation"] = np.maximum(spec.substation_p_min_mw - p0_t,
                                            p0_t - spec.substation_p_max_mw)
            for fam, g in kinds:
                slot[fam] = np.zeros(c)
                _voltage_slot(weights[t][g], up[t][g], dn[t][g], feats[t], slot[fam])
            if len(kinds) > 1:  # the unbalance nodes read it scaled (mpc.PhaseSpec)
                slot["voltage_unbalance"] /= _ub.unbalance_scale(spec)
            for k, amount in slot.items():
                np.maximum(o[k], amount, out=o[k])
            if per_slot is not None:
                _count_slot(per_slot, slot, t, joint_families(spec))
    return {k: np.maximum(v, 0.0) for k, v in out.items()}


def _count_slot(per_slot: dict[str, np.ndarray], slot: dict[str, np.ndarray], t: int,
                in_joint: tuple[str, ...]) -> None:
    """Add the realisations violating each family (and any joint one) in slot ``t``."""
    joint = None
    for k, amount in slot.items():
        bad = amount > _TOL
        per_slot[k][t] += int(bad.sum())
        if k in in_joint:
            joint = bad if joint is None else joint | bad
    if joint is not None:
        per_slot["joint"][t] += int(joint.sum())


def _voltage_slot(wt: np.ndarray, up: np.ndarray, dn: np.ndarray, f: np.ndarray,
                  worst: np.ndarray) -> None:
    """``worst = max(worst, max_g max(up_g + dV_g, dn_g - dV_g))`` over groups that can
    reach a limit; ``dV = wt @ f``."""
    if wt.shape[0] == 0:
        return
    f_hi = f.max(axis=1)
    f_lo = f.min(axis=1)
    a, b = wt * f_hi, wt * f_lo
    dv_hi = np.maximum(a, b).sum(axis=1)
    dv_lo = np.minimum(a, b).sum(axis=1)
    live = np.flatnonzero((up + dv_hi > -_SKIP_PU) | (dn - dv_lo > -_SKIP_PU))
    step = max(1, _BLOCK // max(f.shape[1], 1))
    for k in range(0, live.size, step):
        sel = live[k:k + step]
        dv = wt[sel] @ f  # (g, c)
        hi = dv + up[sel, None]
        np.subtract(dn[sel, None], dv, out=dv)
        np.maximum(hi, dv, out=hi)
        np.maximum(worst, hi.max(axis=0), out=worst)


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
    in_joint = joint_families(loop.spec)
    # the PV errors of a test are one of the held-out days: fold and group once, on them
    tl = loop.pg.shape[0]
    days = np.asarray(data.pv_errors_test, dtype=float)[:, :tl]
    fold = _fold(days)
    groups = _voltage_groups(loop, fold)
    fams = families(loop.spec)
    per_round: dict[str, list[float]] = {k: [] for k in ("joint", *fams, *DIAGNOSTICS)}
    worst = dict.fromkeys((*fams, *DIAGNOSTICS), 0.0)
    per_slot = {k: np.zeros(tl, dtype=np.int64) for k in per_round}
    for _ in range(rounds):
        ok = {k: 0 for k in per_round}
        done = 0
        while done < tests:
            n = min(chunk, tests - done)
            w = data.disturbance_model.sample(rng, n)
            day_of = _test_days(data, rng, n)
            viol = _violations(loop, w, days, day_of, fold, groups, 16384, per_slot)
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
    for k in ("generator", "voltage", "substation", "voltage_unbalance"):
        if k in n_eff:
            n_eff[k] = min(n_total, n_days)
    ci = {k: float(1.96 * np.sqrt(max(r * (1 - r), 0.0) / n_eff[k])) for k, r in rates.items()}
    ci["joint"] = max(ci["joint"], ci["generator"], ci["voltage"],
                      ci.get("voltage_unbalance", 0.0))
    if rounds > 1:
        for k, v in arrays.items():
            ci[k] = max(ci[k], float(1.96 * v.std(ddof=1) / np.sqrt(rounds)))
    return Reliability(rates=rates, ci95=ci, per_round=arrays, max_violation=worst,
                       n_tests=tests, n_rounds=rounds,
                       per_slot={k: v / n_total for k, v in per_slot.items()})


def joint_failures(loop: ClosedLoop, w: np.ndarray, xi: np.ndarray, *,
                   day_of: np.ndarray | None = None) -> np.ndarray:
    """``(n,)`` whether each realisation violates any limit counted in ``joint``
    (:func:`fast_violations`, same arguments)."""
    viol = fast_violations(loop, w, xi, day_of=day_of)
    bad = np.zeros(np.asarray(w).shape[0], dtype=bool)
    for k in joint_families(loop.spec):
        bad |= viol[k] > _TOL
    return bad


def clean_pairs(loop: ClosedLoop, xi_days: np.ndarray, w: np.ndarray) -> tuple[int, int]:
    """(pairs with no joint violation, pairs) over every (day, sequence) pair."""
    n_d, n_w = xi_days.shape[0], w.shape[0]
    # pair i has day i // n_w: the days are passed once, not repeated per sequence
    bad = joint_failures(loop, np.tile(w, (n_d, 1, 1)), xi_days,
                         day_of=np.repeat(np.arange(n_d), n_w))
    return int((~bad).sum()), int(bad.size)


def in_sample_joint(loop: ClosedLoop, data: ScenarioData, max_sequences: int = 500) -> float:
    """Joint reliability of the plan on its own training data (every day x sequence)."""
    w = np.asarray(data.disturbances_train)[:max_sequences]
    ok, n = clean_pairs(loop, np.asarray(data.pv_errors_train), w)
    return ok / n
