"""The phase-voltage unbalance limits of three-phase buses (p.u. of deviation):
``|V_phi - mean V| <= u_max`` per phase ``phi`` of each three-phase bus (FORMULATION
section 10's PVUR, on the phase-to-neutral magnitudes, with the mean in place of its
denominator: the magnitudes are within a few per cent of 1 p.u.). Three rows per bus
(:class:`~wdrmpc.families.Rows`), each a linear map of the bus's linearised phase
magnitudes, ``V_phi - (V_a + V_b + V_c) / 3``, judged by ``[-u_max, u_max]``. The plan
keeps the grid's AC-loss margin in proportion, ``u_max (1 - margin / half)`` with
``half`` the half width of ``[v_min, v_max]`` (the margin the earlier unbalance nodes
had). Present on three-phase feeders."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from wdrmpc.families._family import Family, Rows, RowSource

if TYPE_CHECKING:
    from wdrmpc.config import GridConfig

__all__ = ["VOLTAGE_UNBALANCE"]

_NAME = "voltage_unbalance"


def _declare(source: RowSource, grid: GridConfig) -> Rows | None:
    """Three rows per three-phase bus (module docstring)."""
    buses = source.phase_buses()
    if not buses:
        return None
    rows, cols, vals = [], [], []
    for j, bus in enumerate(buses):
        for i, k in enumerate(bus.nodes):
            for m in bus.nodes:
                rows.append(3 * j + i)
                cols.append(int(m))
                vals.append((1.0 if m == k else 0.0) - 1.0 / 3.0)
    e = 3 * len(buses)
    u = float(grid.voltage_unbalance_max_pu)
    half = 0.5 * (grid.v_max_pu - grid.v_min_pu)
    empty = sp.csr_array((e, source.n_base))
    return Rows(
        family=_NAME, v_sens=sp.csr_array((vals, (rows, cols)), shape=(e, source.n_base)),
        p_sens=empty, q_sens=empty, offset=np.zeros(e), lo=np.full(e, -u), hi=np.full(e, u),
        margin=np.full(e, u * grid.voltage_margin_pu / half),
        element=np.arange(e), element_node=np.concatenate([b.nodes for b in buses]),
        limit=np.full(e, u),
        words=tuple(f"phase {x} of bus" for _ in buses for x in "abc"),
        names=tuple(f"{b.name}.unbalance_{x}" for b in buses for x in "abc"))


VOLTAGE_UNBALANCE = Family(
    name=_NAME, label="phase-voltage unbalance limits", unit="p.u.",
    soft_name="voltage unbalance", reads_pv_days=True,
    row_labels=("phase-voltage unbalance limit, upper side (with DR-CVaR margin)",
                "phase-voltage unbalance limit, lower side (with DR-CVaR margin)"),
    element="phase of bus",
    declare=_declare,
)
