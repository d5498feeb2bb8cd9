"""TOML <-> :class:`ScenarioConfig`, built-in scenarios and overrides."""

from __future__ import annotations

import dataclasses
import difflib
import os
import re
import tomllib
from enum import Enum
from importlib import resources
from pathlib import Path
from typing import Any

from wdrmpc.config._schema import (
    LIST_TYPES,
    SECTION_TYPES,
    ScenarioConfig,
    field_names,
)
from wdrmpc.errors import ConfigError

__all__ = [
    "BUILTIN_CONFIGS",
    "OVERRIDE_FIELDS",
    "config_from_dict",
    "config_to_dict",
    "dump_config",
    "load_config",
    "with_overrides",
]

BUILTIN_CONFIGS = (
    "paper-38bus", "paper-94bus", "paper-38bus-highpv", "simbench-mv-rural",
    "simbench-mvlv-rural", "simbench-mvlv-urban",
    "ieee13", "ieee123", "ieee9500",
)

#: Overrides accepted by ``wdrmpc run`` and sweeps: name -> (section, field).
OVERRIDE_FIELDS: dict[str, tuple[str | None, str]] = {
    "beta": ("risk", "beta"),
    "epsilon": ("risk", "epsilon"),
    "target": ("risk", "target"),
    "allocation": ("risk", "allocation"),
    "guarantee": ("risk", "guarantee"),
    "confidence": ("risk", "confidence"),
    "calibration_share": ("risk", "calibration_share"),
    "static_samples": ("risk", "static_samples"),
    "dynamic_samples": ("risk", "dynamic_samples"),
    "tests": ("risk", "tests"),
    "rounds": ("risk", "rounds"),
    "horizon": ("time", "horizon"),
    "periods": ("time", "periods"),
    "seed": (None, "seed"),
    "method": (None, "method"),
    "formulation": ("solver", "formulation"),
    "ev_model": ("data", "ev_model"),
}


def _unknown(keys: set[str], allowed: list[str], where: str) -> None:
    for key in sorted(keys):
        close = difflib.get_close_matches(key, allowed, n=3)
        hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        raise ConfigError(
            f"unknown key {key!r} in {where}{hint} (allowed: {', '.join(allowed)})"
        )


def _build(cls: type, table: Any, where: str) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table, got {type(table).__name__}")
    allowed = field_names(cls)
    _unknown(set(table) - set(allowed), allowed, where)
    try:
        return cls(**table)
    except TypeError as exc:  # missing required field, e.g. bus
        missing = re.findall(r"'(\w+)'", str(exc)) if "missing" in str(exc) else []
        if missing:
            keys = ", ".join(repr(m) for m in missing)
            what = " (the case bus it is connected to)" if missing == ["bus"] else ""
            raise ConfigError(f"{where}: missing required key {keys}{what}") from None
        raise ConfigError(f"{where}: {exc}") from None


def config_from_dict(data: dict[str, Any]) -> ScenarioConfig:
    """Build and validate a :class:`ScenarioConfig` from a nested dict (parsed TOML)."""
    allowed = field_names(ScenarioConfig)
    _unknown(set(data) - set(allowed), allowed, "the scenario (top level)")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key in SECTION_TYPES:
            kwargs[key] = _build(SECTION_TYPES[key], value, f"[{key}]")
        elif key in LIST_TYPES:
            if not isinstance(value, list):
                raise ConfigError(f"{key} must be an array of tables ([[{key}]])")
            kwargs[key] = tuple(
                _build(LIST_TYPES[key], item, f"[[{key}]] entry {i + 1}")
                for i, item in enumerate(value)
            )
        else:
            kwargs[key] = value
    return ScenarioConfig(**kwargs)


def _plain(value: Any) -> Any:
    if isinstance(value, Enum):
        return value.value
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            f.name: _plain(getattr(value, f.name))
            for f in dataclasses.fields(value)
            if getattr(value, f.name) is not None
        }
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def config_to_dict(config: ScenarioConfig) -> dict[str, Any]:
    """The fully resolved configuration as plain data (TOML/JSON-serialisable)."""
    result: dict[str, Any] = _plain(config)
    return result


def dump_config(config: ScenarioConfig, path: str | os.PathLike[str]) -> None:
    """Write ``config`` as TOML; ``load_config`` reads it back to an equal value."""
    import tomli_w

    Path(path).write_text(tomli_w.dumps(config_to_dict(config)), encoding="utf-8")


