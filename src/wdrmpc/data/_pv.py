"""PV history from real weather: NREL TMY files shipped with pvlib.

Each day of a typical meteorological year (TMY3 or TMY2, hourly, local standard time) is
turned into per-unit AC output of a fixed, south-facing array with a PVWatts-style chain:

1. solar position at the mid-point of each hour (NREL SPA, ``pvlib.solarposition``);
2. plane-of-array irradiance, Hay-Davies transposition
   (``pvlib.irradiance.get_total_irradiance``), tilt = |latitude|, azimuth 180 deg
   (0 deg south of the equator), ground albedo 0.2;
3. cell temperature, SAPM open-rack glass/polymer (``pvlib.temperature.sapm_cell``);
4. DC power, ``pvlib.pvsystem.pvwatts_dc`` with ``pdc0 = 1``, ``gamma_pdc = -0.004 /K``;
5. system losses 14 % (PVWatts default), DC/AC ratio 1, output clipped to ``[0, 1]`` of
   the array's rating.

Row ``i`` of a TMY file is hour ``i mod 24`` (the hour starting then, LST) of day
``i // 24`` of a non-leap year; a day is one sample of 24 values. All PV units see the
same weather; a unit's output is its rating times the per-unit value (no per-unit
shifts: the units of a distribution feeder lie within a few km).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import functools
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wdrmpc._io import write_atomic
from wdrmpc.errors import DataError

__all__ = ["PV_MODEL", "PvHistory", "cache_dir", "pv_days_per_unit", "split_pv_days",
           "tmy_path"]

#: Parameters of the per-unit PV chain (documented in docs/data.md).
PV_MODEL: dict[str, float] = {
    "albedo": 0.2,
    "gamma_pdc_per_k": -0.004,
    "losses": 0.14,
    "dc_ac_ratio": 1.0,
}

_N_HOURS = 8760


def tmy_path(name: str) -> Path:
    """Resolve a TMY file: an existing path, or a file name in ``pvlib/data``.

    Parameters
    ----------
    name : str
        ``"723170TYA.CSV"`` (Greensboro NC, TMY3), ``"703165TY.csv"`` (Sand Point AK,
        TMY3), ``"12839.tm2"`` (Miami FL, TMY2), or a path to another TMY2/TMY3 file.

    Returns
    -------
    pathlib.Path
    """
    p = Path(name)
    if p.is_file():
        return p
    import importlib.util

    spec = importlib.util.find_spec("pvlib")
    if spec is None or spec.origin is None:
        raise DataError("pvlib is not installed; it is needed for the built-in PV weather")
    cand = Path(spec.origin).parent / "data" / name
    if not cand.is_file():
        raise DataError(
            f"PV weather file {name!r} is neither a file nor one of pvlib's TMY files "
            "(723170TYA.CSV, 703165TY.csv, 12839.tm2)"
        )
    return cand


def cache_dir() -> Path | None:
    """Folder of the computed yearly PV arrays: ``$WDRMPC_CACHE_DIR`` (``off``: no cache),
    else ``$XDG_CACHE_HOME/wdrmpc``, else ``~/.cache/wdrmpc``."""
    env = os.environ.get("WDRMPC_CACHE_DIR")
    if env is not None:
        return None if env.strip().lower() in ("", "off") else Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "wdrmpc"


def _cache_file(path: str) -> Path | None:
    """Where the yearly array of TMY file ``path`` is kept: named by a hash of everything
    it depends on (the file's bytes, this module's source, which holds the model and its
    parameters, and the pvlib, pandas and numpy versions); None without a cache folder or
    an installed pvlib's version."""
    folder = cache_dir()
    if folder is None:
        return None
    versions = [_installed("pvlib"), _installed("pandas"), f"numpy-{np.__version__}"]
    if None in versions:
        return None
    h = hashlib.sha256()
    for part in (Path(path).read_bytes(), Path(__file__).read_bytes(),
                 ";".join(str(v) for v in versions).encode()):
        h.update(hashlib.sha256(part).digest())
    return folder / f"pv-{h.hexdigest()[:40]}.npz"


def _installed(package: str) -> str | None:
    """``<package>-<version>.dist-info`` of the installed package, found without importing
    it (pvlib's import is slow); None if it is not installed as one distribution."""
    import importlib.util

    spec = importlib.util.find_spec(package)
    if spec is None or spec.origin is None:
        return None
    dist = sorted(p.name for p in Path(spec.origin).parent.parent.glob(f"{package}-*.dist-info"))
    return dist[0] if len(dist) == 1 else None


