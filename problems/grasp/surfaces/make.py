"""Make the real-surface examples of problems/grasp (issue 26), with no downloads: the meshes and the
scan are built here from trimesh's primitives, and each object file's expectations come from
planning the exact primitive it was made from (``--no-plan`` keeps the files' expectations, for a
check that the surfaces are reproduced byte for byte).

    python problems/grasp/surfaces/make.py            # surfaces, object files, primitives' outcomes
    python problems/grasp/surfaces/make.py --no-plan  # surfaces only

Robot held horizontally, as in the paper's Table S2 problems: z forward, y up (gravity −y), mm.
"""

from __future__ import annotations

import argparse
import math
import tomllib
from pathlib import Path

import numpy as np
import tomli_w
import trimesh

HERE = Path(__file__).resolve().parent
GRASP = HERE.parent


def _place(mesh, at_mm, rot=None):
    m = mesh.copy()
    t = np.eye(4)
    if rot is not None:
        t[:3, :3] = rot
    t[:3, 3] = at_mm
    m.apply_transform(t)
    return m


def _rot(axis, deg):
    return trimesh.transformations.rotation_matrix(math.radians(deg), axis)[:3, :3]


def mug():
    """A mug: the ceramic mug's cylinder (Table S2: 82 mm; 95 mm tall, estimated), axis vertical, and a
    handle (a half torus, 5 mm thick, 25 mm out) on the far side, away from the robot."""
    body = trimesh.creation.cylinder(radius=41.0, height=95.0, sections=96)
    body.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))  # axis along y
    ring = trimesh.creation.torus(major_radius=22.0, minor_radius=5.0, major_sections=64, minor_sections=16)
    ring.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))  # in the y-z plane...
    keep = ring.vertices[:, 2] >= -2.0  # ...the half outside the cup (toward +z), its ends inside the wall
    faces = ring.faces[keep[ring.faces].all(axis=1)]
    handle = trimesh.Trimesh(ring.vertices, faces, process=True)
    handle.remove_unreferenced_vertices()
    handle.apply_translation([0.0, 0.0, 41.0 - 3.0])
    return trimesh.util.concatenate([body, handle])


def scan(seed=7):
    """One view of the strawberry-sized sphere (50 mm, at z = 550 mm) from a camera at the base: the
    near half only, 1 mm depth noise along each ray (σ), 3000 points."""
    rng = np.random.default_rng(seed)
    centre, r = np.array([0.0, 0.0, 550.0]), 25.0
    d = rng.normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = centre + r * d
    ray = p / np.linalg.norm(p, axis=1, keepdims=True)  # from the camera at the origin
    seen = np.einsum("ij,ij->i", d, -ray) > 0.05
    p, ray = p[seen][:3000], ray[seen][:3000]
    return p + rng.normal(0.0, 1.0, (len(p), 1)) * ray


