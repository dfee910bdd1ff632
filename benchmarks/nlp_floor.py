"""How fast can the grasp NLP be solved at all? The floor under issue 15's warm targets.

Run: ``python benchmarks/nlp_floor.py [--objects ball,strawberry] [--shift-mm 5] [--json]``.

Per feasible candidate of each Table S2 object (every candidate solved, compiled solvers in a
temporary cache), the IPOPT iterations and wall time of four starts, all in one process:

1. ``planner``: what the planner does today (its seeds, up to three starts);
2. ``from optimum``: started at the planner's own answer (primal only: the best seed any
   map of primal points could give);
3. ``primal-dual``: started at the answer with its multipliers and IPOPT's warm-start
   options (what replaying a stored answer costs: it measures the store, not the planner);
4. ``neighbour``: the object moved by ``--shift-mm`` along x and z, started from the
   unmoved object's primal-dual answer (what a map of solved grasps could give a new object).

Then the infeasible candidates' share of the planner's NLP time, and the stages of a plan
after its NLPs (force check and sequence of the chosen candidate), which count against the
whole-plan target too.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from startup import TABLE_S2  # the same objects as the start-up benchmark (this folder)

ROOT = Path(__file__).resolve().parent.parent
WARM = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-6,
    "ipopt.warm_start_mult_bound_push": 1e-6,
    "ipopt.warm_start_bound_frac": 1e-6,
    "ipopt.warm_start_slack_bound_frac": 1e-6,
    "ipopt.warm_start_slack_bound_push": 1e-6,
    "ipopt.mu_init": 1e-5,
}


def _run(solver, **kw) -> tuple[dict, int, float, bool]:
    t0 = time.perf_counter()
    sol = solver(**kw)
    dt = (time.perf_counter() - t0) * 1e3
    st = solver.stats()
    return sol, int(st["iter_count"]), dt, bool(st["success"])


def measure(objects, shift_m: float) -> dict:
    from vine_plan.models.kinematics import TipState
    from vine_plan.models.objects import load_object
    from vine_plan.planning import nlp_compile
    from vine_plan.planning.grasp import plan_grasp
    from vine_plan.planning.grasp_nlp import IPOPT_OPTIONS, grasp_nlp, nlp_cache_key, warm_up
    from vine_plan.planning.grasp_params import GraspParams
    from vine_plan.planning.grasp_seed import bounds
    from vine_plan.robot import default_robot

    robot = default_robot()
    forms = warm_up(robot, compile_c=True)
    warm_opts = dict(IPOPT_OPTIONS) | WARM
    warm_solvers: dict = {}
    rows, infeasible_ms, all_ms, after = [], 0.0, 0.0, []
    for name in objects:
        obj = load_object(ROOT / "problems" / "grasp" / f"{name}.toml")
        plan_grasp(robot, obj)  # first plan: everything loaded
        t = plan_grasp(robot, obj).timings_ms  # what a plan spends after its NLPs
        after.append(t.get("forces", 0.0) + t.get("sequence", 0.0))
        res = plan_grasp(robot, obj, all_candidates=True)
        moved = dataclasses.replace(obj, position_m=tuple(np.add(obj.position_m, (shift_m, 0.0, shift_m))))
        for c in res.candidates:
            s = c.solution
            all_ms += s.stats.get("solve_time_ms", 0.0)
            if not s.feasible:
                infeasible_ms += s.stats.get("solve_time_ms", 0.0)
                continue
            key = (s.finger_set, s.mode)
            nlp = grasp_nlp(robot, *key)
            if key not in warm_solvers:
                warm_solvers[key] = nlp_compile.load(
                    nlp_cache_key(*key), robot.hash, f"warm_{key[0]}_{key[1]}", warm_opts
                )
            prm = GraspParams(robot, s.finger_set, c.obj, TipState.home(robot), s.roll_rad)
            lbx, ubx = bounds(nlp, prm)
            common = nlp.solver_args(s.stats["x"], prm.vector, lbx, ubx)
            sol, it_o, ms_o, ok_o = _run(nlp.solver, **common)
            ws = warm_solvers[key]
            common["x0"] = sol["x"]
            _, it_pd, ms_pd, ok_pd = _run(ws, lam_x0=sol["lam_x"], lam_g0=sol["lam_g"], **common)
            prm2 = GraspParams(robot, s.finger_set, moved.rolled(s.roll_rad), TipState.home(robot), s.roll_rad)
            lb2, ub2 = bounds(nlp, prm2)
            n = nlp.lbx.size
            moved_args = nlp.solver_args(np.asarray(sol["x"]).ravel()[:n], prm2.vector, lb2, ub2)
            _, it_n, ms_n, ok_n = _run(ws, lam_x0=sol["lam_x"], lam_g0=sol["lam_g"], **moved_args)
            rows.append(
                {
                    "object": name,
                    "candidate": f"{s.finger_set}/{s.mode}@{round(np.degrees(s.roll_rad))}",
                    "planner": (s.stats["iterations"], round(s.stats["solve_time_ms"], 2), True),
                    "from optimum": (it_o, round(ms_o, 2), ok_o),
                    "primal-dual": (it_pd, round(ms_pd, 2), ok_pd),
                    "neighbour": (it_n, round(ms_n, 2), ok_n),
                }
            )
    summary = {
        k: {
            "median_iterations": statistics.median(r[k][0] for r in rows),
            "median_ms": round(statistics.median(r[k][1] for r in rows), 2),
            "converged": f"{sum(r[k][2] for r in rows)}/{len(rows)}",
        }
        for k in ("planner", "from optimum", "primal-dual", "neighbour")
    }
    return {
        "forms": forms,
        "rows": rows,
        "summary": summary,
        "infeasible_share_of_nlp_time": round(infeasible_ms / max(all_ms, 1e-9), 3),
        "forces_plus_sequence_median_ms": round(statistics.median(after), 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", default=",".join(TABLE_S2))
    ap.add_argument("--shift-mm", type=float, default=5.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    os.environ.setdefault("VINE_PLAN_JOBS", "1")  # one candidate at a time: times are per solve
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="vine_plan_floor_") as tmp:
        os.environ["VINE_PLAN_CACHE_DIR"] = tmp
        out = measure([o for o in args.objects.split(",") if o], args.shift_mm * 1e-3)
    out["load_average"] = load
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"load average before: {load:.2f} on {os.cpu_count()} CPUs; solvers: {out['forms']}", file=sys.stderr)
    print(f"{'start':<14}{'median iterations':>18}{'median ms':>11}{'converged':>11}")
    for k, v in out["summary"].items():
        print(f"{k:<14}{v['median_iterations']:>18}{v['median_ms']:>11.2f}{v['converged']:>11}")
    print(
        f"infeasible candidates' share of the planner's NLP time: {out['infeasible_share_of_nlp_time']:.0%}; "
        f"force check + sequence per plan, median {out['forces_plus_sequence_median_ms']:.1f} ms"
    )


if __name__ == "__main__":
    main()
