"""The substation import (MW): the slack bus balances the battery feedback ``K e`` and
the rule's share of the PV errors; the plan keeps its limits with a margin over the
feedback's tube (:func:`wdrmpc.mpc.feedback_margins`). Counted in ``joint`` where one
of its limits is finite, reported on its own otherwise."""

import numpy as np

from wdrmpc.families._family import Family

SUBSTATION = Family(
    name="substation", label="substation import limits", unit="MW",
    soft_name="substation import", reads_pv_days=True,
    row_labels=("substation import upper limit (with DR-CVaR margin)",
                "substation import lower limit (with DR-CVaR margin)"),
    element="substation at bus",
    device=lambda s: (s.p0, s.p0_lo, s.p0_hi),
    units=lambda grid: np.zeros(1, dtype=np.int64),
    counted=lambda grid: bool(np.isfinite(grid.substation_p_min_mw)
                              or np.isfinite(grid.substation_p_max_mw)),
)

__all__ = ["SUBSTATION"]
