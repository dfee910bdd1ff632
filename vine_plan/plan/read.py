"""Reading a plan file strictly: every key known, every value typed and in range, the samples at
their rates and consistent with the segments (a schema 1 file is upgraded by :mod:`vine_plan.plan.v1`
first), and the check that a plan was made for this robot."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from vine_plan.errors import InvalidInputError, field_error
from vine_plan.models.kinematics import TipState
from vine_plan.plan import v1
from vine_plan.plan.model import (
    MOTOR_DT,
    MOTOR_RATE_HZ,
    PLAN_SCHEMA,
    PRESSURE_DT,
    PRESSURE_RATE_HZ,
    SEGMENT_KINDS,
    Plan,
    PlanState,
    Segment,
    StepRef,
    state_dict,
)
from vine_plan.plan.scene import Scene, check_scene, scene_from_table
from vine_plan.robot.spec import AXES, RobotSpec
from vine_plan.schema import Table, check_number, load_json
from vine_plan.units import KPA, MM

PLAN_KINDS = ("grasp", "task", "delivery")
STEP_KIND = re.compile(r"^[a-z][a-z0-9_]*$")
SYNCHRONIZATIONS = ("phase", "path", "none")
INT32 = 2**31 - 1
MAX_SAMPLES = 10_000_000
"""Most setpoints in one plan (about 28 h at 100 Hz)."""
MAX_SEGMENTS = 100_000
BIG_MM = 1e5
"""Bound on any position or travel in a plan [mm]."""
MAX_S = 1e6
"""Bound on any time in a plan [s]."""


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


def _state(t: Table) -> PlanState:
    """A state table: tip_mm, zeta_mm, counts per axis."""
    tip = t.vector("tip_mm", 3, "mm", lo=-BIG_MM, hi=BIG_MM)
    zeta = t.number("zeta_mm", "mm", lo=-BIG_MM, hi=BIG_MM)
    ct = t.sub("counts")
    counts = tuple(ct.integer(a, lo=-INT32 - 1, hi=INT32) for a in AXES)
    ct.finish()
    t.finish()
    return PlanState(TipState(np.asarray(tip, float) * MM, zeta * MM), counts)


def _named_numbers(t: Table, key: str, unit: str, lo: float, hi: float) -> dict:
    st = t.sub(key)
    return {k: check_number(t.where, st.name(k), v, unit, lo, hi) for k, v in st.items()}


def _segment(t: Table) -> Segment:
    kind = t.string("kind", choices=SEGMENT_KINDS)
    t_start = t.number("t_start_s", "s", lo=0, hi=MAX_S)
    duration = t.number("duration_s", "s", lo=0, hi=MAX_S)
    start = _state(t.sub("start"))
    end = _state(t.sub("end"))
    step = None
    if t.has("step"):
        st = t.sub("step")
        kind_s = st.string("kind", max_len=100)
        if not STEP_KIND.match(kind_s):
            raise st.error("kind", kind_s, "must be a task step's kind (lower-case letters and _)")
        step = StepRef(st.integer("index", lo=1, hi=MAX_SEGMENTS), kind_s)
        st.finish()
    seg = Segment(
        kind=kind,
        t_start_s=t_start,
        duration_s=duration,
        start=start,
        end=end,
        tools_zeta_m={k: v * MM for k, v in _named_numbers(t, "tools_zeta_mm", "mm", -BIG_MM, BIG_MM).items()},
        pressure_target_pa={k: v * KPA for k, v in _named_numbers(t, "pressure_target_kpa", "kPa", 0, 1e3).items()},
        synchronization=t.string("synchronization", choices=SYNCHRONIZATIONS),
        note=t.string("note", default="", empty=True),
        step=step,
    )
    t.finish()
    return seg


def plan_from_dict(d: dict, where: str = "<plan>") -> Plan:
    """Validate a plan's JSON form and build the Plan: every key known, every value typed and
    in range, the segment table contiguous, the samples at the stated rates and consistent
    with the start state and the duration. A schema 1 file is upgraded first."""
    if isinstance(d, dict) and d.get("schema") == v1.SCHEMA:
        d = v1.upgrade(d, where)
    r = Table(d, where)
    r.string("schema", choices=(PLAN_SCHEMA, v1.SCHEMA))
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
    counts = ms.matrix("counts", 5, "counts", -INT32 - 1, INT32, integer=True)
    travel = ms.matrix("travel_mm", 5, "mm", -BIG_MM, BIG_MM)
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
    pk = ps.matrix("kpa", len(channels), "kPa", 0, 1e3)
    ps.finish()
    pdt = PRESSURE_DT
    if len(pt) != len(pk):
        raise ps.error("kpa", f"{len(pk)} rows", f"must have as many rows as t_s ({len(pt)})")
    if abs(pt[0]) > 1e-9 or (len(pt) > 1 and not np.allclose(np.diff(pt), pdt, atol=1e-6)):
        raise ps.error("t_s", _first_off(pt, pdt), f"must start at 0 and step by {pdt:g} s ({PRESSURE_RATE_HZ} Hz)")
    if pt[-1] < duration - pdt - 1e-6:
        raise ps.error("t_s", float(pt[-1]), f"must cover the plan's duration ({duration:g} s)")

    st = r.sub("start")
    pst = st.sub("pressure_kpa")
    start_kpa = {k: check_number(st.where, pst.name(k), v, "kPa", 0, 1e3) for k, v in pst.items()}
    start = _state(st)
    if set(start_kpa) != set(channels):
        raise r.error("start.pressure_kpa", sorted(start_kpa), f"must give every channel: {list(channels)}")
    first_p = dict(zip(channels, pk[0].tolist(), strict=True))
    if any(abs(start_kpa[ch] - first_p[ch]) > 1e-6 for ch in channels):
        raise r.error("start.pressure_kpa", start_kpa, f"must equal the first pressure setpoint {first_p}")
    if list(start.counts) != counts[0].tolist():
        raise r.error(
            "start.counts",
            dict(zip(AXES, start.counts, strict=True)),
            "must equal the first motor setpoint (motor_setpoints.counts[0])",
        )

    segs = [_segment(s) for s in r.tables("segments", min_len=1, max_len=MAX_SEGMENTS)]
    clock = 0.0
    for i, s in enumerate(segs):
        if set(s.pressure_target_pa) != set(channels):
            raise field_error(
                where,
                f"segments[{i}].pressure_target_kpa",
                sorted(s.pressure_target_pa),
                f"must give exactly the plan's pressure channels: {list(channels)}",
            )
        if set(s.tools_zeta_m) != set(segs[0].tools_zeta_m):
            raise field_error(
                where,
                f"segments[{i}].tools_zeta_mm",
                sorted(s.tools_zeta_m),
                f"must name the same tools as every segment: {sorted(segs[0].tools_zeta_m)}",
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
    steps = _check_steps(where, segs)
    tip = r.matrix("tip_path_mm", 4, "s, mm", -BIG_MM, BIG_MM) if r.has("tip_path_mm") else np.zeros((0, 4))
    scene = Scene()
    if r.has("scene"):
        st = r.sub("scene")
        scene = scene_from_table(st)
        check_scene(st, scene, steps)
    summary = r.sub("summary", required=False).data  # for people: reported, never read back
    r.finish()
    return Plan(
        robot_name=robot_name,
        robot_hash=robot_hash,
        kind=kind,
        start=start,
        start_pressure_pa={k: v * KPA for k, v in start_kpa.items()},
        segments=segs,
        motor_t_s=t,
        motor_counts=counts.astype(np.int64),
        motor_travel_m=travel * MM,
        pressure_t_s=pt,
        pressure_channels=tuple(channels),
        pressure_pa=pk * KPA,
        tip_path_t_s=tip[:, 0].copy(),
        tip_path_m=tip[:, 1:] * MM,
        scene=scene,
        summary=dict(summary),
    )


def _check_steps(where: str, segs: list[Segment]) -> dict[int, str]:
    """Task steps come in order (a segment's step is not before the previous one's), each with one
    kind; returns index → kind."""
    steps: dict[int, str] = {}
    last = 0
    for i, s in enumerate(segs):
        if s.step is None:
            continue
        if s.step.index < last or steps.get(s.step.index, s.step.kind) != s.step.kind:
            raise field_error(
                where,
                f"segments[{i}].step",
                {"index": s.step.index, "kind": s.step.kind},
                f"must follow step {last} ({steps.get(last, '?')}): steps in order, one kind each",
            )
        steps[s.step.index], last = s.step.kind, s.step.index
    return steps


def _same_state(a: PlanState, b: PlanState) -> bool:
    return (
        tuple(a.counts) == tuple(b.counts)
        and abs(a.state.zeta_m - b.state.zeta_m) <= 1e-8
        and bool(np.all(np.abs(np.asarray(a.state.tip_m) - np.asarray(b.state.tip_m)) <= 1e-8))
    )


def _check_chain(where: str, start: PlanState, segs: list[Segment], counts: np.ndarray, t: np.ndarray) -> None:
    """The plan starts in its start state, each segment where the previous one ended, and the
    motor setpoints pass through every segment boundary."""
    if not _same_state(start, segs[0].start):
        raise field_error(where, "segments[0].start", state_dict(segs[0].start), "must equal the plan's start state")
    dt = MOTOR_DT
    for i, s in enumerate(segs):
        if i and not _same_state(segs[i - 1].end, s.start):
            raise field_error(where, f"segments[{i}].start", state_dict(s.start), f"must equal segments[{i - 1}].end")
        for key, t_s in (("start", s.t_start_s), ("end", s.t_start_s + s.duration_s)):
            k = min(round(t_s / dt), len(t) - 1)
            if list(getattr(s, key).counts) != counts[k].tolist():
                raise field_error(
                    where,
                    f"segments[{i}].{key}.counts",
                    state_dict(getattr(s, key))["counts"],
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
    named = set(plan.segments[0].tools_zeta_m) if plan.segments else set()
    if named != tools:
        raise InvalidInputError(
            f"{where}: segments[0].tools_zeta_mm names {sorted(named)}: must be the robot's tools {sorted(tools)}"
        )
    if set(plan.pressure_channels) != set(robot.pressure):
        raise InvalidInputError(
            f"{where}: pressure_setpoints.channels = {list(plan.pressure_channels)}: must be the robot's "
            f"channels {sorted(robot.pressure)}"
        )
