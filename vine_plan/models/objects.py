"""Objects to grasp: the object file (TOML, ``vine_plan.object/1``) and its grasp geometry.

Shapes: ``cylinder`` (``diameter_mm``, ``length_mm``, ``axis``), ``sphere``
(``diameter_mm``), ``box`` (``size_mm = [a, b, c]``, ``axis`` = direction of the first
edge, the second edge z × axis, normalized (x × axis for an axis near z), the third
completing a right-handed frame). Position is the
geometric centre in the robot base frame; the centre of mass may be offset from it.

For grasp geometry the object's cross-section in the finger plane is taken as a circle
whose radius is the object's half-width along the fingers' lateral direction (its widest
section between the fingers): exact for spheres and for cylinders across the finger
plane, conservative otherwise (documented in ``docs/object_format.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vine_plan.errors import InvalidInputError, field_error, number_field
from vine_plan.io import read_toml
from vine_plan.units import GRAM, MM

OBJECT_SCHEMA = "vine_plan.object/1"
SHAPES = ("cylinder", "sphere", "box")


@dataclass(frozen=True)
class ObjectSpec:
    """An object to grasp, validated, in SI units."""

    name: str
    """Object name."""
    shape: str
    """``cylinder``, ``sphere`` or ``box``."""
    dims_m: tuple[float, ...]
    """Cylinder (diameter, length); sphere (diameter,); box (a, b, c) [m]."""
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
    modes: tuple[str, ...] = ("enclosure", "fingertip")
    """Grasp modes the planner may use (an experiment may prescribe one)."""
    finger_sets: tuple[str, ...] | None = None
    """Finger sets the planner may use (None: every finger set of the robot)."""
    approach_roll_rad: float | None = None
    """Roll of the robot's base for this grasp [rad] (None: any roll the robot allows)."""
    axes: tuple[tuple[float, float, float], ...] | None = None
    """The object's frame e1, e2, e3 as rows, base frame (None: from ``axis`` by the file
    format's convention; set when the object is seen from a turned base)."""

    def rolled(self, roll_rad: float) -> ObjectSpec:
        """The same world-fixed object seen from the robot's base turned by ``roll_rad`` about its
        z axis: every position and direction rotated by −roll_rad about z."""
        if roll_rad == 0.0:
            return self
        c, s = math.cos(roll_rad), math.sin(roll_rad)

        def rot(v):
            return None if v is None else (c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2])

        from dataclasses import replace

        return replace(
            self,
            position_m=rot(self.position_m),
            axis=rot(self.axis),
            axes=tuple(rot(tuple(float(x) for x in row)) for row in self.frame()),
            com_offset_m=rot(self.com_offset_m),
            place_m=rot(self.place_m),
        )

    @property
    def main_dimension_m(self) -> float:
        """The main dimension of paper Table S2 (diameter, or largest box edge) [m]."""
        return self.dims_m[0] if self.shape != "box" else max(self.dims_m)

    @property
    def bounding_radius_m(self) -> float:
        """Radius of a sphere around the geometric centre that contains the object [m]."""
        if self.shape == "sphere":
            return self.dims_m[0] / 2
        if self.shape == "cylinder":
            return math.hypot(self.dims_m[0] / 2, self.dims_m[1] / 2)
        return 0.5 * math.sqrt(sum(d * d for d in self.dims_m))

    def frame(self) -> np.ndarray:
        """Object axes e1 (cylinder axis or first box edge), e2, e3 as rows, base frame."""
        if self.axes is not None:
            return np.asarray(self.axes, float)
        a = np.asarray(self.axis, float)
        ref = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        b = np.cross(ref, a)
        b /= np.linalg.norm(b)
        return np.stack([a, b, np.cross(a, b)])

    def half_width_m(self, direction) -> float:
        """Half the object's extent along a unit direction (support function) [m]."""
        d = np.asarray(direction, float)
        d = d / np.linalg.norm(d)
        if self.shape == "sphere":
            return self.dims_m[0] / 2
        if self.shape == "cylinder":
            c = abs(float(np.dot(d, self.axis)))
            return 0.5 * (c * self.dims_m[1] + math.sqrt(max(0.0, 1 - c * c)) * self.dims_m[0])
        e = self.frame()
        return 0.5 * float(sum(abs(np.dot(d, e[i])) * self.dims_m[i] for i in range(3)))


