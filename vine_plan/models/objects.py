"""Objects to grasp: the object file (TOML, ``vine_plan.object/1``) and its grasp geometry.

Shapes: ``cylinder`` (``diameter_mm``, ``length_mm``, ``axis``), ``sphere``
(``diameter_mm``), ``box`` (``size_mm = [a, b, c]``, ``axis`` = direction of the first
edge, the second edge z × axis, normalized (x × axis for an axis near z), the third
completing a right-handed frame), ``solid`` (the whole family of :mod:`vine_plan.models.shapes`:
``size_mm`` of the core box, ``section_rounding_mm``, ``rounding_mm``; what ``object fit`` writes).
A box or a solid may give its frame as ``axes`` (three rows). Position is the
geometric centre in the robot base frame; the centre of mass may be offset from it.

Instead of a shape, ``mesh_file`` or ``points_file`` names a real surface: the solid is fitted to it
on load (:mod:`vine_plan.surface`, cached by the file's digest) and grasps are checked against it.

For grasp geometry the object's cross-section in the finger plane is taken as a circle
whose radius is the object's half-width along the fingers' lateral direction (its widest
section between the fingers): exact for spheres and for cylinders across the finger
plane, conservative otherwise (documented in ``docs/object_format.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vine_plan.errors import InvalidInputError, field_error
from vine_plan.schema import Table, load_toml
from vine_plan.units import GRAM, MM

OBJECT_SCHEMA = "vine_plan.object/1"
SHAPES = ("cylinder", "sphere", "box", "solid")
SHAPE_DIMS = {"cylinder": 2, "sphere": 1, "box": 3, "solid": 5}
"""How many dimensions each shape has (:attr:`ObjectSpec.dims_m`)."""


@dataclass(frozen=True)
class ObjectSpec:
    """An object to grasp, validated, in SI units."""

    name: str
    """Object name."""
    shape: str
    """``cylinder``, ``sphere``, ``box`` or ``solid``."""
    dims_m: tuple[float, ...]
    """Cylinder (diameter, length); sphere (diameter,); box (a, b, c); solid (the core box's a, b, c,
    the section rounding, the overall rounding) [m]."""
    mass_kg: float
    """Mass [kg]."""
    com_offset_m: tuple[float, float, float]
    """Centre of mass minus geometric centre, base frame [m], shape (3,)."""
    friction: float
    """Friction coefficient between fingertips and object [-]."""
    position_m: tuple[float, float, float]
    """Geometric centre in the base frame [m], shape (3,)."""
    axis: tuple[float, float, float]
    """Unit axis of a cylinder or first box edge, base frame, shape (3,)."""
    place_m: tuple[float, float, float] | None = None
    """Where to put the object's centre down, base frame [m], or None."""
    max_contact_force_n: float | None = None
    """Largest fingertip force allowed on a fragile object [N], or None."""
    source: str = ""
    """Where the object comes from (paper table, figure)."""
    expected: dict | None = None
    """Optional expected outcome (for benchmark problems)."""
    known_disagreement: dict | None = None
    """Expected keys the model is known not to meet, with the reason (``keys``, ``reason``):
    ``bench`` reports them as ``disagrees (known)``, never as a pass."""
    modes: tuple[str, ...] = ("enclosure", "fingertip")
    """Grasp modes the planner may use (an experiment may prescribe one)."""
    finger_sets: tuple[str, ...] | None = None
    """Finger sets the planner may use (None: every finger set of the robot)."""
    approach_roll_rad: float | None = None
    """Roll of the robot's base for this grasp [rad] (None: any roll the robot allows)."""
    axes: tuple[tuple[float, float, float], ...] | None = None
    """The object's frame e1, e2, e3 as rows, base frame (None: from ``axis`` by the file
    format's convention; set when the object is seen from a turned base)."""
    fit: dict | None = None
    """How the solid was fitted to a real surface (member, residuals, source file and its SHA-256; mm)."""
    surface: object = field(default=None, compare=False, repr=False)
    """The real surface (:class:`vine_plan.surface.check.Surface`, base frame) when the object comes
    from a mesh or a scan; grasps are checked against it."""

    def rolled(self, roll_rad: float) -> ObjectSpec:
        """The same world-fixed object seen from the robot's base turned by ``roll_rad`` about its
        z axis: every position and direction rotated by −roll_rad about z."""
        if roll_rad == 0.0:
            return self
        c, s = math.cos(roll_rad), math.sin(roll_rad)

        def rot(v):
            return None if v is None else (c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2])

        from dataclasses import replace

        surface = self.surface
        if surface is not None:
            turn = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
            surface = replace(surface, points_m=surface.points_m @ turn.T)
        return replace(
            self,
            surface=surface,
            position_m=rot(self.position_m),
            axis=rot(self.axis),
            axes=tuple(rot(tuple(float(x) for x in row)) for row in self.frame()),
            com_offset_m=rot(self.com_offset_m),
            place_m=rot(self.place_m),
        )

    @property
    def main_dimension_m(self) -> float:
        """The main dimension of paper Table S2 (diameter, or largest box edge) [m]."""
        if self.shape == "solid":
            return 2 * max(self.half_width_m(e) for e in self.frame())
        return self.dims_m[0] if self.shape != "box" else max(self.dims_m)

    def solid_params(self):
        """The solid in the base frame (:class:`~vine_plan.models.shapes.ShapeParams`, centred at its centre)."""
        from vine_plan.models.shapes import object_shape

        return object_shape(self, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))

    def frame(self) -> np.ndarray:
        """Object axes e1 (cylinder axis or first box edge), e2, e3 as rows, base frame."""
        if self.axes is not None:
            return np.asarray(self.axes, float)
        return frame_of_axis(self.axis)

    def dimensions_mm(self) -> dict:
        """The shape's dimensions by name for people (mm, 1e-4 mm): a box's ``size_mm`` and its
        ``edges`` (rows: at an approach roll the frame is the turned one, not the file
        convention's), a sphere's ``diameter_mm``, a cylinder's and its ``length_mm``."""
        if self.shape == "box":
            return {"size_mm": [round(d / MM, 4) for d in self.dims_m], "edges": np.round(self.frame(), 9).tolist()}
        if self.shape == "solid":
            return {
                "size_mm": [round(d / MM, 4) for d in self.dims_m[:3]],
                "section_rounding_mm": round(self.dims_m[3] / MM, 4),
                "rounding_mm": round(self.dims_m[4] / MM, 4),
                "edges": np.round(self.frame(), 9).tolist(),
            }
        out = {"diameter_mm": round(self.dims_m[0] / MM, 4)}
        if self.shape == "cylinder":
            out["length_mm"] = round(self.dims_m[1] / MM, 4)
        return out

    def circular_section(self, normal) -> bool:
        """Whether the section in the plane of ``normal`` through the centre is a circle."""
        if self.shape == "sphere":
            return True
        if self.shape == "solid":
            a1, a2, a3, rho_cs, _rho = self.dims_m
            if a1 == a2 == a3 == rho_cs == 0.0:
                return True
            return a2 == a3 == 0.0 and abs(float(np.dot(self.frame()[0], normal))) > 0.999
        return self.shape == "cylinder" and abs(float(np.dot(self.axis, normal))) > 0.999

    def half_width_m(self, direction) -> float:
        """Half the object's extent along a unit direction (support function) [m]."""
        d = np.asarray(direction, float)
        d = d / np.linalg.norm(d)
        if self.shape == "sphere":
            return self.dims_m[0] / 2
        if self.shape == "cylinder":
            c = abs(float(np.dot(d, self.axis)))
            return 0.5 * (c * self.dims_m[1] + math.sqrt(max(0.0, 1 - c * c)) * self.dims_m[0])
        if self.shape == "solid":
            from vine_plan.models.shapes import support

            return support(self.solid_params(), d)
        e = self.frame()
        return 0.5 * float(sum(abs(np.dot(d, e[i])) * self.dims_m[i] for i in range(3)))


