"""EV charging demand per station and its disturbance models.

Predicted demand ``P^Cpred_s(t)`` (MW) is a daily shape with peak 1 times each station's
``demand_peak_mw``. The disturbance of slot ``t`` is the energy error
``w(t) = dt * (predicted - actual)`` (MWh): positive ``w`` means less demand than
predicted, so the station battery gains energy (``SoC(t+1) = SoC(t) + dt P^B(t) + w(t)``).

Two generators, each a :class:`DisturbanceModel`:

* :class:`UniformDisturbance` (the paper's): ``actual = pred * (1 + u)``,
  ``u ~ U(-r, r)`` i.i.d. per slot and station.
* :class:`PoissonSessionDisturbance`: charging sessions arrive as an inhomogeneous
  Poisson process whose rate follows the predicted shape; each session has a truncated
  lognormal energy and stay time and charges at plug power until it is full or leaves;
  the energy drawn per slot is capped at the station's plug capacity and rescaled so its
  mean equals the prediction. Errors are skewed (a few long sessions raise demand; an
  empty hour lowers it) and bounded.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Protocol, TypedDict, runtime_checkable

import numpy as np

from wdrmpc.data._time import check_builtin_resolution, hour_of_day
from wdrmpc.errors import DataError

__all__ = [
    "EV_SHAPE_PARAMS",
    "DisturbanceModel",
    "PoissonSessionDisturbance",
    "PoissonSessionParams",
    "UniformDisturbance",
    "builtin_ev_day",
    "ev_demand_pred_mw",
]

#: Built-in EV daily shape: floor + (1 - floor) * normalised sum of three bumps
#: (amplitude, centre hour, width hours): morning arrivals, midday, evening.
class EVShape(TypedDict):
    """The built-in EV daily shape's parameters."""

    floor: float
    bumps: tuple[tuple[float, float, float], ...]


EV_SHAPE_PARAMS: EVShape = {
    "floor": 0.15,
    "bumps": ((0.8, 8.5, 1.5), (1.0, 13.0, 3.0), (0.9, 18.0, 1.5)),
}


def builtin_ev_day() -> np.ndarray:
    """Built-in 24-hour charging-demand shape, peak 1.0, at hour mid-points.

    Returns
    -------
    numpy.ndarray
        ``(24,)``, hour of day 0..23.
    """
    h = np.arange(24) + 0.5
    s = np.zeros(24)
    bumps = EV_SHAPE_PARAMS["bumps"]
    floor = float(EV_SHAPE_PARAMS["floor"])
    for amp, centre, width in bumps:
        d = np.abs(h - centre) % 24.0
        d = np.minimum(d, 24.0 - d)
        s += amp * np.exp(-(d**2) / (2.0 * width**2))
    s = floor + (1.0 - floor) * s / s.max()
    return s / s.max()


def ev_demand_pred_mw(
    *, n_slots: int, dt_h: float, start_hour: float, demand_peak_mw: np.ndarray
) -> np.ndarray:
    """Predicted charging demand per slot and station from the built-in shape.

    Parameters
    ----------
    n_slots : int
        ``H``.
    dt_h : float
        Must be 1 (the shape is hourly).
    start_hour : float
        Hour of day of slot 0.
    demand_peak_mw : numpy.ndarray
        ``(S,)`` peak predicted demand per station, MW.

    Returns
    -------
    numpy.ndarray
        ``(H, S)`` MW.
    """
    check_builtin_resolution(dt_h, "EV charging demand")
    peak = np.asarray(demand_peak_mw, dtype=float).reshape(-1)
    if np.any(~np.isfinite(peak)) or np.any(peak < 0):  # no stations: (H, 0)
        raise DataError(f"station demand_peak_mw = {peak.tolist()} must be >= 0 MW, "
                        "one value per station")
    shape = builtin_ev_day()[hour_of_day(n_slots, dt_h, start_hour)]
    return shape[:, None] * peak[None, :]


