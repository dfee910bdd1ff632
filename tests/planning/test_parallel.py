"""Grasp candidates solved on forked processes give exactly the serial answers (issue 15)."""

import pytest

from vine_plan.models.objects import load_object
from vine_plan.planning import parallel
from vine_plan.planning.grasp import plan_grasp
from vine_plan.robot import default_robot

R = default_robot()


_COMPARE = """
import multiprocessing, sys
import numpy as np
from vine_plan.models.objects import load_object
from vine_plan.planning import parallel
from vine_plan.planning.grasp import plan_grasp
from vine_plan.robot import default_robot

R = default_robot()
name = sys.argv[1]
forks = []
real = multiprocessing.get_context
def spy(method=None):
    forks.append(method)
    return real(method)
parallel.set_jobs(1)
serial = plan_grasp(R, load_object(f"problems/grasp/{name}.toml"), all_candidates=True)
parallel.multiprocessing.get_context = spy
parallel.set_jobs(2)
par = plan_grasp(R, load_object(f"problems/grasp/{name}.toml"), all_candidates=True)
assert forks == ["fork"], f"the candidates were not solved on forked processes: {forks}"
assert len(serial.candidates) == len(par.candidates)
for a, b in zip(serial.candidates, par.candidates, strict=True):
    sa, sb = a.solution, b.solution
    keys = ("finger_set", "mode", "roll_rad", "status", "reason")
    assert [getattr(sa, k) for k in keys] == [getattr(sb, k) for k in keys]
    assert sa.stats.get("iterations") == sb.stats.get("iterations")
    if "x" in sa.stats:
        assert np.array_equal(sa.stats["x"], sb.stats["x"])
    assert a.feasible == b.feasible and a.reason == b.reason
da, db = serial.plan.to_dict(), par.plan.to_dict()
da.pop("summary"), db.pop("summary")
assert da == db
print("identical")
"""


@pytest.mark.parametrize("name", ["strawberry", "plastic_screw"])
def test_two_processes_solve_every_candidate_exactly_as_one_does(name):
    """In a fresh interpreter (the pool forks only a single-threaded process)."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _COMPARE, name], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "identical"


def test_a_process_with_other_threads_solves_its_candidates_in_turn(monkeypatch):
    import threading

    forks = []
    monkeypatch.setattr(parallel.multiprocessing, "get_context", lambda m=None: forks.append(m))
    stop = threading.Event()
    t = threading.Thread(target=stop.wait, daemon=True)
    t.start()
    try:
        parallel.set_jobs(2)
        res = plan_grasp(R, load_object("problems/grasp/plastic_screw.toml"))
    finally:
        stop.set()
        t.join()
        parallel.set_jobs(None)
    assert res.feasible and forks == []


def test_jobs_come_from_the_environment_and_default_to_the_cpus(monkeypatch):
    parallel.set_jobs(None)
    monkeypatch.setenv("VINE_PLAN_JOBS", "3")
    assert parallel.jobs() == 3
    monkeypatch.delenv("VINE_PLAN_JOBS")
    assert 1 <= parallel.jobs() <= 4
    parallel.set_jobs(1)
    assert parallel.jobs() == 1
    parallel.set_jobs(None)


def test_a_process_that_ignores_sigterm_still_finishes_its_plan():
    """The pool is closed, not terminated: a parent whose SIGTERM handler ignores the signal (as
    some libraries install) must not leave a worker blocked and the plan hung."""
    import subprocess
    import sys

    code = (
        "import signal; signal.signal(signal.SIGTERM, lambda *a: None)\n"
        "from vine_plan.planning import parallel; parallel.set_jobs(2)\n"
        "from vine_plan.models.objects import load_object\n"
        "from vine_plan.planning.grasp import plan_grasp\n"
        "from vine_plan.robot import default_robot\n"
        "r = plan_grasp(default_robot(), load_object('problems/grasp/plastic_screw.toml'))\n"
        "print(r.feasible)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"


def test_bad_jobs_setting_is_a_one_line_error(monkeypatch):
    from vine_plan.errors import InvalidInputError

    parallel.set_jobs(None)
    for bad in ("abc", "0", "-3", "1000"):
        monkeypatch.setenv("VINE_PLAN_JOBS", bad)
        with pytest.raises(InvalidInputError, match="VINE_PLAN_JOBS"):
            parallel.jobs()
