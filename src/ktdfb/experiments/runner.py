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
from dataclasses import asdict, dataclass

from threadpoolctl import threadpool_info, threadpool_limits

from .. import __version__
from ..presets import PRESETS
from ..references import reference_policy
from ..session import Session, SessionConfig
from ..trainers import SimulatedTrainer

__all__ = ["TrialConfig", "run_trial", "DOMAINS", "code_fingerprint", "numerics_platform"]

DOMAINS = tuple(PRESETS)


@dataclass(frozen=True)
class TrialConfig:
    """What defines a trial (its key in the store)."""

    domain: str
    """'pendulum', 'mountain-car', 'acrobot' or 'octopus'"""
    agent: str
    """'ktd', 'ktd-fb', 'ktd-fb-unknown' or 'bql-ps'"""
    rho_tp: float = 1.0
    """trainer true-positive rate (the known-rho agents are told it)"""
    rho_tn: float = 1.0
    """trainer true-negative rate"""
    seed: int = 0
    """trial seed"""
    steps: int = 2000
    """length of the continuous run"""

    def validate(self) -> "TrialConfig":
        self.session_config().validate()          # domain, agent, rho, seed
        if not (isinstance(self.steps, int) and not isinstance(self.steps, bool) and self.steps > 0):
            raise ValueError(f"steps must be a positive integer, got {self.steps!r}")
        return self

    def session_config(self) -> SessionConfig:
        """The session a trial runs (window 0: the simulated trainer answers at once)."""
        return SessionConfig(self.domain, self.agent, self.rho_tp, self.rho_tn, self.seed, window=0)

    @property
    def key(self) -> str:
        """The store key: the configuration and the code/data fingerprint, so a store
        written by another version or with other shipped reference policies is not
        reused as if it were current."""
        return json.dumps({**asdict(self), "code": code_fingerprint()}, sort_keys=True)


def _data_dir():
    return importlib.resources.files("ktdfb") / "data"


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

    A trial is a :class:`ktdfb.session.Session` (window 0) whose labels come from the
    simulated trainer: the same code as a person's live session.  ``progress``: called
    with the number of steps taken, about every 1% of the trial (it only reads; the record
    is the same with or without it).  ``save_agent``: a path where the final agent is
    written (:func:`ktdfb.evaluation.save_trained`).
    """
    sess = Session(cfg.validate().session_config())
    trainer = (SimulatedTrainer(reference_policy(cfg.domain), cfg.rho_tp, cfg.rho_tn, seed=sess.trainer_seed)
               if sess.agent.uses_feedback else None)
    every = max(1, cfg.steps // 100)
    t0 = time.perf_counter()
    # one BLAS thread whatever the backend: the same rounding (so the same record) in a
    # local pool, in-process or on a Dask worker; small BLAS calls gain nothing from threads
    with threadpool_limits(limits=1, user_api="blas"):
        for i in range(1, cfg.steps + 1):
            sess.step(trainer)
            if progress is not None and (i % every == 0 or i == cfg.steps):
                progress(i)
    if save_agent is not None:
        sess.agent.save(save_agent, domain=cfg.domain)
    return {"key": cfg.key, "config": asdict(cfg), "finished": sess.finished, "episode_ends": sess.episode_ends,
            "restarts": sess.restarts, "wall_s": time.perf_counter() - t0, "counts": sess.preset.counts,
            "version": __version__, "platform": numerics_platform()}
