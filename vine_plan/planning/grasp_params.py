"""What one object contributes to the grasp NLP: its parameter values (MODEL.md §5).

The NLP is built once per (robot, finger set, mode) with the object as parameters;
:data:`PARAMS` names them (one table for the CasADi symbols and the numeric vector), and
:class:`GraspParams` computes them for an object, a finger set and an approach roll, in the
finger frame (:func:`finger_frame`): x lateral toward the set's azimuth, y along the tip
direction, w out of the finger plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from vine_plan.models.body import G as GRAVITY
from vine_plan.models.contact import RING_SAMPLES, FingerGeom, gate, ring_points
from vine_plan.models.fingers import FingerDesign, finger_of
from vine_plan.models.kinematics import TipState, rotate_planar_xyz
from vine_plan.models.objects import ObjectSpec
from vine_plan.models.shapes import ShapeParams, object_shape, sdf, widest_section
from vine_plan.planning.vector_layout import VectorLayout
from vine_plan.robot.spec import RobotSpec, Tool

LIFT_M = 0.05
"""Withdrawal after the grasp when the object has no place target [m]."""
OFF_TORUS_M = 2e-3
"""Gap a fingertip grasp keeps between the object and the torus [m]."""

PARAMS = VectorLayout(
    (
        ("center", 3),  # object centre, base frame [m]
        ("shape", 14),  # the object's solid in the finger frame (ShapeParams.vector)
        ("com", 3),  # centre-of-mass offset, finger frame [m]
        ("weight", 3),  # weight, finger frame [N]
        ("mu", 1),  # friction coefficient
        ("fmax", 1),  # largest contact force the object tolerates [N]
        ("mass", 1),  # [kg]
        ("widest_half", 1),  # half-width of the widest section across the fingers [m]
        ("widest_top", 1),  # its height above the object centre [m]
        ("ring_gate", RING_SAMPLES),  # 1 where the seated object touches each torus ring sample
        ("up", 3),  # against gravity, base frame
        ("start_tip", 3),  # tip position before the grasp [m]
        ("start_zeta", 1),  # membrane offset before the grasp [m]
        ("carry_a", 3),  # end of the carry: tip a + b y_c [m]
        ("carry_b", 3),
    )
)
"""The NLP's parameters by name and size, in vector order."""


@dataclass(frozen=True)
class FingerSet:
    """A robot's finger set resolved once: its tool, design and mounted geometry."""

    tool: Tool
    design: FingerDesign
    geom: FingerGeom

    @property
    def name(self) -> str:
        """The finger set's name."""
        return self.tool.name

    @property
    def channel(self) -> str:
        """Its pressure channel."""
        return self.tool.pressure_channel


_FINGER_SETS: dict[tuple[str, str], FingerSet] = {}


def finger_set_of(robot: RobotSpec, finger_set: str) -> FingerSet:
    """The resolved finger set (once per robot description and name: the hash covers the design file)."""
    key = (robot.hash, finger_set)
    fs = _FINGER_SETS.get(key)
    if fs is None:
        design = finger_of(robot, finger_set)
        tool = robot.tool(finger_set)
        fs = _FINGER_SETS[key] = FingerSet(
            tool, design, FingerGeom.of(design, tool.anchor_offset_rad, robot.torus_radius_m)
        )
    return fs


def finger_geom(robot: RobotSpec, finger_set: str) -> tuple[FingerDesign, FingerGeom]:
    """The design and the mounted geometry of a robot's finger set."""
    fs = finger_set_of(robot, finger_set)
    return fs.design, fs.geom


def finger_frame(tool: Tool, obj: ObjectSpec) -> np.ndarray:
    """Rows u (lateral), n (tip direction), v = u × n of the finger frame at the object: the
    object centre lies on the tip direction, so the frame is fixed by the object's position."""
    c = np.asarray(obj.position_m, float)
    n = c / np.linalg.norm(c)
    u = np.array(rotate_planar_xyz(*n, math.cos(tool.azimuth_rad), math.sin(tool.azimuth_rad)))
    return np.stack([u, n, np.cross(u, n)])


