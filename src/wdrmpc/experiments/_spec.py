"""Experiments as data: a small frozen spec per table or figure.

An :class:`Experiment` names a built-in config (or a TOML path), the overrides every
point shares, a sweep (the Cartesian product of its lists) and a *measure*: the name of
a function in :data:`MEASURES` that turns one resolved config into a JSON-able dict.
Copy one of :data:`wdrmpc.experiments.PAPER_EXPERIMENTS` and change its fields to add
your own.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = ["EXTRA_KEYS", "VARIANTS", "Experiment", "Point", "resolve_config"]

#: Sweep/fixed keys that are not run overrides: ``stations`` (a tuple of bus numbers:
#: copies of the config's first station at those buses), ``pv_months`` (the months of
#: PV history, ``data.pv_months``) and ``ac_scenarios`` (the ``ac`` measure's sample
#: count). Every other key must be a ``wdrmpc.run`` override.
EXTRA_KEYS = ("stations", "pv_months", "ac_scenarios", "variant")

#: ``variant`` values: a method with its risk settings (the reliability comparison,
#: docs/reliability.md). The radius of ``robust`` does not matter (no budget anywhere).
VARIANTS: dict[str, dict[str, Any]] = {
    "wdr-joint-conformal": {"method": "wdr-mpc", "target": "joint", "epsilon": "auto",
                            "allocation": "conformal"},
    "wdr-joint": {"method": "wdr-mpc", "target": "joint", "epsilon": "auto",
                  "allocation": "iterative"},
    "wdr-joint-bonferroni": {"method": "wdr-mpc", "target": "joint", "epsilon": "auto",
                             "allocation": "bonferroni"},
    "robust": {"method": "wdr-mpc", "target": "joint", "epsilon": 0.001,
               "allocation": "robust"},
    "wdr-individual": {"method": "wdr-mpc", "target": "individual", "epsilon": 0.001},
    "saa-mpc": {"method": "saa-mpc", "target": "individual", "epsilon": 0.001},
    "normal-mpc": {"method": "normal-mpc", "target": "individual", "epsilon": 0.001},
}


@dataclass(frozen=True)
class Point:
    """One resolved point of an experiment: its id and its full parameter set."""

    experiment: str
    id: str
    params: Mapping[str, Any]
    swept: Mapping[str, Any]


@dataclass(frozen=True)
class Experiment:
    """A declarative experiment: config, shared overrides, sweep and measure.

    Parameters
    ----------
    name : str
        Identifier (letters, digits, ``-`` and ``_``); prefix of every point id.
    config : str
        Built-in config name (``paper-38bus``, ``paper-94bus``) or a TOML path.
    sweep : mapping of str to tuple
        Swept keys and their values; the points are the Cartesian product.
    fixed : mapping of str to value
        Overrides every point shares (``beta``, ``tests``, ``formulation``, ...).
    quick : mapping of str to value
        Overrides applied on top of ``fixed`` in quick mode.
    quick_sweep : mapping of str to tuple, optional
        Replacement sweep in quick mode (``None``: the full sweep).
    measure : str
        Key of :data:`wdrmpc.experiments.MEASURES`: ``run`` (closed loop and
        reliability), ``tubes`` (stage-1 tube and static DR-CVaR radii only),
        ``trajectory`` (``run`` plus the trajectories) or ``ac`` (``run`` plus AC
        validation).
    skip : callable, optional
        ``skip(params, quick) -> bool``: leave a point out (e.g. the exact formulation
        above a sample count). It must be a plain function for the spec to stay data.
    description : str
        One line for the report.

    Examples
    --------
    >>> exp = Experiment(name="my-eps", config="paper-38bus",
    ...                  sweep={"epsilon": (0.0, 0.01)}, fixed={"tests": 200, "periods": 2})
    >>> [p.swept for p in exp.points()]
    [{'epsilon': 0.0}, {'epsilon': 0.01}]
    """

    name: str
    config: str
    sweep: Mapping[str, tuple[Any, ...]] = field(default_factory=dict)
    fixed: Mapping[str, Any] = field(default_factory=dict)
    quick: Mapping[str, Any] = field(default_factory=dict)
    quick_sweep: Mapping[str, tuple[Any, ...]] | None = None
    measure: str = "run"
    skip: Callable[[Mapping[str, Any], bool], bool] | None = None
    description: str = ""

    def __post_init__(self) -> None:
        from wdrmpc.config import OVERRIDE_FIELDS

        if not re.fullmatch(r"[A-Za-z0-9_-]+", self.name):
            raise ValueError(
                f"experiment name {self.name!r} may only use letters, digits, '-' and '_'"
            )
        allowed = set(OVERRIDE_FIELDS) | set(EXTRA_KEYS)
        for where, keys in (("sweep", self.sweep), ("fixed", self.fixed),
                            ("quick", self.quick), ("quick_sweep", self.quick_sweep or {})):
            unknown = sorted(set(keys) - allowed)
            if unknown:
                raise ValueError(
                    f"experiment {self.name!r}: unknown {where} key(s) {unknown}; "
                    f"allowed: {sorted(allowed)}"
                )
        for key, values in {**self.sweep, **(self.quick_sweep or {})}.items():
            if isinstance(values, str) or not hasattr(values, "__iter__"):
                raise ValueError(
                    f"experiment {self.name!r}: sweep[{key!r}] must be a tuple of values, "
                    f"got {values!r}"
                )

    def points(self, quick: bool = False) -> list[Point]:
        """The resolved points, in sweep order (skipped points left out)."""
        sweep = self.quick_sweep if (quick and self.quick_sweep is not None) else self.sweep
        base = {**self.fixed, **(self.quick if quick else {})}
        keys = list(sweep)
        out = []
        for combo in itertools.product(*(tuple(sweep[k]) for k in keys)):
            swept = dict(zip(keys, combo, strict=True))
            params = {**base, **swept}
            if self.skip is not None and self.skip(params, quick):
                continue
            out.append(Point(experiment=self.name, id=self._point_id(swept, params),
                             params=params, swept=swept))
        return out

    def _point_id(self, swept: Mapping[str, Any], params: Mapping[str, Any]) -> str:
        slug = "_".join(f"{k}-{_slug(v)}" for k, v in swept.items()) or "base"
        payload = json.dumps({"config": self.config, "measure": self.measure,
                              "params": _jsonable(dict(params))}, sort_keys=True)
        digest = hashlib.sha256(payload.encode()).hexdigest()[:10]
        return f"{self.name}--{slug}--{digest}"


def _slug(value: Any) -> str:
    text = "-".join(map(str, value)) if isinstance(value, (tuple, list)) else str(value)
    return re.sub(r"[^A-Za-z0-9._-]", "_", text)


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return [_jsonable(v) for v in value]
    return value


#: Risk settings of the paper's experiments: the per-row ("individual") target at the
#: paper's radius (Sec. V: ``epsilon = 0.001``), whatever the built-in config's default.
PAPER_RISK: dict[str, Any] = {"target": "individual", "epsilon": 0.001}


def resolve_config(config: str, params: Mapping[str, Any]) -> Any:
    """The :class:`~wdrmpc.config.ScenarioConfig` of one point.

    Run overrides go through :func:`wdrmpc.config.with_overrides`; ``stations``
    replaces the station list by copies of the first station at the given buses;
    ``pv_months`` replaces ``data.pv_months``.
    """
    from wdrmpc.config import OVERRIDE_FIELDS, load_config, with_overrides

    cfg = load_config(config)
    # the paper's tables: every row at 1 - beta, the paper's radius (unless a point says)
    variant = VARIANTS[params["variant"]] if params.get("variant") is not None else {}
    overrides = {**PAPER_RISK, **variant,
                 **{k: v for k, v in params.items() if k in OVERRIDE_FIELDS}}
    cfg = with_overrides(cfg, **overrides)
    buses = params.get("stations")
    if buses is not None:
        if not cfg.stations:
            raise ValueError(f"config {config!r} has no station to copy for 'stations'")
        template = cfg.stations[0]
        stations = tuple(dataclasses.replace(template, bus=int(b)) for b in buses)
        cfg = dataclasses.replace(cfg, stations=stations)
    months = params.get("pv_months")
    if months is not None:
        cfg = dataclasses.replace(cfg, data=dataclasses.replace(
            cfg.data, pv_months=tuple(int(m) for m in months)))
    return cfg
