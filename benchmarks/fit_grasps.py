"""Grasps planned on fitted meshes against grasps planned on the exact primitives (issue 26).

Run: ``python benchmarks/fit_grasps.py [--cases 20] [--json]``. Each case is a trimesh primitive
(sphere, cylinder, box, capsule in turn) of random size, at a random pose in front of the robot
(drawn again, up to ``--draws`` times, until the exact primitive can be grasped, so the comparison
is of grasps and not only of refusals): it is
written as an STL, read back through an object file's ``mesh_file`` (fitted on load) and planned; the
same object as its exact primitive is planned beside it. A case matches when both are refused, or
both choose the same finger set and mode with force margins within 10 %. Also printed: the fit's
worst relative error of the dimensions and the time of the fit against the time of planning.

The baseline in the same run is the planner against itself: the exact primitive moved by
``--nudge-mm`` (0.01 mm, a random direction) is planned too and compared with the exact one by
the same rule. A fit cannot match more often than the planner matches a copy of the object it
cannot tell apart from it (the fit's dimensions are within 0.04 %).
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from vine_plan.models.objects import parse_object
from vine_plan.planning.grasp import plan_grasp
from vine_plan.robot import default_robot

KINDS = ("sphere", "cylinder", "box", "capsule")


def case(kind: str, rng) -> tuple[trimesh.Trimesh, dict]:
    """A primitive [mm] at a random pose, and its exact object fields."""
    rot = trimesh.transformations.random_rotation_matrix(rng.random(3))
    at = [float(rng.uniform(-20, 20)), float(rng.uniform(-20, 20)), float(rng.uniform(450, 600))]
    pose = rot.copy()
    pose[:3, 3] = at
    axes = rot[:3, :3].T  # rows: the primitive's x, y, z in the base frame
    if kind == "sphere":
        d = float(rng.uniform(30, 80))
        return trimesh.creation.icosphere(4, d / 2).apply_transform(pose), {"shape": "sphere", "diameter_mm": d,
                                                                             "position_mm": at}  # fmt: skip
    if kind == "cylinder":
        d, h = float(rng.uniform(25, 70)), float(rng.uniform(30, 120))
        mesh = trimesh.creation.cylinder(d / 2, h, sections=128).apply_transform(pose)
        fields = {"shape": "cylinder", "diameter_mm": d, "length_mm": h, "axis": axes[2].tolist()}
        return mesh, {**fields, "position_mm": at}
    if kind == "capsule":
        r, h = float(rng.uniform(12, 30)), float(rng.uniform(20, 80))
        mesh = trimesh.creation.capsule(height=h, radius=r, count=[64, 64]).apply_transform(pose)
        frame = np.stack([axes[2], axes[0], axes[1]])  # e1 along the capsule's axis (trimesh's z)
        return mesh, {"shape": "solid", "size_mm": [h, 0.0, 0.0], "section_rounding_mm": 0.0, "rounding_mm": r,
                      "axes": frame.tolist(), "position_mm": at}  # fmt: skip
    e = sorted(rng.uniform(25, 90, 3).tolist())
    mesh = trimesh.creation.box(e).apply_transform(pose)
    return mesh, {"shape": "box", "size_mm": e, "axes": axes.tolist(), "position_mm": at}


def same(got: dict, want: dict) -> bool:
    """Both refused, or the same finger set and mode with margins within 10 %."""
    if got["feasible"] != want["feasible"]:
        return False
    if not got["feasible"]:
        return True
    return (got["finger_set"], got["mode"]) == (want["finger_set"], want["mode"]) and abs(
        got["margin_n"] - want["margin_n"]
    ) <= 0.10 * abs(want["margin_n"])


def decide(robot, obj) -> dict:
    t0 = time.perf_counter()
    res = plan_grasp(robot, obj)
    out = {"feasible": res.feasible, "plan_s": time.perf_counter() - t0}
    if res.feasible:
        c = res.chosen.solution
        out.update(finger_set=c.finger_set, mode=c.mode, margin_n=res.force.margin_n)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--draws", type=int, default=8, help="draws per case until the exact primitive is graspable")
    ap.add_argument("--nudge-mm", type=float, default=0.01, help="the planner's own baseline: the exact object moved")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    robot, rng = default_robot(), np.random.default_rng(a.seed)
    nudge = np.random.default_rng(a.seed + 1)  # its own stream: the cases are the same with or without it
    mass = {"mass_g": 60.0, "friction": 0.6}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.cases):
            kind = KINDS[i % len(KINDS)]
            base = {"schema": "vine_plan.object/1", "name": f"{kind} {i}", **mass}
            draws = 0
            while draws < a.draws:  # a pose and size the exact primitive can be grasped at
                draws += 1
                mesh, exact = case(kind, rng)
                truth = parse_object({**base, **exact}, "exact")
                want = decide(robot, truth)
                if want["feasible"]:
                    break
            stl = Path(tmp) / f"case{i}.stl"
            mesh.export(stl)
            t0 = time.perf_counter()
            fitted = parse_object({**base, "mesh_file": str(stl)}, f"{tmp}/case{i}.toml")
            fit_s = time.perf_counter() - t0
            dims = np.array(fitted.dimensions_mm()["size_mm"] + [fitted.dims_m[3] * 1e3, fitted.dims_m[4] * 1e3])
            ext_fit = sorted(2 * fitted.half_width_m(e) for e in fitted.frame())
            ext_true = sorted(2 * truth.half_width_m(e) for e in truth.frame())
            err = float(np.max(np.abs(np.subtract(ext_fit, ext_true)) / np.asarray(ext_true)))
            got = decide(robot, fitted)
            step = nudge.normal(size=3)
            moved = np.asarray(exact["position_mm"]) + a.nudge_mm * step / np.linalg.norm(step)
            nudged = decide(robot, parse_object({**base, **exact, "position_mm": moved.tolist()}, "nudged"))
            match, self_match = same(got, want), same(nudged, want)
            rows.append({"case": i, "kind": kind, "member": fitted.fit["member"], "dims_error": round(err, 5),
                         "fit_s": round(fit_s, 3), "draws": draws, "fitted": got, "exact": want, "nudged": nudged,
                         "match": match, "nudged_match": self_match, "solid_mm": dims.round(3).tolist()})  # fmt: skip
            if not a.json:
                verdict = f"{'match' if match else 'DIFFERS'} / {'match' if self_match else 'DIFFERS'}"
                print(f"{i:>3} {kind:<9} fit {fitted.fit['member']:<9} dims {err:7.3%}  fit {fit_s:5.2f} s  "
                      f"fitted {_short(got):<30} exact {_short(want):<30} nudged {_short(nudged):<30} {verdict}",
                      flush=True)  # fmt: skip
    matches = sum(r["match"] for r in rows)
    summary = {"cases": len(rows), "matches": matches, "nudged_matches": sum(r["nudged_match"] for r in rows),
               "both_differ": sum(not r["match"] and not r["nudged_match"] for r in rows),
               "nudge_mm": a.nudge_mm, "worst_dims_error": max(r["dims_error"] for r in rows),
               "feasible": sum(r["exact"]["feasible"] for r in rows)}  # fmt: skip
    if a.json:
        print(json.dumps({"summary": summary, "cases": rows}, indent=2))
    else:
        print(f"fit: {matches}/{len(rows)} match the exact primitive (both refused, or the same set and mode with "
              f"margins within 10 %); baseline, the planner against itself: {summary['nudged_matches']}/{len(rows)} "
              f"of the exact primitives moved by {a.nudge_mm:g} mm match; {summary['feasible']} feasible; worst "
              f"dimension error {summary['worst_dims_error']:.3%}")  # fmt: skip


def _short(d: dict) -> str:
    return f"{d.get('finger_set', '-')}/{d.get('mode', '-')} {d.get('margin_n', math.nan):.3f} N"


if __name__ == "__main__":
    main()
