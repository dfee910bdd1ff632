"""What is built once, kept on disk: solvers, coarse maps and finger curves (issue 15).

Entries live under the user's cache directory (``$VINE_PLAN_CACHE_DIR``, else
``$XDG_CACHE_HOME/vine_plan``, else ``~/.cache/vine_plan``), in one folder per package
version (with a digest of its source) and, for what depends on a robot, one per robot hash (which covers the contents of
every file the robot refers to)::

    <root>/<version>-<source digest>/<robot hash>/nlp-fingers_70-enclosure-<key>.bin
    <root>/<version>-<source digest>/shared/curve-<key>.bin

Every file carries a header with the SHA-256 of its payload. A file that is short, altered,
from another version of a library, or that cannot be read back is deleted and rebuilt,
silently (a debug log line says so); a cache that cannot be written is skipped. Writes go
to a temporary file in the same folder, then ``os.replace``, so concurrent processes never
read half a file, and at worst build the same entry twice. ``VINE_PLAN_CACHE=off``
disables the cache: every entry is built in memory, exactly as on a miss, so results are
the same with and without it.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import pickle
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

log = logging.getLogger(__name__)

T = TypeVar("T")
MAGIC = b"VPCACHE1"
SUFFIXES = (".bin", ".so")
"""What the cache writes: pickled entries, and compiled solver libraries."""


@functools.lru_cache(maxsize=1)
def version() -> str:
    """The folder the entries are kept under: the package version and a digest of the package's
    source, so that an edited model never reads what the old code built."""
    from vine_plan import __version__

    pkg = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for f in sorted(pkg.rglob("*.py")):
        h.update(str(f.relative_to(pkg)).encode())
        h.update(f.read_bytes())
    return f"{__version__}-{h.hexdigest()[:10]}"


def root() -> Path:
    """The cache's top folder (not created here)."""
    env = os.environ.get("VINE_PLAN_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "vine_plan"


def enabled() -> bool:
    """False when ``VINE_PLAN_CACHE`` is ``off``, ``0``, ``no`` or ``false``."""
    return os.environ.get("VINE_PLAN_CACHE", "on").strip().lower() not in ("off", "0", "no", "false")


def digest(*parts) -> str:
    """A short key of the ``repr`` of ``parts`` (floats print exactly, so equal inputs give equal keys)."""
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:20]


def entry_path(kind: str, key: str, scope: str = "shared", suffix: str = ".bin") -> Path:
    """Where an entry of ``kind`` lives: ``scope`` is a robot hash, or ``shared``."""
    return root() / version() / scope / f"{kind}-{key}{suffix}"


MAX_ENTRY_BYTES = 256 * 2**20
"""Largest entry read back (a serialized solver is about 10 MB); anything larger is not ours."""


def _read(path: Path) -> bytes | None:
    try:
        if path.stat().st_size > MAX_ENTRY_BYTES:
            log.debug("cache: %s is larger than any entry; rebuilding it", path)
            _remove(path)
            return None
        blob = path.read_bytes()
    except OSError:
        return None
    payload = _unwrap(blob)
    if payload is None:
        log.debug("cache: %s is corrupt; rebuilding it", path)
        _remove(path)
    return payload


def _unwrap(blob: bytes) -> bytes | None:
    """The payload of a whole entry (magic, then the SHA-256 of the payload), else None."""
    head = len(MAGIC) + 32
    if (
        len(blob) < head
        or blob[: len(MAGIC)] != MAGIC
        or hashlib.sha256(blob[head:]).digest() != blob[len(MAGIC) : head]
    ):
        return None
    return blob[head:]


def _remove(path: Path) -> None:
    try:
        path.unlink()
    except OSError:
        pass


def write_atomic(path: Path, data: bytes) -> bool:
    """Write ``data`` to ``path`` with the package's one atomic writer
    (:func:`vine_plan.io.atomic_write_bytes`); False when it cannot (the cache is optional)."""
    from vine_plan.errors import InvalidInputError
    from vine_plan.io import atomic_write_bytes

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, data)
    except (OSError, InvalidInputError) as e:
        log.debug("cache: cannot write %s (%s); continuing without it", path, e)
        return False
    return True


_MISSING = object()


