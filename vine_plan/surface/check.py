"""A real surface in the robot's base frame, and a grasp's fingers and contacts measured against it.

The planner plans on the fitted solid, which encloses the surface; these checks measure the
result against the surface itself: a mesh through trimesh's proximity queries (signed: a finger
sample inside the mesh cuts it by its depth plus the finger's radius), a point cloud through a
k-d tree (unsigned: the nearest point).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vine_plan.units import MM


@dataclass(frozen=True, eq=False)
class Surface:
    """The real surface of an object, base frame [m]."""

    kind: str
    """``mesh`` or ``points``."""
    points_m: np.ndarray = field(repr=False)
    """The mesh's vertices or the cloud's points (n, 3) [m]."""
    faces: np.ndarray | None = field(repr=False)
    source: str
    """The file it was read from."""
    sha256: str
    tolerance_m: float
    """How far a finger may cut it, or a contact lie off it, before the grasp is refused [m]."""
    fit: dict = field(default_factory=dict)
    """The fit's figures (member, RMS and largest residual, inflation), mm, for reports."""

    def _mesh(self):
        m = self.__dict__.get("_m")
        if m is None:
            import trimesh

            m = trimesh.Trimesh(self.points_m, self.faces, process=False)
            object.__setattr__(self, "_m", m)
        return m

    def _tree(self):
        t = self.__dict__.get("_t")
        if t is None:
            from scipy.spatial import cKDTree

            t = cKDTree(self.points_m)
            object.__setattr__(self, "_t", t)
        return t

    def distance(self, q) -> np.ndarray:
        """Distance [m] of points (n, 3) from the surface: for a closed mesh negative inside; for a
        point cloud to the nearest point (it has no inside)."""
        q = np.atleast_2d(np.asarray(q, float))
        if self.faces is None:
            return self._tree().query(q)[0]
        m = self._mesh()
        from trimesh.proximity import closest_point

        _p, d, _tri = closest_point(m, q)
        if m.is_watertight:
            d = np.where(m.contains(q), -d, d)
        return np.asarray(d, float)

    def display_points(self, n: int = 2000, seed: int = 0) -> np.ndarray:
        """At most ``n`` points of the surface, for figures and plan files (a seeded subset)."""
        pts = self.points_m
        if len(pts) <= n:
            return pts
        return pts[np.random.default_rng(seed).choice(len(pts), n, replace=False)]


def finger_clearance(surface: Surface, fingers: list[tuple[str, np.ndarray]], radius_m: float) -> dict:
    """The least clearance [m] of finger tubes (name, axis samples (n, 3), base frame) of ``radius_m``
    from the surface (negative: the finger cuts it), with which finger and where."""
    worst = {"clearance_m": np.inf, "finger": "", "point_m": None}
    for name, axis in fingers:
        c = surface.distance(axis) - radius_m
        i = int(np.argmin(c))
        if c[i] < worst["clearance_m"]:
            worst = {"clearance_m": float(c[i]), "finger": name, "point_m": np.asarray(axis[i], float)}
    return worst


def surface_violations(surface: Surface, fingers: list[tuple[str, np.ndarray]], radius_m: float) -> list[str]:
    """Why a grasp cuts the real surface (empty when every finger clears it within the tolerance)."""
    w = finger_clearance(surface, fingers, radius_m)
    if w["clearance_m"] >= -surface.tolerance_m:
        return []
    where = np.round(w["point_m"] / MM, 1).tolist()
    return [
        f"finger {w['finger']} cuts the real surface ({surface.kind} {surface.source}) by "
        f"{-w['clearance_m'] / MM:.2f} mm at {where} mm (tolerance {surface.tolerance_m / MM:g} mm)"
    ]
