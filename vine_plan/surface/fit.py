"""Fit the object solid of :mod:`vine_plan.models.shapes` to a real surface (issue 26).

The solid is one parametric family (a rounded rectangle swept and rounded): spheres, cylinders,
capsules, boxes and rounded boxes are its members. A fit is:

1. orientation candidates: the principal axes of the points and, with trimesh, the minimum-volume
   oriented box (``trimesh.bounds.oriented_bounds``);
2. per member of the family and per orientation, least squares on the signed-distance residuals
   (``scipy.optimize.least_squares``) over the centre, a small rotation and the member's free
   sizes; the simplest member within 10 % of the best RMS (and 0.05 mm) is kept;
3. when the surface has a part the family cannot follow (a mug's handle), the solid's core grows to the
   points' box in its own frame, so it covers the part with a deeper section instead of rounding
   everything out (whichever encloses the points in less volume is kept);
4. inflation until the solid encloses every point, or all but ``robust_fraction`` of them (a noisy
   scan): the overall rounding grows by that distance, an exact offset of the surface. So the
   fingers' clearance from the fit is conservative for the real object.

Everything is in metres, in the frame the points are given in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from vine_plan.errors import InvalidInputError
from vine_plan.models.shapes import ShapeParams, sdf
from vine_plan.units import MM

FIT_SAMPLE = 1500
"""Points the least squares runs on (a seeded random subset of a larger cloud) [-]."""
SNAP = 0.01
"""A size below this fraction of the points' extent is taken as zero (a sphere's core) [-]."""
THIN = 0.2
"""A solid whose smallest reach is below this share of its largest is thin (a plate, a disc) [-]."""
SCREEN_SAMPLE = 300
"""Points every member of the family is first tried on [-]."""
SCREEN_EVALS = 80
"""Residual evaluations a member may take while screened [-]."""

MEMBERS: dict[str, tuple[int, ...]] = {
    # free sizes among (a1, a2, a3, rho_cs, rho), in order of simplicity
    "sphere": (4,),
    "cylinder": (0, 3),
    "capsule": (0, 4),
    "box": (0, 1, 2),
    "rounded box": (0, 1, 2, 4),
    "solid": (0, 1, 2, 3, 4),
}
"""The members of the family a fit tries, each by its free sizes."""
_AXIAL = ("cylinder", "capsule")


@dataclass(frozen=True)
class Fit:
    """A fitted solid, in the points' frame [m]."""

    member: str
    """The family member that fitted best (``sphere``, ``cylinder``, ``capsule``, ``box``, ...)."""
    center_m: tuple[float, float, float]
    axes: tuple[tuple[float, float, float], ...]
    """The solid's axes e1, e2, e3 as rows (right-handed; e1 is a cylinder's or capsule's axis)."""
    half_m: tuple[float, float, float]
    """Half extents (a1, a2, a3) of the core [m]."""
    section_rounding_m: float
    rounding_m: float
    """The overall rounding, inflation included [m]."""
    rms_m: float
    """RMS signed-distance residual of the points before inflation [m] (with a robust fraction: of the
    points kept)."""
    max_residual_m: float
    """Largest |residual| before inflation [m] (of the points kept)."""
    inflation_m: float
    """How far the surface was pushed out to enclose the points [m]."""
    points: int
    enclosed_fraction: float
    """Share of the points inside the inflated solid [-]."""

    def shape(self) -> ShapeParams:
        """The solid as :func:`~vine_plan.models.shapes.sdf` takes it, centred at its centre."""
        return ShapeParams(tuple(float(v) for row in self.axes for v in row), self.half_m,
                           self.section_rounding_m, self.rounding_m)  # fmt: skip

    def distance(self, points) -> np.ndarray:
        """Signed distance [m] of points (n, 3) from the fitted solid (negative inside)."""
        q = np.asarray(points, float) - np.asarray(self.center_m)
        return np.asarray(sdf(self.shape(), q[:, 0], q[:, 1], q[:, 2], 0.0))


