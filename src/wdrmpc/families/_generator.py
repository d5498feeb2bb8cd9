"""The output limits of the dispatchable generators (MW): the DGs only; the PV
curtailment units that share the decision rule are :data:`~wdrmpc.families.CURTAILMENT`."""

import numpy as np

from wdrmpc.families._family import Family

GENERATOR = Family(
    name="generator", label="DG output limits", unit="MW", soft_name="generator",
    reads_pv_days=True,
    row_labels=("generator upper limit (with DR-CVaR margin)",
                "generator lower limit (with DR-CVaR margin)"),
    element="generator at bus",
    device=lambda s: (s.pg[:s.n_dg], s.pg_lo[:s.n_dg], s.pg_hi[:s.n_dg]),
    units=lambda grid: np.asarray(grid.unit_nodes)[:grid.n_dg],
)

__all__ = ["GENERATOR"]
