"""Fit the grasp model's estimated constants to every grasp outcome the paper states, once.

The paper gives the finger tables' end points (100 deg at 50 kPa for N_p = 16; blocking
force 1.9 N and 1.25 N at 50 kPa), the fingertip stiffness end points (0.01 -> 0.07 N/mm)
and grasp outcomes, but not the fingers' inflated thickness, the straight standoff
between the membrane and the pleats (the bonded module border), nor how far a finger base
may pivot before its anchor strings stop it. This script searches those three constants,
shared by every finger design and object (no per-object constant), within physically
sensible bounds, and scores each candidate by the outcomes of every grasp problem in
``problems/grasp`` (each file's ``expected`` table is the paper's outcome):

1. the number of outcomes met (all, ideally),
2. then how many of its grid neighbours meet them too (a point inside the region where
   every outcome holds, not on its edge, is robust to the solver and to the estimates),
3. then the smallest force margin [N] among the grasps the paper says were retained.

It prints the table of candidates and writes ``vine_plan/data/fit_estimates.toml`` with
the chosen values and every outcome's residual (met or not, and its margin); with
``--write`` it also writes the chosen values into the shipped finger and coupling files.
The tables' end points are not fitted (they stay the paper's numbers).

    python benchmarks/fit_estimates.py [--workers 2] [--write]
"""

from __future__ import annotations

import argparse
import itertools
import re
import shutil
import sys
import tempfile
import warnings
from concurrent.futures import ProcessPoolExecutor
from importlib import resources
from pathlib import Path

THICKNESS_MM = (8.0, 12.0, 16.0, 20.0)
"""Inflated finger diameter: up to about 20 mm (paper S7: the finger's proximal opening is
30 mm, its corolla's internal diameter 40 mm)."""
STANDOFF_MM = (0.0, 5.0, 10.0)
"""Straight standoff of the bonded module border before the pleats."""
PIVOT_DEG = (10.0, 20.0, 30.0)
"""The anchor strings' limit of outward base rotation (Fig. 5A); the credited pivot is also
bounded by the 20 mm of tip travel the stiffness was measured over."""
ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = sorted((ROOT / "problems" / "grasp").glob("*.toml"))


def _set(text: str, key: str, value: float) -> str:
    new, n = re.subn(rf"^{key} = .*$", f"{key} = {value:g}", text, flags=re.M)
    if n != 1:
        raise SystemExit(f"fit: no single '{key} =' line to replace")
    return new


def _robot_dir(thickness: float, standoff: float, pivot: float) -> Path:
    """A robot file beside copies of the finger and coupling files with these constants."""
    data = resources.files("vine_plan") / "data"
    d = Path(tempfile.mkdtemp(prefix="vine_fit_"))
    robot = (resources.files("vine_plan") / "robots" / "prototype.toml").read_text(encoding="utf-8")
    for f in (data / "fingers").iterdir():
        text = _set(_set(f.read_text(encoding="utf-8"), "thickness_mm", thickness), "base_standoff_mm", standoff)
        (d / f.name).write_text(text, encoding="utf-8")
        robot = robot.replace(f'design = "{f.name[:-5]}"', f'design = "{f.name}"')
    coupling = _set((data / "body_coupling.toml").read_text(encoding="utf-8"), "anchor_limit_deg", pivot)
    (d / "coupling.toml").write_text(coupling, encoding="utf-8")
    robot = re.sub(r'coupling_file = \{ value = "builtin"', 'coupling_file = { value = "coupling.toml"', robot)
    (d / "robot.toml").write_text(robot, encoding="utf-8")
    return d


