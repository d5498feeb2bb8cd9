"""One place that creates HiGHS instances, quietly.

HiGHS writes its start-up banner ("Running HiGHS ... THIRD_PARTY_NOTICES.md") to the
process's standard output when the first ``highspy.Highs()`` is constructed, before any
option can turn the output off, so it headed every ``wdrmpc run`` and ``check``. The
first construction runs with file descriptor 1 pointed at the null device; every
instance then gets ``output_flag = False``. HiGHS's licence and notices ship with the
``highspy`` package.
"""

from __future__ import annotations

import os
import sys
from typing import Any

__all__ = ["quiet_highs"]

_first = True


def quiet_highs() -> Any:
    """A ``highspy.Highs()`` with its output off (the banner of the first one swallowed)."""
    import highspy

    global _first
    if _first:
        _first = False
        try:
            sys.stdout.flush()
            saved = os.dup(1)
        except (OSError, ValueError, AttributeError):  # no real stdout (e.g. embedded)
            saved = None
        if saved is not None:
            devnull = os.open(os.devnull, os.O_WRONLY)
            try:
                os.dup2(devnull, 1)
                h = highspy.Highs()
            finally:
                os.dup2(saved, 1)
                os.close(saved)
                os.close(devnull)
        else:
            h = highspy.Highs()
    else:
        h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    return h
