"""Grasp planning: from an object specification to a timed plan (issue 4).

:func:`plan_grasp` decides every (finger set, grasp mode, approach roll) candidate with the
joint NLP (:mod:`vine_plan.planning.grasp_solve`), re-checks each solution with the model
functions outside the optimizer, certifies its contact forces with the SOCP, times the task
sequence (approach, transport, advance, inflate, carry, release, retract, stow) of those
that can be chosen, and ranks them by certified margin (:func:`rank_grasps`)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from vine_plan.errors import InfeasibleError, InvalidInputError
from vine_plan.models.body import G as GRAVITY
from vine_plan.models.kinematics import TipState, validate_tip
from vine_plan.models.objects import ObjectSpec, check_object_outside_robot
from vine_plan.plan import Plan
from vine_plan.planning.forces import ForceCheck
from vine_plan.planning.grasp_bounds import margin_bound
from vine_plan.planning.grasp_checks import contact_set, force_check, grasp_geometry, recheck_grasp
from vine_plan.planning.grasp_constraints import MODES
from vine_plan.planning.grasp_nlp import grasp_nlp
from vine_plan.planning.grasp_params import GraspParams
from vine_plan.planning.grasp_seed import precheck
from vine_plan.planning.grasp_sequence import build_grasp_sequence
from vine_plan.planning.grasp_solve import GraspSolution, Status
from vine_plan.planning.parallel import solve_many
from vine_plan.robot.spec import RobotSpec
from vine_plan.units import DEG, KPA, MM


@dataclass
class Candidate:
    """One (finger set, mode) candidate through every check of the planner."""

    solution: GraspSolution
    """The NLP's answer."""
    obj: ObjectSpec
    """The object as the robot sees it at the candidate's approach roll."""
    feasible: bool = False
    """True only when the candidate passed every check: NLP, re-check, forces, sequence."""
    reason: str = ""
    """Why it was refused, or the NLP's binding limits."""
    force: ForceCheck | None = None
    """The contact-force SOCP's answer (None when not reached)."""
    plan: Plan | None = None
    """The timed plan (None when refused)."""
    checked: bool = True
    """False for a candidate left unchecked: neither feasible nor refused."""
    bound_n: float = math.inf
    """Upper bound on its certified margin before any solve [N] (``grasp_bounds.margin_bound``)."""
    timed: bool = False
    """Whether its task sequence was built (successfully or not)."""
    params: GraspParams | None = None
    """Its object parameters and finger set, built once for its NLP and every later check."""
    contacts: tuple | None = None
    """Its contact set (:func:`~vine_plan.planning.grasp_checks.contact_set`), computed once."""

    @property
    def verdict(self) -> str:
        """``feasible`` (passed every check), ``infeasible`` (a precheck or a converged NLP verdict),
        ``undecided`` (the NLP stopped without one, or its answer failed a later check) or
        ``unchecked``."""
        if not self.checked:
            return "unchecked"
        if self.feasible:
            return "feasible"
        return "infeasible" if self.solution.infeasible else "undecided"


