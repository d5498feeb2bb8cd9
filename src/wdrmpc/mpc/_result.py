"""What a stage-2 period returns: its status, costs, plan and the elements that needed
slack in a soft-fallback period."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from wdrmpc.mpc._phase import phase_violation
from wdrmpc.mpc._spec import Stage2Spec, margin_unit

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

    family: str  # voltage upper/lower, generator upper/lower, SoC lower/upper
    label: str  # the family in words, e.g. "voltage upper limit (with DR-CVaR margin)"
    element: str  # "bus", "generator at bus", "station at bus"
    bus: int | str  # a three-phase feeder's bus whose OpenDSS name is not a number: the name
    step: int  # horizon step of the period
    slot: int  # absolute slot t0 + step
    amount: float
    unit: str  # p.u., MW or MWh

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


def describe_violations(spec: Stage2Spec, t0: int, slack: dict[str, np.ndarray]
                        ) -> tuple[Violation, ...]:
    """Every element of a soft period's plan that needed slack, by family."""
    lines = spec.row_nodes  # slack column i of a voltage family is row node i
    units = np.concatenate([spec.gen_nodes, [0] if spec.substation_in_rule else []])
    names = {
        "s_vu": ("voltage upper", "voltage upper limit (with DR-CVaR margin)", "bus", lines,
                 "p.u."),
        "s_vl": ("voltage lower", "voltage lower limit (with DR-CVaR margin)", "bus", lines,
                 "p.u."),
        "s_gu": ("generator upper", "generator upper limit (with DR-CVaR margin)",
                 "generator at bus", units, "MW"),
        "s_gl": ("generator lower", "generator lower limit (with DR-CVaR margin)",
                 "generator at bus", units, "MW"),
        "s_zl": ("SoC lower", "tightened SoC set, lower side", "station at bus",
                 spec.station_nodes, "MWh"),
        "s_zh": ("SoC upper", "tightened SoC set, upper side", "station at bus",
                 spec.station_nodes, "MWh"),
    }
    out = []
    for key, values in slack.items():
        family, label, kind, nodes, unit = names[key]
        for k, i in zip(*np.nonzero(values > _SLACK_TOL), strict=True):
            what, element = (margin_unit(spec, int(i), label) if key in ("s_gu", "s_gl")
                             else (label, kind))
            v = Violation(
                family=family, label=what, element=element, bus=spec.bus_label(int(nodes[i])),
                step=int(k), slot=t0 + int(k), amount=float(values[k, i]), unit=unit,
            )
            out.append(v if spec.phases is None or kind != "bus"
                       else phase_violation(spec, int(nodes[i]), v))
    return tuple(out)


class PlanVoltages:
    """The spec's sensitivity columns the LP and the plan's voltages use."""

    def __init__(self, spec: Stage2Spec) -> None:
        self.all_r_gen = spec.sensitivity_to(spec.gen_nodes)[1:]  # (L, G), every non-root
        self.all_x_gen = spec.sensitivity_to(spec.gen_nodes, reactive=True)[1:]
        self.all_r_st = spec.sensitivity_to(spec.station_nodes)[1:]

    def voltages(self, v_const: np.ndarray, pg: np.ndarray, qg: np.ndarray, pb: np.ndarray
                 ) -> np.ndarray:
        """(Tc, L) LinDistFlow voltages of every non-root node at the plan's injections."""
        out: np.ndarray = (v_const[:, 1:] + pg @ self.all_r_gen.T + qg @ self.all_x_gen.T
                           - pb @ self.all_r_st.T)
        return out
