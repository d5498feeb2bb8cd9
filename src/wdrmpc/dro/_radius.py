"""Choosing the Wasserstein radius.

``RadiusRule.CV``: k-fold cross-validation in the spirit of Mohajerin Esfahani & Kuhn
(2018, Sec. 7.2, "reliability-driven" holdout): for every candidate radius and fold,
compute the certificate ``J = sup_{P in B_eps(train)} CVaR_beta(c^T xi)`` on the other
folds and check whether it covers the held-out empirical CVaR; the chosen radius is the
smallest candidate whose coverage frequency is at least ``reliability``.

``RadiusRule.CONCENTRATION``: the a-priori rate of Fournier & Guillin (2015) / Esfahani &
Kuhn (2018, Thm. 3.4), ``eps_N = scale * (log(1/delta) / N)^(1/max(d, 2))`` with
``delta = 1 - reliability``; the constants of the theorem are not computable in
practice, so ``scale`` (default: the mean l1 distance of the samples to their mean) is
an assumption to be documented by the caller; it is conservative in practice.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike

from wdrmpc.config import Reformulation
from wdrmpc.dro._cvar import empirical_cvar_rows
from wdrmpc.dro._exact import _batch_core
from wdrmpc.dro._validate import (
    FloatArray,
    Support,
    check_beta,
    check_matrix,
    check_method,
    check_samples,
    check_support,
    clip_to_support,
)

__all__ = ["RadiusRule", "RadiusSelection", "select_radius"]


class RadiusRule(Enum):
    """How :func:`select_radius` picks the radius (see the module docstring)."""

    CV = "cv"  # k-fold cross-validation of the certificate
    CONCENTRATION = "concentration"  # the a-priori concentration rate


@dataclass(frozen=True)
class RadiusSelection:
    """Result of :func:`select_radius`.

    Attributes
    ----------
    epsilon : float
        The chosen radius.
    candidates : numpy.ndarray
        The candidates considered (sorted); empty for ``CONCENTRATION``.
    coverage : numpy.ndarray
        Per candidate, the fraction of folds whose certificate covered the held-out CVaR.
    mean_certificate : numpy.ndarray
        Per candidate, the mean certificate over folds.
    method : RadiusRule
        The rule that chose it.
    """

    epsilon: float
    candidates: FloatArray
    coverage: FloatArray
    mean_certificate: FloatArray
    method: RadiusRule


def select_radius(
    samples: ArrayLike,
    c: ArrayLike,
    beta: float,
    candidates: ArrayLike | None = None,
    method: RadiusRule = RadiusRule.CV,
    folds: int = 5,
    reliability: float = 0.9,
    support: Support = None,
    reformulation: Reformulation = Reformulation.LIPSCHITZ,
    rng: np.random.Generator | int | None = None,
    scale: float | None = None,
) -> RadiusSelection:
    """Pick the Wasserstein radius for ``sup CVaR_beta(c^T xi)`` from data.

    Parameters
    ----------
    samples : array_like, shape (N, d)
        Samples.
    c : array_like, shape (d,)
        Loss direction.
    beta : float
        CVaR level.
    candidates : array_like, optional
        Radii to try (``CV`` only; required there).
    method : RadiusRule
        See the module docstring.
    folds : int
        Number of folds (2 <= folds <= N).
    reliability : float
        Target coverage frequency in (0, 1).
    support : (lo, hi) or None
        Box support.
    reformulation : Reformulation
        How the certificate is computed.
    rng : numpy.random.Generator or int or None
        Shuffles the samples into folds.
    scale : float, optional
        Scale of the concentration rule.

    Returns
    -------
    RadiusSelection
        If no candidate reaches the target, the largest candidate is returned.
    """
    if not isinstance(method, RadiusRule):
        choices = ", ".join(f"RadiusRule.{m.name}" for m in RadiusRule)
        raise ValueError(f"method must be one of {choices}, got {method!r}")
    x = check_samples(samples)
    n, d = x.shape
    cv = check_matrix(np.ravel(np.asarray(c, dtype=np.float64)), "c", ndim=1)
    if cv.shape != (d,):
        raise ValueError(f"c must have shape ({d},) to match samples, got {cv.shape}")
    b = check_beta(beta)
    rel = check_beta(reliability, "reliability")
    meth = check_method(reformulation, "reformulation")
    lo, hi = check_support(support, d, x)
    x = clip_to_support(x, lo, hi)
    if method is RadiusRule.CONCENTRATION:
        sc = float(np.mean(np.abs(x - x.mean(axis=0)).sum(axis=1))) if scale is None else scale
        if not np.isfinite(sc) or sc < 0:
            raise ValueError(f"scale must be finite and >= 0, got {scale!r}")
        eps = sc * (np.log(1.0 / (1.0 - rel)) / n) ** (1.0 / max(d, 2))
        return RadiusSelection(float(eps), np.zeros(0), np.zeros(0), np.zeros(0), method)
    if candidates is None:
        raise ValueError("candidates is required for method=RadiusRule.CV")
    cand = np.sort(
        check_matrix(np.ravel(np.asarray(candidates, dtype=np.float64)), "candidates", 1)
    )
    if np.any(cand < 0):
        raise ValueError("candidates must be >= 0")
    if int(folds) != folds or not (2 <= folds <= n):
        raise ValueError(f"folds must be an integer in [2, N={n}], got {folds!r}")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    parts = np.array_split(gen.permutation(n), int(folds))
    cover = np.zeros(cand.size)
    cert_sum = np.zeros(cand.size)
    for test_idx in parts:
        train = np.setdiff1d(np.arange(n), test_idx)
        held = float(empirical_cvar_rows((x[test_idx] @ cv)[None, :], b)[0])
        for i, e in enumerate(cand):
            cert = float(_batch_core(x[train], cv[None, :], b, float(e), lo, hi, meth)[0])
            cert_sum[i] += cert
            cover[i] += cert >= held
    coverage = cover / len(parts)
    ok = np.flatnonzero(coverage >= rel)
    eps = float(cand[ok[0]]) if ok.size else float(cand[-1])
    return RadiusSelection(eps, cand, coverage, cert_sum / len(parts), RadiusRule.CV)
