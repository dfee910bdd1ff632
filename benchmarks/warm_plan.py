"""Warm whole-plan time of `plan_grasp` over the Table S2 objects (issue 23's first speed figure).

Each object is planned once to build and load everything, then twice more; the best of the two
is its warm time. Prints each object, the median and the maximum, and the time to refuse an
object out of reach (issue 23: under 50 ms).

    python benchmarks/warm_plan.py
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

from startup import TABLE_S2  # the same objects as the start-up benchmark (this folder)

from vine_plan.models.objects import load_object, parse_object
from vine_plan.planning.grasp import plan_grasp
from vine_plan.robot import default_robot

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    robot = default_robot()
    warm = {}
    for name in TABLE_S2:
        obj = load_object(ROOT / "problems" / "grasp" / f"{name}.toml")
        plan_grasp(robot, obj)
        runs = []
        for _ in range(2):
            t0 = time.perf_counter()
            plan_grasp(robot, obj)
            runs.append(time.perf_counter() - t0)
        warm[name] = min(runs)
        print(f"{name:<20}{warm[name] * 1e3:>9.0f} ms", flush=True)
    v = list(warm.values())
    print(f"warm whole plan: median {statistics.median(v) * 1e3:.0f} ms, max {max(v) * 1e3:.0f} ms")
    far = parse_object(
        {"shape": "sphere", "diameter_mm": 50, "mass_g": 20, "friction": 0.6, "position_mm": [0, 0, 1400]}, "far"
    )
    t0 = time.perf_counter()
    res = plan_grasp(robot, far)
    print(f"out of reach (1.4 m): refused in {(time.perf_counter() - t0) * 1e3:.1f} ms (feasible: {res.feasible})")


if __name__ == "__main__":
    main()
