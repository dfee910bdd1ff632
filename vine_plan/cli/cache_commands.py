"""The ``cache`` sub-commands: where the disk cache is, what it holds, clearing and filling it.

Each function maps parsed arguments to (result dict, exit code), as in
:mod:`vine_plan.cli.commands`; :mod:`vine_plan.cli.render` prints the result.
"""

from __future__ import annotations

import time

from vine_plan.cli.commands import Result, _robot
from vine_plan.errors import InvalidInputError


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
    built = warm_up(robot, compile_c=not args.no_compile)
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
