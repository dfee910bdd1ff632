"""The grasp NLP written out: its variables, constraints, objective and bounds (MODEL.md §5–6).

:func:`formulate_grasp` writes the problem of one (robot, finger set, grasp mode) in CasADi
symbols, with the object as parameters; :mod:`vine_plan.planning.grasp_nlp` hands it to
IPOPT. Both vectors are laid out by name: the decision variables by :func:`variables`, the
object's parameters by :data:`~vine_plan.planning.grasp_params.PARAMS`.

Decision variables: tip position P_E (3), membrane offset ζ of the reference mark (sets
the finger set's toroid angle), finger pressure, body pressure, seating y_c (the object
centre's height above the distal-plane centre, along the tip direction), the fingers'
bending θ (below the free bending of the pressure when the object blocks them), where on
the pleats the fingers touch, a geometric robustness level t ∈ [0, 1] (the enclosure margins),
a load factor t_load ∈ [0, 20] (the object is held under (1 + t_load) times its weight: the
NLP maximizes what the grasp holds), each finger's outward pivot φ
about its base (0 up to the credited pivot; the finger's whole shape turns by it), and the
contact forces that hold the object: at both fingers and, in an enclosure, at the torus ring.

Every body and force law is the one of :mod:`vine_plan.models.contact` and
:mod:`vine_plan.models.grasp`, on the object's true solid (:mod:`vine_plan.models.shapes`),
so the contact-force SOCP and the re-check judge the same grasp: fingers as tubes of their
thickness outside the object, each other and the torus; the object outside the torus ring;
each finger touching the object (tangent along its pleats in an enclosure, at its tip in a
fingertip grasp); friction cones with soft-patch torsion; the moment of each finger's force
about its base equal to the active squeeze plus the pivot's stiffness times its deflection,
k_rot φ (no passive moment without the pivot that pays for it); every contact force within
the object's limit; torus forces only where the object touches the ring; and the object in
equilibrium under (1 + t_load) times its weight, with the weight's direction in the finger frame
from the mounting.

An enclosure also needs the paper's enclosure geometry (fingertips beyond the object's
widest section, their gap narrower than it, the enclosure condition); a fingertip grasp
keeps the object off the torus (contact near the fingertips only). Around both: pressure
ranges, roller traction, collapse with the object at the tip, workspace, membrane
inventory and every tool before the rollers, at the grasp and at the end of the carry.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from vine_plan.models.body import collapse_margin, pressure_range, traction_margin
from vine_plan.models.contact import (
    RING_SAMPLES,
    active_moment,
    blocking_moment,
    credited_pivot,
    finger_base,
    finger_normal_capacity,
    finger_point,
    friction_margin,
    gate,
    pivot_stiffness,
    ring_points,
    tip_heading,
    torsion_lever,
    torus_capacity,
    torus_gap,
)
from vine_plan.models.grasp import beyond_widest_margin, collision_margin, enclosure_margin, extraction_margin
from vine_plan.models.kinematics import (
    Geometry,
    body_lengths_xyz,
    distal_frame_xyz,
    launch_angle_xyz,
    roller_offset_xyz,
    spans_xyz,
    travel_from_spans,
)
from vine_plan.models.shapes import sdf
from vine_plan.models.torus import tool_toroid_angle, tool_zeta_for_toroid
from vine_plan.planning.grasp_params import OFF_TORUS_M, PARAMS, finger_geom
from vine_plan.planning.vector_layout import VectorLayout
from vine_plan.robot.spec import RobotSpec
from vine_plan.units import KPA

MODES = ("enclosure", "fingertip")
SAMPLES = 16
"""Samples along the pleats for the clearance constraints (plus the base point)."""
SDF_EPS = 1e-4
"""Smoothing of the object's distance function in the NLP [m]."""
MIN_GRASP_PRESSURE_PA = 10e3
"""Lowest finger pressure for a grasp [Pa]: the fingers are limp until inflated (paper,
Stowable pleated fingers); assumption: 10 kPa inflates them to full diameter."""
GEOM_VARS = ("px", "py", "pz", "zeta", "p_finger_kpa", "p_body_kpa", "seat", "bend", "fraction", "t", "t_load")
LOAD_FACTOR_MAX = 20.0
"""Largest load factor the NLP looks for: it holds the object under (1 + t_load) times its weight."""
"""The configuration variables (pressures in kPa, for scaling), in vector order."""
FINGER_FORCE = ("N", "T", "S", "tau", "pivot")
"""Per finger: normal and two friction forces [N], torsion over the patch's lever τ/e [N], and
the outward pivot φ of the finger about its base [rad] (its geometry turns by it)."""
TORUS_FORCE = ("load", "b1", "b2")
"""Per torus ring sample: the used fraction of its capacity and two friction fractions."""
FINGERS = (("R", "right", 1.0), ("L", "left", -1.0))
"""Variable tag, label and mirror sign of each finger."""


