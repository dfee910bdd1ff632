"""File helpers: atomic writes, so a crash never leaves a half-written file (reading is
:mod:`vine_plan.schema`)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from vine_plan.errors import InvalidInputError


def check_folder(path: str | Path) -> Path:
    """``path`` if its folder exists (a file can be written there), else the one-line error."""
    p = Path(path)
    folder = p.parent if str(p.parent) else Path(".")
    if not folder.is_dir():
        raise InvalidInputError(f"{p}: cannot write: folder {folder} does not exist")
    return p


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically: a temporary file in the same folder, fsynced,
    then renamed over the target."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (as :func:`atomic_write_text`)."""
    p = check_folder(path)
    folder = p.parent if str(p.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=folder)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; the result should read like any new file
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p
