"""One trial: a continuous run of T steps of one agent on one domain (Sec. 5).

A trial is a pure function of its :class:`TrialConfig`: the environment, the agent and
the trainer draw from independent streams spawned from the trial's seed, and BLAS runs
on one thread, so the same configuration gives the same record bit for bit, whichever
process or backend runs it, on machines of one *platform* (:func:`numerics_platform`:
the CPU that numba compiles for, the BLAS kernels and the library versions).  On another
platform the last bits of BLAS and vectorised reductions differ, and a near-tie between
two actions can go the other way: from there on the trial is another sample of the same
algorithm (seen between two machines of different platforms on a few acrobot seeds; two
machines of one platform agreed on every trial compared: docs/reproduction.md).  Each
record says its platform.
After each episode end the environment is reset at once; finished episodes are
counted as the paper does (pendulum: failures; the other domains: successes).  Where
the preset has an ``episode_limit`` (octopus: 1500 steps, Fig. 2 caption) an episode
that reaches it is restarted as a failure: not counted as finished, and its last
transition is not terminal for the agent (the arm did not reach a terminal state).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.resources
import json
import platform
import time
from dataclasses import dataclass

from threadpoolctl import threadpool_info, threadpool_limits

from .._version import __version__
from .._checks import positive_int
from ..domains.presets import DOMAINS
from ..agents.queries import DEFAULT_QUERY
from ..domains.references import reference_policy
from ..runs.session import Session, SessionConfig
from ..domains.trainers import SimulatedTrainer
from .variants import find_variant

__all__ = ["TrialConfig", "run_trial", "DOMAINS", "MAX_STEPS", "KEY_DEFAULTS", "key_fields", "code_fingerprint",
           "numerics_platform"]

MAX_STEPS = 10**8
"""the longest trial: 10^8 steps (the paper's longest is 12000; 10^8 pendulum steps take
about a day)"""


@dataclass(frozen=True)
class TrialConfig:
    """What defines a trial (its key in the store): a session, its length and the
    variant of the domain's settings it runs under.  ``TrialConfig.of(domain, agent, ...)``
    builds one from the session's fields."""

    session: SessionConfig
    """the session the trial runs (window 0: the simulated trainer answers at once)"""
    steps: int = 2000
    """length of the continuous run"""
    variant: str = ""
    """the name of a :data:`ktdfb.experiments.variants.VARIANTS` entry of the domain;
    ``""``: the default settings"""

    @classmethod
    def of(cls, domain: str, agent: str, rho_tp: float = 1.0, rho_tn: float = 1.0, seed: int = 0,
           steps: int = 2000, *, variant: str = "", label_budget: float = 1.0,
           query: str = DEFAULT_QUERY) -> TrialConfig:
        return cls(SessionConfig(domain, agent, rho_tp, rho_tn, seed, label_budget=label_budget, query=query),
                   steps, variant)

    @classmethod
    def from_record(cls, config: dict) -> TrialConfig:
        """The configuration of a record's ``config`` (:meth:`fields`)."""
        return cls.of(config["domain"], config["agent"], config["rho_tp"], config["rho_tn"], config["seed"],
                      config["steps"], variant=config.get("variant", ""),
                      label_budget=config.get("label_budget", 1.0), query=config.get("query") or DEFAULT_QUERY)

    domain = property(lambda self: self.session.domain)
    agent = property(lambda self: self.session.agent)
    seed = property(lambda self: self.session.seed)
    label_budget = property(lambda self: self.session.label_budget)
    query = property(lambda self: self.session.query)

    def __post_init__(self):
        """Checked when made (ValueError naming the field); the session checked itself when it
        was made, and its domain is resolved by :meth:`validate`."""
        if not isinstance(self.session, SessionConfig):
            raise ValueError(f"session must be a SessionConfig, got {self.session!r}"[:200])
        if self.session.window != 0:
            raise ValueError(f"a trial's session has window 0 (its trainer answers at once), got {self.session.window!r}")
        positive_int("steps", self.steps)
        if self.steps > MAX_STEPS:
            raise ValueError(f"steps must be at most {MAX_STEPS} (a trial of more would run for days), "
                             f"got {self.steps}")
        if not isinstance(self.variant, str):
            raise ValueError(f"variant must be a string, got {self.variant!r}")
        v = find_variant(self.domain, self.variant)   # ValueError naming the choices
        if v.agents is not None and self.agent not in v.agents:
            raise ValueError(f"variant {self.variant!r} changes only the trials of {', '.join(v.agents)}; "
                             f"agent {self.agent!r} would run its default trial")

    def validate(self) -> TrialConfig:
        """The domain resolved (ValueError naming it); the fields were checked when made."""
        self.session.validate()
        return self

    def fields(self) -> dict:
        """The flat configuration a record holds (and its key names, with the code):
        domain, agent, rho_tp, rho_tn, seed, steps, variant, and the label budget and its
        query rule (the rule is ``""`` where the budget is 1: every step is asked)."""
        return {"domain": self.domain, "agent": self.agent, "rho_tp": self.session.rho_tp,
                "rho_tn": self.session.rho_tn,
                "seed": self.seed, "steps": self.steps, "variant": self.variant,
                "label_budget": float(self.label_budget), "query": self.query if self.label_budget < 1.0 else ""}

    @property
    def key(self) -> str:
        """The store key: the configuration and the code/data fingerprint, so a store
        written by another version or with other shipped reference policies is not
        reused as if it were current.  What is at its default (no variant, a label budget
        of 1) is not named, so the keys of trials stored before those settings existed
        stay theirs."""
        return json.dumps({**key_fields(self.fields()), "code": code_fingerprint()}, sort_keys=True)