@functools.lru_cache(maxsize=8)
def _yearly_pu(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Per-unit output (365, 24) and the month (365,) of each day, for one TMY file: read
    from the cache folder if computed before with the same inputs, else computed (pvlib)
    and kept there (a folder that cannot be written only means no cache)."""
    cached = _cache_file(path)
    if cached is not None and cached.is_file():
        try:
            with np.load(cached, allow_pickle=False) as z:
                pu, months = z["pu"], z["months"]
            if pu.shape == (365, 24) and months.shape == (365,):
                pu.setflags(write=False)
                months.setflags(write=False)
                return pu, months
        except (OSError, ValueError, KeyError):  # unreadable: computed and written again
            pass
    pu, months = _compute_yearly_pu(path)
    if cached is not None:
        def save(tmp: Path) -> None:
            with open(tmp, "wb") as f:  # a file object: np.savez would append ".npz"
                np.savez(f, pu=pu, months=months)

        with contextlib.suppress(OSError):
            write_atomic(cached, save)
    return pu, months


def _compute_yearly_pu(path: str) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_yearly_pu` computed with pvlib."""
    import pandas as pd
    from pvlib import iotools, irradiance, pvsystem, solarposition, temperature

    if path.lower().endswith(".tm2"):
        df, meta = iotools.read_tmy2(path)
        ghi, dni, dhi = (df[c].to_numpy(float) for c in ("GHI", "DNI", "DHI"))
        temp_air = df["DryBulb"].to_numpy(float) / 10.0  # TMY2 stores tenths of deg C
        wind = df["Wspd"].to_numpy(float) / 10.0  # and tenths of m/s
        lat, lon, alt, tz = meta["latitude"], meta["longitude"], meta["altitude"], meta["TZ"]
    else:
        df, meta = iotools.read_tmy3(path, map_variables=True)
        ghi, dni, dhi = (df[c].to_numpy(float) for c in ("ghi", "dni", "dhi"))
        temp_air = df["temp_air"].to_numpy(float)
        wind = df["wind_speed"].to_numpy(float)
        lat, lon, alt, tz = meta["latitude"], meta["longitude"], meta["altitude"], meta["TZ"]
    if len(ghi) != _N_HOURS:
        raise DataError(f"TMY file {path} has {len(ghi)} rows, expected {_N_HOURS}")
    for name, arr in (("ghi", ghi), ("dni", dni), ("dhi", dhi), ("temp_air", temp_air),
                      ("wind_speed", wind)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise DataError(f"TMY file {path}: column {name} is missing at row {bad[0]}")
    tzinfo = _dt.timezone(_dt.timedelta(hours=float(tz)))
    times = pd.date_range("2001-01-01 00:30", periods=_N_HOURS, freq="h", tz=tzinfo)
    sp = solarposition.get_solarposition(times, lat, lon, altitude=alt)
    dni_extra = irradiance.get_extra_radiation(times)
    tilt = abs(float(lat))
    azimuth = 180.0 if lat >= 0 else 0.0
    poa = irradiance.get_total_irradiance(
        tilt, azimuth, sp["apparent_zenith"], sp["azimuth"], dni, ghi, dhi,
        dni_extra=dni_extra, albedo=PV_MODEL["albedo"], model="haydavies",
    )
    poa_global = np.nan_to_num(np.asarray(poa["poa_global"], dtype=float), nan=0.0)
    poa_global = np.where(ghi > 0, np.maximum(poa_global, 0.0), 0.0)
    params = temperature.TEMPERATURE_MODEL_PARAMETERS["sapm"]["open_rack_glass_polymer"]
    t_cell = temperature.sapm_cell(poa_global, temp_air, wind, **params)
    pdc = np.asarray(pvsystem.pvwatts_dc(poa_global, t_cell, 1.0, PV_MODEL["gamma_pdc_per_k"]))
    pac = pdc * (1.0 - PV_MODEL["losses"]) * PV_MODEL["dc_ac_ratio"]
    pu = np.clip(pac, 0.0, 1.0).reshape(365, 24)
    months = times[::24].month.to_numpy()
    pu.setflags(write=False)
    months.setflags(write=False)
    return pu, months


def pv_days_per_unit(weather: str, months: tuple[int, ...] = (6, 7, 8)) -> np.ndarray:
    """Per-unit PV output of every day in ``months`` of a TMY file.

    Parameters
    ----------
    weather : str
        TMY file name or path, see :func:`tmy_path`.
    months : tuple of int, default (6, 7, 8)
        Calendar months whose days are samples (June to August).

    Returns
    -------
    numpy.ndarray
        ``(n_days, 24)`` in ``[0, 1]``, hour of day 0..23 (LST).
    """
    bad = [m for m in months if not 1 <= int(m) <= 12]
    if not months or bad:
        raise DataError(f"pv_months = {months!r} must be a non-empty tuple of months 1..12")
    pu, mon = _yearly_pu(str(tmy_path(weather)))
    return np.array(pu[np.isin(mon, np.asarray(months, dtype=int))])


@dataclass(frozen=True)
class PvHistory:
    """PV day samples split into a training and a test set.

    Attributes
    ----------
    train_days, test_days : numpy.ndarray
        Indices (into the day array) of the training and test days; disjoint.
    train_pu, test_pu : numpy.ndarray
        ``(n, n_per_day)`` per-unit output of those days.
    """

    train_days: np.ndarray
    test_days: np.ndarray
    train_pu: np.ndarray
    test_pu: np.ndarray


def split_pv_days(days_pu: np.ndarray, n_train: int, rng: np.random.Generator) -> PvHistory:
    """Split day samples at random into ``n_train`` training days and the rest for test.

    Parameters
    ----------
    days_pu : numpy.ndarray
        ``(n_days, n_per_day)``.
    n_train : int
        Training days (the Wasserstein sets' samples ``N_static``).
    rng : numpy.random.Generator

    Returns
    -------
    PvHistory
    """
    n_days = days_pu.shape[0]
    if not 1 <= n_train < n_days:
        raise DataError(
            f"risk.static_samples = {n_train} training days leaves no test day: the PV "
            f"history has {n_days} days; choose 1 <= risk.static_samples < {n_days}, or more "
            "months of PV history (data.pv_months, --pv-months 4-9)"
        )
    perm = rng.permutation(n_days)
    tr, te = np.sort(perm[:n_train]), np.sort(perm[n_train:])
    return PvHistory(train_days=tr, test_days=te, train_pu=days_pu[tr], test_pu=days_pu[te])
