"""The voltage magnitude limits (p.u.) of every non-root node of the grid (on a
three-phase feeder: its phase nodes and balanced injection nodes; never the rows other
families declare)."""

import numpy as np

from wdrmpc.families._family import Family, GridView, readouts


def _rows(grid: GridView) -> np.ndarray:
    other = [r.nodes for r in readouts(grid)]
    nodes = np.arange(1, grid.n_nodes, dtype=np.int64)
    return np.setdiff1d(nodes, np.concatenate(other)) if other else nodes


VOLTAGE = Family(name="voltage", label="voltage limits", unit="p.u.", soft_name="voltage",
                 reads_pv_days=True, rows=_rows,
                 row_labels=("voltage upper limit (with DR-CVaR margin)",
                             "voltage lower limit (with DR-CVaR margin)"),
                 element="bus")

__all__ = ["VOLTAGE"]
