"""Many problems at once: a local process pool, or Ray when one machine is not enough.

Problem files are told apart and solved by the registry in :mod:`vine_plan.problems`, the
one ``bench`` uses too. Each problem is solved by :func:`solve_problem`, a pure function of
the file and the robot, so
the results are identical whichever engine ran them (timings aside, which are reported in
their own column).
"""

from __future__ import annotations

import glob
from pathlib import Path

from vine_plan.errors import InvalidInputError

RESULT_KEYS = ("problem", "kind", "status", "feasible", "summary", "reason")
"""The columns that must agree between engines (``solve_time_ms`` is timing)."""


def expand(spec: str) -> list[Path]:
    """A folder (all ``*.toml`` below it), a glob, or one file."""
    p = Path(spec)
    if p.is_dir():
        files = sorted(p.rglob("*.toml"))
    elif any(ch in spec for ch in "*?["):
        files = sorted(Path(f) for f in glob.glob(spec, recursive=True))
    elif p.is_file():
        files = [p]
    else:
        raise InvalidInputError(f"{spec}: no such file, folder or matching glob")
    if not files:
        raise InvalidInputError(f"{spec}: no problem files (*.toml) found")
    return files


def solve_problem(path: str, robot_file: str | None = None) -> dict:
    """Solve one problem file into a batch row; a failure is a row with its reason, never an exception."""
    from vine_plan.problems import solve_file

    o = solve_file(path, robot_file, plans_only=True)
    return {
        "problem": str(path),
        "kind": o.kind,
        "status": o.status,
        "feasible": o.feasible,
        "summary": o.summary if o.feasible else "",
        "reason": o.reason,
        "solve_time_ms": o.solve_time_ms,
    }


def warm(robot_file: str | None = None, worker: bool = False) -> None:
    """Load the robot and its grasp solvers and maps (from the disk cache, else built and kept
    there): what each worker does once, before its first problem. In a ``worker``, plans
    solve their candidates one after the other (the workers are the parallelism)."""
    from vine_plan.planning.grasp_nlp import warm_up
    from vine_plan.planning.parallel import set_jobs
    from vine_plan.robot import default_robot, load_robot

    if worker:
        set_jobs(1)
    try:
        robot = load_robot(robot_file) if robot_file else default_robot()
        warm_up(robot)
    except Exception:  # noqa: BLE001 - a bad robot file is every problem's error row, not the pool's
        pass


def _solve_chunk(fn, files: list[str], robot_file: str | None) -> list[dict]:
    return [fn(f, robot_file) for f in files]


def _ray_chunk(fn, files: list[str], robot_file: str | None) -> list[dict]:
    if robot_file not in _RAY_WARM:  # once per Ray worker process
        warm(robot_file, worker=True)
        _RAY_WARM.add(robot_file)
    return _solve_chunk(fn, files, robot_file)


_RAY_WARM: set = set()


def _kill_pool(pool) -> None:
    """Stop a process pool now: its workers are killed (a solve in IPOPT does not look at signals),
    queued work is dropped, and the pool is joined (the workers are gone: at once)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        p.kill()
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.join(timeout=1.0)


def chunks(n: int, workers: int) -> list[range]:
    """Problems in chunks: about 32 per worker, so that the per-task overhead (a few ms on Ray)
    is paid rarely while the last chunks still balance the workers (a grasp takes 0.1–5 s);
    at most 16 problems each."""
    size = max(1, min(16, n // (32 * workers)))
    return [range(i, min(i + size, n)) for i in range(0, n, size)]


def run_batch(
    paths: list[Path],
    engine: str = "local",
    workers: int = 1,
    robot_file: str | None = None,
    address: str | None = None,
    progress=None,
    fn=None,
    timing: dict | None = None,
) -> list[dict]:
    """Solve every problem with ``fn(path, robot_file)`` (default :func:`solve_problem`); rows come
    back in input order.

    The robot's solvers are put in the disk cache first (:func:`warm`), every worker warms from
    it once, and problems go out in :func:`chunks`. ``timing``, when given, receives
    ``startup_s`` (pool or cluster start and warm-up) and ``solve_s`` (the rest)."""
    import time

    fn = fn or solve_problem
    if not 1 <= workers <= 1024:
        raise InvalidInputError(f"--workers = {workers}: must be from 1 to 1024")
    if engine not in ("local", "ray"):
        raise InvalidInputError(f"--engine {engine!r}: must be local or ray")
    files = [str(p) for p in paths]
    rows: list[dict | None] = [None] * len(files)
    parts = chunks(len(files), workers)
    t0 = time.perf_counter()
    warm(robot_file)  # fill the disk cache once, so the workers only read it
    if engine == "local":
        from concurrent.futures import ProcessPoolExecutor, as_completed, wait

        pool = ProcessPoolExecutor(max_workers=workers, initializer=warm, initargs=(robot_file, True))
        try:
            wait([pool.submit(int, 0) for _ in range(workers)])  # start (and warm) every worker
            t1 = time.perf_counter()
            futs = {pool.submit(_solve_chunk, fn, [files[i] for i in part], robot_file): part for part in parts}
            for fut in as_completed(futs):
                for i, row in zip(futs[fut], fut.result(), strict=True):
                    rows[i] = row
                if progress:
                    progress(len(futs[fut]))
        except KeyboardInterrupt as e:  # SIGINT or SIGTERM: the workers go at once, and what was solved is said
            _kill_pool(pool)
            done = sum(r is not None for r in rows)
            raise KeyboardInterrupt(f"{e or 'SIGINT'}; {done} of {len(files)} problems solved") from None
        except BaseException:
            _kill_pool(pool)
            raise
        pool.shutdown()
    else:
        try:
            import ray
        except ImportError as e:
            raise InvalidInputError("--engine ray needs Ray: pip install 'vine-plan[ray]'") from e
        started = not ray.is_initialized()
        if started:
            # a local cluster's workers at the driver's priority, as the local pool's: Ray nices them to 15,
            # and beside other work on the machine they then barely run while the driver waits for them
            kw = {"address": address} if address else {"num_cpus": workers, "_system_config": {"worker_niceness": 0}}
            try:
                ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False, **kw)
            except Exception as e:  # Ray raises ConnectionError, RuntimeError, ValueError for a bad address
                where = f"the Ray cluster at {address!r}" if address else "a local Ray cluster"
                raise InvalidInputError(f"cannot start or join {where}: {' '.join(str(e).split())}") from e
        try:
            remote = ray.remote(_ray_chunk)
            # start and warm the workers before the clock for throughput starts
            ray.get([remote.remote(fn, [], robot_file) for _ in range(workers)])
            t1 = time.perf_counter()
            refs = {remote.remote(fn, [files[i] for i in part], robot_file): part for part in parts}
            pending = list(refs)
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for i, row in zip(refs[done[0]], ray.get(done[0]), strict=True):
                    rows[i] = row
                if progress:
                    progress(len(refs[done[0]]))
        finally:
            if started:
                ray.shutdown()
    if timing is not None:
        timing["startup_s"] = t1 - t0
        timing["solve_s"] = time.perf_counter() - t1
    return [r for r in rows if r is not None]