def get(kind: str, key: str, scope: str = "shared", default=None):
    """The entry ``kind``/``key`` if it is on disk and whole, else ``default`` (a damaged one is removed)."""
    if not enabled():
        return default
    path = entry_path(kind, key, scope)
    payload = _read(path)
    if payload is None:
        return default
    try:
        ident, value = pickle.loads(payload)
        if ident != _ident(kind, key, scope):
            raise ValueError(f"it holds {ident!r}")
    except Exception as e:  # noqa: BLE001 - any unreadable or misplaced entry is rebuilt
        log.debug("cache: %s cannot be read back (%s); rebuilding it", path, e)
        _remove(path)
        return default
    return value


def _ident(kind: str, key: str, scope: str) -> str:
    """What an entry says it is: a whole entry copied under another name is refused."""
    return f"{version()}/{scope}/{kind}-{key}"


def put(kind: str, key: str, value, scope: str = "shared") -> bool:
    """Keep ``value`` (picklable) as the entry ``kind``/``key``; False when the cache is off or unwritable."""
    if not enabled():
        return False
    data = pickle.dumps((_ident(kind, key, scope), value), protocol=pickle.HIGHEST_PROTOCOL)
    return write_atomic(entry_path(kind, key, scope), MAGIC + hashlib.sha256(data).digest() + data)


def remove(kind: str, key: str, scope: str = "shared", suffix: str = ".bin") -> None:
    """Drop one entry (missing is fine)."""
    _remove(entry_path(kind, key, scope, suffix))


def cached(kind: str, key: str, build: Callable[[], T], scope: str = "shared") -> T:
    """The entry ``kind``/``key`` from disk, or ``build()`` kept there for next time.

    ``build`` must return a picklable value that depends only on what ``key`` names."""
    value = get(kind, key, scope, _MISSING)
    if value is _MISSING:
        value = build()
        put(kind, key, value, scope)
    return value


def info() -> dict:
    """The cache's ``path`` and its entries (kind, scope, version, size, age), stale ones marked."""
    top = root()
    current = version()
    entries = []
    if top.is_dir():
        for f in sorted(top.rglob("*")):
            if not f.is_file() or f.suffix not in SUFFIXES or f.name.startswith("."):
                continue
            rel = f.relative_to(top).parts
            ver = rel[0] if len(rel) == 3 else "?"
            st = f.stat()
            kind = f.name.split("-", 1)[0]
            entries.append(
                {
                    "file": str(f.relative_to(top)),
                    "kind": kind,
                    "scope": rel[1] if len(rel) == 3 else "?",
                    "version": ver,
                    "stale": ver != current,
                    "valid": ver == current and _valid(f, kind, rel[1] if len(rel) == 3 else ""),
                    "bytes": st.st_size,
                    "age_s": round(max(time.time() - st.st_mtime, 0.0), 1),
                }
            )
    return {
        "path": str(top),
        "enabled": enabled(),
        "writable": writable(),
        "version": current,
        "entries": entries,
        "total_bytes": sum(e["bytes"] for e in entries),
    }


def _valid(path: Path, kind: str, scope: str) -> bool:
    """Whether an entry of this version would be used as it is (read only; nothing is removed)."""
    key = path.name[len(kind) + 1 : -len(path.suffix)]
    if path.suffix == ".so":  # a compiled library: the SHA-256 its record holds
        rec = entry_path("lib", key, scope)
        try:
            ident, value = pickle.loads(_unwrap(rec.read_bytes()))
            return (
                ident == _ident("lib", key, scope) and value["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
            )
        except Exception:  # noqa: BLE001 - anything unreadable is not valid
            return False
    try:
        if path.stat().st_size > MAX_ENTRY_BYTES:
            return False
        payload = _unwrap(path.read_bytes())
        return payload is not None and pickle.loads(payload)[0] == _ident(kind, key, scope)
    except Exception:  # noqa: BLE001
        return False


def writable() -> bool:
    """Whether entries could be written now: the cache enabled, and the nearest existing folder
    on its path a folder this process may write to (nothing is created)."""
    if not enabled():
        return False
    p = root() / version()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p.is_dir() and os.access(p, os.W_OK | os.X_OK)


def clear() -> dict:
    """Remove every entry (of every version); what was removed."""
    before = info()
    top = root()
    for sub in top.iterdir() if top.is_dir() else ():
        if sub.is_dir():
            shutil.rmtree(sub, ignore_errors=True)
        elif sub.suffix in SUFFIXES or sub.name.endswith(".tmp"):
            _remove(sub)
    return {"path": before["path"], "removed": len(before["entries"]), "bytes": before["total_bytes"]}