def _sizes(x, free) -> np.ndarray:
    """The five sizes from the parameters (each free size is the square of its parameter: never negative)."""
    sizes = np.zeros(5)
    sizes[list(free)] = np.asarray(x[6:]) ** 2
    return sizes


def _turn(rotvec) -> np.ndarray:
    """Rotation matrices of rotation vectors (..., 3) -> (..., 3, 3), Rodrigues' formula (batched: scipy's
    Rotation costs more here)."""
    r = np.asarray(rotvec, float)
    th = np.linalg.norm(r, axis=-1)[..., None, None]
    k = r / np.maximum(th[..., 0], 1e-300)
    z = np.zeros(r.shape[:-1])
    kx = np.stack([np.stack([z, -k[..., 2], k[..., 1]], -1), np.stack([k[..., 2], z, -k[..., 0]], -1),
                   np.stack([-k[..., 1], k[..., 0], z], -1)], -2)  # fmt: skip
    return np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * (kx @ kx)


def _residuals(x, frame0, pts, free):
    """Signed distances of the points from the solid of parameters ``x`` (rows of ``x`` (k, n) give
    k solids at once, (k, npts)): centre, rotation vector, square roots of the free sizes."""
    x = np.asarray(x, float)
    xs = np.atleast_2d(x)
    sizes = np.zeros((len(xs), 5))
    sizes[:, list(free)] = xs[:, 6:] ** 2
    axes = (frame0 @ np.swapaxes(_turn(xs[:, 3:6]), -1, -2)).reshape(len(xs), 9, 1)  # rows: the turned axes
    q = pts[None, :, :] - xs[:, None, :3]
    shape = [*(axes[:, i] for i in range(9)), *(sizes[:, i : i + 1] for i in range(5))]
    r = np.asarray(sdf(shape, q[..., 0], q[..., 1], q[..., 2], 0.0))
    return r if x.ndim == 2 else r[0]


def _jacobian(x, frame0, pts, free):
    """Forward differences, every parameter's step in one batched evaluation."""
    h = 1e-7 * np.maximum(np.abs(x), 1e-2)
    xs = np.vstack([x, x + np.diag(h)])
    r = _residuals(xs, frame0, pts, free)
    return ((r[1:] - r[0]) / h[:, None]).T


def _start_sizes(member: str, h: np.ndarray) -> list[float]:
    """Initial free sizes from the half extents ``h`` along the frame's axes (e1 first)."""
    across = float(np.mean(h[1:]))
    return {
        "sphere": [float(np.mean(h))],
        "cylinder": [float(h[0]), across],
        "capsule": [max(float(h[0]) - across, 0.0), across],
        "box": [float(v) for v in h],
        "rounded box": [*(0.8 * float(v) for v in h), 0.2 * float(min(h))],
        "solid": [*(0.7 * float(v) for v in h), 0.1 * float(min(h)), 0.1 * float(min(h))],
    }[member]


def _frame(pts: np.ndarray) -> np.ndarray:
    """The orientation to start from (rows e1, e2, e3, right-handed): the minimum-volume oriented box
    (trimesh), else the principal axes."""
    try:
        import trimesh

        f = np.asarray(trimesh.bounds.oriented_bounds(pts)[0][:3, :3], float)  # rows: the box's axes
    except ImportError:  # the mesh extra is absent
        _w, v = np.linalg.eigh(np.cov((pts - pts.mean(axis=0)).T))
        f = v[:, ::-1].T  # largest spread first
    return f if np.linalg.det(f) > 0 else f * np.array([[1.0], [1.0], [-1.0]])


