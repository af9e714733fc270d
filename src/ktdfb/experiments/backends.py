"""Run many trials: local processes (all cores by default) or a Dask cluster.

The driver is the only writer of the store: results stream back and are written one
trial per transaction as they finish; trials already in the store are skipped.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import sys
import time

from .runner import TrialConfig, run_trial

__all__ = ["run_sweep"]


def _progress(done, total, t0, quiet):
    if quiet:
        return
    el = time.time() - t0
    eta = el / done * (total - done) if done else float("nan")
    print(f"\r  trials {done}/{total}  elapsed {el:6.0f}s  eta {eta:6.0f}s", end="", file=sys.stderr, flush=True)
    if done == total:
        print(file=sys.stderr)


_AGENT_COST = {"ktd": 1.0, "ktd-fb": 3.0, "bql-ps": 10.0, "ktd-fb-unknown": 40.0}


def _cost(cfg: TrialConfig) -> float:
    """Relative run time of a trial: steps x agent factor x feature dimension."""
    from ..presets import PRESETS

    dim = PRESETS[cfg.domain].features().dim
    return cfg.steps * _AGENT_COST.get(cfg.agent, 1.0) * (dim / 75.0) ** 0.7


def run_sweep(configs, *, store=None, jobs=None, address=None, quiet=False) -> dict:
    """Run every config not already in ``store``; returns {key: record} for all configs."""
    configs = [c.validate() for c in configs]
    have = store.keys() if store is not None else set()
    results = {}
    if store is not None:
        for c in configs:
            if c.key in have:
                results[c.key] = store.get(c.key)
    # longest first (a rough per-step cost model), so the last trial to start is a short one
    todo = sorted((c for c in configs if c.key not in results), key=_cost, reverse=True)
    total = len(todo)
    t0 = time.time()

    def absorb(rec):
        results[rec["key"]] = rec
        if store is not None:
            store.put(rec)

    if total == 0:
        return results
    if address is not None:
        try:
            from dask.distributed import Client, as_completed
        except ImportError:
            raise ImportError("--address needs the cluster extra: pip install 'ktdfb[cluster]'") from None
        client = address if hasattr(address, "submit") else Client(address)
        futs = client.map(run_trial, todo, pure=False)
        for i, fut in enumerate(as_completed(futs), 1):
            absorb(fut.result())
            _progress(i, total, t0, quiet)
        return results
    jobs = jobs or os.cpu_count() or 1
    if jobs == 1 or total == 1:
        for i, c in enumerate(todo, 1):
            absorb(run_trial(c))
            _progress(i, total, t0, quiet)
        return results
    # one BLAS thread per worker process (the processes already use every core)
    saved = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    os.environ.update({k: "1" for k in saved})
    try:
        with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as ex:
            futs = [ex.submit(run_trial, c) for c in todo]
            for i, fut in enumerate(cf.as_completed(futs), 1):
                absorb(fut.result())
                _progress(i, total, t0, quiet)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return results
