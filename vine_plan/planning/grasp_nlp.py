"""The joint grasp NLP in CasADi, solved by IPOPT (issue 4; MODEL.md §5–6).

One problem per (robot, finger set, grasp mode), built once with the object as
parameters (:func:`build_grasp_nlp`, cached), solved per object (:func:`solve_grasp_nlp`).

Decision variables: tip position P_E (3), membrane offset ζ of the reference mark (sets
the finger set's toroid angle), finger pressure, body pressure, seating depth y_c (the
object centre's height above the distal-plane centre, along the tip direction) and a
robustness level t ∈ [0, 1].

Constraints, all through the model code: the object centre lies on the gripper axis
(G + y_c n_E = c); the grasp mode's conditions (enclosure: enclosure margin, torus
clearance, fingertip height, no extraction, no crossing, no penetration, collision angle,
holding capacity; fingertip: contact, friction cone, friction capacity, torsion of an
offset centre of mass); pressure ranges; no-slip roller traction; collapse margin with
the object's mass at the tip; workspace (length, bend); membrane inventory; every tool
before the rollers; a fragile object's force cap. Robustness margins are scaled so that
t = 1 is a comfortable grasp; the objective maximizes t first, then prefers low pressures
and short motion from the start state.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import Enum
from functools import lru_cache

import numpy as np

from vine_plan.models.body import G as GRAVITY
from vine_plan.models.body import collapse_margin, max_unsupported_span, pullout_force, traction_margin
from vine_plan.models.fingers import FingerDesign, arc_point, finger_of
from vine_plan.models.grasp import (
    COLLISION_LIMIT_RAD,
    best_enclosable_radius,
    decompose_force,
    enclosure_margin,
    fingertip_force_direction,
    max_enclosable_radius,
)
from vine_plan.models.kinematics import (
    Geometry,
    TipState,
    distal_frame_xyz,
    rotate_planar_xyz,
    spans_xyz,
    travel_from_spans,
    wall_span_xyz,
)
from vine_plan.models.objects import ObjectSpec
from vine_plan.models.torus import finger_base, fingertip, toroid_angle, zeta_for_toroid
from vine_plan.robot import RobotSpec
from vine_plan.units import KPA

MODES = ("enclosure", "fingertip")
SAMPLES = 16
"""Centerline samples used by the crossing and penetration constraints (besides the tip)."""
CLEARANCE_M = 1.5e-3
"""Clearance kept between finger centerline samples and the object, covering the gaps
between samples [m]."""
P_NAMES = (
    "cx",
    "cy",
    "cz",
    "r",
    "mass",
    "mu",
    "torque",
    "lever",
    "couple",
    "fmax",
    "sx",
    "sy",
    "sz",
    "szeta",
    "ax",
    "ay",
    "az",
    "bx",
    "by",
    "bz",
)
LIFT_M = 0.05
"""Withdrawal after the grasp when the object has no place target [m]."""
MIN_GRASP_PRESSURE_PA = 10e3
"""Lowest finger pressure for a grasp [Pa]: the fingers are limp until inflated (paper,
Stowable pleated fingers); assumption: 10 kPa inflates them to full diameter."""


class Status(Enum):
    """Outcome of one candidate."""

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    PRECHECK_FAILED = "precheck_failed"
    SOLVER_FAILED = "solver_failed"


@dataclass(frozen=True)
class GraspSolution:
    """A candidate's answer: values in SI units, diagnostics and timings."""

    finger_set: str
    """Finger set name."""
    mode: str
    """``enclosure`` or ``fingertip``."""
    status: Status
    """Outcome."""
    reason: str = ""
    """Why it failed, or the binding limits when it succeeded."""
    objective: float = math.nan
    """Objective value (lower is better)."""
    robustness: float = 0.0
    """Robustness level t reached, 0–1."""
    tip_m: np.ndarray | None = None
    """Grasp tip position [m], shape (3,)."""
    zeta_m: float = math.nan
    """Membrane offset of the reference mark at the grasp [m]."""
    toroid_rad: float = math.nan
    """Toroid angle of the finger set [rad]."""
    finger_pressure_pa: float = math.nan
    """Finger pressure [Pa]."""
    body_pressure_pa: float = math.nan
    """Body pressure [Pa]."""
    seating_m: float = math.nan
    """Object centre height above the distal-plane centre [m]."""
    bending_rad: float = math.nan
    """Finger bending at the chosen pressure [rad]."""
    binding: tuple[str, ...] = ()
    """Constraints active at the solution."""
    stats: dict = field(default_factory=dict)
    """Solver statistics: iterations, return status, time."""

    @property
    def feasible(self) -> bool:
        """Whether the candidate found a grasp."""
        return self.status is Status.OPTIMAL