@dataclass
class GraspResult:
    """Everything the planner decided, with timings."""

    robot: RobotSpec
    obj: ObjectSpec
    candidates: list[Candidate]
    chosen: Candidate | None = None
    timings_ms: dict = field(default_factory=dict)
    why: str = ""
    runner_up: Candidate | None = None
    """The grasp ranked second (None when only one passed)."""

    def verdict_counts(self) -> dict[str, int]:
        """How many candidates are feasible, infeasible, undecided and unchecked."""
        out = dict.fromkeys(("feasible", "infeasible", "undecided", "unchecked"), 0)
        for c in self.candidates:
            out[c.verdict] += 1
        return out

    @property
    def feasible(self) -> bool:
        """Whether a plan was made."""
        return self.chosen is not None

    @property
    def plan(self) -> Plan | None:
        """The chosen candidate's plan."""
        return None if self.chosen is None else self.chosen.plan

    @property
    def force(self) -> ForceCheck | None:
        """The chosen candidate's force check."""
        return None if self.chosen is None else self.chosen.force

    def summary(self) -> dict:
        """The JSON summary (units at the edge)."""
        out: dict = {
            "object": self.obj.name,
            "feasible": self.feasible,
            "why": self.why,
            "candidates": [_candidate_dict(c) for c in self.candidates],
            "counts": self.verdict_counts(),
            "solve_time_ms": round(self.timings_ms.get("total", math.nan), 3),
            "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()},
        }
        if self.chosen is not None:
            c = self.chosen.solution
            out.update(
                {
                    "mode": c.mode,
                    "finger_set": c.finger_set,
                    "approach_roll_deg": round(c.roll_rad / DEG, 3),
                    "toroid_deg": round(c.toroid_rad / DEG, 3),
                    "finger_pressure_kpa": round(c.finger_pressure_pa / KPA, 3),
                    "body_pressure_kpa": round(c.body_pressure_pa / KPA, 3),
                    "bending_deg": round(c.bending_rad / DEG, 3),
                    "pivot_deg": [round(p / DEG, 4) for p in c.pivot_rad],
                    "tip_mm": np.round(c.tip_m / MM, 3).tolist(),
                    "zeta_mm": round(c.zeta_m / MM, 3),
                    "seating_mm": round(c.seating_m / MM, 3),
                    "robustness": round(c.robustness, 4),
                    "load_factor": round(c.load_factor, 4),
                    "margin_n": round(self.force.margin_n, 4),
                    "margin_limited_by": self.force.limiting,
                    "runner_up": None
                    if self.runner_up is None
                    else {
                        "finger_set": self.runner_up.solution.finger_set,
                        "mode": self.runner_up.solution.mode,
                        "approach_roll_deg": round(self.runner_up.solution.roll_rad / DEG, 3),
                        "margin_n": round(self.runner_up.force.margin_n, 4),
                        "duration_s": round(self.runner_up.plan.duration_s, 3),
                    },
                    "holds_weight": self.force.holds_weight,
                    "binding": list(c.binding),
                }
            )
            out.update(grasp_geometry(self.robot, self.chosen.obj, c, self.force, self.chosen.contacts))
            out["duration_s"] = round(self.plan.duration_s, 3)
            out["segments"] = [{"kind": s.kind, "duration_s": s.duration_s} for s in self.plan.segments]
        return out


def _candidate_dict(c: Candidate) -> dict:
    s = c.solution
    d = {
        "finger_set": s.finger_set,
        "mode": s.mode,
        "approach_roll_deg": round(s.roll_rad / DEG, 3),
        "status": c.verdict,
        "nlp_status": s.status.value,
        "feasible": c.feasible,
        "checked": c.checked,
        "reason": c.reason,
        "iterations": s.stats.get("iterations"),
        "nlp_runs": [  # each IPOPT run: the grasp problem or the least-violation one, how it ended
            {"problem": k, "ipopt": r, "iterations": n} for k, r, n in s.stats.get("phases", ())
        ],
        "solve_time_ms": round(s.stats.get("solve_time_ms", 0.0), 3),
    }
    if s.feasible:
        d.update(
            objective=round(s.objective, 6),
            robustness=round(s.robustness, 4),
            load_factor=round(s.load_factor, 4),
            toroid_deg=round(s.toroid_rad / DEG, 3),
            finger_pressure_kpa=round(s.finger_pressure_pa / KPA, 3),
            body_pressure_kpa=round(s.body_pressure_pa / KPA, 3),
            bending_deg=round(s.bending_rad / DEG, 3),
        )
    if s.basis:
        d["basis"] = s.basis
        if s.basis == "precheck":
            d["condition"] = s.condition
        else:
            d["min_violation"] = float(f"{s.min_violation:.6g}")
    if c.force is not None and c.force.holds_weight:
        d["margin_n"] = round(c.force.margin_n, 4)
        if not c.checked:
            d["margin_bound_n"] = d["margin_n"]  # what it holds at most: why it was not timed
    elif c.force is not None:  # the SOCP found no forces that hold the weight: no margin to report
        d["force_status"] = c.force.status
    elif not c.checked:
        d["margin_bound_n"] = round(c.bound_n, 4)  # what it holds at most: why it was not solved
    if c.plan is not None:
        d["duration_s"] = round(c.plan.duration_s, 3)
    return d


def _check(robot: RobotSpec, obj: ObjectSpec, sol: GraspSolution, prm: GraspParams, t: dict) -> Candidate:
    """The checks of an NLP solution before its plan is timed: re-check and contact forces."""
    cand = Candidate(sol, obj, reason=sol.reason, params=prm)
    if not sol.feasible:
        return cand
    problems = recheck_grasp(robot, obj, sol, prm)
    if problems:
        cand.reason = "re-check failed: " + "; ".join(problems)
        return cand
    ta = time.perf_counter()
    cand.contacts = contact_set(robot, obj, sol, prm)
    cand.force = force_check(robot, obj, sol, cand.contacts)
    t["forces"] = t.get("forces", 0.0) + (time.perf_counter() - ta) * 1e3
    if not cand.force.holds_weight:
        cand.reason = f"the contact forces cannot hold the object's weight (SOCP: {cand.force.status})"
    return cand


