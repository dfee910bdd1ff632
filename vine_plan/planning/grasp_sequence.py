"""A grasp's task sequence (issue 4): approach, transport, advance, inflate, carry, release,
retract, stow, timed into its plan (:func:`build_grasp_sequence`)."""

from __future__ import annotations

import numpy as np

from vine_plan.models.kinematics import TipState
from vine_plan.models.modes import walls_held_zeta
from vine_plan.models.objects import ObjectSpec
from vine_plan.plan import Plan
from vine_plan.plan.scene import FingerPose, Scene, SceneObject, Solid
from vine_plan.planning.builder import PlanBuilder
from vine_plan.planning.grasp_params import LIFT_M, GraspParams
from vine_plan.planning.grasp_solve import GraspSolution
from vine_plan.robot.spec import RobotSpec
from vine_plan.units import DEG, KPA, MM

APPROACH_CLEARANCE_M = 0.02
"""Gap kept between the tip and the object while the fingers are brought out [m]."""
RETRACT_EXTRA_M = 0.03
"""How far past the object the tip backs off after release [m]."""


def build_grasp_sequence(
    robot: RobotSpec, obj: ObjectSpec, sol: GraspSolution, start: TipState, prm: GraspParams | None = None
) -> Plan:
    """Approach, transport, advance, inflate, carry, release, retract, stow (``prm``: the
    candidate's parameters, else built)."""
    c = np.asarray(obj.position_m, float)
    n = c / np.linalg.norm(c)
    if prm is None:
        prm = GraspParams(robot, sol.finger_set, obj, start, sol.roll_rad)
    channel = prm.fingers.channel
    r = prm.radius_m
    grasp_tip = sol.tip_m
    front = float(np.dot(c, n)) - obj.half_width_m(n) - APPROACH_CLEARANCE_M  # tip front stays short of the object
    shortest = robot.min_length_m + robot.torus_radius_m  # the tip never backs off past the shortest body
    depth = max(min(float(np.dot(grasp_tip, n)), front) - 0.02, shortest)
    approach_tip = grasp_tip + (depth - float(np.dot(grasp_tip, n))) * n
    b = PlanBuilder(robot, start)
    z_ev = walls_held_zeta(robot, start, approach_tip)  # pure eversion growth carries the tools outward
    z_app = float(np.clip(sol.zeta_m, min(start.zeta_m, z_ev), max(start.zeta_m, z_ev)))
    b.move(
        "approach",
        TipState(approach_tip, z_app),
        "eversion growth (blended with body extension) to a standoff before the object",
        pressures_pa={"body": sol.body_pressure_pa},
    )
    # the advance is eversion growth (walls held), which carries the fingers outward by about its
    # length: transport them to where that growth brings them to the grasp toroid angle
    z_transport = sol.zeta_m - (walls_held_zeta(robot, TipState(approach_tip, 0.0), grasp_tip))
    b.move(
        "transport", TipState(approach_tip, z_transport), f"cycle {sol.finger_set} to the tip (pre-shape the aperture)"
    )
    b.move(
        "advance",
        TipState(grasp_tip, sol.zeta_m),
        f"eversion growth seats the object; the fingers reach toroid angle {sol.toroid_rad / DEG:.1f} deg",
    )
    b.hold(
        "inflate",
        {channel: sol.finger_pressure_pa},
        f"inflate {sol.finger_set} to {sol.finger_pressure_pa / KPA:.1f} kPa",
    )
    carry_a, carry_b = prm.carry
    carry_tip = carry_a + carry_b * sol.seating_m
    note = (
        "carry to the place target by body extension and steering, fingers held at the tip"
        if obj.place_m is not None
        else f"lift: withdraw {LIFT_M / MM:.0f} mm with the fingers held at the tip"
    )
    b.move("carry", TipState(carry_tip, sol.zeta_m), note)
    b.hold("release", {channel: 0.0}, f"deflate {sol.finger_set} to release")
    cn = carry_tip / np.linalg.norm(carry_tip)
    back_by = sol.seating_m + max(r, prm.widest.half_depth_m) + RETRACT_EXTRA_M
    back = carry_tip - min(back_by, float(np.dot(carry_tip, cn)) - shortest) * cn
    b.move(
        "retract",
        TipState(back, walls_held_zeta(robot, b.state, back)),
        "inversion by the tail, walls held: the tip backs off and the fingers withdraw",
    )
    b.move("stow", TipState(back, start.zeta_m), f"cycle {sol.finger_set} back to its stored position")
    return b.build("grasp", scene=grasp_scene(obj, sol))


def grasp_scene(obj: ObjectSpec, sol: GraspSolution) -> Scene:
    """What a grasp plan acts on: the object where it stands, the fingers' pose on it, the roll."""
    return Scene(
        objects=(SceneObject(obj.name, Solid.of(obj)),),
        fingers=FingerPose(sol.finger_set, float(sol.bending_rad), tuple(float(p) for p in sol.pivot_rad)),
        approach_roll_rad=float(sol.roll_rad),
    )
