"""Before the grasp NLP solves: coarse maps, the precheck, starting points and bounds.

Per mounted finger design, a coarse grid over (bending, toroid angle) of the largest
enclosable cylinder and the fingertip pose (:mod:`vine_plan.models.grasp`) answers three
questions cheaply: can the candidate work at all (:func:`precheck`, from necessary
conditions, with a reason a person can read), where should IPOPT start
(:func:`initial_guesses`), and how the object fixes the variables' bounds (:func:`bounds`).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple, Protocol

import numpy as np

from vine_plan.models.body import collapse_margin, max_unsupported_span
from vine_plan.models.contact import (
    FingerGeom,
)
from vine_plan.models.grasp import (
    beyond_widest_margin,
    extraction_margin,
    max_enclosable_radius_at_bending,
    pair_config,
    torsional_capacity,
)
from vine_plan.models.kinematics import launch_angle
from vine_plan.models.shapes import sdf
from vine_plan.models.torus import tool_zeta_for_toroid
from vine_plan.planning.grasp_bounds import fingertip_normal_limit
from vine_plan.planning.grasp_constraints import MIN_GRASP_PRESSURE_PA
from vine_plan.planning.grasp_params import OFF_TORUS_M, GraspParams, finger_geom
from vine_plan.planning.vector_layout import VectorLayout
from vine_plan.robot.spec import RobotSpec
from vine_plan.units import KPA

SEEDS = 3
"""Map cells tried as starting points, best first, until one converges."""
MAP_ROWS = 36
"""Bendings of the coarse map, from straight to the largest."""


class GraspProblem(Protocol):
    """What this module reads of a built candidate (:class:`vine_plan.planning.grasp_nlp.GraspNLP`)."""

    robot: RobotSpec
    finger_set: str
    mode: str
    variables: VectorLayout
    lbx: np.ndarray
    ubx: np.ndarray

    def lower(self, name: str) -> float:
        """Lower bound of a decision variable."""
        ...

    def upper(self, name: str) -> float:
        """Upper bound of a decision variable."""
        ...


@lru_cache(maxsize=16)
def _coarse_maps(fg: FingerGeom, max_bend: float):
    """Per mounted design: a coarse grid over (bending, toroid) of the largest enclosable
    cylinder and the fingertip position and heading (kept in the disk cache)."""
    from vine_plan import cache

    return cache.cached("maps", cache.digest("coarse", fg, max_bend), lambda: _build_coarse_maps(fg, max_bend))


def _build_coarse_maps(fg: FingerGeom, max_bend: float):
    b = np.linspace(0.0, max_bend, MAP_ROWS)
    th = np.arange(0.0, math.pi + 1e-9, math.radians(2.0))
    radius = max_enclosable_radius_at_bending(fg, b[:, None], th[None, :])
    c = pair_config(fg, b[:, None], th[None, :])
    shape = (len(b), len(th))
    return b, th, radius, c.tip[:, 0].reshape(shape), c.tip[:, 1].reshape(shape), c.tip_heading.reshape(shape)


@lru_cache(maxsize=16)
def largest_enclosable_radius(fg: FingerGeom, max_bend: float) -> tuple[float, float, float]:
    """(radius [m], bending [rad], toroid [rad]) of the largest cylinder across the fingers the
    mounted design encloses at any bending up to ``max_bend`` (the maps' answer, refined; kept
    in the disk cache)."""
    from vine_plan import cache

    return cache.cached("maps", cache.digest("largest", fg, max_bend), lambda: _refine_largest_radius(fg, max_bend))


def _refine_largest_radius(fg: FingerGeom, max_bend: float) -> tuple[float, float, float]:
    b, th, radius, *_ = _coarse_maps(fg, max_bend)
    if np.all(np.isnan(radius)):
        return 0.0, math.nan, math.nan
    i, j = np.unravel_index(int(np.nanargmax(radius)), radius.shape)
    bb = np.linspace(b[max(i - 1, 0)], b[min(i + 1, len(b) - 1)], 21)
    tt = np.linspace(th[max(j - 1, 0)], th[min(j + 1, len(th) - 1)], 41)
    fine = max_enclosable_radius_at_bending(fg, bb[:, None], tt[None, :])
    k, m = np.unravel_index(int(np.nanargmax(fine)), fine.shape)
    return float(fine[k, m]), float(bb[k]), float(tt[m])


@lru_cache(maxsize=16)
def _seed_pressures(design, max_bend: float) -> tuple[float, ...]:
    """Per row of the coarse map, the pressure [Pa] a seed there starts at: the one that bends
    the fingers 10 % and 0.05 rad past the row's bending (kept in the disk cache: the inverse
    is a root find, and scipy.optimize costs a cold plan 0.3 s to import)."""
    from vine_plan import cache

    def build():
        b = np.linspace(0.0, max_bend, MAP_ROWS)  # the coarse map's rows
        return tuple(float(design.pressure_for_bending(min(v * 1.1 + 0.05, max_bend))) for v in b)

    return cache.cached("seeds", cache.digest("seed pressures", design.bending_curve, max_bend), build)


class Closing(NamedTuple):
    """Whether map cells close on an object (beyond its widest section, narrower than it,
    clear of it and touching it), with and without the fingers crossing."""

    without_crossing: bool
    with_crossing: bool


def closing_configurations(fg: FingerGeom, max_bend: float, prm: GraspParams, slack_m: float = 5e-3) -> Closing:
    """Whether the fingers can close on the object seated on the torus, with and without crossing.

    A necessary-condition scan over the coarse map's configurations, with ``slack_m`` on every
    test so that the NLP, not the grid, decides the borderline; closing only by crossing is
    interdigitation."""
    b, th, *_ = _coarse_maps(fg, max_bend)
    c = pair_config(fg, b[:, None], th[None, :])
    h2 = fg.thickness_m / 2
    y = prm.seat_m
    pts = c.points
    clear = np.ones(len(pts), bool)
    for sx in (1.0, -1.0):
        d = sdf(prm.shape, sx * pts[..., 0], pts[..., 1], 0.0 * pts[..., 1], y)
        clear &= d[:, 1:].min(axis=1) >= h2 - slack_m
        if sx > 0:
            touch = d[:, 1:].min(axis=1) <= h2 + 2 * slack_m
    beyond = beyond_widest_margin(fg, c.tip[:, 1], y, prm.widest.top_m) >= -slack_m
    narrower = extraction_margin(fg, c.tip[:, 0], prm.widest.half_width_m) >= -slack_m
    around = clear & touch & beyond & narrower & c.enclosing & ~c.collided
    return Closing(bool(np.any(around & ~c.crossing)), bool(np.any(around)))


class Refusal(NamedTuple):
    """A precheck's verdict: the necessary condition that fails, and why in words."""

    condition: str
    """The condition's name (``reach``, ``collapse``, ``largest enclosable``, …)."""
    reason: str
    """The one-line reason with the numbers."""


