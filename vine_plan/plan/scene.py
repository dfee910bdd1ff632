"""A plan's scene: what it acts on, typed and in SI (issue 24).

The viewer and the figures draw a plan from its scene alone: the objects it grasps (their
solid and the task step that grasps each), the chosen grasp's finger pose and approach roll,
the supports a task braces on, its place targets, and a delivery's targets and order.
``scene_to_dict`` and ``scene_from_table`` are its file form (mm and degrees), the only
conversions; a plan file of schema 1 has no scene, and :mod:`vine_plan.plan.v1` derives one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vine_plan.schema import Table
from vine_plan.units import DEG, MM

BIG_MM = 1e5
"""Bound on any position or size in a scene [mm]."""
MAX_ITEMS = 10_000
"""Most objects, supports, places or targets in one scene."""


SURFACE_FACES = 6000
"""A mesh up to this many triangles goes into a plan's scene whole; a larger one, or a scan, as points."""
SURFACE_POINTS = 2000
"""Points of a scan (or of a large mesh) a plan's scene keeps for drawing."""


@dataclass(frozen=True)
class SurfaceSample:
    """The real surface of an object from a mesh or a scan, as a plan keeps it for drawing."""

    kind: str
    """``mesh`` (vertices and faces) or ``points``."""
    points_m: tuple[tuple[float, float, float], ...]
    """Vertices or points, base frame [m]."""
    faces: tuple[tuple[int, int, int], ...] | None
    source: str
    """The file it was read from."""

    @classmethod
    def of(cls, surface) -> SurfaceSample:
        """What a plan keeps of a :class:`vine_plan.surface.check.Surface` (1 µm resolution)."""
        small = surface.faces is not None and len(surface.faces) <= SURFACE_FACES
        pts = surface.points_m if small else surface.display_points(SURFACE_POINTS)
        rows = tuple(tuple(float(v) for v in row) for row in np.round(np.asarray(pts, float), 6))
        faces = tuple(tuple(int(i) for i in f) for f in surface.faces) if small else None
        return cls("mesh" if small else "points", rows, faces, surface.source)


@dataclass(frozen=True)
class Solid:
    """A posed solid: its shape, centre, axes and dimensions (as :class:`ObjectSpec` gives them)."""

    shape: str
    """The object's shape name (``sphere``, ``cylinder``, ``box``, …)."""
    center_m: tuple[float, float, float]
    """Geometric centre, base frame [m]."""
    axis: tuple[float, float, float]
    """Unit axis (cylinder axis or first box edge), base frame."""
    dims_m: tuple[float, ...]
    """The shape's dimensions as :attr:`ObjectSpec.dims_m` orders them [m]."""
    frame: tuple[tuple[float, float, float], ...]
    """The object's axes as rows (e1 = axis, e2, e3), base frame."""
    surface: SurfaceSample | None = None
    """The real surface the solid was fitted to (an object from a mesh or a scan), else None."""

    @classmethod
    def of(cls, obj) -> Solid:
        """The solid of an :class:`~vine_plan.models.objects.ObjectSpec` where it stands."""
        return cls(
            obj.shape,
            tuple(float(v) for v in obj.position_m),
            tuple(float(v) for v in obj.axis),
            tuple(float(v) for v in obj.dims_m),
            tuple(tuple(float(v) for v in row) for row in np.asarray(obj.frame(), float)),
            None if obj.surface is None else SurfaceSample.of(obj.surface),
        )


@dataclass(frozen=True)
class SceneObject:
    """An object the plan grasps."""

    name: str
    solid: Solid
    """Where it stands before the grasp."""
    step: int | None = None
    """The task step (1-based) that grasps it; None for a grasp plan's object."""


@dataclass(frozen=True)
class FingerPose:
    """The chosen grasp's fingers: the set and its bending on the object."""

    finger_set: str
    bending_rad: float
    """Bending angle of the inflated fingers on the object [rad]."""
    pivots_rad: tuple[float, float]
    """Pivot rotation of each finger at its base (right, left) [rad]."""


@dataclass(frozen=True)
class Support:
    """A support a task braces a finger set on."""

    step: int
    """The brace step (1-based)."""
    distance_m: float
    """Its distance from the base along the body [m]."""


@dataclass(frozen=True)
class Place:
    """Where a task puts its held object down."""

    step: int
    """The place step (1-based)."""
    point_m: tuple[float, float, float]
    """The object's centre there, base frame [m]."""


