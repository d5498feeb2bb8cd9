"""The voltage unbalance of a three-phase bus by the standards' definitions, on complex
phase voltages ``(..., 3)`` (phases a, b, c, line-to-neutral, any common unit):

* **PVUR**, the phase voltage unbalance rate (IEEE Std 112's, on phase magnitudes; zero
  sequence included): ``max_phi |(|V_phi| - mean |V|)| / mean |V|``;
* **LVUR**, the line voltage unbalance rate (ANSI C84.1 Annex D, NEMA MG1 14.35; 3 % at
  the service point in C84.1): the same on the three line-to-line magnitudes
  ``|V_a - V_b|``, ``|V_b - V_c|``, ``|V_c - V_a|``;
* **VUF**, the voltage unbalance factor (IEC 61000-4-30, EN 50160: 2 % for 95 % of the
  week's 10-minute values): ``|V_2| / |V_1|``, negative over positive sequence,
  ``V_1 = (V_a + h V_b + h^2 V_c) / 3``, ``V_2 = (V_a + h^2 V_b + h V_c) / 3``,
  ``h = e^{j 2 pi / 3}`` (the same of line-to-line or line-to-neutral phasors: the zero
  sequence does not enter).

The stage-2 rows of the ``voltage_unbalance`` family are PVUR's (docs/network.md,
"Voltage unbalance"); these are the exact values the model and the AC check are read by.
"""

from __future__ import annotations

import numpy as np

__all__ = ["line_magnitudes", "lvur", "pvur", "sequence_components", "vuf"]

_H = np.exp(2j * np.pi / 3.0)


def _rate(m: np.ndarray) -> np.ndarray:
    mean = m.mean(axis=-1)
    out: np.ndarray = np.abs(m - mean[..., None]).max(axis=-1) / mean
    return out


def pvur(v: np.ndarray) -> np.ndarray:
    """``(...)`` the phase voltage unbalance rate of phasors ``(..., 3)``."""
    return _rate(np.abs(np.asarray(v)))


def line_magnitudes(v: np.ndarray) -> np.ndarray:
    """``(..., 3)`` ``|V_a - V_b|, |V_b - V_c|, |V_c - V_a|``."""
    v = np.asarray(v)
    out: np.ndarray = np.abs(v - np.roll(v, -1, axis=-1))
    return out


def lvur(v: np.ndarray) -> np.ndarray:
    """``(...)`` the line voltage unbalance rate of phase phasors ``(..., 3)``."""
    return _rate(line_magnitudes(v))


def sequence_components(v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(V_0, V_1, V_2)`` of phase phasors ``(..., 3)``."""
    v = np.asarray(v)
    a, b, c = v[..., 0], v[..., 1], v[..., 2]
    return ((a + b + c) / 3.0, (a + _H * b + _H**2 * c) / 3.0, (a + _H**2 * b + _H * c) / 3.0)


def vuf(v: np.ndarray) -> np.ndarray:
    """``(...)`` the voltage unbalance factor ``|V_2| / |V_1|`` of phasors ``(..., 3)``."""
    _, v1, v2 = sequence_components(v)
    out: np.ndarray = np.abs(v2) / np.abs(v1)
    return out
