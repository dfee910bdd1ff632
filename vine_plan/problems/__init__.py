"""Problem kinds: one registry shared by ``batch`` (solve) and ``bench`` (solve and compare).

A problem file is told apart by its ``schema`` (or, for files without one, by its content).
Each kind reads its file strictly and solves it into an :class:`Outcome`: what was measured
(``got``, the keys its ``expected`` table may name), a one-line metric for people, and for
plan-making kinds whether it is feasible and why not. Solving never raises for a bad or
infeasible problem: the outcome carries the error, so one file cannot stop a run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from vine_plan.errors import InfeasibleError, InvalidInputError, VinePlanError
from vine_plan.robot.spec import RobotSpec
from vine_plan.schema import load_toml


@dataclass
class Outcome:
    """What solving one problem gave."""

    kind: str
    """Problem kind (``grasp``, ``delivery``, ``task``, ``kinematics``, ``design``, ``robot``)."""
    status: str
    """``solved`` (feasible), ``infeasible``, ``error`` (bad input or a failed run) or ``skipped``."""
    got: dict = field(default_factory=dict)
    """Measured keys, compared with the file's ``expected`` table."""
    expected: dict | None = None
    """The file's expectations (validated against the kind's allowed keys)."""
    summary: str = ""
    """One line for people."""
    reason: str = ""
    """Why it is infeasible, erroneous or skipped."""
    source: str = ""
    """The file's ``source`` (paper section)."""
    solve_time_ms: float = 0.0
    known_disagreement: dict | None = None
    """Expected keys the model is known not to meet and why (``keys``, ``reason``)."""

    @property
    def feasible(self) -> bool:
        """True when the problem was solved."""
        return self.status == "solved"


@dataclass(frozen=True)
class ProblemKind:
    """One kind of problem file."""

    name: str
    schema: str
    """Schema prefix of its files."""
    solve: Callable[[dict, Path, RobotSpec | None, str | None], Outcome]
    """``solve(data, path, robot, robot_file)`` -> Outcome (the robot is None for kinds that
    read their own)."""
    plans: bool
    """True when solving makes a plan (``batch`` runs it); False for suite evaluations."""


def _robot_for(robot_file: str | None) -> RobotSpec:
    from vine_plan.robot import default_robot, load_robot

    return load_robot(robot_file) if robot_file else default_robot()


def _grasp(data: dict, path: Path, robot_file: str | None) -> Outcome:
    from vine_plan.models.objects import parse_object
    from vine_plan.planning.grasp import plan_grasp

    robot = _robot_for(robot_file)
    obj = parse_object(data, str(path))
    _check_expected_sets(obj.expected, robot, str(path))
    res = plan_grasp(robot, obj, all_candidates=True)  # the suite decides every candidate
    got = grasp_measured(res)
    out = Outcome(
        "grasp",
        "solved" if res.feasible else "infeasible",
        got,
        obj.expected,
        source=obj.source,
        known_disagreement=obj.known_disagreement,
    )
    if res.feasible:
        c = res.chosen.solution
        out.summary = (
            f"{c.mode} {c.finger_set} {c.finger_pressure_pa / 1e3:.1f} kPa "
            f"margin {res.force.margin_n:.2f} N, {res.plan.duration_s:.2f} s"
        )
    else:
        out.reason = res.why
        out.summary = "no grasp"
    return out


def grasp_measured(res) -> dict:
    """What a grasp problem's ``expected`` table is compared with: feasibility, the choice and
    margin, and per candidate ``<finger set>/<mode>`` the planner's own decision (any roll),
    its reasons and its margin."""
    got: dict = {"feasible": res.feasible}
    for c in res.candidates:
        s = c.solution
        key = f"{s.finger_set}/{s.mode}"
        got[key] = got.get(key, False) or c.feasible
        got[f"{key}_reason"] = (got.get(f"{key}_reason", "") + " " + c.reason).strip()
        if c.force is not None:
            got[f"{key}_margin_n"] = max(got.get(f"{key}_margin_n", 0.0), round(c.force.margin_n, 4))
        if not c.feasible:
            got[f"{s.mode}_reason"] = (got.get(f"{s.mode}_reason", "") + " " + c.reason).strip()
    if res.feasible:
        c = res.chosen.solution
        got.update(mode=c.mode, finger_set=c.finger_set, margin_n=round(res.force.margin_n, 4))
    return got


def _check_expected_sets(expected: dict | None, robot: RobotSpec, where: str) -> None:
    """Per-candidate expectations must name a finger set of the robot."""
    sets = [t.name for t in robot.tools_of("finger_set")]
    for k in expected or {}:
        if "/" in k and k.split("/", 1)[0] not in sets:
            raise InvalidInputError(
                f"{where}: expected.{k}: unknown finger set {k.split('/', 1)[0]!r}; robot {robot.name!r} has "
                f"{', '.join(sets) or 'none'}"
            )


