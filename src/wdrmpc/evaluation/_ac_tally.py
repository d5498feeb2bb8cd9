"""What the AC check accumulates over its batches of realisations, for the single-phase
(power-grid-model) and the three-phase (OpenDSS) engines alike."""

from __future__ import annotations

from typing import Any

import numpy as np

from wdrmpc.errors import WdrmpcError

__all__ = ["ACTally"]


class ACTally:
    """Per realisation whether the linear and the AC voltages hold their limits, the
    extremes, the largest violation and ``|V_ac - V_lin|``, and the per (period, node)
    envelope of the AC voltages (NaN only where every flow diverged)."""

    def __init__(self, n_total: int, n_periods: int, n_env: int) -> None:
        self.n_total, self.n_periods = int(n_total), int(n_periods)
        self.ok_lin = np.empty(self.n_total, dtype=bool)
        self.ok_ac = np.empty(self.n_total, dtype=bool)
        self.node_lo = np.full((n_periods, n_env), np.nan)
        self.node_hi = np.full((n_periods, n_env), np.nan)
        self.ac_min, self.ac_max = np.inf, -np.inf
        self.lin_min, self.lin_max = np.inf, -np.inf
        self.viol = self.dv_max = self.dv_sum = 0.0
        self.diverged = 0

    def envelope(self, v_ac: np.ndarray) -> None:
        """A batch's AC voltages (n, Tl, nodes) into the per (period, node) envelope."""
        np.fmin(self.node_lo, np.fmin.reduce(v_ac, axis=0), out=self.node_lo)
        np.fmax(self.node_hi, np.fmax.reduce(v_ac, axis=0), out=self.node_hi)

    def add(self, at: slice, *, ok_lin: np.ndarray, ok_ac: np.ndarray,
            ac: tuple[np.ndarray, np.ndarray] | None, lin: tuple[np.ndarray, np.ndarray],
            over_ac: np.ndarray, dv: np.ndarray, diverged: int) -> None:
        """One batch: realisations ``at``; ``ac`` and ``lin`` arrays whose extremes are
        the AC and the linear voltages' (``ac`` None: every flow of the batch diverged);
        ``over_ac`` the AC violations, ``dv`` ``|V_ac - V_lin|``, ``diverged`` the batch's
        diverged flows."""
        self.ok_lin[at], self.ok_ac[at] = ok_lin, ok_ac
        if ac is not None:
            self.ac_min = min(self.ac_min, float(np.nanmin(ac[0])))
            self.ac_max = max(self.ac_max, float(np.nanmax(ac[1])))
        self.lin_min = min(self.lin_min, float(lin[0].min()))
        self.lin_max = max(self.lin_max, float(lin[1].max()))
        self.viol = max(self.viol, float(np.nanmax(over_ac, initial=0.0)))
        self.dv_max = max(self.dv_max, float(np.nanmax(dv, initial=0.0)))
        self.dv_sum += float(np.nansum(dv))
        self.diverged += int(diverged)

    def fields(self, n_judged: int, engine: str) -> dict[str, Any]:
        """The :class:`~wdrmpc.evaluation.ACValidation` fields the tally holds
        (``n_judged`` nodes per flow in the mean ``|V_ac - V_lin|``); a named error when
        every ``engine`` flow diverged."""
        if not np.isfinite(self.ac_min):
            raise WdrmpcError(f"every {engine} power flow diverged; the realised loading is "
                              "infeasible")
        ok_lin, ok_ac = self.ok_lin, self.ok_ac
        return {
            "n_scenarios": self.n_total, "n_periods": self.n_periods,
            "reliability_lin": float(ok_lin.mean()), "reliability_ac": float(ok_ac.mean()),
            "lin_ok_ac_violated": int((ok_lin & ~ok_ac).sum()),
            "lin_violated_ac_ok": int((~ok_lin & ok_ac).sum()),
            "max_abs_dv_pu": self.dv_max,
            "mean_abs_dv_pu": self.dv_sum / (self.n_total * self.n_periods * n_judged),
            "v_ac_min_pu": self.ac_min, "v_ac_max_pu": self.ac_max,
            "v_lin_min_pu": self.lin_min, "v_lin_max_pu": self.lin_max,
            "max_violation_ac_pu": self.viol, "diverged": self.diverged,
        }
