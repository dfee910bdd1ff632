"""What the 3D viewer shows, as plain geometry (no viewer library here, so it is testable alone).

:func:`timeline` turns a plan, a planned task or a run log into frames: the state the motors
put the robot in (forward kinematics of the streamed travel, paper S5), the pressures, and
for a run the measured state beside the commanded one, with the run's events.
:func:`robot_shapes` draws the robot at one state: the base plate and the four wall rollers,
the body as a tube ruled by its straight wall spans (S12), the distal half-torus (S26–S27),
the tail (S25), the finger sets as their axes thickened to the finger diameter at the
pressure (bent as the free shape allows, or as far as the grasp lets them), every camera
with its view direction and every payload at its membrane position. :func:`object_shapes`
draws objects, place targets and supports. All in metres, in the base frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from vine_plan.models.kinematics import (
    WALL_AZIMUTHS_RAD,
    TipState,
    counts_to_travel,
    distal_frame_xyz,
    forward_kinematics,
    membrane_point,
    rotate_planar_xyz,
)
from vine_plan.models.torus import tool_toroid_angle
from vine_plan.robot.spec import RobotSpec
from vine_plan.units import KPA, MM

FPS = 10.0
"""Frames per second of plan time the viewer steps through."""
AZIMUTHS = 32
"""Facets around the body and torus meshes."""
COLORS = {
    "body": (222, 222, 210),
    "measured": (240, 120, 60),
    "span": (90, 90, 90),
    "tail": (150, 110, 60),
    "base": (70, 70, 80),
    "roller": (40, 40, 45),
    "finger_set": (40, 120, 220),
    "camera": (30, 170, 90),
    "payload": (200, 60, 160),
    "object": (230, 170, 40),
    "fit": (120, 90, 20),
    "target": (220, 40, 40),
    "support": (120, 120, 140),
}


@dataclass
class Shape:
    """One thing to draw: a triangle mesh, thick line segments, a sphere, a box or a cylinder."""

    name: str
    """Scene path (``/robot/body``)."""
    kind: str
    """``mesh`` (vertices, faces; ``wireframe``), ``points`` (points (n, 3), size), ``lines`` (segments
    (n, 2, 3), thickness), ``sphere``
    (centre, radius), ``box`` (centre, rotation, size) or ``cylinder`` (centre, rotation,
    radius, height along the rotation's z)."""
    color: tuple[int, int, int]
    data: dict
    opacity: float | None = None


class Span(NamedTuple):
    """A segment on a timeline."""

    t0: float
    t1: float
    kind: str
    """The segment's kind (a plan's :data:`~vine_plan.plan.SEGMENT_KINDS`; a run log's label)."""
    note: str = ""
    step: int | None = None
    """The task step it belongs to (None outside a task, and in run logs)."""
    label: str = ""
    """For people: ``step 2 (brace)`` or the kind."""


@dataclass
class Timeline:
    """Frames of a plan or a run: times, states, pressures, and what happened when."""

    t_s: np.ndarray
    """Frame times [s], shape (n,)."""
    states: list[TipState]
    """Commanded (planned) state per frame."""
    pressures_pa: list[dict]
    """Pressure per channel per frame [Pa]."""
    segments: list[Span] = field(default_factory=list)
    """Every segment's span [s]."""
    measured: list[TipState] | None = None
    """Measured state per frame (run logs)."""
    events: list[tuple[float, str]] = field(default_factory=list)
    """(time, what) of a run's events and its end [s]."""
    fk_residual_mm: float = 0.0
    """Largest forward-kinematics residual over the frames [mm] (0 for a consistent plan)."""

    def index_at(self, t: float) -> int:
        """The frame at or just before time ``t`` [s]."""
        return int(np.clip(np.searchsorted(self.t_s, t + 1e-9, side="right") - 1, 0, len(self.t_s) - 1))

    def segment_at(self, t: float) -> Span | None:
        """The segment running at time ``t``."""
        for s in self.segments:
            if s.t0 - 1e-9 <= t <= s.t1 + 1e-9:
                return s
        return None


def fk_states(robot: RobotSpec, travel_m: np.ndarray) -> tuple[list[TipState], float]:
    """States reached from home by each row of travel (5,), warm-started row to row."""
    home = TipState.home(robot)
    out, guess, worst = [], None, 0.0
    for d in travel_m:
        r = forward_kinematics(robot, home, d, guess)
        out.append(r.state)
        guess = r.state
        worst = max(worst, r.residual_m)
    return out, worst / MM


def _frame_times(duration_s: float, fps: float) -> np.ndarray:
    n = max(math.floor(duration_s * fps + 1e-9), 0)
    t = np.arange(n + 1) / fps
    return t if t[-1] >= duration_s - 1e-9 else np.append(t, duration_s)


def plan_timeline(robot: RobotSpec, plan, fps: float = FPS) -> Timeline:
    """Frames of a plan: the state its motor setpoints put the robot in, at ``fps``."""
    t = _frame_times(plan.duration_s, fps)
    idx = np.clip(np.searchsorted(plan.motor_t_s, t - 1e-9), 0, len(plan.motor_t_s) - 1)
    states, resid = fk_states(robot, plan.motor_travel_m[idx])
    pressures = [plan.pressure_pa_at(ti) for ti in t]
    segs = [
        Span(s.t_start_s, s.t_end_s, s.kind, s.note, s.step.index if s.step else None, s.label) for s in plan.segments
    ]
    return Timeline(t, states, pressures, segs, fk_residual_mm=resid)


def run_timeline(robot: RobotSpec, records: list[dict], fps: float = FPS) -> Timeline:
    """Frames of a run log: commanded and measured states from the drives' counts, measured
    pressures, and the run's events and end (``summary``) on the timeline."""
    from vine_plan.exec.telemetry import events_of, phases_of, ticks_of

    ticks = ticks_of(records)
    tt = np.array([float(r["t"]) for r in ticks])
    t = _frame_times(float(tt[-1]), fps)
    idx = np.clip(np.searchsorted(tt, t - 1e-9), 0, len(ticks) - 1)
    cmd = np.array([counts_to_travel(robot, np.asarray(ticks[i]["cmd"], float)) for i in idx])
    meas = np.array([counts_to_travel(robot, np.asarray(ticks[i]["meas"], float)) for i in idx])
    states, r1 = fk_states(robot, cmd)
    measured, _ = fk_states(robot, meas)
    pressures = [{ch: float(v) * KPA for ch, v in ticks[i].get("p_meas_kpa", {}).items()} for i in idx]
    events = events_of(records)
    segs = [Span(a, b, kind, label=kind) for a, b, kind in phases_of(records)]
    if not any(r.get("type") == "summary" for r in records):
        events.append((float(tt[-1]), "the log ends here without a summary (the run was cut off)"))
    return Timeline(t, states, pressures, segs, measured=measured, events=events, fk_residual_mm=r1)


def _frame_of(state: TipState, robot: RobotSpec):
    p = np.asarray(state.tip_m, float)
    nx, ny, nz, _ = distal_frame_xyz(*map(float, p))
    n = np.array([nx, ny, nz])
    return p - robot.torus_radius_m * n, n


def _grid_faces(rows: int, cols: int) -> np.ndarray:
    """Triangles of a (rows × cols) vertex grid, wrapping around the columns."""
    faces = []
    for i in range(rows - 1):
        for j in range(cols):
            a, b = i * cols + j, i * cols + (j + 1) % cols
            c, d = a + cols, b + cols
            faces += [(a, b, d), (a, d, c)]
    return np.array(faces, dtype=np.uint32)


def _ring(robot: RobotSpec, n: np.ndarray, phis: np.ndarray) -> np.ndarray:
    """Points at the body radius around the distal plane of tip direction ``n``, relative to G."""
    rb = robot.body_radius_m
    return np.array([rotate_planar_xyz(*n, rb * math.cos(f), rb * math.sin(f)) for f in phis])


def robot_shapes(
    robot: RobotSpec,
    state: TipState,
    pressures_pa: dict,
    prefix: str = "/robot",
    measured: bool = False,
    bending: dict | None = None,
) -> list[Shape]:
    """The robot at one state and set of pressures (see the module docstring); ``bending`` as in
    :func:`tool_shapes`."""
    g, n = _frame_of(state, robot)
    rb, rt = robot.body_radius_m, robot.torus_radius_m
    phis = np.linspace(0.0, 2 * math.pi, AZIMUTHS, endpoint=False)
    base_ring = np.column_stack([rb * np.cos(phis), rb * np.sin(phis), np.zeros(AZIMUTHS)])
    tip_ring = g + _ring(robot, n, phis)
    s = np.linspace(0.0, 1.0, 8)[:, None, None]
    tube = (1 - s) * base_ring + s * tip_ring  # ruled by straight wall lines (S12)
    body_color = COLORS["measured"] if measured else COLORS["body"]
    opacity = 0.45 if measured else 0.6
    wire = {"wireframe": True} if measured else {}  # the measured body as a wireframe: no z-fighting
    out = [
        Shape(
            f"{prefix}/body",
            "mesh",
            body_color,
            {"vertices": tube.reshape(-1, 3), "faces": _grid_faces(8, AZIMUTHS), **wire},
            opacity,
        )
    ]
    # distal half-torus: toroid angle 0 (inner, where the tail enters) to 180 deg (outer equator)
    th = np.linspace(0.0, math.pi, 13)
    rc = _ring(robot, n, phis)
    tor = g + 0.5 * rc[None] + rt * (-np.cos(th)[:, None, None] * rc[None] / rb + np.sin(th)[:, None, None] * n)
    out.append(
        Shape(
            f"{prefix}/torus",
            "mesh",
            body_color,
            {"vertices": tor.reshape(-1, 3), "faces": _grid_faces(13, AZIMUTHS), **wire},
            opacity,
        )
    )
    walls = np.array(
        [[[rb * math.cos(f), rb * math.sin(f), 0.0], g + _ring(robot, n, np.array([f]))[0]] for f in WALL_AZIMUTHS_RAD]
    )
    out.append(Shape(f"{prefix}/wall_spans", "lines", COLORS["span"], {"segments": walls, "thickness": 0.003}))
    tail = np.array([[np.asarray(robot.tail_anchor_m, float), g]])
    out.append(Shape(f"{prefix}/tail", "lines", COLORS["tail"], {"segments": tail, "thickness": 0.004}))
    if not measured:
        out.append(
            Shape(
                "/base/plate",
                "cylinder",
                COLORS["base"],
                {"center": (0.0, 0.0, -0.006), "rotation": np.eye(3), "radius": rb * 1.6, "height": 0.01},
            )
        )
        for i, f in enumerate(WALL_AZIMUTHS_RAD, start=1):
            rot = rotation_to(np.array([-math.sin(f), math.cos(f), 0.0]))
            c = ((rb + 0.022) * math.cos(f), (rb + 0.022) * math.sin(f), 0.022)
            out.append(
                Shape(
                    f"/base/roller_w{i}",
                    "cylinder",
                    COLORS["roller"],
                    {"center": c, "rotation": rot, "radius": 0.022, "height": 0.06},
                )
            )
    out += tool_shapes(robot, state, pressures_pa, prefix, bending)
    return out


def rotation_to(z: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector ``z``."""
    z = z / np.linalg.norm(z)
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _polyline(points: np.ndarray) -> np.ndarray:
    return np.stack([points[:-1], points[1:]], axis=1)


def tool_shapes(
    robot: RobotSpec, state: TipState, pressures_pa: dict, prefix: str = "/robot", bending: dict | None = None
) -> list[Shape]:
    """Every tool at its membrane position: finger sets on the torus as thickened axes at their
    pressure (``bending``: a set's bending where an object blocks it [rad]), elsewhere as a
    marker; cameras with their view direction; payloads as spheres of their size."""
    from vine_plan.models.camera import view_direction
    from vine_plan.models.fingers import finger_of

    out = []
    for tool in robot.tools:
        theta = float(tool_toroid_angle(robot, tool, state.zeta_m))
        on_torus = 0.0 <= theta <= math.pi
        where = membrane_point(robot, state, float(state.zeta_m) + tool.material_m, tool.azimuth_rad)
        name = f"{prefix}/tools/{tool.name}"
        if tool.kind == "finger_set":
            design = finger_of(robot, tool.name)
            p = float(pressures_pa.get(tool.pressure_channel, 0.0))
            lines = finger_lines(robot, state, tool.name, p, (bending or {}).get(tool.name))
            if lines is not None:
                segs = np.concatenate([_polyline(c) for c in lines])
                # limp below 10 kPa (paper, Stowable pleated fingers): drawn thin
                thick = design.thickness_m if p >= 10 * KPA else design.thickness_m / 3
                out.append(Shape(name, "lines", COLORS["finger_set"], {"segments": segs, "thickness": thick}))
            else:
                other = membrane_point(robot, state, float(state.zeta_m) + tool.material_m, tool.azimuth_rad + math.pi)
                for k, q in enumerate((where, other)):
                    out.append(
                        Shape(
                            f"{name}/stowed_{k}",
                            "sphere",
                            COLORS["finger_set"],
                            {"center": q, "radius": design.thickness_m / 2},
                        )
                    )
        elif tool.kind == "camera":
            out.append(Shape(f"{name}/body", "sphere", COLORS["camera"], {"center": where, "radius": 0.008}))
            if on_torus:
                d, _ = view_direction(robot, state, tool.name)
                out.append(
                    Shape(
                        f"{name}/view",
                        "lines",
                        COLORS["camera"],
                        {"segments": np.array([[where, where + 0.08 * d]]), "thickness": 0.003},
                    )
                )
        else:
            out.append(
                Shape(name, "sphere", COLORS["payload"], {"center": where, "radius": max(tool.size_m / 2, 0.005)})
            )
    return out


def finger_lines(robot: RobotSpec, state: TipState, finger_set: str, pressure_pa: float, held=None):
    """The axes of a finger set's two fingers, shape (2, n, 3) [m]: on the torus as the model
    bends them (``held``: a :class:`~vine_plan.models.contact.FingerShape` where an object
    blocks and deflects them); inflated on the outer wall (a brace) straight out from the wall;
    else None (stowed: limp on the tail or the wall)."""
    from vine_plan.models.contact import finger_set_pose
    from vine_plan.models.fingers import finger_of
    from vine_plan.models.membrane import tool_region

    tool = robot.tool(finger_set)
    theta = float(tool_toroid_angle(robot, tool, state.zeta_m))
    if 0.0 <= theta <= math.pi:
        bending_rad, pivot_rad = None, (0.0, 0.0)
        if held is not None:  # blocked by the object: never beyond the free shape of the pressure
            bending_rad = min(held.bending_rad, float(finger_of(robot, finger_set).bending(pressure_pa)))
            pivot_rad = held.pivot_rad
        return finger_set_pose(robot, state, finger_set, pressure_pa, 24, bending_rad, pivot_rad).centerlines_m
    offset = float(state.zeta_m) + tool.material_m
    if pressure_pa < 10 * KPA or tool_region(robot, state, offset, tool.azimuth_rad) != "wall":
        return None
    length = finger_of(robot, finger_set).length_m
    out = []
    for az in (tool.azimuth_rad, tool.azimuth_rad + math.pi):
        base = membrane_point(robot, state, offset, az)
        out_dir = np.array([base[0], base[1], 0.0])
        out_dir /= np.linalg.norm(out_dir) or 1.0
        out.append(base + np.linspace(0.0, length, 24)[:, None] * out_dir)
    return np.array(out)


@dataclass
class Thing:
    """An object, support or target in the scene, and when (if ever) it rides with the tip."""

    shape: Shape
    carried: tuple[float, float] | None = None
    """(from, to) [s]: while carried it moves with the tip; after ``to`` it stays where it was put."""


def object_shape(name: str, solid, opacity: float | None = None, color=COLORS["object"]) -> Shape:
    """A grasp object from its :class:`~vine_plan.plan.scene.Solid` (SI)."""
    c = np.asarray(solid.center_m, float)
    rot = np.asarray(solid.frame, float).T  # columns: the object's axes (e1 = its axis)
    if solid.shape == "sphere":
        return Shape(name, "sphere", color, {"center": c, "radius": solid.dims_m[0] / 2}, opacity)
    if solid.shape == "cylinder":
        d = {
            "center": c,
            "rotation": rotation_to(np.asarray(solid.axis, float)),
            "radius": solid.dims_m[0] / 2,
            "height": solid.dims_m[1],
        }
        return Shape(name, "cylinder", color, d, opacity)
    if solid.shape == "box":
        return Shape(
            name, "box", color, {"center": c, "rotation": rot, "size": np.asarray(solid.dims_m, float)}, opacity
        )
    if solid.shape == "solid":
        v, f = solid_mesh(solid)
        return Shape(name, "mesh", color, {"center": c, "vertices": v, "faces": f}, opacity)
    raise ValueError(f"no drawing for object shape {solid.shape!r}")  # a new shape is drawn here (docs/layout.md)


def object_shapes(name: str, solid, opacity: float | None = None, color=COLORS["object"]) -> list[Shape]:
    """An object as drawn: its solid; for an object from a mesh or a scan, the real surface (the mesh,
    or its points) with the fitted solid as a wireframe (``<name>_fit``)."""
    sample = getattr(solid, "surface", None)
    if sample is None:
        return [object_shape(name, solid, opacity, color)]
    c = np.asarray(solid.center_m, float)
    pts = np.asarray(sample.points_m, float)
    if sample.faces is not None:
        real = Shape(name, "mesh", color, {"center": c, "vertices": pts, "faces": np.asarray(sample.faces, np.uint32)},
                     opacity)  # fmt: skip
    else:
        real = Shape(name, "points", color, {"center": c, "points": pts, "size": 1.5 * MM}, opacity)
    v, f = solid_mesh(solid)
    fit = Shape(f"{name}_fit", "mesh", COLORS["fit"], {"center": c, "vertices": v, "faces": f, "wireframe": True})
    return [real, fit]


def solid_mesh(solid, rows: int = 25, cols: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """The surface of a ``solid`` (the fitted family, convex) as vertices and faces: a latitude-longitude
    grid of directions from its centre, each cast to the surface by bisection of the exact SDF."""
    from vine_plan.models.shapes import ShapeParams, sdf

    if solid.shape != "solid":  # the other shapes are drawn as the viewer's own primitives (object_shape)
        raise ValueError(f"solid_mesh draws the fitted family (shape 'solid'), not a {solid.shape!r}")
    l1, l2, l3, rho_cs, rho = solid.dims_m  # the plan reader holds a solid to its five dimensions
    axes = np.asarray(solid.frame, float)
    shape = ShapeParams(tuple(axes.ravel()), (l1 / 2, l2 / 2, l3 / 2), rho_cs, rho)
    lat = np.linspace(1e-3, math.pi - 1e-3, rows)
    lon = np.linspace(0.0, 2 * math.pi, cols, endpoint=False)
    th, ph = np.meshgrid(lat, lon, indexing="ij")
    d = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1).reshape(-1, 3)
    lo, hi = np.zeros(len(d)), np.full(len(d), 2.0 * (l1 + l2 + l3 + rho_cs + rho) + 1e-6)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        q = mid[:, None] * d
        inside = np.asarray(sdf(shape, q[:, 0], q[:, 1], q[:, 2], 0.0)) <= 0
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    return np.asarray(solid.center_m, float) + lo[:, None] * d, _grid_faces(rows, cols)


def closed_interval(spans: list[Span], step: int | None = None) -> tuple[float, float] | None:
    """When the fingers are on the object a grasp (of task ``step``, None outside a task) holds:
    from the start of their inflation on it to the end of the release."""
    start = end = None
    for sp in spans:
        if start is None and sp.kind == "inflate" and sp.step == step:
            start = sp.t0
        if start is not None and sp.kind == "release":
            end = sp.t1
    return None if start is None else (start, end if end is not None else math.inf)


def carried_interval(spans: list[Span], step: int | None = None) -> tuple[float, float] | None:
    """When the object a grasp (of task ``step``) holds is carried: from the end of the fingers'
    inflation on it to the start of the next release."""
    start = end = None
    for sp in spans:
        if sp.kind == "inflate" and sp.step == step:
            start = sp.t1
        if start is not None and end is None and sp.kind == "release":
            end = sp.t0
    return None if start is None else (start, end if end is not None else math.inf)


def moved(shape: Shape, offset: np.ndarray) -> Shape:
    """The same shape translated by ``offset`` [m]."""
    d = dict(shape.data)
    for key in ("center", "vertices", "points"):  # a mesh or a cloud moves with its centre
        if key in d:
            d[key] = np.asarray(d[key], float) + offset
    return Shape(shape.name, shape.kind, shape.color, d, shape.opacity)


def cylinder_mesh(d: dict, n: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder (``center``, ``rotation``, ``radius``, ``height`` along the rotation's z) as
    vertices and faces."""
    rot, c, r, h = np.asarray(d["rotation"], float), np.asarray(d["center"], float), d["radius"], d["height"]
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    ring = np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(n)])
    local = np.vstack([ring - [0, 0, h / 2], ring + np.array([0, 0, h / 2]), [[0, 0, -h / 2], [0, 0, h / 2]]])
    faces = []
    for j in range(n):
        k = (j + 1) % n
        faces += [(j, k, n + k), (j, n + k, n + j), (2 * n, k, j), (2 * n + 1, n + j, n + k)]
    return c + local @ rot.T, np.array(faces, dtype=np.uint32)


def box_mesh(d: dict) -> tuple[np.ndarray, np.ndarray]:
    """A box (``center``, ``rotation``, edge lengths ``size``) as vertices and faces."""
    rot, c, s = np.asarray(d["rotation"], float), np.asarray(d["center"], float), np.asarray(d["size"], float)
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]) * s
    faces = [
        (0, 1, 3),
        (0, 3, 2),
        (4, 6, 7),
        (4, 7, 5),
        (0, 4, 5),
        (0, 5, 1),
        (2, 3, 7),
        (2, 7, 6),
        (0, 2, 6),
        (0, 6, 4),
        (1, 5, 7),
        (1, 7, 3),
    ]
    return c + corners @ rot.T, np.array(faces, dtype=np.uint32)
