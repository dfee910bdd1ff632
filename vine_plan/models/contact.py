"""The one contact model of a grasp (paper Fig. 5, S10–S12; MODEL.md §4–5).

Used by the grasp NLP (CasADi expressions), by the contact-force SOCP and by the
re-check, JSON output and drawings (numbers; :func:`finger_set_pose` places a finger set
in the base frame), so a grasp the optimizer calls feasible is judged by
the same bodies and the same force laws everywhere.

Bodies, in the finger frame of :mod:`vine_plan.models.shapes` (x lateral, y distal, w
out of the finger plane):

- **Fingers with thickness.** A finger is a tube of diameter h around its axis. Its
  axis starts h/2 off the torus surface (it sits on the membrane) at toroid angle θ_t,
  runs a straight base standoff s0 along the base heading γ0 = π − θ_t + θ_offset, then
  the pleated length L at constant curvature θ/L. The left finger is the mirror image.
  When the object blocks a finger, its bending θ is below the free bending θ_free(p_f)
  of its pressure.
- **The torus** is the ring of tube radius R_t around the core circle of radius R_t in
  the distal plane (not only its two cross-section circles): an object lying across the
  fingers rests on the ring under its axis.
- **The object** is its true solid (:func:`vine_plan.models.shapes.sdf`).

Force laws on a finger contact (force on the object f, normal N, friction T, S,
torsion τ):

- friction cone with a soft patch: ‖(T, S, τ/e)‖ ≤ μ N, e = (2/3) a (paper Fig. 5E);
- the moment of f about the finger's base, in the closing sense, is the active squeeze plus
  the passive pivot's moment, M = M_a + k_rot φ:
  active squeeze from a linear force–stroke law, M_a = F_block(p) L (1 − θ/θ_free(p)):
  zero at the free shape, the blocking moment when fully blocked (paper S10 measures
  F_block at the distal region of a finger blocked from the start);
  passive pivot: inflated fingers "pivot primarily at their bases under external loading"
  (paper Results, Fig. 5F). The finger's whole shape turns outward by φ ≥ 0 about its base
  (its tip moves L φ) and the interface pushes back with k_rot φ, k_rot = k_tip(P_body) L²
  with the finger's own length L and the measured fingertip stiffness (finger at 50 kPa),
  softened at lower finger pressure in series with the finger's own stiffness. No moment
  without the deflection: φ is part of the geometry everywhere. φ is credited up to
  :func:`credited_pivot`: the anchor strings' limit, and no more tip travel than the
  stiffness was measured over (20 mm, paper S12);
- the normal force is at most (F_block L + k_rot φ) / ℓ at a distance ℓ from the base
  (an inflated fabric beam cannot push harder along its length);
- every contact's normal force is at most the object's ``max_contact_force_n``.

A torus contact presses with at most P_body·A_T (the membrane's pressure on a contact
patch of area A_T) inside the same friction cone. Contacts exist only where the bodies
touch (gap within :data:`TOUCH_M`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from vine_plan.models._ops import ops
from vine_plan.models.body import coupling_of
from vine_plan.models.fingers import FingerDesign, arc_point, finger_of
from vine_plan.models.kinematics import TipState
from vine_plan.models.shapes import sdf, sdf_gradient
from vine_plan.models.torus import check_toroid, cross_section_to_base, tool_toroid_angle
from vine_plan.models.torus import finger_base as torus_anchor
from vine_plan.robot.spec import RobotSpec

TOUCH_M = 0.5e-3
"""Gap below which two bodies touch [m] (the contact tolerance)."""
RING_SAMPLES = 12
"""Samples of the torus core circle in the object–torus clearance and contacts."""
MOMENT_TOLERANCE = 0.01
"""Relative tolerance of a held finger's moment on M_a + k_rot φ (the NLP solves on smoothed
bodies, the force check on exact ones)."""
REFERENCE_PRESSURE_PA = 50e3
"""Finger pressure of the paper's stiffness and pull-out measurements (S12) [Pa]."""


