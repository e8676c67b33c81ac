"""Files a run writes, each complete or absent: written beside its place, then renamed."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

__all__ = ["write_atomic"]


def write_atomic(path, write: Callable[[Path], object]) -> Path:
    """``write(tmp)`` to ``<path>.tmp`` (its folder made if missing), then renamed to ``path``
    (:func:`os.replace`, atomic on one file system): a reader or an interrupted run finds
    ``path`` complete or absent, never truncated, and no ``.tmp`` left behind. Returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
