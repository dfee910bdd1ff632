"""Issue 23's acceptance over the paper's objects and a seeded random family.

Per object (problems/grasp and ``--family N`` members of ``vine_plan.problems.family`` with
``--seed``), the planner with every candidate decided (``--all-candidates``), with its default
policy, and with ``--no-prechecks`` where a precheck refused something. Checks, over all of them:

1. no infeasible verdict comes from an iteration limit (each converged one ends in a converged
   least-violation run or IPOPT's own infeasibility detection);
2. every infeasible candidate has a basis;
3. no candidate a precheck refused is feasible without the prechecks;
4. the chosen grasp's margin is within 10 % of the best feasible candidate's, and the default
   policy (which leaves grasps that cannot be chosen unchecked) chooses the same grasp;
5. no certified margin exceeds the candidate's bound before any solve (the fingertip torsion
   bound, ``vine_plan.planning.grasp_bounds.margin_bound``), which the default policy skips by.

    python benchmarks/verdicts.py [--family 40] [--seed 23] [--workers 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from vine_plan.errors import VinePlanError
from vine_plan.models.objects import load_object
from vine_plan.planning.grasp import MARGIN_TIE, plan_grasp
from vine_plan.planning.grasp_solve import CONVERGED, CONVERGED_INFEASIBLE
from vine_plan.problems.family import random_objects
from vine_plan.robot import default_robot

ROOT = Path(__file__).resolve().parent.parent


def _key(c):
    s = c.solution
    return (s.finger_set, s.mode, round(s.roll_rad, 6))


def judge(obj) -> dict:
    """The four checks on one object (a dict of plain values)."""
    robot = default_robot()
    t0 = time.perf_counter()
    try:
        res = plan_grasp(robot, obj, all_candidates=True)
    except VinePlanError as e:
        return {"object": obj.name, "skipped": str(e)}
    ms = (time.perf_counter() - t0) * 1e3
    problems = []
    default = plan_grasp(robot, obj)  # what the planner chooses without deciding every candidate
    if (default.chosen is None) != (res.chosen is None) or (
        res.chosen is not None and _key(default.chosen) != _key(res.chosen)
    ):
        problems.append("the default policy chose otherwise than deciding every candidate")
    for c in res.candidates:
        s = c.solution
        if c.verdict != "infeasible":
            continue
        if not s.basis:
            problems.append(f"{_key(c)} infeasible without a basis")
        elif s.basis == "converged":
            ends = [ph for ph in s.stats.get("phases", ()) if ph[1] in CONVERGED or ph[1] in CONVERGED_INFEASIBLE]
            if not ends:
                problems.append(f"{_key(c)} converged verdict with no converged run: {s.stats.get('phases')}")
    refused = [_key(c) for c in res.candidates if c.solution.basis == "precheck"]
    if refused:
        without = {_key(c): c for c in plan_grasp(robot, obj, prechecks=False).candidates}
        for k in refused:
            if without[k].feasible:
                problems.append(f"{k} refused by a precheck but feasible without it")
    bounded = [c for c in res.candidates if c.force is not None and c.force.holds_weight and c.bound_n < 1e300]
    for c in bounded:
        if c.force.margin_n > c.bound_n + 1e-9:
            problems.append(f"{_key(c)} certified margin {c.force.margin_n:.4f} N above its bound {c.bound_n:.4f} N")
    ok = [c for c in res.candidates if c.feasible]
    best = max((c.force.margin_n for c in ok), default=None)
    chosen = None if res.chosen is None else res.chosen.force.margin_n
    if best is not None and (chosen is None or chosen < (1 - MARGIN_TIE) * best - 1e-9):
        problems.append(f"chosen margin {chosen} below 90 % of the best {best:.4f}")
    paths: dict[str, int] = {}
    for c in res.candidates:
        ph = c.solution.stats.get("phases")
        if ph:
            path = " > ".join(f"{k} {'ok' if r in CONVERGED else r}" for k, r, _ in ph)
            paths[path] = paths.get(path, 0) + 1
    return {
        "object": obj.name,
        "paths": paths,
        "counts": res.verdict_counts(),
        "bases": {
            b: sum(1 for c in res.candidates if c.verdict == "infeasible" and c.solution.basis == b)
            for b in ("precheck", "converged")
        },
        "bound_checked": len(bounded),
        "left_unsolved": sum(1 for c in default.candidates if c.verdict == "unchecked" and c.force is None),
        "default_nlp_ms": round(default.timings_ms.get("nlp", 0.0), 1),
        "all_nlp_ms": round(res.timings_ms.get("nlp", 0.0), 1),
        "chosen_margin_n": chosen,
        "best_margin_n": best,
        "plan_ms": round(ms, 1),
        "problems": problems,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", type=int, default=40, help="random family members (default 40)")
    ap.add_argument("--seed", type=int, default=23)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    objs = [load_object(p) for p in sorted((ROOT / "problems" / "grasp").glob("*.toml"))]
    objs += list(random_objects(a.seed, a.family))
    rows = []
    with ProcessPoolExecutor(a.workers) as pool:
        for i, row in enumerate(pool.map(judge, objs), 1):
            rows.append(row)
            if not a.json:
                tag = row.get("skipped") or f"{row['counts']} {row['plan_ms']:.0f} ms"
                notes = "".join(f"\n    ! {p}" for p in row.get("problems", ()))
                print(f"[{i}/{len(objs)}] {row['object']:<24} {tag}{notes}", flush=True)
    judged = [r for r in rows if "skipped" not in r]
    total = {k: sum(r["counts"][k] for r in judged) for k in ("feasible", "infeasible", "undecided", "unchecked")}
    bases = {k: sum(r["bases"][k] for r in judged) for k in ("precheck", "converged")}
    problems = [f"{r['object']}: {p}" for r in judged for p in r["problems"]]
    bound = {k: sum(r[k] for r in judged) for k in ("bound_checked", "left_unsolved")}
    nlp_s = {k: round(sum(r[k] for r in judged) / 1e3, 1) for k in ("default_nlp_ms", "all_nlp_ms")}
    paths: dict[str, int] = {}
    for r in judged:
        for k, n in r["paths"].items():
            paths[k] = paths.get(k, 0) + n
    summary = {
        "objects": len(judged),
        "skipped": len(rows) - len(judged),
        "candidates": total,
        "infeasible_by_basis": bases,
        "bounds": bound,
        "nlp_s": nlp_s,
        "nlp_paths": dict(sorted(paths.items(), key=lambda kv: -kv[1])),
        "problems": problems,
        "passed": not problems,
    }
    if a.json:
        print(json.dumps({"summary": summary, "objects": rows}, indent=1))
    else:
        for k, n in summary["nlp_paths"].items():
            print(f"  {n:4d}  {k}")
        verdict = "all five checks hold" if not problems else f"{len(problems)} problems"
        print(
            f"{len(judged)} objects ({summary['skipped']} skipped: inside the robot), "
            f"{sum(total.values())} candidates: {total}; infeasible by basis {bases}; {verdict}"
        )
        print(
            f"bound: {bound['bound_checked']} certified fingertip margins within their bound; the default policy "
            f"left {bound['left_unsolved']} candidates unsolved by it; NLP time {nlp_s['default_nlp_ms']} s "
            f"(default) against {nlp_s['all_nlp_ms']} s (every candidate)"
        )
    return 0 if not problems else 1


if __name__ == "__main__":
    sys.exit(main())
