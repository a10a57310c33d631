"""Atomic file writes: a crash or an error never leaves a truncated file."""
from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from vrtorch.errors import ImageIOError

__all__ = ["atomic_path"]


@contextmanager
def atomic_path(path) -> Iterator[Path]:
    """Yield a hidden temporary path beside ``path`` (same file system, so the
    final ``os.replace`` is atomic); on success it replaces ``path``, on any
    error it is removed and ``path`` is left as it was. Creates parent folders."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ImageIOError(f"{path}: cannot create folder {path.parent}: {e.strerror}") from e
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException as e:
        tmp.unlink(missing_ok=True)
        if isinstance(e, OSError) and not isinstance(e, ImageIOError):
            raise ImageIOError(f"{path}: cannot write: {e.strerror or e}") from e
        raise
