"""Figure of one station's tube: SoC limits, tightened set and tube around a plan."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from wdrmpc.tube._stage1 import Stage1Result

__all__ = ["plot_tube"]


def plot_tube(
    stage1: Stage1Result,
    soc_min: float,
    soc_max: float,
    nominal: ArrayLike | None = None,
    realised: ArrayLike | None = None,
    *,
    station: int = 0,
    ax: Axes | None = None,
) -> Figure:
    """Plot the SoC limits, the tightened set ``Z(k)`` and the tube of one station.

    Parameters
    ----------
    stage1 : Stage1Result
        Output of :func:`compute_stage1`.
    soc_min, soc_max : float
        SoC limits of the station (MWh).
    nominal : array_like, shape (T + 1,), optional
        Nominal SoC trajectory ``z``; the tube ``z + [a_lo, a_hi]`` is drawn around it.
    realised : array_like, shape (M, T + 1) or (T + 1,), optional
        Realised SoC trajectories ``z + e`` to overlay (thin lines).
    station : int, default 0
        Column of the station to draw.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; by default a new :class:`matplotlib.figure.Figure`
        (no pyplot state) with one axes.

    Returns
    -------
    matplotlib.figure.Figure
        The figure holding the axes.
    """
    from matplotlib.figure import Figure

    s = stage1.lo.shape[1]
    if not (0 <= station < s):
        raise ValueError(f"station must be in 0..{s - 1}, got {station}")
    if ax is None:
        fig = Figure(figsize=(7.0, 3.5))
        ax = fig.add_subplot(1, 1, 1)
    else:
        owner = ax.get_figure()
        if owner is None:
            raise ValueError("ax must belong to a figure")
        fig = owner if isinstance(owner, Figure) else owner.figure  # a subfigure's root
    t1 = stage1.lo.shape[0]
    k = np.arange(t1) * stage1.dt_h
    ax.axhline(soc_min, color="k", lw=1.2, label="SoC limits")
    ax.axhline(soc_max, color="k", lw=1.2)
    ax.fill_between(
        k,
        stage1.sets.z_lo[:, station],
        stage1.sets.z_hi[:, station],
        step=None,
        color="tab:green",
        alpha=0.15,
        label="tightened set Z(k)",
    )
    if nominal is not None:
        z = np.asarray(nominal, dtype=float)
        if z.shape != (t1,):
            raise ValueError(f"nominal must have shape ({t1},), got {z.shape}")
        ax.plot(k, z, color="tab:blue", lw=1.6, label="nominal z")
        ax.fill_between(
            k,
            z + stage1.lo[:, station],
            z + stage1.hi[:, station],
            color="tab:blue",
            alpha=0.25,
            label=f"tube ({stage1.method.value})",
        )
    if realised is not None:
        x = np.atleast_2d(np.asarray(realised, dtype=float))
        if x.shape[1] != t1:
            raise ValueError(f"realised must have shape (M, {t1}), got {x.shape}")
        for i, row in enumerate(x[:50]):
            ax.plot(
                k, row, color="tab:gray", lw=0.5, alpha=0.5, label="realised" if i == 0 else None
            )
    ax.set_xlabel("time (h)")
    ax.set_ylabel("SoC (MWh)")
    ax.set_title(
        f"{stage1.station_names[station]}: beta={stage1.beta:g}, eps={stage1.epsilon:g}, "
        f"K={stage1.gain[station]:.3g}"
    )
    ax.legend(loc="best", fontsize="small")
    return fig
