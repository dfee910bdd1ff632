"""The ``cache`` sub-commands: where the disk cache is, what it holds, clearing and filling it.

Each function maps parsed arguments to (result dict, exit code), as in
:mod:`vine_plan.cli.commands`; :mod:`vine_plan.cli.render` prints the result.
"""

from __future__ import annotations

import os
import signal
import time

from vine_plan.cli.commands import Result, _robot
from vine_plan.errors import ExecutionError, InvalidInputError, VinePlanError


def cache_info(args) -> Result:
    """The cache's path, entries and sizes."""
    from vine_plan import cache

    return cache.info(), 0


def cache_clear(args) -> Result:
    """Remove every cache entry."""
    from vine_plan import cache

    return cache.clear(), 0


def cache_fill(args) -> Result:
    """Build every grasp solver and coarse map of a robot into the cache."""
    from vine_plan import cache
    from vine_plan.planning.grasp_nlp import nlp_cache_key, warm_up
    from vine_plan.planning.nlp_compile import compiler

    robot = _robot(args)
    if not cache.enabled():
        raise InvalidInputError("cache fill: VINE_PLAN_CACHE is off: nothing would be kept (unset it, or set it to on)")
    if not cache.writable():
        raise InvalidInputError(
            f"cache fill: {cache.root()}: cannot be written (VINE_PLAN_CACHE_DIR or the user's cache)"
        )
    t0 = time.perf_counter()
    work_dirs = set(cache.root().glob(".compile-*"))
    try:
        built = _in_child(warm_up, robot, compile_c=not args.no_compile)
    except BaseException:  # the killed build could not remove its work directories: this process does
        import shutil

        for d in set(cache.root().glob(".compile-*")) - work_dirs:
            shutil.rmtree(d, ignore_errors=True)
        raise
    missing = [name for name in built if cache.get("nlp", nlp_cache_key(*name.split("/")), robot.hash) is None]
    if missing:
        raise InvalidInputError(f"cache fill: {cache.root()}: the solvers of {', '.join(missing)} could not be written")
    return {
        "robot": robot.name,
        "hash": robot.hash,
        "path": cache.info()["path"],
        "enabled": cache.enabled(),
        "compiler": compiler(),
        "solvers": built,
        "wall_s": round(time.perf_counter() - t0, 3),
    }, 0


def _in_child(fn, *args, **kw):
    """``fn(*args, **kw)`` in a forked child process of its own process group, its result returned.

    A CasADi build holds the interpreter in C++ for tens of seconds, and a signal handler runs only
    between bytecodes: the build runs in the child, and this process waits in short steps, so Ctrl-C or
    SIGTERM (the CLI's KeyboardInterrupt) kills the child's whole group (its C compilers with it) at
    once. What the child already wrote to the cache stays (every entry is written atomically)."""
    import multiprocessing as mp
    import traceback

    recv, send = mp.get_context("fork").Pipe(duplex=False)

    def child():
        os.setpgid(0, 0)  # its own group: killed as one, and a terminal's Ctrl-C reaches only the parent
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
        try:
            send.send(("ok", fn(*args, **kw)))
        except VinePlanError as e:
            send.send(("error", (type(e), str(e))))
        except BaseException as e:  # noqa: BLE001 - reported by the parent, in one line
            send.send(("crash", f"{type(e).__name__}: {e} ({traceback.format_exc().splitlines()[-3].strip()})"))

    proc = mp.get_context("fork").Process(target=child, daemon=True)
    proc.start()
    send.close()
    try:
        while not recv.poll(0.05):
            if not proc.is_alive() and not recv.poll(0.05):
                raise ExecutionError(f"cache fill: the build process ended with exit code {proc.exitcode}")
        kind, value = recv.recv()
    except BaseException:
        if proc.is_alive():
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        raise
    finally:
        proc.join(timeout=5)
    if kind == "error":
        raise value[0](value[1])
    if kind == "crash":
        raise ExecutionError(f"cache fill: the build failed: {value}")
    return value