@lru_cache(maxsize=len(MODES))
def variables(mode: str) -> VectorLayout:
    """The decision variables of a mode's NLP, by name, in vector order (all scalars)."""
    names = list(GEOM_VARS)
    names += [f"finger {f} {c}" for f, _, _ in FINGERS for c in FINGER_FORCE]
    names += [f"finger {f} {c}+" for f, _, _ in FINGERS for c in FINGER_FORCE[:4]]  # the loaded case
    if mode == "enclosure":
        names += [f"torus {j} {c}{s}" for s in ("", "+") for j in range(RING_SAMPLES) for c in TORUS_FORCE]
    return VectorLayout((n, 1) for n in names)


@lru_cache(maxsize=1)
def _sdf_function():
    """CasADi function (point, centre height, shape) -> (distance, gradient) of the smoothed SDF."""
    import casadi as ca

    q = ca.SX.sym("q", 3)
    yc = ca.SX.sym("yc")
    s = ca.SX.sym("s", PARAMS.size_of("shape"))
    d = sdf(s, q[0], q[1], q[2], yc, SDF_EPS)
    return ca.Function("sdf", [q, yc, s], [d, ca.gradient(d, q)])


class _Constraints:
    """The constraint rows of an NLP: (label, expression, lower, upper)."""

    def __init__(self) -> None:
        self.rows: list[tuple[str, object, float, float]] = []

    def add(self, label: str, expr, lo: float = 0.0, hi: float = math.inf) -> None:
        self.rows.append((label, expr, lo, hi))


