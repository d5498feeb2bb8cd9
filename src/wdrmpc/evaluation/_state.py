"""The device limits of a run, and one slot's realised device quantities as the
families read them (:class:`wdrmpc.families.SlotState`), for both the plain and the
fast evaluation."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wdrmpc.families import SlotState

if TYPE_CHECKING:
    from wdrmpc.simulation import ClosedLoop

__all__ = ["DeviceLimits", "device_limits", "slot_state"]


@dataclass(frozen=True, eq=False)
class DeviceLimits:
    """The stations' limits as ``(S, 1)`` columns, and the substation's (MW)."""

    soc_lo: np.ndarray
    soc_hi: np.ndarray
    pb_lo: np.ndarray
    pb_hi: np.ndarray
    p0_lo: float
    p0_hi: float
    n_dg: int


def device_limits(loop: ClosedLoop) -> DeviceLimits:
    """The limits of the run's stations (the configured, not the tightened, sets) and of
    its substation import."""
    st = loop.config.stations
    spec = loop.spec

    def col(values: list[float]) -> np.ndarray:
        return np.asarray(values, dtype=float).reshape(-1, 1)

    return DeviceLimits(
        soc_lo=col([x.soc_min_mwh for x in st]), soc_hi=col([x.capacity_mwh for x in st]),
        pb_lo=-col([x.p_discharge_max_mw for x in st]),
        pb_hi=col([x.p_charge_max_mw for x in st]),
        p0_lo=float(spec.substation_p_min_mw), p0_hi=float(spec.substation_p_max_mw),
        n_dg=spec.n_dg)


def slot_state(lim: DeviceLimits, *, soc: np.ndarray, pb: np.ndarray, pg: np.ndarray,
               pg_lo: np.ndarray, pg_hi: np.ndarray, p0: np.ndarray) -> SlotState:
    """One slot's realised quantities (element axis first, realisations last)."""
    return SlotState(soc=soc, soc_lo=lim.soc_lo, soc_hi=lim.soc_hi, pb=pb, pb_lo=lim.pb_lo,
                     pb_hi=lim.pb_hi, pg=pg, pg_lo=pg_lo, pg_hi=pg_hi, n_dg=lim.n_dg,
                     p0=p0, p0_lo=lim.p0_lo, p0_hi=lim.p0_hi)
