"""Grasp planning speed and quality, on the contact model of the grasp NLP.

1. The full pipeline per problem object (every candidate: NLP, re-check, force SOCP,
   sequence, timing): median and worst of several runs, and the NLP solve times.
2. The IPOPT NLP against two baselines on the *same* model, for the enclosure candidates
   IPOPT solves: scipy SLSQP with finite-difference gradients on the built problem's own
   objective and constraints (same seed), and an exhaustive grid over the configuration
   (toroid angle x bending x finger pressure x body pressure, contact where the finger is
   nearest) whose cells are checked by the same re-check and contact-force SOCP and scored
   by the NLP's objective (branch and bound over the cells). SLSQP runs on the NLP's own
   objective and constraints.

Run: ``python benchmarks/grasp.py [--runs N] [--objects a,b]``.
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
from vine_plan.planning.grasp_nlp import grasp_nlp
from vine_plan.planning.grasp_params import PARAMS as Params
from vine_plan.planning.grasp_params import GraspParams
from vine_plan.planning.grasp_seed import bounds
from vine_plan.planning.grasp_seed import initial_guesses as _initial_guesses
from vine_plan.planning.grasp_solve import solve_grasp_nlp
from vine_plan.robot import default_robot

ROOT = Path(__file__).resolve().parent.parent


def slsqp(nlp, prm, x0):
    """Scipy SLSQP on the same objective and constraints, finite-difference gradients."""
    from scipy.optimize import minimize

    pv = prm.vector
    lbg, ubg = nlp.lbg, nlp.ubg

    def f(xv):
        return nlp.objective(xv, pv)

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
    lo, hi = bounds(nlp, prm)
    t0 = time.perf_counter()
    res = minimize(
        f,
        np.clip(x0, lo, hi),
        method="SLSQP",
        bounds=list(zip(lo, hi, strict=True)),
        constraints=cons,
        options={"maxiter": 300, "ftol": 1e-9},
    )
    dt = time.perf_counter() - t0
    viol = np.maximum(lbg - g(res.x), 0) + np.maximum(g(res.x) - ubg, 0)
    ok = viol.max() < 1e-5
    return (float(res.fun) if ok else math.inf), dt


def pressure_objective(nlp, pf_pa: float, pb_pa: float) -> float:
    """The NLP objective's pressure terms (finger pressure preferred low, body pressure rewarded)."""
    tool = nlp.robot.tool(nlp.finger_set)
    return (
        0.5 * (pf_pa / nlp.robot.pressure[tool.pressure_channel].max_pa) ** 2
        - 1.0 * pb_pa / nlp.robot.pressure["body"].max_pa
    )


def grid_search(nlp, prm, obj):
    """Exhaustive grid over the enclosure configuration (the tip and seat are fixed by the
    object), each cell judged by the planner's own re-check and force SOCP, scored by the NLP's
    objective -10 t + pressure and motion terms (t: the geometric robustness margins, kept only if the
    SOCP holds (1 + t) times the weight, else 0). Branch and bound: cells in order of their
    best possible score, stopping once no later cell can beat the best found."""
    from vine_plan.models.contact import credited_pivot, finger_axis
    from vine_plan.models.grasp import enclosure_margin
    from vine_plan.models.shapes import sdf
    from vine_plan.models.torus import zeta_for_toroid
    from vine_plan.planning.forces import check_contact_forces, disturbance_wrenches
    from vine_plan.planning.grasp_checks import contact_set, recheck_grasp
    from vine_plan.planning.grasp_params import finger_geom
    from vine_plan.planning.grasp_solve import GraspSolution, Status

    robot = nlp.robot
    tool = robot.tool(nlp.finger_set)
    design, fg = finger_geom(robot, nlp.finger_set)
    rt, h2 = robot.torus_radius_m, fg.thickness_m / 2
    c = np.asarray(prm.center_m, float)
    n = c / np.linalg.norm(c)
    yc = prm.seat_m
    tip = c - (yc - rt) * n
    w = prm.widest
    named = Params.unpack(prm.vector)
    start_tip, start_zeta = np.asarray(named["start_tip"], float), float(np.ravel(named["start_zeta"])[0])
    t0 = time.perf_counter()
    cells = []
    credit = credited_pivot(robot, design)
    for th in np.radians(np.arange(60, 181, 3.0)):
        for bend in np.linspace(0.0, nlp.upper("bend"), 16):
            for phi in (0.0, 0.5 * credit, credit):  # both fingers at one pivot
                axis = finger_axis(fg, th, bend, pivot_rad=phi)
                gap = sdf(prm.shape, axis[1:, 0], axis[1:, 1], 0.0 * axis[1:, 1], yc) - h2
                k = int(np.argmin(gap))
                if abs(gap[k]) > 5e-4:  # the finger must touch the object
                    continue
                scale = 0.2 * w.half_width_m + 0.01
                t_geo = min(
                    1.0,
                    enclosure_margin(th, bend, fg.offset_rad - phi) / math.radians(20),
                    (axis[-1, 1] + h2 - yc - w.top_m) / scale,
                    (w.half_width_m - (axis[-1, 0] - h2)) / scale,
                )
                if t_geo < 0:
                    continue
                for pf in np.arange(nlp.lower("p_finger_kpa"), nlp.upper("p_finger_kpa") + 1e-9, 2.5) * 1e3:
                    if design.bending(pf) < bend:
                        continue
                    zeta = zeta_for_toroid(rt, th) - tool.material_m
                    motion = 0.5 * (float(np.sum((tip - start_tip) ** 2)) + (zeta - start_zeta) ** 2) / 0.1**2
                    for pb in np.arange(max(nlp.lower("p_body_kpa"), 2.5), nlp.upper("p_body_kpa") + 1e-9, 2.5) * 1e3:
                        p = pressure_objective(nlp, pf, pb) + motion  # the NLP's terms but its force regularization
                        cells.append((p - 10 * t_geo, p, t_geo, th, bend, k / (len(gap) - 1), pf, pb, phi))
    cells.sort()
    best = math.inf
    for bound, p, t_geo, th, bend, frac, pf, pb, phi in cells:
        if bound >= best:
            break
        sol = GraspSolution(
            nlp.finger_set,
            "enclosure",
            Status.OPTIMAL,
            tip_m=tip,
            zeta_m=zeta_for_toroid(rt, th) - tool.material_m,
            toroid_rad=th,
            finger_pressure_pa=pf,
            body_pressure_pa=pb,
            seating_m=yc,
            bending_rad=bend,
            fraction=frac,
            pivot_rad=(phi, phi),
            roll_rad=prm.roll_rad,
        )
        if recheck_grasp(robot, obj, sol):
            continue
        p2, contacts = contact_set(robot, obj, sol)
        com = np.array([0.0, yc, 0.0]) + p2.com_m
        wrenches, _ = disturbance_wrenches(p2.shape, yc, com)
        for t in (t_geo, 0.0):
            held = check_contact_forces(
                contacts, com, (1 + t) * p2.weight_n, obj.friction, robot.contact_patch_m, wrenches
            )
            if held.holds_weight:
                best = min(best, p - 10 * t)
                break
    return best, time.perf_counter() - t0, len(cells)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--objects", default="", help="comma-separated problem names (default: all)")
    ap.add_argument("--baselines-only", action="store_true", help="skip section 1")
    args = ap.parse_args()
    robot = default_robot()
    objs = sorted((ROOT / "problems" / "grasp").glob("*.toml"))
    if args.objects:
        objs = [f for f in objs if f.stem in args.objects.split(",")]
    if not args.baselines_only:
        pipeline(robot, objs, args.runs)
    baselines(robot, objs, args.runs)


