"""Batch throughput on the same 200 problems: 1 and 2 local workers, and Ray (local cluster).

Run: ``python benchmarks/batch.py [--problems N]``. Prints problems per second and the
ratios against one local worker; checks that every engine gives identical results.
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
            t0 = time.perf_counter()
            out = run_batch(files, engine, workers)
            rows[name] = (time.perf_counter() - t0, out)
    base = rows["local, 1 worker"][0]
    ref = [{k: r[k] for k in RESULT_KEYS if k != "problem"} for r in rows["local, 1 worker"][1]]
    print(f"{args.problems} problems ({len(src)} distinct grasp and delivery files, repeated)")
    print(f"{'engine':<18}{'wall s':>8}{'problems/s':>12}{'vs 1 worker':>13}  identical results")
    for name, (wall, out) in rows.items():
        same = [{k: r[k] for k in RESULT_KEYS if k != "problem"} for r in out] == ref
        print(f"{name:<18}{wall:>8.2f}{len(out) / wall:>12.2f}{base / wall:>13.2f}  {same}")


if __name__ == "__main__":
    main()
