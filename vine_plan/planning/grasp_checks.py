"""The checks of one grasp solution outside the optimizer (issue 4, 22): its contacts and force
check on the contact model of :mod:`vine_plan.models.contact`, the re-check of every constraint
it claims with exact distances and dense samples, the pull-out force, and the geometry
``grasp --json`` reports for anyone to check.
"""

from __future__ import annotations

import numpy as np

from vine_plan.models.body import check_pressure
from vine_plan.models.contact import (
    TOUCH_M,
    Config,
    credited_pivot,
    finger_axis,
    finger_contacts,
    penetrations,
    pivot_stiffness,
    tip_heading,
    tip_travel,
    torus_contacts,
)
from vine_plan.models.grasp import beyond_widest_margin, collision_margin, enclosure_margin, extraction_margin
from vine_plan.models.kinematics import TipState
from vine_plan.models.membrane import state_violations
from vine_plan.models.objects import ObjectSpec
from vine_plan.models.shapes import sdf
from vine_plan.models.torus import cross_section_to_base
from vine_plan.planning.forces import PULL_OUT, ForceCheck, check_contact_forces, disturbance_wrenches
from vine_plan.planning.grasp_params import GraspParams
from vine_plan.planning.grasp_solve import GraspSolution
from vine_plan.robot.spec import RobotSpec
from vine_plan.surface.check import finger_clearance, surface_violations
from vine_plan.units import DEG, MM


def config_of(sol: GraspSolution) -> Config:
    """The contact model's configuration of a solution."""
    return Config(
        sol.toroid_rad,
        sol.bending_rad,
        sol.finger_pressure_pa,
        sol.body_pressure_pa,
        sol.seating_m,
        sol.fraction,
        tuple(sol.pivot_rad),
    )


def contact_set(
    robot: RobotSpec, obj: ObjectSpec, sol: GraspSolution, prm: GraspParams | None = None
) -> tuple[GraspParams, list]:
    """The object's parameters (the candidate's ``prm``, else built) and the contacts of a solution
    (fingers at their pivots, then the torus ring), capped by the object's largest tolerated
    contact force."""
    if prm is None:
        prm = GraspParams(robot, sol.finger_set, obj, TipState(sol.tip_m, sol.zeta_m), sol.roll_rad)
    design, fg = prm.fingers.design, prm.fingers.geom
    cfg = config_of(sol)
    limit = prm.fmax_n
    return prm, finger_contacts(robot, design, fg, prm.shape, cfg, limit) + torus_contacts(robot, prm.shape, cfg, limit)


def force_check(robot: RobotSpec, obj: ObjectSpec, sol: GraspSolution, contacts=None) -> ForceCheck:
    """The contact-force SOCP of a solution (``contacts``: its :func:`contact_set`, else computed):
    its weight, and the margin over every disturbance wrench of
    :func:`~vine_plan.planning.forces.disturbance_wrenches`."""
    prm, contacts = contacts or contact_set(robot, obj, sol)
    com = np.array([0.0, sol.seating_m, 0.0]) + prm.com_m
    wrenches, labels = disturbance_wrenches(prm.shape, sol.seating_m, com)
    return check_contact_forces(contacts, com, prm.weight_n, obj.friction, robot.contact_patch_m, wrenches, labels)


def pull_out_force(
    robot: RobotSpec, obj: ObjectSpec, sol: GraspSolution, finger_pressure_pa: float, body_pressure_pa: float
) -> float:
    """The largest distal pull [N] a grasp's geometry resists at the given pressures, the object
    weightless (paper Fig. 5G: pulled along the robot's axis by a force gauge)."""
    from dataclasses import replace

    at = replace(sol, finger_pressure_pa=finger_pressure_pa, body_pressure_pa=body_pressure_pa)
    prm, contacts = contact_set(robot, obj, at)
    com = np.array([0.0, sol.seating_m, 0.0]) + prm.com_m
    f = check_contact_forces(contacts, com, np.zeros(3), obj.friction, robot.contact_patch_m, [PULL_OUT])
    return f.margin_n