class FingerGeom(NamedTuple):
    """The numbers the finger geometry needs (hashable)."""

    length_m: float
    """Pleated length L [m]."""
    thickness_m: float
    """Diameter h of the inflated finger [m]."""
    standoff_m: float
    """Straight base standoff s0 between the membrane and the pleats [m]."""
    offset_rad: float
    """Anchor-string offset θ_offset [rad]."""
    torus_radius_m: float
    """R_t [m]."""

    @classmethod
    def of(cls, design: FingerDesign, offset_rad: float, torus_radius_m: float) -> FingerGeom:
        """The geometry of a design mounted with an anchor offset on a torus."""
        return cls(design.length_m, design.thickness_m, design.standoff_m, offset_rad, torus_radius_m)


def finger_base(fg: FingerGeom, toroid_rad, pivot_rad=0.0):
    """Right finger axis start and base heading: ``(x, y, heading)``: the membrane anchor
    (:func:`vine_plan.models.torus.finger_base`) moved h/2 along the torus's outward normal;
    the heading turned outward (clockwise for the right finger) by the pivot φ."""
    o = ops(toroid_rad)
    x, y, heading = torus_anchor(fg.torus_radius_m, toroid_rad, fg.offset_rad)
    h2 = fg.thickness_m / 2
    return x - h2 * o.cos(toroid_rad), y + h2 * o.sin(toroid_rad), heading - pivot_rad


def pleat_start(fg: FingerGeom, toroid_rad, pivot_rad=0.0):
    """Where the pleated part begins (end of the standoff): ``(x, y, heading)``."""
    o = ops(toroid_rad, pivot_rad)
    x, y, h = finger_base(fg, toroid_rad, pivot_rad)
    return x + fg.standoff_m * o.cos(h), y + fg.standoff_m * o.sin(h), h


def finger_point(fg: FingerGeom, toroid_rad, bending_rad, fraction, pivot_rad=0.0):
    """Right finger axis point at a fraction of the pleated length (1 = fingertip), the
    finger turned outward about its base by ``pivot_rad``: ``(x, y, heading)``. Floats,
    arrays or CasADi."""
    x0, y0, h0 = pleat_start(fg, toroid_rad, pivot_rad)
    return arc_point(x0, y0, h0, bending_rad / fg.length_m, fraction * fg.length_m)


def finger_axis(
    fg: FingerGeom, toroid_rad: float, bending_rad: float, n: int = 33, pivot_rad: float = 0.0
) -> np.ndarray:
    """Right finger axis from its base to its tip, shape (n + 1, 2) [m] (numeric): the base
    point, then ``n`` points along the pleats (turned outward by ``pivot_rad``). The left
    finger at its own pivot is the mirror image of this axis at that pivot."""
    base = np.array(finger_base(fg, float(toroid_rad))[:2])
    x, y, _ = finger_point(fg, float(toroid_rad), float(bending_rad), np.linspace(0.0, 1.0, n), float(pivot_rad))
    return np.vstack([base, np.column_stack([x, y])])


def ring_points(torus_radius_m: float, k: int = RING_SAMPLES) -> np.ndarray:
    """Samples of the torus core circle in the finger frame, shape (k, 3) [m]."""
    phi = 2 * math.pi * np.arange(k) / k
    return torus_radius_m * np.column_stack([np.cos(phi), np.zeros(k), np.sin(phi)])


def tip_heading(fg: FingerGeom, toroid_rad, bending_rad, pivot_rad=0.0):
    """Fingertip heading from +x [rad]."""
    return math.pi - toroid_rad + fg.offset_rad + bending_rad - pivot_rad


def torus_gap(torus_radius_m: float, x, y):
    """Distance from a cross-section point (x, y) on the right side to the surface of the
    torus tube there (centre (R_t, 0), radius R_t) [m]; negative inside. Floats, arrays or CasADi."""
    o = ops(x, y)
    return o.sqrt((x - torus_radius_m) ** 2 + y**2) - torus_radius_m


# --------------------------------------------------------------------------------------
# A finger set on the robot, base frame.


class FingerShape(NamedTuple):
    """How an object holds a finger set: its bending and each finger's outward pivot."""

    bending_rad: float
    """Bending of the fingers on the object [rad] (at most the free bending)."""
    pivot_rad: tuple[float, float] = (0.0, 0.0)
    """Outward pivot of the finger at the set's azimuth and of its pair [rad]."""


class FingerSetPose(NamedTuple):
    """Both fingers of a set in the base frame."""

    toroid_rad: float
    """Toroid angle of the set's base [rad]."""
    bases_m: np.ndarray
    """Finger base points, shape (2, 3) [m]: the finger at the set's azimuth, then its pair."""
    tips_m: np.ndarray
    """Fingertip points, shape (2, 3) [m]."""
    centerlines_m: np.ndarray
    """Centerlines, shape (2, n, 3) [m]."""


