"""Resuming a plan: re-timing the rest from measured positions, and the state file's part in it.

After a stop, :func:`retime_rest` builds the rest of a plan as a ruckig move from where the
robot stands to the end of the interrupted segment, then the remaining setpoints unchanged.
:func:`resume_from_state` does the same from a state file (a later process, ``run --resume``),
and :func:`state_mismatch` is the check that the drives stand where the state file says.
Progress is counted against the original plan (:func:`plan_id`, and the index of the
original segment the rest starts with), so a plan stopped and resumed any number of times
finishes once.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from vine_plan.errors import InvalidInputError
from vine_plan.exec.state import STATE_PERIOD_S, load_state, state_counts
from vine_plan.models.kinematics import TipState, counts_to_travel, forward_kinematics, travel_to_counts
from vine_plan.plan import Plan
from vine_plan.planning.timing import MOTOR_DT, time_motion
from vine_plan.robot.spec import AXES, RobotSpec
from vine_plan.units import MM


def plan_id(plan: Plan) -> str:
    """The id of a plan as streamed: a hash of its motor counts and its robot's hash (16 hex digits)."""
    h = hashlib.sha256(plan.robot_hash.encode())
    h.update(np.ascontiguousarray(plan.motor_counts, dtype="<i8").tobytes())
    return h.hexdigest()[:16]


def interrupted_segment(plan: Plan, tick: int) -> int:
    """The segment setpoint ``tick`` belongs to (a segment's last setpoint starts the next)."""
    seg_end = [round((s.t_start_s + s.duration_s) / MOTOR_DT) for s in plan.segments]
    return next((i for i, e in enumerate(seg_end) if tick < e), len(seg_end) - 1)


@dataclass(frozen=True)
class ResumePoint:
    """Where a later process resumes a plan from its state file."""

    plan: Plan
    """The rest of the plan, re-timed from the saved positions."""
    counts: np.ndarray
    """The saved positions [counts]."""
    start: TipState
    """The saved tip and membrane offset (those at the saved positions)."""
    plan_id: str
    """The original plan's id."""
    segment_offset: int
    """The original plan's index of the rest's first segment."""
    twin: dict | None = None
    """A simulated robot's truth when the state was saved (its twin section), or None."""


def state_mismatch(robot: RobotSpec, state_path: str | Path | None, measured, tolerance_mm: float, backend=None) -> str:
    """Why the drives' positions contradict the state file (empty when they agree or there is
    no state file): an axis further than ``tolerance_mm`` from the saved position. Drives that kept
    their home reference (``backend.kept_home``) are the newer record: :func:`resume_from_drives`
    checked them against the plan instead."""
    if not state_path or getattr(backend, "kept_home", False):
        return ""
    st = load_state(state_path, robot)
    if st is None:
        return ""
    saved = state_counts(st)
    tol = tolerance_mm * MM * robot.counts_per_m
    diff = np.abs(saved - np.asarray(measured))
    if np.any(diff > tol):
        k = int(np.argmax(diff / tol))
        return (
            f"state file {state_path} says axis {AXES[k]} is at {int(saved[k])} counts but the "
            f"drive reports {int(measured[k])}: re-home or delete the state file after checking the robot"
        )
    return ""


def _resumable(robot: RobotSpec, plan: Plan, state_path: str | Path | None) -> tuple[dict, str]:
    """The state file a resume of ``plan`` continues from, and the plan's id; refused without a state
    file, for a state of another plan, or when the plan already finished."""
    if not state_path:
        raise InvalidInputError("--resume needs --state FILE (where the last run stopped)")
    st = load_state(state_path, robot)
    if st is None:
        raise InvalidInputError(f"--state {state_path}: no state file to resume from")
    pid = plan_id(plan)
    if st["plan_id"] != pid:
        raise InvalidInputError(
            f"{state_path}: plan_id = {st['plan_id']!r}: the state is of another plan (this one is {pid})"
        )
    done = st["completed_segments"]
    if done >= len(plan.segments) or st["status"] == "succeeded":
        raise InvalidInputError(f"{state_path}: the plan already finished ({done} segments done)")
    return st, pid


def resume_from_state(robot: RobotSpec, plan: Plan, state_path: str | Path | None) -> ResumePoint:
    """The rest of ``plan`` after the segments of it the state file says are done, re-timed from
    the saved positions; refused without a state file, for a state of another plan, or when the
    plan already finished."""
    st, pid = _resumable(robot, plan, state_path)
    counts, done = state_counts(st), st["completed_segments"]
    first = round(plan.segments[done].t_start_s / MOTOR_DT)
    start = TipState(np.array(st["tip_mm"]) * MM, st["zeta_mm"] * MM)
    rest = retime_rest(robot, plan, first, counts)
    return ResumePoint(rest, counts, start, pid, interrupted_segment(plan, first), st.get("twin"))


RUN_ON_S = 2.5
"""How long drives may have gone on after their host died, besides the state's period and the heartbeat
timeout [s]: the motion already in an IPM buffer (2 s at most, ``--buffer-depth-ms``) and the quick stop."""
RESUME_TOLERANCE_MM = 4.0
"""How far off the plan's path drives that lost their host may stand [mm]: their following-error window
0x6065 (3 mm), plus a quick stop's overshoot."""