KEY_DEFAULTS = {"variant": "", "label_budget": 1.0, "query": ""}
"""the configuration fields a key leaves out where they hold these values"""


def key_fields(config: dict) -> dict:
    """``config`` without the fields at their :data:`KEY_DEFAULTS` (what a key names)."""
    return {k: v for k, v in config.items() if k not in KEY_DEFAULTS or v != KEY_DEFAULTS[k]}


def _data_dir():
    return importlib.resources.files("ktdfb.domains") / "data"


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """``version+sha`` of the package version and the shipped data files (the reference
    policies the simulated trainers use)."""
    h = hashlib.sha256()
    for f in sorted(_data_dir().iterdir(), key=lambda p: p.name):
        if f.is_file():
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return f"{__version__}+{h.hexdigest()[:12]}"


def numerics_platform() -> str:
    """What besides the code decides a trial's last bits, as one line: the machine and the
    CPU that LLVM (numba) compiles for, the C library (libm), the numpy, scipy and numba
    versions, and each BLAS loaded (its library, version and kernel architecture), e.g.
    ``'x86_64 znver2; glibc 2.36; numpy 2.4.6; scipy 1.17.1; numba 0.68.1; libscipy_openblas
    0.3.30 Haswell; libscipy_openblas 0.3.31.188.0 Haswell'`` (scipy's and numpy's).  Two
    runs of one configuration and code on one platform are expected to agree bit for bit
    (and are checked to, where two such records meet: ``analysis.longest_trials``)."""
    import llvmlite.binding as llvm
    import numba
    import numpy as np
    import scipy

    parts = [f"{platform.machine()} {llvm.get_host_cpu_name()}", " ".join(platform.libc_ver()) or "libc ?",
             f"numpy {np.__version__}", f"scipy {scipy.__version__}", f"numba {numba.__version__}"]
    blas = {f"{i.get('prefix', i.get('internal_api'))} {i.get('version')} {i.get('architecture', '')}".strip()
            for i in threadpool_info() if i.get("user_api") == "blas"}
    return "; ".join(parts + sorted(blas))


def run_trial(cfg: TrialConfig, *, progress=None, save_agent=None) -> dict:
    """Run one trial; returns its record (JSON-serialisable).

    A trial is a :class:`ktdfb.runs.session.Session` (window 0) whose labels come from the
    simulated trainer: the same code as a person's live session, under the settings of
    ``cfg.variant``.  A trial whose posterior overflows (``FloatingPointError``, as
    forgetting can) ends there: its record's ``overflow`` is the step that failed (0: none)
    and holds the episodes finished before it.  ``wall_s`` and ``cpu_s``: the trial's
    seconds on the clock and of its thread's CPU time (the trial runs on one thread, so
    ``cpu_s`` is its cost whatever else the machine runs).  ``progress``: called with the number of
    steps taken, about every 1% of the trial (it only reads; the record is the same with
    or without it).  ``save_agent``: a path where the final agent is written
    (:func:`ktdfb.runs.evaluation.save_trained`).
    """
    if not isinstance(cfg, TrialConfig):
        raise ValueError(f"cfg must be a TrialConfig, got {cfg!r}"[:200])
    # a budget is spread over the trial (its key already names the length)
    if cfg.variant:
        v = find_variant(cfg.domain, cfg.variant)
        sess = Session(cfg.session, preset=v.preset(), agent_overrides=v.agent_changes, horizon=cfg.steps)
        policy = v.trainer_policy() if sess.agent.uses_feedback else None
    else:
        sess = Session(cfg.session, horizon=cfg.steps)
        policy = reference_policy(cfg.domain) if sess.agent.uses_feedback else None
    trainer = None if policy is None else SimulatedTrainer(policy, cfg.session.rho_tp, cfg.session.rho_tn,
                                                           seed=sess.trainer_seed, n_actions=sess.agent.n_actions)
    every = max(1, cfg.steps // 100)
    overflow = 0
    t0, c0 = time.perf_counter(), time.thread_time()
    # one BLAS thread whatever the backend: the same rounding (so the same record) in a
    # local pool, in-process or on a Dask worker; small BLAS calls gain nothing from threads
    with threadpool_limits(limits=1, user_api="blas"):
        for i in range(1, cfg.steps + 1):
            try:
                sess.step(trainer)
            except FloatingPointError:
                overflow = i
                break
            if progress is not None and (i % every == 0 or i == cfg.steps):
                progress(i)
    if progress is not None and overflow:
        progress(cfg.steps)
    if save_agent is not None and not overflow:
        sess.agent.save(save_agent, domain=cfg.domain)
    return {"key": cfg.key, "config": cfg.fields(), "finished": sess.finished, "labels": sess.labels_given,
            "episode_ends": sess.episode_ends,
            "restarts": sess.restarts, "wall_s": time.perf_counter() - t0, "cpu_s": time.thread_time() - c0,
            "counts": sess.preset.counts,
            "version": __version__, "platform": numerics_platform(), "overflow": overflow}