def _contact_constraints(g: _Constraints, robot: RobotSpec, finger_set: str, mode: str, v: dict, q: dict, d: dict):
    """The grasp itself: bodies clear of each other, contacts, force laws, equilibrium and the
    enclosure geometry."""
    import casadi as ca

    tool = robot.tool(finger_set)
    design, fg = finger_geom(robot, finger_set)
    rt = robot.torus_radius_m
    h2 = fg.thickness_m / 2
    sdf_fn = _sdf_function()
    px, py, pz, zeta, yc, bend, frac, t = (v[k] for k in ("px", "py", "pz", "zeta", "seat", "bend", "fraction", "t"))
    t_load = v["t_load"]
    pf, pb, load = d["pf"], d["pb"], d["load"]
    c, shape, weight, mu = q["center"], q["shape"], q["weight"], q["mu"]

    nx, ny, nz, _ = distal_frame_xyz(px, py, pz)
    gx, gy, gz = px - rt * nx, py - rt * ny, pz - rt * nz
    g.add("object on the gripper axis (x)", (gx + yc * nx - c[0]) * 100, 0.0, 0.0)
    g.add("object on the gripper axis (y)", (gy + yc * ny - c[1]) * 100, 0.0, 0.0)
    g.add("object on the gripper axis (z)", (gz + yc * nz - c[2]) * 100, 0.0, 0.0)

    theta = tool_toroid_angle(robot, tool, zeta)
    g.add("fingers bent no further than their free shape", design.bending(pf) - bend)
    pivot = {tag: v[f"finger {tag} pivot"] for tag, _, _ in FINGERS}
    bx, by, _ = finger_base(fg, theta)
    for tag, side, sx in FINGERS:  # each finger at its own pivot about the shared base geometry
        phi = pivot[tag]
        pts = [(bx, by)] + [finger_point(fg, theta, bend, k / SAMPLES, phi)[:2] for k in range(1, SAMPLES + 1)]
        # small allowances (well inside the contact tolerance) keep these from duplicating the
        # contact equality at a sample, or the right finger's constraint for a symmetric object
        allow = 0.1e-3 if side == "right" else 0.25e-3
        for k, (qx, qy) in enumerate(pts):
            if k > 0 or side == "right":  # the base point is the same for both
                g.add(f"{side} finger does not cross the midline (point {k})", (qx - h2) * 100)
            d, _ = sdf_fn(ca.vertcat(sx * qx, qy, 0.0), yc, shape)
            g.add(f"{side} finger clear of the object (point {k})", (d - h2 + allow) * 100)
            if k > 0:
                g.add(f"{side} finger clear of the torus (point {k})", (torus_gap(rt, qx, qy) - h2) * 100)
        g.add(f"collision angle ({side} finger)", collision_margin(tip_heading(fg, theta, bend, phi)))
    ring = ring_points(rt)
    ring_gap, ring_grad = [], []
    for j, core in enumerate(ring):
        d, grad = sdf_fn(ca.DM(core), yc, shape)
        ring_gap.append(d - rt)
        ring_grad.append(grad)
        if mode == "fingertip":  # an enclosure is seated on the ring (its height is fixed per object)
            g.add(f"object clear of the torus (ring {j * 360 // RING_SAMPLES} deg)", (d - rt - OFF_TORUS_M) * 100)

    # The finger contacts, each finger at its own pivot. Two load cases on the same geometry, as the
    # force SOCP judges them: the grasp as held (the weight alone; each closing moment exactly the
    # squeeze plus k_rot φ) and loaded ((1 + t_load) times the weight; the pivot may deflect up to
    # its credited pivot, the moment within [M_a, M_a + k_rot φ_credit]).
    m_a = active_moment(design, pf, bend)
    k_rot = pivot_stiffness(robot, design, pb, pf)
    m_credit = k_rot * credited_pivot(robot, design)
    m_b = blocking_moment(design, pf)
    e = torsion_lever(robot.contact_patch_m)
    cases = {"held": ([], weight), "loaded": ([], (1.0 + t_load) * weight)}  # (point, force, torsion)
    tips = {}
    for tag, side, sx in FINGERS:
        phi = pivot[tag]
        tips[tag] = finger_point(fg, theta, bend, 1.0, phi)
        cx, cy, ch = finger_point(fg, theta, bend, frac, phi)
        qf = ca.vertcat(sx * cx, cy, 0.0)
        d, grad = sdf_fn(qf, yc, shape)
        if side == "right":
            g.add("finger touches the object", (d - h2) * 100, 0.0, 0.0)
            if mode == "enclosure":
                tangent = grad[0] * ca.cos(ch) + grad[1] * ca.sin(ch)
                g.add("finger tangent to the object at the contact", tangent, 0.0, 0.0)
        n_in = -grad / ca.sqrt(ca.sumsqr(grad) + 1e-12)
        point = qf + d * n_in
        t1 = ca.vertcat(-n_in[1], n_in[0], 0.0) / ca.sqrt(n_in[0] ** 2 + n_in[1] ** 2 + 1e-12)
        t2 = ca.cross(n_in, t1)
        arm = point - ca.vertcat(sx * bx, by, 0.0)
        lever = ca.norm_2(arm) + 1e-4
        gate_f = gate(d - h2, 0.05) if side == "left" else 1.0
        m_p = k_rot * phi
        for case, suffix in (("held", ""), ("loaded", "+")):
            fn, ft, fs, tau = (v[f"finger {tag} {k}{suffix}"] for k in FINGER_FORCE[:4])
            force = fn * n_in + ft * t1 + fs * t2
            moment = sx * (arm[0] * force[1] - arm[1] * force[0])
            if case == "held":
                cap = finger_normal_capacity(m_b, m_p, lever) * gate_f
                g.add(f"{side} finger moment (squeeze + pivot stiffness x pivot)", (moment - m_a - m_p) * 10, 0.0, 0.0)
            else:
                cap = finger_normal_capacity(m_b, m_credit, lever) * gate_f
                g.add(f"{side} finger moment, loaded (squeeze to squeeze + credited pivot)", (moment - m_a) * 10)
                g.add(f"{side} finger moment, loaded (at most the credited pivot)", (m_a + m_credit - moment) * 10)
            label = "" if case == "held" else ", loaded"
            g.add(f"{side} finger normal force within capacity{label}", cap - fn)
            g.add(f"fragile object: {side} finger force{label}", q["fmax"] - fn)
            g.add(f"{side} finger friction cone{label}", friction_margin(mu, fn, ft, fs, tau, eps=1e-6))
            cases[case][0].append((point, force, e * tau * n_in))
    if mode == "enclosure":
        cap_t = torus_capacity(robot, pb)
        for j, core in enumerate(ring):
            n_in = -ring_grad[j] / ca.sqrt(ca.sumsqr(ring_grad[j]) + 1e-12)
            point = ca.DM(core) + (ring_gap[j] + rt) * n_in
            t1 = ca.cross(n_in, ca.DM([1.0, 0.0, 0.0]))
            t1 = t1 / ca.sqrt(ca.sumsqr(t1) + 1e-12)
            t2 = ca.cross(n_in, t1)
            # a used fraction of the contact's capacity (zero where the object does not touch),
            # friction inside the square inscribed in the cone: bounds only, no degenerate kinks
            for case, suffix in (("held", ""), ("loaded", "+")):
                used, b1, b2 = (v[f"torus {j} {k}{suffix}"] for k in TORUS_FORCE)
                fn = cap_t * q["ring_gate"][j] * used
                label = "" if case == "held" else ", loaded"
                g.add(f"fragile object: torus force (ring {j * 360 // RING_SAMPLES} deg){label}", q["fmax"] - fn)
                f1, f2 = fn * mu / math.sqrt(2) * b1, fn * mu / math.sqrt(2) * b2
                cases[case][0].append((point, fn * n_in + f1 * t1 + f2 * t2, ca.DM.zeros(3)))
    com_pt = ca.vertcat(0.0, yc, 0.0) + q["com"]
    for case, (contacts, applied) in cases.items():
        total_f = sum((f for _, f, _ in contacts), applied)
        total_m = sum((ca.cross(p - com_pt, f) + tq for p, f, tq in contacts), ca.DM.zeros(3))
        label = "" if case == "held" else ", loaded"
        for i, axis in enumerate("xyw"):
            g.add(f"object in equilibrium (force along {axis}{label})", total_f[i] / load, 0.0, 0.0)
        for i, axis in enumerate("xyw"):
            g.add(f"object in equilibrium (moment about {axis}{label})", total_m[i] / (load * 0.01), 0.0, 0.0)

    if mode == "enclosure":
        half_w, top_w = q["widest_half"], q["widest_top"]
        scale = 0.2 * half_w + 0.01
        for tag, side, _ in FINGERS:
            tipx, tipy, _ = tips[tag]
            # a finger pivoted outward by φ wraps as if its anchor offset were θ_offset − φ
            offset = fg.offset_rad - pivot[tag]
            g.add(f"enclosure condition ({side} finger)", enclosure_margin(theta, bend, offset) / math.radians(20) - t)
            g.add(f"{side} fingertip beyond the widest section", beyond_widest_margin(fg, tipy, yc, top_w) / scale - t)
            g.add(f"no extraction past the {side} fingertip", extraction_margin(fg, tipx, half_w) / scale - t)


