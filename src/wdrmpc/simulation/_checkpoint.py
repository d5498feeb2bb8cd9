"""Per-period checkpoints of a closed-loop run, so a killed run resumes where it stopped.

After every period the applied action, the nominal state and the period's figures are
written (temporary file, then rename) to a JSON file tagged with a hash of the fully
resolved configuration. A rerun with the same configuration and file restores the
finished periods and solves only the rest. A file that cannot be used (unreadable,
malformed, another format version or another configuration) is ignored with a
:class:`RuntimeWarning` naming it and the reason, and the run starts from period 0 (and
overwrites it).
"""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from wdrmpc._io import write_json_atomic
from wdrmpc.config import ScenarioConfig, config_to_dict
from wdrmpc.families import Side
from wdrmpc.mpc import PeriodResult, PeriodStatus, Violation

__all__ = ["config_hash", "load_basis", "load_periods", "save_periods"]

#: 2: the solver basis after the last period (exact resumption); 3: a soft period's
#: violations name their family (wdrmpc.families) and side
_VERSION = 3


def config_hash(config: ScenarioConfig) -> str:
    """A stable hash of the fully resolved configuration."""
    text = json.dumps(config_to_dict(config), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _record(p: PeriodResult) -> dict[str, Any]:
    return {
        "t0": p.t0, "status": p.status.value, "objective": p.objective,
        "cost_parts": p.cost_parts, "update_s": p.update_s, "solve_s": p.solve_s,
        "iterations": p.iterations, "violations": list(p.violations),
        "violation_details": [dataclasses.asdict(v) for v in p.violation_details],
        "applied": {k: np.asarray(v).tolist() for k, v in p.applied.items()},
        "v_first": np.asarray(p.plan["v"][0]).tolist(),
    }


def _period(rec: dict[str, Any]) -> PeriodResult:
    applied = {k: np.asarray(v, dtype=float) for k, v in rec["applied"].items()}
    plan = {"v": np.asarray([rec["v_first"]], dtype=float)}
    return PeriodResult(
        t0=int(rec["t0"]), status=PeriodStatus(rec["status"]), objective=float(rec["objective"]),
        cost_parts={k: float(v) for k, v in rec["cost_parts"].items()},
        update_s=float(rec["update_s"]), solve_s=float(rec["solve_s"]),
        iterations=int(rec["iterations"]), applied=applied, plan=plan,
        violations=tuple(rec["violations"]),
        violation_details=tuple(Violation(**{**v, "side": Side(v["side"])})
                                for v in rec.get("violation_details", [])),
    )


def _pack(a: np.ndarray) -> str:
    return base64.b64encode(np.asarray(a, dtype=np.int8).tobytes()).decode("ascii")


def _unpack(text: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(text), dtype=np.int8).copy()


def save_periods(
    path: Path, config: ScenarioConfig, periods: list[PeriodResult],
    basis: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """Write the finished periods atomically, with the solver basis after the last one."""
    payload: dict[str, Any] = {"version": _VERSION, "config_hash": config_hash(config),
                               "periods": [_record(p) for p in periods]}
    if basis is not None:
        payload["basis"] = {"after_period": periods[-1].t0, "col": _pack(basis[0]),
                            "row": _pack(basis[1])}
    write_json_atomic(path, payload, indent=None)


def _payload(path: Path, config: ScenarioConfig) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        payload = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if (not isinstance(payload, dict) or payload.get("version") != _VERSION
            or payload.get("config_hash") != config_hash(config)):
        return None
    return payload


def load_basis(
    path: Path, config: ScenarioConfig, after_period: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """The saved solver basis after period ``after_period`` (None if there is none)."""
    payload = _payload(path, config)
    rec = payload.get("basis") if payload is not None else None
    if not isinstance(rec, dict) or rec.get("after_period") != after_period:
        return None
    return _unpack(rec["col"]), _unpack(rec["row"])


def _ignore(path: Path, why: str) -> list[PeriodResult]:
    warnings.warn(f"ignoring the checkpoint {path}: {why}; the run starts from period 0 and "
                  "overwrites it", RuntimeWarning, stacklevel=3)
    return []


def load_periods(path: Path, config: ScenarioConfig) -> list[PeriodResult]:
    """The finished periods of a run of this configuration ([] if none or another run's).

    A missing file is a fresh run; a file that cannot be used is ignored with a
    :class:`RuntimeWarning` that names it and says why.
    """
    if not path.is_file():
        return []
    try:
        payload = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return _ignore(path, f"unreadable ({type(exc).__name__}: {exc})")
    if not isinstance(payload, dict):
        return _ignore(path, f"not a checkpoint (a JSON {type(payload).__name__})")
    if payload.get("version") != _VERSION:
        return _ignore(path, f"checkpoint format version {payload.get('version')!r}, this "
                             f"version reads {_VERSION}")
    if payload.get("config_hash") != config_hash(config):
        return _ignore(path, f"written by another configuration (hash "
                             f"{payload.get('config_hash')!r}, this run's "
                             f"{config_hash(config)!r})")
    try:
        periods = [_period(r) for r in payload.get("periods", [])]
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        return _ignore(path, f"malformed period record ({type(exc).__name__}: {exc})")
    if [p.t0 for p in periods] != list(range(len(periods))):
        return _ignore(path, f"its periods {[p.t0 for p in periods]} are not 0, 1, 2, ...")
    return periods[: config.time.periods]
