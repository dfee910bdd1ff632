"""The plan file (JSON, schema ``vine_plan.plan/1``): what the executor runs.

A plan holds the robot description's hash, the start state, every segment (kind,
timing, start and end states, tool offsets, pressure targets, synchronization), the motor
setpoints sampled at 100 Hz (encoder counts, and travel in mm for inspection), the
pressure setpoints at 50 Hz, the predicted tip path, and a free-form ``summary`` (the
grasp summary and candidates' table for a grasp plan). Files are written atomically.
Loading validates the structure and, given a robot, refuses a plan made for another one.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vine_plan.errors import InvalidInputError, field_error
from vine_plan.io import atomic_write_text
from vine_plan.robot.spec import AXES, RobotSpec
from vine_plan.schema import Table, check_number, load_json

PLAN_SCHEMA = "vine_plan.plan/1"
MOTOR_RATE_HZ = 100
"""Motor control rate [Hz] (paper S5.5: 100 Hz): the one definition of the control period."""
PRESSURE_RATE_HZ = 50
"""Pressure update rate [Hz] (paper S5.5: 50 Hz)."""
MOTOR_DT = 1.0 / MOTOR_RATE_HZ
"""Motor control period [s]: the plan's sample step, the executor's tick, the drives' SYNC."""
PRESSURE_DT = 1.0 / PRESSURE_RATE_HZ
"""Pressure update period [s]."""


@dataclass
class Segment:
    """One segment of a plan (units at the edge: mm, kPa, s)."""

    kind: str
    """Segment kind: approach, transport, advance, inflate, carry, release, retract, stow, …"""
    t_start_s: float
    """Start time in the plan [s]."""
    duration_s: float
    """Duration [s]."""
    start: dict
    """Start state: ``tip_mm``, ``zeta_mm``, ``counts``."""
    end: dict
    """End state: ``tip_mm``, ``zeta_mm``, ``counts``."""
    tools_zeta_mm: dict
    """Offset of every tool from the distal point at the segment end [mm]."""
    pressure_target_kpa: dict
    """Pressure per channel at the segment end [kPa]."""
    synchronization: str = "none"
    """How the motion was timed: ``phase``, ``path`` or ``none``."""
    note: str = ""
    """Why this segment exists."""

    def to_dict(self) -> dict:
        """JSON form."""
        return dict(self.__dict__)


@dataclass
class Plan:
    """A complete, timed plan."""

    robot_name: str
    """Name of the robot description it was made for."""
    robot_hash: str
    """Hash of that description (:attr:`RobotSpec.hash`)."""
    kind: str
    """What the plan does: ``grasp``, ``task``, ``delivery``."""
    start: dict
    """Start state: ``tip_mm``, ``zeta_mm``, ``counts``, ``pressure_kpa``."""
    segments: list[Segment]
    """The segments in order."""
    motor_t_s: np.ndarray
    """Motor setpoint times, shape (n,) [s], 100 Hz."""
    motor_counts: np.ndarray
    """Absolute encoder targets, shape (n, 5) [counts]."""
    motor_travel_mm: np.ndarray
    """The same as travel from home, shape (n, 5) [mm]."""
    pressure_t_s: np.ndarray
    """Pressure setpoint times, shape (m,) [s], 50 Hz."""
    pressure_channels: tuple[str, ...]
    """Pressure channel names, in column order."""
    pressure_kpa: np.ndarray
    """Pressure setpoints, shape (m, channels) [kPa]."""
    tip_path_mm: np.ndarray
    """Predicted tip positions at the segment boundaries and along moves, shape (k, 4): t_s, x, y, z."""
    summary: dict = field(default_factory=dict)
    """Kind-specific summary (grasp: choice, margins, candidates)."""

    @property
    def duration_s(self) -> float:
        """Total duration [s]."""
        return float(self.motor_t_s[-1]) if len(self.motor_t_s) else 0.0

    def pressure_kpa_at(self, t_s: float) -> dict[str, float]:
        """Pressure setpoint per channel at time ``t_s`` [kPa] (linear between the 50 Hz samples)."""
        return {
            ch: float(np.interp(t_s, self.pressure_t_s, self.pressure_kpa[:, k]))
            for k, ch in enumerate(self.pressure_channels)
        }

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "schema": PLAN_SCHEMA,
            "kind": self.kind,
            "robot": {"name": self.robot_name, "hash": self.robot_hash},
            "duration_s": round(self.duration_s, 6),
            "start": self.start,
            "segments": [s.to_dict() for s in self.segments],
            "motor_setpoints": {
                "rate_hz": MOTOR_RATE_HZ,
                "axes": list(AXES),
                "t_s": np.round(self.motor_t_s, 6).tolist(),
                "counts": self.motor_counts.astype(int).tolist(),
                "travel_mm": np.round(self.motor_travel_mm, 6).tolist(),
            },
            "pressure_setpoints": {
                "rate_hz": PRESSURE_RATE_HZ,
                "channels": list(self.pressure_channels),
                "t_s": np.round(self.pressure_t_s, 6).tolist(),
                "kpa": np.round(self.pressure_kpa, 6).tolist(),
            },
            "tip_path_mm": np.round(self.tip_path_mm, 6).tolist(),
            "summary": self.summary,
        }

    def save(self, path: str | Path) -> Path:
        """Write the plan atomically."""
        return atomic_write_text(path, json.dumps(self.to_dict(), allow_nan=False, separators=(",", ":")))


