"""The fast path of the out-of-sample evaluation: the test days' PV errors folded onto
their distinct values per slot, the voltage nodes grouped by equal sensitivity rows, and
the violations counted in blocks without forming every realisation (tested equal to
:func:`~wdrmpc.evaluation.violations` on the plain realisations)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wdrmpc.evaluation._state import device_limits, slot_state
from wdrmpc.families import TOL, Family, Readout, counted_names, network_owner, present

if TYPE_CHECKING:
    from wdrmpc.mpc import Stage2Spec
    from wdrmpc.simulation import ClosedLoop

__all__ = ["fast_violations", "fold_days", "fold_violations", "voltage_groups"]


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


def fold_days(x: np.ndarray) -> _Fold:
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
    sub = fold_days(np.take(x, bad, axis=2))
    cls[bad] = sub.cls + refs.size
    weight[bad] = sub.weight
    return _Fold(refs=np.concatenate([refs, bad[sub.refs]]), cls=cls, weight=weight)


@dataclass(frozen=True, eq=False)
class _VoltageGroups:
    """Non-root nodes grouped by family and identical rows of ``[M_res F | M_rule | M_st]``.

    Nodes of one group have the same voltage deviation in every realisation, so only the
    highest and lowest nominal voltage of each group and slot can be the worst.
    """

    w_res: np.ndarray  # (G, P) folded PV sensitivity
    w_rule: np.ndarray  # (G, A)
    w_st: np.ndarray  # (G, S)
    v_hi: np.ndarray  # (Tl, G) highest nominal voltage of the group per slot
    v_lo: np.ndarray  # (Tl, G)
    label: np.ndarray  # (L,) group of each non-root node
    #: the network families (:attr:`wdrmpc.families.Family.rows`) and the position among
    #: them of each group's family, ``(G,)``
    families: tuple[Family, ...] = ()
    owner: np.ndarray | None = None

    @property
    def n_groups(self) -> int:
        return int(self.w_res.shape[0])


def voltage_groups(loop: ClosedLoop, fold: _Fold) -> _VoltageGroups:
    spec = loop.spec
    tl = loop.pg.shape[0]
    m_res = spec.sensitivity_to(spec.pv_nodes)[1:] @ fold.matrix()  # (L, P)
    m_rule = spec.sensitivity_to(spec.rule_nodes)[1:]
    m_st = spec.sensitivity_to(spec.station_nodes)[1:]
    rows = np.hstack([m_res, m_rule, m_st])
    net, owner = network_owner(spec)
    kind = owner[1:]  # each non-root node's family
    if len(net) > 1:  # a node of one family never groups with another family's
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
                          v_hi=v_hi, v_lo=v_lo, label=label, families=net,
                          owner=kind[first])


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
    fold = fold_days(loop.spec.network_errors(xi))
    groups = voltage_groups(loop, fold)
    return fold_violations(loop, w, xi, day_of, fold, groups, chunk)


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


def _unit_bounds(spec: Stage2Spec, t: int, lo: np.ndarray, hi: np.ndarray, shape: tuple[int, ...],
                 xi_t: np.ndarray, own_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The units' output bounds in slot ``t`` per realisation (``(G, c)``): a curtailment
    unit curtails at most what its PV unit produces (``xi_t``: the errors the network
    sees, ``(c, P)``), and a firm setpoint holds while its unit produces it
    (``c + xi_r >= 0``; ``own_t``: each unit's own error)."""
    g_lo = np.broadcast_to(lo[:, None], shape)
    cut = spec.curtail_pv
    if cut.size:
        g_lo = g_lo.copy()
        g_lo[spec.n_dg:] = -np.maximum(spec.pv_forecast_mw[t, cut][:, None] + xi_t[:, cut].T,
                                       0.0)
    g_hi = np.broadcast_to(hi[:, None], shape)
    if spec.firm_pv.size:
        g_hi = g_hi.copy()
        g_hi[spec.firm_units] = np.minimum(own_t[:, spec.firm_pv].T, 0.0)
    return g_lo, g_hi


def _worst(beyond: np.ndarray, hit: dict[str, np.ndarray] | None, name: str) -> np.ndarray:
    """A family's worst violation per realisation (``beyond``: per element and
    realisation), marking in ``hit`` which elements are violated."""
    if hit is not None:
        hit[name] |= beyond > TOL
    return beyond.max(axis=0, initial=0.0)


