"""Timing helpers shared by the benchmarks: medians of repeats, rows of a figures table."""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from typing import Any


def median_seconds(
    run: Callable[[], Any], repeats: int, warm_up: bool = True, clock: Callable[[], float] = time.perf_counter
) -> float:
    """Median wall time of ``repeats`` calls of ``run``, after one untimed warm-up call (numba
    compiles on first use, caches fill: not what a benchmark measures). The machines are shared,
    and a median shrugs off the repetitions another process interrupted. ``clock`` may be
    ``time.process_time`` for CPU time."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    if warm_up:
        run()
    times = []
    for _ in range(repeats):
        start = clock()
        run()
        times.append(clock() - start)
    return statistics.median(times)


def row(name: str, value: float, unit: str, comparison: str = "") -> dict[str, Any]:
    """One line of a benchmark table: the figure, its unit, and what it is compared against."""
    return {"name": name, "value": float(value), "unit": unit, "comparison": comparison}


def pin_to_one_core() -> str:
    """Run the rest of this process on one core, with numba single-threaded, so that the figures
    are "per core" as the targets are stated. Returns a description for the table."""
    try:
        core = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {core})
        where = f"pinned to core {core}"
    except (AttributeError, OSError):  # not Linux
        where = "not pinned (no sched_setaffinity)"
    import numba

    numba.set_num_threads(1)
    return where