def _holds(c: Candidate) -> bool:
    return c.force is not None and c.force.holds_weight


def _time_plan(robot: RobotSpec, cand: Candidate, start: TipState, t: dict) -> None:
    """The last check: the grasp's task sequence, timed into its plan."""
    sol = cand.solution
    cand.timed = True
    tb = time.perf_counter()
    try:
        cand.plan = build_grasp_sequence(robot, cand.obj, sol, start, cand.params)
        cand.feasible = True
    except InfeasibleError as e:
        cand.reason = str(e)
    finally:
        t["sequence"] = t.get("sequence", 0.0) + (time.perf_counter() - tb) * 1e3


def _time_what_can_be_chosen(
    robot: RobotSpec, cands: list[Candidate], start: TipState, t: dict, prefer: str, min_margin: float, every: bool
) -> None:
    """Time the plans of the candidates that hold the weight, as far as the ranking needs them: all
    with ``every``; else (``prefer="margin"``) those within :data:`MARGIN_TIE` of the best margin
    still possible, and the next by margin until a runner-up is had, or (``"time"``) those holding
    ``min_margin``. The others stay unchecked: their certified margin is the bound that keeps
    them from being chosen."""
    held = sorted((c for c in cands if _holds(c)), key=lambda c: -c.force.margin_n)
    tried: set[int] = {id(c) for c in held if c.timed}

    def time_it(c: Candidate) -> None:
        tried.add(id(c))
        _time_plan(robot, c, start, t)

    if every or prefer == "time":
        for c in held:
            if every or c.force.margin_n >= min_margin:
                time_it(c)
    else:
        while True:  # the tie set of the best margin still possible, timed (a refused plan drops out)
            alive = [c for c in held if c.feasible or id(c) not in tried]
            if not alive:
                break
            best = max(c.force.margin_n for c in alive)
            todo = [c for c in alive if id(c) not in tried and c.force.margin_n >= (1.0 - MARGIN_TIE) * best]
            if not todo:
                break
            for c in todo:
                time_it(c)
        for c in held:  # a runner-up: the next by margin whose plan passes
            if sum(1 for k in held if k.feasible) >= 2:
                break
            if id(c) not in tried:
                time_it(c)
    for c in held:
        if id(c) not in tried:
            c.checked = False
            c.reason = f"not timed: its certified margin {c.force.margin_n:.2f} N (the bound on what it holds) " + (
                f"is below --min-margin-n {min_margin:.2f} N" if prefer == "time" else "cannot make it the choice"
            )


def _decide(
    robot: RobotSpec,
    tasks: list,
    seens: list[ObjectSpec],
    refusals: list,
    bounds: list[float],
    start: TipState,
    t: dict,
    prefer: str,
    min_margin: float,
    every: bool,
) -> list[Candidate]:
    """Every candidate solved and checked (:func:`_check`), except those whose bound on what they
    hold (``bounds``, :func:`~vine_plan.planning.grasp_bounds.margin_bound`) keeps them from being
    chosen, left unsolved and ``unchecked``: with ``prefer="margin"`` the unbounded candidates are
    solved first, the plan of the best of them that holds the weight is timed, and a bounded one
    is solved only if its bound reaches within :data:`MARGIN_TIE` of that margin; with
    ``"time"`` one whose bound is below ``min_margin`` is not solved. ``every``: all are solved."""
    out: list[Candidate | None] = [None] * len(tasks)

    def solve(idx: list[int]) -> None:
        ta = time.perf_counter()
        sols = solve_many([tasks[i] for i in idx], [refusals[i] for i in idx])
        t["nlp"] += (time.perf_counter() - ta) * 1e3
        for i, sol in zip(idx, sols, strict=True):
            out[i] = _check(robot, seens[i], sol, tasks[i][1], t)
            out[i].bound_n = bounds[i]

    def leave(idx: list[int], why) -> None:  # why(bound) -> the reason
        for i in idx:
            nlp, prm = tasks[i]
            sol = GraspSolution(nlp.finger_set, nlp.mode, Status.NOT_SOLVED, roll_rad=prm.roll_rad)
            out[i] = Candidate(sol, seens[i], reason=why(bounds[i]), checked=False, bound_n=bounds[i])

    open_ = [i for i, r in enumerate(refusals) if not r]
    if every:
        solve(list(range(len(tasks))))
    elif prefer == "time":
        low = [i for i in open_ if bounds[i] < min_margin]
        leave(low, lambda b: f"not solved: it holds at most {b:.3f} N, below --min-margin-n {min_margin:.2f} N")
        solve([i for i in range(len(tasks)) if i not in low])
    else:
        first = [i for i in range(len(tasks)) if refusals[i] or math.isinf(bounds[i])]
        solve(first)
        best = 0.0  # what the best feasible grasp so far holds: its plan timed, margin first
        for c in sorted((out[i] for i in first if _holds(out[i])), key=lambda c: -c.force.margin_n):
            _time_plan(robot, c, start, t)
            if c.feasible:
                best = c.force.margin_n
                break
        rest = [i for i in range(len(tasks)) if i not in first]
        low = [i for i in rest if bounds[i] < (1.0 - MARGIN_TIE) * best]
        leave(
            low,
            lambda b: (
                f"not solved: it holds at most {b:.3f} N (its fingertips' torsion), below "
                f"{1 - MARGIN_TIE:.0%} of the {best:.2f} N a feasible grasp holds, so it cannot be chosen"
            ),
        )
        solve([i for i in rest if i not in low])
    return out