def fold_violations(
    loop: ClosedLoop, w: np.ndarray, xi: np.ndarray, day_of: np.ndarray | None,
    fold: _Fold, groups: _VoltageGroups, chunk: int,
    per_slot: dict[str, np.ndarray] | None = None,
    per_element: dict[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """Largest violation of each family per realisation; with ``per_slot`` (family and
    ``joint`` -> ``(Tl,)`` counts), also add the realisations violating it in each slot;
    with ``per_element`` (device family -> ``(E,)`` counts), the realisations in which
    each of its elements is violated in some slot."""
    spec = loop.spec
    stage1 = loop.stage1
    pg, alpha = loop.pg, loop.alpha
    pb_nom, soc_nom, p0_nom = loop.pb, loop.soc, loop.p0
    tl, n_gen = pg.shape
    w = np.asarray(w, dtype=float)[:, :tl]
    n = w.shape[0]
    own = np.asarray(xi, dtype=float)[:, :tl]  # each unit's own error
    xi = spec.network_errors(own)  # the errors the network sees (``fold`` is of these)
    # per row of xi (a day, or a realisation): the folded features and 1^T xi
    u_rows = xi[:, :, fold.refs]  # (D, Tl, P)
    s_rows = xi.sum(axis=2)  # (D, Tl)
    rows = np.arange(n) if day_of is None else np.asarray(day_of, dtype=np.int64)
    if rows.shape != (n,):
        raise ValueError(f"day_of has shape {rows.shape}; expected ({n},)")
    lim = device_limits(loop)
    a_cl = np.asarray(stage1.a_cl, dtype=float).reshape(-1, 1)
    gain = np.asarray(stage1.gain, dtype=float).reshape(-1, 1)
    g_lims = spec.unit_limits()
    g_lo_all, g_hi_all = g_lims[0][:tl], g_lims[1][:tl]  # (Tl, G)
    n_p, n_st = fold.refs.size, w.shape[2]
    # dV of a group = [W_res, -W_rule alpha(t), -W_st] @ [u; s; K e], per slot
    weights = [np.hstack([groups.w_res, -(groups.w_rule @ alpha[t])[:, None], -groups.w_st])
               for t in range(tl)]
    up = groups.v_hi - spec.v_max_pu  # (Tl, G): violation above = up + dV
    dn = spec.v_min_pu - groups.v_lo  # below = dn - dV
    share0 = 1.0 - alpha[:, :n_gen].sum(axis=1)  # substation's share of 1^T xi per slot
    fams = present(spec)
    devices = [f for f in fams if f.rows is None]
    owner = np.zeros(groups.n_groups, dtype=np.int64) if groups.owner is None else groups.owner
    network = [(f, owner == i, f.scale(spec)) for i, f in enumerate(groups.families)
               if f.measure is None]
    measured = [_Measured.of(f, loop, fold) for f in groups.families if f.measure is not None]
    counts = devices + [m.family for m in measured]  # the families counted per element
    in_joint = counted_names(spec)
    out = {f.name: np.zeros(n) for f in fams}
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
        hit = ({f.name: np.zeros((per_element[f.name].size, c), dtype=bool) for f in counts}
               if per_element is not None else None)
        for t in range(tl):
            fb = feats[t, n_p + 1:]
            np.multiply(gain, e, out=fb)  # K e(t)
            s = feats[t, n_p]
            pb = pb_nom[t][:, None] + fb
            e = a_cl * e + w_c[t]
            pg_t = pg[t][:, None] - alpha[t, :n_gen][:, None] * s
            g_lo, g_hi = _unit_bounds(spec, t, g_lo_all[t], g_hi_all[t], pg_t.shape,
                                      xi[idx, t], own[idx, t])
            state = slot_state(lim, soc=soc_nom[t + 1][:, None] + e, pb=pb, pg=pg_t,
                               pg_lo=g_lo, pg_hi=g_hi,
                               p0=p0_nom[t] - share0[t] * s + fb.sum(axis=0))
            slot = {}
            for f in devices:  # per element once: the family's worst, and which count
                beyond = f.element_beyond(state)
                slot[f.name] = _worst(beyond, hit, f.name)
            for f, g, scale in network:
                amount = np.zeros(c)
                _voltage_slot(weights[t][g], up[t][g], dn[t][g], feats[t], amount)
                slot[f.name] = amount / scale if scale != 1.0 else amount
            for m in measured:  # per element: the family's own measure of its rows
                beyond = m.beyond(t, alpha[t], feats[t])
                slot[m.family.name] = _worst(beyond, hit, m.family.name)
            for k, amount in slot.items():
                np.maximum(o[k], amount, out=o[k])
            if per_slot is not None:
                _count_slot(per_slot, slot, t, in_joint)
        if hit is not None and per_element is not None:
            for k, h in hit.items():
                per_element[k] += h.sum(axis=1)
    return {k: np.maximum(v, 0.0) for k, v in out.items()}


@dataclass(frozen=True, eq=False)
class _Measured:
    """A network family that measures its own elements (:attr:`Family.measure`: a branch's
    apparent power from its rows): its rows' readings are formed one by one, not grouped,
    ``v = v_nom + [W_res, -W_rule alpha, -W_st] @ [u; s; K e]``."""

    family: Family
    readout: Readout
    v_nom: np.ndarray  # (Tl, E) the plan's readings
    w_res: np.ndarray  # (E, P) folded
    w_rule: np.ndarray  # (E, A)
    w_st: np.ndarray  # (E, S)

    @classmethod
    def of(cls, fam: Family, loop: ClosedLoop, fold: _Fold) -> _Measured:
        spec = loop.spec
        ro = fam.readout_of(spec)
        assert ro is not None
        rows = ro.nodes
        tl = loop.pg.shape[0]
        return cls(family=fam, readout=ro,
                   v_nom=np.asarray(loop.v, dtype=float)[:tl, rows],
                   w_res=spec.sensitivity_to(spec.pv_nodes)[rows] @ fold.matrix(),
                   w_rule=spec.sensitivity_to(spec.rule_nodes)[rows],
                   w_st=spec.sensitivity_to(spec.station_nodes)[rows])

    def beyond(self, t: int, alpha: np.ndarray, feats: np.ndarray) -> np.ndarray:
        """``(M, c)`` each element's amount beyond its limit in slot ``t``."""
        w = np.hstack([self.w_res, -(self.w_rule @ alpha)[:, None], -self.w_st])
        vals = w @ feats + self.v_nom[t][:, None]
        measure = self.family.measure
        assert measure is not None
        out: np.ndarray = measure(self.readout, vals)
        return out


def _count_slot(per_slot: dict[str, np.ndarray], slot: dict[str, np.ndarray], t: int,
                in_joint: tuple[str, ...]) -> None:
    """Add the realisations violating each family (and any joint one) in slot ``t``."""
    joint = None
    for k, amount in slot.items():
        bad = amount > TOL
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
