"""Grasp candidates solved on forked processes give exactly the serial answers (issue 15)."""

import multiprocessing

import numpy as np
import pytest

from vine_plan.models.objects import load_object
from vine_plan.planning import parallel
from vine_plan.planning.grasp import plan_grasp
from vine_plan.robot import default_robot

R = default_robot()


def _plan(name, jobs):
    parallel.set_jobs(jobs)
    try:
        return plan_grasp(R, load_object(f"problems/grasp/{name}.toml"), all_candidates=True)
    finally:
        parallel.set_jobs(None)


@pytest.mark.parametrize("name", ["strawberry", "plastic_screw"])
def test_two_processes_solve_every_candidate_exactly_as_one_does(name, monkeypatch):
    forks = []
    real = multiprocessing.get_context

    def spy(method=None):
        forks.append(method)
        return real(method)

    serial = _plan(name, 1)
    monkeypatch.setattr(parallel.multiprocessing, "get_context", spy)
    par = _plan(name, 2)
    assert forks == ["fork"], "the candidates were not solved on forked processes"
    assert len(serial.candidates) == len(par.candidates)
    for a, b in zip(serial.candidates, par.candidates, strict=True):
        sa, sb = a.solution, b.solution
        assert (sa.finger_set, sa.mode, sa.roll_rad, sa.status, sa.reason) == (
            sb.finger_set,
            sb.mode,
            sb.roll_rad,
            sb.status,
            sb.reason,
        )
        assert sa.stats.get("iterations") == sb.stats.get("iterations")
        if "x" in sa.stats:
            assert np.array_equal(sa.stats["x"], sb.stats["x"])
        assert a.feasible == b.feasible and a.reason == b.reason
    da, db = serial.plan.to_dict(), par.plan.to_dict()
    da.pop("summary"), db.pop("summary")
    assert da == db


def test_jobs_come_from_the_environment_and_default_to_the_cpus(monkeypatch):
    parallel.set_jobs(None)
    monkeypatch.setenv("VINE_PLAN_JOBS", "3")
    assert parallel.jobs() == 3
    monkeypatch.setenv("VINE_PLAN_JOBS", "zero")
    assert 1 <= parallel.jobs() <= 4
    parallel.set_jobs(1)
    assert parallel.jobs() == 1
    parallel.set_jobs(None)