def evaluate(point: tuple[float, float, float]) -> dict:
    """Every grasp outcome at one point of the search."""
    warnings.filterwarnings("ignore")
    from vine_plan.bench import _check
    from vine_plan.problems import solve_file

    d = _robot_dir(*point)
    try:
        rows = []
        for p in PROBLEMS:
            o = solve_file(p, str(d / "robot.toml"))
            ok, bad = _check(o.expected or {}, o.got) if o.status != "error" else (False, [o.reason])
            margin = o.got.get("margin_n") if (o.expected or {}).get("feasible") else None
            rows.append({"problem": p.stem, "met": ok, "margin_n": margin, "detail": "; ".join(bad) or o.summary})
    finally:
        shutil.rmtree(d, ignore_errors=True)
    met = sum(r["met"] for r in rows)
    margins = [r["margin_n"] for r in rows if r["margin_n"] is not None]
    return {"point": point, "met": met, "min_margin_n": min(margins, default=0.0), "rows": rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--write", action="store_true", help="write the chosen values into the shipped data files")
    args = ap.parse_args(argv)
    grid = list(itertools.product(THICKNESS_MM, STANDOFF_MM, PIVOT_DEG))
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(evaluate, grid))
    print(f"{'thickness_mm':>12}{'standoff_mm':>12}{'anchor_deg':>11}{'met':>6}{'min_margin_n':>14}")
    for r in results:
        print(f"{r['point'][0]:>12g}{r['point'][1]:>12g}{r['point'][2]:>11g}{r['met']:>6}{r['min_margin_n']:>14.3f}")
    full = {r["point"] for r in results if r["met"] == len(PROBLEMS)}
    axes = (THICKNESS_MM, STANDOFF_MM, PIVOT_DEG)

    def neighbours(point):
        idx = [axes[k].index(v) for k, v in enumerate(point)]
        out = 0
        for k in range(3):
            for step in (-1, 1):
                j = idx[k] + step
                if 0 <= j < len(axes[k]):
                    other = list(point)
                    other[k] = axes[k][j]
                    out += tuple(other) in full
        return out

    best = max(results, key=lambda r: (r["met"], neighbours(r["point"]), r["min_margin_n"]))
    h, s0, piv = best["point"]
    print(
        f"\nchosen: thickness {h:g} mm, standoff {s0:g} mm, anchor limit {piv:g} deg: "
        f"{best['met']}/{len(PROBLEMS)} met, "
        f"{neighbours(best['point'])} grid neighbours meeting every outcome too"
    )
    for row in best["rows"]:
        print(f"  {'met ' if row['met'] else 'MISS'} {row['problem']:<20} {row['detail']}")
    import tomli_w

    out = {
        "schema": "vine_plan.fit/1",
        "source": "python benchmarks/fit_estimates.py (grid search; every grasp outcome of problems/grasp)",
        "thickness_mm": h,
        "base_standoff_mm": s0,
        "anchor_limit_deg": piv,
        "outcomes_met": best["met"],
        "outcomes": len(PROBLEMS),
        "min_margin_n": round(best["min_margin_n"], 4),
        "neighbours_meeting_all": neighbours(best["point"]),
        "grid": {
            "thickness_mm": list(THICKNESS_MM),
            "base_standoff_mm": list(STANDOFF_MM),
            "anchor_limit_deg": list(PIVOT_DEG),
        },
        "residuals": [
            {k: v for k, v in r.items() if v is not None} | {"margin_n": round(r["margin_n"] or 0.0, 4)}
            for r in best["rows"]
        ],
    }
    from vine_plan.io import atomic_write_text

    data = ROOT / "vine_plan" / "data"
    atomic_write_text(data / "fit_estimates.toml", tomli_w.dumps(out))
    print(f"wrote {data / 'fit_estimates.toml'}")
    if args.write:
        for f in (data / "fingers").glob("*.toml"):
            text = _set(_set(f.read_text(encoding="utf-8"), "thickness_mm", h), "base_standoff_mm", s0)
            atomic_write_text(f, text)
        c = data / "body_coupling.toml"
        atomic_write_text(c, _set(c.read_text(encoding="utf-8"), "anchor_limit_deg", piv))
        print("wrote the chosen values into the finger and coupling files")
    return 0 if best["met"] == len(PROBLEMS) else 1


if __name__ == "__main__":
    sys.exit(main())
