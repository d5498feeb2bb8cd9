"""PV curtailment (MW): a unit curtails at least 0 and at most what its PV unit
produces; a setpoint unit's output holds its setpoint only while the unit produces it
(docs/formulation.md, items 16 and 17). Present where a PV unit is curtailable."""

import numpy as np

from wdrmpc.families._family import Family

CURTAILMENT = Family(
    name="curtailment", label="PV curtailment limits", unit="MW", soft_name="curtailment",
    reads_pv_days=True,
    row_labels=("curtailment at least 0 (with DR-CVaR margin)",
                "curtailment at most the PV forecast (with DR-CVaR margin)"),
    element="PV unit at bus",
    device=lambda s: (s.pg[s.n_dg:], s.pg_lo[s.n_dg:], s.pg_hi[s.n_dg:]),
    units=lambda grid: np.asarray(grid.unit_nodes)[grid.n_dg:],
    present=lambda grid: grid.n_curtailment > 0,
)

__all__ = ["CURTAILMENT"]
