"""Grasp planning speed and quality.

1. The full pipeline per Table S2 object (all candidates, forces, sequence, timing):
   median and worst of several runs.
2. The IPOPT NLP against two baselines on the *same* model (the CasADi functions of the
   built problem): scipy SLSQP with finite-difference gradients, and a dense grid search
   over toroid angle × finger pressure × body pressure (seating depth scanned, robustness
   at its best value) for enclosure candidates. Objective reached (lower is better) and
   time, as ratios.

Run: ``python benchmarks/grasp.py [--runs N]``. Goals (issue 4): NLP median under 10 ms,
whole plan under 50 ms, at least 10× faster than either baseline at an objective as good
or better.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from vine_plan.models.kinematics import TipState
from vine_plan.models.objects import load_object
from vine_plan.planning.grasp import plan_grasp
from vine_plan.planning.grasp_nlp import GraspParams, _initial_guess, grasp_nlp, solve_grasp_nlp
from vine_plan.robot import default_robot

ROOT = Path(__file__).resolve().parent.parent


def slsqp(nlp, prm, x0):
    """Scipy SLSQP on the same objective and constraints, finite-difference gradients."""
    from scipy.optimize import minimize

    fexpr = nlp.solver.get_function("nlp_f")
    pv = prm.vector
    lbg, ubg = nlp.lbg, nlp.ubg

    def f(xv):
        return float(fexpr(xv, pv)[0])

    def g(xv):
        return np.asarray(nlp.g_fn(xv, pv)).ravel()

    eq = np.isfinite(lbg) & (lbg == ubg)
    cons = [
        {"type": "eq", "fun": lambda xv: g(xv)[eq] - lbg[eq]},
        {
            "type": "ineq",
            "fun": lambda xv: np.concatenate(
                [(g(xv) - lbg)[~eq & np.isfinite(lbg)], (ubg - g(xv))[~eq & np.isfinite(ubg)]]
            ),
        },
    ]
    bounds = list(zip(nlp.lbx, nlp.ubx, strict=True))
    t0 = time.perf_counter()
    res = minimize(f, x0, method="SLSQP", bounds=bounds, constraints=cons, options={"maxiter": 300, "ftol": 1e-9})
    dt = time.perf_counter() - t0
    viol = np.maximum(lbg - g(res.x), 0) + np.maximum(g(res.x) - ubg, 0)
    ok = viol.max() < 1e-6
    return (float(res.fun) if ok else math.inf), dt


def grid_search(nlp, prm):
    """Dense grid over toroid × finger pressure × body pressure, seating scanned, best feasible t."""
    robot = nlp.robot
    tool = robot.tool(nlp.finger_set)
    rt = robot.torus_radius_m
    c = prm.vector[:3]
    n = c / np.linalg.norm(c)
    th = np.radians(np.arange(60, 181, 3.0))
    pf = np.arange(nlp.lbx[4], nlp.ubx[4] + 1e-9, 2.5)
    pb = np.arange(nlp.lbx[5], nlp.ubx[5] + 1e-9, 5.0)
    r = prm.radius_m
    floor = math.sqrt(r * r + 2 * r * rt)
    yc = floor + np.linspace(0.0, 0.12, 15)
    T, PF, PB, YC = (a.ravel() for a in np.meshgrid(th, pf, pb, yc, indexing="ij"))
    zeta = (T - math.pi / 2) * rt - tool.material_m
    tips = c[None, :] - (YC - rt)[:, None] * n[None, :]
    m = len(T)
    t0 = time.perf_counter()
    X0 = np.vstack([tips.T, zeta, PF, PB, YC, np.zeros(m)])
    X1 = X0.copy()
    X1[7] = 1.0
    gmap = nlp.g_fn.map(m)
    fmap = nlp.solver.get_function("nlp_f").map(m)
    P = np.tile(prm.vector[:, None], (1, m))
    g0 = np.asarray(gmap(X0, P))
    g1 = np.asarray(gmap(X1, P))
    with_t = (g0 - g1) > 0.5  # constraints of the form margin - t
    lb, ub = nlp.lbg[:, None], nlp.ubg[:, None]
    tstar = np.clip(np.min(np.where(with_t, g0 - lb, np.inf), axis=0), 0.0, 1.0)
    gt = g0 - with_t * tstar[None, :]
    eq = (nlp.lbg == nlp.ubg)[:, None]
    ok_ineq = np.all(np.where(eq, True, (gt >= lb - 1e-9) & (gt <= ub + 1e-9)), axis=0)
    ok_eq = np.all(np.where(eq, np.abs(gt - lb) < 1e-6, True), axis=0)
    ok = ok_ineq & ok_eq & np.all(g0 - lb >= -1e-9, axis=0, where=with_t)
    X = X0.copy()
    X[7] = tstar
    f = np.asarray(fmap(X, P)).ravel()
    f = np.where(ok, f, np.inf)
    dt = time.perf_counter() - t0
    return float(f.min()), dt, m


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=7)
    args = ap.parse_args()
    robot = default_robot()
    objs = sorted((ROOT / "problems" / "grasp").glob("*.toml"))
    print("1. full pipeline per object (all four candidates, forces, sequence, timing)")
    print(f"   {'object':<20}{'feasible':>9}{'NLP median ms':>15}{'plan median ms':>16}{'plan worst ms':>15}")
    nlp_all, plan_all = [], []
    for f in objs:
        obj = load_object(f)
        plan_grasp(robot, obj)  # build and cache the NLPs and maps
        plans, per_nlp = [], []
        for _ in range(args.runs):
            t0 = time.perf_counter()
            res = plan_grasp(robot, obj)
            plans.append((time.perf_counter() - t0) * 1e3)
            per_nlp += [c.stats["solve_time_ms"] for c in res.candidates if c.stats.get("iterations")]
        nlp_all += per_nlp
        plan_all += plans
        print(
            f"   {obj.name:<20}{res.feasible!s:>9}{np.median(per_nlp) if per_nlp else 0:>15.2f}"
            f"{np.median(plans):>16.2f}{np.max(plans):>15.2f}"
        )
    print(
        f"   all objects: NLP solve median {np.median(nlp_all):.2f} ms (goal < 10), "
        f"plan median {np.median(plan_all):.2f} ms, worst {np.max(plan_all):.2f} ms (goal < 50)"
    )

    print("\n2. NLP against baselines on the same model (enclosure candidates that IPOPT solves)")
    print(
        f"   {'object / finger set':<32}{'IPOPT f':>9}{'ms':>7}{'SLSQP f':>9}{'ms':>8}{'grid f':>9}{'ms':>8}"
        f"{'x SLSQP':>9}{'x grid':>8}"
    )
    ratios_s, ratios_g, better = [], [], []
    start = TipState.home(robot)
    for f in objs:
        obj = load_object(f)
        for fs in ("fingers_120", "fingers_70"):
            nlp = grasp_nlp(robot, fs, "enclosure")
            prm = GraspParams(robot, fs, obj, start)
            sol = solve_grasp_nlp(nlp, prm)
            if not sol.feasible:
                continue
            times = []
            for _ in range(args.runs):
                t0 = time.perf_counter()
                sol = solve_grasp_nlp(nlp, prm)
                times.append(time.perf_counter() - t0)
            t_ip = float(np.median(times))
            f_s, t_s = slsqp(nlp, prm, _initial_guess(nlp, prm))
            f_g, t_g, cells = grid_search(nlp, prm)
            ratios_s.append(t_s / t_ip)
            ratios_g.append(t_g / t_ip)
            better.append((sol.objective <= f_s + 1e-6, sol.objective <= f_g + 1e-6))
            print(
                f"   {obj.name + ' / ' + fs:<32}{sol.objective:>9.3f}{t_ip * 1e3:>7.1f}{f_s:>9.3f}{t_s * 1e3:>8.1f}"
                f"{f_g:>9.3f}{t_g * 1e3:>8.1f}{t_s / t_ip:>9.1f}{t_g / t_ip:>8.1f}"
            )
    print(f"   grid: {cells} cells per problem")
    print(
        f"   IPOPT time ratio: SLSQP/IPOPT median {np.median(ratios_s):.1f}x, grid/IPOPT median "
        f"{np.median(ratios_g):.1f}x (goal >= 10x)"
    )
    print(
        f"   IPOPT objective as good or better: vs SLSQP {sum(b[0] for b in better)}/{len(better)}, "
        f"vs grid {sum(b[1] for b in better)}/{len(better)}"
    )


if __name__ == "__main__":
    main()