def pipeline(robot, objs, runs) -> None:
    print("1. full pipeline per object (every candidate: NLP, re-check, forces, sequence, timing)")
    print(f"   {'object':<20}{'feasible':>9}{'NLP median ms':>15}{'plan median ms':>16}{'plan worst ms':>15}")
    nlp_all, plan_all = [], []
    for f in objs:
        obj = load_object(f)
        plan_grasp(robot, obj)  # build and cache the NLPs and maps
        plans, per_nlp = [], []
        for _ in range(runs):
            t0 = time.perf_counter()
            res = plan_grasp(robot, obj)
            plans.append((time.perf_counter() - t0) * 1e3)
            per_nlp += [c.solution.stats["solve_time_ms"] for c in res.candidates if c.solution.stats.get("iterations")]
        nlp_all += per_nlp
        plan_all += plans
        print(
            f"   {obj.name:<20}{res.feasible!s:>9}{np.median(per_nlp) if per_nlp else 0:>15.2f}"
            f"{np.median(plans):>16.2f}{np.max(plans):>15.2f}"
        )
    print(
        f"   all objects: NLP solve median {np.median(nlp_all):.2f} ms, "
        f"plan median {np.median(plan_all):.2f} ms, worst {np.max(plan_all):.2f} ms"
    )


def baselines(robot, objs, runs) -> None:
    print("\n2. NLP against baselines on the same model (enclosure candidates that IPOPT solves)")
    print(
        f"   {'object / finger set':<32}{'IPOPT f':>9}{'ms':>7}{'SLSQP f':>9}{'ms':>8}{'grid f':>9}"
        f"{'ms':>9}{'cells':>8}{'x SLSQP':>9}{'x grid':>8}"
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
            for _ in range(runs):
                t0 = time.perf_counter()
                sol = solve_grasp_nlp(nlp, prm)
                times.append(time.perf_counter() - t0)
            t_ip = float(np.median(times))
            f_s, t_s = slsqp(nlp, prm, _initial_guesses(nlp, prm)[0])
            f_g, t_g, cells = grid_search(nlp, prm, obj)
            ratios_s.append(t_s / t_ip)
            ratios_g.append(t_g / t_ip)
            better.append((sol.objective <= f_s + 1e-6, sol.objective <= f_g + 1e-6))
            print(
                f"   {obj.name + ' / ' + fs:<32}{sol.objective:>9.3f}{t_ip * 1e3:>7.1f}{f_s:>9.3f}{t_s * 1e3:>8.1f}"
                f"{f_g:>9.3f}{t_g * 1e3:>9.0f}{cells:>8}{t_s / t_ip:>9.1f}{t_g / t_ip:>8.1f}"
            )
    print(
        f"   IPOPT time ratio: SLSQP/IPOPT median {np.median(ratios_s):.1f}x, grid/IPOPT median "
        f"{np.median(ratios_g):.1f}x"
    )
    print(
        f"   IPOPT objective as good or better: vs SLSQP {sum(b[0] for b in better)}/{len(better)}, "
        f"vs grid {sum(b[1] for b in better)}/{len(better)} (the grid's t counts the weight's (1 + t) alone)"
    )


if __name__ == "__main__":
    main()