def recheck_grasp(robot: RobotSpec, obj: ObjectSpec, sol: GraspSolution, prm: GraspParams | None = None) -> list[str]:
    """Re-check a solution with the model functions outside the optimizer (dense samples, exact
    distances; ``prm``: the candidate's parameters, else built); the list of violated claims
    (empty when every constraint it claims holds)."""
    out: list[str] = []
    state = TipState(sol.tip_m, sol.zeta_m)
    if prm is None:
        prm = GraspParams(robot, sol.finger_set, obj, state, sol.roll_rad)
    tool, design, fg = prm.fingers.tool, prm.fingers.design, prm.fingers.geom
    out += state_violations(robot, state)
    for ch, p in ((tool.pressure_channel, sol.finger_pressure_pa), ("body", sol.body_pressure_pa)):
        try:
            check_pressure(robot, ch, p)
        except Exception as e:  # noqa: BLE001 - collected as a reason
            out.append(str(e))
    cfg = config_of(sol)
    for pair, depth in penetrations(fg, prm.shape, cfg).items():
        if depth > TOUCH_M:
            out.append(f"{pair.replace('_', '-')} overlap of {depth / MM:.2f} mm")
    if sol.bending_rad > float(design.bending(sol.finger_pressure_pa)) + 1e-6:
        out.append("fingers bent beyond their free shape")
    centre = cross_section_to_base(robot, state, tool.azimuth_rad, np.array([0.0, sol.seating_m]))
    if np.linalg.norm(centre - np.asarray(obj.position_m)) > 1e-5:
        out.append("the object centre is not on the gripper axis")
    credit = credited_pivot(robot, design)
    for side, sx, phi in (("right", 1.0, sol.pivot_rad[0]), ("left", -1.0, sol.pivot_rad[1])):
        if not -1e-7 <= phi <= credit + 1e-7:
            out.append(f"{side} finger pivot {phi / DEG:.2f} deg outside 0-{credit / DEG:.2f} deg (credited)")
        tip = finger_axis(fg, sol.toroid_rad, sol.bending_rad, pivot_rad=phi)[-1]
        if collision_margin(tip_heading(fg, sol.toroid_rad, sol.bending_rad, phi)) < -1e-6:
            out.append(f"{side} fingertip past the collision angle")
        if sol.mode == "enclosure":
            if enclosure_margin(sol.toroid_rad, sol.bending_rad, fg.offset_rad - phi) < -1e-6:
                out.append(f"enclosure condition violated ({side} finger)")
            if beyond_widest_margin(fg, tip[1], sol.seating_m, prm.widest.top_m) < -1e-5:
                out.append(f"{side} fingertip short of the object's widest section")
            if extraction_margin(fg, tip[0], prm.widest.half_width_m) < -1e-5:
                out.append(f"{side} fingertip wider than the object")
        elif side == "right":  # the modelled contact; the left finger's is gated by its gap
            gap = float(sdf(prm.shape, sx * tip[0], tip[1], 0.0, sol.seating_m)) - fg.thickness_m / 2
            if abs(gap) > TOUCH_M:
                out.append(f"fingertips do not touch the object (gap {gap / MM:.2f} mm)")
    if obj.surface is not None:  # the plan is on the fitted solid; the fingers must clear the real surface
        out += surface_violations(obj.surface, finger_tubes(robot, prm, sol), fg.thickness_m / 2)
    return out


def _to_base(robot: RobotSpec, prm: GraspParams, sol: GraspSolution):
    """Finger-frame points (..., 3) to the base frame, for a solution."""
    u, n, v = prm.frame
    g = np.asarray(sol.tip_m, float) - robot.torus_radius_m * n

    def base(p):
        p = np.asarray(p, float)
        return g + p[..., :1] * u + p[..., 1:2] * n + p[..., 2:3] * v

    return base


def finger_tubes(robot: RobotSpec, prm: GraspParams, sol: GraspSolution, n: int = 129) -> list[tuple[str, np.ndarray]]:
    """Each finger's axis, dense and deflected at its pivot, base frame [m] (name, (n, 3))."""
    base, fg = _to_base(robot, prm, sol), prm.fingers.geom
    out = []
    for i, (side, sx) in enumerate((("R", 1.0), ("L", -1.0))):
        axis = finger_axis(fg, sol.toroid_rad, sol.bending_rad, n, float(sol.pivot_rad[i]))
        out.append(
            (f"{sol.finger_set} {side}", base(np.column_stack([sx * axis[:, 0], axis[:, 1], np.zeros(len(axis))])))
        )
    return out


def surface_report(robot: RobotSpec, obj: ObjectSpec, sol: GraspSolution, prm: GraspParams, points_mm) -> dict:
    """The grasp against the real surface: the fingers' least clearance and where, each reported
    contact's distance from the surface (mm), and the fit it was planned on."""
    surf = obj.surface
    w = finger_clearance(surf, finger_tubes(robot, prm, sol), prm.fingers.geom.thickness_m / 2)
    d = surf.distance(np.asarray(points_mm, float).reshape(-1, 3) * MM) if len(points_mm) else np.zeros(0)
    return {
        "kind": surf.kind,
        "source_file": surf.source,
        "sha256": surf.sha256,
        "tolerance_mm": round(surf.tolerance_m / MM, 4),
        "fit": dict(obj.fit or {}),
        "finger_clearance_mm": round(w["clearance_m"] / MM, 4),
        "closest_finger": w["finger"],
        "closest_point_mm": np.round(w["point_m"] / MM, 4).tolist(),
        "contact_distance_mm": np.round(d / MM, 4).tolist(),
    }


