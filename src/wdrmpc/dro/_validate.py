"""Input validation shared by the DR-CVaR routines.

Every check raises a plain :class:`ValueError` whose message names the argument.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wdrmpc.config import Reformulation

FloatArray = NDArray[np.float64]
Support = tuple[ArrayLike, ArrayLike] | None

#: Relative tolerance by which samples may lie outside the support box.
SUPPORT_TOL = 1e-9

__all__ = [
    "FloatArray",
    "Support",
    "check_beta",
    "check_epsilon",
    "check_matrix",
    "check_method",
    "check_samples",
    "check_support",
]


def check_beta(beta: float, name: str = "beta") -> float:
    """Return ``beta`` as a float, requiring ``0 < beta < 1``."""
    try:
        b = float(beta)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number in (0, 1), got {beta!r}") from exc
    if not (0.0 < b < 1.0):
        raise ValueError(f"{name} must lie in the open interval (0, 1), got {b}")
    return b


def check_epsilon(epsilon: float, name: str = "epsilon") -> float:
    """Return ``epsilon`` as a float, requiring it finite and ``>= 0``."""
    try:
        e = float(epsilon)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a finite number >= 0, got {epsilon!r}") from exc
    if not np.isfinite(e) or e < 0.0:
        raise ValueError(f"{name} must be a finite number >= 0, got {e}")
    return e


def check_method(method: Reformulation, name: str = "method") -> Reformulation:
    """Return ``method`` if it is a :class:`~wdrmpc.config.Reformulation` member (a plain
    string such as ``"exact"`` is refused: the choice travels as the enum)."""
    if isinstance(method, Reformulation):
        return method
    choices = ", ".join(f"Reformulation.{m.name}" for m in Reformulation)
    raise ValueError(f"{name} must be one of {choices}, got {method!r}")


def check_matrix(x: ArrayLike, name: str, ndim: int = 2) -> FloatArray:
    """Return ``x`` as a finite float array with ``ndim`` dimensions."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array") from exc
    if arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} must not be empty, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite entries")
    return arr


def check_samples(samples: ArrayLike, name: str = "samples") -> FloatArray:
    """Return ``samples`` as a finite float array of shape ``(N, d)``.

    A one-dimensional input of length ``N`` is read as ``N`` scalar samples (``d = 1``).
    """
    arr = np.asarray(samples, dtype=np.float64) if not isinstance(samples, np.ndarray) else samples
    if np.ndim(arr) == 1:
        arr = np.asarray(arr, dtype=np.float64).reshape(-1, 1)
    return check_matrix(arr, name, ndim=2)


def check_support(
    support: Support, d: int, samples: FloatArray | None = None, name: str = "support"
) -> tuple[FloatArray, FloatArray]:
    """Return the support box as ``(lo, hi)`` arrays of shape ``(d,)``.

    ``None`` means unbounded (``lo = -inf``, ``hi = +inf``). Infinite entries are
    allowed (a half-bounded coordinate). Samples outside the box by more than a
    relative tolerance of ``1e-9`` raise; those within the tolerance are accepted (the
    callers clip them into the box).
    """
    if support is None:
        return np.full(d, -np.inf), np.full(d, np.inf)
    try:
        lo_raw, hi_raw = support
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be None or a pair (lo, hi)") from exc
    out = []
    for part, label in ((lo_raw, "lo"), (hi_raw, "hi")):
        try:
            arr = np.asarray(part, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{name}[{label}] must be numeric") from exc
        if arr.ndim == 0:
            arr = np.full(d, float(arr))
        if arr.shape != (d,):
            raise ValueError(f"{name}[{label}] must have shape ({d},), got {arr.shape}")
        if np.any(np.isnan(arr)):
            raise ValueError(f"{name}[{label}] contains NaN")
        out.append(arr)
    lo, hi = out
    if np.any(lo == np.inf) or np.any(hi == -np.inf):
        raise ValueError(f"{name}: lo must not be +inf and hi must not be -inf")
    if np.any(lo > hi):
        bad = np.flatnonzero(lo > hi).tolist()
        raise ValueError(f"{name}: lo > hi in coordinate(s) {bad}")
    if samples is not None:
        tol_hi = SUPPORT_TOL * (1.0 + np.abs(np.where(np.isfinite(hi), hi, 0.0)))
        tol_lo = SUPPORT_TOL * (1.0 + np.abs(np.where(np.isfinite(lo), lo, 0.0)))
        above = samples > hi + tol_hi
        below = samples < lo - tol_lo
        if np.any(above) or np.any(below):
            rows = np.flatnonzero(np.any(above | below, axis=1))
            raise ValueError(
                f"samples lie outside {name} in {rows.size} row(s), first {rows[:5].tolist()};"
                " widen the support or clip the samples"
            )
    return lo, hi


def clip_to_support(samples: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Clip samples (already validated to within tolerance) into the box."""
    return np.clip(samples, lo, hi)
