"""Time axis shared by every series: absolute slots ``t = 0 .. H-1``.

Slot ``t`` starts ``start_hour + t * dt_h`` hours after midnight of day 0. Built-in
profiles are hourly daily profiles that repeat every 24 h, so a horizon that runs
past the first day wraps to the next day with the same profile.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from wdrmpc.errors import DataError, shown

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = [
    "check_builtin_resolution", "clock_axis", "hour_of_day", "slot_of_day", "slots_per_day",
]


def slots_per_day(dt_h: float) -> int:
    """Number of slots in 24 h; raise :class:`DataError` unless ``24 / dt_h`` is whole.

    Parameters
    ----------
    dt_h : float
        Slot length in hours.

    Returns
    -------
    int
        ``24 / dt_h``.
    """
    if not np.isfinite(dt_h) or dt_h <= 0:
        raise DataError(f"time.dt_h = {shown(dt_h)} must be a positive number of hours")
    n = 24.0 / dt_h
    if abs(n - round(n)) > 1e-9:
        raise DataError(f"time.dt_h = {dt_h} h does not divide a day (24 / dt_h = {n:g}); "
                        "use a slot length such as 1, 0.5 or 0.25 h")
    return round(n)


def slot_of_day(n_slots: int, dt_h: float, start_hour: float) -> np.ndarray:
    """Index of each slot within its day, ``(start_hour / dt_h + t) mod slots_per_day``.

    Parameters
    ----------
    n_slots : int
        ``H``, the number of slots.
    dt_h : float
        Slot length in hours.
    start_hour : float
        Hour of day at which slot 0 starts; a multiple of ``dt_h``.

    Returns
    -------
    numpy.ndarray
        ``(H,)`` int.
    """
    if n_slots < 1:
        raise DataError(f"n_slots = {n_slots} must be at least 1")
    per_day = slots_per_day(dt_h)
    first = start_hour / dt_h
    if abs(first - round(first)) > 1e-9:
        raise DataError(f"time.start_hour = {start_hour} is not a multiple of time.dt_h = {dt_h}")
    return (round(first) + np.arange(n_slots)) % per_day


def hour_of_day(n_slots: int, dt_h: float, start_hour: float) -> np.ndarray:
    """Whole hour of day in which each slot starts, ``floor(start_hour + t dt_h) mod 24``.

    Parameters
    ----------
    n_slots : int
        ``H``.
    dt_h : float
        Slot length in hours.
    start_hour : float
        Hour of day at which slot 0 starts.

    Returns
    -------
    numpy.ndarray
        ``(H,)`` int in ``0 .. 23``.

    Examples
    --------
    >>> hour_of_day(4, 1.0, 22).tolist()
    [22, 23, 0, 1]
    """
    sod = slot_of_day(n_slots, dt_h, start_hour)
    return np.floor(sod * dt_h + 1e-9).astype(int) % 24


def check_builtin_resolution(dt_h: float, what: str) -> None:
    """Raise :class:`DataError` when built-in hourly data is asked for at ``dt_h != 1``.

    Parameters
    ----------
    dt_h : float
        Slot length in hours.
    what : str
        The series, named in the message.
    """
    if abs(dt_h - 1.0) > 1e-12:
        raise DataError(
            f"the built-in {what} profile is hourly, but time.dt_h = {dt_h} h; pass your own "
            f"{what} data at {dt_h} h resolution (a CSV or Parquet file with a timestamp "
            "column, see docs/data.md)"
        )


def clock_axis(ax: Axes, start_hour: float, unit_h: float = 1.0) -> None:
    """Label a matplotlib x axis whose value ``x`` is ``x * unit_h`` hours after
    ``start_hour`` with the clock time of day (``08:00``, ``14:30``, ...)."""
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    def label(x: float, _pos: int) -> str:
        minutes = round((start_hour + x * unit_h) * 60) % (24 * 60)
        return f"{minutes // 60:02d}:{minutes % 60:02d}"

    axis = ax.xaxis
    axis.set_major_locator(MaxNLocator(nbins=12, steps=[1, 2, 3, 4, 6], integer=True))
    axis.set_major_formatter(FuncFormatter(label))
    ax.set_xlabel("time of day")