def _solve(member, frame, pts, x0=None, max_nfev=None):
    free = MEMBERS[member]
    if x0 is None:
        mean = pts.mean(axis=0)
        local = (pts - mean) @ frame.T
        lo, hi = local.min(axis=0), local.max(axis=0)
        start = np.sqrt(np.maximum(_start_sizes(member, (hi - lo) / 2), 1e-6))
        x0 = np.concatenate([mean + frame.T @ ((lo + hi) / 2), np.zeros(3), start])
    x0 = np.asarray(x0, float)
    idx = np.r_[0:3, 6 : len(x0)] if member == "sphere" else np.arange(len(x0))  # a sphere does not turn

    def full(z):
        x = x0.copy()
        x[idx] = z
        return x

    def fun(z):
        return _residuals(full(z), frame, pts, free)

    def jac(z):
        return _jacobian(full(z), frame, pts, free)[:, idx]

    res = least_squares(fun, x0[idx], jac=jac, method="lm", xtol=1e-8, ftol=1e-8, max_nfev=max_nfev)
    x = full(res.x)
    rms = float(np.sqrt(np.mean(_residuals(x, frame, pts, free) ** 2)))
    return rms, x


def _orient(member: str, frame: np.ndarray, k: int) -> np.ndarray:
    """The frame with axis ``k`` first (cyclic, so it stays right-handed)."""
    return np.roll(frame, -k, axis=0) if member in _AXIAL else frame


def _reach(member: str, x: np.ndarray) -> np.ndarray:
    """How far the solid reaches from its centre along each of its axes [m]."""
    sizes = _sizes(x, MEMBERS[member])
    return sizes[:3] + sizes[4] + np.array([0.0, sizes[3], sizes[3]])


def _select(sample: np.ndarray) -> tuple[float, str, np.ndarray, np.ndarray]:
    """The simplest member within 10 % of the best RMS whose solid the points can bound (rms, member,
    frame, x): a member that reaches further from its centre than the points' whole extent is not
    what they show (a noisy face fits a huge cylinder about as well as a box)."""
    screen = sample[:SCREEN_SAMPLE]
    frame0 = _frame(screen)
    extent = float(np.ptp(sample, axis=0).max())
    tried = []  # (rms, simplicity, member, frame, x): every member, screened on a few points
    for rank, member in enumerate(MEMBERS):
        if member == "solid":
            continue
        for k in range(3) if member in _AXIAL else range(1):
            f = _orient(member, frame0, k)
            rms, x = _solve(member, f, screen, max_nfev=SCREEN_EVALS)
            x = _bounded(member, f, x, screen)  # an open surface's core cut back to the points first
            if _reach(member, x).max() <= extent + 1e-3:
                tried.append((rms, rank, member, f, x))
    if not tried:
        raise InvalidInputError(
            f"no solid of the family fits these points within their own extent ({extent / MM:.1f} mm): they "
            "show too little of the object (one face of it?); scan it from more sides, or give its shape"
        )
    best = min(t[0] for t in tried)
    for _r, _k, member, frame, x in sorted((t for t in tried if t[0] <= 1.1 * best + 5e-5), key=lambda t: t[1:3]):
        rms, x = _solve(member, frame, sample, x)
        x = _bounded(member, frame, x, sample)
        if _reach(member, x).max() <= extent + 1e-3:
            break
    else:
        raise InvalidInputError(
            f"every solid fitted to these points reaches beyond their own extent ({extent / MM:.1f} mm): they "
            "show too little of the object; scan it from more sides, or give its shape"
        )
    if rms > 0.02 * extent:  # no simple member follows it: every size free
        r2, x2 = _solve("solid", frame, sample, _to_solid(member, x))
        if r2 < 0.8 * rms and _reach("solid", x2).max() <= extent + 1e-3:
            rms, member, x = r2, "solid", x2
    return rms, member, frame, x


