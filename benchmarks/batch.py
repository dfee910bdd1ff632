"""Batch throughput on the same 200 problems: 1 and 2 local workers, and Ray (local cluster).

Run: ``python benchmarks/batch.py [--problems N]``. Per engine: the start-up (pool or
cluster start and every worker's warm-up from the disk cache), then the throughput once
the workers are up, as problems per second and as the ratio against one local worker in
the same run; and whether every engine gave identical results.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from vine_plan.batch import RESULT_KEYS, expand, run_batch

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--problems", type=int, default=200)
    args = ap.parse_args()
    src = expand(str(ROOT / "problems"))
    with tempfile.TemporaryDirectory() as tmp:
        files = []
        for i in range(args.problems):
            f = src[i % len(src)]
            dst = Path(tmp) / f"{i:04d}_{f.name}"
            shutil.copy(f, dst)
            files.append(dst)
        rows = {}
        for name, engine, workers in (
            ("local, 1 worker", "local", 1),
            ("local, 2 workers", "local", 2),
            ("ray, 2 CPUs", "ray", 2),
        ):
            timing: dict = {}
            t0 = time.perf_counter()
            out = run_batch(files, engine, workers, timing=timing)
            rows[name] = (time.perf_counter() - t0, timing, out)
    base = rows["local, 1 worker"][1]["solve_s"]
    ref = [{k: r[k] for k in RESULT_KEYS if k != "problem"} for r in rows["local, 1 worker"][2]]
    print(f"{args.problems} problems ({len(src)} distinct problem files, repeated)")
    print(f"{'engine':<18}{'start-up s':>11}{'solve s':>9}{'problems/s':>12}{'vs 1 worker':>13}  identical results")
    for name, (_wall, timing, out) in rows.items():
        same = [{k: r[k] for k in RESULT_KEYS if k != "problem"} for r in out] == ref
        print(
            f"{name:<18}{timing['startup_s']:>11.2f}{timing['solve_s']:>9.2f}{len(out) / timing['solve_s']:>12.2f}"
            f"{base / timing['solve_s']:>13.2f}  {same}"
        )


if __name__ == "__main__":
    main()
