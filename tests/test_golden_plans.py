"""Every plan in problems/ is the plan file it was (issue 24): refactors change no plan.

The recorded files are ``tests/data/golden_plans/`` (``python -m tests.golden_plans`` records
them again, only for an intended change). Wall times in the summary are left out.
"""

import json

import pytest

from tests.golden_plans import first_difference, golden_path, load_golden, plan_text, problem_files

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
    want, got = load_golden(problem), plan_text(problem)
    if want is None or got is None:
        assert (want is None) == (got is None), f"{problem.name}: refused {want is None} before, {got is None} now"
        return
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
