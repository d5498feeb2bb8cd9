"""Validated reader of user time series (CSV or Parquet with a timestamp column).

Each row is one slot; the timestamps must be strictly increasing with a constant step of
``dt_h`` hours. Every problem raises :class:`~wdrmpc.errors.DataError` naming the file,
the row (its timestamp) and the column.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wdrmpc.errors import DataError, shown

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["SERIES_KINDS", "read_series"]

#: kind -> (unit, lower bound, upper bound) of its values; ``None`` = unbounded.
SERIES_KINDS: dict[str, tuple[str, float | None, float | None]] = {
    "demand": ("multiplier or MW (normalised by its peak)", 0.0, None),
    "price": ("$/MWh", -10_000.0, 10_000.0),
    "pv": ("per unit of the array rating", 0.0, 1.05),
    "ev": ("MW", 0.0, 100.0),
}

_UNIT_HINT = {
    "price": "prices must be in $/MWh (a price in $/kWh is 1000 times smaller)",
    "pv": "PV must be per unit of the array rating in [0, 1] (divide MW by the rating)",
    "ev": "charging demand must be in MW (a value above 100 MW suggests kW)",
}


def read_series(
    path: str | Path,
    *,
    columns: Sequence[str],
    kind: str,
    dt_h: float = 1.0,
    timestamp_column: str = "timestamp",
    min_rows: int | None = None,
    only_prefix: str | None = None,
) -> pd.DataFrame:
    """Read and validate columns of a time series file.

    Parameters
    ----------
    path : str or pathlib.Path
        ``.csv`` or ``.parquet`` file.
    columns : sequence of str
        Value columns to return (all must exist).
    kind : {"demand", "price", "pv", "ev"}
        Sets the unit and the allowed range, see :data:`SERIES_KINDS`.
    dt_h : float, default 1.0
        Expected step between consecutive timestamps, hours.
    timestamp_column : str, default "timestamp"
    min_rows : int, optional
        Fewest rows accepted (e.g. ``H = periods + horizon``).
    only_prefix : str, optional
        A column starting with this prefix that is not in ``columns`` is an error (a
        series for an element the scenario does not have, e.g. ``ev_demand_mw_1`` for a
        second station), not silently ignored.

    Returns
    -------
    pandas.DataFrame
        The requested float columns, indexed by the timestamps (name ``time``).

    Raises
    ------
    DataError
        Unreadable file, missing column, too few rows, unparsable / duplicate / unevenly
        spaced timestamps (a gap), NaN or out-of-range values (negative PV, wrong unit).
    """
    import pandas as pd

    p = Path(path)
    if kind not in SERIES_KINDS:
        raise DataError(f"unknown series kind {kind!r}; use one of {sorted(SERIES_KINDS)}")
    df = _read_table(p)
    missing = [c for c in (timestamp_column, *columns) if c not in df.columns]
    if missing:
        raise DataError(f"{p}: missing column(s) {missing}; found {list(df.columns)}")
    if only_prefix is not None:
        extra = [str(c) for c in df.columns if str(c).startswith(only_prefix)
                 and c not in columns]
        if extra:
            raise DataError(
                f"{p}: column(s) {extra} match no element of the scenario (expected only "
                f"{list(columns)}, one per configured unit in order); add the missing "
                "[[stations]] entries or drop the column(s)"
            )
    ignored = [str(c) for c in df.columns if c not in (timestamp_column, *columns)
               and not (only_prefix is not None and str(c).startswith(only_prefix))]
    if ignored:
        warnings.warn(f"{p}: column(s) {ignored} are not read (a {kind} file gives "
                      f"{timestamp_column!r} and {list(columns)}); remove them or check the "
                      "column names", UserWarning, stacklevel=2)
    if min_rows is not None and len(df) < min_rows:
        raise DataError(f"{p}: has {len(df)} rows, needs at least {min_rows} "
                        f"(one per slot, H = periods + horizon)")
    if len(df) == 0:
        raise DataError(f"{p}: has no rows")
    ts = _timestamps(p, df[timestamp_column], timestamp_column, dt_h)
    out = pd.DataFrame(index=pd.DatetimeIndex(ts, name="time"))
    for c in columns:
        out[c] = _values(p, df[c], c, ts, kind)
    return out


def _read_table(p: Path) -> pd.DataFrame:
    """The whole file as a frame (CSV or Parquet); a missing or unreadable file is named."""
    import pandas as pd

    if not p.is_file():
        raise DataError(f"{p}: no such file")
    try:
        if p.suffix.lower() == ".parquet":
            return pd.read_parquet(p)
        if p.suffix.lower() == ".csv":
            return pd.read_csv(p)
        raise DataError(f"{p}: unsupported file type {p.suffix!r}; use .csv or .parquet")
    except DataError:
        raise
    except Exception as exc:  # pandas/pyarrow raise many types
        raise DataError(f"{p}: cannot read the file ({exc})") from exc


def _timestamps(p: Path, raw: pd.Series, name: str, dt_h: float) -> pd.Series:
    """Parsed timestamps, strictly increasing by ``dt_h`` hours (the first bad row named)."""
    import pandas as pd

    ts = pd.to_datetime(raw, errors="coerce")
    bad = np.flatnonzero(ts.isna().to_numpy())
    if bad.size:
        r = int(bad[0])
        raise DataError(f"{p}: row {r}, column {name!r}: cannot parse timestamp "
                        f"{raw.iloc[r]!r}")
    step = pd.Timedelta(hours=dt_h)
    diffs = ts.diff().iloc[1:]
    wrong = np.flatnonzero((diffs != step).to_numpy())
    if wrong.size:
        r = int(wrong[0]) + 1
        what = "a gap" if diffs.iloc[r - 1] > step else "a duplicate or out-of-order time"
        raise DataError(
            f"{p}: row {r} (timestamp {ts.iloc[r]}), column {name!r}: {what}; "
            f"expected {ts.iloc[r - 1] + step} ({dt_h} h after the previous row)"
        )
    return ts


def _values(p: Path, raw: pd.Series, c: str, ts: pd.Series, kind: str) -> np.ndarray:
    """Column ``c`` as floats: finite, within the kind's range, in the kind's unit."""
    import pandas as pd

    unit, lo, hi = SERIES_KINDS[kind]
    vals: np.ndarray = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
    nan = np.flatnonzero(~np.isfinite(vals))
    if nan.size:
        r = int(nan[0])
        if np.isinf(vals[r]):
            raise DataError(f"{p}: row {r} (timestamp {ts.iloc[r]}), column {c!r}: infinite "
                            f"value {shown(raw.iloc[r])}; give a finite number")
        raise DataError(f"{p}: row {r} (timestamp {ts.iloc[r]}), column {c!r}: missing or "
                        f"non-numeric value {shown(raw.iloc[r])} (NaN); fill or drop it")
    for bound, side in ((lo, "below"), (hi, "above")):
        if bound is None:
            continue
        viol = np.flatnonzero(vals < bound if side == "below" else vals > bound)
        if viol.size:
            r = int(viol[0])
            hint = _UNIT_HINT.get(kind, "")
            neg = "negative " if side == "below" and bound == 0.0 else ""
            raise DataError(
                f"{p}: row {r} (timestamp {ts.iloc[r]}), column {c!r}: {neg}value "
                f"{vals[r]:g} is {side} {bound:g} ({kind} in {unit}). {hint}".rstrip()
            )
    if kind == "price" and np.all(np.abs(vals) < 1.0) and np.any(vals != 0):
        raise DataError(f"{p}: column {c!r}: every price is below 1 in magnitude; "
                        f"{_UNIT_HINT['price']}")
    return vals