EXAMPLES = {
    "capsule_mesh": {
        "make": lambda: _place(
            trimesh.creation.capsule(height=40.0, radius=20.0, count=[48, 48]), [0, 0, 500], _rot([1, 0, 0], 90)
        ),
        "file": "capsule.stl",
        "fields": {"mass_g": 60.0, "friction": 0.6},
        "primitive": {
            "shape": "solid",
            "size_mm": [40.0, 0.0, 0.0],
            "section_rounding_mm": 0.0,
            "rounding_mm": 20.0,
            "axis": [0, 1, 0],
            "position_mm": [0, 0, 500],
        },
        "source": "a capsule (40 mm between the caps' centres, 20 mm radius), axis vertical: trimesh's capsule",
    },
    "rotated_box_mesh": {
        "make": lambda: _place(
            trimesh.creation.box((60.0, 40.0, 30.0)), [0, 0, 520], _rot([0, 1, 0], 25) @ _rot([1, 0, 0], 10)
        ),
        "file": "rotated_box.stl",
        "fields": {"mass_g": 100.0, "friction": 0.5},
        "primitive": {
            "shape": "box",
            "size_mm": [60.0, 40.0, 30.0],
            "position_mm": [0, 0, 520],
            "axes": (_rot([0, 1, 0], 25) @ _rot([1, 0, 0], 10)).T.round(12).tolist(),
        },
        "source": "a 60 x 40 x 30 mm box turned 25 deg about y and 10 deg about x: trimesh's box",
    },
    "mug_mesh": {
        "make": lambda: _place(mug(), [0, 0, 380]),
        "file": "mug.stl",
        "fields": {"mass_g": 550.0, "friction": 0.6, "robust_fraction": 0.15},
        "primitive": {
            "shape": "cylinder",
            "diameter_mm": 82.0,
            "length_mm": 95.0,
            "axis": [0, 1, 0],
            "position_mm": [0, 0, 380],
        },
        "source": "the ceramic mug of Table S2 (550 g, 82 mm; 95 mm tall, estimated) with a handle on the far side "
        "(estimated: 5 mm thick, 24 mm out), about 12 % of its surface; 15 % of the points may lie outside the fit, "
        "so the solid is the mug's body and the contacts lie on it, and the re-check holds the fingers clear of the "
        "handle against the mesh (a solid enclosing the handle too put the contacts 10 mm off the real mug)",
    },
    "strawberry_scan": {
        "make": scan,
        "file": "strawberry_scan.npy",
        "fields": {
            "mass_g": 21.0,
            "friction": 0.6,
            "max_contact_force_n": 1.5,
            "robust_fraction": 0.02,
            "surface_tolerance_mm": 3.0,
        },
        "primitive": {"shape": "sphere", "diameter_mm": 50.0, "position_mm": [0, 0, 550]},
        "source": "paper Table S2's strawberry (21 g, 50 mm) seen once from the base: the near half, 1 mm depth "
        "noise; 2 % of the points may lie outside the fit (noise), and a finger may cut them by 3 mm",
    },
}


def write_surfaces(folder: Path = HERE) -> None:
    """Every example's surface file, into ``folder``."""
    for ex in EXAMPLES.values():
        out = folder / ex["file"]
        made = ex["make"]()
        if out.suffix == ".npy":
            np.save(out, np.round(made, 4))
        else:
            made.export(out)


def expected_of(name: str, ex: dict) -> dict:
    """What the planner decides for the exact primitive: the expectations of the surface's file."""
    from vine_plan.models.objects import parse_object
    from vine_plan.planning.grasp import plan_grasp
    from vine_plan.robot import default_robot

    prim = {"schema": "vine_plan.object/1", "name": f"{name} (primitive)", **ex["primitive"]}
    prim.update({k: v for k, v in ex["fields"].items() if k in ("mass_g", "friction", "max_contact_force_n")})
    res = plan_grasp(default_robot(), parse_object(prim, f"{name} primitive"))
    if not res.feasible:
        return {"feasible": False}
    c = res.chosen.solution
    out = {"feasible": True, "mode": c.mode, "finger_set": c.finger_set}
    out.update(margin_n_min=round(0.9 * res.force.margin_n, 4), margin_n_max=round(1.1 * res.force.margin_n, 4))
    return out


def write_objects(plan: bool) -> None:
    """Every example's object file (with its primitive's outcome as expectations when ``plan``)."""
    for name, ex in EXAMPLES.items():
        path = GRASP / f"{name}.toml"
        if plan:
            expected = expected_of(name, ex)
        else:
            expected = tomllib.loads(path.read_text())["expected"]
        key = "points_file" if ex["file"].endswith(".npy") else "mesh_file"
        head = (
            "# A real-surface example (issue 26), made by problems/grasp/surfaces/make.py; its expectations are\n"
            "# what the planner decides for the exact primitive it was made from (margin within 10 %).\n"
        )
        body = {"schema": "vine_plan.object/1", "name": name, "source": ex["source"], key: "surfaces/" + ex["file"],
                **ex["fields"], "expected": expected}  # fmt: skip
        path.write_text(head + tomli_w.dumps(body))
        print(f"{path.name}: {expected}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-plan", action="store_true", help="keep the object files' expectations")
    ap.add_argument("--surfaces-only", metavar="DIR", help="write only the surface files, into DIR")
    a = ap.parse_args()
    if a.surfaces_only:
        write_surfaces(Path(a.surfaces_only))
    else:
        write_surfaces()
        write_objects(not a.no_plan)
