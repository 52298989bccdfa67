"""Every output file is written atomically: into a temporary file beside it, then renamed over it, so a
failure (a full disk, a read-only folder) leaves the previous file intact and says which file and why."""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


class OutputError(OSError):
    """An output file that could not be written; the file of that name, if any, is as it was."""


@contextmanager
def atomic(path):
    """Yield a temporary path beside ``path`` to write to; on success it replaces ``path``, on any
    failure it is removed (an ``OSError`` becomes an :class:`OutputError` naming ``path``)."""
    path = Path(path)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
        os.close(fd)
        yield Path(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}; "
                          "the previous file, if any, is unchanged") from exc
    finally:
        if tmp and os.path.exists(tmp):
            os.unlink(tmp)


def write_text(path, text: str) -> Path:
    """``path.write_text(text)``, atomically."""
    with atomic(path) as tmp:
        tmp.write_text(text)
    return Path(path)
