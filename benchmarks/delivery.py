"""Delivery scheduling speed and quality: 4, 8, 12, 16 and 24 targets (one payload each).

Exact dynamic programming over subsets where it is tractable (up to 14 targets) and the
nearest-neighbour + 2-opt heuristic everywhere, with the heuristic's gap to the exact
optimum (where known) and to the lower bound. Goal (issue 6): 12 targets exact under 2 s.

Run: ``python benchmarks/delivery.py``. Uses the prototype without its other tools, so
that 24 payloads fit on the membrane.
"""

from __future__ import annotations

import time
import tomllib
from importlib import resources

import numpy as np

from vine_plan.planning.delivery import _held_karp, _heuristic, cost_tensor, lower_bound, parse_delivery
from vine_plan.robot import parse_robot


def robot_without_tools():
    d = tomllib.loads((resources.files("vine_plan") / "robots" / "prototype.toml").read_text())
    d["tools"] = []
    return parse_robot(d, "prototype-payloads-only")


def instance(n: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {
        "name": f"n{n}",
        "assignment": "pool",
        "targets": [
            {
                "name": f"T{i}",
                "tip_mm": [float(rng.uniform(-90, 90)), float(rng.uniform(-90, 90)), float(rng.uniform(420, 600))],
            }
            for i in range(n)
        ],
        "payloads": [{"name": f"P{i}", "material_mm": -150.0 - 25.0 * i, "mass_g": 2, "size_mm": 20} for i in range(n)],
    }


def main() -> None:
    robot = robot_without_tools()
    print(
        f"{'targets':>8}{'costs s':>9}{'exact s':>9}{'exact total s':>15}{'heur s':>9}{'heur total s':>14}"
        f"{'gap to exact':>14}{'bound s':>9}{'gap to bound':>14}"
    )
    for n in (4, 8, 12, 16, 24):
        prob = parse_delivery(instance(n), robot, f"n{n}")
        t0 = time.perf_counter()
        first, c = cost_tensor(robot, prob)
        t_cost = time.perf_counter() - t0
        exact_t, exact_total = float("nan"), float("nan")
        if n <= 14:
            t0 = time.perf_counter()
            exact_total, _ = _held_karp(first, c, n, n)
            exact_t = time.perf_counter() - t0
        t0 = time.perf_counter()
        heur_total, _ = _heuristic(first, c, n, n)
        heur_t = time.perf_counter() - t0
        bound = lower_bound(first, c, n)
        gap_exact = heur_total / exact_total - 1 if n <= 14 else float("nan")
        print(
            f"{n:>8}{t_cost:>9.2f}{exact_t:>9.3f}{exact_total:>15.2f}{heur_t:>9.3f}{heur_total:>14.2f}"
            f"{gap_exact:>14.2%}{bound:>9.2f}{heur_total / bound - 1:>14.2%}"
        )
    print("goal: 12 targets exact (cost tensor + dynamic programming) under 2 s")


if __name__ == "__main__":
    main()
