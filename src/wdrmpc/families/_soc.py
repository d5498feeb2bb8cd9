"""The SoC limits of every station's battery (MWh; FORMULATION (4), the tightened set)."""

import numpy as np

from wdrmpc.families._family import Family

SOC = Family(
    name="soc", label="SoC limits", unit="MWh", soft_name="SoC", reads_pv_days=False,
    row_labels=("tightened SoC set, upper side", "tightened SoC set, lower side"),
    element="station at bus",
    device=lambda s: (s.soc, s.soc_lo, s.soc_hi),
    units=lambda grid: np.asarray(grid.station_nodes),
)

__all__ = ["SOC"]
