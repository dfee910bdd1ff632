"""Shared timing helper for the benchmarks: best-of-repeats wall time per call."""

from __future__ import annotations

import time
from collections.abc import Callable


def per_call_s(fn: Callable[[], object], number: int, repeat: int = 5) -> float:
    """Best (lowest) mean seconds per call of ``fn`` over ``repeat`` runs of ``number`` calls."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def median_call(fn: Callable[[], object], runs: int) -> tuple[float, object]:
    """Median seconds per call of ``fn`` over ``runs`` calls, and the last call's result."""
    import statistics

    times, result = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), result