def _body_constraints(g: _Constraints, robot: RobotSpec, v: dict, q: dict, d: dict) -> None:
    """Body, workspace and membrane: at the grasp and at the end of the carry (tip a + b y_c,
    membrane held), so the whole sequence stays within them."""
    geom = Geometry.of(robot)
    zeta, yc = v["zeta"], v["seat"]
    pb = d["pb"]
    g.add("roller traction (no slip)", traction_margin(robot, pb) / 100.0)
    home_spans = spans_xyz(geom, *robot.home_tip_m)
    a, b = q["carry_a"], q["carry_b"]
    carry = (a[0] + b[0] * yc, a[1] + b[1] * yc, a[2] + b[2] * yc)
    for where, (qx, qy, qz) in (("grasp", (v["px"], v["py"], v["pz"])), ("carry", carry)):
        beta = launch_angle_xyz(qx, qy, qz, q["up"], eps=1e-9)
        for i, length in enumerate(body_lengths_xyz(geom, qx, qy, qz), start=1):
            g.add(f"body length within deployable at the {where} (w{i})", robot.deployable_length_m - length)
            g.add(f"body length above minimum at the {where} (w{i})", length - robot.min_length_m)
            g.add(
                f"collapse margin with the object at the {where} (w{i})",
                collapse_margin(robot, pb, length, q["mass"], beta) * 10,
            )
        g.add(f"bend angle limit at the {where}", distal_frame_xyz(qx, qy, qz)[2] - math.cos(robot.max_bend_rad))
        d_home = travel_from_spans(home_spans, robot.home_zeta_m, spans_xyz(geom, qx, qy, qz), zeta)
        g.add(f"membrane on the tail spool at the {where}", robot.spool_stock_m - d_home[0])
        for i in range(1, 5):
            res = robot.reservoir_home_m - d_home[i]
            g.add(f"wall reservoir w{i} not empty at the {where}", res)
            g.add(f"wall reservoir w{i} not overfull at the {where}", robot.reservoir_capacity_m - res)
        for other in robot.tools:
            g.add(
                f"tool {other.name} before the rollers at the {where}",
                roller_offset_xyz(geom, qx, qy, qz, other.azimuth_rad) - (zeta + other.material_m),
            )


