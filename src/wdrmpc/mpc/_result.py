"""What a stage-2 period returns: its status, costs, plan and the elements that needed
slack in a soft-fallback period."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from wdrmpc.families import (
    CURTAILMENT,
    GENERATOR,
    SOC,
    SUBSTATION,
    Family,
    Side,
    by_name,
    network_owner,
)
from wdrmpc.mpc._spec import Stage2Spec

__all__ = ["PeriodResult", "PeriodStatus", "PlanVoltages", "Violation", "describe_violations"]

#: Slack above which an element counts as violated in a soft period.
_SLACK_TOL = 1e-7


class PeriodStatus(str, Enum):  # noqa: UP042 (str(status) names the member, as logs show it)
    """Outcome of one period's solve."""

    OPTIMAL = "optimal"
    SOFT = "soft"  # hard problem infeasible; soft-constrained fallback applied


@dataclass(frozen=True)
class Violation:
    """One element of a soft-fallback period that needed slack."""

    family: str  # a family's name (wdrmpc.families.REGISTRY): "voltage", "soc", ...
    side: Side
    label: str  # the rows in words, e.g. "voltage upper limit (with DR-CVaR margin)"
    element: str  # "bus", "generator at bus", "station at bus", "phase a of bus"
    bus: int | str  # a three-phase feeder's bus whose OpenDSS name is not a number: the name
    step: int  # horizon step of the period
    slot: int  # absolute slot t0 + step
    amount: float
    unit: str  # the family's: p.u., MW or MWh

    @property
    def limit(self) -> str:
        """The side of the family's limits in words, as reports group them
        (``"voltage lower"``, ``"SoC upper"``)."""
        return by_name(self.family).limit(self.side)

    def __str__(self) -> str:
        return (f"{self.label} violated by {self.amount:.3g} {self.unit} at step {self.step} "
                f"(slot {self.slot}) of {self.element} {self.bus}")


@dataclass(frozen=True)
class PeriodResult:
    """What one period returns: status, costs, times, the applied action and the plan."""

    t0: int
    status: PeriodStatus
    objective: float
    cost_parts: dict[str, float]
    update_s: float
    solve_s: float
    iterations: int
    applied: dict[str, np.ndarray]
    plan: dict[str, np.ndarray]
    violations: tuple[str, ...] = field(default=())
    violation_details: tuple[Violation, ...] = field(default=())

    @property
    def online_s(self) -> float:
        """Build update plus solve time of this period."""
        return self.update_s + self.solve_s


#: The soft problem's slack columns: the side of the limit each relaxes.
_SLACK_SIDE = {"s_vu": Side.UPPER, "s_vl": Side.LOWER, "s_gu": Side.UPPER,
               "s_gl": Side.LOWER, "s_zh": Side.UPPER, "s_zl": Side.LOWER}


def _margin_family(spec: Stage2Spec, i: int) -> Family:
    """The family of margin row ``i``: a DG's, a PV unit's curtailment, the substation."""
    if i >= spec.unit_nodes.size:
        return SUBSTATION
    return CURTAILMENT if i >= spec.n_dg else GENERATOR


def describe_violations(spec: Stage2Spec, t0: int, slack: dict[str, np.ndarray]
                        ) -> tuple[Violation, ...]:
    """Every element of a soft period's plan that needed slack, by family."""
    lines = spec.row_nodes  # slack column i of a voltage family is row node i
    units = np.concatenate([spec.unit_nodes, [0] if spec.substation_in_rule else []])
    net, owner = network_owner(spec)  # each voltage row's family: voltage or unbalance
    out = []
    for key, values in slack.items():
        side = _SLACK_SIDE[key]
        for k, i in zip(*np.nonzero(values > _SLACK_TOL), strict=True):
            amount = float(values[k, i])
            if key in ("s_vu", "s_vl"):
                node = int(lines[i])
                fam = net[owner[node]]
                element = spec.grid.element(node)  # "bus", "phase a of bus"
                amount /= float(fam.row_scale(spec, np.array([node]))[0])
            elif key in ("s_gu", "s_gl"):
                node, fam = int(units[i]), _margin_family(spec, int(i))
                element = fam.element
            else:
                node, fam = int(spec.station_nodes[i]), SOC
                element = fam.element
            out.append(Violation(
                family=fam.name, side=side, label=fam.row_label(side), element=element,
                bus=spec.bus_label(node), step=int(k), slot=t0 + int(k), amount=amount,
                unit=fam.unit))
    return tuple(out)


class PlanVoltages:
    """The spec's sensitivity columns the LP and the plan's voltages use."""

    def __init__(self, spec: Stage2Spec) -> None:
        self.all_r_gen = spec.sensitivity_to(spec.unit_nodes)[1:]  # (L, G), every non-root
        self.all_x_gen = spec.sensitivity_to(spec.unit_nodes, reactive=True)[1:]
        self.all_r_st = spec.sensitivity_to(spec.station_nodes)[1:]

    def voltages(self, v_const: np.ndarray, pg: np.ndarray, qg: np.ndarray, pb: np.ndarray
                 ) -> np.ndarray:
        """(Tc, L) LinDistFlow voltages of every non-root node at the plan's injections."""
        out: np.ndarray = (v_const[:, 1:] + pg @ self.all_r_gen.T + qg @ self.all_x_gen.T
                           - pb @ self.all_r_st.T)
        return out