@dataclass
class GraspNLP:
    """A built problem: the CasADi solver, its constraint labels and bounds."""

    robot: RobotSpec
    finger_set: str
    mode: str
    solver: object
    labels: list[str]
    lbg: np.ndarray
    ubg: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    g_fn: object
    x_names: tuple[str, ...] = ("px", "py", "pz", "zeta", "p_finger_kpa", "p_body_kpa", "seat", "t")


def _mass_scale(mass):
    return mass * GRAVITY + 1e-3


def build_grasp_nlp(robot: RobotSpec, finger_set: str, mode: str) -> GraspNLP:
    """Build the NLP for one finger set and mode (inspectable; solve with :func:`solve_grasp_nlp`)."""
    import casadi as ca

    if mode not in MODES:
        raise ValueError(f"mode {mode!r}: must be one of {MODES}")
    tool = robot.tool(finger_set)
    design = finger_of(robot, finger_set)
    geom = Geometry.of(robot)
    rt = robot.torus_radius_m
    off = tool.anchor_offset_rad
    pf_ch = robot.pressure[tool.pressure_channel]
    pb_ch = robot.pressure["body"]

    x = ca.SX.sym("x", 8)
    px, py, pz, zeta, pf_kpa, pb_kpa, yc, t = (x[i] for i in range(8))
    pf, pb = pf_kpa * KPA, pb_kpa * KPA  # pressures are decided in kPa (scaling), modelled in Pa
    prm = ca.SX.sym("p", len(P_NAMES))
    (cx, cy, cz, r, mass, mu, torque, lever, couple, fmax, sx, sy, sz, szeta, ax, ay, az, bx, by, bz) = (
        prm[i] for i in range(len(P_NAMES))
    )

    g: list[tuple[str, object, float, float]] = []

    def add(label, expr, lo=0.0, hi=math.inf):
        g.append((label, expr, lo, hi))

    nx, ny, nz, _ = distal_frame_xyz(px, py, pz)
    gx, gy, gz = px - rt * nx, py - rt * ny, pz - rt * nz
    add("object on the gripper axis (x)", gx + yc * nx - cx, 0.0, 0.0)
    add("object on the gripper axis (y)", gy + yc * ny - cy, 0.0, 0.0)
    add("object on the gripper axis (z)", gz + yc * nz - cz, 0.0, 0.0)

    theta = toroid_angle(rt, zeta + tool.material_m)
    bend = design.bending(pf)
    bx, by, bh = finger_base(rt, theta, off)
    kappa = design.curvature(pf)
    tipx, tipy, tiph = arc_point(bx, by, bh, kappa, design.length_m)
    pts = [arc_point(bx, by, bh, kappa, design.length_m * k / SAMPLES)[:2] for k in range(1, SAMPLES)]
    load = _mass_scale(mass)

    for k, (qx, _qy) in enumerate(pts, start=1):
        add(f"no crossing of the midline (point {k})", qx)
    add("no crossing of the midline (tip)", tipx)
    for k, (qx, qy) in enumerate(pts, start=1):
        add(f"no penetration of the finger (point {k})", (qx * qx + (qy - yc) ** 2 - (r + CLEARANCE_M) ** 2) / (r * r))
    add("torus clearance", yc - ca.sqrt(r * r + 2 * r * rt))

    if mode == "enclosure":
        add("enclosure condition", enclosure_margin(theta, bend, off) / (20 * math.pi / 180) - t)
        add("fingertip height (beyond the widest section)", (tipy - yc) / (0.2 * r) - t)
        add("no extraction between the fingertips", (r - tipx) / (0.2 * r) - t)
        add("collision angle", COLLISION_LIMIT_RAD - (tiph - math.pi / 2))
        add("enclosure holding capacity", (pullout_force(robot, pb, "enclosure") - load) / load - t)
        add("no penetration of the finger (tip)", (tipx * tipx + (tipy - yc) ** 2 - (r + CLEARANCE_M) ** 2) / (r * r))
    else:
        d = ca.sqrt(tipx * tipx + (tipy - yc) ** 2)
        add("fingertip contact", (d - r) / r, 0.0, 0.0)
        fx, fy = fingertip_force_direction(tiph)
        fn, ft = decompose_force(fx, fy, tipx / d, (tipy - yc) / d)
        add("fingertip pushes into the object", fn - 0.2)
        add("friction cone (+)", (mu * fn - ft) / mu - t)
        add("friction cone (-)", (mu * fn + ft) / mu - t)
        force = design.blocking_force(pf)
        cap = 2 * force * (mu * fn - ca.fabs(ft))
        need = load + couple / r  # weight plus the friction couple for the moment off the contact axis
        add("friction holding capacity", (cap - need) / need - t)
        add("fingertip holding capacity", (pullout_force(robot, pb, "fingertip") - load) / load - t)
        tcap = 2 * (2.0 / 3.0) * mu * robot.contact_patch_m * force * fn
        # moment of the weight about the contact line: the centre-of-mass offset plus the
        # seating offset of the object centre from the line through both fingertips
        moment = torque + (yc - tipy) * lever
        scale = ca.fabs(torque) + 1e-4
        add("torsion about the contact line (+)", (tcap - moment) / scale - t)
        add("torsion about the contact line (-)", (tcap + moment) / scale - t)
    add("fragile object: contact force", fmax - design.blocking_force(pf))

    # Body, workspace and membrane: at the grasp and at the end of the carry (tip a + b y_c,
    # membrane held), so the whole sequence stays within them.
    add("roller traction (no slip)", traction_margin(robot, pb) / 100.0)
    up = [-v for v in robot.gravity_dir]
    home_spans = spans_xyz(geom, *robot.home_tip_m)
    carry = (ax + bx * yc, ay + by * yc, az + bz * yc)
    for where, (qx, qy, qz) in (("grasp", (px, py, pz)), ("carry", carry)):
        walls = spans_xyz(geom, qx, qy, qz)
        mx, my, mz, _ = distal_frame_xyz(qx, qy, qz)
        sin_b = mx * up[0] + my * up[1] + mz * up[2]
        beta = ca.atan2(sin_b, ca.sqrt(ca.fmax(1 - sin_b * sin_b, 1e-9)))
        for i in range(1, 5):
            length = walls[i] + rt
            add(f"body length within deployable at the {where} (w{i})", robot.deployable_length_m - length)
            add(f"body length above minimum at the {where} (w{i})", length - robot.min_length_m)
            add(
                f"collapse margin with the object at the {where} (w{i})",
                collapse_margin(robot, pb, length, mass, beta) * 10,
            )
        add(f"bend angle limit at the {where}", mz - math.cos(robot.max_bend_rad))
        d_home = travel_from_spans(home_spans, robot.home_zeta_m, walls, zeta)
        add(f"membrane on the tail spool at the {where}", robot.spool_stock_m - d_home[0])
        for i in range(1, 5):
            res = robot.reservoir_home_m - d_home[i]
            add(f"wall reservoir w{i} not empty at the {where}", res)
            add(f"wall reservoir w{i} not overfull at the {where}", robot.reservoir_capacity_m - res)
        for other in robot.tools:
            lw = wall_span_xyz(geom, qx, qy, qz, other.azimuth_rad)
            add(
                f"tool {other.name} before the rollers at the {where}",
                robot.torus_length_m / 2 + lw - (zeta + other.material_m),
            )

    motion = (px - sx) ** 2 + (py - sy) ** 2 + (pz - sz) ** 2 + (zeta - szeta) ** 2
    objective = -10.0 * t + 0.5 * (pf / pf_ch.max_pa) ** 2 + 0.5 * (pb / pb_ch.max_pa) ** 2 + 0.5 * motion / 0.1**2
    gexpr = ca.cse(ca.vertcat(*[e for _, e, _, _ in g]))  # the models share many subexpressions
    nlp = {"x": x, "p": prm, "f": objective, "g": gexpr}
    opts = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.tol": 1e-6,
        "ipopt.max_iter": 80,
        "ipopt.acceptable_tol": 1e-6,
        # the KKT systems are tiny and well scaled (pressures in kPa): MUMPS's own scaling only costs time
        "ipopt.mumps_permuting_scaling": 0,
        "ipopt.mumps_scaling": 0,
    }
    solver = ca.nlpsol(f"grasp_{finger_set}_{mode}", "ipopt", nlp, opts)

    big = 10.0
    zlo = zeta_for_toroid(rt, 0.0) - tool.material_m
    zhi = zeta_for_toroid(rt, math.pi) - tool.material_m
    pb_lo = max(pb_ch.min_pa, robot.eversion_threshold_pa)
    lbx = np.array([-big, -big, 1e-3, zlo, max(pf_ch.min_pa, MIN_GRASP_PRESSURE_PA) / KPA, pb_lo / KPA, 0.0, 0.0])
    ubx = np.array([big, big, big, zhi, pf_ch.max_pa / KPA, pb_ch.max_pa / KPA, 1.0, 1.0])
    return GraspNLP(
        robot=robot,
        finger_set=finger_set,
        mode=mode,
        solver=solver,
        labels=[lab for lab, *_ in g],
        lbg=np.array([lo for _, _, lo, _ in g]),
        ubg=np.array([hi for *_, hi in g]),
        lbx=lbx,
        ubx=ubx,
        g_fn=ca.Function("g", [x, prm], [gexpr]),
    )