def _delivery(data: dict, path: Path, robot_file: str | None) -> Outcome:
    from vine_plan.planning.delivery import DELIVERY_EXPECTED, parse_delivery, schedule
    from vine_plan.schema import Table

    robot = _robot_for(robot_file)
    expected = Table(data, str(path)).expected("expected", DELIVERY_EXPECTED)
    try:
        prob = parse_delivery(data, robot, str(path))
        s = schedule(robot, prob)
    except InfeasibleError as e:
        return Outcome("delivery", "infeasible", {"feasible": False, "reason": str(e)}, expected, "infeasible", str(e))
    return Outcome(
        "delivery",
        "solved",
        {"feasible": True, "optimal": s.optimal},
        expected,
        f"order {','.join(s.order)} {s.total_time_s:.2f} s ({'optimal' if s.optimal else 'heuristic'})",
        source=prob.source,
    )


def _task(data: dict, path: Path, robot_file: str | None) -> Outcome:
    from vine_plan.planning.task_file import TASK_EXPECTED, load_and_plan_task
    from vine_plan.schema import Table

    expected = Table(data, str(path)).expected("expected", TASK_EXPECTED)
    source = data.get("source", "") if isinstance(data.get("source"), str) else ""
    try:  # the task's own `robot` file unless one is given
        _, res = load_and_plan_task(path, _robot_for(robot_file) if robot_file else None)
    except InfeasibleError as e:
        reason = " ".join(str(e).split())
        return Outcome("task", "infeasible", {"feasible": False, "reason": reason}, expected, "refused", reason, source)
    summary = f"{len(res.steps)} steps, {len(res.plan.segments)} segments, {res.plan.duration_s:.2f} s"
    return Outcome("task", "solved", {"feasible": True}, expected, summary, source=source)


def _kinematics(data: dict, path: Path, robot_file: str | None) -> Outcome:
    from vine_plan.problems.kinematics import evaluate_kinematics, parse_kinematics

    prob = parse_kinematics(data, str(path))
    got, metric = evaluate_kinematics(_robot_for(robot_file), prob)
    return Outcome("kinematics", "solved", got, prob.expected, metric, source=prob.source)


def _design(data: dict, path: Path, robot_file: str | None) -> Outcome:
    from vine_plan.problems.design import evaluate_design, parse_design

    prob = parse_design(data, str(path))
    got, metric = evaluate_design(_robot_for(robot_file), prob)
    return Outcome("design", "solved", got, prob.expected, metric, source=prob.source)


def _robot_file(data: dict, path: Path, robot_file: str | None) -> Outcome:
    from vine_plan.robot import parse_robot

    robot = parse_robot(data, str(path), path.parent)  # a robot next to the problems must itself be valid
    return Outcome(
        "robot", "skipped", summary=f"robot description {robot.name!r}", reason="a robot description, not a problem"
    )


KINDS: dict[str, ProblemKind] = {
    k.name: k
    for k in (
        ProblemKind("grasp", "vine_plan.object", _grasp, True),
        ProblemKind("delivery", "vine_plan.delivery", _delivery, True),
        ProblemKind("task", "vine_plan.task", _task, True),
        ProblemKind("kinematics", "vine_plan.bench.kinematics", _kinematics, False),
        ProblemKind("design", "vine_plan.bench.design", _design, False),
        ProblemKind("robot", "vine_plan.robot", _robot_file, False),
    )
}
"""Every problem kind, by name."""


def problem_kind(data: dict) -> str:
    """The kind of a parsed problem file: by its ``schema``, else by content (a file without a
    schema: ``steps`` is a task, ``payloads`` or ``generate`` a delivery, ``shape`` an object);
    ``unknown`` when neither tells."""
    schema = data.get("schema")
    if isinstance(schema, str) and schema:
        for k in KINDS.values():
            if schema.startswith(k.schema + "/"):
                return k.name
        return "unknown"
    if "steps" in data:
        return "task"
    if "payloads" in data or "generate" in data:
        return "delivery"
    if "shape" in data:
        return "grasp"
    return "unknown"


def solve_file(path: str | Path, robot_file: str | None = None, *, plans_only: bool = False) -> Outcome:
    """Read and solve one problem file; never raises for a bad, infeasible or failing problem.
    With ``plans_only``, suite evaluations (kinematics, design) are skipped."""
    t0 = time.perf_counter()
    p = Path(path)
    out = Outcome("unknown", "error")
    try:
        data = load_toml(p, "problem file")
        kind = problem_kind(data)
        out.kind = kind
        if kind == "unknown":
            known = ", ".join(f"{k.schema}/1" for k in KINDS.values())
            raise InvalidInputError(f"{p}: schema = {data.get('schema')!r}: not a problem file; known schemas: {known}")
        if plans_only and not KINDS[kind].plans:
            out = Outcome(kind, "skipped", reason=f"a {kind} evaluation, not a plan: run it with vine-plan bench")
        else:
            out = KINDS[kind].solve(data, p, robot_file)
    except VinePlanError as e:
        out.status, out.reason = "error", " ".join(str(e).split())
    except Exception as e:  # noqa: BLE001 - one broken problem must not stop a batch; reported as a bug
        out.status, out.reason = "error", f"internal error (please report): {type(e).__name__}: {e}"
    out.solve_time_ms = round((time.perf_counter() - t0) * 1e3, 3)
    return out
