"""Telemetry as JSON Lines: one record per tick, events and a run summary, flushed as written.

Every record is one complete line written with a single ``write`` call and flushed, so a
killed process leaves a log whose lines all parse. While a plan streams, the executor hands
the writing to a :class:`vine_plan.exec.writer.Writer` (``writer``), off the loop, in order.
"""

from __future__ import annotations

import json
from pathlib import Path

from vine_plan.errors import InvalidInputError


class Telemetry:
    """Appends records to a JSON Lines file (or keeps nothing when ``path`` is None)."""

    def __init__(self, path: str | Path | None) -> None:
        self.path = Path(path) if path else None
        self.writer = None
        """A :class:`vine_plan.exec.writer.Writer` that writes the lines (while streaming), or None."""
        self._f = None
        if self.path is not None:
            try:
                self._f = open(self.path, "w", encoding="utf-8")
            except OSError as e:
                raise InvalidInputError(f"{self.path}: cannot write the log: {e.strerror}") from e

    def write(self, record: dict) -> None:
        """Write one record and flush it (by the writer thread when one is attached)."""
        if self._f is None:
            return
        if self.writer is not None:
            self.writer.submit(self._write, record)
        else:
            self._write(record)

    def _write(self, record: dict) -> None:
        if self._f is not None:
            self._f.write(json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n")
            self._f.flush()

    def close(self) -> None:
        """Write what is queued, then close the file."""
        if self.writer is not None:
            self.writer.flush()
        if self._f is not None:
            self._f.close()
            self._f = None


def read_log(path: str | Path) -> list[dict]:
    """All records of a log. A torn last line (a killed writer) is skipped; any other line that
    is not a JSON object, or a file that is not UTF-8, is one :class:`InvalidInputError` line."""
    out = []
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except OSError as e:
        raise InvalidInputError(f"{path}: cannot read the log: {e.strerror}") from e
    except UnicodeDecodeError as e:
        raise InvalidInputError(f"{path}: the log is not UTF-8 text (byte {e.start})") from None
    for i, line in enumerate(lines):
        try:
            rec = json.loads(line)
        except (json.JSONDecodeError, RecursionError):
            if i != len(lines) - 1:
                raise InvalidInputError(f"{path}: line {i + 1} is not JSON") from None
            continue
        if not isinstance(rec, dict):
            raise InvalidInputError(f"{path}: line {i + 1} is not a JSON object")
        out.append(rec)
    return out


def ticks_of(records: list[dict], where: str = "run log") -> list[dict]:
    """The tick records of a log, checked for what a figure or a view reads: ``t`` finite and
    never decreasing, ``cmd`` and ``meas`` five finite counts, pressures finite; else one
    :class:`InvalidInputError` line naming the tick and the field."""
    import math

    ticks = [r for r in records if r.get("type") == "tick"]
    if not ticks:
        raise InvalidInputError(f"{where}: no tick records (a log written by `vine-plan run --log`)")
    last = -math.inf
    for k, r in enumerate(ticks):
        t = r.get("t")
        if not isinstance(t, (int, float)) or isinstance(t, bool) or not math.isfinite(t) or t < last:
            raise InvalidInputError(f"{where}: tick {k}: t = {t!r}: must be a finite time, never decreasing")
        last = t
        for key, what in (("cmd", "encoder counts"), ("meas", "encoder counts"), ("ferr_mm", "errors [mm]")):
            v = r.get(key)
            ok = isinstance(v, list) and len(v) == 5
            ok = ok and all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in v)
            if not ok:
                raise InvalidInputError(f"{where}: tick {k}: {key} = {v!r}: must be five finite {what}")
        for key in ("p_meas_kpa", "p_cmd_kpa"):
            for ch, p in (r.get(key) or {}).items():
                if not isinstance(p, (int, float)) or not math.isfinite(p):
                    raise InvalidInputError(f"{where}: tick {k}: {key}.{ch} = {p!r}: must be a finite pressure")
    return ticks


def phases_of(records: list[dict]) -> list[tuple[float, float, str]]:
    """(start, end, kind) of the segments a run finished, and of the one it stopped in (from its
    summary) [s]."""
    out, t0 = [], 0.0
    for r in records:
        if r.get("type") == "event" and r.get("event") == "segment_done":
            label = f"{r['step']} {r.get('step_kind', '')}" if r.get("step") else str(r.get("kind", ""))
            out.append((t0, float(r["t_s"]), label))
            t0 = float(r["t_s"])
        elif r.get("type") == "summary" and r.get("segment_kind") and float(r.get("t_s", t0)) > t0:
            out.append((t0, float(r["t_s"]), f"{r['segment_kind']} (stopped)"))
    return out


def events_of(records: list[dict]) -> list[tuple[float, str]]:
    """(time, what) of a run's events, segment ends and the tolerances record apart, and its end
    (``end: <status>``) when the log has a summary [s]."""
    out = [
        (float(r["t_s"]), r["event"] + (f" {r['fault']}" if r.get("fault") else ""))
        for r in records
        if r.get("type") == "event" and r.get("event") not in ("segment_done", "tolerances") and "t_s" in r
    ]
    out += [
        (float(r["t_s"]), f"end: {r.get('status', '')}") for r in records if r.get("type") == "summary" and "t_s" in r
    ]
    return out


def run_time_s(path: str | Path) -> float:
    """How far a run got: the time of the last tick its log holds [s], 0 when it has none yet.

    Read while the run writes: a last line being written is skipped, not refused (drills and
    tests follow a live run by this)."""
    t = 0.0
    p = Path(path)
    if not p.exists():
        return t
    for line in p.read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(r, dict) and r.get("type") == "tick":
            t = float(r["t"])
    return t
