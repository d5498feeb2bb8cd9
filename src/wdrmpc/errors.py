"""Exceptions raised by wdrmpc.

Every input error subclasses :class:`ValueError` and names the element at fault
and, where one exists, the fix.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

__all__ = [
    "ConfigError",
    "DataError",
    "HardInfeasibleError",
    "InfeasibleError",
    "NetworkError",
    "NetworkValidationError",
    "OutputError",
    "SolverInputError",
    "SummaryError",
    "TubeError",
    "ValidationProblem",
    "WdrmpcError",
    "shown",
]


class WdrmpcError(Exception):
    """Base class of every wdrmpc-specific exception."""


class NetworkError(WdrmpcError, ValueError):
    """The network is not a valid radial distribution network."""


@dataclass(frozen=True)
class ValidationProblem:
    """One problem a validation found: which element, which field, which ids, and why.

    ``element`` is the kind of thing at fault (``"bus"``, ``"line"``, or ``"network"`` for
    a whole array or a scalar), ``field`` the input it was read from (``"r"``,
    ``"parent"``, ``"base_kv"``), ``ids`` the bus numbers involved (a line is named by the
    bus it feeds; empty for a whole array) and ``message`` the sentence a user reads.
    The readers use the same record: ``element`` is then also a table or an element
    class (``"trafo"``, ``"ext_grid"``, ``"isource"``), ``field`` a column of the input
    (``"BR_B"``, ``"tap_pos"``), and a branch is named by its two end buses (an OpenDSS
    element by its name in the message, ``ids`` empty).
    """

    element: str
    field: str
    ids: tuple[int, ...]
    message: str

    def __str__(self) -> str:
        return self.message


class NetworkValidationError(NetworkError):
    """A network's arrays (or a reader's input) hold one or more problems, every one of
    them listed.

    ``problems`` holds each :class:`ValidationProblem`; the message is the one problem's
    sentence, or a numbered list of all of them (past :attr:`SHOWN` problems, a count of
    the rest: a transmission case read as a feeder has thousands).
    """

    #: the most problems the message lists one by one
    SHOWN = 100

    def __init__(self, problems: Iterable[ValidationProblem], network: str = "") -> None:
        self.problems = tuple(problems)
        self.network = network
        if len(self.problems) == 1:
            text = self.problems[0].message
        else:
            where = f"network {network!r}" if network else "the network"
            text = f"{where} has {len(self.problems)} problems:\n" + "\n".join(
                f"  {i}. {p.message}" for i, p in enumerate(self.problems[:self.SHOWN], 1))
            if len(self.problems) > self.SHOWN:
                text += (f"\n  ... and {len(self.problems) - self.SHOWN} more (every one is "
                         "in the error's problems)")
        super().__init__(text)

    def __reduce__(self) -> tuple[object, ...]:
        return (type(self), (self.problems, self.network))


class ConfigError(WdrmpcError, ValueError):
    """A scenario configuration field is missing, unknown, out of range or contradictory."""


class DataError(WdrmpcError, ValueError):
    """A profile or sample series is malformed (length, gaps, NaN, units, sign)."""


class TubeError(WdrmpcError, ValueError):
    """An ambiguity tube does not fit inside the feasible set of a charging station."""


class OutputError(WdrmpcError, ValueError):
    """An output folder cannot be created or written (a file, read-only, no permission)."""


class SummaryError(WdrmpcError, ValueError):
    """A run summary (``summary.json``) does not have the layout of a known schema version."""


class InfeasibleError(WdrmpcError, RuntimeError):
    """A stage-2 problem has no feasible point even after the documented fallback."""


class HardInfeasibleError(InfeasibleError):
    """A stage-2 problem has no feasible point and the caller asked for no soft fallback
    (the joint target's calibration: a plan that needs slack fails every day anyway)."""


class SolverInputError(WdrmpcError, RuntimeError):
    """An LP holds numbers its solver cannot take (NaN, infinite or beyond the solver's
    infinity); the message names the LP, the array and the first entry at fault."""


def shown(value: object) -> str:
    """``repr`` for messages, with numpy scalars as plain numbers (``nan``, ``5.0``, not
    ``np.float64(nan)``) and numpy arrays as lists."""
    item = getattr(value, "item", None)
    tolist = getattr(value, "tolist", None)
    if callable(item) and getattr(value, "ndim", None) == 0:
        value = item()
    elif callable(tolist):
        value = tolist()
    return repr(value)