PLAN_KINDS = ("grasp", "task", "delivery")
MM_TO_M = 1e-3
SYNCHRONIZATIONS = ("phase", "path", "none")
INT32 = 2**31 - 1
MAX_SAMPLES = 10_000_000
"""Most setpoints in one plan (about 28 h at 100 Hz)."""
MAX_SEGMENTS = 100_000
BIG_MM = 1e5
"""Bound on any position or travel in a plan [mm]."""
MAX_S = 1e6
"""Bound on any time in a plan [s]."""


def _matrix(t: Table, key: str, cols: int, unit: str, lo: float, hi: float, *, integer: bool = False) -> np.ndarray:
    """Rows of ``cols`` numbers (ints when ``integer``), each within [lo, hi]."""
    rows = t.raw(key)
    if not isinstance(rows, list) or len(rows) > MAX_SAMPLES:
        raise t.error(key, rows, f"must be a list of at most {MAX_SAMPLES} rows of {cols} numbers [{unit}]")
    kinds = (int,) if integer else (int, float)
    for i, row in enumerate(rows):
        if (
            not isinstance(row, list)
            or len(row) != cols
            or not all(isinstance(x, kinds) and not isinstance(x, bool) for x in row)
        ):
            what = "integers" if integer else "numbers"
            raise t.error(f"{key}[{i}]", row, f"must be a row of {cols} {what} [{unit}]")
    try:
        a = np.array(rows, dtype=np.int64 if integer else float).reshape(len(rows), cols)
    except OverflowError:
        a = np.full((len(rows), cols), np.inf)
    bad = ~np.isfinite(a) | (a < lo) | (a > hi) if not integer else (a < lo) | (a > hi)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise t.error(f"{key}[{i}][{j}]", rows[i][j], f"must be a finite number from {lo:g} to {hi:g} [{unit}]")
    return a


def _series(t: Table, key: str, unit: str, lo: float, hi: float) -> np.ndarray:
    """A list of 1 to MAX_SAMPLES finite numbers within [lo, hi]."""
    v = t.raw(key)
    if not isinstance(v, list) or not 1 <= len(v) <= MAX_SAMPLES:
        raise t.error(key, v, f"must be a list of 1 to {MAX_SAMPLES} numbers [{unit}]")
    for i, x in enumerate(v):
        if not isinstance(x, (int, float)) or isinstance(x, bool):
            raise t.error(f"{key}[{i}]", x, f"must be a finite number [{unit}]")
    a = np.array(v, dtype=float)
    bad = ~np.isfinite(a) | (a < lo) | (a > hi)
    if bad.any():
        i = int(np.argmax(bad))
        raise t.error(f"{key}[{i}]", v[i], f"must be a finite number from {lo:g} to {hi:g} [{unit}]")
    return a


def _state(t: Table, channels: tuple[str, ...] | None) -> dict:
    """A state table: tip_mm, zeta_mm, counts per axis (and pressure_kpa at the plan start)."""
    tip = t.vector("tip_mm", 3, "mm", lo=-BIG_MM, hi=BIG_MM)
    zeta = t.number("zeta_mm", "mm", lo=-BIG_MM, hi=BIG_MM)
    ct = t.sub("counts")
    counts = {a: ct.integer(a, lo=-INT32 - 1, hi=INT32) for a in AXES}
    ct.finish()
    out = {"tip_mm": list(tip), "zeta_mm": zeta, "counts": counts}
    if channels is not None:
        pt = t.sub("pressure_kpa")
        out["pressure_kpa"] = {k: check_number(t.where, pt.name(k), v, "kPa", 0, 1e3) for k, v in pt.items()}
    t.finish()
    return out


def _named_numbers(t: Table, key: str, unit: str, lo: float, hi: float) -> dict:
    st = t.sub(key)
    return {k: check_number(t.where, st.name(k), v, unit, lo, hi) for k, v in st.items()}