def finger_set_pose(
    robot: RobotSpec,
    state: TipState,
    finger_set: str,
    pressure_pa: float,
    n: int = 32,
    bending_rad: float | None = None,
    pivot_rad: tuple[float, float] = (0.0, 0.0),
) -> FingerSetPose:
    """Where a robot's finger set is, in the base frame, at a state and finger pressure: the
    fingers' axes, at their free shape or at ``bending_rad`` where an object blocks them, each
    turned outward about its base by its pivot (``pivot_rad``: the finger at the set's azimuth,
    then its pair)."""
    tool = robot.tool(finger_set)
    design = finger_of(robot, finger_set)
    rt = robot.torus_radius_m
    theta = tool_toroid_angle(robot, tool, float(state.zeta_m))
    check_toroid(theta, f"toroid angle of {finger_set}")
    fg = FingerGeom.of(design, tool.anchor_offset_rad, rt)
    bend = float(design.bending(pressure_pa)) if bending_rad is None else bending_rad
    lines = np.stack(
        [
            cross_section_to_base(robot, state, tool.azimuth_rad, finger_axis(fg, theta, bend, n, pivot_rad[0])),
            cross_section_to_base(
                robot, state, tool.azimuth_rad + math.pi, finger_axis(fg, theta, bend, n, pivot_rad[1])
            ),
        ]
    )
    return FingerSetPose(theta, lines[:, 0, :], lines[:, -1, :], lines)


# --------------------------------------------------------------------------------------
# Force laws.


def active_moment(design: FingerDesign, pressure_pa, bending_rad):
    """Squeeze moment about the finger base [N m]: F_block(p) L (1 − θ/θ_free(p))."""
    o = ops(pressure_pa, bending_rad)
    free = design.bending(pressure_pa)
    stroke = (free - bending_rad) / o.fmax(free, 1e-6)
    return design.blocking_force(pressure_pa) * design.length_m * stroke


def blocking_moment(design: FingerDesign, pressure_pa):
    """Moment of the fully blocked finger about its base [N m]: F_block(p) L."""
    return design.blocking_force(pressure_pa) * design.length_m


def pivot_stiffness(robot, design: FingerDesign, body_pressure_pa, finger_pressure_pa):
    """Rotational stiffness of the finger–body interface [N m/rad] (Fig. 5F): the measured
    fingertip stiffness times the finger's own length squared (a base rotation φ moves its tip
    L φ), in series with the finger's own stiffness, which grows with finger pressure
    (1/ratio of the interface's at the measuring pressure, 50 kPa). Never stiffer than
    measured: above the measuring pressure the series factor is held at 1."""
    o = ops(body_pressure_pa, finger_pressure_pa)
    c = coupling_of(robot)
    k_meas = c.stiffness(body_pressure_pa) * design.length_m**2
    q = o.fmin(o.fmax(finger_pressure_pa / REFERENCE_PRESSURE_PA, 1e-3), 1.0)
    ratio = c.finger_rigidity_ratio
    return k_meas * (1 + 1 / ratio) * q / (q + 1 / ratio)


def passive_moment(robot, design: FingerDesign, body_pressure_pa, finger_pressure_pa, pivot_rad):
    """Moment of the base pivot turned outward by φ [N m]: k_rot φ (none without deflection)."""
    return pivot_stiffness(robot, design, body_pressure_pa, finger_pressure_pa) * pivot_rad


def credited_pivot(robot, design: FingerDesign) -> float:
    """Largest pivot [rad] whose moment is credited: the anchor strings' limit, and a tip
    travel L φ no longer than the stiffness was measured over (paper S12: 20 mm), unless the
    coupling file states a longer measured travel with its source."""
    c = coupling_of(robot)
    return min(c.anchor_limit_rad, c.measured_travel_m / design.length_m)


def tip_travel(design: FingerDesign, pivot_rad):
    """Fingertip travel [m] of a base pivot φ, L φ (the measuring lever of Fig. 5F)."""
    return design.length_m * pivot_rad


def finger_normal_capacity(block_moment_nm, passive_moment_nm, lever_m):
    """Largest normal force of a finger contact at ``lever_m`` from the base [N]:
    (F_block L + M_p) / ℓ, with M_p the passive pivot's moment."""
    return (block_moment_nm + passive_moment_nm) / lever_m


