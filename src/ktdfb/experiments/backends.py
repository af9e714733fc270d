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
import itertools
import multiprocessing as mp
import os
import pathlib
import sqlite3
import sys
import threading
import time
from collections import Counter, defaultdict

from ..runs.warmup import compile_once
from .runner import TrialConfig, run_trial
from .store import StoreError, append_csv_export

__all__ = ["run_sweep", "UnsavedTrials", "DiskFull", "unsaved_path"]

_WATCH_INTERVAL_S = 0.25
IN_FLIGHT_PER_WORKER = 2
"""trials submitted ahead per worker: the rest of a sweep waits in its plan, not in the pool"""


class UnsavedTrials(StoreError):
    """Some finished trials could not be written to the store; they are in ``side_path``
    (a CSV export), or, where even that failed, only in ``results``."""

    def __init__(self, message, *, results, side_path, count):
        super().__init__(message)
        self.results, self.side_path, self.count = results, side_path, count


class DiskFull(UnsavedTrials):
    """The disk that holds the store is full (or a finished trial could be written
    nowhere): the sweep stopped at once, its workers with it; the message says how many
    finished trials are held and where, and what to do."""


def unsaved_path(store_path, spill=None) -> pathlib.Path:
    """Where the trials that a store refused go: ``STORE.unsaved.csv`` beside it, or in the
    folder ``spill`` (``--spill``: best on another file system than the store's)."""
    store_path = pathlib.Path(store_path)
    folder = store_path.parent if spill is None else pathlib.Path(spill)
    return folder / (store_path.name + ".unsaved.csv")


def _is_full(e: BaseException) -> bool:
    """``e`` says the disk (or the quota) is full."""
    import errno

    return (isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT)) or (
        isinstance(e, sqlite3.Error) and "full" in str(e).lower())


def _same_device(a: pathlib.Path, b: pathlib.Path) -> bool:
    try:
        return os.stat(a.parent if not a.exists() else a).st_dev == os.stat(b.parent if not b.exists() else b).st_dev
    except OSError:
        return True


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


