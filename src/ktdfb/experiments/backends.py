"""Run many trials: local processes (all cores by default) or a Dask cluster.

The driver is the only writer of the store: results stream back and are written one
trial per transaction as they finish; trials already in the store are skipped.

Faults.  Local worker processes watch their parent and exit within a second of its
death, however it died (SIGKILL included), so a killed sweep leaves no process behind;
an interrupted driver (KeyboardInterrupt, or SIGTERM through the CLI) terminates its
workers before it returns.  A trial whose store write fails (a corrupt file, a lock held
past the store's timeout, a full disk) is not lost: it is appended to a CSV beside the
store (:func:`unsaved_path`, readable by ``ktdfb report --store``), the sweep goes on, and
at its end :class:`UnsavedTrials` says how many trials are there.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import pathlib
import sqlite3
import sys
import threading
import time

from .runner import TrialConfig, run_trial
from .store import StoreError, append_csv_export

__all__ = ["run_sweep", "UnsavedTrials", "unsaved_path"]

_WATCH_INTERVAL_S = 0.25


class UnsavedTrials(StoreError):
    """Some finished trials could not be written to the store; they are in ``side_path``
    (a CSV export), or, where even that failed, only in ``results``."""

    def __init__(self, message, *, results, side_path, count):
        super().__init__(message)
        self.results, self.side_path, self.count = results, side_path, count


def unsaved_path(store_path) -> pathlib.Path:
    """Where the trials that a store refused go: ``STORE.unsaved.csv`` beside it."""
    store_path = pathlib.Path(store_path)
    return store_path.with_name(store_path.name + ".unsaved.csv")


def _watch_parent(parent_pid: int) -> None:
    """Worker initializer: exit as soon as the driver process is gone (it may have been
    SIGKILLed, which runs no clean-up of its own)."""
    def watch():
        while os.getppid() == parent_pid:
            time.sleep(_WATCH_INTERVAL_S)
        os._exit(1)

    if os.getppid() != parent_pid:
        os._exit(1)
    threading.Thread(target=watch, name="ktdfb-parent-watch", daemon=True).start()


def _terminate_workers(ex: cf.ProcessPoolExecutor) -> None:
    """Stop a pool's workers now (an interrupted sweep: their trials are discarded)."""
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(2.0)
        if p.is_alive():
            p.kill()
            p.join(1.0)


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
    """Run every config not already in ``store``; returns {key: record} for all configs.

    Raises :class:`UnsavedTrials` (after running everything) where the store refused some
    finished trials; they are then in :func:`unsaved_path` of the store.
    """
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

    unsaved = {"count": 0, "in_side": 0, "error": None}
    side = unsaved_path(store.path) if store is not None else None

    def absorb(rec):
        results[rec["key"]] = rec
        if store is None:
            return
        try:
            store.put(rec)
            return
        except (sqlite3.Error, OSError) as e:
            unsaved["count"] += 1
            unsaved["error"] = f"{type(e).__name__}: {e}"
        try:
            append_csv_export(side, [rec])
            unsaved["in_side"] += 1
            where = f"written to {side} instead"
        except OSError as e:
            where = f"and not to {side} either ({e.strerror}): it is only in this process's results"
        print(f"\nktdfb: warning: store {store.path} refused a finished trial ({unsaved['error']}); {where}",
              file=sys.stderr, flush=True)

    if total == 0:
        return results
    _dispatch(todo, absorb, total, t0, jobs=jobs, address=address, quiet=quiet)
    if unsaved["count"]:
        lost = unsaved["count"] - unsaved["in_side"]
        raise UnsavedTrials(
            f"store {store.path} refused {unsaved['count']} finished trial(s) ({unsaved['error']}); "
            + (f"{unsaved['in_side']} are in {side} (ktdfb report --store {side} reads it)" if unsaved["in_side"]
               else "")
            + (f"{'; ' if unsaved['in_side'] else ''}{lost} could not be written anywhere" if lost else ""),
            results=results, side_path=side, count=unsaved["count"])
    return results


def _dispatch(todo, absorb, total, t0, *, jobs, address, quiet):
    """Run ``todo`` on the chosen backend, passing each record to ``absorb`` as it finishes."""
    if address is not None:
        try:
            from dask.distributed import Client, as_completed
        except ImportError:
            raise ImportError("--address needs the cluster extra: pip install 'ktdfb[cluster]'") from None
        client = address if hasattr(address, "submit") else Client(address)
        futs = client.map(run_trial, todo, pure=False)
        try:
            for i, fut in enumerate(as_completed(futs), 1):
                absorb(fut.result())
                _progress(i, total, t0, quiet)
        except BaseException:
            client.cancel(futs)   # the cluster's workers finish nothing more for this sweep
            raise
        return
    jobs = jobs or os.cpu_count() or 1
    if jobs == 1 or total == 1:
        for i, c in enumerate(todo, 1):
            absorb(run_trial(c))
            _progress(i, total, t0, quiet)
        return
    # one BLAS thread per worker process (the processes already use every core)
    saved = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    os.environ.update({k: "1" for k in saved})
    ex = cf.ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"),
                                initializer=_watch_parent, initargs=(os.getpid(),))
    try:
        futs = [ex.submit(run_trial, c) for c in todo]
        for i, fut in enumerate(cf.as_completed(futs), 1):
            absorb(fut.result())
            _progress(i, total, t0, quiet)
        ex.shutdown(wait=True)
    except BaseException:   # an interrupt, or a failed trial: stop every worker before returning
        _terminate_workers(ex)
        raise
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
