"""RobotSpec: the validated description of one wall-retraction vine robot, in SI units.

Types only: :mod:`vine_plan.robot.load` reads the robot file (``docs/robot_format.md``)
into them, :mod:`vine_plan.robot.resources` finds the files a robot refers to. The hash
covers every physical field and the contents of the referenced finger and coupling files,
so a plan made before any of them changed is refused.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from vine_plan.errors import InvalidInputError
from vine_plan.units import DEG, GRAM, KPA, MM

AXES = ("tail", "w1", "w2", "w3", "w4")
"""Axis order everywhere: the tail spool, then wall rollers 1–4."""

ROBOT_SCHEMA = "vine_plan.robot/1"
TOOL_KINDS = ("finger_set", "camera", "payload")
DEFAULT_ANCHOR_OFFSET_DEG = 25.0
"""Inward offset of a finger base set by its anchor strings when the robot file gives none [deg]
(an assumption: the prototype's anchoring, paper Fig. 4A)."""
DEFAULT_ANCHOR_OFFSET_RAD = math.radians(DEFAULT_ANCHOR_OFFSET_DEG)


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
    """How the robot sits on its CAN bus (five CiA 402 drives and a CiA 401 analog I/O node)."""

    drive: str = "epos2"
    """The drives' profile (:mod:`vine_plan.exec.canopen.profile`): ``epos2`` (maxon EPOS2, paper
    S5.5) or another registered one."""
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

    canopen: CanopenSpec = field(default_factory=CanopenSpec)
    """CAN bus layout of the drives and the I/O node."""
    resources: tuple[tuple[str, str], ...] = ()
    """Every file the description refers to, as (reference, SHA-256 of its contents): finger
    designs and coupling data. Part of the hash."""
    finger_designs: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    """The finger design of each finger set, read when the robot was loaded (the contents the
    hash covers), by tool name."""
    coupling: Any = field(default=None, compare=False, repr=False)
    """The finger–body coupling data read when the robot was loaded (None: read on use)."""
    sources: dict[str, str] = field(default_factory=dict, compare=False)
    """Where each value comes from, keyed by field path (paper section or assumption)."""
    source_file: str = field(default="", compare=False)
    """The file this description was loaded from."""

    def gravity_at_roll(self, roll_rad: float) -> tuple[float, float, float]:
        """Gravity in the base frame with the base rolled by ``roll_rad`` about its z axis."""
        c, s = math.cos(roll_rad), math.sin(roll_rad)
        gx, gy, gz = self.gravity_dir
        return (c * gx + s * gy, -s * gx + c * gy, gz)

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
                "drive": self.canopen.drive,
                "axis_node_ids": list(self.canopen.axis_node_ids),
                "io_node_id": self.canopen.io_node_id,
                "heartbeat_ms": self.canopen.heartbeat_ms,
                "analog_output_index": f"0x{self.canopen.analog_output_index:04X}",
                "analog_input_index": f"0x{self.canopen.analog_input_index:04X}",
                "pressure_subindex": dict(self.canopen.pressure_subindex),
                "analog_counts_per_kpa": self.canopen.analog_counts_per_kpa,
            },
            "resources": {ref: digest for ref, digest in self.resources},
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
            if k in ("sources", "source_file", "hash", "counts_per_m", "finger_designs", "coupling"):
                continue
            if k == "pressure":
                v = {n: c.__dict__ for n, c in sorted(v.items())}
            elif k == "tools":
                v = [t.__dict__ for t in v]
            elif k == "canopen":
                continue  # the bus layout does not change what a plan does
            out[k] = v
        return out
