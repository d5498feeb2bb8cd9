"""The checks every config section runs in ``__post_init__``: each failure a
ConfigError naming the setting."""

from __future__ import annotations

import math
from typing import Any

from wdrmpc.config._choices import _StrEnum
from wdrmpc.errors import ConfigError, shown

__all__: list[str] = []


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


def _parse_choices(obj: object, section: str, kinds: dict[str, type[_StrEnum]]) -> None:
    """Each named field of a frozen ``obj`` as its enum member (a named ConfigError if it
    is none of them); ``section`` prefixes the field names in the error."""
    for name, kind in kinds.items():
        where = f"{section}.{name}" if section else name
        object.__setattr__(obj, name, kind.parse(getattr(obj, name), where))


def _finite(value: float, name: str) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ConfigError(f"{name} = {shown(value)} must be a finite number")


def _int(value: Any, name: str, minimum: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise ConfigError(f"{name} = {shown(value)} must be an integer >= {minimum}")
