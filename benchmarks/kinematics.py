"""Kinematics speed: one IK call, a vectorized batch against a per-target loop, and FK.

Run: ``python benchmarks/kinematics.py``. Goals (issue 2): single IK < 100 µs, batch
> 500 000 targets/s, FK < 2 ms. Ratios are against the per-target loop in the same run.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import per_call_s

from vine_plan.models.kinematics import TipState, forward_kinematics, ik_travel
from vine_plan.robot import default_robot


def main() -> None:
    robot = default_robot()
    home = TipState.home(robot)
    rng = np.random.default_rng(0)
    n = 10_000
    tips = np.column_stack([rng.uniform(-0.15, 0.15, n), rng.uniform(-0.15, 0.15, n), rng.uniform(0.2, 0.9, n)])
    zetas = rng.uniform(-0.2, 0.2, n)
    one_tip, one_zeta = tips[0], float(zetas[0])

    single = per_call_s(lambda: ik_travel(robot, home, one_tip, one_zeta), 2000)
    batch = per_call_s(lambda: ik_travel(robot, home, tips, zetas), 5)
    loop = per_call_s(lambda: [ik_travel(robot, home, t, z) for t, z in zip(tips, zetas, strict=True)], 1, 3)
    travel = ik_travel(robot, home, tips[:200], zetas[:200])
    fk_times = [per_call_s(lambda d=d: forward_kinematics(robot, home, d), 5, 3) for d in travel]
    forward_kinematics(robot, home, travel[0])  # warm the cached Jacobian

    print(f"{'benchmark':<34}{'value':>16}  goal")
    print(f"{'single IK call':<34}{single * 1e6:>13.1f} µs  < 100 µs")
    print(f"{'batch IK (10 000 targets)':<34}{n / batch:>11,.0f} /s   > 500 000 /s")
    print(f"{'per-target loop (10 000 targets)':<34}{n / loop:>11,.0f} /s")
    print(f"{'batch / loop throughput ratio':<34}{loop / batch:>14.1f} x")
    print(f"{'FK median (200 targets)':<34}{np.median(fk_times) * 1e3:>13.3f} ms  < 2 ms")
    print(f"{'FK worst (200 targets)':<34}{np.max(fk_times) * 1e3:>13.3f} ms")


if __name__ == "__main__":
    main()
