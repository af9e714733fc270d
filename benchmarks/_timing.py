"""Shared by the benchmark programs: the median wall time of a call."""

from __future__ import annotations

import time

import numpy as np


def median_time(fn, reps: int) -> float:
    """Median seconds of ``reps`` calls of ``fn()`` after one warm-up call."""
    fn()
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))
