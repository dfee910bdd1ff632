"""Issue 23's verdicts and choice: infeasible only by a precheck or a converged verdict, never by an
iteration limit; the strongest grasp chosen with its runner-up; prechecks that never refuse a grasp
the NLP would find."""

import json
import math

import pytest

from vine_plan.cli import main
from vine_plan.models.objects import load_object, parse_object
from vine_plan.planning.grasp import MARGIN_TIE, plan_grasp
from vine_plan.planning.grasp_solve import CONVERGED, CONVERGED_INFEASIBLE, Status
from vine_plan.problems.family import random_objects
from vine_plan.robot import default_robot

ROBOT = default_robot()
NAMES = ("strawberry", "ball", "rectangular_object", "screwdriver", "beach_ball")


@pytest.fixture(scope="module")
def results():
    return {n: plan_grasp(ROBOT, load_object(f"problems/grasp/{n}.toml")) for n in NAMES}


def test_no_infeasible_verdict_comes_from_an_iteration_limit(results):
    """Every infeasible candidate has a basis: a named precheck condition, or IPOPT's converged
    infeasibility with the least violation it reached; an iteration limit is undecided."""
    for name, res in results.items():
        for c in res.candidates:
            s = c.solution
            if c.verdict == "infeasible":
                assert s.basis in ("precheck", "converged"), (name, c.reason)
                if s.basis == "precheck":
                    assert s.condition and s.status is Status.PRECHECK_FAILED
                else:  # a converged least-violation run above zero, or IPOPT's own detection
                    phases = s.stats["phases"]
                    assert any(k == "elastic" and r in CONVERGED for k, r, _ in phases) or any(
                        k == "grasp" and r in CONVERGED_INFEASIBLE for k, r, _ in phases
                    ), (name, phases)
                    assert s.min_violation > 0
            if s.status is Status.UNDECIDED:  # nothing converged: no run ended in a verdict
                assert not any(r in CONVERGED + CONVERGED_INFEASIBLE for _, r, _ in s.stats["phases"]), (name, c.reason)


def test_a_stopped_grasp_problem_is_decided_by_the_least_violation_problem(results):
    """Where the grasp NLP stops at its iteration limit, the candidate is not left there: the
    least-violation problem runs, and the candidate ends feasible or with a converged verdict."""
    stopped = [
        (name, c)
        for name, res in results.items()
        for c in res.candidates
        if c.solution.stats.get("phases") and c.solution.stats["phases"][0][1] == "Maximum_Iterations_Exceeded"
    ]
    assert stopped, "no candidate stopped at the iteration limit: the test has nothing to check"
    for name, c in stopped:
        assert c.solution.stats["phases"][1][0] == "elastic", name
        assert c.solution.status is not Status.UNDECIDED, (name, c.reason)  # a grasp, or a verdict


def test_the_chosen_grasp_holds_within_ten_percent_of_the_strongest(results):
    """Ranked by the certified margin: the choice is within 10 % of the best feasible margin, and
    the runner-up is named with its margin."""
    for name, res in results.items():
        ok = [c for c in res.candidates if c.feasible]
        if not ok:
            assert not res.feasible
            continue
        best = max(c.force.margin_n for c in ok)
        assert res.force.margin_n >= (1 - MARGIN_TIE) * best - 1e-12, name
        if len(ok) > 1:
            assert res.runner_up is not None and "runner-up" in res.why, name
            assert f"{res.runner_up.force.margin_n:.2f} N" in res.why
    # the paper: enclosure grasps hold more than fingertip ones (Fig. 5G); the planner now takes them
    assert results["strawberry"].chosen.solution.mode == "enclosure"
    assert results["rectangular_object"].chosen.solution.mode == "enclosure"


def test_prefer_time_takes_the_shortest_plan_that_holds_the_minimum(results):
    """--prefer time ranks by plan duration among the grasps holding at least --min-margin-n."""
    obj = results["strawberry"].obj
    fast = plan_grasp(ROBOT, obj, prefer="time", min_margin_n=0.01)
    ok = [c for c in fast.candidates if c.feasible and c.force.margin_n >= 0.01]
    assert fast.plan.duration_s == pytest.approx(min(c.plan.duration_s for c in ok))
    strict = plan_grasp(ROBOT, obj, prefer="time", min_margin_n=1e3)
    assert not strict.feasible and "--min-margin-n" in strict.why
    n_low = sum(1 for c in strict.candidates if c.solution.status is Status.NOT_SOLVED)
    assert n_low and f"{n_low} more can hold at most less" in strict.why  # not counted as infeasible


def test_an_object_out_of_reach_is_refused_by_the_reach_precheck():
    """An object 1.4 m away (the body deploys 1.1 m) is refused by every candidate's reach
    condition, before any NLP runs."""
    obj = parse_object(
        {"shape": "sphere", "diameter_mm": 50, "mass_g": 20, "friction": 0.6, "position_mm": [0, 0, 1400]}, "far"
    )
    res = plan_grasp(ROBOT, obj)
    assert not res.feasible
    assert all(c.solution.condition == "reach" and c.solution.stats["iterations"] == 0 for c in res.candidates)