def _segment(t: Table) -> Segment:
    seg = Segment(
        kind=t.string("kind", max_len=100),
        t_start_s=t.number("t_start_s", "s", lo=0, hi=MAX_S),
        duration_s=t.number("duration_s", "s", lo=0, hi=MAX_S),
        start=_state(t.sub("start"), None),
        end=_state(t.sub("end"), None),
        tools_zeta_mm=_named_numbers(t, "tools_zeta_mm", "mm", -BIG_MM, BIG_MM),
        pressure_target_kpa=_named_numbers(t, "pressure_target_kpa", "kPa", 0, 1e3),
        synchronization=t.string("synchronization", choices=SYNCHRONIZATIONS),
        note=t.string("note", default="", empty=True),
    )
    t.finish()
    return seg


def plan_from_dict(d: dict, where: str = "<plan>") -> Plan:
    """Validate a plan's JSON form and build the Plan: every key known, every value typed and
    in range, the segment table contiguous, the samples at the stated rates and consistent
    with the start state and the duration."""
    r = Table(d, where)
    r.string("schema", choices=(PLAN_SCHEMA,))
    kind = r.string("kind", choices=PLAN_KINDS)
    rb = r.sub("robot")
    robot_name = rb.string("name", max_len=200)
    robot_hash = rb.string("hash", max_len=64)
    rb.finish()
    duration = r.number("duration_s", "s", lo=0, hi=MAX_S)

    ms = r.sub("motor_setpoints")
    ms.integer("rate_hz", lo=MOTOR_RATE_HZ, hi=MOTOR_RATE_HZ)
    axes = ms.strings("axes", min_len=5, max_len=5, choices=AXES)
    if list(axes) != list(AXES):
        raise ms.error("axes", list(axes), f"must be {list(AXES)}")
    t = _series(ms, "t_s", "s", 0, MAX_S)
    counts = _matrix(ms, "counts", 5, "counts", -INT32 - 1, INT32, integer=True)
    travel = _matrix(ms, "travel_mm", 5, "mm", -BIG_MM, BIG_MM)
    ms.finish()
    if not len(t) == len(counts) == len(travel):
        raise ms.error("counts", f"{len(counts)} rows", f"t_s, counts and travel_mm must have equal lengths ({len(t)})")
    dt = MOTOR_DT
    if abs(t[0]) > 1e-9 or (len(t) > 1 and not np.allclose(np.diff(t), dt, atol=1e-6)):
        raise ms.error("t_s", _first_off(t, dt), f"must start at 0 and step by {dt:g} s ({MOTOR_RATE_HZ} Hz)")
    if abs(t[-1] - duration) > 1e-6:
        raise r.error("duration_s", duration, f"must equal the last motor setpoint time ({t[-1]:g} s)")

    ps = r.sub("pressure_setpoints")
    ps.integer("rate_hz", lo=PRESSURE_RATE_HZ, hi=PRESSURE_RATE_HZ)
    channels = ps.strings("channels", min_len=1, max_len=16)
    pt = _series(ps, "t_s", "s", 0, MAX_S)
    pk = _matrix(ps, "kpa", len(channels), "kPa", 0, 1e3)
    ps.finish()
    pdt = PRESSURE_DT
    if len(pt) != len(pk):
        raise ps.error("kpa", f"{len(pk)} rows", f"must have as many rows as t_s ({len(pt)})")
    if abs(pt[0]) > 1e-9 or (len(pt) > 1 and not np.allclose(np.diff(pt), pdt, atol=1e-6)):
        raise ps.error("t_s", _first_off(pt, pdt), f"must start at 0 and step by {pdt:g} s ({PRESSURE_RATE_HZ} Hz)")
    if pt[-1] < duration - pdt - 1e-6:
        raise ps.error("t_s", float(pt[-1]), f"must cover the plan's duration ({duration:g} s)")

    start = _state(r.sub("start"), channels)
    if set(start["pressure_kpa"]) != set(channels):
        raise r.error("start.pressure_kpa", sorted(start["pressure_kpa"]), f"must give every channel: {list(channels)}")
    first_p = dict(zip(channels, pk[0].tolist(), strict=True))
    if any(abs(start["pressure_kpa"][ch] - first_p[ch]) > 1e-6 for ch in channels):
        raise r.error("start.pressure_kpa", start["pressure_kpa"], f"must equal the first pressure setpoint {first_p}")
    if [start["counts"][a] for a in AXES] != counts[0].tolist():
        raise r.error(
            "start.counts", start["counts"], "must equal the first motor setpoint (motor_setpoints.counts[0])"
        )

    segs = [_segment(s) for s in r.tables("segments", min_len=1, max_len=MAX_SEGMENTS)]
    clock = 0.0
    for i, s in enumerate(segs):
        if set(s.pressure_target_kpa) != set(channels):
            raise field_error(
                where,
                f"segments[{i}].pressure_target_kpa",
                sorted(s.pressure_target_kpa),
                f"must give exactly the plan's pressure channels: {list(channels)}",
            )
        if set(s.tools_zeta_mm) != set(segs[0].tools_zeta_mm):
            raise field_error(
                where,
                f"segments[{i}].tools_zeta_mm",
                sorted(s.tools_zeta_mm),
                f"must name the same tools as every segment: {sorted(segs[0].tools_zeta_mm)}",
            )
        if abs(s.t_start_s - clock) > 1e-6:
            raise field_error(
                where, f"segments[{i}].t_start_s", s.t_start_s, f"must follow the previous segment ({clock:g} s)"
            )
        clock = s.t_start_s + s.duration_s
    if abs(clock - duration) > 1e-6:
        raise field_error(
            where,
            f"segments[{len(segs) - 1}].duration_s",
            segs[-1].duration_s,
            f"the segments must end at duration_s ({duration:g} s)",
        )
    _check_chain(where, start, segs, counts, t)
    tip = _matrix(r, "tip_path_mm", 4, "s, mm", -BIG_MM, BIG_MM) if r.has("tip_path_mm") else np.zeros((0, 4))
    summary = r.sub("summary", required=False).data  # free-form: reported for people, never read back
    r.finish()
    return Plan(
        robot_name=robot_name,
        robot_hash=robot_hash,
        kind=kind,
        start=start,
        segments=segs,
        motor_t_s=t,
        motor_counts=counts.astype(np.int64),
        motor_travel_mm=travel,
        pressure_t_s=pt,
        pressure_channels=tuple(channels),
        pressure_kpa=pk,
        tip_path_mm=tip,
        summary=dict(summary),
    )


