"""Grasp planning: from an object specification to a timed plan (issue 4).

:func:`plan_grasp` solves the joint NLP for every (finger set, grasp mode) candidate,
picks the best feasible one (robustness first, then objective), re-checks it with the
model functions outside the optimizer, checks its contact forces with an SOCP, builds
the task sequence (approach, transport, advance, inflate, carry, release, retract, stow)
and times it into a plan.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from vine_plan.errors import InfeasibleError
from vine_plan.models.body import check_pressure, pullout_force
from vine_plan.models.fingers import finger_of
from vine_plan.models.grasp import COLLISION_LIMIT_RAD, enclosure_margin, pair_config
from vine_plan.models.kinematics import TipState, validate_tip
from vine_plan.models.membrane import state_violations
from vine_plan.models.modes import walls_held_zeta
from vine_plan.models.objects import ObjectSpec, check_object_outside_robot
from vine_plan.models.torus import cross_section_to_base, finger_set_pose
from vine_plan.plan import Plan
from vine_plan.planning.forces import Contact, ForceCheck, check_contact_forces
from vine_plan.planning.grasp_nlp import LIFT_M, MODES, GraspParams, GraspSolution, grasp_nlp, solve_grasp_nlp
from vine_plan.planning.tasks import PlanBuilder
from vine_plan.robot import RobotSpec
from vine_plan.units import DEG, KPA, MM

APPROACH_CLEARANCE_M = 0.02
"""Gap kept between the tip and the object while the fingers are brought out [m]."""
RETRACT_EXTRA_M = 0.03
"""How far past the object the tip backs off after release [m]."""


@dataclass
class GraspResult:
    """Everything the planner decided, with timings."""

    obj: ObjectSpec
    candidates: list[GraspSolution]
    chosen: GraspSolution | None
    force: ForceCheck | None = None
    plan: Plan | None = None
    recheck: list[str] = field(default_factory=list)
    timings_ms: dict = field(default_factory=dict)
    why: str = ""

    @property
    def feasible(self) -> bool:
        """Whether a plan was made."""
        return self.plan is not None

    def summary(self) -> dict:
        """The JSON summary (units at the edge)."""
        c = self.chosen
        out: dict = {
            "object": self.obj.name,
            "feasible": self.feasible,
            "why": self.why,
            "candidates": [_candidate_dict(s) for s in self.candidates],
            "solve_time_ms": round(self.timings_ms.get("total", math.nan), 3),
            "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()},
        }
        if c is not None and c.feasible:
            out.update(
                {
                    "mode": c.mode,
                    "finger_set": c.finger_set,
                    "toroid_deg": round(c.toroid_rad / DEG, 3),
                    "finger_pressure_kpa": round(c.finger_pressure_pa / KPA, 3),
                    "body_pressure_kpa": round(c.body_pressure_pa / KPA, 3),
                    "bending_deg": round(c.bending_rad / DEG, 3),
                    "tip_mm": np.round(c.tip_m / MM, 3).tolist(),
                    "zeta_mm": round(c.zeta_m / MM, 3),
                    "seating_mm": round(c.seating_m / MM, 3),
                    "robustness": round(c.robustness, 4),
                    "margin_n": None if self.force is None else round(self.force.margin_n, 4),
                    "holds_weight": None if self.force is None else self.force.holds_weight,
                    "binding": list(c.binding),
                }
            )
        if self.plan is not None:
            out["duration_s"] = round(self.plan.duration_s, 3)
            out["segments"] = [{"kind": s.kind, "duration_s": s.duration_s} for s in self.plan.segments]
        return out


def _candidate_dict(s: GraspSolution) -> dict:
    d = {
        "finger_set": s.finger_set,
        "mode": s.mode,
        "status": s.status.value,
        "reason": s.reason,
        "iterations": s.stats.get("iterations"),
        "solve_time_ms": round(s.stats.get("solve_time_ms", 0.0), 3),
    }
    if s.feasible:
        d.update(
            objective=round(s.objective, 6),
            robustness=round(s.robustness, 4),
            toroid_deg=round(s.toroid_rad / DEG, 3),
            finger_pressure_kpa=round(s.finger_pressure_pa / KPA, 3),
            body_pressure_kpa=round(s.body_pressure_pa / KPA, 3),
        )
    return d


def recheck_grasp(robot: RobotSpec, obj: ObjectSpec, sol: GraspSolution) -> list[str]:
    """Re-check a solution with the model functions outside the optimizer; the list of
    violated claims (empty when every constraint it claims holds)."""
    out: list[str] = []
    tool = robot.tool(sol.finger_set)
    design = finger_of(robot, sol.finger_set)
    state = TipState(sol.tip_m, sol.zeta_m)
    out += state_violations(robot, state)
    for ch, p in ((tool.pressure_channel, sol.finger_pressure_pa), ("body", sol.body_pressure_pa)):
        try:
            check_pressure(robot, ch, p)
        except Exception as e:  # noqa: BLE001 - collected as a reason
            out.append(str(e))
    prm = GraspParams(robot, sol.finger_set, obj, state)
    r = prm.radius_m
    rt = robot.torus_radius_m
    c = pair_config(design, rt, sol.finger_pressure_pa, sol.toroid_rad, tool.anchor_offset_rad, n=64)
    tol = 1e-6
    if c.crossing[0]:
        out.append("a finger crosses the midline")
    pts = c.points[0]
    dist = np.sqrt(pts[:, 0] ** 2 + (pts[:, 1] - sol.seating_m) ** 2)
    if dist.min() < r - tol:
        out.append(f"a finger penetrates the object by {(r - dist.min()) / MM:.2f} mm")
    if sol.seating_m < math.sqrt(r * r + 2 * r * rt) - tol:
        out.append("the object overlaps the torus")
    centre = cross_section_to_base(robot, state, tool.azimuth_rad, np.array([0.0, sol.seating_m]))
    if np.linalg.norm(centre - np.asarray(obj.position_m)) > 1e-6:
        out.append("the object centre is not on the gripper axis")
    if sol.mode == "enclosure":
        if enclosure_margin(sol.toroid_rad, sol.bending_rad, tool.anchor_offset_rad) < -tol:
            out.append("enclosure condition violated")
        if c.tip[0, 1] < sol.seating_m - tol:
            out.append("fingertips below the object's widest section")
        if c.tip[0, 0] > r + tol:
            out.append("fingertip gap wider than the object")
        if c.tip_heading[0] - math.pi / 2 > COLLISION_LIMIT_RAD + tol:
            out.append("fingertips past the collision angle")
        if pullout_force(robot, sol.body_pressure_pa, "enclosure") < obj.mass_kg * 9.81 - 1e-6:
            out.append("weight above the enclosure holding capacity")
    return out


def _contacts(robot: RobotSpec, obj: ObjectSpec, sol: GraspSolution) -> list[Contact]:
    tool = robot.tool(sol.finger_set)
    design = finger_of(robot, sol.finger_set)
    state = TipState(sol.tip_m, sol.zeta_m)
    pose = finger_set_pose(robot, state, sol.finger_set, sol.finger_pressure_pa, n=64)
    c = np.asarray(obj.position_m, float)
    out = []
    if sol.mode == "fingertip":
        for k in range(2):
            tip = pose.tips_m[k]
            out.append(
                Contact(
                    tip,
                    (c - tip) / np.linalg.norm(c - tip),
                    float(design.blocking_force(sol.finger_pressure_pa)),
                    f"fingertip {k + 1}",
                )
            )
        return out
    cap = float(pullout_force(robot, sol.body_pressure_pa, "enclosure")) / 2
    for k in range(2):
        line = pose.centerlines_m[k]
        i = int(np.argmin(np.linalg.norm(line - c, axis=1)))
        out.append(Contact(line[i], (c - line[i]) / np.linalg.norm(c - line[i]), cap, f"finger {k + 1}"))
    rt = robot.torus_radius_m
    for sign, az in ((1, tool.azimuth_rad), (1, tool.azimuth_rad + math.pi)):
        centre_cs = np.array([sign * rt, 0.0])
        obj_cs = np.array([0.0, sol.seating_m])
        d = (obj_cs - centre_cs) / np.linalg.norm(obj_cs - centre_cs)
        p = cross_section_to_base(robot, state, az, centre_cs + rt * d)
        out.append(Contact(p, (c - p) / np.linalg.norm(c - p), math.inf, "torus"))
    return out


def plan_grasp(robot: RobotSpec, obj: ObjectSpec, start: TipState | None = None) -> GraspResult:
    """Plan a grasp of ``obj``; an infeasible object gives a result with ``plan = None`` and reasons."""
    t0 = time.perf_counter()
    start = TipState.home(robot) if start is None else start
    validate_tip(start.tip_m, "start tip")
    check_object_outside_robot(obj, robot, start.tip_m, obj.name)
    sets = [t.name for t in robot.tools_of("finger_set")]
    if not sets:
        raise InfeasibleError(f"robot {robot.name!r} has no finger set to grasp with")
    cands = []
    for fs in sets:
        prm = GraspParams(robot, fs, obj, start)
        for mode in MODES:
            cands.append(solve_grasp_nlp(grasp_nlp(robot, fs, mode), prm))
    t1 = time.perf_counter()

    feasible = sorted((c for c in cands if c.feasible), key=lambda c: (-round(c.robustness, 3), c.objective))
    result = GraspResult(obj, cands, None, timings_ms={"nlp": (t1 - t0) * 1e3})
    t_forces = t_seq = 0.0
    for cand in feasible:
        problems = recheck_grasp(robot, obj, cand)
        if problems:
            result.recheck.append(f"{cand.finger_set}/{cand.mode}: re-check failed: " + "; ".join(problems))
            continue
        ta = time.perf_counter()
        force = check_contact_forces(
            _contacts(robot, obj, cand),
            np.asarray(obj.position_m) + np.asarray(obj.com_offset_m),
            obj.mass_kg,
            obj.friction,
            robot.contact_patch_m,
            robot.gravity_dir,
            -cand.tip_m / np.linalg.norm(cand.tip_m),
        )
        tb = time.perf_counter()
        t_forces += tb - ta
        if not force.holds_weight:
            result.recheck.append(
                f"{cand.finger_set}/{cand.mode}: the contact forces cannot hold the object's "
                f"weight (friction cones and finger forces, SOCP: {force.status})"
            )
            continue
        try:
            plan = build_grasp_sequence(robot, obj, cand, start, robot.tool(cand.finger_set).pressure_channel)
        except InfeasibleError as e:
            result.recheck.append(f"{cand.finger_set}/{cand.mode}: {e}")
            t_seq += time.perf_counter() - tb
            continue
        t_seq += time.perf_counter() - tb
        result.chosen, result.force, result.plan = cand, force, plan
        break
    result.timings_ms.update(forces=t_forces * 1e3, sequence=t_seq * 1e3, total=(time.perf_counter() - t0) * 1e3)
    if result.chosen is None:
        reasons = [c.reason for c in cands if not c.feasible] + result.recheck
        result.why = "no feasible grasp: " + " | ".join(reasons)
        return result
    ch = result.chosen
    n_ok = len(feasible)
    result.why = (
        f"{ch.mode} grasp with {ch.finger_set}: robustness {ch.robustness:.2f}, objective {ch.objective:.3f}, "
        f"holds {result.force.margin_n:.2f} N more in every direction"
        + (f" (best of {n_ok} feasible)" if n_ok > 1 else " (the only feasible candidate)")
        + ("; rejected before it: " + " | ".join(result.recheck) if result.recheck else "")
    )
    result.plan.summary = result.summary()
    return result


def build_grasp_sequence(robot: RobotSpec, obj: ObjectSpec, sol: GraspSolution, start: TipState, channel: str) -> Plan:
    """Approach, transport, advance, inflate, carry, release, retract, stow."""
    c = np.asarray(obj.position_m, float)
    n = c / np.linalg.norm(c)
    prm = GraspParams(robot, sol.finger_set, obj, start)
    r = prm.radius_m
    grasp_tip = sol.tip_m
    front = float(np.dot(c, n)) - obj.half_width_m(n) - APPROACH_CLEARANCE_M  # tip front stays short of the object
    depth = min(float(np.dot(grasp_tip, n)), front) - 0.02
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
    back = carry_tip - (sol.seating_m + r + RETRACT_EXTRA_M) * cn
    b.move(
        "retract",
        TipState(back, walls_held_zeta(robot, b.state, back)),
        "inversion by the tail, walls held: the tip backs off and the fingers withdraw",
    )
    b.move("stow", TipState(back, start.zeta_m), f"cycle {sol.finger_set} back to its stored position")
    return b.build("grasp")
