"""Cold and warm speed of a grasp plan (issue 15).

Run: ``python benchmarks/startup.py [--pairs 5] [--objects ball,strawberry] [--json]``.

1. Cold: the wall time of ``vine-plan grasp OBJECT -o plan.json`` in a fresh process, in
   pairs with the baseline ``python -c 'import casadi, numpy, scipy'`` (baseline then plan,
   alternately, so both see the same machine), per Table S2 object: with a filled cache
   (the solvers compiled to C where a compiler exists, else serialized), with a filled cache
   of serialized solvers only, and with an empty cache (the first call, which fills it).
   The ratio is the median plan time over the median baseline time.
2. Warm: in one process, each object planned again after a first plan: the whole-plan
   median, and the median NLP solve over all candidates.

Every cache used lives in a temporary folder; the user's cache is not touched.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TABLE_S2 = (
    "ball",
    "blue_mug",
    "ceramic_mug",
    "cylindrical_object",
    "domino_box",
    "plastic_screw",
    "rectangular_object",
    "screwdriver",
    "strawberry",
)
BASELINE = [sys.executable, "-c", "import casadi, numpy, scipy"]


def _wall(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode not in (0, 3):  # 3: infeasible, still a plan attempt
        raise SystemExit(f"{' '.join(cmd)} failed ({r.returncode}): {r.stderr.strip()}")
    return dt


def _env(cache_dir: Path | None) -> dict:
    env = dict(os.environ)
    if cache_dir is None:
        env["VINE_PLAN_CACHE"] = "off"
    else:
        env["VINE_PLAN_CACHE"] = "on"
        env["VINE_PLAN_CACHE_DIR"] = str(cache_dir)
    return env


def _fill(cache_dir: Path, compile_c: bool) -> dict:
    cmd = [sys.executable, "-m", "vine_plan.cli", "cache", "fill", "--json"] + ([] if compile_c else ["--no-compile"])
    r = subprocess.run(cmd, env=_env(cache_dir), capture_output=True, text=True, check=True)
    return json.loads(r.stdout)


def cold(objects, pairs: int, tmp: Path) -> dict:
    """Paired cold runs per object and cache state."""
    compiled, serialized = tmp / "compiled", tmp / "serialized"
    filled = {"compiled": _fill(compiled, True)["solvers"], "serialized": _fill(serialized, False)["solvers"]}
    out: dict = {"forms": filled, "objects": {}}
    for name in objects:
        obj = str(ROOT / "problems" / "grasp" / f"{name}.toml")
        row = {}
        for state in ("filled (compiled)", "filled (serialized)", "empty"):
            base, plan = [], []
            for k in range(pairs):
                if state == "empty":
                    cache_dir = tmp / f"empty-{name}-{k}"
                else:
                    cache_dir = compiled if state == "filled (compiled)" else serialized
                base.append(_wall(BASELINE, _env(cache_dir)))
                cmd = [sys.executable, "-m", "vine_plan.cli", "grasp", obj, "-o", str(tmp / "plan.json")]
                plan.append(_wall(cmd, _env(cache_dir)))
            row[state] = {
                "plan_s": round(statistics.median(plan), 3),
                "baseline_s": round(statistics.median(base), 3),
                "ratio": round(statistics.median(plan) / statistics.median(base), 2),
            }
        out["objects"][name] = row
        print(
            f"{name:<20}"
            + "".join(f"{row[s]['plan_s']:>8.2f} s {row[s]['ratio']:>6.1f}x" for s in row)
            + f"   (baseline {row['empty']['baseline_s']:.2f} s)",
            file=sys.stderr,
        )
    return out


def warm(objects, runs: int, cache_dir: Path) -> dict:
    """Whole-plan and NLP medians in one process, after a first plan of each object."""
    os.environ["VINE_PLAN_CACHE_DIR"] = str(cache_dir)
    from vine_plan.models.objects import load_object
    from vine_plan.planning.grasp import plan_grasp
    from vine_plan.robot import default_robot

    robot = default_robot()
    per, nlp_ms = {}, []
    for name in objects:
        obj = load_object(ROOT / "problems" / "grasp" / f"{name}.toml")
        plan_grasp(robot, obj)
        times = []
        for _ in range(runs):
            t0 = time.perf_counter()
            res = plan_grasp(robot, obj)
            times.append((time.perf_counter() - t0) * 1e3)
        cand = [c.solution.stats.get("solve_time_ms", 0.0) for c in res.candidates]
        nlp_ms += cand
        per[name] = {
            "plan_ms": round(statistics.median(times), 2),
            "nlp_median_ms": round(statistics.median(cand), 2),
            "candidates": len(cand),
            "chosen": None if res.chosen is None else f"{res.chosen.solution.finger_set}/{res.chosen.solution.mode}",
        }
    plans = [v["plan_ms"] for v in per.values()]
    return {
        "objects": per,
        "plan_median_ms": round(statistics.median(plans), 2),
        "plan_worst_ms": round(max(plans), 2),
        "nlp_median_ms": round(statistics.median(nlp_ms), 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=5, help="paired cold runs per object and cache state")
    ap.add_argument("--runs", type=int, default=5, help="warm plans per object")
    ap.add_argument("--objects", default=",".join(TABLE_S2), help="comma-separated grasp problems")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = ap.parse_args()
    objects = [o for o in args.objects.split(",") if o]
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="vine_plan_startup_") as t:
        tmp = Path(t)
        print(f"load average before: {load:.2f} on {os.cpu_count()} CPUs", file=sys.stderr)
        print(f"{'cold':<20}{'filled, compiled':>18}{'filled, serialized':>18}{'empty cache':>18}", file=sys.stderr)
        c = cold(objects, args.pairs, tmp)
        w = warm(objects, args.runs, tmp / "compiled")
    ratios = {
        s: statistics.median(r[s]["ratio"] for r in c["objects"].values()) for s in next(iter(c["objects"].values()))
    }
    result = {"load_average": load, "cold": c, "warm": w, "median_ratio": ratios}
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print("\ncold, median over objects of plan/baseline: " + ", ".join(f"{s} {v:.1f}x" for s, v in ratios.items()))
    print(f"{'warm':<20}{'plan ms':>10}{'NLP median ms':>15}  chosen")
    for name, v in w["objects"].items():
        print(f"{name:<20}{v['plan_ms']:>10.1f}{v['nlp_median_ms']:>15.1f}  {v['chosen']}")
    print(
        f"warm whole-plan median {w['plan_median_ms']:.1f} ms (worst {w['plan_worst_ms']:.1f} ms); "
        f"NLP median {w['nlp_median_ms']:.1f} ms over every candidate"
    )


if __name__ == "__main__":
    main()