@dataclass(frozen=True)
class SceneTarget:
    """A delivery target."""

    name: str
    tip_m: tuple[float, float, float]
    """Tip position to deliver at, base frame [m]."""
    tolerance_m: float
    """Allowed tip error [m]."""


@dataclass(frozen=True)
class Scene:
    """What a plan acts on (every part optional)."""

    objects: tuple[SceneObject, ...] = ()
    fingers: FingerPose | None = None
    """The grasp plan's chosen finger pose, or None."""
    approach_roll_rad: float = 0.0
    """The base roll of a grasp's approach [rad]."""
    supports: tuple[Support, ...] = ()
    places: tuple[Place, ...] = ()
    targets: tuple[SceneTarget, ...] = ()
    order: tuple[str, ...] = ()
    """The delivery order (target names)."""


# --------------------------------------------------------------------------------------
# File form: mm and degrees.


def _mm(v) -> list[float]:
    return np.round(np.asarray(v, float) / MM, 6).tolist()


def _solid_dict(s: Solid) -> dict:
    out = {
        "shape": s.shape,
        "center_mm": _mm(s.center_m),
        "axis": np.round(np.asarray(s.axis, float), 12).tolist(),
        "dims_mm": _mm(s.dims_m),
        "frame": np.round(np.asarray(s.frame, float), 12).tolist(),
    }
    if s.surface is not None:
        out["surface"] = {"kind": s.surface.kind, "source_file": s.surface.source,
                          "points_mm": np.round(np.asarray(s.surface.points_m) / MM, 3).tolist()}  # fmt: skip
        if s.surface.faces is not None:
            out["surface"]["faces"] = [list(f) for f in s.surface.faces]
    return out


def _surface(t: Table) -> SurfaceSample:
    kind = t.string("kind", choices=("mesh", "points"))
    source = t.string("source_file", max_len=4096, empty=True)
    pts = t.matrix("points_mm", 3, "mm", -BIG_MM, BIG_MM)
    faces = None
    if kind == "mesh":
        rows = t.matrix("faces", 3, "index", 0, len(pts) - 1, integer=True)
        faces = tuple(tuple(int(i) for i in row) for row in rows)
    t.finish()
    return SurfaceSample(kind, tuple(tuple(float(v) * MM for v in row) for row in pts), faces, source)


def scene_to_dict(s: Scene) -> dict:
    """The scene's file form (only the parts it has)."""
    out: dict = {}
    if s.objects:
        out["objects"] = [
            {"name": o.name, "solid": _solid_dict(o.solid), **({} if o.step is None else {"step": o.step})}
            for o in s.objects
        ]
    if s.fingers is not None:
        out["fingers"] = {
            "finger_set": s.fingers.finger_set,
            "bending_deg": round(s.fingers.bending_rad / DEG, 9),
            "pivot_deg": [round(p / DEG, 9) for p in s.fingers.pivots_rad],
        }
    if s.approach_roll_rad:
        out["approach_roll_deg"] = round(s.approach_roll_rad / DEG, 9)
    if s.supports:
        out["supports"] = [{"step": p.step, "distance_mm": round(p.distance_m / MM, 6)} for p in s.supports]
    if s.places:
        out["places"] = [{"step": p.step, "point_mm": _mm(p.point_m)} for p in s.places]
    if s.targets:
        out["targets"] = [
            {"name": t.name, "tip_mm": _mm(t.tip_m), "tolerance_mm": round(t.tolerance_m / MM, 6)} for t in s.targets
        ]
    if s.order:
        out["order"] = list(s.order)
    return out


def _point(t: Table, key: str) -> tuple[float, float, float]:
    return tuple(v * MM for v in t.vector(key, 3, "mm", lo=-BIG_MM, hi=BIG_MM))


def _unit(t: Table, key: str) -> np.ndarray:
    v = np.asarray(t.vector(key, 3, "unit vector", lo=-1.0, hi=1.0), float)
    if abs(np.linalg.norm(v) - 1.0) > 1e-6:
        raise t.error(key, v.tolist(), "must be a unit vector")
    return v


