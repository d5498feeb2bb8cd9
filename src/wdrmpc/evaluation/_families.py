"""The constraint families the evaluation counts, and which of them ``joint`` covers."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from wdrmpc.evaluation import _unbalance as _ub

if TYPE_CHECKING:
    from wdrmpc.mpc import Stage2Spec

__all__ = ["DIAGNOSTICS", "FAMILIES", "families", "joint_families"]

FAMILIES = ("soc", "charging_power", "generator", "voltage")
#: The substation import: the slack bus, which balances the battery feedback ``K e``; the
#: plan keeps its limits with a margin over the feedback's tube
#: (:func:`wdrmpc.mpc.feedback_margins`). Part of ``joint`` whenever one of its
#: limits is finite (:func:`joint_families`), reported on its own otherwise.
DIAGNOSTICS = ("substation",)
_TOL = 1e-7


def families(spec: Stage2Spec) -> tuple[str, ...]:
    """:data:`FAMILIES`, and ``voltage_unbalance`` on a three-phase feeder with unbalance
    rows (:class:`~wdrmpc.mpc.PhaseSpec`)."""
    return (*FAMILIES, "voltage_unbalance") if _ub.unbalance_nodes(spec).size else FAMILIES


def joint_families(spec: Stage2Spec) -> tuple[str, ...]:
    """The families whose violations count in ``joint``: every configured limit."""
    lo = float(spec.substation_p_min_mw)
    hi = float(spec.substation_p_max_mw)
    if np.isfinite(lo) or np.isfinite(hi):
        return (*families(spec), "substation")
    return families(spec)
