"""Tasks beyond one grasp: an ordered list of steps planned into one plan (issue 7).

Steps: ``grow_to`` (eversion growth or body extension to a tip position), ``deploy`` (bring
a tool to a toroid angle or a wall position), ``stow`` (back to its stored position),
``grasp`` (an object file, through the grasp planner, up to the inflated fingers),
``place`` (carry the held object to a position), ``release`` (deflate the grasping set),
``brace`` (a finger set to a support on the wall, inflated; later spans are measured from
it and the walls are held), ``pan`` / ``tilt`` (a camera around the torus by cycling, and
by steering, tip held), ``keep_at_tip`` (body motion with the tools held at the tip),
``deliver`` (a payload slot to a tip position, released at the opening), ``inflate`` /
``deflate``. Every step goes through the same kinematics, PlanBuilder checks (workspace,
inventory, tools before the rollers) and a collapse check of the unsupported span with
the loads carried; an infeasible step names itself and its reason.

The file (``vine_plan.task/1``) is read strictly (:mod:`vine_plan.schema`): every step kind
has its own keys, and every step is validated before any is planned. A finger set is only
inflated once it is out of the tail (past the distal opening, offset ζ ≥ −L_torus/2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vine_plan.errors import InfeasibleError, InvalidInputError
from vine_plan.models.body import collapse_margin, max_unsupported_span
from vine_plan.models.camera import view_direction
from vine_plan.models.kinematics import TipState, body_lengths, launch_angle, spans, validate_tip
from vine_plan.models.membrane import tool_region
from vine_plan.models.modes import steering, walls_held_zeta
from vine_plan.models.torus import tool_toroid_angle, tool_zeta_for_toroid
from vine_plan.plan import Plan, StepRef
from vine_plan.plan.scene import Place, Scene, SceneObject, Solid, Support
from vine_plan.planning.builder import PlanBuilder
from vine_plan.robot.spec import RobotSpec, Tool
from vine_plan.schema import Table, load_toml
from vine_plan.units import DEG, KPA, MM

TASK_SCHEMA = "vine_plan.task/1"
STEPS = (
    "grow_to",
    "deploy",
    "stow",
    "grasp",
    "place",
    "release",
    "brace",
    "pan",
    "tilt",
    "keep_at_tip",
    "deliver",
    "inflate",
    "deflate",
)
MAX_STEPS = 1000
"""Most steps in one task."""
BIG_MM = 1e5
"""Bound on positions and distances in a task file [mm] (100 m)."""
TILT_MAX_DEG = 90.0
"""Bound on a tilt's pitch and yaw [deg] (the workspace check then applies the bend limit)."""
INFLATE_KPA = 50.0
"""Default inflation and bracing pressure [kPa] (capped at the channel's maximum)."""
PAN_STEP_DEG = 10.0
"""A pan is split into moves of at most this toroid angle (closed loop corrects at each)."""
TASK_EXPECTED: tuple[tuple[str, type], ...] = (("feasible", bool), ("reason", str))
"""The expectations a task problem may state (checked by ``vine-plan bench``)."""


@dataclass
class TaskResult:
    """A planned task."""

    name: str
    plan: Plan
    steps: list[dict] = field(default_factory=list)
    """Per step: ``step``, ``kind``, ``duration_s`` (its segments' total), ``notes`` (its
    segments' notes) and, by kind, ``view`` (cameras), ``support_mm`` (bracing), ``mode``,
    ``finger_set``, ``margin_n`` (grasps)."""
    source: str = ""
    """Where the task comes from (paper figure, movie)."""
    expected: dict | None = None
    """The expected outcome a benchmark problem states, or None."""


@dataclass(frozen=True)
class _Step:
    """One validated step: its index in the file, kind and arguments (SI units, tools resolved)."""

    index: int
    kind: str
    args: dict[str, Any]

    @property
    def name(self) -> str:
        """How messages name it."""
        return f"step {self.index + 1} ({self.kind})"

    @property
    def ref(self) -> StepRef:
        """How the plan's segments name it."""
        return StepRef(self.index + 1, self.kind)


# --------------------------------------------------------------------------------------
# Reading: one reader per step kind, each asking for exactly the keys that kind allows.


def _tip(t: Table, key: str) -> np.ndarray:
    v = t.vector(key, 3, "mm", lo=-BIG_MM, hi=BIG_MM)
    return validate_tip(np.array(v, float) * MM, f"{t.where}: {t.name(key)}")