def approach_rolls(robot: RobotSpec, obj: ObjectSpec) -> tuple[float, ...]:
    """The rolls a grasp of ``obj`` may be approached at: the object's, if it asks for one the
    robot allows, else every roll the robot's mounting allows."""
    if obj.approach_roll_rad is None:
        return robot.rolls_rad
    for r in robot.rolls_rad:
        if abs(r - obj.approach_roll_rad) < 1e-9:
            return (r,)
    allowed = ", ".join(f"{math.degrees(r):g}" for r in robot.rolls_rad)
    raise InvalidInputError(
        f"{obj.name}: approach_roll_deg = {math.degrees(obj.approach_roll_rad):.10g}: robot {robot.name!r} "
        f"allows rolls of {allowed} deg (mounting.roll_deg)"
    )


PREFERENCES = ("margin", "time")
"""How the planner ranks the grasps that passed every check: by the certified force margin (a
grasp within :data:`MARGIN_TIE` of the best margin wins by its shorter plan), or by plan
duration among those whose margin is at least the minimum."""
MARGIN_TIE = 0.10
"""Margins within this fraction of the best are ranked by plan duration."""


def rank_grasps(ok: list[Candidate], prefer: str = "margin", min_margin_n: float = 0.0) -> list[Candidate]:
    """The grasps that passed every check, best first: with ``prefer="margin"`` those within
    :data:`MARGIN_TIE` of the best margin by shorter plan, then the rest by margin; with
    ``prefer="time"`` those whose margin is at least ``min_margin_n`` by shorter plan (the others
    are left out)."""
    if prefer not in PREFERENCES:
        raise ValueError(f"prefer {prefer!r}: must be one of {PREFERENCES}")
    if prefer == "time":
        return sorted((c for c in ok if c.force.margin_n >= min_margin_n), key=lambda c: c.plan.duration_s)
    if not ok:
        return []
    best = max(c.force.margin_n for c in ok)
    near = [c for c in ok if c.force.margin_n >= (1.0 - MARGIN_TIE) * best]
    rest = [c for c in ok if c not in near]
    return sorted(near, key=lambda c: (c.plan.duration_s, -c.force.margin_n)) + sorted(
        rest, key=lambda c: -c.force.margin_n
    )


