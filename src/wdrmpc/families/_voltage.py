"""The voltage magnitude limits (p.u.) of every non-root node that is a voltage (on a
three-phase feeder: its phase nodes and balanced injection nodes; never another family's
readout rows)."""

import numpy as np

from wdrmpc.families._family import Family, GridView, readouts


def _rows(grid: GridView) -> np.ndarray:
    other = [np.asarray(grid.unbalance_nodes, dtype=np.int64),
             *(r.nodes for r in readouts(grid))]
    return np.setdiff1d(np.arange(1, grid.n_nodes, dtype=np.int64), np.concatenate(other))


VOLTAGE = Family(name="voltage", label="voltage limits", unit="p.u.", soft_name="voltage",
                 reads_pv_days=True, rows=_rows,
                 row_labels=("voltage upper limit (with DR-CVaR margin)",
                             "voltage lower limit (with DR-CVaR margin)"),
                 element="bus")

__all__ = ["VOLTAGE"]