def _tool(t: Table, robot: RobotSpec, kinds: tuple[str, ...] = (), what: str = "") -> Tool:
    name = t.string("tool", max_len=100)
    names = [tl.name for tl in robot.tools if not kinds or tl.kind in kinds]
    if name not in names:
        listed = ", ".join(names) or "none"
        kind = what or "tool"
        raise t.error("tool", name, f"not a {kind} of robot {robot.name!r}: known {kind}s are {listed}")
    return robot.tool(name)


def _pressure(t: Table, robot: RobotSpec, tool: Tool, default_kpa: float) -> float:
    ch = robot.pressure[tool.pressure_channel]
    lo, hi = ch.min_pa / KPA, ch.max_pa / KPA
    return t.number("pressure_kpa", "kPa", lo=lo, hi=hi, default=min(max(default_kpa, lo), hi)) * KPA


def _toroid(t: Table, key: str, default: Any = ...) -> float | None:
    if default is not ... and not t.has(key):
        return default
    return t.number(key, "deg", lo=0.0, hi=180.0) * DEG


def _read_grow_to(t, robot, base):
    return {"tip": _tip(t, "tip_mm"), "mode": t.string("mode", default="eversion", choices=("eversion", "extension"))}


def _read_deploy(t, robot, base):
    tool = _tool(t, robot)
    if t.has("wall_mm"):
        if t.has("toroid_deg"):
            raise t.error(
                "toroid_deg", t.data["toroid_deg"], "give either toroid_deg (torus) or wall_mm (wall), not both"
            )
        return {"tool": tool, "wall_m": t.number("wall_mm", "mm", lo=0.0, hi=BIG_MM) * MM}
    if not t.has("toroid_deg"):
        raise t.error("toroid_deg", None, "missing: give toroid_deg (on the torus, 0-180 deg) or wall_mm (on the wall)")
    return {"tool": tool, "toroid": _toroid(t, "toroid_deg")}


def _read_stow(t, robot, base):
    return {"tool": _tool(t, robot)}


def _read_pan(t, robot, base):
    camera = _tool(t, robot, ("camera",), "camera")
    return {"tool": camera, "to_rad": _toroid(t, "to_deg"), "from_rad": _toroid(t, "from_deg", None)}


def _read_tilt(t, robot, base):
    ang = {"lo": -TILT_MAX_DEG, "hi": TILT_MAX_DEG, "default": 0.0}
    return {
        "pitch": t.number("pitch_deg", "deg", **ang) * DEG,
        "yaw": t.number("yaw_deg", "deg", **ang) * DEG,
        "tool": _tool(t, robot, ("camera",), "camera") if t.has("tool") else None,
    }


def _read_keep_at_tip(t, robot, base):
    return {"tip": _tip(t, "tip_mm")}


def _read_set_pressure(default_kpa: float):
    def read(t, robot, base):
        tool = _tool(t, robot, ("finger_set",), "finger set")
        return {"tool": tool, "pressure": _pressure(t, robot, tool, default_kpa)}

    return read


def _read_brace(t, robot, base):
    tool = _tool(t, robot, ("finger_set",), "finger set")
    return {
        "tool": tool,
        "support_m": t.number("support_mm", "mm", lo=0.0, lo_open=True, hi=BIG_MM) * MM,
        "pressure": _pressure(t, robot, tool, INFLATE_KPA),
    }


def _read_grasp(t, robot, base):
    from vine_plan.models.objects import load_object

    ref = t.string("object")
    try:
        return {"obj": load_object(base / ref)}
    except InvalidInputError as e:
        raise InvalidInputError(f"{t.where}: {t.name('object')} = {ref!r}: {e}") from e


def _read_place(t, robot, base):
    return {"place": _tip(t, "place_mm")}


def _read_release(t, robot, base):
    return {}


def _read_deliver(t, robot, base):
    return {"tool": _tool(t, robot, ("payload",), "payload slot"), "tip": _tip(t, "tip_mm")}


_READERS = {
    "grow_to": _read_grow_to,
    "deploy": _read_deploy,
    "stow": _read_stow,
    "grasp": _read_grasp,
    "place": _read_place,
    "release": _read_release,
    "brace": _read_brace,
    "pan": _read_pan,
    "tilt": _read_tilt,
    "keep_at_tip": _read_keep_at_tip,
    "deliver": _read_deliver,
    "inflate": _read_set_pressure(INFLATE_KPA),
    "deflate": _read_set_pressure(0.0),
}