def resume_from_drives(robot: RobotSpec, plan: Plan, state_path: str | Path, measured) -> ResumePoint:
    """The rest of ``plan`` from the drives' own counts, when they kept their home reference (powered
    since the state was saved: after a host crash they are newer than the file, which is up to
    :data:`STATE_PERIOD_S` old and was written while the robot moved).

    The counts must be explained by the plan: on each axis within the path the plan takes from where
    the saved counts fall in the running segment to :data:`RUN_ON_S` plus the state period and the
    heartbeat timeout later, ± :data:`RESUME_TOLERANCE_MM`; else a one-line refusal (the axis moved
    while the host was away). The rest is re-timed from the nearest point of that path, and the tip
    and membrane offset are the forward kinematics of the counts."""
    st, pid = _resumable(robot, plan, state_path)  # read once; no re-timing from the file's older counts
    saved, m = state_counts(st), np.asarray(measured, dtype=np.int64)
    tol = RESUME_TOLERANCE_MM * MM * robot.counts_per_m
    seg = plan.segments[st["completed_segments"]]
    a, b = round(seg.t_start_s / MOTOR_DT), round((seg.t_start_s + seg.duration_s) / MOTOR_DT)
    counts = plan.motor_counts
    k_saved = a + int(np.argmin(np.max(np.abs(counts[a : b + 1] - saved) / tol, axis=1)))
    window_s = STATE_PERIOD_S + 3 * robot.canopen.heartbeat_ms / 1e3 + RUN_ON_S
    path = counts[k_saved : min(len(counts), k_saved + math.ceil(window_s / MOTOR_DT) + 1)]
    lo, hi = np.minimum(path.min(axis=0), saved) - tol, np.maximum(path.max(axis=0), saved) + tol
    out = (m < lo) | (m > hi)
    if out.any():
        k = int(np.argmax(out))
        raise InvalidInputError(
            f"--resume: drive {AXES[k]} reports {int(m[k])} counts, outside what the plan explains since the state "
            f"file's {int(saved[k])} ({int(np.ceil(lo[k]))} to {int(hi[k])}: the plan's path for {window_s:.2f} s, "
            f"± {RESUME_TOLERANCE_MM:g} mm): the axis moved while the host was away; check the robot, then home it "
            "at the plan's start with --confirm-home and no state file"
        )
    tick = k_saved + int(np.argmin(np.max(np.abs(path - m) / tol, axis=1)))
    seg_k = interrupted_segment(plan, tick)
    guess = plan.segments[seg_k].end.state
    start = forward_kinematics(robot, TipState.home(robot), counts_to_travel(robot, m), guess=guess).state
    return ResumePoint(retime_rest(robot, plan, tick, m), m, start, pid, seg_k, None)


def retime_rest(robot: RobotSpec, plan: Plan, tick: int, measured_counts) -> Plan:
    """The rest of a plan from measured positions: a ruckig move from where the robot stands
    to the end of the interrupted segment, then the remaining setpoints unchanged."""
    seg = interrupted_segment(plan, tick)
    s_end = plan.segments[seg]
    end_k = round((s_end.t_start_s + s_end.duration_s) / MOTOR_DT)
    m = np.asarray(measured_counts, dtype=np.int64)
    target = plan.motor_counts[end_k]
    here = counts_to_travel(robot, m)
    motion = time_motion(robot, plan.motor_travel_m[end_k] - here)  # to the planned travel, unrounded
    bridge_travel = here + motion.position_m
    # pressures: the segment's own ramp from the interrupted tick on (an inflation or a release goes on
    # where it stopped, for as long as it had left), then its targets held; the motion waits for it
    last_p = len(plan.pressure_pa) - 1
    pk_now, pk_end = min(max(tick, 0) // 2, last_p), min(end_k // 2, last_p)
    ramp = plan.pressure_pa[pk_now : pk_end + 1]
    if np.ptp(ramp, axis=0).max(initial=0.0) > 0.0:
        hold = max(0, 2 * len(ramp) - 1 - len(bridge_travel))
        bridge_travel = np.vstack([bridge_travel, np.tile(bridge_travel[-1], (hold, 1))])
    else:
        ramp = ramp[-1:]
    bridge = travel_to_counts(robot, bridge_travel)
    bridge[-1] = target
    motor = np.vstack([bridge, plan.motor_counts[end_k + 1 :]])
    travel = np.vstack([bridge_travel, plan.motor_travel_m[end_k + 1 :]])
    t = np.round(np.arange(len(motor)) * MOTOR_DT, 6)
    n_bridge_p = math.ceil(len(bridge) / 2)
    ramp = np.vstack([ramp, np.tile(ramp[-1], (max(0, n_bridge_p - len(ramp)), 1))])[:n_bridge_p]
    pk = np.vstack([ramp, plan.pressure_pa[pk_end + 1 :]])
    pt = np.round(np.arange(len(pk)) * 2 * MOTOR_DT, 6)
    start_pressure = {**plan.start_pressure_pa, **dict(zip(plan.pressure_channels, map(float, ramp[0]), strict=True))}
    shift = (end_k - (len(bridge) - 1)) * MOTOR_DT
    segs = []
    first = replace(
        plan.segments[seg],
        t_start_s=0.0,
        duration_s=round((len(bridge) - 1) * MOTOR_DT, 6),
        note="resumed: re-timed from the measured positions",
    )
    segs.append(first)
    for s in plan.segments[seg + 1 :]:
        segs.append(replace(s, t_start_s=round(s.t_start_s - shift, 6)))
    return replace(
        plan,
        start=replace(plan.start, counts=tuple(int(v) for v in m)),
        start_pressure_pa=start_pressure,  # what the regulators were holding (a stop holds the pressures)
        segments=segs,
        motor_t_s=t,
        motor_counts=motor,
        motor_travel_m=travel,
        pressure_t_s=pt,
        pressure_pa=pk,
        summary=dict(plan.summary),
    )
