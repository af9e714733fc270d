"""Shared by the benchmark programs: the median wall time of a call, the spread of repeated
timings, and the environment of a fresh process with a numba cache of its own, on this
package or another checkout's."""

from __future__ import annotations

import os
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


def span(xs) -> str:
    """``min-max`` of the seconds ``xs`` to one decimal (one value alone when there is one)."""
    return f"{min(xs):.1f}" if len(xs) == 1 else f"{min(xs):.1f}-{max(xs):.1f}"


def fresh_env(cache: str, src: str | None = None) -> dict:
    """This process's environment with ``NUMBA_CACHE_DIR`` = ``cache`` and, given ``src`` (another
    checkout's src folder), that package first on ``PYTHONPATH``."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    if src:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [src, os.environ.get("PYTHONPATH")]))
    return env