def _objective(robot: RobotSpec, finger_set: str, v: dict, q: dict, d: dict):
    """Robustness and load factor first, then low finger pressure (fragile objects, energy), short motion and
    small forces. Body pressure raises the pivots' stiffness and the torus's capacity (paper
    Fig. 5F-G: pull-out force rises with body pressure at every tested pressure), so it is
    never penalised: a slight reward takes the highest the body allows (traction, range)."""
    import casadi as ca

    pf_max = robot.pressure[robot.tool(finger_set).pressure_channel].max_pa
    pb_max = robot.pressure["body"].max_pa
    start, szeta = q["start_tip"], q["start_zeta"]
    px, py, pz, zeta = v["px"], v["py"], v["pz"], v["zeta"]
    motion = (px - start[0]) ** 2 + (py - start[1]) ** 2 + (pz - start[2]) ** 2 + (zeta - szeta) ** 2
    forces = ca.vertcat(*[v[f"finger {f} {k}"] for f, _, _ in FINGERS for k in FINGER_FORCE[:4]])
    return (
        -10.0 * v["t"]
        - 0.5 * v["t_load"]
        + 0.5 * (d["pf"] / pf_max) ** 2
        - 1.0 * d["pb"] / pb_max
        + 0.5 * motion / 0.1**2
        + 1e-3 * ca.sumsqr(forces) / d["load"] ** 2
    )


