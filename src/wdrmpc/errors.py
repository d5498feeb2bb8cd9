"""Exceptions raised by wdrmpc.

Every input error subclasses :class:`ValueError` and names the element at fault
and, where one exists, the fix.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "DataError",
    "InfeasibleError",
    "NetworkError",
    "OutputError",
    "TubeError",
    "WdrmpcError",
    "shown",
]


class WdrmpcError(Exception):
    """Base class of every wdrmpc-specific exception."""


class NetworkError(WdrmpcError, ValueError):
    """The network is not a valid radial distribution network."""


class ConfigError(WdrmpcError, ValueError):
    """A scenario configuration field is missing, unknown, out of range or contradictory."""


class DataError(WdrmpcError, ValueError):
    """A profile or sample series is malformed (length, gaps, NaN, units, sign)."""


class TubeError(WdrmpcError, ValueError):
    """An ambiguity tube does not fit inside the feasible set of a charging station."""


class OutputError(WdrmpcError, ValueError):
    """An output folder cannot be created or written (a file, read-only, no permission)."""


class InfeasibleError(WdrmpcError, RuntimeError):
    """A stage-2 problem has no feasible point even after the documented fallback."""


def shown(value: object) -> str:
    """``repr`` for messages, with numpy scalars as plain numbers (``nan``, ``5.0``, not
    ``np.float64(nan)``) and numpy arrays as lists."""
    item = getattr(value, "item", None)
    if callable(item) and getattr(value, "ndim", None) == 0:
        value = item()
    elif callable(getattr(value, "tolist", None)):
        value = value.tolist()  # type: ignore[attr-defined]
    return repr(value)