_CACHE: dict[tuple[str, str, str], GraspNLP] = {}


def grasp_nlp(robot: RobotSpec, finger_set: str, mode: str) -> GraspNLP:
    """The built NLP for (robot, finger set, mode), built on first use and reused."""
    key = (robot.hash, finger_set, mode)
    if key not in _CACHE:
        _CACHE[key] = build_grasp_nlp(robot, finger_set, mode)
    return _CACHE[key]


class GraspParams:
    """Per-object parameters of the NLP, computed from the object and the finger set."""

    def __init__(self, robot: RobotSpec, finger_set: str, obj: ObjectSpec, start: TipState) -> None:
        tool = robot.tool(finger_set)
        c = np.asarray(obj.position_m, float)
        n = c / np.linalg.norm(c)
        u = np.array(rotate_planar_xyz(*n, math.cos(tool.azimuth_rad), math.sin(tool.azimuth_rad)))
        self.lateral = u
        self.radius_m = obj.half_width_m(u)
        gvec = np.asarray(robot.gravity_dir) * GRAVITY * obj.mass_kg
        moment = np.cross(np.asarray(obj.com_offset_m), gvec)
        self.torque_nm = float(np.dot(u, moment))
        """Moment of the offset centre of mass about the contact axis [N m] (patch torsion)."""
        self.lever_n = float(np.dot(u, np.cross(n, gvec)))
        """Moment about the contact axis per metre of seating offset along n_E [N m/m]."""
        self.couple_nm = float(np.linalg.norm(moment - np.dot(u, moment) * u))
        """Its part off the contact axis [N m], resisted by a friction couple across the contacts."""
        fmax = obj.max_contact_force_n if obj.max_contact_force_n is not None else 1e3
        self.fmax_n = fmax
        self.mass_kg = obj.mass_kg
        self.friction = obj.friction
        rt = robot.torus_radius_m
        if obj.place_m is not None:  # carry: the object centre goes to the place target
            pl = np.asarray(obj.place_m, float)
            pn = pl / np.linalg.norm(pl)
            carry_a, carry_b = pl + rt * pn, -pn
        else:  # lift: withdraw along the tip direction
            carry_a, carry_b = c + (rt - LIFT_M) * n, -n
        self.carry = (carry_a, carry_b)
        self.vector = np.array(
            [
                *c,
                self.radius_m,
                obj.mass_kg,
                obj.friction,
                self.torque_nm,
                self.lever_n,
                self.couple_nm,
                fmax,
                *start.tip_m,
                start.zeta_m,
                *carry_a,
                *carry_b,
            ]
        )


