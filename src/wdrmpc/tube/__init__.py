"""Ambiguity tubes for the charging stations' batteries (stage 1, offline).

Per station ``SoC(t+1) = SoC(t) + dt P^B(t) + w(t)`` (``A = 1``, ``B = dt``), split
as ``x = z + e``, ``u = v + K e`` with ``e(t+1) = (1 + dt K) e(t) + w(t)``, ``e(0) = 0``.
This package designs ``K``, propagates error samples, bounds the error per step
(WDR-CVaR, SAA, none or static) and tightens the SoC / power limits.
See ``docs/tube.md``.
"""

from __future__ import annotations

from wdrmpc.tube._bounds import TUBE_METHODS, check_tube_method, tube_bounds
from wdrmpc.tube._errors import error_support, propagate_errors
from wdrmpc.tube._gain import (
    closed_loop_factor,
    design_gain,
    stabilising_gain_range,
    validate_gain,
)
from wdrmpc.tube._level_tubes import tube_at_levels
from wdrmpc.tube._plot import plot_tube
from wdrmpc.tube._sets import TightenedSets, tighten
from wdrmpc.tube._stage1 import Stage1Result, compute_stage1

__all__ = [
    "TUBE_METHODS",
    "Stage1Result",
    "TightenedSets",
    "check_tube_method",
    "closed_loop_factor",
    "compute_stage1",
    "design_gain",
    "error_support",
    "plot_tube",
    "propagate_errors",
    "stabilising_gain_range",
    "tighten",
    "tube_at_levels",
    "tube_bounds",
    "validate_gain",
]
