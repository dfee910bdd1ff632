"""What a candidate can hold at most, before its NLP is solved (docs/grasp_model.md, "Bounds").

Two bounds of the model, each with every term at its most favourable value:

- :func:`fingertip_normal_limit`: the largest normal force a fingertip contact of a finger set
  can press with (the rotational-slip precheck's, and the bound's below);
- :func:`margin_bound`: an upper bound on a fingertip candidate's certified ``margin_n``
  (:mod:`vine_plan.planning.forces`), from the torsion its two contacts can give. A candidate
  whose bound is below what another grasp already holds cannot be chosen, so the planner
  leaves it unsolved (``unchecked``, with the bound).
"""

from __future__ import annotations

import math

import numpy as np

from vine_plan.models.body import pressure_range
from vine_plan.models.contact import (
    TOUCH_M,
    blocking_moment,
    credited_pivot,
    finger_base,
    finger_normal_capacity,
    finger_point,
    pivot_stiffness,
    torsion_lever,
)
from vine_plan.models.shapes import support
from vine_plan.planning.grasp_params import OFF_TORUS_M, GraspParams, finger_geom
from vine_plan.robot.spec import RobotSpec

_GRID = 41
"""Samples per range where a term is maximized (bending, toroid angle, pressures)."""
SYMMETRY_TOL = 1e-9
"""How far from the finger plane (or its normal) an object axis may point and still count as
lying in it (the roll and azimuth rotations leave ~1e-16)."""


_LIMITS: dict[tuple[str, str, float], float] = {}


def fingertip_normal_limit(robot: RobotSpec, finger_set: str, max_bend_rad: float) -> float:
    """The largest normal force [N] a fingertip contact of ``finger_set`` can press with, at any
    pressures, bending up to ``max_bend_rad``, toroid angle and pivot: the capacity law
    N ≤ (F_block(p) L + k_rot(P_body, p) φ_credit)/ℓ with each term at its largest (the blocking
    force and the pivot stiffness over their pressure ranges) and the lever at its shortest (the
    base-to-fingertip chord over bending and toroid angle, less the half thickness and the
    touching gap the contact point may lie nearer the base by). Not capped by the object."""
    key = (robot.hash, finger_set, max_bend_rad)
    if key not in _LIMITS:
        _LIMITS[key] = _normal_limit(robot, finger_set, max_bend_rad)
    return _LIMITS[key]


def _normal_limit(robot: RobotSpec, finger_set: str, max_bend_rad: float) -> float:
    design, fg = finger_geom(robot, finger_set)
    channel = robot.pressure[robot.tool(finger_set).pressure_channel]
    pf = np.linspace(min(channel.min_pa, design.max_pressure_pa), design.max_pressure_pa, _GRID)
    pb = np.linspace(*pressure_range(robot, "body"), _GRID)
    m_block = float(np.max(blocking_moment(design, pf)))  # the laws take arrays: one grid, not 1681 calls
    k_rot = float(np.max(pivot_stiffness(robot, design, pb[:, None], pf[None, :])))
    bend = np.linspace(0.0, max_bend_rad, _GRID)[:, None]
    toroid = np.linspace(0.0, math.pi, _GRID)[None, :]
    tx, ty, _ = finger_point(fg, toroid, bend, 1.0)
    bx, by, _ = finger_base(fg, toroid)
    chord = float(np.min(np.hypot(tx - bx, ty - by)))
    lever = max(chord - fg.thickness_m / 2 - TOUCH_M, 1e-3)
    return float(finger_normal_capacity(m_block, k_rot * credited_pivot(robot, design), lever))


def mirror_symmetric(prm: GraspParams) -> bool:
    """Whether the object's solid is its own mirror image in the finger plane (w = 0): each of its
    axes lies in the plane or along its normal (a sphere always; a cylinder's cross-section is a
    disc, so only its axis counts). Then both fingertip contacts lie in the plane."""
    shape = prm.shape
    if shape.half == (0.0, 0.0, 0.0):
        return True
    axes = np.asarray(shape.axes, float).reshape(3, 3)
    rows = axes[:1] if shape.half[1] == shape.half[2] == 0.0 else axes  # a disc cross-section
    return all(abs(w) < SYMMETRY_TOL or abs(abs(w) - 1.0) < SYMMETRY_TOL for w in rows[:, 2])


def margin_bound(robot: RobotSpec, mode: str, finger_set: str, max_bend_rad: float, prm: GraspParams) -> float:
    """Upper bound [N] on the certified margin of a fingertip candidate (``inf`` where none holds:
    an enclosure, or an object that is not mirror-symmetric in the finger plane).

    A fingertip grasp touches the object at two points (its torus contacts are at least
    ``OFF_TORUS_M`` clear, beyond the touching gap). A force acting at a point of the line
    through them has no moment about it, so a moment about that line is resisted only by the
    patches' torsion, |τ| ≤ μ e N each: at most 2 μ e N_max. On a mirror-symmetric object both
    points lie in the finger plane, and so do the object's ends along u and n, where the margin's
    disturbances push along ±v: such a push's moment about an in-plane line is its lever, the
    end's distance from the line. Whatever the line, one of the four ends (centre ± a_u u,
    centre ± a_n n) is at least h = a_u a_n / √(a_u² + a_n²) from it, and its push is held both
    ways, so λ h ≤ 2 μ e N_max (the weight's own moment only lowers λ): margin ≤ 2 μ e N_max / h."""
    if mode != "fingertip" or not mirror_symmetric(prm):
        return math.inf
    assert OFF_TORUS_M > TOUCH_M, "the bound needs a fingertip grasp's torus contacts to be apart"
    n_max = min(fingertip_normal_limit(robot, finger_set, max_bend_rad), prm.fmax_n)
    a_u, a_n = support(prm.shape, (1.0, 0.0, 0.0)), support(prm.shape, (0.0, 1.0, 0.0))
    if a_u <= 0.0 or a_n <= 0.0:
        return math.inf
    h = a_u * a_n / math.hypot(a_u, a_n)
    return 2.0 * prm.friction * torsion_lever(robot.contact_patch_m) * n_max / h