def precheck(nlp: GraspProblem, prm: GraspParams) -> Refusal | None:
    """Why the candidate cannot work, from a necessary condition the model implies (each derived in
    docs/grasp_model.md), or None."""
    robot = nlp.robot
    design, fg = finger_geom(robot, nlp.finger_set)
    channel = robot.tool(nlp.finger_set).pressure_channel
    pf_max = robot.pressure[channel].max_pa
    if pf_max < MIN_GRASP_PRESSURE_PA:
        return Refusal(
            "inflation pressure",
            (
                f"the {channel} channel reaches only {pf_max / KPA:g} kPa, below the "
                f"{MIN_GRASP_PRESSURE_PA / KPA:g} kPa that inflates {nlp.finger_set} to grasp"
            ),
        )
    r = prm.radius_m
    rt = robot.torus_radius_m
    c = prm.center_m
    distance = float(np.linalg.norm(c))
    # reach: the tip (the distal-plane centre) lies within the body's deployable length (each wall
    # span, from a roller at the body radius, is at most that long), and the object touches a finger
    # that reaches no further than its base on the torus plus its standoff, length and thickness
    reach = (
        robot.deployable_length_m
        + robot.body_radius_m
        + 2 * rt
        + design.standoff_m
        + design.length_m
        + design.thickness_m
    )
    a1, a2, a3 = prm.shape.half
    bounding = math.hypot(a1, math.hypot(a2, a3) + prm.shape.rho_cs) + prm.shape.rho  # object's bounding sphere
    if distance - bounding > reach:
        return Refusal(
            "reach",
            f"the object is {distance * 1e3:.0f} mm from the base; its nearest point is beyond the "
            f"{reach * 1e3:.0f} mm that {nlp.finger_set} can reach at the {robot.deployable_length_m * 1e3:.0f} mm "
            "deployable length",
        )
    shortest = max(distance - design.length_m - rt - r, robot.min_length_m)
    beta = launch_angle(c, -prm.gravity)
    pb_max_kpa = nlp.upper("p_body_kpa")
    pb_max = pb_max_kpa * KPA
    if collapse_margin(robot, pb_max, shortest, prm.mass_kg, beta) < 0:
        return Refusal(
            "collapse",
            (
                f"the body would collapse carrying {prm.mass_kg * 1e3:.0f} g at {distance * 1e3:.0f} mm "
                f"from the base even at the highest body pressure {pb_max_kpa:g} kPa (longest unsupported span "
                f"{max_unsupported_span(robot, pb_max, prm.mass_kg, beta) * 1e3:.0f} mm)"
            ),
        )
    max_bend = nlp.upper("bend")
    if nlp.mode == "enclosure":
        big, _, _ = largest_enclosable_radius(fg, max_bend)
        if prm.circular and r > big + 1e-4:
            return Refusal(
                "largest enclosable",
                (
                    f"object width {2 * r * 1e3:.0f} mm across {nlp.finger_set} exceeds the largest enclosable "
                    f"{2 * big * 1e3:.0f} mm: the fingertips cannot reach beyond its widest section"
                ),
            )
        closing = closing_configurations(fg, max_bend, prm)
        if not closing.without_crossing:
            if closing.with_crossing:
                return Refusal(
                    "interdigitation",
                    (
                        f"the fingers of {nlp.finger_set} interdigitate: wherever they would close on the object "
                        f"beyond its widest section ({2 * prm.widest.half_width_m * 1e3:.0f} mm wide), they cross "
                        "each other first"
                    ),
                )
            return Refusal(
                "cannot close",
                (
                    f"the fingers of {nlp.finger_set} cannot close on the object seated on the torus beyond its "
                    f"widest section ({2 * prm.widest.half_width_m * 1e3:.0f} mm wide, "
                    f"{2 * prm.widest.half_depth_m * 1e3:.0f} mm deep)"
                ),
            )
        return None
    # fingertip: both contacts lie on one line across the fingers, so the weight's moment about
    # that line can only be resisted by the patches' torsion
    *_, ty, _h = _coarse_maps(fg, max_bend)
    y_tip_max = float(np.max(ty))
    floor = prm.seat_floor(rt, OFF_TORUS_M)
    depth = prm.widest.half_depth_m + fg.thickness_m / 2
    com_y = float(prm.com_m[1])
    lo_ry = max(com_y - depth, com_y + floor - y_tip_max)
    hi_ry = com_y + depth
    wy, ww = float(prm.weight_n[1]), float(prm.weight_n[2])
    rw = float(prm.com_m[2])
    if lo_ry > hi_ry:
        return Refusal(
            "reach beside the torus",
            (
                f"the fingertips of {nlp.finger_set} cannot reach the object's sides clear of the torus "
                f"(they reach {y_tip_max * 1e3:.0f} mm, the object needs {(floor - depth) * 1e3:.0f} mm)"
            ),
        )
    ry = min(max(0.0, lo_ry), hi_ry) if ww != 0 else lo_ry
    cands = [lo_ry, hi_ry, ry]
    need = min(abs(v * ww - rw * wy) for v in cands)
    n_max = min(fingertip_normal_limit(robot, nlp.finger_set, max_bend), prm.fmax_n)
    tcap = 2 * torsional_capacity(prm.friction, robot.contact_patch_m, n_max)
    if need > tcap:
        return Refusal(
            "rotational slip",
            (
                f"rotational slip: the weight makes at least {need:.4f} N m about the line through the fingertips "
                f"(centre-of-mass offset and reach), above the fingertips' torsional capacity {tcap:.4f} N m at full "
                "pressure"
            ),
        )
    return None