@lru_cache(maxsize=16)
def _coarse_maps(design: FingerDesign, rt: float, offset: float):
    """Per design: a coarse max-radius map, and the fingertip positions/headings on the same grid."""
    p = np.arange(MIN_GRASP_PRESSURE_PA, design.max_pressure_pa + 1.0, 2.5e3)
    th = np.arange(0.0, math.pi + 1e-9, math.radians(2.0))
    radius = max_enclosable_radius(design, rt, p[:, None], th[None, :], offset)
    tx, ty, th_tip = fingertip(design, rt, th[None, :], p[:, None], offset)
    return p, th, radius, tx, ty, th_tip


@lru_cache(maxsize=16)
def largest_enclosable_radius(design: FingerDesign, rt: float, offset: float) -> tuple[float, float, float]:
    """(radius [m], pressure [Pa], toroid [rad]) of the largest object the design encloses at any
    grasp pressure (band edges found by bisection)."""
    best = (0.0, math.nan, math.nan)
    for p in np.arange(MIN_GRASP_PRESSURE_PA, design.max_pressure_pa + 1.0, 2.5e3):
        b = best_enclosable_radius(design, rt, float(p), offset)
        if not math.isnan(b.radius_m) and b.radius_m > best[0]:
            best = (b.radius_m, float(p), b.toroid_rad)
    return best