GRASP_MODES = ("enclosure", "fingertip")
BIG_MM = 1e5
"""Bound on positions in an object file [mm] (100 m)."""
SIZE_MM = 5e3
"""Bound on an object's dimensions [mm]."""
_MODE = "(enclosure|fingertip)"
GRASP_EXPECTED: tuple[tuple[str, type], ...] = (
    ("feasible", bool),
    ("mode", str),
    ("finger_set", str),
    ("margin_n_(min|max)", float),
    (f"{_MODE}_reason", str),
    (f"[^/]+/{_MODE}", bool),
    (f"[^/]+/{_MODE}_reason", str),
    (f"[^/]+/{_MODE}_margin_n_(min|max)", float),
)
"""The expectations a grasp problem may state (checked by ``vine-plan bench``): whether it is
feasible, the chosen mode and set, per-mode reasons, and per candidate ``<finger set>/<mode>``."""


def frame_of_axis(axis) -> np.ndarray:
    """The axes (rows) of an object given only its first axis: e1 = axis, e2 ⟂ it and the
    vertical (or x when the axis is near vertical), e3 = e1 × e2."""
    a = np.asarray(axis, float)
    ref = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    b = np.cross(ref, a)
    b /= np.linalg.norm(b)
    return np.stack([a, b, np.cross(a, b)])


