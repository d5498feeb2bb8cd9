"""Scenario time series: demand, PV history, prices, EV charging demand and disturbances.

Built-in sources are offline (BDEW load profiles, NREL TMY weather through pvlib) or
documented synthetic models; see ``docs/data.md``. Everything random takes a
:class:`numpy.random.Generator`. pvlib is imported only when PV is computed.
"""

from __future__ import annotations

from wdrmpc.data._bundle import BUNDLE_FILES, plot_profiles, profiles_frame, write_data_bundle
from wdrmpc.data._dated import DatedHistory, dated_history
from wdrmpc.data._day import LivedDay, day_scenario
from wdrmpc.data._demand import builtin_demand_day, demand_multiplier
from wdrmpc.data._ev import (
    DisturbanceModel,
    PoissonSessionDisturbance,
    PoissonSessionParams,
    UniformDisturbance,
    builtin_ev_day,
    ev_demand_pred_mw,
)
from wdrmpc.data._io import SERIES_KINDS, read_series
from wdrmpc.data._load import Scenario, load_scenario
from wdrmpc.data._price import builtin_price_day, price_per_mwh
from wdrmpc.data._pv import PvHistory, pv_days_per_unit, split_pv_days
from wdrmpc.data._scenario import EV_MODELS, ScenarioData, build_scenario_data, from_config
from wdrmpc.data._simbench import dispatchable_units, expand_pv_units, simbench_year, unit_profiles
from wdrmpc.data._time import clock_axis, hour_of_day, slot_of_day

__all__ = [
    "dispatchable_units",
    "simbench_year",
    "unit_profiles",
    "BUNDLE_FILES",
    "EV_MODELS",
    "SERIES_KINDS",
    "DatedHistory",
    "DisturbanceModel",
    "LivedDay",
    "PoissonSessionDisturbance",
    "PoissonSessionParams",
    "PvHistory",
    "Scenario",
    "ScenarioData",
    "UniformDisturbance",
    "build_scenario_data",
    "builtin_demand_day",
    "builtin_ev_day",
    "builtin_price_day",
    "dated_history",
    "day_scenario",
    "demand_multiplier",
    "ev_demand_pred_mw",
    "expand_pv_units",
    "from_config",
    "clock_axis",
    "hour_of_day",
    "load_scenario",
    "plot_profiles",
    "price_per_mwh",
    "profiles_frame",
    "pv_days_per_unit",
    "read_series",
    "slot_of_day",
    "split_pv_days",
    "write_data_bundle",
]