def _solid(t: Table) -> Solid:
    from vine_plan.models.objects import SHAPE_DIMS, SHAPES

    shape = t.string("shape", choices=SHAPES)
    center = _point(t, "center_mm")
    axis = tuple(float(v) for v in _unit(t, "axis"))
    n = SHAPE_DIMS[shape]
    open_ = shape != "solid"  # a solid's core may be empty (a sphere fitted as a solid)
    dims = tuple(v * MM for v in t.numbers("dims_mm", "mm", min_len=n, max_len=n, lo=0.0, lo_open=open_, hi=BIG_MM))
    rows = t.raw("frame")
    if not isinstance(rows, list) or len(rows) != 3:
        raise t.error("frame", rows, "must be 3 rows of 3 numbers (the object's axes)")
    frame = []
    for i, row in enumerate(rows):
        ok = isinstance(row, list) and len(row) == 3
        ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) and abs(x) <= 1.0 + 1e-9 for x in row)
        if not ok or abs(float(np.linalg.norm(row)) - 1.0) > 1e-6:
            raise t.error(f"frame[{i}]", row, "must be a unit vector of 3 numbers")
        frame.append(tuple(float(x) for x in row))
    f = np.asarray(frame)
    if not np.allclose(f @ f.T, np.eye(3), atol=1e-6) or np.linalg.det(f) < 0:
        raise t.error("frame", f.tolist(), "must be a right-handed orthonormal frame (rows: the object's axes)")
    if not np.allclose(f[0], axis, atol=1e-6):
        raise t.error("frame[0]", f[0].tolist(), f"must be the axis {list(axis)}")
    surface = _surface(t.sub("surface")) if t.has("surface") else None
    t.finish()
    return Solid(shape, center, axis, dims, tuple(frame), surface)


def _step(t: Table, key: str = "step") -> int:
    return t.integer(key, lo=1, hi=1_000_000)


def check_scene(t: Table, scene: Scene, steps: dict[int, str]) -> None:
    """A scene's references hold: each object is grasped by a grasp step of the plan, each
    support by a brace step, each place by a place step (``steps``: index → kind of the plan's
    task steps); the delivery order names its targets, each once."""
    for key, items, kind in (
        ("objects", scene.objects, "grasp"),
        ("supports", scene.supports, "brace"),
        ("places", scene.places, "place"),
    ):
        for i, it in enumerate(items):
            if it.step is not None and steps.get(it.step) != kind:
                raise t.error(f"{key}[{i}].step", it.step, f"must be a {kind} step of the plan's segments")
    names = [x.name for x in scene.targets]
    if len(set(names)) != len(names):
        raise t.error("targets", names, "must have distinct names")
    if len(set(scene.order)) != len(scene.order) or not set(scene.order) <= set(names):
        raise t.error("order", list(scene.order), f"must name distinct targets of the scene: {names}")


def scene_from_table(t: Table) -> Scene:
    """Read a scene's file form strictly."""
    objects = []
    for o in t.tables("objects", min_len=0, max_len=MAX_ITEMS, required=False):
        name = o.string("name", max_len=200)
        solid = _solid(o.sub("solid"))
        step = _step(o) if o.has("step") else None
        o.finish()
        objects.append(SceneObject(name, solid, step))
    fingers = None
    if t.has("fingers"):
        f = t.sub("fingers")
        piv = f.numbers("pivot_deg", "deg", min_len=2, max_len=2, lo=-360.0, hi=360.0)
        fingers = FingerPose(
            f.string("finger_set", max_len=200),
            f.number("bending_deg", "deg", lo=-360.0, hi=360.0) * DEG,
            (piv[0] * DEG, piv[1] * DEG),
        )
        f.finish()
    roll = t.number("approach_roll_deg", "deg", lo=-360.0, hi=360.0, default=0.0) * DEG
    supports = []
    for p in t.tables("supports", min_len=0, max_len=MAX_ITEMS, required=False):
        supports.append(Support(_step(p), p.number("distance_mm", "mm", lo=0.0, hi=BIG_MM) * MM))
        p.finish()
    places = []
    for p in t.tables("places", min_len=0, max_len=MAX_ITEMS, required=False):
        places.append(Place(_step(p), _point(p, "point_mm")))
        p.finish()
    targets = []
    for p in t.tables("targets", min_len=0, max_len=MAX_ITEMS, required=False):
        name = p.string("name", max_len=200)
        targets.append(SceneTarget(name, _point(p, "tip_mm"), p.number("tolerance_mm", "mm", lo=0.0, hi=BIG_MM) * MM))
        p.finish()
    order = tuple(t.strings("order", min_len=0, max_len=MAX_ITEMS)) if t.has("order") else ()
    t.finish()
    return Scene(tuple(objects), fingers, roll, tuple(supports), tuple(places), tuple(targets), order)
