"""The bound on a fingertip grasp's margin before its NLP is solved (issue 23): it holds for every
certified margin, it is tight enough that a weaker one would be caught, it is given only where its
derivation holds, and the planner leaves unsolved only what it keeps from being chosen."""

import math

import numpy as np
import pytest

from vine_plan.models.kinematics import TipState
from vine_plan.models.objects import load_object, parse_object
from vine_plan.planning.grasp import MARGIN_TIE, plan_grasp
from vine_plan.planning.grasp_bounds import fingertip_normal_limit, margin_bound, mirror_symmetric
from vine_plan.planning.grasp_nlp import grasp_nlp
from vine_plan.planning.grasp_params import GraspParams
from vine_plan.planning.grasp_solve import Status
from vine_plan.problems.family import random_objects
from vine_plan.robot import default_robot

ROBOT = default_robot()


def _prm(obj, finger_set="fingers_120", roll=0.0):
    return GraspParams(ROBOT, finger_set, obj.rolled(roll), TipState.home(ROBOT), roll)


def _bound(obj, finger_set="fingers_120", mode="fingertip", roll=0.0):
    nlp = grasp_nlp(ROBOT, finger_set, mode)
    return margin_bound(ROBOT, mode, finger_set, nlp.upper("bend"), _prm(obj, finger_set, roll))


@pytest.fixture(scope="module")
def decided():
    """Every candidate decided, over two paper objects and a seeded random family (those that
    have a fingertip grasp are what the bound is checked on)."""
    objs = [load_object(f"problems/grasp/{n}.toml") for n in ("strawberry", "tennis_ball")]
    objs += list(random_objects(7, 5))
    out = []
    for obj in objs:
        try:
            out.append(plan_grasp(ROBOT, obj, all_candidates=True))
        except Exception:  # noqa: BLE001 - a family member inside the robot: bad input, not a grasp
            continue
    return out


def test_no_certified_margin_exceeds_its_bound(decided):
    """The SOCP's margin of every bounded grasp that holds the weight is at most the bound the
    planner had before solving it; and the bound is tight enough (within a factor of two for some
    grasp) that a bound half as large would be caught by this test."""
    held = [
        c
        for res in decided
        for c in res.candidates
        if c.force is not None and c.force.holds_weight and math.isfinite(c.bound_n)
    ]
    assert len(held) >= 4, "too few bounded grasps to check the bound on"
    for c in held:
        assert c.solution.mode == "fingertip"
        assert c.force.margin_n <= c.bound_n + 1e-9, (c.obj.name, c.solution.finger_set, c.force.margin_n)
    assert any(c.force.margin_n > 0.5 * c.bound_n for c in held)


def test_the_bound_is_given_only_where_its_derivation_holds():
    """Enclosures (torus contacts off the fingertips' line) and objects that are not their own
    mirror image in the finger plane get no bound; a sphere, a box along the frame and a cylinder
    across the fingers do. It grows with friction and the patch's torsion and falls with size."""
    sphere = {"shape": "sphere", "diameter_mm": 60, "mass_g": 50, "friction": 0.5, "position_mm": [0, 0, 500]}
    ball = parse_object(sphere)
    assert mirror_symmetric(_prm(ball)) and math.isfinite(_bound(ball))
    assert _bound(ball, mode="enclosure") == math.inf
    box = {"shape": "box", "size_mm": [60, 40, 30], "mass_g": 50, "friction": 0.5, "position_mm": [0, 0, 500]}
    assert math.isfinite(_bound(parse_object(box)))
    turned = parse_object({**box, "axis": [1, 1, 1]})  # its edges oblique to the finger plane
    assert not mirror_symmetric(_prm(turned)) and _bound(turned) == math.inf
    cyl = {"shape": "cylinder", "diameter_mm": 40, "length_mm": 120, "mass_g": 50, "friction": 0.5}
    assert math.isfinite(_bound(parse_object({**cyl, "position_mm": [0, 0, 500], "axis": [1, 0, 0]})))
    rough = parse_object({**sphere, "friction": 1.0})
    big = parse_object({**sphere, "diameter_mm": 120})
    assert _bound(rough) == pytest.approx(2 * _bound(ball))
    assert _bound(big) == pytest.approx(0.5 * _bound(ball))


def test_a_fragile_object_caps_the_normal_force_the_bound_uses():
    """The bound takes the smaller of the fingers' largest normal force and the object's
    max_contact_force_n, as the SOCP caps it."""
    spec = {"shape": "sphere", "diameter_mm": 60, "mass_g": 50, "friction": 0.5, "position_mm": [0, 0, 500]}
    nlp = grasp_nlp(ROBOT, "fingers_120", "fingertip")
    n_max = fingertip_normal_limit(ROBOT, "fingers_120", nlp.upper("bend"))
    soft = parse_object({**spec, "max_contact_force_n": 0.25 * n_max})
    assert _bound(soft) == pytest.approx(0.25 * _bound(parse_object(spec)))


def test_the_normal_limit_is_above_every_contacts_capacity(decided):
    """Every fingertip contact the SOCP was given has a capacity below the limit the bound uses."""
    from vine_plan.planning.grasp_checks import contact_set

    caps = []
    for res in decided:
        for c in res.candidates:
            s = c.solution
            if s.mode == "fingertip" and s.feasible:
                _, contacts = contact_set(ROBOT, c.obj, s)
                bend = grasp_nlp(ROBOT, s.finger_set, "fingertip").upper("bend")
                limit = fingertip_normal_limit(ROBOT, s.finger_set, bend)
                caps += [(k.normal_capacity(disturbed), limit) for k in contacts[:2] for disturbed in (False, True)]
    assert caps
    assert all(cap <= limit + 1e-12 for cap, limit in caps)


def test_the_planner_solves_what_could_be_chosen():
    """Default policy: a fingertip candidate is left unsolved only when its bound is below 90 % of
    a feasible grasp's margin; --no-prechecks and --all-candidates solve every candidate;
    --prefer time leaves unsolved only what cannot hold --min-margin-n."""
    obj = load_object("problems/grasp/strawberry.toml")
    res = plan_grasp(ROBOT, obj)
    unsolved = [c for c in res.candidates if c.solution.status is Status.NOT_SOLVED]
    assert unsolved and all(c.solution.mode == "fingertip" for c in unsolved)
    assert all(c.bound_n < (1 - MARGIN_TIE) * res.force.margin_n for c in unsolved)
    for kw in ({"prechecks": False}, {"all_candidates": True}):
        assert not any(c.solution.status is Status.NOT_SOLVED for c in plan_grasp(ROBOT, obj, **kw).candidates)
    low = max(c.bound_n for c in unsolved)
    fast = plan_grasp(ROBOT, obj, prefer="time", min_margin_n=low * 1.01)
    for c in fast.candidates:
        if c.solution.mode == "fingertip":
            assert c.solution.status is Status.NOT_SOLVED and "--min-margin-n" in c.reason
    lenient = plan_grasp(ROBOT, obj, prefer="time", min_margin_n=0.01)
    assert not any(c.solution.status is Status.NOT_SOLVED for c in lenient.candidates)
    assert np.isfinite(lenient.plan.duration_s)