def test_no_precheck_refuses_a_grasp_the_nlp_would_find():
    """Over a seeded random family, every candidate a precheck refuses stays without a grasp when
    the prechecks are turned off (the conditions are necessary ones)."""
    refused = 0
    for obj in random_objects(23, 5):
        try:
            with_pc = plan_grasp(ROBOT, obj)
        except Exception:  # noqa: BLE001 - inside the robot: bad input, not a precheck
            continue
        keys = [
            (c.solution.finger_set, c.solution.mode, c.solution.roll_rad)
            for c in with_pc.candidates
            if c.solution.basis == "precheck"
        ]
        if not keys:
            continue
        without = plan_grasp(ROBOT, obj, prechecks=False)
        by = {(c.solution.finger_set, c.solution.mode, c.solution.roll_rad): c for c in without.candidates}
        for k in keys:
            refused += 1
            assert not by[k].feasible, (obj.name, k, with_pc.candidates)
    assert refused >= 3


def test_json_carries_each_candidates_status_and_basis(capsys):
    """`grasp --json`: every candidate's status is feasible, infeasible, undecided or unchecked; an
    infeasible one has its basis; the counts add up; an infeasible object exits 3 saying how many
    were undecided."""
    assert main(["grasp", "problems/grasp/screwdriver.toml", "--json"]) == 3
    d = json.loads(capsys.readouterr().out)
    assert sum(d["counts"].values()) == len(d["candidates"])
    for c in d["candidates"]:
        assert c["status"] in ("feasible", "infeasible", "undecided", "unchecked")
        if c["status"] == "infeasible":
            assert c["basis"] in ("precheck", "converged")
            assert ("condition" in c) if c["basis"] == "precheck" else math.isfinite(c["min_violation"])
        # each IPOPT run is listed; a converged verdict ends in a converged least-violation run or
        # IPOPT's own detection, never in an iteration limit alone
        runs = c["nlp_runs"]
        assert c["iterations"] == sum(r["iterations"] for r in runs)
        if c.get("basis") == "converged":
            assert any(r["ipopt"] in CONVERGED for r in runs if r["problem"] == "elastic") or any(
                r["ipopt"] in CONVERGED_INFEASIBLE for r in runs if r["problem"] == "grasp"
            )
    assert any(r["problem"] == "elastic" for c in d["candidates"] for r in c["nlp_runs"])
    assert f"{d['counts']['undecided']} undecided" in d["error"]


def test_a_grasp_left_unchecked_could_not_have_been_chosen(results, capsys):
    """By default a candidate that cannot be chosen is left `unchecked`, with the bound that keeps it
    out of the 10 % tie with the best: a grasp whose certified margin is that low is not timed; a
    fingertip candidate whose torsion bound is that low is not even solved. Neither is the choice
    nor the runner-up; `--all-candidates` decides them all, and chooses the same grasp."""
    res = results["strawberry"]
    skipped = [c for c in res.candidates if c.verdict == "unchecked"]
    untimed = [c for c in skipped if c.force is not None]
    unsolved = [c for c in skipped if c.force is None]
    assert untimed and unsolved, "the strawberry has both kinds: the test has nothing to check"
    for c in untimed:
        assert c.force.holds_weight and c.plan is None
        assert c.force.margin_n < (1 - MARGIN_TIE) * res.force.margin_n
        assert c is not res.runner_up and c.force.margin_n <= res.runner_up.force.margin_n
    for c in unsolved:
        assert c.solution.status is Status.NOT_SOLVED and c.solution.stats.get("iterations", 0) == 0
        assert c.bound_n < (1 - MARGIN_TIE) * res.force.margin_n and "not solved" in c.reason
    assert f"{len(skipped)} left unchecked" in res.why
    assert main(["grasp", "problems/grasp/strawberry.toml", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    for c in d["candidates"]:
        if c["status"] == "unchecked":
            assert c["margin_bound_n"] < (1 - MARGIN_TIE) * d["margin_n"]
            if "margin_n" in c:
                assert c["margin_bound_n"] == c["margin_n"]
            else:
                assert c["nlp_runs"] == [] and c["mode"] == "fingertip"
    assert main(["grasp", "problems/grasp/strawberry.toml"]) == 0  # the table shows the bound
    rows = [line for line in capsys.readouterr().out.splitlines() if " unchecked " in line]
    assert len(rows) == len(skipped) and all("<=" in line for line in rows)
    assert main(["grasp", "problems/grasp/strawberry.toml", "--json", "--all-candidates"]) == 0
    full = json.loads(capsys.readouterr().out)
    assert full["counts"]["unchecked"] == 0
    assert full["counts"]["feasible"] >= d["counts"]["feasible"] + len(untimed)
    assert (full["finger_set"], full["mode"], full["margin_n"]) == (d["finger_set"], d["mode"], d["margin_n"])
    key = {(c["finger_set"], c["mode"], c["approach_roll_deg"]): c for c in full["candidates"]}
    for c in d["candidates"]:  # what an unsolved candidate holds once solved: at most its bound
        k = key[(c["finger_set"], c["mode"], c["approach_roll_deg"])]
        if c["status"] == "unchecked" and "margin_n" not in c and "margin_n" in k:
            assert k["margin_n"] <= c["margin_bound_n"] + 1e-4


def test_a_failed_force_check_reports_no_margin():
    """A candidate whose contact forces cannot hold the weight has no margin in --json (not a
    certified 0 N), but the SOCP's status."""
    from vine_plan.planning.forces import ForceCheck
    from vine_plan.planning.grasp import Candidate, _candidate_dict
    from vine_plan.planning.grasp_solve import GraspSolution

    sol = GraspSolution("fingers_120", "fingertip", Status.OPTIMAL)
    c = Candidate(sol, None, force=ForceCheck(False, 0.0, "infeasible", 1.0))
    d = _candidate_dict(c)
    assert "margin_n" not in d and d["force_status"] == "infeasible" and d["status"] == "undecided"