def _read_steps(top: Table, robot: RobotSpec, base: Path) -> list[_Step]:
    """Every step validated (keys, types, ranges, tools, order) before any is planned."""
    out, held, delivered = [], False, set()
    for i, t in enumerate(top.tables("steps", min_len=1, max_len=MAX_STEPS)):
        kind = t.raw("kind")
        if not isinstance(kind, str) or kind not in STEPS:
            raise t.error("kind", kind, f"unknown step; known steps: {', '.join(STEPS)}")
        args = _READERS[kind](t, robot, base)
        t.finish()
        if kind in ("place", "release") and not held:
            raise InvalidInputError(
                f"{t.where}: {t.path} ({kind}): no object is held here: a grasp step must come before it"
            )
        if kind == "grasp" and held:
            raise InvalidInputError(f"{t.where}: {t.path} (grasp): an object is already held: release it first")
        held = (held or kind == "grasp") and kind != "release"
        if kind == "deliver":
            if args["tool"].name in delivered:
                raise InvalidInputError(
                    f"{t.where}: {t.path} (deliver): payload {args['tool'].name!r} was delivered by an earlier step"
                )
            delivered.add(args["tool"].name)
        out.append(_Step(i, kind, args))
    return out


def _read_start(top: Table, robot: RobotSpec) -> TipState:
    home = TipState.home(robot)
    st = top.sub("start", required=False)
    tip = _tip(st, "tip_mm") if st.has("tip_mm") else home.tip_m
    zeta = st.number("zeta_mm", "mm", lo=-BIG_MM, hi=BIG_MM, default=home.zeta_m / MM) * MM
    st.finish()
    return TipState(tip, zeta)


# --------------------------------------------------------------------------------------
# Planning: one method per step kind.