class Progress:
    """A sweep's progress in steps (trials report about every 1% of their steps): a tqdm
    bar where ``file`` is a terminal, else a plain line per finished trial and at most
    one a minute in between (logs get no carriage returns).  The time left is the time
    since the first progress per unit of work done since, times the work left, with each
    trial's work from the sweep's cost model (:func:`_cost`): the first steps of a sweep
    are its costliest trials', so a rate per step would overstate it several times."""

    PLAIN_EVERY_S = 60.0

    def __init__(self, todo, *, quiet=False, file=None):
        self.file = sys.stderr if file is None else file
        self.n_trials, self.total = len(todo), sum(c.steps for c in todo)
        self.trials_done, self.steps, self.t0 = 0, {}, time.time()
        self.bar = None
        self.quiet = quiet or not todo
        self._last_line = self.t0
        self._terms = _cost_terms_of(todo)
        self._work_total = sum(_work(self._terms[c.key], c.steps) for c in todo)
        self._work = 0.0
        self._first: tuple[float, float] | None = None
        """(time, work done) at the first progress: the rate is measured from there, not
        from the start, which the first run's kernel compilation would weigh on"""
        if not self.quiet and self.file.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, unit="step", unit_scale=True, file=self.file, dynamic_ncols=True,
                            desc=self._desc(), bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} "
                            "steps [{elapsed}{postfix}]")

    def _desc(self):
        return f"trials {self.trials_done}/{self.n_trials}"

    def _eta(self) -> str:
        now = time.time()
        if self._first is None or self._work <= self._first[1] or now <= self._first[0]:
            return "?"
        rate = (now - self._first[0]) / (self._work - self._first[1])
        return f"{rate * max(self._work_total - self._work, 0.0):.0f} s"

    def advance(self, key, steps_done):
        """Trial ``key`` has taken ``steps_done`` steps."""
        before = self.steps.get(key, 0)
        delta = steps_done - before
        if self.quiet or delta <= 0:
            return
        self.steps[key] = steps_done
        a, p = self._terms[key]
        self._work += a * (steps_done ** p - before ** p)
        if self._first is None:
            self._first = (time.time(), self._work)
        if self.bar is not None:
            self.bar.set_postfix_str(f"eta {self._eta()}", refresh=False)
            self.bar.update(delta)
        elif time.time() - self._last_line >= self.PLAIN_EVERY_S:
            self._line()

    def trial_done(self, cfg):
        self.advance(cfg.key, cfg.steps)
        self.trials_done += 1
        if self.quiet:
            return
        if self.bar is not None:
            self.bar.set_description_str(self._desc())
        else:
            self._line()

    def _line(self):
        self._last_line = now = time.time()
        done = sum(self.steps.values())
        print(f"ktdfb: trials {self.trials_done}/{self.n_trials} finished, steps {done}/{self.total} "
              f"({100 * done / self.total:.0f}%), elapsed {now - self.t0:.0f} s, eta {self._eta()}", file=self.file,
              flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()


_QUEUE = None   # a worker's progress queue (set by _init_worker)


def _init_worker(parent_pid, queue):
    global _QUEUE
    _QUEUE = queue
    _watch_parent(parent_pid)


def _pool_trial(cfg, save_dir):
    """A trial in a worker process, its progress sent back to the driver (the kernels
    compiled by one worker at a time: :func:`ktdfb.runs.warmup.compile_once`)."""
    compile_once(cfg.domain, cfg.agent)
    return run_trial(cfg, progress=lambda n: _QUEUE.put((cfg.key, n)), save_agent=_agent_path(save_dir, cfg))


def _cluster_trial(cfg, save_dir):
    """A trial on a Dask worker (its agent saved on the worker's file system; the kernels
    compiled by one worker process of its machine at a time)."""
    compile_once(cfg.domain, cfg.agent)
    return run_trial(cfg, save_agent=_agent_path(save_dir, cfg))


def _agent_path(save_dir, cfg):
    if save_dir is None:
        return None
    from ..runs.evaluation import agent_file_name

    return pathlib.Path(save_dir) / agent_file_name(cfg.domain, cfg.agent, cfg.session.rho_tp, cfg.session.rho_tn, cfg.seed,
                                                    cfg.steps, variant=cfg.variant, label_budget=cfg.label_budget,
                                                    query=cfg.query)


_AGENT_COST = {"ktd": 1.0, "ktd-fb": 1.5, "bql-ps": 10.0, "ktd-fb-unknown": 15.0}


def _cost_terms(cfg: TrialConfig) -> tuple[float, int]:
    """(a, p): the model's cost of a trial's first s steps is a s^p (see :func:`_cost`)."""
    from ..domains.presets import resolve_preset

    preset = resolve_preset(cfg.domain)
    per_step = 1.0 + (preset.features().dim / 400.0) ** 2
    if cfg.agent == "bql-ps" and preset.agent.bqlps_refit_labels == 0:
        return per_step / 45, 2
    return per_step * _AGENT_COST.get(cfg.agent, 1.0), 1


def _cost_terms_of(configs) -> dict:
    """{key: (a, p)} (:func:`_cost_terms`) of each config, each (domain, agent) resolved once."""
    by_pair: dict = {}
    for c in configs:
        if (c.domain, c.agent) not in by_pair:
            by_pair[c.domain, c.agent] = _cost_terms(c)
    return {c.key: by_pair[c.domain, c.agent] for c in configs}


def _work(terms: tuple[float, int], steps: int) -> float:
    """The model's cost a s^p of ``steps`` steps, given a trial's (a, p)."""
    a, p = terms
    return a * steps ** p


def _cost(cfg: TrialConfig) -> float:
    """Relative run time of a trial: steps x agent factor x (1 + (d / 400)^2), a step's
    fixed cost plus its passes over the d x d covariance; BQL+PS refitting after every
    label (``bqlps_refit_labels`` = 0) reads the whole label history at each refit, so
    its factor is steps / 45 instead (a step costs in proportion to the steps before it).
    Fitted to measured CPU times: in the committed records KTD's step costs 1 : 3.5 : 45
    on the pendulum (d = 75), the acrobot (768) and the octopus at 2 sub-steps (2656; the
    model 1 : 4.5 : 44), and at 5000 steps on the classic domains BQL+PS costs 51-105
    KTD+FB trials, the unknown-accuracy agent 11-12 (the model 74 and 10; those records
    predate 0.13.2's cheaper refits); in two demos of 0.13.2 (2000 steps) BQL+PS cost 4-13
    KTD+FB trials (the model 30: too many, but each domain's BQL+PS trials still start
    before its other agents', as their cost says)."""
    return _work(_cost_terms(cfg), cfg.steps)


def _order(todo, configs, done) -> list:
    """The order trials start in: round by round, each cell's next seed (a cell: the
    configuration but its seed; a trial's round counts the cell's trials in ``done``
    before it), so that a sweep cut short leaves its cells filled evenly; within a round
    the longest first (:func:`_cost`, fitted to recorded CPU times), so the last trial to
    start is a short one."""
    def cell(c):
        return c.domain, c.agent, c.session.rho_tp, c.session.rho_tn, c.steps, c.variant, c.label_budget, c.query

    stored = Counter(cell(c) for c in configs if c.key in done)
    by_cell = defaultdict(list)
    for c in todo:
        by_cell[cell(c)].append(c)
    rounds = {c.key: stored[k] + i for k, group in by_cell.items()
              for i, c in enumerate(sorted(group, key=lambda c: c.seed))}
    terms = _cost_terms_of(todo)
    return sorted(todo, key=lambda c: (rounds[c.key], -_work(terms[c.key], c.steps)))


def run_sweep(configs, *, store=None, jobs=None, address=None, quiet=False, save_agents=None,
              spill=None) -> dict:
    """Run every config not already in ``store``; returns {key: record} for all configs.

    ``save_agents``: a folder where each trial that runs writes its final agent
    (:func:`ktdfb.runs.evaluation.agent_file_name`; a trial found in the store runs no more,
    so it writes none).  ``quiet``: no progress (else a bar, or plain lines off a terminal).

    Raises :class:`UnsavedTrials` (after running everything) where the store refused some
    finished trials; they are then in :func:`unsaved_path` of the store (in the folder
    ``spill``, if given).  Raises :class:`DiskFull` at once, stopping every worker, where
    the store's disk is full and the trials could only go to the same disk, or where a
    finished trial could be written nowhere: no more trials are computed for nothing.
    """
    configs = [c.validate() for c in configs]
    have = store.keys() if store is not None else set()
    results = {}
    if store is not None:
        for c in configs:
            if c.key in have:
                results[c.key] = store.get(c.key)
    side = unsaved_path(store.path, spill) if store is not None else None
    if side is not None and side.is_file():
        _take_back(side, store, configs, results)
    todo = _order([c for c in configs if c.key not in results], configs, results)
    if not todo:
        return results
    if save_agents is not None:
        pathlib.Path(save_agents).mkdir(parents=True, exist_ok=True)
    keeper = _Keeper(store, side, results)
    progress = Progress(todo, quiet=quiet)
    try:
        _dispatch(todo, keeper.absorb, progress, jobs=jobs, address=address, save_dir=save_agents)
    finally:
        progress.close()
    keeper.finish()
    return results


class _Keeper:
    """Where each finished trial goes: ``results``, and the store, or else the side file
    ``side``; stops the sweep (:class:`DiskFull`) where nothing more can be kept."""

    def __init__(self, store, side, results):
        self.store, self.side, self.results = store, side, results
        self.count = self.in_side = 0          # refused by the store; of those, in the side file
        self.stored = len(results)
        self.error = None

    def held(self) -> str:
        return (f"{self.stored + self.in_side} finished trial(s) are held ({self.stored} in the store, "
                f"{self.in_side} in {self.side}, which ktdfb report --store reads)")

    def absorb(self, rec):
        self.results[rec["key"]] = rec
        if self.store is None:
            return
        try:
            self.store.put(rec)
            self.stored += 1
            return
        except (sqlite3.Error, OSError) as e:
            self.count += 1
            self.error = f"{type(e).__name__}: {e}"
            full = _is_full(e)
        todo = "free space (or pass --spill DIR, a folder on another file system) and run the same command again " \
               "to resume"
        try:
            append_csv_export(self.side, [rec])
            self.in_side += 1
        except OSError as e:
            raise DiskFull(f"a finished trial could be written nowhere: store {self.store.path} refused it "
                           f"({self.error}) and so did {self.side} ({e.strerror}); the sweep stopped; "
                           f"{self.held()}; {todo}", results=self.results, side_path=self.side,
                           count=self.count) from None
        if full and _same_device(self.side, self.store.path):
            raise DiskFull(f"the disk of store {self.store.path} is full ({self.error}); the sweep stopped, so "
                           f"that no more trials are computed for a full disk; {self.held()}; {todo}",
                           results=self.results, side_path=self.side, count=self.count)
        if self.count == 1:   # said once; the end of the sweep gives the count
            print(f"\nktdfb: warning: store {self.store.path} refused a finished trial ({self.error}); written "
                  f"to {self.side} instead, as will be any other it refuses", file=sys.stderr, flush=True)

    def finish(self):
        """UnsavedTrials if the store refused any trial (they are in the side file)."""
        if self.count:
            raise UnsavedTrials(f"store {self.store.path} refused {self.count} finished trial(s) ({self.error}); "
                                f"{self.in_side} are in {self.side} (ktdfb report --store {self.side} reads it)",
                                results=self.results, side_path=self.side, count=self.count)


def _take_back(side, store, configs, results) -> None:
    """Trials of this sweep that an earlier run left in its side file ``side`` go into the
    store now (so a resumed sweep does not compute them again); the side file is removed
    once the store holds every trial of it.  Where the store still refuses them they are
    taken as finished and stay in the side file."""
    from .store import read_csv_export

    if side.stat().st_size == 0:
        side.unlink()
        return
    wanted = {c.key for c in configs}
    held = read_csv_export(side)
    for rec in held:
        if rec["key"] in wanted and rec["key"] not in results:
            results[rec["key"]] = rec
            try:
                store.put(rec)
            except (sqlite3.Error, OSError):
                pass
    if {r["key"] for r in held} <= store.keys():
        side.unlink()
        print(f"ktdfb: the {len(held)} trial(s) of {side} are in the store now; {side} is removed",
              file=sys.stderr, flush=True)
    else:
        print(f"ktdfb: note: trials of {side} are taken as finished, but the store does not take them yet: "
              "they stay there", file=sys.stderr, flush=True)


def _dispatch(todo, absorb, progress, *, jobs, address, save_dir):
    """Run ``todo`` on the chosen backend, passing each record to ``absorb`` as it finishes."""
    if address is not None:
        try:
            from dask.distributed import Client, as_completed
        except ImportError:
            raise ImportError("--address needs the cluster extra: pip install 'ktdfb[cluster]'") from None
        client = address if hasattr(address, "submit") else Client(address)
        # in-trial progress does not cross the cluster: the count moves as trials finish;
        # trials are submitted as others finish, a few per worker at a time
        window = max(IN_FLIGHT_PER_WORKER * len(client.scheduler_info().get("workers", {}) or [0]), 8)
        by_key = {c.key: c for c in todo}
        queue = iter(todo)
        futs = [client.submit(_cluster_trial, c, save_dir, pure=False) for c in itertools.islice(queue, window)]
        done = as_completed(futs)
        try:
            for fut in done:
                rec = fut.result()
                absorb(rec)
                progress.trial_done(by_key[rec["key"]])
                for c in itertools.islice(queue, 1):
                    nxt = client.submit(_cluster_trial, c, save_dir, pure=False)
                    futs.append(nxt)
                    done.add(nxt)
        except BaseException:
            client.cancel(futs)   # the cluster's workers finish nothing more for this sweep
            raise
        return
    jobs = jobs or os.cpu_count() or 1
    if jobs == 1 or len(todo) == 1:
        for c in todo:
            absorb(run_trial(c, progress=lambda n, key=c.key: progress.advance(key, n),
                             save_agent=_agent_path(save_dir, c)))
            progress.trial_done(c)
        return
    # one BLAS thread per worker process (the processes already use every core)
    saved = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    os.environ.update({k: "1" for k in saved})
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    ex = cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_worker,
                                initargs=(os.getpid(), queue))
    try:
        # submitted as others finish, a few per worker at a time: a sweep of many trials
        # holds only those in flight in the pool
        plan = iter(todo)
        futs = {}

        def top_up():
            for c in itertools.islice(plan, max(0, IN_FLIGHT_PER_WORKER * jobs - len(pending))):
                fut = ex.submit(_pool_trial, c, save_dir)
                futs[fut] = c
                pending.add(fut)

        pending: set = set()
        top_up()
        while pending:
            done, pending = cf.wait(pending, timeout=0.5, return_when=cf.FIRST_COMPLETED)
            _drain(queue, progress)
            for fut in done:
                absorb(fut.result())
                progress.trial_done(futs.pop(fut))
            top_up()
        ex.shutdown(wait=True)
    except BaseException:   # an interrupt, or a failed trial: stop every worker before returning
        _terminate_workers(ex)
        raise
    finally:
        queue.close()
        queue.cancel_join_thread()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _drain(queue, progress):
    import queue as queue_mod

    while True:
        try:
            key, n = queue.get_nowait()
        except (queue_mod.Empty, OSError, EOFError):
            return
        progress.advance(key, n)
