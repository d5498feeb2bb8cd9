"""Risk allocation: one violation budget per uncertain row of a receding-horizon run.

A joint target ``P(no violation anywhere in the run) >= beta`` is met through the union
bound: each row ``i`` is a DR-CVaR constraint at its own level ``1 - delta_i`` and
``sum_i delta_i <= 1 - beta`` over the rows of the *applied* slots (FORMULATION 8a).

Rows, per absolute slot ``t`` (``0 .. H-1``, ``H = Tl + Tc``):

* ``v_up, v_lo`` (H, L): the voltage upper / lower row of each non-root node;
* ``g_up, g_lo`` (H, G): the generator upper / lower row of each DG;
* ``e_up, e_lo`` (H + 1, S): the upper / lower tube bound of each station's error at
  time ``t`` (``e(0) = 0`` is known: index 0 carries no budget). The tube event covers
  the SoC at the end of slot ``t - 1``, the battery power of slot ``t`` and the part of
  the substation import and of the voltages that the feedback ``K e`` moves.

Only slots ``0 .. Tl-1`` are applied (errors ``1 .. Tl``); a horizon step ``k > 0`` of
period ``t0`` is the same absolute slot ``t0 + k`` as when it is applied, so it uses that
slot's level, and the slots beyond the run (only ever in horizon tails) copy the level
of the last applied slot. The budget of the run is therefore spent on the applied slots
only and each is planned at the level it is applied with.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from wdrmpc._io import KeyedRecord

__all__ = ["FAMILY_FIELDS", "AllocationSummary", "RiskAllocation", "iterative_update"]

#: Budget fields of each family of constraints.
FAMILY_FIELDS = {
    "voltage": ("v_up", "v_lo"),
    "generator": ("g_up", "g_lo"),
    "dynamic": ("e_up", "e_lo"),
}
_FIELDS = ("v_up", "v_lo", "g_up", "g_lo", "e_up", "e_lo")


@dataclass(frozen=True, eq=False)
class RiskAllocation:
    """Violation budgets ``delta`` per row (see the module docstring for the shapes)."""

    v_up: np.ndarray
    v_lo: np.ndarray
    g_up: np.ndarray
    g_lo: np.ndarray
    e_up: np.ndarray
    e_lo: np.ndarray
    periods: int
    label: str = field(default="")

    # ------------------------------------------------------------------ construction
    @classmethod
    def uniform(
        cls, budget: float, *, slots: int, periods: int, voltage_rows: int, gens: int,
        stations: int,
        uncertain_slot: np.ndarray | None = None, uncertain_error: np.ndarray | None = None,
        error_floor: np.ndarray | None = None,
    ) -> RiskAllocation:
        """Uniform Bonferroni: ``budget`` split equally over the rows of the applied slots
        that can be violated at all.

        ``uncertain_slot`` (slots,) marks the slots whose PV support is not a point (a
        static row of a slot whose errors are identically zero holds for certain and gets
        no budget); ``uncertain_error`` (slots + 1, stations) the same for the tube.
        ``error_floor`` (slots + 1, stations): a budget each tube side needs at least (the
        tube must fit the battery's SoC and power ranges); it is reserved first and the
        rest is split uniformly. Raises ``ValueError`` if the floors exceed ``budget``.
        """
        us = (np.ones(slots, dtype=bool) if uncertain_slot is None
              else np.asarray(uncertain_slot, dtype=bool))
        ue = (np.ones((slots + 1, stations), dtype=bool) if uncertain_error is None
              else np.asarray(uncertain_error, dtype=bool)).copy()
        ue[0] = False  # e(0) = 0 is known
        floor = (np.zeros((slots + 1, stations)) if error_floor is None
                 else np.where(ue, np.asarray(error_floor, dtype=float), 0.0))
        reserved = 2.0 * float(floor[1 : periods + 1].sum())
        if reserved > budget * (1 + 1e-12):
            raise ValueError(f"the tube alone needs a budget of {reserved:.4g} > {budget:.4g}")
        count = (int(us[:periods].sum()) * (2 * voltage_rows + 2 * gens)
                 + 2 * int(ue[1 : periods + 1].sum()))
        d = (float(budget) - reserved) / max(count, 1)
        static = np.where(us[:, None], d, 0.0)
        e = np.where(ue, floor + d, 0.0)
        return cls(
            v_up=np.repeat(static, voltage_rows, axis=1),
            v_lo=np.repeat(static, voltage_rows, axis=1),
            g_up=np.repeat(static, gens, axis=1), g_lo=np.repeat(static, gens, axis=1),
            e_up=e, e_lo=e.copy(), periods=periods, label="bonferroni",
        )

    @classmethod
    def zero(cls, *, slots: int, periods: int, voltage_rows: int, gens: int,
             stations: int) -> RiskAllocation:
        """No budget anywhere: every row robust over the support (the box schedule)."""
        z = cls.uniform(0.0, slots=slots, periods=periods, voltage_rows=voltage_rows, gens=gens,
                        stations=stations)
        return replace(z, label="robust")

    # ------------------------------------------------------------------ accounting
    def applied(self, name: str) -> np.ndarray:
        """The budgets of field ``name`` on the applied slots (errors 1..Tl for e_*)."""
        arr: np.ndarray = getattr(self, name)
        if name.startswith("e_"):
            return arr[1 : self.periods + 1]
        return arr[: self.periods]

    def total(self) -> float:
        """``sum_i delta_i`` over the applied rows: the union bound on the run's risk."""
        return float(sum(self.applied(n).sum() for n in _FIELDS))

    def by_family(self) -> dict[str, float]:
        """Budget per family over the applied slots."""
        return {fam: float(sum(self.applied(n).sum() for n in names))
                for fam, names in FAMILY_FIELDS.items()}

    def by_period(self) -> list[float]:
        """Budget per applied period ``t`` (static rows of slot ``t``, tube of ``e(t+1)``)."""
        tl = self.periods
        out = np.zeros(tl)
        for n in ("v_up", "v_lo", "g_up", "g_lo"):
            out += self.applied(n).sum(axis=1)
        for n in ("e_up", "e_lo"):
            out += self.applied(n).sum(axis=1)
        return [float(v) for v in out]

    def with_tail(self) -> RiskAllocation:
        """Copy the last applied slot's levels into the slots beyond the run."""
        tl = self.periods
        vals: dict[str, Any] = {}
        for n in _FIELDS:
            arr = np.array(getattr(self, n), dtype=float)
            last = tl if n.startswith("e_") else tl - 1
            arr[last + 1 :] = arr[last]
            vals[n] = arr
        return replace(self, **vals)

    def as_dict(self) -> dict[str, object]:
        """Plain data: totals per family and per period."""
        return {"total": self.total(), "by_family": self.by_family(),
                "by_period": self.by_period(), "method": self.label}

    def summary(self, method: str, kept_iterate: str | None = None) -> AllocationSummary:
        """The run summary's record of these levels (``risk.allocation``)."""
        return AllocationSummary(total=self.total(), by_family=self.by_family(),
                                 by_period=tuple(self.by_period()), method=method,
                                 kept_iterate=kept_iterate)


@dataclass(frozen=True, kw_only=True)
class AllocationSummary(KeyedRecord):
    """How a run set its per-row levels (``summary.json``'s ``risk.allocation``): the
    levels summed in total, per family and per applied period, the method, and under the
    joint target which allocation was kept. A per-row run names its method only."""

    total: float | None = None
    by_family: Mapping[str, float] | None = None
    by_period: tuple[float, ...] | None = None
    method: str
    kept_iterate: str | None = None


def iterative_update(
    alloc: RiskAllocation,
    used: RiskAllocation,
    budget: float,
    *,
    need: RiskAllocation | None = None,
    floor: RiskAllocation | None = None,
    shrink: float = 0.5,
    active_tol: float = 0.02,
) -> tuple[RiskAllocation, int]:
    """One step of iterative risk allocation (Ono & Williams 2008, Alg. 1).

    ``used`` holds, per row, the smallest budget whose bound fits the row's margin at the
    current plan (0 for a row that holds over the whole support). A row is *active* when
    it uses (almost) all its budget; every inactive row moves towards what it uses,
    ``delta <- shrink * delta + (1 - shrink) * used``, and the budget so freed is split
    equally among the active rows.

    With a bounded support the worst case saturates: below a threshold budget a row's
    bound *is* the robust value, and spreading the budget thinly over many active rows
    buys nothing. ``need`` (optional) holds, for binding rows held at the robust value,
    the budget that would lower their bound (0 for the others, ``inf`` where nothing
    would). Such rows release what they hold; the spare budget first funds them in
    increasing order of need (each gets its need, while it lasts), then is split equally
    among the active rows. ``floor`` (optional) holds budgets no row may go below. Only
    the applied slots are updated; the tail copies the last one. Returns the new
    allocation and the number of active rows (0: nothing to move the budget to, the
    iteration has converged).
    """
    new: dict[str, np.ndarray] = {}
    active: dict[str, np.ndarray] = {}
    wants: dict[str, np.ndarray] = {}
    for n in _FIELDS:
        d = alloc.applied(n)
        u = np.minimum(used.applied(n), d)
        act = (u >= (1.0 - active_tol) * d) & (d > 0)
        new[n] = np.where(act, d, shrink * d + (1.0 - shrink) * u)
        want = need.applied(n) if need is not None else np.zeros_like(d)
        stuck = want > 0
        new[n] = np.where(stuck, 0.0, new[n])
        if floor is not None:  # budgets a row needs at least (the tube must fit)
            new[n] = np.maximum(new[n], floor.applied(n))
        active[n] = act & ~stuck
        wants[n] = np.where(stuck, want, np.inf)
    spare = float(budget) - float(sum(v.sum() for v in new.values()))
    if need is not None:
        flat = np.concatenate([wants[n].ravel() for n in _FIELDS])
        order = np.argsort(flat, kind="stable")
        funded = np.zeros(flat.size, dtype=bool)
        for i in order:
            w = flat[i]
            if not np.isfinite(w) or w * 1.05 > spare:
                break
            funded[i] = True
            spare -= w * 1.05
        pos = 0
        for n in _FIELDS:
            size = wants[n].size
            f = funded[pos : pos + size].reshape(wants[n].shape)
            new[n] = np.where(f, 1.05 * wants[n], new[n])
            active[n] = active[n] | f
            pos += size
    n_active = int(sum(a.sum() for a in active.values()))
    if n_active and spare > 0:
        for n in _FIELDS:
            new[n] = new[n] + active[n] * (spare / n_active)
    full: dict[str, Any] = {}
    tl = alloc.periods
    for n in _FIELDS:
        arr = np.array(getattr(alloc, n), dtype=float)
        if n.startswith("e_"):
            arr[1 : tl + 1] = new[n]
        else:
            arr[:tl] = new[n]
        full[n] = arr
    return replace(alloc, **full, label="iterative").with_tail(), n_active