class _TaskPlanner:
    """Plans validated steps one after another into one PlanBuilder."""

    STEP_METHODS: dict = {}
    """Step kind -> method (filled below the class)."""

    def __init__(self, robot: RobotSpec, start: TipState) -> None:
        self.robot = robot
        self.start = start
        self.b = PlanBuilder(robot, start)
        self.held = None  # (ObjectSpec, finger set, seating) while an object is held
        self.support_m: float | None = None  # distance of a brace from the base along the body
        self.objects: list[SceneObject] = []  # the scene: what the steps grasp, brace on, place at
        self.supports: list[Support] = []
        self.places: list[Place] = []

    def run(self, steps: list[_Step]) -> list[dict]:
        """Plan every step; per step its log entry (duration and notes of its segments)."""
        log = []
        for s in steps:
            n0 = len(self.b.segments)
            entry: dict = {"step": s.index + 1, "kind": s.kind}
            entry.update(self.STEP_METHODS[s.kind](self, s, **s.args) or {})
            segs = self.b.segments[n0:]
            entry["duration_s"] = round(sum(seg.duration_s for seg in segs), 6)
            entry["notes"] = [seg.note for seg in segs]
            log.append(entry)
        return log

    # -------------------------------------------------------------- checks
    def _collapse(self, step: str, state: TipState) -> None:
        robot = self.robot
        span = float(body_lengths(robot, state.tip_m).max()) - (self.support_m or 0.0)
        mass = self.held[0].mass_kg if self.held else 0.0
        beta = launch_angle(state.tip_m, -np.asarray(robot.gravity_dir))
        p = self.b.pressure["body"]
        if collapse_margin(robot, p, span, mass, beta) < 0:
            limit = max_unsupported_span(robot, p, mass, beta)
            where = f" from the brace at {self.support_m / MM:.0f} mm" if self.support_m else ""
            raise InfeasibleError(
                f"{step}: the body would collapse: unsupported span {span / MM:.0f} mm{where} exceeds "
                f"{limit / MM:.0f} mm at {p / KPA:g} kPa body pressure"
                + ("" if self.support_m else " (brace it on a support to shorten the span)")
            )

    def _check_deployed(self, step: str, tool: Tool) -> None:
        """A finger set inflates only out of the tail: on the torus or the outer wall."""
        half = self.robot.torus_length_m / 2
        off = self.b.state.zeta_m + tool.material_m
        if off < -half - 1e-9:
            where = tool_region(self.robot, self.b.state, off, tool.azimuth_rad)
            raise InfeasibleError(
                f"{step}: {tool.name} is still stowed in the {where} (offset {off / MM:.1f} mm from the distal "
                f"point, behind the distal opening at {-half / MM:.1f} mm): deploy it onto the torus or the "
                "wall before inflating it"
            )

    def scene(self) -> Scene:
        """What the task acts on."""
        return Scene(objects=tuple(self.objects), supports=tuple(self.supports), places=tuple(self.places))

    def move(self, s: _Step, target: TipState, note: str, pressures_pa: dict | None = None, kind="move") -> None:
        step = s.name
        if self.support_m is not None:
            # while braced the walls are held: the tip may only move by eversion or inversion
            held = walls_held_zeta(self.robot, self.b.state, target.tip_m)
            if abs(held - target.zeta_m) > 1e-9 and not np.allclose(target.tip_m, self.b.state.tip_m):
                target = TipState(target.tip_m, held)
                note += " (walls held: braced)"
        try:
            self.b.move(kind, target, note, pressures_pa=pressures_pa, step=s.ref)
        except InfeasibleError as e:
            raise InfeasibleError(f"{step}: {e}", e.reasons) from e
        self._collapse(step, target)

    def _inflate(self, s: _Step, tool: Tool, pressure_pa: float, note: str, kind: str = "inflate") -> None:
        if pressure_pa > self.b.pressure[tool.pressure_channel]:
            self._check_deployed(s.name, tool)
        self.b.hold(kind, {tool.pressure_channel: pressure_pa}, note, step=s.ref)

    def _tool_at(self, tool: Tool, offset_m: float) -> TipState:
        """The state with the tip held and ``tool`` at offset ``offset_m`` from the distal point."""
        return TipState(self.b.state.tip_m, offset_m - tool.material_m)

    def _at_toroid(self, tool: Tool, toroid_rad: float) -> TipState:
        return TipState(self.b.state.tip_m, tool_zeta_for_toroid(self.robot, tool, toroid_rad))

    def _view(self, tool: Tool | None) -> dict:
        if tool is None or tool.kind != "camera":
            return {}
        d, th = view_direction(self.robot, self.b.state, tool.name)
        return {"view": {"toroid_deg": round(th / DEG, 3), "direction": (np.round(d, 4) + 0.0).tolist()}}

    def _wall_offset(self, distance_m: float) -> float:
        """Offset from the distal point of the wall point ``distance_m`` from the base."""
        walls = spans(self.robot, self.b.state.tip_m)[1:]
        return self.robot.torus_length_m / 2 + float(walls.mean()) - distance_m

    # -------------------------------------------------------------- steps
    def _step_grow_to(self, s: _Step, tip, mode) -> None:
        zeta = walls_held_zeta(self.robot, self.b.state, tip) if mode == "eversion" else self.b.state.zeta_m
        self.move(s, TipState(tip, zeta), f"{mode} to {np.round(tip / MM, 1).tolist()} mm")

    def _step_deploy(self, s: _Step, tool, toroid=None, wall_m=None) -> dict:
        if wall_m is not None:
            target = self._tool_at(tool, self._wall_offset(wall_m))
            note = f"{tool.name} to {wall_m / MM:g} mm from the base on the wall"
        else:
            target = self._at_toroid(tool, toroid)
            note = f"{tool.name} to toroid angle {toroid / DEG:g} deg by cycling, tip held"
        self.move(s, target, note)
        return self._view(tool)

    def _step_stow(self, s: _Step, tool) -> dict:
        self.move(
            s, TipState(self.b.state.tip_m, self.start.zeta_m), f"{tool.name} back to its stored position", kind="stow"
        )
        return self._view(tool)

    def _step_pan(self, s: _Step, tool, to_rad, from_rad) -> dict:
        to = to_rad
        if from_rad is not None:
            self.move(s, self._at_toroid(tool, from_rad), f"{tool.name} to the pan start {from_rad / DEG:g} deg")
        cur = float(tool_toroid_angle(self.robot, tool, self.b.state.zeta_m))
        n = max(1, math.ceil(abs(to - cur) / DEG / PAN_STEP_DEG))
        note = f"{tool.name} to toroid angle {to / DEG:g} deg by cycling, tip held"
        for a in np.linspace(cur, to, n + 1)[1:]:
            self.move(s, self._at_toroid(tool, float(a)), note)
        return self._view(tool)

    def _step_tilt(self, s: _Step, pitch, yaw, tool) -> dict:
        try:
            end = steering(self.robot, self.b.state, pitch, yaw).end
        except InvalidInputError as e:  # steered behind the base plane
            raise InfeasibleError(f"{s.name}: {e}") from e
        self.move(s, end, "steer: tilt the view, membrane held at the tip")
        return self._view(tool)

    def _step_keep_at_tip(self, s: _Step, tip) -> None:
        self.move(s, TipState(tip, self.b.state.zeta_m), "body extension and steering, tools held at the tip")

    def _step_inflate(self, s: _Step, tool, pressure) -> None:
        self._inflate(s, tool, pressure, f"{s.kind} {tool.name} to {pressure / KPA:g} kPa", kind=s.kind)

    _step_deflate = _step_inflate

    def _step_brace(self, s: _Step, tool, support_m, pressure) -> dict:
        off = self._wall_offset(support_m)
        if off <= self.robot.torus_length_m / 2:
            body = off - self.robot.torus_length_m / 2 + support_m
            raise InfeasibleError(
                f"{s.name}: the support at {support_m / MM:g} mm is not on the deployed wall "
                f"(the walls reach {body / MM:.0f} mm from the base)"
            )
        self.move(s, self._tool_at(tool, off), f"{tool.name} to the support {support_m / MM:.0f} mm from the base")
        self._inflate(s, tool, pressure, f"inflate {tool.name} on the support")
        self.support_m = support_m
        self.supports.append(Support(s.ref.index, support_m))
        return {"support_mm": support_m / MM}

    def _step_grasp(self, s: _Step, obj) -> dict:
        from vine_plan.planning.grasp import plan_grasp

        robot = self.robot
        res = plan_grasp(robot, obj, self.b.state, rolls=(0.0,))  # the base cannot be turned mid-task
        if not res.feasible:
            raise InfeasibleError(f"{s.name}: {res.why}")
        ch = res.chosen.solution
        fingers = robot.tool(ch.finger_set)
        for seg in res.plan.segments[:4]:  # the grasp's own approach, transport, advance, inflate
            if seg.kind == "inflate":
                self._inflate(s, fingers, ch.finger_pressure_pa, seg.note)
            else:
                body = {"body": ch.body_pressure_pa} if seg.kind == "approach" else None
                self.move(s, seg.end.state, seg.note, pressures_pa=body, kind=seg.kind)
        self.held = (obj, ch.finger_set, ch.seating_m)
        self.objects.append(SceneObject(obj.name, Solid.of(obj), s.ref.index))
        return {"mode": ch.mode, "finger_set": ch.finger_set, "margin_n": round(res.force.margin_n, 4)}

    def _step_place(self, s: _Step, place) -> None:
        obj, _fs, seat = self.held
        n = place / np.linalg.norm(place)
        self.move(
            s,
            TipState(place - (seat - self.robot.torus_radius_m) * n, self.b.state.zeta_m),
            f"carry {obj.name} to {np.round(place / MM, 1).tolist()} mm",
            kind="carry",
        )
        self.places.append(Place(s.ref.index, tuple(float(v) for v in place)))

    def _step_release(self, s: _Step) -> None:
        obj, fs, _ = self.held
        self.b.hold("release", {self.robot.tool(fs).pressure_channel: 0.0}, f"release {obj.name}", step=s.ref)
        self.held = None

    def _step_deliver(self, s: _Step, tool, tip) -> None:
        from vine_plan.planning.delivery import Payload, release_zeta

        zeta = release_zeta(self.robot, Payload(tool.name, tool.material_m, tool.mass_kg, tool.size_m))
        self.move(s, TipState(tip, zeta), f"deliver {tool.name}: tip and payload arrive together", kind="deliver")


