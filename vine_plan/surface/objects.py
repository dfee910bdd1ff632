"""Objects from real surfaces: the ``mesh_file`` / ``points_file`` fields of an object file, and the
object file ``vine-plan object fit`` writes.

A surface file is in its own frame and units: ``surface_origin_mm`` and ``surface_axes`` (rows: the
file's x, y, z axes in the robot's base frame) place it, ``units`` (``mm`` or ``m``) scales it. The
solid is fitted to it on load and kept in the cache under the file's SHA-256 and these settings.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vine_plan import cache
from vine_plan.errors import InvalidInputError
from vine_plan.schema import Table
from vine_plan.surface.check import Surface
from vine_plan.surface.fit import Fit, fit_solid
from vine_plan.surface.read import UNITS, SurfaceFile, read_surface
from vine_plan.units import MM

FIT_VERSION = 3
"""Part of the fit's cache key: bump it when the fit changes what it returns."""
MESH_SAMPLES = 6000
"""Area-weighted samples of a mesh's surface the fit runs on (its vertices are enclosed too) [-]."""
FIT_TOLERANCE_MM = 2.0
"""Largest RMS residual of a fit an object file accepts by default [mm]."""
SURFACE_TOLERANCE_MM = 1.0
"""How far a finger may cut the real surface by default [mm]."""


@dataclass(frozen=True)
class Fitted:
    """An object's solid fitted to its surface, in the base frame (mm at the file's edge)."""

    dims_mm: tuple[float, ...]
    """The solid's dimensions as ``ObjectSpec.dims_m`` orders them [mm]."""
    position_mm: tuple[float, float, float]
    axes: tuple[tuple[float, float, float], ...]
    com_offset_mm: tuple[float, float, float]
    """Volume centroid minus the solid's centre (a closed mesh), else zero [mm]."""
    volume_m3: float | None
    """The mesh's volume when it is closed and manifold [m³]."""
    info: dict
    surface: Surface


def placed(sf: SurfaceFile, origin_mm, axes) -> np.ndarray:
    """The file's points in the base frame [m]: origin + x e_x + y e_y + z e_z."""
    a = np.eye(3) if axes is None else np.asarray(axes, float)
    return np.asarray(origin_mm, float) * MM + sf.points_m @ a


def fit_surface(sf: SurfaceFile, points_m: np.ndarray, robust_fraction: float) -> Fit:
    """The fit of a surface file's placed points (a mesh: on area samples, enclosing its vertices), cached."""
    key = cache.digest(FIT_VERSION, sf.sha256, sf.kind, np.round(points_m[:8], 12).tolist(), len(points_m),
                       robust_fraction)  # fmt: skip

    def build() -> Fit:
        if sf.faces is None:
            try:
                return fit_solid(points_m, robust_fraction, scan=True)
            except InvalidInputError as e:
                raise InvalidInputError(f"{sf.path}: {e}") from e
        import trimesh

        mesh = trimesh.Trimesh(points_m, sf.faces, process=False)
        samples, _ = trimesh.sample.sample_surface(mesh, MESH_SAMPLES, seed=0)
        return fit_solid(samples, robust_fraction, enclose=points_m)

    return cache.cached("fit", key, build)


def fit_info(fit: Fit, sf: SurfaceFile, robust_fraction: float, source: str | None = None) -> dict:
    """The fit's figures as an object file's ``fit`` table keeps them (mm); ``source``: the file as the
    user named it (relative to the object file: a plan does not depend on where the checkout is)."""
    return {
        "member": fit.member,
        "rms_mm": round(fit.rms_m / MM, 4),
        "max_residual_mm": round(fit.max_residual_m / MM, 4),
        "inflation_mm": round(fit.inflation_m / MM, 4),
        "points": fit.points,
        "enclosed_fraction": round(fit.enclosed_fraction, 6),
        "robust_fraction": robust_fraction,
        "source_file": source or sf.path,
        "sha256": sf.sha256,
    }


def solid_dims_mm(fit: Fit) -> tuple[float, ...]:
    """The ``solid`` dimensions of a fit: the core box's full sizes, the two roundings [mm]."""
    return (*(round(2 * h / MM, 6) for h in fit.half_m), round(fit.section_rounding_m / MM, 6),
            round(fit.rounding_m / MM, 6))  # fmt: skip


def volume_of(sf: SurfaceFile, points_m: np.ndarray) -> tuple[float | None, np.ndarray | None]:
    """Volume [m³] and volume centroid [m] of a closed, manifold mesh (None, None otherwise)."""
    if sf.faces is None or not sf.watertight:
        return None, None
    import trimesh

    mesh = trimesh.Trimesh(points_m, sf.faces, process=False)
    return abs(float(mesh.volume)), np.asarray(mesh.center_mass, float)


def fit_object(r: Table, key: str, where: str) -> Fitted:
    """Read the surface fields of an object table, fit the solid and check the fit."""
    kind = "mesh" if key == "mesh_file" else "points"
    name = r.string(key, max_len=4096)
    path = Path(name) if Path(name).is_absolute() else Path(where).parent / name
    units = r.string("units", default="mm", choices=tuple(UNITS))
    origin = r.vector("surface_origin_mm", 3, "mm", lo=-1e5, hi=1e5, default=(0.0, 0.0, 0.0))
    axes = r.frame("surface_axes")
    robust = r.number("robust_fraction", "-", lo=0.0, hi=0.2, default=0.0)
    fit_tol = r.number("fit_tolerance_mm", "mm", lo=0.0, lo_open=True, hi=1e3, default=FIT_TOLERANCE_MM)
    surf_tol = r.number("surface_tolerance_mm", "mm", lo=0.0, hi=1e3, default=SURFACE_TOLERANCE_MM)
    sf = read_surface(path, kind, units, field=r.name(key))
    pts = placed(sf, origin, axes)
    fit = fit_surface(sf, pts, robust)
    stray = "robust_fraction =" if sf.kind == "points" and robust == 0.0 else ""
    check_fit(fit, fit_tol, f"{r.where}: {r.name(key)} = {name!r}", stray)
    volume, centroid = volume_of(sf, pts)
    com = (0.0, 0.0, 0.0) if centroid is None else tuple(round(float(v), 6) for v in (centroid - fit.center_m) / MM)
    info = fit_info(fit, sf, robust, name)
    return Fitted(
        dims_mm=solid_dims_mm(fit),
        position_mm=tuple(float(v) / MM for v in fit.center_m),
        axes=fit.axes,
        com_offset_mm=com,
        volume_m3=volume,
        info=info,
        surface=Surface(kind, pts, sf.faces, name, sf.sha256, surf_tol * MM),
    )


def check_fit(fit: Fit, tolerance_mm: float, what: str, outliers: str = "") -> None:
    """Refuse a fit whose RMS residual exceeds the tolerance, in one line; ``outliers``: how to leave a
    scan's stray points out (the setting's name), where none were left out."""
    if fit.rms_m / MM > tolerance_mm:
        stray = f", or, if the scan has stray points, leave them out ({outliers} 0.02)" if outliers else ""
        raise InvalidInputError(
            f"{what}: the fitted {fit.member}'s RMS residual {fit.rms_m / MM:.2f} mm (largest "
            f"{fit.max_residual_m / MM:.2f} mm) exceeds fit_tolerance_mm = {tolerance_mm:g}: the surface is not a "
            f"sphere, cylinder, capsule or (rounded) box; raise the tolerance to accept the enclosing solid{stray}"
        )