def torsion_lever(patch_radius_m):
    """Torsion lever e = (2/3) a of a soft circular patch of radius a [m]: the largest torsion
    is e times the largest friction force (paper Fig. 5E)."""
    return 2.0 / 3.0 * patch_radius_m


def friction_margin(mu, normal_n, t1_n, t2_n, spin_n, eps: float = 0.0):
    """Slack in the soft-patch friction cone μ N − ‖(T, S, τ/e)‖ [N]; ≥ 0 while the contact
    neither slides nor spins. ``spin_n`` is the torsion over the patch's lever, τ/e
    (:func:`torsion_lever`); ``eps`` smooths the norm at zero for an NLP."""
    o = ops(mu, normal_n, t1_n, t2_n, spin_n)
    return mu * normal_n - o.sqrt(t1_n**2 + t2_n**2 + spin_n**2 + eps)


def torus_capacity(robot, body_pressure_pa):
    """Largest normal force of a torus contact [N]: P_body · A_T."""
    return body_pressure_pa * coupling_of(robot).torus_contact_area_m2


def gate(gap_m, eps: float = 0.0):
    """1 where bodies touch, falling to 0 at a gap of :data:`TOUCH_M`; with ``eps`` a smooth
    version for the NLP (positive, and unclamped above 1, where bodies would overlap)."""
    o = ops(gap_m)
    z = 1.0 - gap_m / TOUCH_M
    if eps:
        return 0.5 * (z + o.sqrt(z * z + eps * eps))
    return o.fmin(o.fmax(z, 0.0 * z), 1.0 + 0.0 * z)


# --------------------------------------------------------------------------------------
# The contact set of a configuration (numeric).


class Contact(NamedTuple):
    """One potential contact on the object, finger frame."""

    on: str
    """``finger R``/``finger L`` (the set's fingers) or ``torus``."""
    point: np.ndarray
    """Contact point on the object surface [m], shape (3,)."""
    normal: np.ndarray
    """Unit normal into the object, shape (3,)."""
    gap_m: float
    """Gap between the bodies there [m] (≤ TOUCH_M: touching)."""
    max_normal_n: float
    """Largest normal force [N] as planned (the torus cap; a finger's at its planned pivot),
    at most the object's limit."""
    base: np.ndarray | None = None
    """Finger base point [m], shape (3,), for the moment law (None for the torus)."""
    sign: float = 1.0
    """+1 right finger (closing counter-clockwise), −1 left."""
    m_active: float = 0.0
    """Active squeeze moment M_a about the base [N m]."""
    m_passive: float = 0.0
    """Passive pivot moment at the planned pivot, k_rot φ [N m]."""
    m_credit: float = 0.0
    """Passive pivot moment at the credited pivot, k_rot φ_credit [N m]: the most a
    disturbance can deflect the pivot into."""
    m_block: float = 0.0
    """Blocking moment F_block L [N m]."""
    lever_m: float = 1.0
    """Distance from the finger base to the contact [m]."""
    pivot_rad: float = 0.0
    """The finger's planned pivot φ [rad] (its geometry is turned by it)."""
    limit_n: float = math.inf
    """The object's largest tolerated contact force [N]."""

    def moment_range(self, disturbed: bool = False) -> tuple[float, float]:
        """The allowed closing moment of the contact force about the finger's base [N m]: at the
        planned pivot M_a + k_rot φ within :data:`MOMENT_TOLERANCE` (the grasp as it is held); with
        ``disturbed`` within
        [M_a, M_a + k_rot φ_credit] (a disturbance deflects the pivot further, within the measured
        travel, or lets it relax)."""
        if disturbed:
            return self.m_active, self.m_active + max(self.m_credit, self.m_passive)
        m = self.m_active + self.m_passive
        slack = MOMENT_TOLERANCE * abs(m) + 1e-6  # the NLP's smoothed bodies against the exact ones
        return m - slack, m + slack

    def normal_capacity(self, disturbed: bool = False) -> float:
        """Largest normal force [N]: a finger's at the planned (or credited) pivot, the torus
        cap; at most the object's limit."""
        if self.base is None:
            return self.max_normal_n
        m_p = max(self.m_credit, self.m_passive) if disturbed else self.m_passive
        return min(finger_normal_capacity(self.m_block, m_p, self.lever_m), self.limit_n)


