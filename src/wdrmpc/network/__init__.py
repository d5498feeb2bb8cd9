"""Radial distribution networks: loading, LinDistFlow and an AC cross-check.

Public API
----------
- :class:`Network`: an immutable radial network in per unit.
- :func:`load_network`: build one from a MATPOWER case (name or ``.m`` path), a
  pandapower net or ``"simbench:<code>"`` (optional extra ``wdrmpc[simbench]``).
- :func:`from_pandapower`: the pandapower conversion with its options.
- :func:`lindistflow`: linearised voltage magnitudes (FORMULATION section 1).
- :func:`ac_power_flow`: full AC power flow of the same injections
  (power-grid-model), for checking LinDistFlow.
- :func:`available_cases`: the MATPOWER case names that :func:`load_network` knows.

Three-phase feeders (optional extra ``wdrmpc[threephase]``, FORMULATION section 10)
------------------------------------------------------------------------------------
- :class:`PhaseNetwork`: a radial unbalanced feeder, one node per (bus, phase), with its
  branch ratings (``rating_amps``, ``emerg_amps``, ``rating_kva``) and what the reader left
  out (``ignored``, ``voltage_dependent_loads``, ``dead_nodes``).
- :func:`load_feeder`: ``"ieee13" | "ieee34" | "ieee123" | "ieee9500" | "dss:<path>"``
  (also through :func:`load_network`); :func:`available_feeders` lists the names.
- :func:`lindist3flow`, :class:`LinDist3Flow`: LinDist3Flow voltages and their sparse
  sensitivities, the lossless branch flows and their series losses; built around balanced
  1 p.u. phasors or at an :class:`OperatingPoint` (a solved AC state, exact there).
- :func:`base_voltages`: LinDist3Flow against OpenDSS at the feeder's own loads.
- :class:`DssFlow`: the feeder's OpenDSS circuit compiled once and re-solved for other
  loads and added injections (the AC check of three-phase runs), with the AC branch
  currents;
  :func:`daily_load_shape`: the feeder's own 24-hour load shape (``data.demand = "feeder"``).
- :func:`operate`: the feeder's own RegControls and CapControls run by OpenDSS over an
  hour-by-hour forecast, a :class:`ControlSchedule` (taps and capacitor states per hour,
  tap operations, the network and model rebuilt at each hour's taps);
  :func:`network_at`: a network at other ratios and capacitor injections.
"""

from __future__ import annotations

from wdrmpc.network._ac import ac_power_flow
from wdrmpc.network._dssflow import DssFlow, daily_load_shape
from wdrmpc.network._lindist3flow import (
    LinDist3Flow,
    OperatingPoint,
    base_voltages,
    lindist3flow,
)
from wdrmpc.network._lindistflow import lindistflow, tree_voltages
from wdrmpc.network._loader import available_cases, load_network
from wdrmpc.network._model import (
    Network,
    breadth_first,
    cumulative_impedance,
    path_matrix_from_parent,
)
from wdrmpc.network._operating import ControlSchedule, network_at, operate
from wdrmpc.network._pandapower import (
    SIMBENCH_MV_CODES,
    bus_map,
    from_pandapower,
    run_pandapower_loads_only,
    simbench_net,
)
from wdrmpc.network._threephase import PhaseNetwork, available_feeders, load_feeder

__all__ = [
    "SIMBENCH_MV_CODES",
    "run_pandapower_loads_only",
    "ControlSchedule",
    "DssFlow",
    "LinDist3Flow",
    "OperatingPoint",
    "Network",
    "PhaseNetwork",
    "available_feeders",
    "base_voltages",
    "lindist3flow",
    "load_feeder",
    "network_at",
    "operate",
    "breadth_first",
    "cumulative_impedance",
    "daily_load_shape",
    "path_matrix_from_parent",
    "ac_power_flow",
    "available_cases",
    "bus_map",
    "simbench_net",
    "from_pandapower",
    "lindistflow",
    "load_network",
    "tree_voltages",
]