_TaskPlanner.STEP_METHODS = {kind: getattr(_TaskPlanner, f"_step_{kind}") for kind in STEPS}


# --------------------------------------------------------------------------------------


def plan_task(robot: RobotSpec, data: dict, where: str = "<task>", base: Path | None = None) -> TaskResult:
    """Validate a parsed task table (every key, every step) and plan it into one plan; ``base``
    is where relative object files are found. A ``robot`` key is checked as a string, not loaded
    (``robot`` is the robot to plan for)."""
    base = base or Path(".")
    top = Table(data, where)
    top.string("schema", default=TASK_SCHEMA, choices=(TASK_SCHEMA,))
    name = top.string("name", default=Path(where).stem or "task", max_len=200)
    source = top.string("source", default="", empty=True)
    top.string("robot", default=None)
    expected = top.expected("expected", TASK_EXPECTED)
    start = _read_start(top, robot)
    steps = _read_steps(top, robot, base)
    top.finish()
    planner = _TaskPlanner(robot, start)
    log = planner.run(steps)
    plan = planner.b.build("task", {"task": name, "steps": log}, planner.scene())
    return TaskResult(name, plan, log, source, expected)


def load_and_plan_task(path: str | Path, robot: RobotSpec | None = None) -> tuple[RobotSpec, TaskResult]:
    """Load a task file and plan it; without ``robot``, its ``robot`` key (a robot file path
    relative to the task file) names the robot, else the embedded prototype."""
    from vine_plan.robot import default_robot, load_robot

    p = Path(path)
    data = load_toml(p, "task file")
    if robot is None:
        ref = Table(data, str(p)).string("robot", default=None)
        robot = load_robot(p.parent / ref) if ref is not None else default_robot()
    return robot, plan_task(robot, data, str(p), p.parent)
