"""The charging and discharging power limits of every station's battery (MW)."""

import numpy as np

from wdrmpc.families._family import Family

CHARGING_POWER = Family(
    name="charging_power", label="battery power limits", unit="MW",
    soft_name="charging power", reads_pv_days=False,
    row_labels=("charging power limit", "discharging power limit"), element="station at bus",
    device=lambda s: (s.pb, s.pb_lo, s.pb_hi),
    units=lambda grid: np.asarray(grid.station_nodes),
)

__all__ = ["CHARGING_POWER"]
