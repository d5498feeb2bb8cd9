"""The phase-voltage unbalance limits of three-phase buses (p.u. of deviation):
``|V_phi - mean V| <= u_max`` (FORMULATION section 10). The spec's unbalance nodes read
``mid + (V_phi - mean V) / scale``, within the voltage limits exactly when the deviation
is within ``u_max`` (:class:`~wdrmpc.mpc.PhaseSpec`); their readout's violation divided
by the scale is the deviation beyond ``u_max``. Present on three-phase feeders."""

import numpy as np

from wdrmpc.families._family import Family

VOLTAGE_UNBALANCE = Family(
    name="voltage_unbalance", label="phase-voltage unbalance limits", unit="p.u.",
    soft_name="voltage unbalance", reads_pv_days=True,
    row_labels=("phase-voltage unbalance limit, upper side (with DR-CVaR margin)",
                "phase-voltage unbalance limit, lower side (with DR-CVaR margin)"),
    element="phase of bus",
    rows=lambda grid: np.asarray(grid.unbalance_nodes, dtype=np.int64),
    scale=lambda grid: float(grid.unbalance_scale),
    present=lambda grid: bool(np.asarray(grid.unbalance_nodes).size),
)

__all__ = ["VOLTAGE_UNBALANCE"]