def parse_object(d: dict, where: str = "<object>") -> ObjectSpec:
    """Validate a parsed object table and build the ObjectSpec (fitting the solid to a ``mesh_file``
    or ``points_file`` when it names one)."""
    r = Table(d, where)
    r.string("schema", default=OBJECT_SCHEMA, choices=(OBJECT_SCHEMA,))
    name = r.string("name", default=Path(where).stem or "object", max_len=200)
    fitted = None
    surface_key = next((k for k in ("mesh_file", "points_file") if r.has(k)), None)
    if r.has("mesh_file") and r.has("points_file"):
        raise r.error("points_file", r.raw("points_file"), "give one surface: mesh_file or points_file, not both")
    size = {"lo": 0.0, "lo_open": True, "hi": SIZE_MM}
    axes = None
    if surface_key is not None:
        from vine_plan.surface.objects import fit_object

        for k in ("shape", "position_mm", "axis", "axes"):
            if r.has(k):
                raise r.error(k, r.raw(k), f"not with {surface_key}: the solid and its pose are fitted to the surface")
        fitted = fit_object(r, surface_key, where)
        shape, dims, pos, axes = "solid", fitted.dims_mm, fitted.position_mm, fitted.axes
        axis = axes[0]
    else:
        shape = r.string("shape", choices=SHAPES)
        if shape == "cylinder":
            dims = (r.number("diameter_mm", "mm", **size), r.number("length_mm", "mm", **size))
        elif shape == "sphere":
            dims = (r.number("diameter_mm", "mm", **size),)
        elif shape == "solid":
            core = {"lo": 0.0, "hi": SIZE_MM}
            dims = (*r.vector("size_mm", 3, "mm", **core), r.number("section_rounding_mm", "mm", **core),
                    r.number("rounding_mm", "mm", **core))  # fmt: skip
            if max(dims) <= 0.0:
                raise r.error("size_mm", list(dims[:3]), "a solid needs a size or a rounding above 0 mm")
        else:
            dims = r.vector("size_mm", 3, "mm", **size)
        pos = r.vector("position_mm", 3, "mm", lo=-BIG_MM, hi=BIG_MM)
        axes = r.frame("axes") if shape in ("box", "solid") else None
        if axes is not None and r.has("axis"):
            raise r.error("axis", r.raw("axis"), "give the frame once: axes (rows) or axis, not both")
        axis = axes[0] if axes is not None else r.vector("axis", 3, "-", lo=-1e3, hi=1e3, default=(0.0, 1.0, 0.0))
    n = math.sqrt(sum(a * a for a in axis))
    if n < 1e-9:
        raise r.error("axis", list(axis), "must be a non-zero direction")
    if fitted is not None and fitted.volume_m3 is not None and r.has("density_kg_m3"):
        if r.has("mass_g"):
            raise r.error("density_kg_m3", r.raw("density_kg_m3"), "give mass_g or density_kg_m3, not both")
        mass = r.number("density_kg_m3", "kg/m^3", lo=0, lo_open=True, hi=1e5) * fitted.volume_m3 / GRAM
    elif r.has("density_kg_m3"):
        raise r.error("density_kg_m3", r.raw("density_kg_m3"),
                      "needs a volume: a closed, manifold mesh_file (give mass_g instead)")  # fmt: skip
    else:
        mass = r.number("mass_g", "g", lo=0, lo_open=True, hi=1e6)
    friction = r.number("friction", "-", lo=0, lo_open=True, hi=10)
    com_default = (0.0, 0.0, 0.0) if fitted is None else fitted.com_offset_mm
    com = r.vector("com_offset_mm", 3, "mm", lo=-SIZE_MM, hi=SIZE_MM, default=com_default)
    place = r.vector("place_mm", 3, "mm", lo=-BIG_MM, hi=BIG_MM, default=None)
    fmax = r.number("max_contact_force_n", "N", lo=0, lo_open=True, hi=1e4, default=None)
    modes = r.strings("modes", min_len=1, max_len=len(GRASP_MODES), choices=GRASP_MODES, default=GRASP_MODES)
    roll = r.number("approach_roll_deg", "deg", lo=-180.0, hi=180.0, default=None)
    sets = r.strings("finger_sets", min_len=1, max_len=64, default=None)
    source = r.string("source", default="", empty=True)
    fit_info = fitted.info if fitted is not None else _fit_table(r)
    expected = r.expected("expected", GRASP_EXPECTED)
    known = r.known_disagreement(expected)
    r.finish()
    spec = ObjectSpec(
        name=name,
        shape=shape,
        dims_m=tuple(v * MM for v in dims),
        mass_kg=mass * GRAM,
        com_offset_m=tuple(v * MM for v in com),
        friction=friction,
        position_m=tuple(v * MM for v in pos),
        axis=tuple(a / n for a in axis),
        place_m=None if place is None else tuple(v * MM for v in place),
        max_contact_force_n=fmax,
        source=source,
        expected=expected,
        known_disagreement=known,
        modes=tuple(modes),
        approach_roll_rad=None if roll is None else math.radians(roll),
        finger_sets=sets,
        axes=axes,
        fit=fit_info,
        surface=None if fitted is None else fitted.surface,
    )
    _check_com_inside(spec, where)
    return spec


