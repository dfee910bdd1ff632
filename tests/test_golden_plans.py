"""Every plan in problems/ is the plan file it was (issue 24): refactors change no plan.

The recorded files are ``tests/data/golden_plans/`` (``python -m tests.golden_plans`` records
them again, only for an intended change), of schema 1: a plan of today is compared as schema 1
wrote it, byte for byte, and the recorded file read through the schema 1 reader must give
today's plan (segments, steps and all, within 1e-9). Wall times in the summary are left out.
"""

import json

import pytest

from tests.golden_plans import (
    as_schema_1,
    canonical,
    first_difference,
    golden_path,
    load_golden,
    plan_text,
    problem_files,
)
from vine_plan.plan import plan_from_dict

CASES = [
    pytest.param(p, id=f"{p.parent.name}/{p.stem}", marks=pytest.mark.xdist_group(f"golden_{p.parent.name}"))
    for p in problem_files()
]


def test_every_plan_making_problem_has_a_recorded_plan():
    assert len(CASES) >= 20
    missing = [p.name for p in problem_files() if not golden_path(p).exists()]
    assert not missing, f"no recorded plan (python -m tests.golden_plans): {missing}"


@pytest.mark.parametrize("problem", CASES)
def test_the_plan_file_is_unchanged(problem):
    want, text = load_golden(problem), plan_text(problem)
    if want is None or text is None:
        assert (want is None) == (text is None), f"{problem.name}: refused {want is None} before, {text is None} now"
        return
    got = canonical(as_schema_1(text))
    if got != want:
        where = first_difference(json.loads(got), json.loads(want))
        assert where is None, f"{problem.name}: the plan file changed at {where}"
        pytest.fail(f"{problem.name}: the plan file's bytes changed (numbers within 1e-9)")


def test_the_comparison_sees_a_changed_count():
    """The check is not vacuous: one count off by one is found, and where."""
    a = {"motor_setpoints": {"counts": [[0, 1], [2, 3]]}, "summary": {"x": 1.0}}
    b = json.loads(json.dumps(a))
    b["motor_setpoints"]["counts"][1][0] = 3
    assert first_difference(a, b) == ".motor_setpoints.counts[1][0]: 2 != 3"
    assert first_difference(a, a) is None
    assert first_difference({"t": 1.0}, {"t": 1.0 + 1e-12}) is None


@pytest.mark.parametrize("problem", CASES)
def test_the_schema_1_reader_gives_the_same_plan(problem):
    """The recorded schema 1 file, read, is today's plan: every segment's kind and step, every
    number; and the scene it derives from the summary is today's where schema 1 had it."""
    want, text = load_golden(problem), plan_text(problem)
    if want is None:
        return
    old = plan_from_dict(json.loads(want), "golden").to_dict()
    new = json.loads(canonical(text))
    old_scene, new_scene = old.pop("scene"), new.pop("scene")
    assert (where := first_difference(old, new)) is None, f"{problem.name}: {where}"
    for key, value in old_scene.items():  # schema 1 rounded these for people (1e-4 mm, 1e-3 deg)
        assert (where := first_difference(value, new_scene[key], tol=1e-4)) is None, (
            f"{problem.name}: scene.{key}{where}"
        )
