"""Max-enclosable-diameter map speed: the full map (pressure 0–50 kPa step 1, toroid angle
0–180° step 1, 9 231 cells) vectorized against a per-cell loop on the same function.

Run: ``python benchmarks/maps.py [--loop-cells N]``. Goal (issue 3): full map under 2 s.
The loop runs on N random cells (default: all) and is scaled to the full map.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import per_call_s

from vine_plan.models.contact import FingerGeom
from vine_plan.models.fingers import finger_of
from vine_plan.models.grasp import max_enclosable_radius
from vine_plan.robot import default_robot
from vine_plan.units import DEG, KPA


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--loop-cells", type=int, default=0, help="cells for the loop baseline (0: all)")
    args = ap.parse_args()
    robot = default_robot()
    tool = robot.tools_of("finger_set")[0]
    f = finger_of(robot, tool.name)
    fg = FingerGeom.of(f, tool.anchor_offset_rad, robot.torus_radius_m)
    p = np.arange(0, 51, 1.0) * KPA
    t = np.arange(0, 181, 1.0) * DEG
    cells = len(p) * len(t)

    full = per_call_s(lambda: max_enclosable_radius(f, fg, p[:, None], t[None, :]), 1, 3)
    pp, tt = np.meshgrid(p, t, indexing="ij")
    idx = np.arange(cells)
    if args.loop_cells:
        idx = np.random.default_rng(0).choice(cells, args.loop_cells, replace=False)
    t0 = time.perf_counter()
    loop_vals = [float(max_enclosable_radius(f, fg, pp.flat[i], tt.flat[i])) for i in idx]
    loop = (time.perf_counter() - t0) * cells / len(idx)
    vec = max_enclosable_radius(f, fg, p[:, None], t[None, :]).ravel()[idx]
    agree = np.allclose(np.nan_to_num(vec, nan=-1), np.nan_to_num(loop_vals, nan=-1), atol=1e-9)

    print(f"finger {f.name}, {cells} cells ({len(p)} pressures x {len(t)} toroid angles)")
    print(f"{'vectorized full map':<28}{full:>10.3f} s   goal < 2 s")
    print(f"{'per-cell loop (full map)':<28}{loop:>10.3f} s   ({len(idx)} cells timed)")
    print(f"{'loop / vectorized':<28}{loop / full:>10.1f} x")
    print(f"{'results identical':<28}{agree!s:>10}")


if __name__ == "__main__":
    main()
