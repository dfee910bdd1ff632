"""Grasp candidates solved side by side, in forked worker processes (issue 15).

CasADi holds the interpreter lock through an IPOPT solve, so threads cannot run two
candidates at once; processes can. The candidates that pass their precheck are solved
by a pool of ``jobs`` processes forked from this one: they inherit the solvers already
loaded (compiled or deserialized) and the objects' parameters, so nothing is rebuilt or
sent but each candidate's index and its answer. Each candidate is solved by exactly the
code and data a serial solve uses, so the answers are identical (tested).

``jobs`` defaults to ``$VINE_PLAN_JOBS``, else the CPUs this process may use (at most 4);
batch workers set it to 1 (they are the parallelism there). Where ``fork`` does not exist,
where other Python threads run, or where Ray was imported, the candidates are solved one
after the other (forking a multi-threaded process can deadlock its children). The
pool is closed, not terminated, so its workers exit on their own whatever signal handlers
the process has installed (a forked worker also resets SIGTERM and SIGINT to default).
"""

from __future__ import annotations

import multiprocessing
import os

from vine_plan.planning.grasp_nlp import GraspNLP
from vine_plan.planning.grasp_params import GraspParams
from vine_plan.planning.grasp_solve import GraspSolution, solve_grasp_nlp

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
    if env:
        if not env.isdigit() or not 1 <= int(env) <= 64:
            from vine_plan.errors import InvalidInputError

            raise InvalidInputError(f"VINE_PLAN_JOBS = {env!r}: must be an integer from 1 to 64 (processes per plan)")
        return int(env)
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count() or 1
    return max(1, min(cpus, 4))


def _can_fork() -> bool:
    """Whether forking this process is safe: the platform has fork, no other Python thread runs
    (a CAN notifier or a writer thread could hold a lock the children would need), and no Ray
    driver has run here (its gRPC threads are not Python's)."""
    import sys
    import threading

    if "fork" not in multiprocessing.get_all_start_methods() or threading.active_count() > 1:
        return False
    return "ray" not in sys.modules


def _child() -> None:
    """In a forked worker: the default signal dispositions, whatever handlers the parent had (an
    executor's SIGTERM handler must not keep a worker alive when the pool ends it)."""
    import signal

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, signal.SIG_DFL)


def _solve(i: int) -> GraspSolution:
    nlp, prm, reason = _TASKS[i]
    return solve_grasp_nlp(nlp, prm, reason)


def solve_many(tasks: list[tuple[GraspNLP, GraspParams]], refusals: list) -> list[GraspSolution]:
    """Every candidate's answer, in order, the NLPs on :func:`jobs` processes. ``refusals``: per
    task, its precheck's answer (a refusal, or None: it goes to the NLP)."""
    global _TASKS
    reasons = list(refusals)
    todo = [i for i, r in enumerate(reasons) if not r]
    n = min(jobs(), len(todo))
    if n < 2 or not _can_fork():
        return [solve_grasp_nlp(nlp, prm, r) for (nlp, prm), r in zip(tasks, reasons, strict=True)]
    for i in todo:  # load the solvers once, here, so that every child inherits them
        tasks[i][0].load()
    _TASKS = [(nlp, prm, r) for (nlp, prm), r in zip(tasks, reasons, strict=True)]
    pool = multiprocessing.get_context("fork").Pool(n, initializer=_child)
    try:
        solved = dict(zip(todo, pool.map(_solve, todo, chunksize=1), strict=True))
        pool.close()  # the workers finish and exit on their own
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()
        _TASKS = []
    return [solved[i] if i in solved else solve_grasp_nlp(*tasks[i], reasons[i]) for i in range(len(tasks))]