@runtime_checkable
class DisturbanceModel(Protocol):
    """A generator of charging-demand disturbance sequences ``w`` (MWh per slot)."""

    @property
    def name(self) -> str:
        """``"uniform"`` or ``"poisson"``."""
        ...

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw ``n`` sequences, ``(n, H, S)`` MWh."""
        ...

    def support(self) -> tuple[np.ndarray, np.ndarray]:
        """Finite box ``(lo, hi)``, each ``(H, S)`` MWh, containing every sample."""
        ...


def _check_pred(pred_mw: np.ndarray, dt_h: float) -> np.ndarray:
    pred = np.asarray(pred_mw, dtype=float)
    if pred.ndim != 2:
        raise DataError(f"predicted charging demand must be (H, S), got shape {pred.shape}")
    if np.any(~np.isfinite(pred)) or np.any(pred < 0):
        raise DataError("predicted charging demand must be finite and >= 0 MW")
    if not dt_h > 0:
        raise DataError(f"time.dt_h = {dt_h} must be positive")
    return pred


def _check_n(n: int) -> None:
    if int(n) != n or n < 0:
        raise DataError(f"number of disturbance samples n = {n!r} must be a whole number >= 0")


@dataclass(frozen=True, eq=False)
class UniformDisturbance:
    """Actual demand uniform within ``+-radius`` (relative) around the prediction.

    ``w = -dt * pred * u``, ``u ~ U(-radius, radius)`` i.i.d. per slot and station, so
    ``E[w] = 0`` and ``|w| <= radius * dt * pred``.

    Parameters
    ----------
    pred_mw : numpy.ndarray
        ``(H, S)`` predicted demand, MW.
    dt_h : float
        Slot length, h.
    radius : float, default 0.2
        Relative half-width (the paper's 20 %).
    """

    pred_mw: np.ndarray
    dt_h: float
    radius: float = 0.2
    name: str = "uniform"

    def __post_init__(self) -> None:
        object.__setattr__(self, "pred_mw", _check_pred(self.pred_mw, self.dt_h))
        if not 0 <= self.radius < 1e6 or not math.isfinite(self.radius):
            raise DataError(f"ev_radius = {self.radius!r} must be a finite number >= 0")

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw ``n`` sequences ``(n, H, S)`` MWh; see the class docstring."""
        _check_n(n)
        u = rng.uniform(-self.radius, self.radius, size=(int(n), *self.pred_mw.shape))
        return -self.dt_h * self.pred_mw[None] * u

    def support(self) -> tuple[np.ndarray, np.ndarray]:
        """``(-r dt pred, r dt pred)``, each ``(H, S)`` MWh."""
        half = self.radius * self.dt_h * self.pred_mw
        return -half, half.copy()


@dataclass(frozen=True)
class PoissonSessionParams:
    """Session model of one charging station (defaults: a busy public AC/DC hub).

    Attributes
    ----------
    sessions_per_day : float
        Expected arrivals per day (rate ``lambda(t) = sessions_per_day * shape(t) / 24``
        with ``shape`` the prediction divided by its mean over the horizon).
    plug_kw : float
        Charging power of one plug, kW (each session charges at this constant power).
    n_plugs : int
        Plugs; the station's energy per slot is capped at ``n_plugs * plug_kw * dt``.
    energy_median_kwh, energy_sigma, energy_min_kwh, energy_max_kwh : float
        Lognormal session energy (median, log-std), truncated to ``[min, max]``.
    stay_median_h, stay_sigma, stay_min_h, stay_max_h : float
        Lognormal stay time, truncated; charging lasts ``min(E / plug, stay)``.
    mean_days : int
        Days of the fixed-seed simulation that estimates the energy removed by the cap
        (the uncapped mean is computed by Campbell's formula).
    mean_seed : int
        Its seed (fixed, independent of the caller's generator).
    """

    sessions_per_day: float = 400.0
    plug_kw: float = 50.0
    n_plugs: int = 16
    energy_median_kwh: float = 20.0
    energy_sigma: float = 0.6
    energy_min_kwh: float = 3.0
    energy_max_kwh: float = 80.0
    stay_median_h: float = 1.0
    stay_sigma: float = 0.5
    stay_min_h: float = 0.25
    stay_max_h: float = 4.0
    mean_days: int = 1000
    mean_seed: int = 20190629

    def __post_init__(self) -> None:
        pos = ("sessions_per_day", "plug_kw", "energy_median_kwh", "energy_sigma",
               "stay_median_h", "stay_sigma", "mean_days")
        for f in pos:
            v = getattr(self, f)
            if not (math.isfinite(v) and v > 0):
                raise DataError(f"PoissonSessionParams.{f} = {v!r} must be positive")
        if self.n_plugs < 1:
            raise DataError(f"PoissonSessionParams.n_plugs = {self.n_plugs} must be >= 1")
        if not 0 < self.energy_min_kwh < self.energy_max_kwh:
            raise DataError("PoissonSessionParams needs 0 < energy_min_kwh < energy_max_kwh")
        if not 0 < self.stay_min_h < self.stay_max_h:
            raise DataError("PoissonSessionParams needs 0 < stay_min_h < stay_max_h")


def _trunc_lognormal(
    rng: np.random.Generator, n: int, median: float, sigma: float, lo: float, hi: float
) -> np.ndarray:
    """Lognormal truncated to [lo, hi] by inverse-CDF sampling of the normal."""
    from scipy.special import ndtr, ndtri

    mu = math.log(median)
    a, b = ndtr((math.log(lo) - mu) / sigma), ndtr((math.log(hi) - mu) / sigma)
    u = rng.uniform(a, b, size=n)
    return np.clip(np.exp(mu + sigma * ndtri(u)), lo, hi)


def _simulate_raw(
    rng: np.random.Generator, n: int, rate_per_h: np.ndarray, dt_h: float,
    n_warm: int, p: PoissonSessionParams, cap_mwh: float | None = None,
) -> np.ndarray:
    """Raw station energy per slot (n, H) MWh, capped, for arrival rates over the
    window of ``n_warm`` warm-up slots followed by the H slots (``rate_per_h``)."""
    n_win = rate_per_h.size
    n_slots = n_win - n_warm
    counts = rng.poisson(rate_per_h * dt_h, size=(n, n_win))
    total = int(counts.sum())
    sample_idx = np.repeat(np.arange(n), counts.sum(axis=1))
    slot_idx = np.repeat(np.tile(np.arange(n_win), n), counts.reshape(-1))
    # arrival time in hours after the start of slot 0
    arrive = (slot_idx - n_warm + rng.uniform(0.0, 1.0, size=total)) * dt_h
    energy = _trunc_lognormal(rng, total, p.energy_median_kwh, p.energy_sigma,
                              p.energy_min_kwh, p.energy_max_kwh) / 1000.0  # MWh
    stay = _trunc_lognormal(rng, total, p.stay_median_h, p.stay_sigma,
                            p.stay_min_h, p.stay_max_h)
    plug = p.plug_kw / 1000.0  # MW
    done = arrive + np.minimum(energy / plug, stay)
    # delivered energy up to boundary m*dt: plug * (ramp(tau - arrive) - ramp(tau - done))
    n_b = n_slots + 1
    cum = np.zeros((n, n_b))
    for times, sign in ((arrive, 1.0), (done, -1.0)):
        first = np.ceil(times / dt_h - 1e-12).astype(np.int64)
        keep = first <= n_slots
        first = np.clip(first[keep], 0, None)
        flat = sample_idx[keep] * n_b + first
        s1 = np.bincount(flat, weights=np.full(flat.size, plug), minlength=n * n_b)
        s2 = np.bincount(flat, weights=plug * times[keep], minlength=n * n_b)
        s1 = np.cumsum(s1.reshape(n, n_b), axis=1)
        s2 = np.cumsum(s2.reshape(n, n_b), axis=1)
        tau = np.arange(n_b) * dt_h
        cum += sign * (tau[None, :] * s1 - s2)
    energy_slot = np.diff(cum, axis=1)
    cap = p.n_plugs * plug * dt_h if cap_mwh is None else cap_mwh
    return np.clip(energy_slot, 0.0, cap)


def _trunc_lognormal_quantiles(
    median: float, sigma: float, lo: float, hi: float, g: int
) -> np.ndarray:
    """Mid-point quantiles ``(i + 1/2) / g`` of a truncated lognormal (quadrature nodes)."""
    from scipy.special import ndtr, ndtri

    mu = math.log(median)
    a, b = ndtr((math.log(lo) - mu) / sigma), ndtr((math.log(hi) - mu) / sigma)
    u = a + (b - a) * (np.arange(g) + 0.5) / g
    return np.clip(np.exp(mu + sigma * ndtri(u)), lo, hi)


def _ramp_sq(x: np.ndarray) -> np.ndarray:
    return 0.5 * np.maximum(x, 0.0) ** 2


@functools.lru_cache(maxsize=8)
def _session_kernel(dt_h: float, n_lag: int, p: PoissonSessionParams) -> np.ndarray:
    """Expected energy (MWh) one session arriving uniformly in a slot draws ``k`` slots
    later, ``k = 0 .. n_lag``: ``plug / dt * E_d[ int_0^dt int_{k dt}^{(k+1) dt}
    1(a <= tau <= a + d) dtau da ]``, by quadrature on a 64 x 64 quantile grid of the
    (energy, stay) pair."""
    g = 64
    plug = p.plug_kw / 1000.0
    e = _trunc_lognormal_quantiles(p.energy_median_kwh, p.energy_sigma, p.energy_min_kwh,
                                   p.energy_max_kwh, g) / 1000.0
    stay = _trunc_lognormal_quantiles(p.stay_median_h, p.stay_sigma, p.stay_min_h,
                                      p.stay_max_h, g)
    d = np.minimum(e[:, None] / plug, stay[None, :]).reshape(-1)
    k = np.arange(n_lag + 1)[:, None]
    t0, t1 = k * dt_h, (k + 1) * dt_h
    # |[0, dt] conv [0, d]|(tau) = sum of four signed ramps; integrate each over [t0, t1]
    tot = np.zeros((n_lag + 1, d.size))
    for c, sign in ((0.0, 1.0), (dt_h, -1.0)):
        for shift, s2 in ((0.0, 1.0), (1.0, -1.0)):
            cc = c + shift * d[None, :]
            tot += sign * s2 * (_ramp_sq(t1 - cc) - _ramp_sq(t0 - cc))
    out = plug / dt_h * tot.mean(axis=1)
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=32)
def _raw_mean(rate_key: bytes, dt_h: float, n_warm: int, p: PoissonSessionParams) -> np.ndarray:
    """Mean capped raw energy per slot: Campbell's formula for the uncapped process
    (exact up to quadrature) minus a fixed-seed Monte Carlo estimate of the energy the
    cap removes, ``E[(D - cap)+]``."""
    rate = np.frombuffer(rate_key, dtype=float)
    n_slots = rate.size - n_warm
    kern = _session_kernel(dt_h, n_warm + n_slots, p)
    arrivals = rate * dt_h  # expected arrivals per window slot
    t_abs = np.arange(n_slots) + n_warm  # window index of each slot
    lag = t_abs[:, None] - np.arange(rate.size)[None, :]
    mean_uncapped = np.where(lag >= 0, kern[np.clip(lag, 0, None)], 0.0) @ arrivals
    rng = np.random.default_rng(p.mean_seed)
    cap = p.n_plugs * p.plug_kw / 1000.0 * dt_h
    cut = np.zeros(n_slots)
    left, chunk = p.mean_days, 500
    while left > 0:
        m = min(chunk, left)
        raw = _simulate_raw(rng, m, rate, dt_h, n_warm, p, cap_mwh=np.inf)
        cut += np.maximum(raw - cap, 0.0).sum(axis=0)
        left -= m
    out = mean_uncapped - cut / p.mean_days
    out.setflags(write=False)
    return out


