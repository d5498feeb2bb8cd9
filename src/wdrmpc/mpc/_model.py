"""The stage-2 MPC problem of one period, built once and updated each period.

Variables per horizon step ``k`` (absolute slot ``t = t0 + k``), in one block:
``pg, qg`` (DGs), ``alpha`` (decision-rule shares), ``p0, q0`` (substation), ``fp,
fq, v`` (decision part of the line flows, and voltages, on the reduced tree), ``uV, dV``
(DR-CVaR margins of the row nodes), ``uG, dG`` (generator margins), ``pb, pb_abs``
(nominal battery power and its magnitude), ``soc`` (nominal SoC at ``t + 1``),
``soc_prev`` (the SoC the step starts from), soft slacks, then the DR unit's auxiliary
variables. Rows per step: the active and reactive power balance of the whole feeder
(LinDistFlow is lossless), the flow balance and the voltage recursion on the reduced
tree, margin rows, ``sum alpha = 1``, SoC dynamics, the link ``soc_prev = soc`` of the
previous step, the tightened SoC set, ``|pb|`` rows, then the DR unit's rows.

The voltage rows are those of :attr:`Stage2Spec.row_nodes`: every non-root node, or the
few whose limits can bind (:func:`wdrmpc.mpc.voltage_rows`). The recursion runs on
:func:`~wdrmpc.mpc.reduced_tree` of the units and the row nodes: the fixed injections
(loads, PV forecast, predicted charging) enter as the constant voltages ``v_const(t)``
(:func:`~wdrmpc.mpc.constant_voltages`), so only the decisions flow through the tree,
and between two kept nodes their flow is constant. With every node kept this is the
LinDistFlow recursion of the whole network; with the screened rows its size follows
the units and the binding rows, not the number of nodes. The plan's voltages of every
node follow from the sensitivities after the solve.

The step blocks form a ring: slot ``t`` lives in block ``t mod Tc``. Moving from
period ``t0`` to ``t0 + 1`` leaves the blocks of slots ``t0+1 .. t0+Tc-1`` untouched;
only the block of the dropped slot ``t0`` is rewritten for slot ``t0 + Tc`` and the
SoC link moves its break to the new first block (by bounds: the first block's link
row is freed and its ``soc_prev`` fixed to the measured SoC). The new numbers are
pushed into the one persistent HiGHS instance with the bulk ``changeCols*`` /
``changeRowsBounds`` calls and ``changeCoeff`` for the changed matrix entries only, so
HiGHS keeps its basis (which is thereby the shifted basis of the previous period) and
re-solves with a few dual simplex iterations.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from wdrmpc._highs import quiet_highs
from wdrmpc.errors import HardInfeasibleError, InfeasibleError
from wdrmpc.mpc._dr import DRTerms, NoDR, StepCols, StepEntries
from wdrmpc.mpc._layout import StepLayout
from wdrmpc.mpc._lp import INF, TemplateLP, Triplets
from wdrmpc.mpc._result import PeriodResult, PeriodStatus, PlanVoltages, describe_violations
from wdrmpc.mpc._rows import balance_loads, constant_voltages
from wdrmpc.mpc._spec import Stage2Spec, cost_parts

__all__ = ["HIGHS_OPTIONS", "Stage2Model"]

#: Above this many changed matrix entries a period reloads the model (with its basis)
#: instead of calling ``changeCoeff`` per entry (3 us each on the projected LP, over
#: 300 us on a per-sample LP with a million entries: its cost grows with the model).
_MAX_COEFF_CHANGES = 2000
#: HiGHS options of every stage-2 solve. Devex pricing for the dual simplex: after the
#: period's matrix changes HiGHS would otherwise recompute the exact dual steepest-edge
#: weights of the whole basis, which costs more than the few iterations of the re-solve
#: (docs/performance.md: 1.8-1.9x faster per period on the 38-bus case with Tc = 16,
#: 2.6-3.5x on the 94-bus case with Tc = 8, measured in one run; same objectives).
HIGHS_OPTIONS: dict[str, bool | int | float | str] = {"simplex_dual_edge_weight_strategy": 1}


class Stage2Model:
    """One persistent HiGHS LP for every period of a run.

    Parameters
    ----------
    spec : the problem data over all absolute slots.
    dr : the DR reformulation unit (:class:`~wdrmpc.mpc.ProjectedDR` or
        :class:`~wdrmpc.mpc.PerSampleDR`), or ``None`` for no margins (the
        deterministic perfect-forecast reference).
    time_limit_s : HiGHS time limit per solve.
    highs_options : HiGHS options set on top of :data:`HIGHS_OPTIONS` and the grid's own
        (:attr:`GridModel.highs_options`; names as in the HiGHS documentation, e.g.
        ``{"simplex_dual_edge_weight_strategy": 2}``).
    max_coeff_changes : above this many changed matrix entries a warm period reloads the
        model with its basis instead of changing each entry (default 2000; ``0``: every
        warm period reloads).
    slot_specs : per absolute slot, the spec whose grid that slot's voltage rows take
        (``grid.regulators = "operate"``: the slot's taps, :mod:`wdrmpc.mpc._taps`): its
        sensitivities are the coefficients of the slot's voltage (and ``m``) rows, its
        fixed injections' voltages and balance their right-hand sides; the same nodes and
        rows as ``spec``, whose bounds, costs and DR unit every slot keeps. A block moved
        to a slot of another spec has those coefficients rewritten (``changeCoeff``).
    """

    def __init__(
        self, spec: Stage2Spec, dr: DRTerms | None, *, time_limit_s: float = 600.0,
        highs_options: dict[str, bool | int | float | str] | None = None,
        max_coeff_changes: int = _MAX_COEFF_CHANGES,
        slot_specs: Sequence[Stage2Spec] | None = None,
    ) -> None:
        import highspy

        t_build = time.perf_counter()
        self.spec = spec
        self._slot_specs = None if slot_specs is None else tuple(slot_specs)
        if self._slot_specs is not None and (
                len(self._slot_specs) < spec.n_slots
                or any(not np.array_equal(s.row_nodes, spec.row_nodes)
                       or s.n_nodes != spec.n_nodes for s in self._slot_specs)):
            raise ValueError("slot_specs needs one spec per slot, each of the spec's nodes "
                             "and voltage rows")
        self.dr: DRTerms = dr if dr is not None else NoDR()
        self.margins = dr is not None
        self.tc = spec.horizon
        keys = np.concatenate([spec.unit_nodes, spec.station_nodes, spec.row_nodes])
        # the nodes with voltage columns: a reduced tree with its flows (LinDistFlow), or
        # the keys alone, their voltages sensitivity rows (LinDist3Flow; mpc._grid)
        self.tree = spec.grid.lp_nodes(keys)
        self.lay = StepLayout(spec, self.dr, self.tree)
        self._sens = PlanVoltages(spec)
        self._row_pos = self.tree.position(spec.row_nodes) - 1  # v column of each row node
        self._volt_at: list[slice] = []  # per block: its voltage rows' decision entries
        self._block_spec: list[Stage2Spec] = [spec] * self.tc
        self._plan_sens: dict[int, PlanVoltages] = {}
        self._sides = (np.ones((spec.n_slots, 2, spec.row_nodes.size), dtype=bool)
                       if spec.voltage_sides is None else np.asarray(spec.voltage_sides, bool))
        trip = Triplets()
        self._build_static(trip)
        self.lp = TemplateLP(self.lay.n_col * self.tc, self.lay.n_row * self.tc, trip)
        self._dr_pos = [self.lp.positions(e.rows, e.cols) for e in self._dr_patterns]
        self._set_static_bounds()
        self._p_rhs, self._q_rhs, self._volt_rhs = self._balance_rhs()
        self._limits = (*spec.unit_limits(), *spec.margin_limits())
        self.highs = quiet_highs()
        self.highs.setOptionValue("output_flag", False)
        self.highs.setOptionValue("time_limit", float(time_limit_s))
        for key, value in {**HIGHS_OPTIONS, **spec.grid.highs_options,
                           **(highs_options or {})}.items():
            if self.highs.setOptionValue(key, value) != highspy.HighsStatus.kOk:
                raise ValueError(f"HiGHS rejected option {key} = {value!r}; see the HiGHS "
                                 "documentation for option names and types")
        self._highspy = highspy
        self._fixed_pos: dict[int, np.ndarray] = {}
        # ring state: slot held by each block (-1: never written), the first block, and
        # whether the numbers inside HiGHS equal the template's (then only diffs are pushed)
        self._block_slot = np.full(self.tc, -1, dtype=np.int64)
        self._first = 0
        self._soft = False
        self._couple_done = False
        self._synced: tuple[np.ndarray, ...] | None = None
        # The per-sample forms reload the model with the previous basis every period (their
        # matrix changes too much for changeCoeff), so a period's solve depends only on its
        # LP and the basis it starts from: a resumed run restores that basis (resume_from)
        # and solves exactly as the uninterrupted one. The incremental forms keep HiGHS's
        # whole state (factors, pricing weights) from period to period instead.
        self.history_free = self.margins and not self.dr.fixed_pattern
        self._resume_basis: tuple[np.ndarray, np.ndarray] | None = None
        self._max_coeff_changes = int(max_coeff_changes)
        self.build_s = time.perf_counter() - t_build

    # ------------------------------------------------------------------ building
    def _step_cols(self, k: int) -> StepCols:
        lay = self.lay
        m = lay.c(k, "m")[self._row_pos] if lay.uses_m else None
        return StepCols(lay.c(k, "alpha"), lay.c(k, "uV"), lay.c(k, "dV"), lay.c(k, "uG"),
                        lay.c(k, "dG"), m)

    def _build_static(self, trip: Triplets) -> None:
        spec, lay, tree = self.spec, self.lay, self.tree
        e = np.arange(1, tree.nodes.size)  # LP node i has voltage (and flow) column i-1
        tpar = tree.parent[e]
        inner = tpar > 0  # the parent is a non-root node (a voltage column)
        self._dr_patterns: list[StepEntries] = []
        for k in range(self.tc):
            c = lambda name, k=k: lay.c(k, name)  # noqa: E731
            r = lambda name, k=k: lay.r(k, name)  # noqa: E731
            # the feeder's balance: p0 + sum pg - sum pb = loads + ev - pv (+ shunts)
            for kind, gen, sub in (("bal_p", "pg", "p0"), ("bal_q", "qg", "q0")):
                row = r(kind)[0]
                trip.add([row], c(sub), 1.0)
                trip.add(np.full(spec.unit_nodes.size, row), c(gen), 1.0)
            if spec.station_nodes.size:
                trip.add(np.full(spec.station_nodes.size, r("bal_p")[0]), c("pb"), -1.0)
            rv, v = r("volt"), c("v")
            trip.add(rv, v, 1.0)
            trip.add(rv[inner], v[tpar[inner] - 1], -1.0)
            rm = r("m_rec") if lay.uses_m else None
            if rm is not None:
                trip.add(rm, c("m"), 1.0)
                trip.add(rm[inner], c("m")[tpar[inner] - 1], -1.0)
            # the decisions' part: LinDistFlow's flow recursion, or LinDist3Flow's
            # sensitivity rows (mpc._grid)
            at = trip._count
            spec.grid.add_voltage_entries(trip, spec, tree, c=c, r=r, uses_m=lay.uses_m,
                                          v0=spec.v0_pu)
            self._volt_at.append(slice(at, trip._count))
            # voltage margins: v + uV - s_vu <= vmax ; v - dV + s_vl >= vmin
            trip.add(r("v_up"), c("v")[self._row_pos], 1.0)
            trip.add(r("v_up"), c("uV"), 1.0)
            trip.add(r("v_up"), c("s_vu"), -1.0)
            trip.add(r("v_lo"), c("v")[self._row_pos], 1.0)
            trip.add(r("v_lo"), c("dV"), -1.0)
            trip.add(r("v_lo"), c("s_vl"), 1.0)
            # generator margins: pg + uG - s_gu <= pmax ; pg - dG + s_gl >= pmin (and the
            # substation's import p0 in the last row when it takes part in the rule)
            n_g = spec.unit_nodes.size
            for kind, margin, slack, sign in (("g_up", "uG", "s_gu", 1.0),
                                              ("g_lo", "dG", "s_gl", -1.0)):
                trip.add(r(kind)[:n_g], c("pg"), 1.0)
                if spec.substation_in_rule:
                    trip.add(r(kind)[n_g:], c("p0"), 1.0)
                trip.add(r(kind), c(margin), sign)
                trip.add(r(kind), c(slack), -sign)
            trip.add(np.full(spec.rule_nodes.size, r("alpha_sum")[0]), c("alpha"), 1.0)
            # SoC: soc_k - soc_prev_k - dt pb_k = 0 and the link soc_prev_k - soc_{k-1} = 0,
            # blocks forming a ring (k-1 mod Tc). The first block's link row is free and
            # its soc_prev is fixed to the current nominal SoC by bounds, so moving the
            # break changes bounds only, never a matrix entry
            trip.add(r("soc_dyn"), c("soc"), 1.0)
            trip.add(r("soc_dyn"), c("soc_prev"), -1.0)
            trip.add(r("soc_dyn"), c("pb"), -spec.dt_h)
            trip.add(r("soc_link"), c("soc_prev"), 1.0)
            trip.add(r("soc_link"), lay.c((k - 1) % self.tc, "soc"), -1.0)
            trip.add(r("z_lo"), c("soc"), 1.0)
            trip.add(r("z_lo"), c("s_zl"), 1.0)
            trip.add(r("z_hi"), c("soc"), 1.0)
            trip.add(r("z_hi"), c("s_zh"), -1.0)
            trip.add(r("abs_pos"), c("pb_abs"), 1.0)
            trip.add(r("abs_pos"), c("pb"), -1.0)
            trip.add(r("abs_neg"), c("pb_abs"), 1.0)
            trip.add(r("abs_neg"), c("pb"), 1.0)
            row0 = lay.row["dr"].start + k * lay.n_row
            aux0 = lay.col["aux"].start + k * lay.n_col
            pat = self.dr.pattern(self._step_cols(k), row0, aux0)
            trip.add(pat.rows, pat.cols, pat.vals)
            self._dr_patterns.append(pat)

    def _set_static_bounds(self) -> None:
        spec, lay, lp = self.spec, self.lay, self.lp
        pinf = spec.soft_penalty
        for k in range(self.tc):
            c = lambda name, k=k: lay.c(k, name)  # noqa: E731
            r = lambda name, k=k: lay.r(k, name)  # noqa: E731
            lp.col_lower[c("qg")] = spec.unit_q_min_mvar
            lp.col_upper[c("qg")] = spec.unit_q_max_mvar
            lp.col_lower[c("alpha")] = 0.0
            lp.col_upper[c("alpha")] = 1.0
            lp.col_upper[c("alpha")[spec.firm_units]] = 0.0  # a setpoint has no share
            # p0's bounds and the voltage rows' are the slot's (spec.bounds): _write_block
            lp.col_lower[c("pb_abs")] = 0.0
            if not self.margins:
                for name in ("uV", "dV", "uG", "dG"):
                    lp.col_lower[c(name)] = 0.0
                    lp.col_upper[c(name)] = 0.0
            for name in lay.slack_names:
                lp.col_lower[c(name)] = 0.0
                lp.col_upper[c(name)] = 0.0
                lp.cost[c(name)] = pinf
            lp.cost[c("pg")] = spec.unit_cost_per_mwh * spec.dt_h
            lp.cost[c("p0")] = spec.substation_cost_per_mwh * spec.dt_h
            lp.cost[c("pb_abs")] = spec.degradation_cost_per_mwh * spec.dt_h
            for name in ("flow_p", "flow_q", "volt", "flow_a", "m_rec", "soc_dyn", "soc_link",
                         "alpha_sum"):
                lp.row_lower[r(name)] = 0.0
                lp.row_upper[r(name)] = 0.0
            lp.row_lower[r("alpha_sum")] = 1.0
            lp.row_upper[r("alpha_sum")] = 1.0
            m_bounds = self.dr.m_bounds() if lay.uses_m else None
            if m_bounds is not None:
                cols = c("m")[self._row_pos]
                lp.col_lower[cols], lp.col_upper[cols] = m_bounds
            keep = self.dr.keep  # projected: (2, K, J) cut rows kept
            if self.margins and keep is not None:
                for side, name in ((0, "uV"), (1, "dV")):  # no cut rows: no margin
                    cols = c(name)[~keep[side].any(axis=1)]
                    lp.col_lower[cols] = lp.col_upper[cols] = 0.0
            lp.row_lower[r("abs_pos")] = 0.0
            lp.row_lower[r("abs_neg")] = 0.0

    def reconfigure(self, spec: Stage2Spec, dr: DRTerms | None = None) -> None:
        """New numbers in the same LP: a spec with other bounds and a DR unit of the same
        pattern (another allocation or radius). Every block is rewritten at the next
        solve and pushed warm, keeping HiGHS's basis; nothing is rebuilt.

        Raises ``ValueError`` if the new unit's rows or auxiliaries differ in number or
        pattern (build a new model then).
        """
        if dr is not None:
            old = self.dr
            keep_new, keep_old = dr.keep, old.keep
            same = (dr.rows_per_step == old.rows_per_step
                    and dr.aux_per_step == old.aux_per_step
                    and dr.fixed_pattern
                    and keep_new is not None and keep_old is not None
                    and np.array_equal(keep_new, keep_old))
            if not same:
                raise ValueError("reconfigure needs a DR unit with the same row pattern; "
                                 "build a new Stage2Model for a different one")
            self.dr = dr
        if spec.n_nodes != self.spec.n_nodes or spec.horizon != self.spec.horizon:
            raise ValueError("reconfigure needs a spec of the same network and horizon")
        if not np.array_equal(spec.row_nodes, self.spec.row_nodes):
            raise ValueError("reconfigure needs a spec with the same voltage rows; build a "
                             "new Stage2Model for other rows")
        self.spec = spec
        self._p_rhs, self._q_rhs, self._volt_rhs = self._balance_rhs()
        self._limits = (*spec.unit_limits(), *spec.margin_limits())
        self._block_slot[:] = -1
        self._couple_done = False

    # ------------------------------------------------------------------ updating
    def _balance_rhs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(H,) right-hand sides of the active and reactive balance rows per slot, and the
        (H, n) voltages of the fixed injections (:func:`~wdrmpc.mpc.constant_voltages`)."""
        p, q = balance_loads(self.spec)
        vc = self._vc = constant_voltages(self.spec)
        if self._slot_specs is not None:  # each slot's own grid (its taps)
            for other in {id(o): o for o in self._slot_specs}.values():
                at = np.array([o is other for o in self._slot_specs[:vc.shape[0]]])
                po, qo = balance_loads(other)
                p[at], q[at] = po[at], qo[at]
                vc[at] = other.grid.voltages(-po[at], -qo[at], other.v0_pu)
        # right-hand side of each reduced-tree voltage row: v_const_i - v_const_parent,
        # with the root's (fixed) voltage V0 = v_const_root moved to the right
        nodes, tpar = self.tree.nodes, self.tree.parent
        inner = tpar[1:] > 0
        rhs = vc[:, nodes[1:]] - np.where(inner, vc[:, nodes[np.maximum(tpar[1:], 0)]], 0.0)
        return p.sum(axis=1), q.sum(axis=1), rhs

    def _write_block(self, b: int, t: int) -> None:
        """Write the numbers of absolute slot ``t`` into ring block ``b``."""
        spec, lay, lp = self.spec, self.lay, self.lp
        if self._slot_specs is not None and self._slot_specs[t] is not self._block_spec[b]:
            self._set_voltage_entries(b, self._slot_specs[t])
        rp, rq, rv = lay.r(b, "bal_p"), lay.r(b, "bal_q"), lay.r(b, "volt")
        lp.row_lower[rp] = lp.row_upper[rp] = self._p_rhs[t]
        lp.row_lower[rq] = lp.row_upper[rq] = self._q_rhs[t]
        lp.row_lower[rv] = lp.row_upper[rv] = self._volt_rhs[t]
        lp.row_lower[lay.r(b, "z_lo")] = spec.soc_lo_mwh[t + 1]
        lp.row_upper[lay.r(b, "z_hi")] = spec.soc_hi_mwh[t + 1]
        pb = lay.c(b, "pb")
        lp.col_lower[pb] = spec.pb_lo_mw[t]
        lp.col_upper[pb] = spec.pb_hi_mw[t]
        lp.cost[pb] = spec.price_per_mwh[t] * spec.dt_h
        pg_lo, pg_hi, m_lo, m_hi = self._limits
        lp.col_lower[lay.c(b, "pg")] = pg_lo[t]
        lp.col_upper[lay.c(b, "pg")] = pg_hi[t]
        lp.row_upper[lay.r(b, "g_up")] = m_hi[t]
        lp.row_lower[lay.r(b, "g_lo")] = m_lo[t]
        bounds = spec.bounds  # the plan's limits of this slot (mpc.PlanBounds)
        p0 = lay.c(b, "p0")
        lp.col_lower[p0] = bounds.p0_lo_mw[t]
        lp.col_upper[p0] = bounds.p0_hi_mw[t]
        hi_row = bounds.v_hi_pu[t, spec.row_nodes - 1]
        lo_row = bounds.v_lo_pu[t, spec.row_nodes - 1]
        # a side that cannot bind in this slot: a free row
        lp.row_upper[lay.r(b, "v_up")] = np.where(self._sides[t, 0], hi_row, INF)
        lp.row_lower[lay.r(b, "v_lo")] = np.where(self._sides[t, 1], lo_row, -INF)
        if not self.margins:
            return
        row0 = lay.row["dr"].start + b * lay.n_row
        aux0 = lay.col["aux"].start + b * lay.n_col
        e = self.dr.entries(t, self._step_cols(b), row0, aux0)
        if self.dr.fixed_pattern:
            if b not in self._fixed_pos:
                self._fixed_pos[b] = self.lp.positions(e.rows, e.cols)
            lp.values[self._fixed_pos[b]] = e.vals
        else:
            lp.values[self._dr_pos[b]] = 0.0
            lp.values[self.lp.positions(e.rows, e.cols)] = e.vals
        lp.row_lower[row0:row0 + e.row_lower.size] = e.row_lower
        lp.row_upper[row0:row0 + e.row_upper.size] = e.row_upper
        lp.col_lower[aux0:aux0 + e.aux_lower.size] = e.aux_lower
        lp.col_upper[aux0:aux0 + e.aux_upper.size] = e.aux_upper

    def _set_voltage_entries(self, b: int, other: Stage2Spec) -> None:
        """Block ``b``'s voltage (and ``m``) rows' coefficients from ``other``'s grid."""
        lay, sl = self.lay, self._volt_at[b]
        trip = Triplets()
        other.grid.add_voltage_entries(
            trip, other, self.tree, c=lambda name: lay.c(b, name),
            r=lambda name: lay.r(b, name), uses_m=lay.uses_m, v0=other.v0_pu)
        rows, cols, vals = trip.arrays()
        if not (np.array_equal(rows, self.lp.entry_rows[sl])
                and np.array_equal(cols, self.lp.entry_cols[sl])):
            raise ValueError("a slot's grid has voltage sensitivities of another pattern than "
                             "the model's (exact zeros elsewhere); build it on that grid")
        self.lp.values[sl] = vals
        self._block_spec[b] = other

    def _update(self, t0: int, soc0: np.ndarray, soft: bool) -> None:
        spec, lay, lp = self.spec, self.lay, self.lp
        if t0 + self.tc > spec.n_slots:
            raise ValueError(
                f"period t0 = {t0} with horizon {self.tc} needs slot {t0 + self.tc - 1}, but the "
                f"data has {spec.n_slots} slots (periods + horizon)"
            )
        if t0 < 0:
            raise ValueError(f"period t0 = {t0} must be >= 0")
        first = int(t0 % self.tc)
        # block b holds the slot t0 + ((b - first) mod Tc)
        slots = t0 + (np.arange(self.tc) - first) % self.tc
        for changed in np.flatnonzero(slots != self._block_slot):
            self._write_block(int(changed), int(slots[changed]))
        self._block_slot = slots
        if first != self._first or not self._couple_done:
            for b in range(self.tc):  # linked blocks: free soc_prev, link row = 0
                cols, rows = lay.c(b, "soc_prev"), lay.r(b, "soc_link")
                lp.col_lower[cols], lp.col_upper[cols] = -INF, INF
                lp.row_lower[rows] = lp.row_upper[rows] = 0.0
            lp.row_lower[lay.r(first, "soc_link")] = -INF  # the break: link row free
            lp.row_upper[lay.r(first, "soc_link")] = INF
            self._first = first
            self._couple_done = True
        cols = lay.c(first, "soc_prev")
        lp.col_lower[cols] = soc0
        lp.col_upper[cols] = soc0
        if soft != self._soft:
            for name in lay.slack_names:
                sl = lay.col[name]
                cols = (np.arange(sl.start, sl.stop)[None, :]
                        + lay.n_col * np.arange(self.tc)[:, None]).ravel()
                lp.col_upper[cols] = INF if soft else 0.0
            self._soft = soft

    def _push(self, warm: bool) -> None:
        """Bring HiGHS's copy of the LP up to date: bulk diffs when warm, else ``passModel``."""
        lp, h = self.lp, self.highs
        current = (lp.cost, lp.col_lower, lp.col_upper, lp.row_lower, lp.row_upper, lp.values)
        if not warm or self._synced is None:
            lp.pass_to(h)
            self._synced = tuple(a.copy() for a in current)
            return
        cost, cl, cu, rl, ru, vals = self._synced
        changed = np.flatnonzero(lp.values != vals)
        if self.history_free or changed.size > self._max_coeff_changes:
            # many matrix entries moved (the per-sample forms: every sample row of the
            # dropped slot): one changeCoeff per entry costs more than reloading the
            # model; reload it and keep the warm start by handing back the basis (the
            # ring keeps every slot's block where it was, so the basis still fits)
            basis = h.getBasis() if self._resume_basis is None else self._highs_basis()
            self._resume_basis = None
            lp.pass_to(h)
            h.setBasis(basis)
            for old, new in zip(self._synced, current, strict=True):
                old[...] = new
            return
        idx = np.flatnonzero(lp.cost != cost)
        if idx.size:
            h.changeColsCost(idx.size, idx.astype(np.int32), lp.cost[idx])
        idx = np.flatnonzero((lp.col_lower != cl) | (lp.col_upper != cu))
        if idx.size:
            h.changeColsBounds(idx.size, idx.astype(np.int32), lp.col_lower[idx],
                               lp.col_upper[idx])
        idx = np.flatnonzero((lp.row_lower != rl) | (lp.row_upper != ru))
        if idx.size:
            h.changeRowsBounds(
                idx.size, idx.astype(np.int32), lp.row_lower[idx],
                               lp.row_upper[idx])
        idx = changed
        if idx.size:
            change = h.changeCoeff
            for r, c, v in zip(lp.entry_rows[idx].tolist(), lp.entry_cols[idx].tolist(),
                               lp.values[idx].tolist(), strict=True):
                change(r, c, v)
        for old, new in zip(self._synced, current, strict=True):
            old[...] = new

    # ------------------------------------------------------------------ resuming
    def basis_state(self) -> tuple[np.ndarray, np.ndarray]:
        """HiGHS's current basis as (column, row) status codes (``HighsBasisStatus`` values)."""
        b = self.highs.getBasis()
        col, row = b.col_status, b.row_status  # each attribute access converts the list
        return (np.fromiter(map(int, col), dtype=np.int8, count=len(col)),
                np.fromiter(map(int, row), dtype=np.int8, count=len(row)))

    def resume_from(self, basis: tuple[np.ndarray, np.ndarray]) -> None:
        """Start the next (warm) period from ``basis``, the :meth:`basis_state` a run had
        after its last finished period; only for :attr:`history_free` models, whose next
        solve then repeats the uninterrupted run's exactly."""
        if not self.history_free:
            raise ValueError("resume_from needs a history-free model (a per-sample form)")
        col, row = (np.asarray(a) for a in basis)
        if col.size != self.lp.n_col or row.size != self.lp.n_row:
            raise ValueError(f"basis of {col.size} columns and {row.size} rows does not fit "
                             f"the LP's {self.lp.n_col} and {self.lp.n_row}")
        self._resume_basis = (col, row)
        self._synced = tuple(a.copy() for a in (self.lp.cost, self.lp.col_lower,
                                                 self.lp.col_upper, self.lp.row_lower,
                                                 self.lp.row_upper, self.lp.values))

    def _highs_basis(self) -> Any:
        assert self._resume_basis is not None
        status = self._highspy.HighsBasisStatus
        b = self._highspy.HighsBasis()
        col, row = self._resume_basis
        b.col_status = [status(int(v)) for v in col]
        b.row_status = [status(int(v)) for v in row]
        b.valid = True
        b.alien = False  # as getBasis returns it: setBasis then takes it as it is
        b.was_alien = False
        return b

    # ------------------------------------------------------------------ solving
    def solve(self, t0: int, soc0: np.ndarray, *, warm: bool = True, fallback: bool = True
              ) -> PeriodResult:
        """Solve the period starting at absolute slot ``t0`` from nominal SoC ``soc0`` (MWh).

        If the hard problem is infeasible, the same LP is re-solved with every
        uncertain-constraint family made elastic (penalised slacks); the result is
        then ``PeriodStatus.SOFT`` and ``violations`` names each family, step and
        element that needed slack. Raises :class:`~wdrmpc.errors.InfeasibleError`
        only if even that fails, and :class:`~wdrmpc.errors.HardInfeasibleError` instead of
        solving the elastic LP with ``fallback = False``.
        """
        t_up = time.perf_counter()
        soc0 = np.asarray(soc0, dtype=float)
        self._update(t0, soc0, soft=False)
        h = self.highs
        self._push(warm)
        update_s = time.perf_counter() - t_up
        t_solve = time.perf_counter()
        h.run()
        status = h.getModelStatus()
        result_status = PeriodStatus.OPTIMAL
        if status != self._highspy.HighsModelStatus.kOptimal:
            if not fallback:
                raise HardInfeasibleError(
                    f"period t0 = {t0}: HiGHS returned {h.modelStatusToString(status)}")
            # fallback: the elastic LP, which differs from the hard one only in the slack
            # columns' upper bounds; warm (those bounds pushed in place, basis kept) unless
            # the caller asked for a cold solve, or the warm re-solve does not finish
            self._update(t0, soc0, soft=True)
            self._push(warm)
            h.run()
            if warm and h.getModelStatus() != self._highspy.HighsModelStatus.kOptimal:
                self._push(warm=False)
                h.run()
            status2 = h.getModelStatus()
            if status2 != self._highspy.HighsModelStatus.kOptimal:
                self._synced = None  # start the next period from a fresh passModel
                raise InfeasibleError(
                    f"period t0 = {t0}: HiGHS returned {h.modelStatusToString(status)} and the "
                    f"soft-constrained fallback returned {h.modelStatusToString(status2)}"
                )
            result_status = PeriodStatus.SOFT
        solve_s = time.perf_counter() - t_solve
        x = np.asarray(h.getSolution().col_value)
        iters = int(h.getInfo().simplex_iteration_count)
        return self._result(t0, x, result_status, update_s, solve_s, iters)

    def _result(
        self, t0: int, x: np.ndarray, status: PeriodStatus, update_s: float, solve_s: float,
        iters: int,
    ) -> PeriodResult:
        spec, lay = self.spec, self.lay
        # step k lives in ring block (first + k) mod Tc
        blk = x.reshape(self.tc, lay.n_col)[(self._first + np.arange(self.tc)) % self.tc]

        def take(name: str) -> np.ndarray:
            out: np.ndarray = blk[:, lay.col[name]]
            return out

        price = spec.price_per_mwh[t0:t0 + self.tc]
        parts = cost_parts(spec, take("pg"), take("p0"), take("pb"), take("pb_abs"), price)
        slack = {name: take(name) for name in lay.slack_names}
        parts["penalty"] = float(sum(np.sum(v) for v in slack.values()) * spec.soft_penalty)
        details = describe_violations(self.spec, t0, slack) if status is PeriodStatus.SOFT else ()
        plan = {
            name: take(name)
            for name in ("pg", "qg", "alpha", "p0", "q0", "uV", "dV", "uG", "dG", "pb",
                         "soc")
        }
        plan["v"] = self._sens.voltages(self._vc[t0:t0 + self.tc], plan["pg"], plan["qg"],
                                        plan["pb"])
        for k, other in enumerate(self._slot_specs[t0:t0 + self.tc]
                                  if self._slot_specs is not None else ()):
            if other is not spec:  # the slot's own sensitivities
                if id(other) not in self._plan_sens:
                    self._plan_sens[id(other)] = PlanVoltages(other)
                plan["v"][k] = self._plan_sens[id(other)].voltages(
                    self._vc[t0 + k:t0 + k + 1], plan["pg"][k:k + 1], plan["qg"][k:k + 1],
                    plan["pb"][k:k + 1])[0]
        applied = {name: plan[name][0].copy() for name in ("pg", "qg", "alpha", "p0", "q0", "pb")}
        applied["soc_next"] = plan["soc"][0].copy()
        return PeriodResult(
            t0=t0, status=status, objective=float(sum(parts.values())), cost_parts=parts,
            update_s=update_s, solve_s=solve_s, iterations=iters, applied=applied, plan=plan,
            violations=tuple(str(v) for v in details), violation_details=details,
        )
