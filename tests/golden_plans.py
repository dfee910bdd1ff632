"""The plan of every plan-making problem in problems/, as the file it writes (issue 24).

``python -m tests.golden_plans`` records them into ``tests/data/golden_plans/`` (gzip JSON): run
it only when a change of the plans is intended, and say so in the commit. The test beside it
plans every problem again and compares the file byte for byte.

The recorded files are of schema ``vine_plan.plan/1`` (before the typed steps and scene of
schema 2). :func:`as_schema_1` writes a schema 2 file's text as schema 1 would have, so the
comparison stays byte for byte across the format bump.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = ROOT / "problems"
GOLDEN = Path(__file__).resolve().parent / "data" / "golden_plans"
FAMILIES = ("grasp", "tasks", "delivery")
REFUSED = '{"refused":true}'
TIMINGS = ("solve_time_ms", "timings_ms")
"""Keys of a plan's summary that are measured wall time, not the plan: left out of the comparison."""


def problem_files() -> list[Path]:
    """Every problem file that makes a plan (a robot file beside the tasks is not one)."""
    import tomllib

    files = [p for fam in FAMILIES for p in sorted((PROBLEMS / fam).glob("*.toml"))]
    return [p for p in files if not tomllib.loads(p.read_text()).get("schema", "").startswith("vine_plan.robot")]


def golden_path(problem: Path) -> Path:
    return GOLDEN / f"{problem.parent.name}__{problem.stem}.json.gz"


def plan_text(problem: Path) -> str | None:
    """The plan file's text (what ``Plan.save`` writes), or None when the problem is refused."""
    from vine_plan.errors import InfeasibleError
    from vine_plan.robot import default_robot

    robot = default_robot()
    try:
        if problem.parent.name == "grasp":
            from vine_plan.models.objects import load_object
            from vine_plan.planning.grasp import plan_grasp

            plan = plan_grasp(robot, load_object(problem)).plan
        elif problem.parent.name == "delivery":
            from vine_plan.planning.delivery import load_delivery, schedule

            plan = schedule(robot, load_delivery(problem, robot)).plan
        else:
            from vine_plan.planning.task_file import load_and_plan_task

            plan = load_and_plan_task(problem)[1].plan
    except InfeasibleError:
        return None
    if plan is None:
        return None
    return json.dumps(plan.to_dict(), allow_nan=False, separators=(",", ":"))


def as_schema_1(text: str) -> str:
    """A schema 2 plan file's text as schema 1 wrote it: no scene, a task segment's kind
    ``step N (kind)``, a delivery's ``deliver <payload>`` (the note's first word)."""
    d = json.loads(text)
    d["schema"] = "vine_plan.plan/1"
    d.pop("scene", None)
    for s in d["segments"]:
        step = s.pop("step", None)
        if step is not None:
            s["kind"] = f"step {step['index']} ({step['kind']})"
        elif s["kind"] == "deliver":
            s["kind"] = "deliver " + s["note"].split(" ", 1)[0]
    return json.dumps(d, allow_nan=False, separators=(",", ":"))


def canonical(text: str) -> str:
    """The plan file's text with the summary's wall times removed (the same serializer)."""

    def scrub(x):
        if isinstance(x, dict):
            return {k: scrub(v) for k, v in x.items() if k not in TIMINGS}
        if isinstance(x, list):
            return [scrub(v) for v in x]
        return x

    d = json.loads(text)
    d["summary"] = scrub(d.get("summary", {}))
    return json.dumps(d, allow_nan=False, separators=(",", ":"))


def load_golden(problem: Path) -> str | None:
    """The recorded text, or None when the problem was refused."""
    body = gzip.decompress(golden_path(problem).read_bytes()).decode()
    return None if body == REFUSED else body


def first_difference(a, b, path: str = "", tol: float = 1e-9) -> str | None:
    """Where two JSON values first differ (numbers within ``tol``), for the message; None if nowhere."""
    if isinstance(a, dict) and isinstance(b, dict):
        if list(a) != list(b):
            return f"{path}: keys {list(a)} != {list(b)}"
        return next((d for k in a if (d := first_difference(a[k], b[k], f"{path}.{k}", tol))), None)
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{path}: {len(a)} items != {len(b)}"
        pairs = enumerate(zip(a, b, strict=True))
        return next((d for i, (x, y) in pairs if (d := first_difference(x, y, f"{path}[{i}]", tol))), None)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return None if abs(a - b) <= tol * max(1.0, abs(b)) else f"{path}: {a!r} != {b!r}"
    return None if a == b else f"{path}: {a!r} != {b!r}"


def record() -> None:
    GOLDEN.mkdir(parents=True, exist_ok=True)
    for p in problem_files():
        text = plan_text(p)
        body = REFUSED if text is None else canonical(as_schema_1(text))
        golden_path(p).write_bytes(gzip.compress(body.encode(), mtime=0))
        print(p.relative_to(ROOT), "refused" if text is None else f"{len(body)} bytes")


if __name__ == "__main__":
    record()