class GraspParams:
    """Per-object parameters of the NLP, computed from the object, the finger set and the
    approach roll of the base: built once per candidate, and with it its resolved finger set
    (:attr:`fingers`), the context every later check of the candidate reads."""

    def __init__(
        self, robot: RobotSpec, finger_set: str, obj: ObjectSpec, start: TipState, roll_rad: float = 0.0
    ) -> None:
        self.fingers = finger_set_of(robot, finger_set)
        """The finger set (tool, design, geometry)."""
        frame = finger_frame(self.fingers.tool, obj)
        self.roll_rad = roll_rad
        self.gravity = np.asarray(robot.gravity_at_roll(roll_rad), float)
        """Gravity's direction in the base frame at this roll, shape (3,)."""
        self.frame = frame
        c = np.asarray(obj.position_m, float)
        self.center_m = c
        """The object centre in the base frame [m], shape (3,)."""
        n = frame[1]
        self.shape: ShapeParams = object_shape(obj, frame[0], n)
        self.widest = widest_section(self.shape)
        self.radius_m = self.widest.half_width_m
        """Largest half-width of the object across the fingers [m]."""
        self.circular = obj.circular_section(frame[2])
        """Whether the section in the finger plane is a circle (the maps' object)."""
        self.weight_n = frame @ (self.gravity * GRAVITY * obj.mass_kg)
        """The weight in the finger frame [N], shape (3,)."""
        self.com_m = frame @ np.asarray(obj.com_offset_m, float)
        """Centre-of-mass offset in the finger frame [m], shape (3,)."""
        self.fmax_n = obj.max_contact_force_n if obj.max_contact_force_n is not None else 1e3
        self.mass_kg = obj.mass_kg
        self.friction = obj.friction
        rt = robot.torus_radius_m
        self.seat_m = self.seat_floor(rt)
        """Centre height at which the object rests on the torus ring (an enclosure's seat) [m]."""
        if obj.place_m is not None:  # carry: the object centre goes to the place target
            pl = np.asarray(obj.place_m, float)
            pn = pl / np.linalg.norm(pl)
            carry_a, carry_b = pl + rt * pn, -pn
        else:  # lift: withdraw along the tip direction
            carry_a, carry_b = c + (rt - LIFT_M) * n, -n
        self.carry = (carry_a, carry_b)
        """The end of the carry as a tip a + b y_c, a function of the seating y_c."""
        self.vector = PARAMS.pack(
            center=c,
            shape=self.shape.vector(),
            com=self.com_m,
            weight=self.weight_n,
            mu=obj.friction,
            fmax=self.fmax_n,
            mass=obj.mass_kg,
            widest_half=self.widest.half_width_m,
            widest_top=self.widest.top_m,
            ring_gate=[float(gate(gp)) for gp in self.ring_gaps(rt, self.seat_m)],
            up=-self.gravity,
            start_tip=start.tip_m,
            start_zeta=start.zeta_m,
            carry_a=carry_a,
            carry_b=carry_b,
        )
        """The numeric parameter vector, laid out by :data:`PARAMS`."""

    def ring_gaps(self, rt: float, center_y_m: float) -> np.ndarray:
        """Gaps between the object at a centre height and the torus ring samples [m]."""
        ring = ring_points(rt)
        return sdf(self.shape, ring[:, 0], ring[:, 1], ring[:, 2], center_y_m) - rt

    def seat_floor(self, rt: float, gap: float = 0.0) -> float:
        """Lowest centre height at which the object clears the torus ring by ``gap`` [m]."""
        return _seat_floor(self.shape, rt, gap)


@lru_cache(maxsize=256)
def _seat_floor(shape: ShapeParams, rt: float, gap: float) -> float:
    ring = ring_points(rt, 72)
    lo, hi = 0.0, 2.0
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        ok = np.min(sdf(shape, ring[:, 0], ring[:, 1], ring[:, 2], mid)) >= rt + gap
        lo, hi = (lo, mid) if ok else (mid, hi)
    return hi
