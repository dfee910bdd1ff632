"""What `vine-plan view` opens: a plan file, a task file (planned here) or a run log.

Each becomes a :class:`ViewSource`: the robot, the frames (:mod:`vine_plan.view.scene`), and
the things around it: the grasped object (carried with the tip between the inflation on it
and the release), place targets, and the support a finger braces on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from vine_plan.errors import InvalidInputError
from vine_plan.models.contact import FingerShape
from vine_plan.robot.spec import RobotSpec
from vine_plan.units import MM
from vine_plan.view.scene import (
    COLORS,
    Shape,
    Thing,
    Timeline,
    carried_interval,
    closed_interval,
    object_shape,
    object_shapes,
    rotation_to,
)

SUFFIXES = {".json": "plan", ".toml": "task", ".jsonl": "run", ".viser": "recording"}


@dataclass
class ViewSource:
    """Everything one view shows."""

    title: str
    kind: str
    """``plan``, ``task`` or ``run``."""
    robot: RobotSpec
    timeline: Timeline
    things: list[Thing] = field(default_factory=list)
    bending_rad: dict = field(default_factory=dict)
    """Bending of a finger set on the object [rad] (the grasp's), while it is closed on it."""
    closed: tuple[float, float] | None = None
    """(from, to) [s]: the fingers are on the object (inflation to release)."""
    notes: list[str] = field(default_factory=list)
    """What the view could not show, and why."""
    roll_rad: float = 0.0
    """Roll of the base for this plan (a grasp's approach roll): gravity in the base frame turns with it."""

    def on_object(self, t: float) -> bool:
        """Whether the fingers are closed on the object at time ``t``."""
        return self.closed is not None and self.closed[0] <= t <= self.closed[1]


def source_kind(path: str | Path) -> str:
    """What a file is, by its suffix; a one-line error for anything else."""
    kind = SUFFIXES.get(Path(path).suffix.lower())
    if kind is None:
        allowed = ", ".join(f"{s} ({k})" for s, k in SUFFIXES.items())
        raise InvalidInputError(f"view: {path}: unknown file type {Path(path).suffix!r}; allowed: {allowed}")
    if not Path(path).is_file():
        raise InvalidInputError(f"view: {path}: no such file")
    return kind


def load_source(
    path: str | Path, robot: RobotSpec | None = None, plan_path: str | Path | None = None, fps: float = 10.0
) -> ViewSource:
    """The view of a plan (``.json``), a task (``.toml``, planned now) or a run log (``.jsonl``;
    ``plan_path`` adds the plan's object)."""
    from vine_plan.robot import default_robot

    kind = source_kind(path)
    if kind == "recording":
        raise InvalidInputError(f"view: {path}: a recording is replayed as it is (no --screenshot or --record)")
    if plan_path is not None and kind != "run":
        raise InvalidInputError(f"view: --plan {plan_path}: only a run log takes the plan it ran")
    if kind == "task":
        return _task_source(path, robot, fps)
    robot = robot or default_robot()
    if kind == "plan":
        plan = _plan(path, robot)
        return _plan_source(robot, plan, Path(path).name, fps)
    from vine_plan.exec.telemetry import read_log
    from vine_plan.view.scene import run_timeline

    records = read_log(path)
    src = ViewSource(f"run {Path(path).name}", "run", robot, run_timeline(robot, records, fps))
    summ = next((r for r in records if r.get("type") == "summary"), None)
    if summ is not None and summ.get("reason"):
        src.notes.append(f"the run ended {summ.get('status', '')}: {summ['reason']}")
    if summ is None:
        src.notes.append("the log ends without a summary: the run was cut off (or is still running)")
    if plan_path is None:
        src.notes.append("no object: give --plan PLAN.json to show the plan's object")
    else:
        plan = _plan(plan_path, robot)
        check_run_of_plan(records, plan, f"view: --plan {plan_path}")
        planned = _plan_source(robot, plan, Path(plan_path).name, fps)
        src.things, src.bending_rad, src.closed = planned.things, planned.bending_rad, planned.closed
        src.roll_rad = planned.roll_rad
        src.timeline.segments = src.timeline.segments or planned.timeline.segments
    return src


def check_run_of_plan(records: list[dict], plan, where: str) -> None:
    """A run log must be of this plan: its first setpoint is the plan's first (unless resumed)
    and its summary states the plan's duration."""
    first = next((r for r in records if r.get("type") == "tick"), None)
    resumed = any(r.get("event") == "resume" for r in records if r.get("type") == "event")
    if (
        first is not None
        and not resumed
        and [int(c) for c in first["cmd"]] != plan.motor_counts[0].astype(int).tolist()
    ):
        raise InvalidInputError(
            f"{where}: the log's first setpoint {first['cmd']} is not the plan's first "
            f"{plan.motor_counts[0].astype(int).tolist()}: the log is of another plan"
        )
    summ = next((r for r in records if r.get("type") == "summary"), None)
    planned = summ.get("planned_duration_s") if summ else None
    if isinstance(planned, (int, float)) and not resumed and abs(planned - plan.duration_s) > 0.011:
        raise InvalidInputError(
            f"{where}: the log ran a plan of {planned:.2f} s, this plan lasts {plan.duration_s:.2f} s: "
            "the log is of another plan"
        )


def _plan(path, robot: RobotSpec):
    from vine_plan.plan import check_plan_robot, load_plan

    plan = load_plan(path)
    check_plan_robot(plan, robot, str(path))
    return plan


def _plan_source(robot: RobotSpec, plan, name: str, fps: float) -> ViewSource:
    """A plan's view: its frames and its scene (objects, finger pose, supports, places, targets)."""
    from vine_plan.view.scene import plan_timeline

    tl = plan_timeline(robot, plan, fps)
    src = ViewSource(f"{plan.kind} plan {name}", "plan", robot, tl)
    sc = plan.scene
    src.roll_rad = sc.approach_roll_rad
    for obj in sc.objects:
        path = "/things/object" if obj.step is None else f"/things/object_{obj.step}"
        for shape in object_shapes(path, obj.solid):  # a real surface with its fitted solid
            src.things.append(Thing(shape, carried_interval(tl.segments, obj.step)))
    if sc.fingers is not None:
        src.bending_rad[sc.fingers.finger_set] = FingerShape(sc.fingers.bending_rad, sc.fingers.pivots_rad)
        src.closed = closed_interval(tl.segments)
    if not sc.objects and any(s.step is not None and s.step.kind == "grasp" for s in plan.segments):
        src.notes.append("this plan file (schema 1) does not store its objects: view the task file to see them")
    for p in sc.places:
        held = [o for o in sc.objects if o.step is not None and o.step < p.step]
        src.things.append(
            Thing(
                Shape(
                    f"/things/place_{p.step}",
                    "sphere",
                    COLORS["target"],
                    {"center": np.asarray(p.point_m), "radius": 0.006},
                )
            )
        )
        if held:
            pose = replace(held[-1].solid, center_m=p.point_m)
            src.things.append(Thing(object_shape(f"/things/place_{p.step}_pose", pose, 0.25, COLORS["target"])))
    used = set(sc.order)
    for t in sc.targets:  # a delivery's targets: used ones red, others grey
        color = COLORS["target"] if t.name in used else (150, 150, 150)
        r = max(t.tolerance_m, 4.0 * MM)
        shape = Shape(f"/things/target_{t.name}", "sphere", color, {"center": np.asarray(t.tip_m), "radius": r}, 0.6)
        src.things.append(Thing(shape))
    for sup in sc.supports:
        src.things.append(_support(robot, tl, sup.step))
    return src


def _task_source(path, robot: RobotSpec | None, fps: float) -> ViewSource:
    from vine_plan.planning.task_file import load_and_plan_task

    robot, res = load_and_plan_task(path, robot)
    return task_source(robot, res, path, fps)


def task_source(robot: RobotSpec, res, path, fps: float = 10.0) -> ViewSource:
    """The view of a planned task (``res``, a :class:`~vine_plan.planning.task_file.TaskResult`
    of the task file ``path``): its plan's scene (objects, place targets, supports)."""
    src = _plan_source(robot, res.plan, Path(path).name, fps)
    src.title, src.kind = f"task {res.name}", "task"
    return src


def _support(robot: RobotSpec, tl: Timeline, step: int) -> Thing:
    """The support a finger set braces on: a vertical tube against the fingertip of the set
    inflated on the torus at the end of the brace step (paper Fig. 6D)."""
    from vine_plan.view.scene import finger_lines

    segs = [s for s in tl.segments if s.step == step]
    t_end = segs[-1].t1 if segs else tl.t_s[-1]
    i = tl.index_at(t_end)
    state, p = tl.states[i], tl.pressures_pa[i]
    sets = sorted(robot.tools_of("finger_set"), key=lambda t: -p.get(t.pressure_channel, 0.0))
    lines = next(
        (ln for t in sets if (ln := finger_lines(robot, state, t.name, p.get(t.pressure_channel, 0.0))) is not None),
        None,
    )
    if lines is None:
        raise InvalidInputError(f"view: step {step} (brace): no finger set deployed at its end ({t_end:.2f} s)")
    tip, root = lines[0, -1], lines[0, -2]
    # a vertical tube (paper Fig. 6D) against the fingertip: beside it, away from the finger when the
    # finger is level, on its distal side when the finger points up or down
    up = -np.asarray(robot.gravity_dir, float)
    along = (tip - root) / (np.linalg.norm(tip - root) or 1.0)
    side = along - (along @ up) * up
    if np.linalg.norm(side) < 0.3:
        side = np.asarray(state.tip_m) / np.linalg.norm(state.tip_m)
    side /= np.linalg.norm(side)
    r, height = 0.015, 0.6
    c = tip + side * (r + 0.002)
    rot = rotation_to(up)
    shape = Shape(
        f"/things/support_{step}",
        "cylinder",
        COLORS["support"],
        {"center": c, "rotation": rot, "radius": r, "height": height},
        0.7,
    )
    return Thing(shape)


def carry_offset(src: ViewSource, thing: Thing, t: float) -> np.ndarray:
    """How far a carried thing has moved with the tip at time ``t`` [m]."""
    if thing.carried is None:
        return np.zeros(3)
    t0, t1 = thing.carried
    tl = src.timeline
    if t < t0:
        return np.zeros(3)
    t_at = min(t, t1) if math.isfinite(t1) else t
    return np.asarray(tl.states[tl.index_at(t_at)].tip_m) - np.asarray(tl.states[tl.index_at(t0)].tip_m)