def _fit_table(r: Table) -> dict | None:
    """The ``fit`` table ``object fit`` writes (what the solid was fitted to: informative, kept as read)."""
    if not r.has("fit"):
        return None
    t = r.sub("fit")
    out = {k: t.raw(k) for k in t.keys()}
    bad = [k for k, v in out.items() if not isinstance(v, (str, int, float, bool))]
    if bad:
        raise t.error(bad[0], out[bad[0]], "the fit table holds numbers and strings only")
    return out


def _check_com_inside(obj: ObjectSpec, where: str) -> None:
    """A centre of mass outside the solid is a typo, not an object."""
    from vine_plan.models.shapes import object_shape, sdf

    shape = object_shape(obj, (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))  # finger frame (x, y, w) = base (x, z, -y)
    x, y, z = obj.com_offset_m
    if sdf(shape, x, z, -y, 0.0) > 1e-9:
        raise field_error(
            where,
            "com_offset_mm",
            [round(v / MM, 6) for v in obj.com_offset_m],
            "must lie inside the object (an offset from its geometric centre) [mm]",
        )


def load_object(path: str | Path) -> ObjectSpec:
    """Load and validate an object file."""
    return parse_object(load_toml(path, "object file"), str(path))


def check_object_outside_robot(obj: ObjectSpec, robot, start_tip_m, where: str = "") -> None:
    """Refuse an object whose centre lies behind the base plane or inside the robot's body at
    the start (the body cylinder from the base to the tip, or the tip torus)."""
    c = np.asarray(obj.position_m, float)
    prefix = f"{where}: " if where else ""
    shown = np.round(c / MM, 3).tolist()
    if c[2] <= 0:
        raise InvalidInputError(
            f"{prefix}position_mm = {shown}: the object must lie in front of the base plane (z > 0)"
        )
    tip = np.asarray(start_tip_m, float)
    t = float(np.dot(c, tip) / np.dot(tip, tip))
    dist = float(np.linalg.norm(c - min(max(t, 0.0), 1.0) * tip))
    if (t <= 1.0 and dist < robot.body_radius_m) or np.linalg.norm(c - tip) < robot.body_radius_m:
        raise InvalidInputError(
            f"{prefix}position_mm = {shown}: the object is inside the robot's body at the start (centre "
            f"{dist / MM:.1f} mm from the body, radius {robot.body_radius_m / MM:.1f} mm); place it beyond the tip"
        )
