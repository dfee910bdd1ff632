"""The many-problem commands: ``bench`` (the problem suite against its expectations) and
``batch`` (plan many problem files), on a local pool or on Ray.

Each function maps parsed arguments to (result dict, exit code), as in
:mod:`vine_plan.cli.commands`; :mod:`vine_plan.cli.render` prints the result.
"""

from __future__ import annotations

import time
from pathlib import Path

from vine_plan.cli.commands import Result, _progress
from vine_plan.errors import InvalidInputError


def _run_files(args, what: str, fn, workers: int) -> tuple[list[dict], float, dict]:
    """Expand ``args.path`` and run every file on the chosen engine, with a progress bar; the rows,
    the wall time and its split into start-up and solving."""
    from vine_plan.batch import expand, run_batch

    files = expand(args.path)
    bar = _progress(args, len(files), "problem", f"{what} ({args.engine})")
    t0 = time.perf_counter()
    timing: dict = {}
    try:
        rows = run_batch(
            files,
            args.engine,
            workers,
            args.robot,
            args.address,
            (lambda k: bar.update(k)) if bar else None,
            fn,
            timing,
        )
    finally:
        if bar is not None:
            bar.close()
    return rows, time.perf_counter() - t0, {k: round(v, 3) for k, v in timing.items()}


def _write_csv(path: str, rows: list[dict], fields: list[str]) -> None:
    """A results table as CSV, written atomically."""
    import csv
    import io

    from vine_plan.io import atomic_write_text

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def bench(args) -> Result:
    """Run the benchmark suite and compare every outcome with its expectation (exit 1 on a difference)."""
    from vine_plan.bench import evaluate_problem, markdown, summarize, update_readme

    rows, wall, _ = _run_files(args, "bench", evaluate_problem, args.workers or 2)
    summ = summarize(rows)
    if args.csv:
        _write_csv(
            args.csv, rows, ["name", "kind", "expected", "got", "metric", "passed", "status", "solve_time_ms", "source"]
        )
    if args.update_readme:
        command = f"vine-plan bench {args.path} --update-readme {args.update_readme}"
        update_readme(Path(args.update_readme), markdown(rows, summ, command))
    out = {"problems": rows, "summary": summ, "wall_s": round(wall, 3), "csv": args.csv}
    if summ["failed"]:
        failed = [Path(r["name"]).name for r in rows if r["status"] == "FAIL"]
        out["error"] = f"bench: outcomes differ from their expectations: {', '.join(failed)}"
        return out, 1
    return out, 0


def batch(args) -> Result:
    """Plan many problem files on a local pool or on Ray."""
    from vine_plan.batch import solve_problem

    workers = args.workers or 1
    rows, wall, timing = _run_files(args, "batch", solve_problem, workers)
    if args.csv:
        _write_csv(args.csv, rows, ["problem", "kind", "status", "feasible", "summary", "reason", "solve_time_ms"])
    counts = {s: sum(r["status"] == s for r in rows) for s in ("solved", "infeasible", "error", "skipped")}
    out = {
        "engine": args.engine,
        "workers": workers,
        "wall_s": round(wall, 3),
        "startup_s": timing.get("startup_s"),
        "solve_s": timing.get("solve_s"),
        "problems_per_s": round(len(rows) / timing["solve_s"], 3) if timing.get("solve_s") else None,
        "counts": counts,
        "results": rows,
        "csv": args.csv,
    }
    if counts["error"]:  # every other problem was still solved; the exit code says not all could be
        bad = [Path(r["problem"]).name for r in rows if r["status"] == "error"]
        out["error"] = f"batch: {len(bad)} problem file(s) could not be read or solved: {', '.join(bad)}"
        return out, InvalidInputError.exit_code
    return out, 0