def load_config(config: str | os.PathLike[str] | ScenarioConfig = "paper-38bus") -> ScenarioConfig:
    """Load a scenario from a built-in name (``paper-38bus``, ``paper-94bus``), a TOML path,
    or ``"dss:<path>"``: an OpenDSS feeder of one's own as it is (:func:`feeder_config`)."""
    if isinstance(config, ScenarioConfig):
        return config
    if not isinstance(config, (str, os.PathLike)):
        raise ConfigError(
            f"config = {config!r} ({type(config).__name__}): give a built-in name "
            f"({', '.join(BUILTIN_CONFIGS)}), a TOML path or a ScenarioConfig"
        )
    text_name = str(config)
    if text_name.startswith(DSS_CASE):
        return feeder_config(text_name[len(DSS_CASE):])
    if text_name in BUILTIN_CONFIGS:
        text = (
            resources.files("wdrmpc.config").joinpath("builtin", f"{text_name}.toml")
            .read_text(encoding="utf-8")
        )
        where = f"built-in config {text_name!r}"
    else:
        path = Path(config)
        if not path.is_file():
            close = difflib.get_close_matches(text_name, BUILTIN_CONFIGS, n=2)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise ConfigError(
                f"config {text_name!r} is neither a built-in name "
                f"({', '.join(BUILTIN_CONFIGS)}) nor an existing TOML file{hint}"
            )
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise ConfigError(
                f"{path}: not a UTF-8 text file (byte {exc.start}: {exc.reason}); a scenario "
                "is a TOML file saved as UTF-8"
            ) from None
        where = str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: invalid TOML: {exc}") from None
    if text_name not in BUILTIN_CONFIGS:
        _resolve_paths(data, Path(config).parent)
    try:
        return config_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


#: ``load_config("dss:<path>")``: a feeder's OpenDSS file, the scenario of the feeder alone
DSS_CASE = "dss:"


def feeder_config(path: str | os.PathLike[str]) -> ScenarioConfig:
    """The scenario of an OpenDSS feeder with no devices of one's own: its loads (and its
    own PV systems, generators, capacitors and regulators as OpenDSS solves them) under
    the default limits (0.95-1.05 p.u.), the substation absorbing the whole forecast
    error (no DG to share it: ``grid.substation_in_decision_rule = true``). ``wdrmpc check
    dss:<path>`` says whether the feeder's own day fits the limits; a TOML with ``case =
    "dss:<path>"`` adds DGs, PV units and stations (docs/tutorial.md, Part 3)."""
    file = Path(path)
    if not str(path) or not file.is_file():
        raise ConfigError(
            f"config 'dss:{path}': no such OpenDSS file; give the path of the feeder's "
            "master .dss file (the one that compiles the circuit), e.g. "
            "dss:feeders/Master.dss")
    return config_from_dict({"name": file.stem, "case": DSS_CASE + str(file.resolve()),
                             "grid": {"substation_in_decision_rule": True}})


#: File keys of a TOML resolved against the TOML's folder: the network and the data files.
_PATH_KEYS = (("case",), ("data", "demand"), ("data", "price"), ("data", "pv_csv"),
              ("data", "ev_csv"))


def _resolve_paths(data: dict[str, Any], root: Path) -> None:
    """A relative file path in a TOML names a file beside the TOML when one is there
    (as a sweep's ``base``); otherwise it is left as written (the current folder, a
    MATPOWER case name, ``"builtin"``)."""
    for keys in _PATH_KEYS:
        table: Any = data
        for k in keys[:-1]:
            table = table.get(k) if isinstance(table, dict) else None
        if not isinstance(table, dict):
            continue
        value = table.get(keys[-1])
        if not isinstance(value, str) or value == "builtin":
            continue
        prefix = "dss:" if keys == ("case",) and value.startswith("dss:") else ""
        path = value[len(prefix):]  # an OpenDSS feeder's file, read beside the TOML too
        if Path(path).is_absolute():
            continue
        beside = root / path
        if beside.is_file():
            table[keys[-1]] = prefix + str(beside.resolve())


def with_overrides(config: ScenarioConfig, **overrides: Any) -> ScenarioConfig:
    """Return a copy of ``config`` with run options replaced (``None`` values are ignored).

    Accepted names are those of :data:`OVERRIDE_FIELDS` (the ``wdrmpc run`` options).
    """
    top: dict[str, Any] = {}
    sections: dict[str, dict[str, Any]] = {}
    for name, value in overrides.items():
        if value is None:
            continue
        if name not in OVERRIDE_FIELDS:
            _unknown({name}, sorted(OVERRIDE_FIELDS), "overrides")
        section, key = OVERRIDE_FIELDS[name]
        if section is None:
            top[key] = value
        else:
            sections.setdefault(section, {})[key] = value
    for section, values in sections.items():
        top[section] = dataclasses.replace(getattr(config, section), **values)
    return dataclasses.replace(config, **top) if top else config
