"""Grasp geometry of a finger pair on the distal torus (paper Fig. 5, S11; MODEL.md §5).

All in the cross-section plane of :mod:`vine_plan.models.torus`. Objects are circles of
radius r centred on the midline at height y_c (y_c free). An object is *enclosed* at a
configuration (finger pressure, toroid angle) when:

- clearance: the circle overlaps neither torus cross-section circle nor either finger
  centerline;
- fingertip height: the fingertips reach at least the circle's centre height (beyond the
  widest section);
- no extraction: the gap between the fingertips is narrower than the object, |x_tip| ≤ r;
- no crossing: no centerline point crosses the midline (else the fingers interdigitate);
- collision angle: the fingertip tangent has turned at most ``collision_limit`` inward
  from the distal direction (our reading of the paper's "empirical angle limit of 100°",
  Methods: beyond it the opposing fingertips collide);
- the enclosure condition θ_t − θ_bending − θ_offset < 90°.

The largest enclosable radius comes from geometric bounds then bisection, vectorized
over configurations (feasibility of a radius is monotone: a smaller circle fits wherever
a larger one does).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from vine_plan.models._ops import ops
from vine_plan.models.fingers import FingerDesign
from vine_plan.models.torus import finger_base, finger_centerline, fingertip, mirror
from vine_plan.units import DEG

COLLISION_LIMIT_RAD = 100 * DEG
"""Largest inward turn of the fingertip tangent from the distal direction (paper Methods)."""
CENTERLINE_POINTS = 32
"""Samples along each centerline for clearance checks."""


def enclosure_margin(toroid_rad, bending_rad, offset_rad):
    """Enclosure margin 90° − (θ_t − θ_bending − θ_offset) [rad]; > 0 when enclosing (paper
    Results, Body–finger coupling). Floats, arrays or CasADi."""
    return math.pi / 2 - (toroid_rad - bending_rad - offset_rad)


class PairConfig(NamedTuple):
    """Sampled geometry of a finger pair at a batch of configurations (right finger)."""

    points: np.ndarray
    """Right centerline samples, shape (M, n, 2) [m]."""
    tip: np.ndarray
    """Right fingertip, shape (M, 2) [m]."""
    tip_heading: np.ndarray
    """Right fingertip heading from +x, shape (M,) [rad]."""
    enclosing: np.ndarray
    """Enclosure condition holds, shape (M,) bool."""
    crossing: np.ndarray
    """Some centerline point crosses the midline, shape (M,) bool."""
    collided: np.ndarray
    """The fingertip turned past the collision limit, shape (M,) bool."""


def pair_config(
    design: FingerDesign,
    torus_radius_m: float,
    pressure_pa,
    toroid_rad,
    offset_rad: float,
    n: int = CENTERLINE_POINTS,
    collision_limit_rad: float = COLLISION_LIMIT_RAD,
) -> PairConfig:
    """Evaluate the right finger at broadcast configurations (flattened to M)."""
    p, t = np.broadcast_arrays(np.asarray(pressure_pa, float), np.asarray(toroid_rad, float))
    p, t = p.ravel(), t.ravel()
    pts = finger_centerline(design, torus_radius_m, t, p, offset_rad, n)
    _, _, h0 = finger_base(torus_radius_m, t, offset_rad)
    heading = h0 + design.bending(p)
    bend = design.bending(p)
    return PairConfig(
        points=pts,
        tip=pts[:, -1, :],
        tip_heading=heading,
        enclosing=enclosure_margin(t, bend, offset_rad) > 0,
        crossing=pts[:, :, 0].min(axis=1) < -1e-12,
        collided=heading - math.pi / 2 > collision_limit_rad,
    )


def _clear_at_radius(points, y_top, r, rt):
    """Whether a circle of radius r (M,) fits on the midline somewhere in [y_lo(r), y_top]
    clear of the torus circles and of the centerline points (M, n, 2)."""
    x, y = points[..., 0], points[..., 1]
    y_lo = np.sqrt(r * r + 2.0 * r * rt)  # clear of both torus circles (centres (±R_t, 0))
    h2 = (r * r)[:, None] - x * x
    near = h2 > 0
    h = np.sqrt(np.where(near, h2, 0.0))
    a = np.where(near, y - h, np.inf)  # excluded open intervals (a, b) of centre heights
    b = np.where(near, y + h, -np.inf)
    cand = np.concatenate([y_lo[:, None], b], axis=1)  # the feasible set's lowest point is one of these
    blocked = ((cand[:, :, None] > a[:, None, :]) & (cand[:, :, None] < b[:, None, :])).any(axis=-1)
    ok = (cand >= y_lo[:, None] - 1e-15) & (cand <= y_top[:, None]) & ~blocked
    return ok.any(axis=1)


def _largest_clear_radius(points, y_top, rt, tol_m: float):
    """Largest clear radius by geometric bounds then bisection (vectorized), shape (M,)."""
    m = points.shape[0]
    hi = np.sqrt(rt * rt + np.maximum(y_top, 0.0) ** 2) - rt  # y_lo(r) <= y_top bound
    lo = np.zeros(m)
    exact = _clear_at_radius(points, y_top, hi, rt)
    lo = np.where(exact, hi, lo)
    active = ~exact & (y_top >= 0)
    while np.any(active & (hi - lo > tol_m)):
        mid = 0.5 * (lo + hi)
        ok = _clear_at_radius(points, y_top, mid, rt)
        lo = np.where(active & ok, mid, lo)
        hi = np.where(active & ~ok, mid, hi)
    return np.where(y_top >= 0, lo, np.nan)


def max_enclosable_radius(
    design: FingerDesign,
    torus_radius_m: float,
    pressure_pa,
    toroid_rad,
    offset_rad: float,
    tol_m: float = 1e-5,
    n: int = CENTERLINE_POINTS,
    collision_limit_rad: float = COLLISION_LIMIT_RAD,
) -> np.ndarray:
    """Largest enclosable cylinder radius [m] at each (pressure, toroid) pair (broadcast),
    NaN where nothing can be enclosed; vectorized. Shape: the broadcast shape."""
    shape = np.broadcast_shapes(np.shape(pressure_pa), np.shape(toroid_rad))
    c = pair_config(design, torus_radius_m, pressure_pa, toroid_rad, offset_rad, n, collision_limit_rad)
    r = _largest_clear_radius(c.points, c.tip[:, 1], torus_radius_m, tol_m)
    valid = c.enclosing & ~c.crossing & ~c.collided & (r >= np.abs(c.tip[:, 0]))
    return np.where(valid, r, np.nan).reshape(shape)


class BestEnclosure(NamedTuple):
    """The largest object a pair encloses at one pressure, over all toroid angles."""

    radius_m: float
    """Largest enclosable radius [m] (NaN when none)."""
    toroid_rad: float
    """Toroid angle where it is reached [rad]."""
    limit: str
    """What ends the feasible band there: ``enclosure``, ``extraction`` or ``torus``."""


def best_enclosable_radius(
    design: FingerDesign,
    torus_radius_m: float,
    pressure_pa: float,
    offset_rad: float,
    step_rad: float = 1 * DEG,
    tol_rad: float = 1e-4,
) -> BestEnclosure:
    """Largest enclosable radius over toroid angle at a pressure: a grid finds the best cell,
    bisection then finds the upper edge of its feasible band (the diameter grows with toroid
    angle inside a band, so the best is at the edge)."""
    grid = np.arange(0.0, math.pi + 1e-12, step_rad)
    r = max_enclosable_radius(design, torus_radius_m, pressure_pa, grid, offset_rad)
    if np.all(np.isnan(r)):
        return BestEnclosure(math.nan, math.nan, "none")
    k = int(np.nanargmax(r))
    while k + 1 < len(grid) and not np.isnan(r[k + 1]):
        k += 1
    if k + 1 == len(grid):
        return BestEnclosure(float(r[k]), float(grid[k]), "torus")
    lo, hi = float(grid[k]), float(grid[k + 1])
    while hi - lo > tol_rad:
        mid = 0.5 * (lo + hi)
        ok = not np.isnan(max_enclosable_radius(design, torus_radius_m, pressure_pa, mid, offset_rad))
        lo, hi = (mid, hi) if ok else (lo, mid)
    best = float(max_enclosable_radius(design, torus_radius_m, pressure_pa, lo, offset_rad))
    limit = "enclosure" if enclosure_margin(hi, design.bending(pressure_pa), offset_rad) <= 0 else "extraction"
    return BestEnclosure(best, lo, limit)


def max_enclosable_radius_scan(
    design: FingerDesign,
    torus_radius_m: float,
    pressure_pa: float,
    toroid_rad: float,
    offset_rad: float,
    radii_m,
    n: int = CENTERLINE_POINTS,
    collision_limit_rad: float = COLLISION_LIMIT_RAD,
) -> float:
    """Brute-force reference: the largest radius of ``radii_m`` that satisfies every condition,
    each checked on a fine grid of centre heights; NaN if none."""
    c = pair_config(design, torus_radius_m, pressure_pa, toroid_rad, offset_rad, n, collision_limit_rad)
    if c.crossing[0] or c.collided[0] or not c.enclosing[0]:
        return math.nan
    pts, tip = c.points[0], c.tip[0]
    best = math.nan
    for r in np.sort(np.asarray(radii_m, float)):
        if r < abs(tip[0]):
            continue
        y_lo = math.sqrt(r * r + 2 * r * torus_radius_m)
        if y_lo > tip[1]:
            break
        yc = np.linspace(y_lo, tip[1], 4001)
        d = np.sqrt(pts[None, :, 0] ** 2 + (yc[:, None] - pts[None, :, 1]) ** 2).min(axis=1)
        if np.any(d >= r):
            best = r
    return best


def collision_pressure(
    design: FingerDesign,
    torus_radius_m: float,
    toroid_rad: float,
    offset_rad: float,
    max_pressure_pa: float,
    tol_pa: float = 1.0,
    collision_limit_rad: float = COLLISION_LIMIT_RAD,
) -> float:
    """Lowest pressure [Pa] at which the pair crosses or collides at a toroid angle; NaN if never
    up to ``max_pressure_pa``."""

    def closed(p):
        c = pair_config(design, torus_radius_m, p, toroid_rad, offset_rad, collision_limit_rad=collision_limit_rad)
        return bool(c.crossing[0] or c.collided[0])

    if closed(0.0):
        return 0.0
    if not closed(max_pressure_pa):
        return math.nan
    lo, hi = 0.0, max_pressure_pa
    while hi - lo > tol_pa:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if closed(mid) else (mid, hi)
    return hi


def min_closable_radius(
    design: FingerDesign,
    torus_radius_m: float,
    toroid_rad: float,
    offset_rad: float,
    max_pressure_pa: float,
    tol_m: float = 1e-5,
) -> float:
    """Smallest object radius [m] the pair closes on at a toroid angle before the fingertips
    cross (interdigitation): the pocket left between fingers and torus at the collision
    pressure (or at full pressure if they never meet). A smaller object is never squeezed."""
    pc = collision_pressure(design, torus_radius_m, toroid_rad, offset_rad, max_pressure_pa)
    p = max_pressure_pa if math.isnan(pc) else max(pc - 1.0, 0.0)
    c = pair_config(design, torus_radius_m, p, toroid_rad, offset_rad)
    return float(_largest_clear_radius(c.points, c.tip[:, 1], torus_radius_m, tol_m)[0])


# --------------------------------------------------------------------------------------
# Fingertip forces (Fig. 5E).


def fingertip_force_direction(tip_heading_rad):
    """Unit fingertip force, normal to the distal finger tangent, toward the centre of
    curvature (the finger curls counter-clockwise): ``(fx, fy)``."""
    o = ops(tip_heading_rad)
    return o.cos(tip_heading_rad + math.pi / 2), o.sin(tip_heading_rad + math.pi / 2)


def decompose_force(fx, fy, nx, ny):
    """Normal and tangential components of a force on a surface with outward unit normal
    (nx, ny): ``(F_n, F_t)``, F_n > 0 pressing into the surface, F_t along (−ny, nx)."""
    return -(fx * nx + fy * ny), fx * -ny + fy * nx


def friction_margin(fn, ft, mu):
    """μ F_n − |F_t| [N]; ≥ 0 when the contact holds (|F_t| ≤ μ F_n, paper Fig. 5E)."""
    o = ops(fn, ft, mu)
    return mu * fn - o.fabs(ft)


def torsional_capacity(mu, patch_radius_m, fn):
    """Torque a soft circular contact patch resists before spinning, (2/3) μ a F_n [N m]."""
    return 2.0 / 3.0 * mu * patch_radius_m * fn


def contact_on_cylinder(
    design: FingerDesign,
    torus_radius_m: float,
    pressure_pa: float,
    toroid_rad: float,
    offset_rad: float,
    center_y_m: float,
):
    """Normalized (F_n, F_t) of the right fingertip's unit force on a cylinder centred at
    (0, center_y_m) touched at the fingertip (Fig. 5E(ii))."""
    x, y, h = fingertip(design, torus_radius_m, toroid_rad, pressure_pa, offset_rad)
    d = math.hypot(x, y - center_y_m)
    fx, fy = fingertip_force_direction(h)
    return decompose_force(fx, fy, x / d, (y - center_y_m) / d)


# --------------------------------------------------------------------------------------
# Workspaces (Fig. 5B, 5D) as shapely geometry in the cross-section [m].


def body_region(torus_radius_m: float):
    """The robot's own cross-section (both torus discs and the body behind the distal plane),
    which no finger or object can occupy. A shapely geometry [m]."""
    import shapely

    rt = torus_radius_m
    discs = [shapely.Point(s * rt, 0.0).buffer(rt, quad_segs=32) for s in (-1, 1)]
    behind = shapely.box(-2 * rt, -10.0, 2 * rt, 0.0)
    return shapely.union_all([*discs, behind])


def _torus_arc(rt: float, theta_from: float, theta_to: float, k: int = 12) -> np.ndarray:
    th = np.linspace(theta_from, theta_to, k)
    return np.column_stack([rt - rt * np.cos(th), rt * np.sin(th)])


def reachable_workspace(design: FingerDesign, torus_radius_m: float, offset_rad: float, pressures_pa, toroids_rad):
    """Union over pressures and toroid sweeps of the regions bounded by consecutive finger
    centerlines and their base arcs, both fingers (S11), less the robot's own body. A
    shapely geometry [m]."""
    import shapely

    polys = []
    t = np.asarray(toroids_rad, float)
    for p in np.asarray(pressures_pa, float):
        lines = finger_centerline(design, torus_radius_m, t, p, offset_rad)
        for k in range(len(t) - 1):
            ring = np.vstack([lines[k], lines[k + 1][::-1], _torus_arc(torus_radius_m, t[k + 1], t[k])])
            poly = shapely.make_valid(shapely.Polygon(ring))
            polys += [poly, shapely.make_valid(shapely.Polygon(mirror(ring)))]
    return shapely.union_all(polys).difference(body_region(torus_radius_m))


def enclosure_workspace(design: FingerDesign, torus_radius_m: float, offset_rad: float, pressures_pa, toroids_rad):
    """Union of the regions bounded by both centerlines and the torus bases over the
    enclosure-compatible configurations (Fig. 5D(ii), S11). A shapely geometry [m]."""
    import shapely

    polys = []
    for p in np.asarray(pressures_pa, float):
        for t in np.asarray(toroids_rad, float):
            c = pair_config(design, torus_radius_m, p, t, offset_rad)
            if not c.enclosing[0] or c.crossing[0] or c.collided[0]:
                continue
            right = c.points[0]
            base = _torus_arc(torus_radius_m, 0.0, t)
            ring = np.vstack([base, right, mirror(right)[::-1], mirror(base)[::-1]])
            polys.append(shapely.make_valid(shapely.Polygon(ring)))
    if not polys:
        return shapely.Polygon()
    return shapely.union_all(polys).difference(body_region(torus_radius_m))
