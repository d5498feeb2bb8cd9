"""Small I/O helpers shared by the run checkpoint, sweeps, experiments and the summary's
records."""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["KeyedRecord", "json_default", "prepare_output_dir", "write_atomic",
           "write_json_atomic"]


class KeyedRecord:
    """A frozen dataclass a stage hands to the run summary, also read by key
    (``record["method"]``) as the summary's plain mappings were read before they were
    typed; an unknown key is a :class:`KeyError` naming the record's fields."""

    def __getitem__(self, key: str) -> Any:
        names = list(getattr(self, "__dataclass_fields__", {}))
        if key not in names:
            raise KeyError(f"{type(self).__name__} has no {key!r}; its keys are {names}")
        return getattr(self, key)


def json_default(value: Any) -> Any:
    """JSON fallback: numpy scalars and arrays as plain numbers and lists, else ``str``."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def prepare_output_dir(path: str | os.PathLike[str], *, what: str = "--out") -> Path:
    """Create the output folder ``path`` if needed and check that files can be written in it.

    Called before any work, so an unusable folder fails in a second rather than after
    stage 1. Raises :class:`~wdrmpc.errors.OutputError` naming ``what`` and the folder.
    """
    from wdrmpc.errors import OutputError

    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise OutputError(
            f"{what} {str(folder)!r} is an existing file, not a folder; "
            "give a folder path (it is created if missing)"
        )
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".wdrmpc-write-test.{os.getpid()}.{uuid.uuid4().hex[:8]}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise OutputError(
            f"{what} {str(folder)!r} cannot be used as the output folder ({reason}); "
            "give a folder you can write to"
        ) from None
    return folder


def write_atomic(path: str | os.PathLike[str], write: Callable[[Path], Any]) -> None:
    """``write(tmp)`` to a unique temporary file beside ``path``, then rename it to ``path``.

    A reader never sees a half-written file, and a killed writer leaves the old file.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        write(tmp)
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)


def write_json_atomic(
    path: str | os.PathLike[str], payload: Any, *, indent: int | None = 2
) -> None:
    """Write ``payload`` as JSON to ``path`` through :func:`write_atomic`."""
    text = json.dumps(payload, indent=indent, default=json_default)
    write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
