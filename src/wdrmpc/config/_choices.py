"""The closed sets of config choices, as enums that parse their string values."""

from __future__ import annotations

from enum import StrEnum
from typing import Any

from wdrmpc.errors import ConfigError, shown

__all__ = [
    "Allocation",
    "EVModel",
    "Formulation",
    "Guarantee",
    "JointRows",
    "Method",
    "PHASES",
    "PVControl",
    "PVUnits",
    "ProfileSource",
    "Reformulation",
    "Target",
    "TubeMode",
    "Unbalance",
    "VoltageRows",
]


class _StrEnum(StrEnum):
    """An enum that also accepts its string value (case-insensitive, ``_`` or ``-``)."""

    @classmethod
    def parse(cls, value: Any, field_name: str) -> Any:
        if isinstance(value, cls):
            return value
        if isinstance(value, str):
            key = value.strip().lower().replace("_", "-")
            for member in cls:
                if member.value == key:
                    return member
        choices = ", ".join(repr(m.value) for m in cls)
        raise ConfigError(f"{field_name} = {shown(value)} is not one of {choices}")


class Method(_StrEnum):
    """Closed-loop method: the methods differ only in how the SoC tube is built."""

    WDR_MPC = "wdr-mpc"
    SAA_MPC = "saa-mpc"
    NORMAL_MPC = "normal-mpc"
    STATIC = "static"
    DETERMINISTIC = "deterministic"


class Formulation(_StrEnum):
    """How the distributionally robust CVaR constraints enter the stage-2 LP."""

    EXACT = "exact"
    LIPSCHITZ = "lipschitz"
    PROJECTED = "projected"


class TubeMode(_StrEnum):
    """How tubes are indexed in the receding-horizon loop (FORMULATION section 7)."""

    ABSOLUTE = "absolute"


class Target(_StrEnum):
    """What ``risk.beta`` promises (docs/reliability.md)."""

    JOINT = "joint"  # the whole closed-loop run has no violation
    INDIVIDUAL = "individual"  # each uncertain row on its own (the paper's reading)


class Allocation(_StrEnum):
    """How the joint target is met (docs/reliability.md)."""

    CONFORMAL = "conformal"  # one knob calibrated on the closed loop's outcome
    ITERATIVE = "iterative"  # union bound, budget moved to the active rows
    BONFERRONI = "bonferroni"  # union bound, budget split uniformly
    ROBUST = "robust"  # no budget: the support box schedule


class Guarantee(_StrEnum):
    """Which promise the joint target's calibration makes."""

    #: split conformal risk control: beta on average over the draw of the calibration
    #: and test days, for the plan fitted on the fit days (a theorem)
    MARGINAL = "marginal"
    #: Learn then Test on the same split: for at least ``risk.confidence`` of the draws
    CONFIDENT = "confident"
    #: K-fold estimate for the plan refitted on all days: no finite-sample guarantee
    CROSS_VALIDATED = "cross-validated"
    ROLLING = "rolling"  # over a long stretch of days, online (``wdrmpc backtest`` only)


class Reformulation(_StrEnum):
    """How a DR-CVaR value is evaluated: exactly or by its Lipschitz bound."""

    EXACT = "exact"
    LIPSCHITZ = "lipschitz"


class VoltageRows(_StrEnum):
    """Which voltage limits get LP rows."""

    SCREENED = "screened"  # only where a limit can bind (same optimum)
    ALL = "all"  # a row pair at every non-root node


class Regulators(_StrEnum):
    """``grid.regulators``: how a three-phase feeder's regulators and capacitors act."""

    FROZEN = "frozen"  # at the base solve's taps and states
    OPERATE = "operate"  # OpenDSS's own controls hour by hour on the forecast


class LineariseAt(_StrEnum):
    """``grid.linearise_at``: where LinDist3Flow is linearised."""

    FLAT = "flat"  # balanced 1 p.u. phasors
    OPERATING_POINT = "operating-point"  # each period's own AC solve ("operate" only)


class Unbalance(_StrEnum):
    """The voltage-unbalance measure of ``grid.unbalance`` (FORMULATION section 10,
    docs/network.md "Voltage unbalance"), each with its standard's default limit
    (:data:`UNBALANCE_DEFAULT_MAX`)."""

    #: line-to-line magnitudes' largest deviation from their mean over the mean (ANSI
    #: C84.1 Annex D, NEMA MG1 14.35)
    LVUR = "lvur"
    #: ``|V_2| / |V_1|`` (IEC 61000-4-30, EN 50160)
    VUF = "vuf"
    #: the phase magnitudes' largest deviation from their mean (IEEE Std 112's phase
    #: voltage unbalance rate; the measure of the first three-phase release)
    PVUR = "pvur"


#: Each measure's limit where ``grid.voltage_unbalance_max_pu`` is left out: C84.1's 3 %
#: for LVUR, EN 50160's 2 % for VUF, and the 2 % the phase measure always had.
UNBALANCE_DEFAULT_MAX = {Unbalance.LVUR: 0.03, Unbalance.VUF: 0.02, Unbalance.PVUR: 0.02}


class JointRows(_StrEnum):
    """The LPs of the joint target's candidates."""

    SHARED = "shared"  # one LP for every candidate, warm updates
    PER_CANDIDATE = "per-candidate"  # the per-row rows at each candidate, an LP each


class EVModel(_StrEnum):
    """The charging-demand error model (docs/data.md)."""

    UNIFORM = "uniform"
    POISSON = "poisson"
    ACN = "acn"


class ProfileSource(_StrEnum):
    """Where demand and PV profiles come from."""

    BUILTIN = "builtin"
    SIMBENCH = "simbench"


class PVControl(_StrEnum):
    """How a curtailable PV unit answers its own forecast error: a share of the decision
    rule, like a DG, or a firm setpoint below its worst-case output."""

    SHARE = "share"
    SETPOINT = "setpoint"


class PVUnits(_StrEnum):
    """The PV units: the ``[[pv]]`` tables, or every PV site of the SimBench grid."""

    LISTED = "listed"
    SIMBENCH = "simbench"


#: The phases a device may sit on (three-phase feeders; "abc": balanced on all three, the
#: only value a single-phase network accepts)
PHASES = ("a", "b", "c", "abc")