def precheck(nlp: GraspNLP, prm: GraspParams) -> str:
    """A clear reason why the candidate cannot work, from exact bounds, or ``""``."""
    robot = nlp.robot
    design = finger_of(robot, nlp.finger_set)
    tool = robot.tool(nlp.finger_set)
    fmax = min(float(design.blocking_force(nlp.ubx[4] * KPA)), prm.fmax_n)
    weight = prm.mass_kg * GRAVITY
    r = prm.radius_m
    rt = robot.torus_radius_m
    c = prm.vector[:3]
    n = c / np.linalg.norm(c)
    shortest = max(float(np.linalg.norm(c)) - design.length_m - rt - r, robot.min_length_m)
    up = -np.asarray(robot.gravity_dir)
    beta = math.asin(max(-1.0, min(1.0, float(np.dot(n, up)))))
    if collapse_margin(robot, nlp.ubx[5] * KPA, shortest, prm.mass_kg, beta) < 0:
        return (
            f"the body would collapse carrying {prm.mass_kg * 1e3:.0f} g at {float(np.linalg.norm(c)) * 1e3:.0f} mm "
            f"from the base even at the highest body pressure {nlp.ubx[5]:g} kPa (longest unsupported span "
            f"{max_unsupported_span(robot, nlp.ubx[5] * KPA, prm.mass_kg, beta) * 1e3:.0f} mm)"
        )
    if nlp.mode == "enclosure":
        big, _, _ = largest_enclosable_radius(design, robot.torus_radius_m, tool.anchor_offset_rad)
        if r > big:
            return (
                f"object width {2 * r * 1e3:.0f} mm across {nlp.finger_set} exceeds the largest enclosable "
                f"{2 * big * 1e3:.0f} mm: the fingertips cannot reach beyond its widest section"
            )
        cap = float(pullout_force(robot, nlp.ubx[5] * KPA, "enclosure"))
        if cap < weight:
            return (
                f"weight {weight:.2f} N exceeds the enclosure holding capacity {cap:.2f} N at the highest body pressure"
            )
    else:
        tcap = 2 * (2.0 / 3.0) * prm.friction * robot.contact_patch_m * fmax
        if abs(prm.torque_nm) > tcap:
            return (
                f"rotational slip: the offset centre of mass makes {abs(prm.torque_nm):.4f} N m about the contact "
                f"axis, above the fingertips' torsional capacity {tcap:.4f} N m at full pressure"
            )
        _p, _, _, tx, ty, _ = _coarse_maps(design, rt, tool.anchor_offset_rad)
        reach = np.where(ty >= math.sqrt(r * r + 2 * r * rt), tx, -np.inf)
        if not np.any(np.abs(reach - r) < 0.01 * r + 2e-3):
            widest = float(np.max(reach)) if np.isfinite(np.max(reach)) else 0.0
            return (
                f"the fingertips of {nlp.finger_set} cannot touch both sides of an object {2 * r * 1e3:.0f} mm "
                f"wide in front of the torus (widest contact {2 * widest * 1e3:.0f} mm)"
            )
        cap = 2 * fmax * prm.friction
        need = weight + prm.couple_nm / r
        if cap < need:
            return (
                f"friction at the fingertips holds at most {cap:.2f} N (2 x mu {prm.friction:g} x "
                f"{fmax:.2f} N) but the object needs {need:.2f} N"
            )
    return ""