def plan_grasp(
    robot: RobotSpec,
    obj: ObjectSpec,
    start: TipState | None = None,
    rolls: tuple[float, ...] | None = None,
    all_candidates: bool = False,
    prefer: str = "margin",
    min_margin_n: float | None = None,
    prechecks: bool = True,
) -> GraspResult:
    """Plan a grasp of ``obj``: every candidate (finger set, mode, approach roll) solved by the
    NLP (after its prechecks, unless ``prechecks`` is False), every solution put through the
    re-check and the contact forces, the plans of those that can be chosen timed, and the grasps
    that pass ranked by :func:`rank_grasps` (``prefer``; ``min_margin_n`` defaults to half the
    object's weight). A candidate whose certified margin keeps it from being chosen (or from
    being the runner-up) is left unchecked, unless ``all_candidates``: then every candidate is
    decided. An infeasible object gives a result with ``plan = None`` and every candidate's
    reason. ``rolls`` overrides the approach rolls (a task cannot turn the base mid-way)."""
    t0 = time.perf_counter()
    start = TipState.home(robot) if start is None else start
    validate_tip(start.tip_m, "start tip")
    check_object_outside_robot(obj, robot, start.tip_m, obj.name)
    sets = [t.name for t in robot.tools_of("finger_set")]
    if not sets:
        raise InfeasibleError(f"robot {robot.name!r} has no finger set to grasp with")
    for name in obj.finger_sets or ():
        if name not in sets:
            raise InvalidInputError(
                f"{obj.name}: finger_sets: {name!r} is not a finger set of robot {robot.name!r} ({', '.join(sets)})"
            )
    weight_n = obj.mass_kg * GRAVITY
    min_margin = 0.5 * weight_n if min_margin_n is None else min_margin_n
    seens, tasks = [], []
    for roll in approach_rolls(robot, obj) if rolls is None else rolls:
        seen = obj.rolled(roll)  # the world-fixed object from the turned base
        for fs in obj.finger_sets or sets:
            prm = GraspParams(robot, fs, seen, start, roll)
            for mode in MODES:
                if mode in obj.modes:
                    seens.append(seen)
                    tasks.append((grasp_nlp(robot, fs, mode), prm))
    refusals = [precheck(nlp, prm) if prechecks else None for nlp, prm in tasks]
    bounds = [  # --no-prechecks: every candidate goes to the NLP
        margin_bound(robot, nlp.mode, nlp.finger_set, nlp.upper("bend"), prm) if prechecks else math.inf
        for nlp, prm in tasks
    ]
    timings = {"nlp": 0.0}
    cands = _decide(robot, tasks, seens, refusals, bounds, start, timings, prefer, min_margin, all_candidates)
    _time_what_can_be_chosen(robot, cands, start, timings, prefer, min_margin, all_candidates)
    ok = [c for c in cands if c.feasible]
    result = GraspResult(robot, obj, cands, timings_ms=timings)
    ranked = rank_grasps(ok, prefer, min_margin)
    timings["total"] = (time.perf_counter() - t0) * 1e3
    if not ranked:
        counts = result.verdict_counts()
        n_held = sum(1 for c in cands if _holds(c))
        n_low = sum(1 for c in cands if c.solution.status is Status.NOT_SOLVED)  # bounded below the minimum
        if n_held or n_low:
            head = f"no grasp holds {min_margin:.2f} N beyond its weight (--min-margin-n): {n_held} solved hold less"
            head += f", {n_low} more can hold at most less (their bound; not solved): " if n_low else ": "
        else:
            head = f"no feasible grasp ({counts['infeasible']} infeasible, {counts['undecided']} undecided): "
        result.why = head + " | ".join(
            f"{c.solution.finger_set}/{c.solution.mode}{_roll_tag(c.solution)}: {c.reason}" for c in cands
        )
        return result
    ch = result.chosen = ranked[0]
    s = ch.solution
    rule = (
        f"the shortest plan within {MARGIN_TIE:.0%} of the best margin"
        if prefer == "margin"
        else f"the shortest plan holding at least {min_margin:.2f} N"
    )
    n_skip = result.verdict_counts()["unchecked"]
    skipped = f"; {n_skip} left unchecked, what they hold at most too low to be chosen" if n_skip else ""
    result.why = (
        f"{s.mode} grasp with {s.finger_set}{_roll_tag(s, ' at roll ')}: holds {ch.force.margin_n:.2f} N beyond its "
        f"weight against every tested disturbance, plan {ch.plan.duration_s:.1f} s "
        f"({rule}, of {len(ok)} feasible{skipped})"
    )
    if len(ranked) > 1:
        r = ranked[1].solution
        result.why += (
            f"; runner-up: {r.mode} with {r.finger_set}{_roll_tag(r, ' at roll ')}, "
            f"{ranked[1].force.margin_n:.2f} N, plan {ranked[1].plan.duration_s:.1f} s"
        )
        result.runner_up = ranked[1]
    ch.plan.summary = result.summary()
    return result


def _roll_tag(s: GraspSolution, sep: str = "@") -> str:
    return f"{sep}{math.degrees(s.roll_rad):.0f}" + (" deg" if sep != "@" else "") if s.roll_rad else ""
