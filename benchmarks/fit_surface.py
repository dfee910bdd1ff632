"""Surface fit speed and accuracy (issue 26): a 100 000-point scan fitted against trimesh's own bounding
primitives of the same points, in the same run.

Run: ``python benchmarks/fit_surface.py [--points 100000] [--json]``. Goal: a 100 000-point scan
fitted in under 1 s. Each scan is one view of a primitive (a sphere, a cylinder, a box) with 1 mm depth
noise; the fit is :func:`vine_plan.surface.fit.fit_solid` with a 2 % robust fraction. The baseline is
trimesh's ``bounding_primitive`` (the smallest of its bounding sphere, cylinder and oriented box, which
encloses every point: noise and all) and, alone, its oriented box. Accuracy is the worst error of the
extents along the true axes [mm], against the primitive the scan was made from.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import trimesh

from vine_plan.surface.fit import fit_solid


def scan(mesh: trimesh.Trimesh, n: int, rng) -> np.ndarray:
    """One view from the origin (the robot's base) of ``mesh``: its facing side, 1 mm depth noise."""
    pts, face = trimesh.sample.sample_surface(mesh, 4 * n, seed=int(rng.integers(1 << 30)))
    ray = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    seen = np.einsum("ij,ij->i", mesh.face_normals[face], ray) < -0.05
    pts, ray = pts[seen][:n], ray[seen][:n]
    return pts + rng.normal(0.0, 1e-3, (len(pts), 1)) * ray


def cases(rng):
    at = np.eye(4)
    at[:3, 3] = [0.0, 0.0, 0.5]
    turn = trimesh.transformations.rotation_matrix(math.radians(30), [1, 1, 0])
    sphere = trimesh.creation.icosphere(5, 0.025)
    cyl = trimesh.creation.cylinder(0.02, 0.08, sections=256)
    box = trimesh.creation.box((0.06, 0.04, 0.03))
    return [
        ("sphere d50", sphere.copy().apply_transform(at), np.array([0.05, 0.05, 0.05])),
        ("cylinder d40 l80", cyl.copy().apply_transform(at @ turn), np.array([0.04, 0.04, 0.08])),
        ("box 60x40x30", box.copy().apply_transform(at @ turn), np.array([0.06, 0.04, 0.03])),
    ]


def extents_error_mm(shape_distance, mesh: trimesh.Trimesh, truth) -> float:
    """Worst error [mm] of how far the fitted surface lies from the true one, over the true surface."""
    pts = trimesh.sample.sample_surface(mesh, 4000, seed=1)[0]
    return float(np.max(np.abs(shape_distance(pts)))) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    rows = []
    for name, mesh, _dims in cases(rng):
        pts = scan(mesh, a.points, rng)
        t_fit, t_prim, t_obb = [], [], []
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            fit = fit_solid(pts, robust_fraction=0.02)
            t_fit.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            prim = trimesh.PointCloud(pts).bounding_primitive
            t_prim.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            trimesh.bounds.oriented_bounds(pts)
            t_obb.append(time.perf_counter() - t0)
        err_fit = extents_error_mm(fit.distance, mesh, None)
        err_prim = extents_error_mm(lambda p, prim=prim: -prim.nearest.signed_distance(p), mesh, None)
        rows.append(
            {
                "scan": name,
                "points": len(pts),
                "fit_s": min(t_fit),
                "bounding_primitive_s": min(t_prim),
                "oriented_box_s": min(t_obb),
                "fit_member": fit.member,
                "fit_worst_surface_error_mm": round(err_fit, 3),
                "bounding_primitive_worst_surface_error_mm": round(err_prim, 3),
                "fit_encloses_truth": bool(fit.distance(mesh.vertices).max() <= 0.0),
            }
        )
    if a.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{'scan':<18}{'points':>8}{'fit':>9}{'trimesh prim.':>15}{'ratio':>7}{'OBB':>8}  member    "
          f"{'err fit':>8}{'err prim.':>10}  encloses")  # fmt: skip
    for r in rows:
        print(
            f"{r['scan']:<18}{r['points']:>8}{r['fit_s']:>8.3f}s{r['bounding_primitive_s']:>14.3f}s"
            f"{r['fit_s'] / r['bounding_primitive_s']:>7.2f}{r['oriented_box_s']:>7.3f}s  {r['fit_member']:<9}"
            f"{r['fit_worst_surface_error_mm']:>7.2f}mm{r['bounding_primitive_worst_surface_error_mm']:>8.2f}mm  "
            f"{r['fit_encloses_truth']}"
        )
    print("goal: fit < 1 s per 100 000-point scan; ratio = fit time / trimesh's bounding_primitive time")


if __name__ == "__main__":
    main()