def _same_state(a: dict, b: dict) -> bool:
    return (
        a["counts"] == b["counts"]
        and abs(a["zeta_mm"] - b["zeta_mm"]) <= 1e-5
        and all(abs(x - y) <= 1e-5 for x, y in zip(a["tip_mm"], b["tip_mm"], strict=True))
    )


def _check_chain(where: str, start: dict, segs: list[Segment], counts: np.ndarray, t: np.ndarray) -> None:
    """The plan starts in its start state, each segment where the previous one ended, and the
    motor setpoints pass through every segment boundary."""
    if not _same_state(start, segs[0].start):
        raise field_error(where, "segments[0].start", segs[0].start, "must equal the plan's start state")
    dt = MOTOR_DT
    for i, s in enumerate(segs):
        if i and not _same_state(segs[i - 1].end, s.start):
            raise field_error(where, f"segments[{i}].start", s.start, f"must equal segments[{i - 1}].end")
        for key, t_s in (("start", s.t_start_s), ("end", s.t_start_s + s.duration_s)):
            k = min(round(t_s / dt), len(t) - 1)
            if [getattr(s, key)["counts"][a] for a in AXES] != counts[k].tolist():
                raise field_error(
                    where,
                    f"segments[{i}].{key}.counts",
                    getattr(s, key)["counts"],
                    f"must equal the motor setpoint at t = {t[k]:g} s ({counts[k].tolist()})",
                )


def _first_off(t: np.ndarray, dt: float) -> float:
    """The first time that breaks the grid, for the message."""
    if abs(t[0]) > 1e-9:
        return float(t[0])
    k = int(np.argmax(np.abs(np.diff(t) - dt) > 1e-6))
    return float(t[k + 1])


def load_plan(path: str | Path, robot: RobotSpec | None = None) -> Plan:
    """Load and validate a plan file; with ``robot``, refuse a plan made for another robot."""
    p = Path(path)
    plan = plan_from_dict(load_json(p, "plan file"), str(p))
    if robot is not None:
        check_plan_robot(plan, robot, str(p))
    return plan


def check_plan_robot(plan: Plan, robot: RobotSpec, where: str = "plan") -> None:
    """Refuse a plan whose robot hash is not this robot's."""
    if plan.robot_hash != robot.hash:
        raise InvalidInputError(
            f"{where}: robot.hash = {plan.robot_hash!r}: made for robot {plan.robot_name!r}"
            + (
                f" with another description (this one's hash is {robot.hash}: a file it refers to changed)"
                if plan.robot_name == robot.name
                else f", not for {robot.name!r} (hash {robot.hash})"
            )
            + "; plan again for this robot"
        )
    tools = {t.name for t in robot.tools}
    named = set(plan.segments[0].tools_zeta_mm) if plan.segments else set()
    if named != tools:
        raise InvalidInputError(
            f"{where}: segments[0].tools_zeta_mm names {sorted(named)}: must be the robot's tools {sorted(tools)}"
        )
    if set(plan.pressure_channels) != set(robot.pressure):
        raise InvalidInputError(
            f"{where}: pressure_setpoints.channels = {list(plan.pressure_channels)}: must be the robot's "
            f"channels {sorted(robot.pressure)}"
        )
