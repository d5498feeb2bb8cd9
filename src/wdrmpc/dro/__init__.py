"""Wasserstein distributionally robust CVaR: exact, Lipschitz and projected forms.

The ambiguity set is the type-1 Wasserstein ball (l1 ground metric, so the dual norm
is l_inf) of radius ``epsilon`` around the empirical distribution of ``N`` samples,
optionally restricted to a box support ``(lo, hi)``. ``CVaR_beta(X) = min_w w +
E[(X - w)_+] / (1 - beta)`` is the upper-tail CVaR.
"""

from __future__ import annotations

from wdrmpc.dro._allocation import (
    FAMILY_FIELDS,
    AllocationSummary,
    RiskAllocation,
    iterative_update,
)
from wdrmpc.dro._blocks import DRBlock, dr_cvar_block
from wdrmpc.dro._cvar import empirical_cvar, worst_case_cvar_columns
from wdrmpc.dro._exact import worst_case_cvar, worst_case_cvar_batch, worst_case_expectation
from wdrmpc.dro._level_cvar import (
    Exact1D,
    LipschitzRows,
    cvar_levels_1d,
    lipschitz_levels,
    robust_rows,
    smallest_budget,
)
from wdrmpc.dro._projection import VoltageCuts, kappa, voltage_cuts
from wdrmpc.dro._radius import RadiusRule, RadiusSelection, select_radius
from wdrmpc.dro._validate import check_beta, check_epsilon

__all__ = [
    "FAMILY_FIELDS",
    "DRBlock",
    "Exact1D",
    "LipschitzRows",
    "AllocationSummary",
    "RiskAllocation",
    "check_beta",
    "check_epsilon",
    "cvar_levels_1d",
    "iterative_update",
    "lipschitz_levels",
    "robust_rows",
    "smallest_budget",
    "dr_cvar_block",
    "RadiusRule",
    "RadiusSelection",
    "VoltageCuts",
    "empirical_cvar",
    "kappa",
    "select_radius",
    "voltage_cuts",
    "worst_case_cvar",
    "worst_case_cvar_batch",
    "worst_case_cvar_columns",
    "worst_case_expectation",
]
