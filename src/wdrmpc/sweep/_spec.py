"""Sweep specifications: a base scenario, a list of seeds and a grid of run options.

A spec is a TOML file::

    base = "paper-38bus"          # a built-in name or a path (relative to the spec file)
    seeds = [0, 1, 2]

    [grid]
    epsilon = [0.0, 0.01, 0.05]
    method = ["wdr-mpc", "saa-mpc"]

The points are the Cartesian product of the grid lists times the seeds.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wdrmpc.errors import ConfigError

__all__ = ["GRID_FIELDS", "SweepPoint", "SweepSpec", "load_spec", "point_id"]

#: Grid keys and the Python types their values must have (the ``wdrmpc run`` options
#: of :data:`wdrmpc.config.OVERRIDE_FIELDS` except ``seed``, which has its own list).
GRID_FIELDS: dict[str, tuple[type, ...]] = {
    "epsilon": (float, int, str),  # a radius in MW or "auto"
    "beta": (float, int),
    "static_samples": (int,),
    "dynamic_samples": (int,),
    "tests": (int,),
    "rounds": (int,),
    "horizon": (int,),
    "periods": (int,),
    "method": (str,),
    "formulation": (str,),
    "ev_model": (str,),
    "target": (str,),
    "allocation": (str,),
    "guarantee": (str,),
    "confidence": (float,),
    "calibration_share": (float,),
}

_SPEC_KEYS = ("base", "seeds", "grid")
_SAFE = re.compile(r"[^A-Za-z0-9._+-]+")
_ID_OK = re.compile(r"^[A-Za-z0-9._+-]{1,160}$")
_READABLE_MAX = 96


def _unknown_key(key: str, allowed: list[str], where: str) -> ConfigError:
    import difflib

    close = difflib.get_close_matches(key, allowed, n=3)
    hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    return ConfigError(f"unknown key {key!r} in {where}{hint} (allowed: {', '.join(allowed)})")


def _type_name(types: tuple[type, ...]) -> str:
    return " or ".join(t.__name__ for t in types)


def _check_value(name: str, value: Any, types: tuple[type, ...], where: str) -> Any:
    # bool is an int subclass; a TOML ``true`` is never a valid sample count or radius
    if isinstance(value, bool) or not isinstance(value, types):
        raise ConfigError(
            f"{where} must hold {_type_name(types)} values, got {value!r} "
            f"({type(value).__name__})"
        )
    if name == "epsilon" and isinstance(value, str) and value != "auto":
        raise ConfigError(f"{where} must hold radii in MW or 'auto', got {value!r}")
    if float in types and isinstance(value, int):
        return float(value)
    return value


def _format_value(value: Any) -> str:
    if isinstance(value, float):
        text = repr(value)
        return text[:-2] if text.endswith(".0") else text
    return str(value)


def point_id(params: dict[str, Any], seed: int, *, base: str = "") -> str:
    """Return the stable, readable identifier of one sweep point.

    The identifier is ``<name>-<value>_..._seed-<seed>__<hash>``: the parameters in
    sorted order (truncated to stay short), then the first 10 hex digits of a SHA-256 of
    the canonical JSON of ``base``, the parameters and the seed. It depends neither on
    the order of the keys nor on the process, so a rerun finds the same folder.

    Parameters
    ----------
    params : the swept run options of the point (``{"epsilon": 0.05, ...}``).
    seed : the point's random seed.
    base : a fingerprint of the base scenario (see :meth:`SweepSpec.base_fingerprint`).

    Returns
    -------
    str
        A name made of ``[A-Za-z0-9._+-]`` only, safe as a folder name.

    Examples
    --------
    >>> point_id({"epsilon": 0.05, "method": "wdr-mpc"}, 3)[:40]
    'epsilon-0.05_method-wdr-mpc_seed-3__'
    """
    items = sorted(params.items())
    readable = "_".join(f"{k}-{_SAFE.sub('', _format_value(v))}" for k, v in items)
    readable = f"{readable}_seed-{seed}" if readable else f"seed-{seed}"
    if len(readable) > _READABLE_MAX:
        readable = readable[:_READABLE_MAX].rstrip("_-.")
    canon = json.dumps({"base": base, "params": dict(items), "seed": seed},
                       sort_keys=True, separators=(",", ":"))
    digest = hashlib.sha256(canon.encode("utf-8")).hexdigest()[:10]
    return f"{readable}__{digest}"


def check_point_id(pid: str) -> str:
    """Raise :class:`ConfigError` unless ``pid`` is a safe, non-empty folder name."""
    if not isinstance(pid, str) or not _ID_OK.match(pid) or pid in {".", ".."}:
        raise ConfigError(
            f"point id {pid!r} is not a safe folder name; use 1-160 characters "
            "from A-Z a-z 0-9 . _ + -"
        )
    return pid


@dataclass(frozen=True)
class SweepPoint:
    """One point of a sweep: its identifier, swept run options and seed."""

    point_id: str
    params: dict[str, Any]
    seed: int

    @property
    def overrides(self) -> dict[str, Any]:
        """The keyword arguments of :func:`wdrmpc.run` for this point (params + seed)."""
        return {**self.params, "seed": self.seed}


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: base scenario, seeds and grid of run options.

    Parameters
    ----------
    base : a built-in config name (``paper-38bus``, ``paper-94bus``) or a TOML path.
    seeds : the seeds; every grid point runs once per seed.
    grid : run option -> the list of its values (keys of :data:`GRID_FIELDS`).

    Raises
    ------
    ConfigError
        An unknown grid key, an empty or repeated list, a value of the wrong type, or a
        value the base scenario rejects; the message names the field.
    """

    base: str
    seeds: tuple[int, ...]
    grid: dict[str, tuple[Any, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.base, str) or not self.base:
            raise ConfigError(f"sweep 'base' must be a config name or path, got {self.base!r}")
        seeds = self.seeds
        if isinstance(seeds, (str, bytes)) or not isinstance(seeds, (list, tuple)):
            raise ConfigError(f"sweep 'seeds' must be a list of integers, got {seeds!r}")
        if not seeds:
            raise ConfigError("sweep 'seeds' is empty; give at least one seed, e.g. [0]")
        clean_seeds = tuple(_check_value("seeds", s, (int,), "sweep 'seeds'") for s in seeds)
        if any(s < 0 for s in clean_seeds):
            raise ConfigError(f"sweep 'seeds' must be non-negative, got {list(clean_seeds)}")
        if len(set(clean_seeds)) != len(clean_seeds):
            raise ConfigError(f"sweep 'seeds' has repeated values: {list(clean_seeds)}")
        object.__setattr__(self, "seeds", clean_seeds)
        if not isinstance(self.grid, dict):
            raise ConfigError(f"sweep 'grid' must be a table, got {type(self.grid).__name__}")
        clean: dict[str, tuple[Any, ...]] = {}
        for key, values in self.grid.items():
            if key == "seed":
                raise ConfigError("grid key 'seed' is not allowed; list seeds in 'seeds'")
            if key not in GRID_FIELDS:
                raise _unknown_key(key, sorted(GRID_FIELDS), "[grid]")
            where = f"grid.{key}"
            if isinstance(values, (str, bytes)) or not isinstance(values, (list, tuple)):
                raise ConfigError(f"{where} must be a list of values, got {values!r}")
            if not values:
                raise ConfigError(f"{where} is an empty list; give at least one value")
            checked = tuple(_check_value(key, v, GRID_FIELDS[key], where) for v in values)
            if len(set(checked)) != len(checked):
                raise ConfigError(f"{where} has repeated values: {list(checked)}")
            clean[key] = checked
        object.__setattr__(self, "grid", clean)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, data: dict[str, Any], *, root: str | os.PathLike[str] | None = None,
                  where: str = "sweep spec") -> SweepSpec:
        """Build a spec from a parsed TOML table; a relative ``base`` path is under ``root``."""
        if not isinstance(data, dict):
            raise ConfigError(f"{where} must be a table, got {type(data).__name__}")
        for key in data:
            if key not in _SPEC_KEYS:
                raise _unknown_key(key, list(_SPEC_KEYS), where)
        for key in ("base", "seeds"):
            if key not in data:
                raise ConfigError(f"{where}: missing required key {key!r}")
        base = data["base"]
        if isinstance(base, str) and root is not None:
            from wdrmpc.config import BUILTIN_CONFIGS

            if base not in BUILTIN_CONFIGS and not Path(base).is_absolute():
                base = str((Path(root) / base).resolve())
        try:
            return cls(base=base, seeds=data["seeds"], grid=data.get("grid", {}))
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None

    # ------------------------------------------------------------------ queries
    @property
    def parameters(self) -> list[str]:
        """The swept run options, sorted."""
        return sorted(self.grid)

    def load_base(self) -> Any:
        """Load the base :class:`~wdrmpc.config.ScenarioConfig` (raises ConfigError)."""
        from wdrmpc.config import load_config

        return load_config(self.base)

    def base_fingerprint(self) -> str:
        """A short hash of the base scenario's full content (part of every point id)."""
        from wdrmpc.config import config_to_dict

        text = json.dumps(config_to_dict(self.load_base()), sort_keys=True, default=str)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]

    def points(self) -> list[SweepPoint]:
        """Every point: the product of the grid lists times the seeds, in spec order."""
        keys = list(self.grid)
        fingerprint = self.base_fingerprint()
        out = []
        for combo in itertools.product(*(self.grid[k] for k in keys)):
            params = dict(zip(keys, combo, strict=True))
            for seed in self.seeds:
                out.append(SweepPoint(point_id(params, seed, base=fingerprint), params, seed))
        return out

    def validate_points(self) -> None:
        """Build every point's scenario so a bad value fails before any run starts."""
        from wdrmpc.config import with_overrides

        base = self.load_base()
        for point in self.points():
            try:
                with_overrides(base, **point.overrides)
            except ConfigError as exc:
                raise ConfigError(f"sweep point {point.point_id}: {exc}") from None
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"sweep point {point.point_id}: {exc}") from None


def load_spec(spec: str | os.PathLike[str] | SweepSpec) -> SweepSpec:
    """Read and validate a sweep spec TOML file (or return a :class:`SweepSpec` as is).

    Raises
    ------
    ConfigError
        The file is missing, is not valid TOML, or fails :class:`SweepSpec` validation.
    """
    if isinstance(spec, SweepSpec):
        return spec
    path = Path(spec)
    return SweepSpec.from_dict(read_spec_file(path, "sweep spec"), root=path.parent,
                               where=str(path))


def read_spec_file(path: Path, what: str) -> dict[str, Any]:
    """The TOML table of a spec file (a sweep's or a fleet's); ConfigError naming ``what``
    and the file if it is missing or not valid TOML."""
    if not path.is_file():
        raise ConfigError(f"{what} {str(path)!r} does not exist or is not a file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None
