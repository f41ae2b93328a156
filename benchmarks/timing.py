"""The one timing helper of the benchmarks: best (or median) of repeated runs, interleaved.

Machines here are shared and noisy: a benchmark reports ratios against a baseline measured
in the same run, and takes each figure as the best of several repeats (the run least
disturbed by other load). When several things are compared, their repeats are interleaved
(round-robin), so that load drifting during the run hits every one alike.
"""

from __future__ import annotations

import statistics
import time
from typing import Callable, Mapping


def best_of(fn: Callable[[], object], repeats: int = 1) -> tuple[float, object]:
    """(the shortest wall time of ``repeats`` calls [s], the last call's result)."""
    best, out = float("inf"), None
    for _ in range(max(1, int(repeats))):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def interleaved(fns: Mapping[str, Callable[[], object]], repeats: int,
                reduce: Callable[[list[float]], float] = min) -> dict[str, float]:
    """Each callable's wall time [s] over ``repeats`` round-robin rounds, reduced per name
    (``min``: the best; ``statistics.median`` for things whose best is an outlier, such as a
    fresh process)."""
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(max(1, int(repeats))):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: float(reduce(t)) for name, t in times.items()}


median = statistics.median