def initial_guesses(nlp: GraspProblem, prm: GraspParams, k: int = SEEDS) -> list[np.ndarray]:
    """Seeds at map cells near a grasp (at distinct toroid angles), with forces that share
    the weight: best first."""
    robot = nlp.robot
    tool = robot.tool(nlp.finger_set)
    design, fg = finger_geom(robot, nlp.finger_set)
    rt = robot.torus_radius_m
    c = prm.center_m
    r = prm.radius_m
    n = c / np.linalg.norm(c)
    max_bend = nlp.upper("bend")
    b, th, radius, tx, ty, _h = _coarse_maps(fg, max_bend)
    h2 = fg.thickness_m / 2
    if nlp.mode == "enclosure":
        # cells whose largest cylinder is just above the object: there the object touches the fingers
        score = np.where(radius >= r, -np.abs(radius - 1.05 * r) / r, -np.inf)
        score = np.where(np.isfinite(score), score, -10.0 - np.abs(np.nan_to_num(radius, nan=0.0) - r) / r)
    else:
        floor = prm.seat_floor(rt, OFF_TORUS_M)
        score = -np.abs(tx - h2 - r) / (r + 0.01) - np.maximum(floor - (ty - prm.widest.half_depth_m), 0.0) / 0.01
    order = np.argsort(-score, axis=None)
    seeds, used = [], []
    w = float(np.linalg.norm(prm.weight_n))
    for flat in order:
        i, j = np.unravel_index(int(flat), score.shape)
        if any(abs(j - u) < 4 for u in used):
            continue
        used.append(j)
        bend, theta = float(b[i]), float(th[j])
        if nlp.mode == "enclosure":
            yc = prm.seat_m
            cell = pair_config(fg, bend, theta)
            d = np.hypot(cell.points[0, 1:, 0], cell.points[0, 1:, 1] - yc)
            frac = float(np.clip(np.argmin(d) / (len(d) - 1), 0.1, 1.0))
        else:
            yc, frac = max(float(ty[i, j]), floor), 1.0
        p_need = _seed_pressures(design, max_bend)[i]
        pf = min(max(p_need / KPA, nlp.lower("p_finger_kpa")), nlp.upper("p_finger_kpa"))
        tip = c - (yc - rt) * n
        seed = {
            "px": tip[0],
            "py": tip[1],
            "pz": tip[2],
            "zeta": tool_zeta_for_toroid(robot, tool, theta),
            "p_finger_kpa": pf,
            "p_body_kpa": 0.5 * (nlp.lower("p_body_kpa") + nlp.upper("p_body_kpa")),
            "seat": yc,
            "bend": bend,
            "fraction": frac,
            "t": 0.5,
            "t_load": 0.5,
            # the fingers share the weight; the torus starts unloaded
            "finger R N": 0.5 * w + 0.1,
            "finger L N": 0.5 * w + 0.1,
            "finger R N+": 0.75 * w + 0.1,
            "finger L N+": 0.75 * w + 0.1,
        }
        seeds.append(nlp.variables.pack(seed, fill=0.0))
        if len(seeds) == k:
            break
    return seeds


def bounds(nlp: GraspProblem, prm: GraspParams) -> tuple[np.ndarray, np.ndarray]:
    """Variable bounds for one object: an enclosure seats the object on the torus ring."""
    lbx, ubx = nlp.lbx.copy(), nlp.ubx.copy()
    k = nlp.variables.index("seat")
    if nlp.mode == "enclosure":
        lbx[k] = ubx[k] = prm.seat_m
    else:  # the object stays in front of the tip's retreat (keeps the carry pose defined)
        ubx[k] = 0.8 * float(np.linalg.norm(prm.center_m))
    return lbx, ubx
