"""One strict reader for every vine_plan file format.

Robot, finger, coupling, object, task, delivery and benchmark files (TOML) and plan and
state files (JSON) are all read through :func:`load_toml` / :func:`load_json` and walked
with :class:`Table`. The rules are the same everywhere:

- a file is UTF-8, at most ``MAX_FILE_BYTES`` long and at most ``MAX_DEPTH`` tables/arrays
  deep; a decode error, bad syntax or too deep a nesting is one :class:`InvalidInputError`;
- an unknown key is an error that lists the keys allowed there (:meth:`Table.finish`);
- types are strict: a number is an int or float (never a string or a boolean), finite and
  inside the range the caller states; an integer is an int; a count (list length, number
  of targets or seeds) has an upper bound;
- every error is one line naming the file, the field path, the value and what is allowed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vine_plan.errors import InvalidInputError, field_error

if TYPE_CHECKING:
    import numpy as np

MAX_FILE_BYTES = 64 * 2**20
"""Largest file read [bytes] (a long plan at 100 Hz is a few MB)."""
MAX_DEPTH = 24
"""Deepest nesting of tables and arrays in any file format (the deepest real one is 4)."""
MAX_LIST = 1_000_000
"""Default bound on the length of any list."""
LIMIT = 1e9
"""Magnitude bound on any number a caller leaves unbounded (in the field's own unit)."""
_MISSING: Any = object()
_TYPE_TEXT = {bool: "true or false", float: f"a finite number within ±{LIMIT:g}", str: "a non-empty string"}


# --------------------------------------------------------------------------------------
# Files.


def read_text(path: str | Path, what: str) -> str:
    """The UTF-8 text of a file; a missing, oversized or non-UTF-8 file is one line naming it."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as e:
        raise InvalidInputError(f"{p}: cannot read {what}: {e.strerror or e}") from e
    if len(data) > MAX_FILE_BYTES:
        raise InvalidInputError(f"{p}: {what} is larger than {MAX_FILE_BYTES // 2**20} MB")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InvalidInputError(
            f"{p}: {what} is not UTF-8 text (byte {e.start}: {data[e.start : e.start + 1]!r})"
        ) from e


def _depth_error(where: str) -> InvalidInputError:
    return InvalidInputError(f"{where}: nested more than {MAX_DEPTH} levels deep: not a vine_plan file")


def check_depth(obj: Any, where: str, limit: int = MAX_DEPTH) -> None:
    """Refuse a parsed document nested deeper than ``limit`` (walked without recursion)."""
    stack = [(obj, 0)]
    while stack:
        o, d = stack.pop()
        if isinstance(o, dict):
            children = o.values()
        elif isinstance(o, list):
            children = o
        else:
            continue
        if d >= limit:
            raise _depth_error(where)
        stack.extend((c, d + 1) for c in children if isinstance(c, (dict, list)))


def parse_toml(text: str, where: str) -> dict:
    """Parse TOML text, naming ``where`` in any error."""
    import tomllib

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InvalidInputError(f"{where}: not valid TOML: {e}") from e
    except (RecursionError, MemoryError) as e:
        raise _depth_error(where) from e
    except ValueError as e:  # e.g. an integer literal beyond Python's digit limit
        raise InvalidInputError(f"{where}: not valid TOML: {e}") from e
    check_depth(data, where)
    return data


def load_toml(path: str | Path, what: str) -> dict:
    """Read and parse a TOML file (see :func:`parse_toml`)."""
    return parse_toml(read_text(path, what), str(path))


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a finite number")


def parse_json(text: str, where: str) -> dict:
    """Parse a JSON document that must be an object; NaN and Infinity are refused."""
    try:
        data = json.loads(text, parse_constant=_no_constant)
    except json.JSONDecodeError as e:
        raise InvalidInputError(f"{where}: not valid JSON: {e.msg} at line {e.lineno} column {e.colno}") from e
    except ValueError as e:
        raise InvalidInputError(f"{where}: not valid JSON: {e}") from e
    except (RecursionError, MemoryError) as e:
        raise _depth_error(where) from e
    if not isinstance(data, dict):
        raise InvalidInputError(f"{where}: must hold a JSON object, not {type(data).__name__}")
    check_depth(data, where)
    return data


def load_json(path: str | Path, what: str) -> dict:
    """Read and parse a JSON file (see :func:`parse_json`)."""
    return parse_json(read_text(path, what), str(path))


# --------------------------------------------------------------------------------------
# Values.


def is_number(v: Any) -> bool:
    """True for an int or float that is not a boolean."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _range_text(lo, hi, lo_open, hi_open, unit) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return f"must be a finite number {' and '.join(parts)} [{unit}]"


def check_number(where: str, name: str, v: Any, unit: str, lo, hi, lo_open=False, hi_open=False) -> float:
    """``v`` as a float, if it is a finite number inside the range; else the one-line error.
    A ``None`` bound is ``∓LIMIT``: no number in any file is unbounded."""
    lo = -LIMIT if lo is None else lo
    hi = LIMIT if hi is None else hi
    if not is_number(v):
        raise field_error(where, name, _short(v), _range_text(lo, hi, lo_open, hi_open, unit))
    try:
        f = float(v)
    except OverflowError:  # an int beyond float range
        raise field_error(where, name, _short(v), _range_text(lo, hi, lo_open, hi_open, unit)) from None
    if (
        not math.isfinite(f)
        or (lo is not None and (f <= lo if lo_open else f < lo))
        or (hi is not None and (f >= hi if hi_open else f > hi))
    ):
        raise field_error(where, name, _short(v), _range_text(lo, hi, lo_open, hi_open, unit))
    return f


def check_integer(where: str, name: str, v: Any, lo: int, hi: int) -> int:
    """``v`` if it is an int (not a boolean, not a float) within [lo, hi]."""
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise field_error(where, name, _short(v), f"must be an integer from {lo} to {hi}")
    return v


class Table:
    """A strict view of one table of a parsed file.

    ``where`` names the file, ``path`` the table inside it (``tools[2]``). Every accessor marks
    its key as known; :meth:`finish` then refuses any key no accessor asked for. With
    ``sources`` (a dict), a value may be written ``{ value = …, source = "…" }`` and the source
    is recorded under the field's path (robot files).
    """

    def __init__(self, data: Any, where: str, path: str = "", sources: dict[str, str] | None = None) -> None:
        if not isinstance(data, dict):
            raise field_error(where, path or "<file>", _short(data), "must be a table")
        self.data = data
        self.where = where
        self.path = path
        self.sources = sources
        self.used: set[str] = set()

    # ------------------------------------------------------------------ basics
    def name(self, key: str) -> str:
        """The dotted path of a key, for messages (a key that is not printable is quoted)."""
        key = key if key.isprintable() else repr(key)
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, value: Any, allowed: str) -> InvalidInputError:
        """The one-line error for ``key``."""
        return field_error(self.where, self.name(key), _short(value), allowed)

    def has(self, key: str) -> bool:
        """Whether the key is present (marks it known)."""
        self.used.add(key)
        return key in self.data

    def keys(self) -> list[str]:
        """The keys present, in file order."""
        return list(self.data)

    def raw(self, key: str, default: Any = _MISSING, what: str = "") -> Any:
        """The value as parsed (a sourced value unwrapped); missing without default is an error."""
        self.used.add(key)
        if key not in self.data:
            if default is _MISSING:
                raise self.error(key, None, f"missing: this field is required{what}")
            return default
        v = self.data[key]
        if self.sources is not None and isinstance(v, dict) and "value" in v:
            extra = set(v) - {"value", "source"}
            if extra:
                raise self.error(key, v, 'must be a value or { value = …, source = "…" }')
            if "source" in v:
                if not isinstance(v["source"], str):
                    raise self.error(f"{key}.source", v["source"], "must be a string")
                self.sources[self.name(key)] = v["source"]
            v = v["value"]
        return v

    # ------------------------------------------------------------------ scalars
    def number(
        self,
        key: str,
        unit: str,
        *,
        lo: float | None,
        hi: float | None,
        lo_open: bool = False,
        hi_open: bool = False,
        default: Any = _MISSING,
    ) -> float:
        """A finite number within the stated range (a ``None`` bound is ``∓LIMIT``)."""
        v = self.raw(key, default, f" [{unit}]")
        if v is default and default is not _MISSING:
            return v
        return check_number(self.where, self.name(key), v, unit, lo, hi, lo_open, hi_open)

    def integer(self, key: str, *, lo: int, hi: int, default: Any = _MISSING) -> int:
        """An integer within [lo, hi]."""
        v = self.raw(key, default)
        if v is default and default is not _MISSING:
            return v
        return check_integer(self.where, self.name(key), v, lo, hi)

    def boolean(self, key: str, default: Any = _MISSING) -> bool:
        """``true`` or ``false``."""
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.error(key, v, "must be true or false")
        return v

    def string(
        self, key: str, *, default: Any = _MISSING, choices: tuple[str, ...] = (), empty: bool = False, max_len=4096
    ) -> str:
        """A string (non-empty unless ``empty``), one of ``choices`` when given."""
        v = self.raw(key, default)
        if v is default and default is not _MISSING and default is None:
            return v
        if not isinstance(v, str) or (not v and not empty) or len(v) > max_len:
            raise self.error(key, v, f"must be a {'' if empty else 'non-empty '}string of at most {max_len} characters")
        if choices and v not in choices:
            raise self.error(key, v, f"must be one of {', '.join(choices)}")
        return v

    # ------------------------------------------------------------------ lists
    def _list(self, key: str, default: Any, min_len: int, max_len: int, what: str) -> list | None:
        v = self.raw(key, default)
        if v is default and default is not _MISSING:
            return None
        if not isinstance(v, list) or not min_len <= len(v) <= max_len:
            n = f"{min_len}" if min_len == max_len else f"{min_len} to {max_len}"
            raise self.error(key, v, f"must be a list of {n} {what}")
        return v

    def vector(
        self,
        key: str,
        n: int,
        unit: str,
        *,
        lo: float | None,
        hi: float | None,
        lo_open: bool = False,
        default: Any = _MISSING,
    ) -> tuple[float, ...]:
        """Exactly ``n`` finite numbers, each within the range."""
        return self.numbers(key, unit, min_len=n, max_len=n, lo=lo, hi=hi, lo_open=lo_open, default=default)

    def numbers(
        self,
        key: str,
        unit: str,
        *,
        min_len: int,
        max_len: int,
        lo: float | None,
        hi: float | None,
        lo_open: bool = False,
        default: Any = _MISSING,
    ) -> tuple[float, ...]:
        """A list of finite numbers of bounded length, each within the range."""
        v = self._list(key, default, min_len, max_len, f"numbers [{unit}]")
        if v is None:
            return default
        name = self.name(key)
        return tuple(check_number(self.where, f"{name}[{i}]", x, unit, lo, hi, lo_open) for i, x in enumerate(v))

    def integers(
        self, key: str, *, min_len: int, max_len: int, lo: int, hi: int, default: Any = _MISSING
    ) -> tuple[int, ...]:
        """A list of integers of bounded length, each within [lo, hi]."""
        v = self._list(key, default, min_len, max_len, f"integers from {lo} to {hi}")
        if v is None:
            return default
        name = self.name(key)
        return tuple(check_integer(self.where, f"{name}[{i}]", x, lo, hi) for i, x in enumerate(v))

    def strings(
        self,
        key: str,
        *,
        min_len: int,
        max_len: int,
        choices: tuple[str, ...] = (),
        distinct: bool = True,
        default: Any = _MISSING,
    ) -> tuple[str, ...]:
        """A list of non-empty strings, distinct unless told, each one of ``choices`` when given."""
        allowed = f" from {', '.join(choices)}" if choices else ""
        what = f"{'distinct ' if distinct else ''}non-empty strings{allowed}"
        v = self._list(key, default, min_len, max_len, what)
        if v is None:
            return default
        if (
            not all(isinstance(s, str) and s and len(s) <= 4096 for s in v)
            or (choices and any(s not in choices for s in v))
            or (distinct and len(set(v)) < len(v))
        ):
            n = f"{min_len}" if min_len == max_len else f"{min_len} to {max_len}"
            raise self.error(key, v, f"must be a list of {n} {what}")
        return tuple(v)

    # ------------------------------------------------------------------ nesting
    def matrix(self, key: str, cols: int, unit: str, lo: float, hi: float, *, integer: bool = False,
               max_rows: int = 10_000_000) -> np.ndarray:  # fmt: skip
        """Rows of ``cols`` numbers (ints when ``integer``), each within [lo, hi], at most ``max_rows``."""
        import numpy as np

        rows = self.raw(key)
        if not isinstance(rows, list) or len(rows) > max_rows:
            raise self.error(key, rows, f"must be a list of at most {max_rows} rows of {cols} numbers [{unit}]")
        kinds = (int,) if integer else (int, float)
        for i, row in enumerate(rows):
            if (
                not isinstance(row, list)
                or len(row) != cols
                or not all(isinstance(x, kinds) and not isinstance(x, bool) for x in row)
            ):
                what = "integers" if integer else "numbers"
                raise self.error(f"{key}[{i}]", row, f"must be a row of {cols} {what} [{unit}]")
        try:
            a = np.array(rows, dtype=np.int64 if integer else float).reshape(len(rows), cols)
        except OverflowError:
            a = np.full((len(rows), cols), np.inf)
        bad = ~np.isfinite(a) | (a < lo) | (a > hi) if not integer else (a < lo) | (a > hi)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise self.error(f"{key}[{i}][{j}]", rows[i][j], f"must be a finite number from {lo:g} to {hi:g} [{unit}]")
        return a

    def frame(self, key: str) -> tuple[tuple[float, float, float], ...] | None:
        """A right-handed orthonormal frame as three rows (within 1e-3, then re-orthonormalized), or None."""
        rows = self.raw(key, default=None)
        if rows is None:
            return None
        ok = isinstance(rows, list) and len(rows) == 3 and all(isinstance(r, list) and len(r) == 3 for r in rows)
        cells = [x for row in rows for x in row] if ok else []
        ok = ok and all(is_number(x) for x in cells)
        if not ok:
            raise self.error(key, rows, "must be 3 rows of 3 numbers (the axes e1, e2, e3)")
        import numpy as np

        f = np.asarray(rows, float)
        if not np.allclose(f @ f.T, np.eye(3), atol=1e-3) or np.linalg.det(f) < 0:
            raise self.error(key, rows, "must be a right-handed orthonormal frame (rows: unit axes at right angles)")
        u, _s, vt = np.linalg.svd(f)
        return tuple(tuple(float(x) for x in row) for row in u @ vt)

    def sub(self, key: str, *, required: bool = True) -> Table:
        """The sub-table ``key`` (an empty table when absent and not required)."""
        v = self.raw(key, _MISSING if required else {}, " (a table)")
        if not isinstance(v, dict):
            raise self.error(key, v, "must be a table")
        return Table(v, self.where, self.name(key), self.sources)

    def tables(self, key: str, *, min_len: int, max_len: int, required: bool = True) -> list[Table]:
        """An array of tables (``[[key]]``) of bounded length."""
        v = self.raw(key, _MISSING if required else [], " (an array of tables)")
        if not isinstance(v, list) or not min_len <= len(v) <= max_len:
            raise self.error(key, v, f"must be an array of {min_len} to {max_len} tables [[{key}]]")
        out = []
        for i, t in enumerate(v):
            if not isinstance(t, dict):
                raise field_error(self.where, f"{self.name(key)}[{i}]", _short(t), "must be a table")
            out.append(Table(t, self.where, f"{self.name(key)}[{i}]", self.sources))
        return out

    def expected(self, key: str = "expected", spec: tuple[tuple[str, type], ...] = ()) -> dict | None:
        """A benchmark problem's ``expected`` table: every key must match one ``(regex, type)``
        of ``spec`` (``float`` accepts any number, never a boolean); None when absent."""
        import re

        if not self.has(key):
            return None
        t = self.sub(key)
        out: dict = {}
        for k, v in t.items():
            for pattern, typ in spec:
                if re.fullmatch(pattern, k):
                    ok = is_number(v) and -LIMIT <= v <= LIMIT if typ is float else isinstance(v, typ)
                    if typ is str:
                        ok = ok and 0 < len(v) <= 4096
                    if not ok:
                        raise t.error(k, v, f"must be {_TYPE_TEXT[typ]}")
                    out[k] = v
                    break
            else:
                allowed = ", ".join(p.replace("\\", "") for p, _ in spec)
                raise t.error(k, v, f"unknown expectation; allowed keys: {allowed}")
        return out

    def known_disagreement(self, expected: dict | None, key: str = "known_disagreement") -> dict | None:
        """A problem's stated disagreement between the paper's outcome and the model:
        ``{keys = [expected keys the model does not meet], reason = "why"}``; None when absent.
        Its keys must be expectations of the file, and the reason must be written out."""
        if not self.has(key):
            return None
        t = self.sub(key)
        keys = t.strings("keys", min_len=1, max_len=64)
        reason = t.string("reason", max_len=4096)
        t.finish()
        for k in keys:
            if k not in (expected or {}):
                raise t.error("keys", list(keys), f"{k!r} is not a key of this file's expected table")
        if len(reason.strip()) < 20:
            raise t.error("reason", reason, "must say why the model disagrees with the paper (20 characters or more)")
        return {"keys": tuple(keys), "reason": reason.strip()}

    def items(self) -> Iterator[tuple[str, Any]]:
        """Every (key, value), marking all known (for free-form tables checked by the caller)."""
        for k, v in self.data.items():
            self.used.add(k)
            yield k, v

    def finish(self) -> None:
        """Refuse any key no accessor asked for: a typo must not pass silently."""
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            known = ", ".join(sorted(self.used)) or "none"
            raise self.error(unknown[0], self.data[unknown[0]], f"unknown field; allowed here: {known}")


def _short(v: Any, limit: int = 120) -> Any:
    """A value as shown in a message: long lists and tables are cut."""
    try:
        text = repr(v)
    except ValueError:  # an integer too long to print
        return _Shown("<an integer too long to show>")
    if len(text) <= limit:
        return v
    return _Shown(text[: limit - 5] + " …" + text[-1:])


class _Shown(str):
    """A pre-rendered value: ``repr`` gives the text itself."""

    def __repr__(self) -> str:
        return str(self)