def fit_solid(points, robust_fraction: float = 0.0, seed: int = 0, enclose=None, scan: bool = False) -> Fit:
    """Fit the solid to surface points (n, 3) [m]; ``enclose``: further points the inflation must
    cover (a mesh's vertices, when ``points`` are area samples); ``scan``: the points are a scan (a
    thin solid of which they show one side only is refused: its depth was not measured).

    With a ``robust_fraction``, the worst-fitting share of the points is left out and the fit made
    again on the rest (gross outliers do not steer it), and its RMS is that of the points kept."""
    pts = np.asarray(points, float)
    rng = np.random.default_rng(seed)
    sample = pts[rng.choice(len(pts), FIT_SAMPLE, replace=False)] if len(pts) > FIT_SAMPLE else pts
    if robust_fraction > 0.0:  # gross outliers out first (far from the points' median), at most the share
        sample = _pruned(sample, robust_fraction)
    rms, member, frame, x = _select(sample)
    for _ in range(2 if robust_fraction > 0.0 else 0):  # trimmed least squares: the worst share out
        r = np.abs(_residuals(x, frame, sample, MEMBERS[member]))
        rms, member, frame, x = _select(sample[r <= np.quantile(r, 1.0 - robust_fraction)])
    allpts = pts if enclose is None else np.vstack([pts, np.asarray(enclose, float)])
    r_all = _residuals(x, frame, allpts, MEMBERS[member])
    if robust_fraction == 0.0 and float(r_all.max()) > max(3 * rms, 1e-3):  # a part the family cannot follow
        grown = [(member, frame, x), ("solid", *_grown(member, frame, x, allpts, r_all > max(3 * rms, 1e-3)))]
        member, frame, x = min(grown, key=lambda g: _enclosing_volume(g[0], g[1], g[2], allpts))
    fit = _finish(member, frame, x, pts, allpts, robust_fraction)
    if scan:
        _check_depth_seen(fit, pts)
    return fit


def _pruned(pts: np.ndarray, fraction: float) -> np.ndarray:
    """The points without gross outliers: those farther from the points' median than the median distance
    plus six median absolute deviations, at most ``fraction`` of them (the farthest first)."""
    d = np.linalg.norm(pts - np.median(pts, axis=0), axis=1)
    med = float(np.median(d))
    cut = med + 6.0 * float(np.median(np.abs(d - med))) + 1e-4
    far = np.flatnonzero(d > cut)
    drop = far[np.argsort(d[far])[::-1][: int(fraction * len(pts))]]
    return np.delete(pts, drop, axis=0)


def _check_depth_seen(fit: Fit, pts: np.ndarray) -> None:
    """Refuse a thin solid fitted to a scan whose points, across it, spread no more than their noise: one
    surface seen from one side (a single view of one face of a box fits a disc), whose depth is unknown."""
    axes = np.asarray(fit.axes)
    reach = np.asarray(fit.half_m) + fit.rounding_m + np.array([0.0, 1.0, 1.0]) * fit.section_rounding_m
    k = int(np.argmin(reach))
    if reach[k] >= THIN * reach.max():
        return
    across = float(np.std((pts - np.asarray(fit.center_m)) @ axes[k]))
    if across <= 2.5 * fit.rms_m + 1e-4:
        raise InvalidInputError(
            f"the scan shows one side of a thin solid ({2 * reach.max() / MM:.1f} mm across, {2 * reach[k] / MM:.1f} "
            f"mm deep along {np.round(axes[k], 3).tolist()}): its depth was not measured; scan it from more sides, "
            "or give its shape"
        )