def grasp_geometry(robot: RobotSpec, obj: ObjectSpec, sol: GraspSolution, force: ForceCheck, contacts=None) -> dict:
    """What the grasp looks like, base frame, mm: the fingers' axes with their thickness, the
    object, the torus and the contacts (``contacts``: the candidate's :func:`contact_set`) with
    the forces that hold the weight, so anyone can check non-penetration and equilibrium with
    their own code."""
    prm, contacts = contacts or contact_set(robot, obj, sol)
    design, fg = prm.fingers.design, prm.fingers.geom
    n = prm.frame[1]
    g = np.asarray(sol.tip_m, float) - robot.torus_radius_m * n
    base = _to_base(robot, prm, sol)

    k_rot = float(pivot_stiffness(robot, design, sol.body_pressure_pa, sol.finger_pressure_pa))
    credit = credited_pivot(robot, design)
    fingers = []
    for i, (side, sx) in enumerate((("R", 1.0), ("L", -1.0))):
        phi = float(sol.pivot_rad[i])
        axis = finger_axis(fg, sol.toroid_rad, sol.bending_rad, pivot_rad=phi)  # the deflected finger
        pts = np.column_stack([sx * axis[:, 0], axis[:, 1], np.zeros(len(axis))])
        c, (f, _) = contacts[i], force.forces[i]
        arm = np.asarray(c.point) - np.asarray(c.base)
        fingers.append(
            {
                "name": f"{sol.finger_set} {side}",
                "points_mm": np.round(base(pts) / MM, 4).tolist(),
                "thickness_mm": round(fg.thickness_m / MM, 4),
                "length_mm": round(design.length_m / MM, 4),
                "pivot_deg": round(phi / DEG, 6),
                "pivot_stiffness_nm_per_rad": round(k_rot, 6),
                "passive_moment_nm": round(k_rot * phi, 8),
                "active_moment_nm": round(c.m_active, 8),
                "blocking_moment_nm": round(c.m_block, 8),
                "tip_travel_mm": round(float(tip_travel(design, phi)) / MM, 4),
                "credited_tip_travel_mm": round(float(tip_travel(design, credit)) / MM, 4),
                # the reported force's moment about the base, closing sense (finger-plane normal)
                "moment_nm": round(float(sx * (arm[0] * f[1] - arm[1] * f[0])), 8),
            }
        )
    geo_obj = {
        "shape": obj.shape,
        "center_mm": np.round(np.asarray(obj.position_m) / MM, 4).tolist(),
        "axis": np.round(np.asarray(obj.axis), 6).tolist(),
    }
    geo_obj.update(obj.dimensions_mm())
    out_contacts = []
    for c, (f, tau) in zip(contacts, force.forces, strict=True):
        if c.gap_m > TOUCH_M:
            continue
        out_contacts.append(
            {
                "on": sol.finger_set + c.on[len("finger") :] if c.on.startswith("finger") else "torus",
                "point_mm": np.round(base(c.point) / MM, 4).tolist(),
                "normal": np.round(c.normal @ prm.frame, 6).tolist(),
                "force_n": np.round(f @ prm.frame, 6).tolist(),
                "normal_force_n": round(float(f @ c.normal), 6),
                "torsion_nm": round(tau, 8),
                "gap_mm": round(c.gap_m / MM, 4),
            }
        )
    if obj.surface is not None:
        geo_obj["surface"] = surface_report(robot, obj, sol, prm, [c["point_mm"] for c in out_contacts])
    return {
        "geometry": {
            "fingers": fingers,
            "object": geo_obj,
            "torus": {
                "center_mm": np.round(g / MM, 4).tolist(),
                "axis": np.round(n, 6).tolist(),
                "ring_radius_mm": round(robot.torus_radius_m / MM, 4),
                "tube_radius_mm": round(robot.torus_radius_m / MM, 4),
            },
        },
        "weight_n": np.round(prm.weight_n @ prm.frame, 6).tolist(),
        "center_of_mass_mm": np.round(base(np.array([0.0, sol.seating_m, 0.0]) + prm.com_m) / MM, 4).tolist(),
        "contacts": out_contacts,
    }
