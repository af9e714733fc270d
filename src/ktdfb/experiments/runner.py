"""One trial: a continuous run of T steps of one agent on one domain (Sec. 5).

A trial is a pure function of its :class:`TrialConfig`: the environment, the agent and
the trainer draw from independent streams spawned from the trial's seed, and BLAS runs
on one thread, so the same configuration gives the same record bit for bit, whichever
process or machine runs it.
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
import time
from dataclasses import asdict, dataclass

from threadpoolctl import threadpool_limits

from .. import __version__
from ..presets import PRESETS
from ..references import reference_policy
from ..session import Session, SessionConfig
from ..trainers import SimulatedTrainer

__all__ = ["TrialConfig", "run_trial", "DOMAINS", "code_fingerprint"]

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


def run_trial(cfg: TrialConfig) -> dict:
    """Run one trial; returns its record (JSON-serialisable).

    A trial is a :class:`ktdfb.session.Session` (window 0) whose labels come from the
    simulated trainer: the same code as a person's live session.
    """
    sess = Session(cfg.validate().session_config())
    trainer = (SimulatedTrainer(reference_policy(cfg.domain), cfg.rho_tp, cfg.rho_tn, seed=sess.trainer_seed)
               if sess.agent.uses_feedback else None)
    t0 = time.perf_counter()
    # one BLAS thread whatever the backend: the same rounding (so the same record) in a
    # local pool, in-process or on a Dask worker; small BLAS calls gain nothing from threads
    with threadpool_limits(limits=1, user_api="blas"):
        for _ in range(cfg.steps):
            sess.step(trainer)
    return {"key": cfg.key, "config": asdict(cfg), "finished": sess.finished, "episode_ends": sess.episode_ends,
            "restarts": sess.restarts, "wall_s": time.perf_counter() - t0, "counts": sess.preset.counts,
            "version": __version__}