def _bounded(member: str, frame: np.ndarray, x: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """The solid's core cut back to the points' box in its own frame where it reaches beyond it: an open
    surface (a tube without its caps) fits a core of any length; the points say how long it is."""
    sizes = _sizes(x, MEMBERS[member])
    axes = frame @ _turn(x[3:6]).T
    local = (pts - x[:3]) @ axes.T
    lo, hi = local.min(axis=0), local.max(axis=0)
    reach = sizes[4] + np.array([0.0, sizes[3], sizes[3]])
    over = (sizes[:3] > 0) & (sizes[:3] + reach > (hi - lo) / 2 + np.maximum(0.05 * (hi - lo), 1e-3))
    if not over.any():
        return x
    mid = np.where(over, (lo + hi) / 2, 0.0)
    sizes[:3] = np.where(over, np.maximum((hi - lo) / 2 - reach, 0.0), sizes[:3])
    out = np.concatenate([x[:3] + axes.T @ mid, x[3:6], np.zeros(len(x) - 6)])
    out[6:] = np.sqrt(sizes[list(MEMBERS[member])])
    return out


def _grown(member: str, frame: np.ndarray, x: np.ndarray, pts: np.ndarray, out: np.ndarray):
    """The whole family's frame and parameters of the solid grown to the points' box in its own frame:
    the centre at the box's middle, each core half extent the box's less the roundings' reach along that
    axis (a handle makes the section deeper on its side, instead of rounding everything out). An axial
    member's section turns first so that e3 points at the points ``out`` side (its axes there are any)."""
    sizes = _sizes(x, MEMBERS[member])
    axes = frame @ _turn(x[3:6]).T
    if member in (*_AXIAL, "sphere") and out.any():
        d = (pts[out] - x[:3]).mean(axis=0)
        d -= (d @ axes[0]) * axes[0] if member != "sphere" else 0.0
        if np.linalg.norm(d) > 1e-9:
            e3 = d / np.linalg.norm(d)
            e1 = axes[0] - (axes[0] @ e3) * e3
            e1 /= np.linalg.norm(e1)
            axes = np.stack([e1, np.cross(e3, e1), e3])
    local = (pts - x[:3]) @ axes.T
    lo, hi = local.min(axis=0), local.max(axis=0)
    reach = sizes[4] + np.array([0.0, sizes[3], sizes[3]])
    core = np.maximum((hi - lo) / 2 - reach, 0.0)
    return axes, np.concatenate([x[:3] + axes.T @ ((lo + hi) / 2), np.zeros(3), np.sqrt(np.r_[core, sizes[3:]])])


def _enclosing_volume(member: str, frame: np.ndarray, x: np.ndarray, pts: np.ndarray) -> float:
    """The volume of the solid once pushed out to enclose ``pts`` (of its oriented bounding box) [m³]."""
    sizes = _sizes(x, MEMBERS[member])
    grow = max(float(_residuals(x, frame, pts, MEMBERS[member]).max()), 0.0)
    across = sizes[3] + sizes[4] + grow
    return float(np.prod(2 * (sizes[:3] + np.array([sizes[4] + grow, across, across]))))


def _to_solid(member: str, x: np.ndarray) -> np.ndarray:
    """A member's parameters as the whole family's; a size it fixed at zero starts at 1 mm (a size's
    parameter is its square root, whose gradient vanishes at zero)."""
    return np.concatenate([x[:6], np.sqrt(np.maximum(_sizes(x, MEMBERS[member]), 1e-3))])


def _finish(member, frame, x, pts, allpts, robust_fraction) -> Fit:
    sizes = _sizes(x, MEMBERS[member])
    sizes[sizes < SNAP * float(np.ptp(pts, axis=0).max())] = 0.0
    axes = np.eye(3) if member == "sphere" else frame @ _turn(x[3:6]).T  # a sphere's axes are any: the base's
    c = x[:3]
    shape = ShapeParams(tuple(axes.ravel()), tuple(sizes[:3]), sizes[3], sizes[4])

    def dist(p):
        q = p - c
        return np.asarray(sdf(shape, q[:, 0], q[:, 1], q[:, 2], 0.0))

    r = dist(pts)
    if robust_fraction > 0.0:  # the residuals of the points kept (the worst share is noise)
        r = r[np.abs(r) <= np.quantile(np.abs(r), 1.0 - robust_fraction)]
    r_all = dist(allpts)
    # at most the robust fraction of the points outside (an order statistic: a quantile interpolates
    # between two points and left one more out than the fraction allows)
    left_out = math.floor(robust_fraction * len(r_all) + 1e-9)
    need = float(np.sort(r_all)[len(r_all) - 1 - left_out])
    inflation = max(need, 0.0)
    enclosed = float(np.mean(r_all <= inflation + 1e-12))
    return Fit(
        member=member,
        center_m=tuple(float(v) for v in c),
        axes=tuple(tuple(float(v) for v in row) for row in axes),
        half_m=(float(sizes[0]), float(sizes[1]), float(sizes[2])),
        section_rounding_m=float(sizes[3]),
        rounding_m=float(sizes[4]) + inflation,
        rms_m=float(math.sqrt(float(np.mean(r * r)))),
        max_residual_m=float(np.max(np.abs(r))),
        inflation_m=inflation,
        points=len(allpts),
        enclosed_fraction=enclosed,
    )
