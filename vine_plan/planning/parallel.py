"""Grasp candidates solved side by side, in forked worker processes (issue 15).

CasADi holds the interpreter lock through an IPOPT solve, so threads cannot run two
candidates at once; processes can. The candidates that pass their precheck are solved
by a pool of ``jobs`` processes forked from this one: they inherit the solvers already
loaded (compiled or deserialized) and the objects' parameters, so nothing is rebuilt or
sent but each candidate's index and its answer. Each candidate is solved by exactly the
code and data a serial solve uses, so the answers are identical (tested).

``jobs`` defaults to ``$VINE_PLAN_JOBS``, else the CPUs this process may use (at most 4);
batch workers set it to 1 (they are the parallelism there). Where ``fork`` does not exist
the candidates are solved one after the other.
"""

from __future__ import annotations

import multiprocessing
import os

from vine_plan.planning.grasp_nlp import GraspNLP, GraspSolution, solve_grasp_nlp
from vine_plan.planning.grasp_params import GraspParams
from vine_plan.planning.grasp_seed import precheck

_JOBS: int | None = None
_TASKS: list = []


def set_jobs(jobs: int | None) -> None:
    """Processes per plan from now on in this process (None: the default)."""
    global _JOBS
    _JOBS = jobs


def jobs() -> int:
    """Processes a plan's candidates are solved on."""
    if _JOBS is not None:
        return max(1, _JOBS)
    env = os.environ.get("VINE_PLAN_JOBS", "").strip()
    if env.isdigit() and int(env) >= 1:
        return int(env)
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count() or 1
    return max(1, min(cpus, 4))


def _solve(i: int) -> GraspSolution:
    nlp, prm, reason = _TASKS[i]
    return solve_grasp_nlp(nlp, prm, reason)


def solve_many(tasks: list[tuple[GraspNLP, GraspParams]]) -> list[GraspSolution]:
    """Every candidate's answer, in order: prechecks here, the NLPs on :func:`jobs` processes."""
    global _TASKS
    reasons = [precheck(nlp, prm) for nlp, prm in tasks]
    todo = [i for i, r in enumerate(reasons) if not r]
    n = min(jobs(), len(todo))
    if n < 2 or "fork" not in multiprocessing.get_all_start_methods():
        return [solve_grasp_nlp(nlp, prm, r) for (nlp, prm), r in zip(tasks, reasons, strict=True)]
    for i in todo:  # load the solvers once, here, so that every child inherits them
        tasks[i][0].load()
    _TASKS = [(nlp, prm, r) for (nlp, prm), r in zip(tasks, reasons, strict=True)]
    try:
        with multiprocessing.get_context("fork").Pool(n) as pool:
            solved = dict(zip(todo, pool.map(_solve, todo, chunksize=1), strict=True))
    finally:
        _TASKS = []
    return [solved[i] if i in solved else solve_grasp_nlp(*tasks[i], reasons[i]) for i in range(len(tasks))]
