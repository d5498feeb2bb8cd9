"""The ``[grid]`` unbalance settings: the measure (``grid.unbalance``), its limit and the
margin of the LVUR and VUF rows (docs/network.md, "Voltage unbalance")."""

from __future__ import annotations

from typing import Any

from wdrmpc.config._checks import _check, _finite, _parse_choices
from wdrmpc.config._choices import UNBALANCE_DEFAULT_MAX, Unbalance

__all__ = ["DEFAULT_UNBALANCE_MARGIN", "check_unbalance", "unbalance_limit",
           "unbalance_margin"]

#: The LVUR and VUF rows' margin where ``grid.unbalance_margin_pu`` is left out: above the
#: largest model error against OpenDSS measured on the IEEE feeders (0.41 points, IEEE
#: 9500's LVUR at the base load; docs/network.md).
DEFAULT_UNBALANCE_MARGIN = 0.005


def check_unbalance(grid: Any) -> None:
    """``grid.unbalance`` as its enum (a named error otherwise), the limit and the margin
    positive and finite, the margin below the limit."""
    _parse_choices(grid, "grid", {"unbalance": Unbalance})
    for name in ("voltage_unbalance_max_pu", "unbalance_margin_pu"):
        value = getattr(grid, name)
        if value is None:
            continue
        _finite(value, f"grid.{name}")
        _check(value > 0 or (name == "unbalance_margin_pu" and value == 0),
               f"grid.{name} = {value} must be > 0"
               + (" (or 0: no margin)" if name == "unbalance_margin_pu" else "")
               + " (a share: 0.03 is 3 %), or left out for the default")
    if grid.unbalance is not Unbalance.PVUR:
        _check(unbalance_margin(grid) < unbalance_limit(grid),
               f"grid.unbalance_margin_pu = {unbalance_margin(grid)} must be below the "
               f"{grid.unbalance.value} limit grid.voltage_unbalance_max_pu = "
               f"{unbalance_limit(grid)}: lower the margin or raise the limit")


def unbalance_limit(grid: Any) -> float:
    """The limit of ``grid.unbalance``: the setting, or the standard's default."""
    value = grid.voltage_unbalance_max_pu
    return float(UNBALANCE_DEFAULT_MAX[grid.unbalance] if value is None else value)


def unbalance_margin(grid: Any) -> float:
    """The LVUR and VUF rows' margin: the setting, or :data:`DEFAULT_UNBALANCE_MARGIN`."""
    value = grid.unbalance_margin_pu
    return float(DEFAULT_UNBALANCE_MARGIN if value is None else value)