def _variable_bounds(robot: RobotSpec, finger_set: str, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the decision variables, before an object fixes the seat (see
    :func:`vine_plan.planning.grasp_seed.bounds`)."""
    tool = robot.tool(finger_set)
    design, _ = finger_geom(robot, finger_set)
    pf_ch = robot.pressure[tool.pressure_channel]
    big = 10.0
    lo = {
        "px": -big,
        "py": -big,
        "pz": 1e-3,
        "zeta": tool_zeta_for_toroid(robot, tool, 0.0),
        # a channel whose range ends below the inflation pressure is refused by the precheck
        "p_finger_kpa": min(max(pf_ch.min_pa, MIN_GRASP_PRESSURE_PA), pf_ch.max_pa) / KPA,
        "p_body_kpa": pressure_range(robot, "body")[0] / KPA,
        "seat": 0.0,
        "bend": 0.0,
        "fraction": 0.05 if mode == "enclosure" else 1.0,
        "t": 0.0,
        "t_load": 0.0,
    }
    hi = {
        "px": big,
        "py": big,
        "pz": big,
        "zeta": tool_zeta_for_toroid(robot, tool, math.pi),
        "p_finger_kpa": pf_ch.max_pa / KPA,
        "p_body_kpa": pressure_range(robot, "body")[1] / KPA,
        "seat": 2.0,
        "bend": float(design.bending(pf_ch.max_pa)),
        "fraction": 1.0,
        "t": 1.0,
        "t_load": LOAD_FACTOR_MAX,
    }
    force_range = {
        "N": (0.0, 100.0),
        "N+": (0.0, 100.0),
        "load+": (0.0, 1.0),
        "b1+": (-1.0, 1.0),
        "b2+": (-1.0, 1.0),
        "pivot": (0.0, credited_pivot(robot, design)),
        "load": (0.0, 1.0),
        "b1": (-1.0, 1.0),
        "b2": (-1.0, 1.0),
    }
    layout = variables(mode)
    for name in (n for n in layout.names if n not in lo):
        lo[name], hi[name] = force_range.get(name.rsplit(" ", 1)[1], (-100.0, 100.0))
    return layout.pack(lo), layout.pack(hi)


class Formulation(NamedTuple):
    """One NLP in CasADi symbols, ready for a solver."""

    variables: VectorLayout
    """The decision variables by name."""
    x: object
    """Decision-variable symbols (SX), laid out by ``variables``."""
    p: object
    """Parameter symbols (SX), laid out by :data:`~vine_plan.planning.grasp_params.PARAMS`."""
    objective: object
    """Objective expression."""
    constraints: list[tuple[str, object, float, float]]
    """Constraint rows: label, expression, lower and upper bound."""
    lbx: np.ndarray
    """Lower bounds of the variables (before an object fixes the seat)."""
    ubx: np.ndarray
    """Upper bounds of the variables."""


def formulate_grasp(robot: RobotSpec, finger_set: str, mode: str) -> Formulation:
    """The NLP of one finger set and grasp mode, with the object as parameters."""
    import casadi as ca

    if mode not in MODES:
        raise ValueError(f"mode {mode!r}: must be one of {MODES}")
    layout = variables(mode)
    x, p = layout.symbols("x"), PARAMS.symbols("p")
    v, q = layout.unpack(x), PARAMS.unpack(p)
    d = {  # derived once, shared by the constraints and the objective
        "pf": v["p_finger_kpa"] * KPA,  # pressures are decided in kPa (scaling), modelled in Pa
        "pb": v["p_body_kpa"] * KPA,
        "load": ca.norm_2(q["weight"]) + 1e-3,  # the weight's size, which scales the force rows
    }
    g = _Constraints()
    _contact_constraints(g, robot, finger_set, mode, v, q, d)
    _body_constraints(g, robot, v, q, d)
    lbx, ubx = _variable_bounds(robot, finger_set, mode)
    return Formulation(layout, x, p, _objective(robot, finger_set, v, q, d), g.rows, lbx, ubx)
