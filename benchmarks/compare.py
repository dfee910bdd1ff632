"""Baselines side by side, in one run, as ratios (issue 8).

1. Grasp NLP (IPOPT) against scipy SLSQP (finite differences) and a dense grid search, on the
   same model: time ratio and objective reached.
2. Timing: ruckig (jerk-limited, phase-synchronized) against the paper's method (S5.5: each
   axis's velocity scaled so that all end together, constant velocity), and toppra if installed.
3. Execution: open loop against closed loop on the twin, beside the paper's measured errors.
4. Delivery: exact dynamic programming against the heuristic.

Run: ``python benchmarks/compare.py``.
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_call
from delivery import instance, robot_without_tools
from grasp import grid_search, slsqp

from vine_plan.models.kinematics import TipState, counts_to_travel
from vine_plan.models.objects import load_object
from vine_plan.planning.delivery import _held_karp, _heuristic, cost_tensor, parse_delivery
from vine_plan.planning.grasp import plan_grasp
from vine_plan.planning.grasp_nlp import grasp_nlp
from vine_plan.planning.grasp_params import GraspParams
from vine_plan.planning.grasp_seed import initial_guesses as _initial_guesses
from vine_plan.planning.grasp_solve import solve_grasp_nlp
from vine_plan.problems.kinematics import EXCURSION_MM, PAPER_ERRORS_MM, trajectory_errors
from vine_plan.robot import default_robot

ROOT = Path(__file__).resolve().parent.parent


def nlp_vs_baselines(robot) -> None:
    print("1. grasp NLP (IPOPT) vs SLSQP and grid search, same model (enclosure, fingers_120)")
    head = f"   {'object':<20}{'IPOPT ms':>10}{'SLSQP/IPOPT':>13}{'grid/IPOPT':>12}"
    print(head + f"{'f IPOPT':>9}{'f SLSQP':>9}{'f grid':>9}")
    start = TipState.home(robot)
    for name in ("blue_mug", "cylindrical_object", "rectangular_object", "ceramic_mug"):
        obj = load_object(ROOT / "problems" / "grasp" / f"{name}.toml")
        nlp = grasp_nlp(robot, "fingers_120", "enclosure")
        prm = GraspParams(robot, "fingers_120", obj, start)
        if not solve_grasp_nlp(nlp, prm).feasible:
            print(f"   {name:<20} (no enclosure with fingers_120 at roll 0: skipped)")
            continue
        t_ip, sol = median_call(lambda nlp=nlp, prm=prm: solve_grasp_nlp(nlp, prm), 5)
        f_s, t_s = slsqp(nlp, prm, _initial_guesses(nlp, prm)[0])
        f_g, t_g, _ = grid_search(nlp, prm, obj)
        print(
            f"   {name:<20}{t_ip * 1e3:>10.1f}{t_s / t_ip:>13.1f}{t_g / t_ip:>12.0f}{sol.objective:>9.3f}"
            f"{f_s:>9.3f}{f_g:>9.3f}"
        )


def timing_vs_paper(robot) -> None:
    print("\n2. timing: ruckig vs the paper's velocity scaling (all axes end together, constant velocity)")
    plan = plan_grasp(robot, load_object(ROOT / "problems" / "grasp" / "strawberry.toml")).plan
    v = np.array(robot.velocity_m_s)
    ruck = paper = 0.0
    for s in plan.segments:
        if s.synchronization == "none":
            continue
        d = counts_to_travel(
            robot,
            np.array([s.end["counts"][a] for a in ("tail", "w1", "w2", "w3", "w4")])
            - np.array([s.start["counts"][a] for a in ("tail", "w1", "w2", "w3", "w4")]),
        )
        ruck += s.duration_s
        paper += float(np.max(np.abs(d) / v))
    print(
        f"   strawberry grasp motion: ruckig {ruck:.2f} s, paper's method {paper:.2f} s "
        f"(ratio {ruck / paper:.3f}); the paper's profile starts and stops at full speed: its acceleration "
        "and jerk are unbounded, ruckig's stay within 200 mm/s^2 and 2000 mm/s^3"
    )
    if importlib.util.find_spec("toppra") is None:
        print("   toppra: not installed (pip install toppra to add it to this comparison)")


def loop_vs_paper(robot) -> None:
    print("\n3. execution on the twin: open vs closed loop, paper's open loop (3 seeds)")
    for name in ("H", "plus", "axial", "cycling"):
        err = {
            closed: float(np.mean([e.mean_mm for e in trajectory_errors(robot, name, 3, closed)]))
            for closed in (False, True)
        }
        p = PAPER_ERRORS_MM[name]
        print(
            f"   {name:<8} paper {p:5.1f} mm ({100 * p / EXCURSION_MM[name]:.1f}%), open {err[False]:5.2f} mm, "
            f"closed {err[True]:5.3f} mm: open/closed {err[False] / err[True]:.1f}x, paper/closed "
            f"{p / err[True]:.1f}x"
        )


def delivery_exact_vs_heuristic() -> None:
    print("\n4. delivery: exact dynamic programming vs heuristic")
    robot = robot_without_tools()
    for n in (8, 12):
        prob = parse_delivery(instance(n), robot, f"n{n}")
        first, c = cost_tensor(robot, prob)
        t0 = time.perf_counter()
        ex, _ = _held_karp(first, c, n, n)
        te = time.perf_counter() - t0
        t0 = time.perf_counter()
        he, _ = _heuristic(first, c, n, n)
        th = time.perf_counter() - t0
        print(
            f"   {n} targets: exact {ex:.2f} s in {te * 1e3:.1f} ms, heuristic {he:.2f} s in {th * 1e3:.1f} ms: "
            f"time ratio exact/heuristic {te / th:.1f}x, objective ratio {he / ex:.4f}"
        )


def main() -> None:
    robot = default_robot()
    nlp_vs_baselines(robot)
    timing_vs_paper(robot)
    loop_vs_paper(robot)
    delivery_exact_vs_heuristic()


if __name__ == "__main__":
    main()
