"""RobotSpec: the description of one wall-retraction vine robot, loaded from TOML.

The file format is documented in ``docs/robot_format.md``; the paper's prototype ships as
``vine_plan/robots/prototype.toml``. Every number may be written plain or as an inline
table ``{ value = …, source = "…" }``; sources are kept and shown by ``robot show``.
Loading validates every field and raises :class:`InvalidInputError` with one line naming
the file, the field, the value and what is allowed.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from vine_plan.errors import InvalidInputError, field_error
from vine_plan.io import parse_toml, read_toml
from vine_plan.units import DEG, GRAM, KPA, MM

AXES = ("tail", "w1", "w2", "w3", "w4")
"""Axis order everywhere: the tail spool, then wall rollers 1–4."""

ROBOT_SCHEMA = "vine_plan.robot/1"
TOOL_KINDS = ("finger_set", "camera", "payload")
FINGER_DIR = "data/fingers"


@dataclass(frozen=True)
class PressureChannel:
    """One regulated pressure channel."""

    name: str
    """Channel name, e.g. ``body``, ``finger_a``."""
    min_pa: float
    """Lowest commandable pressure [Pa]."""
    max_pa: float
    """Highest commandable pressure [Pa]."""
    rate_pa_s: float
    """Regulator slew rate [Pa/s]."""


@dataclass(frozen=True)
class CanopenSpec:
    """How the robot sits on its CAN bus (EPOS2 drives and a CiA 401 analog I/O node)."""

    axis_node_ids: tuple[int, ...] = (1, 2, 3, 4, 5)
    """Node IDs of the drives, axis order tail, w1..w4."""
    io_node_id: int = 6
    """Node ID of the analog I/O node for the pressure regulators."""
    heartbeat_ms: int = 100
    """Producer heartbeat time written to every node [ms]."""
    analog_output_index: int = 0x6411
    """CiA 401 analog output object (16-bit) for pressure setpoints."""
    analog_input_index: int = 0x6401
    """CiA 401 analog input object (16-bit) for measured pressures."""
    pressure_subindex: tuple[tuple[str, int], ...] = (("body", 1), ("finger_a", 2), ("finger_b", 3))
    """Subindex of each pressure channel in those objects."""
    analog_counts_per_kpa: float = 100.0
    """Analog scaling [counts/kPa]."""


@dataclass(frozen=True)
class Tool:
    """A tool mounted on the membrane: finger set, camera or payload slot."""

    kind: str
    """One of ``finger_set``, ``camera``, ``payload``."""
    name: str
    """Unique name within the robot."""
    azimuth_rad: float
    """Azimuth of the tool around the body axis [rad] (a finger set's first finger)."""
    material_m: float
    """Material position relative to the membrane reference mark [m]; + toward the wall."""
    design: str = ""
    """Finger design: a built-in name or a finger file path (finger sets only)."""
    pressure_channel: str = ""
    """Pressure channel driving the finger set (finger sets only)."""
    fov_rad: float = 0.0
    """Camera field of view [rad] (cameras only)."""
    mass_kg: float = 0.0
    """Payload mass [kg] (payloads only)."""
    size_m: float = 0.0
    """Payload size that must pass the lumen [m] (payloads only)."""
    anchor_offset_rad: float = 0.0
    """Inward offset of the finger base set by its anchor strings [rad] (finger sets only)."""


@dataclass(frozen=True)
class RobotSpec:
    """A validated robot description, in SI units. Build it with :func:`load_robot`."""

    name: str
    """Human-readable robot name."""
    body_radius_m: float
    """Inflated body radius R_body [m]."""
    deployable_length_m: float
    """Longest body length the membrane allows [m]."""
    min_length_m: float
    """Shortest body length [m]."""
    max_bend_rad: float
    """Largest angle between the tip direction and the base axis [rad]."""
    areal_density_kg_m2: float
    """Membrane areal density [kg/m^2]."""
    eversion_threshold_pa: float
    """Body pressure below which the membrane goes slack [Pa]."""
    spool_stock_m: float
    """Membrane stored on the tail spool at home [m]."""
    reservoir_capacity_m: float
    """Capacity of the pleated wall reservoir, per wall [m]."""
    reservoir_home_m: float
    """Wall reservoir content at home [m]."""
    tail_anchor_m: tuple[float, float, float]
    """Tail anchor T in the base frame [m], shape (3,)."""
    spool_diameter_m: float
    """Effective tail-spool diameter [m]."""
    roller_diameter_m: float
    """Effective wall-roller diameter [m]."""
    counts_per_rev: int
    """Encoder counts per motor revolution, after quadrature [counts]."""
    gear_ratio: float
    """Gear reduction between motor and spool/roller [-]."""
    velocity_m_s: tuple[float, ...]
    """Per-axis velocity limit [m/s], shape (5,)."""
    acceleration_m_s2: tuple[float, ...]
    """Per-axis acceleration limit [m/s^2], shape (5,)."""
    jerk_m_s3: tuple[float, ...]
    """Per-axis jerk limit [m/s^3], shape (5,)."""
    wrap_angle_rad: float
    """Membrane wrap angle on each active roller [rad]."""
    roller_traction_n: float
    """Roller traction P_WR * A_contact [N]."""
    roller_friction: float
    """Roller–membrane friction coefficient [-]."""
    pressure: dict[str, PressureChannel]
    """Pressure channels by name; ``body`` is always present."""
    home_tip_m: tuple[float, float, float]
    """Tip position at home [m], shape (3,)."""
    home_zeta_m: float
    """Offset of the membrane reference mark from the distal point at home [m]."""
    tools: tuple[Tool, ...]
    """Tools mounted on the membrane."""
    collapse_knockdown: float = 1.0
    """Knock-down factor on the wrinkling moment ½πPr³ [-] (calibrated, see the robot file)."""
    contact_patch_m: float = 0.005
    """Radius of a fingertip's soft contact patch [m]."""
    coupling_file: str = "builtin"
    """Finger–body coupling data (stiffness, pull-out): ``builtin`` or a file path."""
    gravity_dir: tuple[float, float, float] = (0.0, -1.0, 0.0)
    """Unit direction of gravity in the base frame (default: body growing horizontally)."""
    rolls_rad: tuple[float, ...] = (0.0,)
    """Rolls of the base about its axis a grasp may be approached at [rad] (the mounting can be
    turned; gravity in the base frame turns the other way). 0 = as mounted."""

    def gravity_at_roll(self, roll_rad: float) -> tuple[float, float, float]:
        """Gravity in the base frame with the base rolled by ``roll_rad`` about its z axis."""
        c, s = math.cos(roll_rad), math.sin(roll_rad)
        gx, gy, gz = self.gravity_dir
        return (c * gx + s * gy, -s * gx + c * gy, gz)

    canopen: CanopenSpec = field(default_factory=CanopenSpec)
    """CAN bus layout of the drives and the I/O node."""
    sources: dict[str, str] = field(default_factory=dict, compare=False)
    """Where each value comes from, keyed by field path (paper section or assumption)."""
    source_file: str = field(default="", compare=False)
    """The file this description was loaded from."""

    @property
    def torus_radius_m(self) -> float:
        """Radius of the half-torus cross-section, R_body / 2 [m] (paper S5.1)."""
        return self.body_radius_m / 2.0

    @property
    def torus_length_m(self) -> float:
        """Arc length of the half-torus fold, pi * R_torus [m] (paper S5.1)."""
        return math.pi * self.torus_radius_m

    @cached_property
    def counts_per_m(self) -> np.ndarray:
        """Encoder counts per metre of membrane per axis [counts/m], shape (5,) (paper S24)."""
        per_rev = self.counts_per_rev * self.gear_ratio
        tail = per_rev / (math.pi * self.spool_diameter_m)
        wall = per_rev / (math.pi * self.roller_diameter_m)
        return np.array([tail, wall, wall, wall, wall])

    def tool(self, name: str) -> Tool:
        """The tool called ``name``; the error lists the valid names."""
        for t in self.tools:
            if t.name == name:
                return t
        names = ", ".join(t.name for t in self.tools) or "none"
        raise InvalidInputError(f"tool {name!r} is not on robot {self.name!r}: known tools are {names}")

    def tools_of(self, kind: str) -> tuple[Tool, ...]:
        """Tools of one kind, in file order."""
        return tuple(t for t in self.tools if t.kind == kind)

    def to_dict(self) -> dict[str, Any]:
        """The resolved description at the edges' units (mm, kPa, deg), for JSON."""

        def mm(v):
            return [round(x / MM, 9) for x in v] if isinstance(v, tuple) else round(v / MM, 9)

        tools = []
        for t in self.tools:
            d: dict[str, Any] = {
                "kind": t.kind,
                "name": t.name,
                "azimuth_deg": round(t.azimuth_rad / DEG, 9),
                "material_mm": mm(t.material_m),
            }
            if t.kind == "finger_set":
                d.update(
                    design=t.design,
                    pressure_channel=t.pressure_channel,
                    anchor_offset_deg=round(t.anchor_offset_rad / DEG, 9),
                )
            elif t.kind == "camera":
                d.update(fov_deg=round(t.fov_rad / DEG, 9))
            else:
                d.update(mass_g=round(t.mass_kg / GRAM, 9), size_mm=mm(t.size_m))
            tools.append(d)
        return {
            "name": self.name,
            "hash": self.hash,
            "source_file": self.source_file,
            "body_radius_mm": mm(self.body_radius_m),
            "torus_radius_mm": mm(self.torus_radius_m),
            "deployable_length_mm": mm(self.deployable_length_m),
            "min_length_mm": mm(self.min_length_m),
            "max_bend_deg": round(self.max_bend_rad / DEG, 9),
            "areal_density_g_m2": round(self.areal_density_kg_m2 / GRAM, 9),
            "eversion_threshold_kpa": self.eversion_threshold_pa / KPA,
            "spool_stock_mm": mm(self.spool_stock_m),
            "reservoir_capacity_mm": mm(self.reservoir_capacity_m),
            "reservoir_home_mm": mm(self.reservoir_home_m),
            "tail_anchor_mm": mm(self.tail_anchor_m),
            "spool_diameter_mm": mm(self.spool_diameter_m),
            "roller_diameter_mm": mm(self.roller_diameter_m),
            "counts_per_rev": self.counts_per_rev,
            "gear_ratio": self.gear_ratio,
            "counts_per_m": dict(zip(AXES, [round(float(c), 3) for c in self.counts_per_m], strict=True)),
            "velocity_mm_s": mm(self.velocity_m_s),
            "acceleration_mm_s2": mm(self.acceleration_m_s2),
            "jerk_mm_s3": mm(self.jerk_m_s3),
            "wrap_angle_deg": round(self.wrap_angle_rad / DEG, 9),
            "roller_traction_n": self.roller_traction_n,
            "roller_friction": self.roller_friction,
            "pressure": {
                k: {"min_kpa": c.min_pa / KPA, "max_kpa": c.max_pa / KPA, "rate_kpa_s": c.rate_pa_s / KPA}
                for k, c in self.pressure.items()
            },
            "home": {"tip_mm": mm(self.home_tip_m), "zeta_mm": mm(self.home_zeta_m)},
            "tools": tools,
            "collapse_knockdown": self.collapse_knockdown,
            "contact_patch_mm": mm(self.contact_patch_m),
            "coupling_file": self.coupling_file,
            "gravity_dir": list(self.gravity_dir),
            "roll_deg": [round(r / DEG, 9) for r in self.rolls_rad],
            "canopen": {
                "axis_node_ids": list(self.canopen.axis_node_ids),
                "io_node_id": self.canopen.io_node_id,
                "heartbeat_ms": self.canopen.heartbeat_ms,
                "analog_output_index": f"0x{self.canopen.analog_output_index:04X}",
                "analog_input_index": f"0x{self.canopen.analog_input_index:04X}",
                "pressure_subindex": dict(self.canopen.pressure_subindex),
                "analog_counts_per_kpa": self.canopen.analog_counts_per_kpa,
            },
            "sources": dict(self.sources),
        }

    @cached_property
    def hash(self) -> str:
        """Content hash of the physical description (not its sources or file name) [hex]."""
        d = self.to_dict_physical()
        blob = json.dumps(d, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def to_dict_physical(self) -> dict[str, Any]:
        """The SI fields that define the robot's behaviour, for hashing."""
        out: dict[str, Any] = {}
        for k, v in self.__dict__.items():
            if k in ("sources", "source_file", "hash", "counts_per_m"):
                continue
            if k == "pressure":
                v = {n: c.__dict__ for n, c in sorted(v.items())}
            elif k == "tools":
                v = [t.__dict__ for t in v]
            elif k == "canopen":
                continue  # the bus layout does not change what a plan does
            out[k] = v
        return out


class _Reader:
    """Walks a parsed TOML table, recording sources and naming the file and field on error."""

    def __init__(self, data: dict, where: str, path: str = "", sources: dict | None = None) -> None:
        self.data = data
        self.where = where
        self.path = path
        self.sources = {} if sources is None else sources
        self.used: set[str] = set()

    def _name(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def sub(self, key: str, required: bool = True) -> _Reader:
        raw = self.data.get(key)
        self.used.add(key)
        if raw is None:
            if required:
                raise field_error(self.where, self._name(key), None, "missing table: add it")
            raw = {}
        if not isinstance(raw, dict):
            raise field_error(self.where, self._name(key), raw, "must be a table")
        return _Reader(raw, self.where, self._name(key), self.sources)

    def _raw(self, key: str, default: Any = ...) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is ...:
                raise field_error(self.where, self._name(key), None, "missing: this field is required")
            return default
        raw = self.data[key]
        if isinstance(raw, dict):
            unknown = set(raw) - {"value", "source"}
            if unknown or "value" not in raw:
                raise field_error(self.where, self._name(key), raw, 'must be a value or { value = …, source = "…" }')
            if "source" in raw:
                self.sources[self._name(key)] = str(raw["source"])
            raw = raw["value"]
        return raw

    def number(
        self,
        key: str,
        unit: str,
        *,
        lo: float | None = None,
        lo_open: bool = False,
        hi: float | None = None,
        default: Any = ...,
    ) -> float:
        """A finite number within [lo, hi] (lo excluded when ``lo_open``)."""
        raw = self._raw(key, default)
        return self._check_number(self._name(key), raw, unit, lo, lo_open, hi)

    def _check_number(self, name, raw, unit, lo, lo_open, hi) -> float:
        if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
            raise field_error(self.where, name, raw, f"must be a finite number [{unit}]")
        v = float(raw)
        if lo is not None and (v <= lo if lo_open else v < lo):
            op = ">" if lo_open else ">="
            raise field_error(self.where, name, raw, f"must be {op} {lo:g} [{unit}]")
        if hi is not None and v > hi:
            raise field_error(self.where, name, raw, f"must be <= {hi:g} [{unit}]")
        return v

    def vector(
        self, key: str, n: int, unit: str, *, lo: float | None = None, lo_open: bool = False
    ) -> tuple[float, ...]:
        """A list of ``n`` finite numbers."""
        raw = self._raw(key)
        if not isinstance(raw, list) or len(raw) != n:
            raise field_error(self.where, self._name(key), raw, f"must be a list of {n} numbers [{unit}]")
        return tuple(
            self._check_number(f"{self._name(key)}[{i}]", x, unit, lo, lo_open, None) for i, x in enumerate(raw)
        )

    def string(self, key: str, default: Any = ..., choices: tuple[str, ...] = ()) -> str:
        raw = self._raw(key, default)
        if not isinstance(raw, str) or not raw:
            raise field_error(self.where, self._name(key), raw, "must be a non-empty string")
        if choices and raw not in choices:
            raise field_error(self.where, self._name(key), raw, f"must be one of {', '.join(choices)}")
        return raw

    def integer(self, key: str, *, lo: int = 1) -> int:
        raw = self._raw(key)
        if isinstance(raw, bool) or not isinstance(raw, int) or raw < lo:
            raise field_error(self.where, self._name(key), raw, f"must be an integer >= {lo}")
        return raw

    def finish(self) -> None:
        """Reject keys nobody read: a typo must not pass silently."""
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            known = ", ".join(sorted(self.used)) or "none"
            raise field_error(
                self.where, self._name(unknown[0]), self.data[unknown[0]], f"unknown field; allowed here: {known}"
            )


def builtin_finger_designs() -> tuple[str, ...]:
    """Names of the finger designs shipped with the package."""
    folder = resources.files("vine_plan") / FINGER_DIR
    return tuple(sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml")))


def resolve_finger_design(design: str, relative_to: Path | None = None) -> Path:
    """The file behind a finger-design reference: a built-in name or a path."""
    if design in builtin_finger_designs():
        return Path(str(resources.files("vine_plan") / FINGER_DIR / f"{design}.toml"))
    p = Path(design)
    if not p.is_absolute() and relative_to is not None:
        p = relative_to / p
    if p.is_file():
        return p
    raise InvalidInputError(
        f"finger design {design!r} not found: use a built-in design "
        f"({', '.join(builtin_finger_designs())}) or a path to a finger file"
    )


def _read_tool(r: _Reader, where: str, channels: dict, base_dir: Path | None) -> Tool:
    kind = r.string("kind", choices=TOOL_KINDS)
    name = r.string("name")
    az = r.number("azimuth_deg", "deg", lo=-360, hi=360, default=0.0) * DEG
    mat = r.number("material_mm", "mm") * MM
    t = Tool(kind=kind, name=name, azimuth_rad=az, material_m=mat)
    if kind == "finger_set":
        design = r.string("design")
        resolve_finger_design(design, base_dir)  # raises with the valid names
        ch = r.string("pressure_channel")
        if ch not in channels or ch == "body":
            allowed = ", ".join(c for c in channels if c != "body")
            raise field_error(where, f"{r.path}.pressure_channel", ch, f"must name a finger channel: {allowed}")
        offset = r.number("anchor_offset_deg", "deg", lo=0, hi=90, default=25.0) * DEG
        t = Tool(kind, name, az, mat, design=design, pressure_channel=ch, anchor_offset_rad=offset)
    elif kind == "camera":
        fov = r.number("fov_deg", "deg", lo=0, lo_open=True, hi=180, default=70.0)
        t = Tool(kind, name, az, mat, fov_rad=fov * DEG)
    else:
        mass = r.number("mass_g", "g", lo=0)
        size = r.number("size_mm", "mm", lo=0, lo_open=True)
        t = Tool(kind, name, az, mat, mass_kg=mass * GRAM, size_m=size * MM)
    r.finish()
    return t


def parse_robot(data: dict, where: str = "<robot>", base_dir: Path | None = None) -> RobotSpec:
    """Validate a parsed robot table and build the RobotSpec; ``where`` names it in errors."""
    top = _Reader(data, where)
    schema = top.string("schema", default=ROBOT_SCHEMA)
    if schema != ROBOT_SCHEMA:
        raise field_error(where, "schema", schema, f"must be {ROBOT_SCHEMA!r}")
    name = top.string("name")

    b = top.sub("body")
    radius = b.number("radius_mm", "mm", lo=0, lo_open=True) * MM
    deploy = b.number("deployable_length_mm", "mm", lo=0, lo_open=True) * MM
    minlen = b.number("min_length_mm", "mm", lo=0, lo_open=True) * MM
    if minlen >= deploy:
        raise field_error(
            where, "body.min_length_mm", minlen / MM, f"must be below body.deployable_length_mm ({deploy / MM:g} mm)"
        )
    bend = b.number("max_bend_deg", "deg", lo=0, lo_open=True, hi=89) * DEG
    density = b.number("areal_density_g_m2", "g/m^2", lo=0, lo_open=True) * GRAM
    threshold = b.number("eversion_threshold_kpa", "kPa", lo=0) * KPA
    b.finish()

    mech = top.sub("mechanics", required=False)
    knockdown = mech.number("collapse_knockdown", "-", lo=0, lo_open=True, hi=1, default=1.0)
    patch = mech.number("contact_patch_mm", "mm", lo=0, lo_open=True, default=5.0) * MM
    coupling = mech.string("coupling_file", default="builtin")
    if coupling != "builtin":
        cp = Path(coupling) if Path(coupling).is_absolute() or base_dir is None else base_dir / coupling
        if not cp.is_file():
            raise field_error(where, "mechanics.coupling_file", coupling, 'must be "builtin" or an existing file')
        coupling = str(cp)
    mech.finish()

    mount = top.sub("mounting", required=False)
    gdir = (0.0, -1.0, 0.0)
    if "gravity" in mount.data:
        gdir = mount.vector("gravity", 3, "-")
        gn = math.sqrt(sum(v * v for v in gdir))
        if gn == 0:
            raise field_error(where, "mounting.gravity", list(gdir), "must be a non-zero direction")
        gdir = tuple(v / gn for v in gdir)
    rolls = (0.0,)
    if "roll_deg" in mount.data:
        raw = mount._raw("roll_deg")
        if not isinstance(raw, list) or not raw or len(raw) > 8:
            raise field_error(where, "mounting.roll_deg", raw, "must be a list of 1-8 rolls [deg] in [-180, 180]")
        rolls = tuple(
            mount._check_number(f"mounting.roll_deg[{i}]", x, "deg", -180, False, 180) * DEG for i, x in enumerate(raw)
        )
        if len(set(rolls)) < len(rolls):
            raise field_error(where, "mounting.roll_deg", raw, "must list distinct rolls")
    mount.finish()

    m = top.sub("membrane")
    stock = m.number("spool_stock_mm", "mm", lo=0) * MM
    cap = m.number("reservoir_capacity_mm", "mm", lo=0, lo_open=True) * MM
    res_home = m.number("reservoir_home_mm", "mm", lo=0, hi=cap / MM) * MM
    m.finish()

    t = top.sub("tail")
    anchor = tuple(v * MM for v in t.vector("anchor_mm", 3, "mm"))
    if anchor[2] >= 0:
        raise field_error(
            where, "tail.anchor_mm[2]", anchor[2] / MM, "must be < 0: the tail anchor lies behind the base plane"
        )
    spool_d = t.number("spool_diameter_mm", "mm", lo=0, lo_open=True) * MM
    t.finish()

    w = top.sub("walls")
    roller_d = w.number("roller_diameter_mm", "mm", lo=0, lo_open=True) * MM
    wrap = w.number("wrap_angle_deg", "deg", lo=0, hi=360) * DEG
    traction = w.number("traction_n", "N", lo=0, lo_open=True)
    friction = w.number("friction", "-", lo=0, lo_open=True)
    w.finish()

    e = top.sub("encoders")
    cpr = e.integer("counts_per_rev") * e.integer("quadrature")
    gear = e.number("gear_ratio", "-", lo=0, lo_open=True)
    e.finish()

    lim = top.sub("limits")
    vel = tuple(v * MM for v in lim.vector("velocity_mm_s", 5, "mm/s", lo=0, lo_open=True))
    acc = tuple(v * MM for v in lim.vector("acceleration_mm_s2", 5, "mm/s^2", lo=0, lo_open=True))
    jerk = tuple(v * MM for v in lim.vector("jerk_mm_s3", 5, "mm/s^3", lo=0, lo_open=True))
    lim.finish()

    pr = top.sub("pressure")
    channels: dict[str, PressureChannel] = {}
    for cname in list(pr.data):
        c = pr.sub(cname)
        lo = c.number("min_kpa", "kPa", lo=0)
        hi = c.number("max_kpa", "kPa", lo=lo, lo_open=True)
        rate = c.number("rate_kpa_s", "kPa/s", lo=0, lo_open=True)
        c.finish()
        channels[cname] = PressureChannel(cname, lo * KPA, hi * KPA, rate * KPA)
    if "body" not in channels:
        raise field_error(where, "pressure.body", None, "missing: the body pressure channel is required")

    cr = top.sub("canopen", required=False)
    cspec = CanopenSpec()
    if cr.data:
        ids = cr.vector("axis_node_ids", 5, "-", lo=1) if "axis_node_ids" in cr.data else cspec.axis_node_ids
        io_id = cr.integer("io_node_id") if "io_node_id" in cr.data else cspec.io_node_id
        all_ids = [int(i) for i in ids] + [io_id]
        if any(i > 127 or i != int(i) for i in all_ids) or len(set(all_ids)) != 6:
            raise field_error(
                where,
                "canopen.axis_node_ids",
                list(ids),
                "must be five distinct whole node IDs 1-127, all different from canopen.io_node_id",
            )
        sub_raw = dict(cspec.pressure_subindex)
        if "pressure_subindex" in cr.data:
            sr = cr.sub("pressure_subindex")
            sub_raw = {ch: sr.integer(ch) for ch in channels}
            sr.finish()
        cspec = CanopenSpec(
            axis_node_ids=tuple(int(i) for i in ids),
            io_node_id=io_id,
            heartbeat_ms=cr.integer("heartbeat_ms") if "heartbeat_ms" in cr.data else cspec.heartbeat_ms,
            analog_output_index=cr.integer("analog_output_index")
            if "analog_output_index" in cr.data
            else cspec.analog_output_index,
            analog_input_index=cr.integer("analog_input_index")
            if "analog_input_index" in cr.data
            else cspec.analog_input_index,
            pressure_subindex=tuple((k, int(v)) for k, v in sub_raw.items()),
            analog_counts_per_kpa=cr.number(
                "analog_counts_per_kpa", "counts/kPa", lo=0, lo_open=True, default=cspec.analog_counts_per_kpa
            ),
        )
    cr.finish()

    h = top.sub("home")
    home_tip = tuple(v * MM for v in h.vector("tip_mm", 3, "mm"))
    home_zeta = h.number("zeta_mm", "mm") * MM
    h.finish()

    raw_tools = top._raw("tools", default=[])
    if not isinstance(raw_tools, list):
        raise field_error(where, "tools", raw_tools, "must be an array of tables [[tools]]")
    tools = []
    for i, rt in enumerate(raw_tools):
        if not isinstance(rt, dict):
            raise field_error(where, f"tools[{i}]", rt, "must be a table")
        tools.append(_read_tool(_Reader(rt, where, f"tools[{i}]", top.sources), where, channels, base_dir))
    names = [tl.name for tl in tools]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise field_error(where, f"tools[{i}].name", n, "must be unique among the robot's tools")
    top.finish()

    spec = RobotSpec(
        name=name,
        body_radius_m=radius,
        deployable_length_m=deploy,
        min_length_m=minlen,
        max_bend_rad=bend,
        areal_density_kg_m2=density,
        eversion_threshold_pa=threshold,
        spool_stock_m=stock,
        reservoir_capacity_m=cap,
        reservoir_home_m=res_home,
        tail_anchor_m=anchor,
        spool_diameter_m=spool_d,
        roller_diameter_m=roller_d,
        counts_per_rev=cpr,
        gear_ratio=gear,
        velocity_m_s=vel,
        acceleration_m_s2=acc,
        jerk_m_s3=jerk,
        wrap_angle_rad=wrap,
        roller_traction_n=traction,
        roller_friction=friction,
        pressure=channels,
        home_tip_m=home_tip,
        home_zeta_m=home_zeta,
        tools=tuple(tools),
        collapse_knockdown=knockdown,
        contact_patch_m=patch,
        coupling_file=coupling,
        gravity_dir=gdir,
        rolls_rad=rolls,
        canopen=cspec,
        sources=dict(top.sources),
        source_file=where,
    )
    _check_home(spec, where)
    return spec


def _check_home(spec: RobotSpec, where: str) -> None:
    """The home state must itself lie inside the workspace."""
    from vine_plan.models.kinematics import workspace_violations

    problems = workspace_violations(spec, np.array(spec.home_tip_m))
    if problems:
        raise field_error(
            where,
            "home.tip_mm",
            [round(v / MM, 3) for v in spec.home_tip_m],
            f"home is outside the workspace: {problems[0]}",
        )


def load_robot(path: str | Path | None = None) -> RobotSpec:
    """Load and validate a robot file; ``None`` loads the embedded paper prototype."""
    if path is None:
        text = (resources.files("vine_plan") / "robots" / "prototype.toml").read_text(encoding="utf-8")
        return parse_robot(parse_toml(text, "prototype.toml"), "prototype.toml", None)
    p = Path(path)
    where, base = str(p), p.parent
    data = read_toml(p, "robot file")
    return parse_robot(data, where, base)


@lru_cache(maxsize=1)
def default_robot() -> RobotSpec:
    """The embedded paper prototype (loaded once)."""
    return load_robot(None)