class Config(NamedTuple):
    """A grasp configuration in the finger frame."""

    toroid_rad: float
    bending_rad: float
    finger_pressure_pa: float
    body_pressure_pa: float
    center_y_m: float
    fraction: float
    """Where on the pleats the right finger's modelled contact lies (1 = fingertip)."""
    pivot_rad: tuple[float, float] = (0.0, 0.0)
    """Outward pivot φ of the right and the left finger about their bases [rad]."""


def finger_contacts(robot, design, fg: FingerGeom, shape, cfg: Config, limit_n: float = math.inf) -> list[Contact]:
    """The two finger contacts of a configuration (right, then the left finger, each at its
    own pivot); ``limit_n``: the object's largest tolerated contact force [N]."""
    m_a = float(active_moment(design, cfg.finger_pressure_pa, cfg.bending_rad))
    k_rot = float(pivot_stiffness(robot, design, cfg.body_pressure_pa, cfg.finger_pressure_pa))
    m_credit = k_rot * credited_pivot(robot, design)
    m_b = float(blocking_moment(design, cfg.finger_pressure_pa))
    bx, by, _ = finger_base(fg, cfg.toroid_rad)
    out = []
    for sign, label, phi in ((1.0, "finger R", cfg.pivot_rad[0]), (-1.0, "finger L", cfg.pivot_rad[1])):
        x, y, _ = finger_point(fg, cfg.toroid_rad, cfg.bending_rad, cfg.fraction, phi)
        q = np.array([sign * x, y, 0.0])
        g = sdf_gradient(shape, q[0], q[1], q[2], cfg.center_y_m)
        gap = float(sdf(shape, q[0], q[1], q[2], cfg.center_y_m)) - fg.thickness_m / 2
        point = q - (fg.thickness_m / 2 + gap) * g
        base = np.array([sign * bx, by, 0.0])
        lever = max(float(np.linalg.norm(point - base)), 1e-3)
        m_p = k_rot * float(phi)
        cap = min(finger_normal_capacity(m_b, m_p, lever), limit_n)
        out.append(Contact(label, point, -g, gap, cap, base, sign, m_a, m_p, m_credit, m_b, lever, float(phi), limit_n))
    return out


def torus_contacts(robot, shape, cfg: Config, limit_n: float = math.inf) -> list[Contact]:
    """The torus contacts: one per core-circle sample, gapped where the object is clear."""
    rt = robot.torus_radius_m
    cap = min(float(torus_capacity(robot, cfg.body_pressure_pa)), limit_n)
    out = []
    for c in ring_points(rt):
        d = float(sdf(shape, c[0], c[1], c[2], cfg.center_y_m))
        g = sdf_gradient(shape, c[0], c[1], c[2], cfg.center_y_m)
        out.append(Contact("torus", c - d * g, -g, d - rt, cap, limit_n=limit_n))
    return out


def penetrations(fg: FingerGeom, shape, cfg: Config, n: int = 129) -> dict[str, float]:
    """Largest penetration [m] (positive = overlap) of each body pair, from dense samples of
    both fingers at their own pivots: finger–object, finger–finger (midline), finger–torus
    (own ring side), object–torus."""
    axes = [finger_axis(fg, cfg.toroid_rad, cfg.bending_rad, n, phi) for phi in cfg.pivot_rad]
    h2 = fg.thickness_m / 2
    rt = fg.torus_radius_m
    obj = min(
        float(np.min(sdf(shape, s * axis[:, 0], axis[:, 1], 0.0 * axis[:, 1], cfg.center_y_m)))
        for s, axis in zip((1.0, -1.0), axes, strict=True)
    )
    pleats = np.vstack([axis[2:] for axis in axes])  # beyond the base point, which sits on the membrane
    torus_d = torus_gap(rt, pleats[:, 0], pleats[:, 1])
    ring = ring_points(rt, 72)
    obj_torus = float(np.min(sdf(shape, ring[:, 0], ring[:, 1], ring[:, 2], cfg.center_y_m))) - rt
    return {
        "finger_object": h2 - obj,
        "finger_finger": h2 - min(float(np.min(axis[:, 0])) for axis in axes),
        "finger_torus": h2 - float(np.min(torus_d)),
        "object_torus": -obj_torus,
    }