class PoissonSessionDisturbance:
    """Session-based charging demand, centred on the prediction (see module docstring).

    For station ``s`` with prediction ``pred_s(t)``, the raw energy ``D_s(t)`` drawn in
    slot ``t`` is simulated from Poisson arrivals (rate ``sessions_per_day * pred_s(t) /
    (24 * mean(pred_s))`` per hour, including warm-up slots before slot 0 so that sessions
    under way at the start are present), capped at ``n_plugs * plug * dt``. Its mean
    ``m_s(t)`` is Campbell's formula for the uncapped process (the arrival rate convolved
    with the expected energy a session draws ``k`` slots after arriving, by quadrature on
    a 64 x 64 quantile grid of energy and stay) minus a fixed-seed simulation
    (``mean_days`` days) of the expected energy the cap removes. The actual
    demand is ``pred_s(t) * D_s(t) / m_s(t)`` (mean = prediction) and
    ``w = dt * (pred - actual)``. Support: ``D in [0, cap]`` gives
    ``w in [dt pred (1 - cap / m), dt pred]``.

    Parameters
    ----------
    pred_mw : numpy.ndarray
        ``(H, S)`` predicted demand, MW.
    dt_h : float
        Slot length, h.
    params : PoissonSessionParams, optional
    pred_before_mw : numpy.ndarray, optional
        ``(W, S)`` prediction of the ``W`` slots before slot 0 (warm-up); default repeats
        the first slot. ``W`` must cover the longest stay.
    """

    name: str = "poisson"

    def __init__(
        self,
        pred_mw: np.ndarray,
        dt_h: float,
        params: PoissonSessionParams | None = None,
        pred_before_mw: np.ndarray | None = None,
    ) -> None:
        self.pred_mw = _check_pred(pred_mw, dt_h)
        self.dt_h = float(dt_h)
        self.params = params or PoissonSessionParams()
        self.n_warm = math.ceil(self.params.stay_max_h / self.dt_h)
        n_slots, n_st = self.pred_mw.shape
        if pred_before_mw is None:
            before = np.repeat(self.pred_mw[:1], self.n_warm, axis=0)
        else:
            before = np.asarray(pred_before_mw, dtype=float)
            if before.shape != (self.n_warm, n_st):
                raise DataError(f"pred_before_mw must be ({self.n_warm}, {n_st}), "
                                f"got {before.shape}")
        window = np.vstack([before, self.pred_mw])
        self._rates: list[np.ndarray] = []
        self._means: list[np.ndarray] = []
        for s in range(n_st):
            mean_pred = self.pred_mw[:, s].mean()
            if mean_pred > 0:
                rate = self.params.sessions_per_day * window[:, s] / (24.0 * mean_pred)
            else:
                rate = np.zeros(window.shape[0])
            rate = np.ascontiguousarray(rate, dtype=float)
            self._rates.append(rate)
            self._means.append(_raw_mean(rate.tobytes(), self.dt_h, self.n_warm, self.params))

    def _ratio_scale(self, s: int) -> np.ndarray:
        m = self._means[s]
        pred = self.pred_mw[:, s]
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(m > 0, pred / m, 0.0)
        return scale

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw ``n`` sequences ``(n, H, S)`` MWh; see the class docstring."""
        _check_n(n)
        n = int(n)
        out = np.empty((n, *self.pred_mw.shape))
        for s in range(self.pred_mw.shape[1]):
            raw = _simulate_raw(rng, n, self._rates[s], self.dt_h, self.n_warm, self.params)
            actual_mwh = raw * self._ratio_scale(s)[None, :]
            out[:, :, s] = self.dt_h * self.pred_mw[None, :, s] - actual_mwh
        return out

    def support(self) -> tuple[np.ndarray, np.ndarray]:
        """``(dt pred - cap * pred / m, dt pred)``, each ``(H, S)`` MWh."""
        cap = self.params.n_plugs * self.params.plug_kw / 1000.0 * self.dt_h
        hi = self.dt_h * self.pred_mw
        lo = np.empty_like(hi)
        for s in range(hi.shape[1]):
            lo[:, s] = hi[:, s] - cap * self._ratio_scale(s)
        return lo, hi.copy()