def _initial_guess(nlp: GraspNLP, prm: GraspParams) -> np.ndarray:
    """A seed near a grasp, from the cached coarse maps."""
    robot = nlp.robot
    tool = robot.tool(nlp.finger_set)
    design = finger_of(robot, nlp.finger_set)
    rt = robot.torus_radius_m
    c = prm.vector[:3]
    r = prm.radius_m
    n = c / np.linalg.norm(c)
    p, th, radius, tx, ty, _th_tip = _coarse_maps(design, rt, tool.anchor_offset_rad)
    floor = math.sqrt(r * r + 2 * r * rt)
    if nlp.mode == "enclosure":
        score = np.where(radius >= 1.05 * r, -np.abs(radius - 1.3 * r) - 0.5 * r * p[:, None] / p[-1], -np.inf)
        i, j = np.unravel_index(int(np.argmax(score)), score.shape)
        yc = 0.5 * (floor + ty[i, j]) if np.isfinite(score[i, j]) else floor + 0.3 * r
    else:
        score = np.where(ty >= floor, -np.abs(tx - r) / r - 0.2 * p[:, None] / p[-1], -np.inf)
        i, j = np.unravel_index(int(np.argmax(score)), score.shape)
        dx = min(float(tx[i, j]), r)
        yc = float(ty[i, j]) - math.sqrt(max(r * r - dx * dx, 0.0)) if np.isfinite(score[i, j]) else floor + 0.6 * r
        yc = max(yc, floor)
    pf, theta = float(p[i]) / KPA, float(th[j])
    tip = c - (yc - rt) * n
    zeta = zeta_for_toroid(rt, theta) - tool.material_m
    pb = 0.5 * (nlp.lbx[5] + nlp.ubx[5])
    return np.array([*tip, zeta, pf, pb, yc, 0.5])


def solve_grasp_nlp(nlp: GraspNLP, prm: GraspParams) -> GraspSolution:
    """Solve for one object; a failure is a value with its reason, never an exception."""
    t0 = time.perf_counter()
    reason = precheck(nlp, prm)
    if reason:
        stats = {
            "iterations": 0,
            "return_status": "precheck",
            "solve_time_ms": (time.perf_counter() - t0) * 1e3,
            "success": False,
        }
        return GraspSolution(nlp.finger_set, nlp.mode, Status.PRECHECK_FAILED, reason=reason, stats=stats)
    x0 = _initial_guess(nlp, prm)
    sol = nlp.solver(x0=x0, p=prm.vector, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
    elapsed = time.perf_counter() - t0
    st = nlp.solver.stats()
    x = np.asarray(sol["x"]).ravel()
    g = np.asarray(sol["g"]).ravel()
    stats = {
        "iterations": int(st.get("iter_count", -1)),
        "return_status": st.get("return_status", ""),
        "solve_time_ms": elapsed * 1e3,
        "success": bool(st.get("success", False)),
    }
    viol = np.maximum(nlp.lbg - g, 0) + np.maximum(g - nlp.ubg, 0)
    tool = nlp.robot.tool(nlp.finger_set)
    rt = nlp.robot.torus_radius_m
    common = {"finger_set": nlp.finger_set, "mode": nlp.mode, "stats": stats}
    if viol.max(initial=0) <= 1e-6 and x[7] >= -1e-9 and not stats["success"]:
        stats["note"] = "stopped at the iteration limit: feasible, optimality not proven"
    elif not stats["success"] or viol.max(initial=0) > 1e-6:
        worst = int(np.argmax(viol))
        status = (
            Status.INFEASIBLE if "Infeasible" in stats["return_status"] or viol.max() > 1e-6 else Status.SOLVER_FAILED
        )
        reason = (
            f"no {nlp.mode} grasp with {nlp.finger_set}: {nlp.labels[worst]} violated by {viol[worst]:.3g} "
            f"(IPOPT: {stats['return_status']})"
        )
        return GraspSolution(status=status, reason=reason, objective=float(sol["f"]), **common)
    active = tuple(
        lab
        for lab, gi, lo, hi in zip(nlp.labels, g, nlp.lbg, nlp.ubg, strict=True)
        if lo != hi and (abs(gi - lo) < 1e-5 or abs(gi - hi) < 1e-5)
    )
    design = finger_of(nlp.robot, nlp.finger_set)
    return GraspSolution(
        status=Status.OPTIMAL,
        reason="binding: " + ", ".join(active) if active else "no binding constraint",
        objective=float(sol["f"]),
        robustness=float(x[7]),
        tip_m=x[:3].copy(),
        zeta_m=float(x[3]),
        toroid_rad=float(toroid_angle(rt, x[3] + tool.material_m)),
        finger_pressure_pa=float(x[4]) * KPA,
        body_pressure_pa=float(x[5]) * KPA,
        seating_m=float(x[6]),
        bending_rad=float(design.bending(float(x[4]) * KPA)),
        binding=active,
        **common,
    )
