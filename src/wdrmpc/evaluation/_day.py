"""One realised day: what an operator sees after living the day the plan was made for.

:func:`realised_day` takes a closed loop and the day's own disturbance and PV error
sequence (one of each, not a sample of test days) and reports, per family of
:mod:`wdrmpc.families`, the largest violation and whether it held; the slots with a
violation of a family counted in ``joint``; the realised cost of the actions (the
decision rule's and the feedback's response included) and the curtailed energy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from wdrmpc.evaluation._fast import fold_days, fold_violations, voltage_groups
from wdrmpc.evaluation._reliability import realise
from wdrmpc.families import TOL, counted_names, present
from wdrmpc.mpc import cost_parts

if TYPE_CHECKING:
    from wdrmpc.simulation import ClosedLoop

__all__ = ["DayOutcome", "realised_day"]


@dataclass(frozen=True)
class DayOutcome:
    """The realised day of a closed loop.

    Attributes
    ----------
    worst : dict
        Family name -> largest violation over the day, in the family's unit (0: none).
    held : bool
        No family counted in ``joint`` was violated in any slot.
    violation_slots : numpy.ndarray
        ``(Tl,)`` bool, the slots with a violation of a counted family.
    cost : dict
        Realised cost by part and ``"total"`` ($), as :func:`wdrmpc.mpc.cost_parts`.
    curtailment_mwh : float
        Energy the curtailment units took off the PV units over the day.
    """

    worst: dict[str, float]
    held: bool
    violation_slots: np.ndarray = field(repr=False)
    cost: dict[str, float]
    curtailment_mwh: float
    counted: tuple[str, ...] = ()

    def held_family(self, name: str) -> bool:
        """Whether family ``name`` held all day."""
        return bool(self.worst[name] <= TOL)


def realised_day(loop: ClosedLoop, w: np.ndarray, xi: np.ndarray) -> DayOutcome:
    """The closed loop ``loop`` lived on one day.

    Parameters
    ----------
    loop : ClosedLoop
    w : numpy.ndarray
        ``(>=Tl, S)`` the day's disturbance sequence (MWh per slot).
    xi : numpy.ndarray
        ``(>=Tl, R)`` the day's PV errors against the plan's forecast (MW).

    Returns
    -------
    DayOutcome
    """
    spec = loop.spec
    tl = loop.pg.shape[0]
    w1 = np.asarray(w, dtype=float)[None, :tl]
    x1 = np.asarray(xi, dtype=float)[None, :tl]
    fold = fold_days(spec.network_errors(x1))
    groups = voltage_groups(loop, fold)
    names = (*(f.name for f in present(spec)), "joint")
    per_slot = {k: np.zeros(tl, dtype=np.int64) for k in names}
    viol = fold_violations(loop, w1, x1, np.zeros(1, dtype=np.int64), fold, groups, 1,
                           per_slot)
    worst = {k: float(v[0]) for k, v in viol.items()}
    in_joint = counted_names(spec)
    held = not any(worst[k] > TOL for k in in_joint)
    real = realise(loop, w1, x1)
    pb = real.pb[0]
    cost = cost_parts(spec, real.pg[0], real.p0[0], pb, np.abs(pb), spec.price_per_mwh[:tl])
    cost["total"] = float(sum(cost.values()))
    cut = -real.pg[0][:, spec.n_dg:].sum() * spec.dt_h if spec.curtail_pv.size else 0.0
    return DayOutcome(worst=worst, held=held, violation_slots=per_slot["joint"] > 0,
                      cost=cost, curtailment_mwh=float(max(cut, 0.0)), counted=in_joint)