def _vec(raw, where, field, n=3, unit="mm", nonzero=False):
    if (
        not isinstance(raw, list)
        or len(raw) != n
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in raw)
    ):
        raise field_error(where, field, raw, f"must be a list of {n} finite numbers [{unit}]")
    if nonzero and math.hypot(*raw) == 0:
        raise field_error(where, field, raw, "must be a non-zero direction")
    return tuple(float(v) for v in raw)


def _num(d, key, where, unit, *, positive=True, default=...):
    return number_field(d, key, where, unit, lo=0.0, lo_open=positive, default=default)


ALLOWED = {
    "schema",
    "name",
    "shape",
    "diameter_mm",
    "length_mm",
    "size_mm",
    "mass_g",
    "com_offset_mm",
    "friction",
    "position_mm",
    "axis",
    "place_mm",
    "max_contact_force_n",
    "source",
    "expected",
    "modes",
    "finger_sets",
    "approach_roll_deg",
}
GRASP_MODES = ("enclosure", "fingertip")


def parse_object(d: dict, where: str = "<object>") -> ObjectSpec:
    """Validate a parsed object table and build the ObjectSpec."""
    unknown = sorted(set(d) - ALLOWED)
    if unknown:
        raise field_error(where, unknown[0], d[unknown[0]], f"unknown field; allowed: {', '.join(sorted(ALLOWED))}")
    if d.get("schema", OBJECT_SCHEMA) != OBJECT_SCHEMA:
        raise field_error(where, "schema", d.get("schema"), f"must be {OBJECT_SCHEMA!r}")
    name = d.get("name", Path(where).stem)
    shape = d.get("shape")
    if shape not in SHAPES:
        raise field_error(where, "shape", shape, f"must be one of {', '.join(SHAPES)}")
    if shape == "cylinder":
        dims = (_num(d, "diameter_mm", where, "mm"), _num(d, "length_mm", where, "mm"))
    elif shape == "sphere":
        dims = (_num(d, "diameter_mm", where, "mm"),)
    else:
        dims = _vec(d.get("size_mm"), where, "size_mm")
        if min(dims) <= 0:
            raise field_error(where, "size_mm", list(dims), "every edge must be > 0 [mm]")
    mass = _num(d, "mass_g", where, "g")
    friction = _num(d, "friction", where, "-")
    com = _vec(d.get("com_offset_mm", [0, 0, 0]), where, "com_offset_mm")
    pos = _vec(d.get("position_mm"), where, "position_mm")
    axis = _vec(d.get("axis", [0, 1, 0]), where, "axis", unit="-", nonzero=True)
    n = math.sqrt(sum(a * a for a in axis))
    place = _vec(d["place_mm"], where, "place_mm") if "place_mm" in d else None
    fmax = _num(d, "max_contact_force_n", where, "N", default=None)
    modes = d.get("modes", list(GRASP_MODES))
    if (
        not isinstance(modes, list)
        or not modes
        or any(m not in GRASP_MODES for m in modes)
        or len(set(modes)) < len(modes)
    ):
        raise field_error(
            where, "modes", modes, f"must be a non-empty list of distinct modes from {', '.join(GRASP_MODES)}"
        )
    roll = number_field(d, "approach_roll_deg", where, "deg", lo=-180.0, hi=180.0, default=None)
    sets = d.get("finger_sets")
    if sets is not None and (
        not isinstance(sets, list)
        or not sets
        or not all(isinstance(x, str) and x for x in sets)
        or len(set(sets)) < len(sets)
    ):
        raise field_error(where, "finger_sets", sets, "must be a non-empty list of distinct finger set names")
    spec = ObjectSpec(
        name=str(name),
        shape=shape,
        dims_m=tuple(v * MM for v in dims),
        mass_kg=mass * GRAM,
        com_offset_m=tuple(v * MM for v in com),
        friction=friction,
        position_m=tuple(v * MM for v in pos),
        axis=tuple(a / n for a in axis),
        place_m=None if place is None else tuple(v * MM for v in place),
        max_contact_force_n=fmax,
        source=str(d.get("source", "")),
        expected=dict(d["expected"]) if isinstance(d.get("expected"), dict) else None,
        modes=tuple(modes),
        approach_roll_rad=None if roll is None else math.radians(roll),
        finger_sets=None if sets is None else tuple(sets),
    )
    _check_com_inside(spec, where)
    return spec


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
    return parse_object(read_toml(path, "object file"), str(path))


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
