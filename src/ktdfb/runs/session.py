"""One continuous run of an agent on a domain, step by step, with labels from any source.

The same code serves the simulated trainer (:func:`ktdfb.experiments.runner.run_trial`)
and a person in the browser (:mod:`ktdfb.frontends.live`): a label is just a call to
:meth:`Session.label`.

The label rule.  Step t is the action a_t taken in state s_t.  A label about step t
may arrive while the step is *open*: the agent absorbs transition t (reward and
label together, one ``observe``) only when ``window`` newer steps exist, so a label
given up to ``window`` steps late still reaches the update of its own step (a credit
window, like TAMER's, but assigning the label to exactly the step the trainer saw,
never spreading it).  ``window=0``: a label must come before the next step (the
simulated trainer answers at once).  A step that closes without a label is a
no-feedback step.  A label for a closed, unknown or already labelled step is refused
(:class:`LabelRefused`) and changes nothing.  The agent acts with the posterior it
has: with ``window = W`` it lags its labels by W steps.

Everything random (environment, agent, trainer) draws from streams spawned from the
seed, so a session is a pure function of (config, labels per step): replaying the
labels gives the same posterior bit for bit.
"""

from __future__ import annotations

import functools
import time
from collections import deque
from dataclasses import asdict, dataclass, field

import gymnasium as gym
import numpy as np

from ..agents import AGENTS, make_agent
from ..agents.config import AgentConfig
from ..domains.presets import preset_named_by_data, resolve_preset
from ..agents.queries import DEFAULT_QUERY, Asker, check_budget

__all__ = ["SessionConfig", "Session", "StepRecord", "LabelRefused", "replay_session", "SEED_MAX", "SESSION_AGENT_BYTES"]

SEED_MAX = 2**63 - 1
"""the largest seed: a store holds seeds as signed 64-bit integers"""
SESSION_AGENT_BYTES = 16 * 2**20
"""the largest posterior a stored session keeps whole (its covariances' distinct packed triangles
and its means); a larger one is kept as its means and grid weights (what ``watch`` and
``evaluate`` use) with the digest of the whole, which ``replay --save-agent`` rebuilds"""


class LabelRefused(ValueError):
    """A label that cannot be applied (closed, unknown or already labelled step)."""


@dataclass(frozen=True)
class SessionConfig:
    """What defines a session (a trial is a session with a simulated trainer)."""

    domain: str
    """a key of :data:`ktdfb.domains.presets.PRESETS`, or ``"package.module:name"`` of a user's
    :class:`ktdfb.domains.presets.DomainPreset` (:func:`ktdfb.domains.presets.resolve_preset`)"""
    agent: str
    """'ktd', 'ktd-fb', 'ktd-fb-unknown' or 'bql-ps'"""
    rho_tp: float = 1.0
    """trainer accuracy the known-rho agents are told (a person: a guess)"""
    rho_tn: float = 1.0
    seed: int = 0
    window: int = 0
    """steps a label may come late (see the module docstring)"""
    label_budget: float = 1.0
    """the share of steps the trainer is asked about, in (0, 1]; 1 (every step) is the
    paper's (:mod:`ktdfb.agents.queries`)"""
    query: str = DEFAULT_QUERY
    """the rule that picks the steps to ask about under a budget below 1
    (:data:`ktdfb.agents.queries.QUERY_RULES`)"""
    horizon: int | None = None
    """under a label budget: the steps the budget is spread over (a trial's length, a live
    session's step limit); None: :data:`ktdfb.agents.queries.DEFAULT_HORIZON`"""

    def __post_init__(self):
        """Every field checked when the configuration is made (ValueError naming the field),
        so a configuration that exists is a valid one and nothing downstream checks it again.
        The domain is only checked to be a string: resolving it may import a user's module,
        which :meth:`validate` does (a configuration read from a store is checked without
        trusting its domain: :func:`ktdfb.domains.presets.preset_named_by_data`)."""
        if not isinstance(self.domain, str):
            raise ValueError(f"domain must be a string, got {self.domain!r}"[:200])
        if not isinstance(self.agent, str) or self.agent not in AGENTS:
            raise ValueError(f"agent must be one of {', '.join(sorted(AGENTS))}, got {self.agent!r}"[:200])
        _ = self.accuracy     # rho_tp, rho_tn: checked here, once, by their own type
        if not (isinstance(self.seed, int) and not isinstance(self.seed, bool) and 0 <= self.seed <= SEED_MAX):
            raise ValueError(f"seed must be an integer in [0, 2**63 - 1] (a store holds it as a signed "
                             f"64-bit integer), got {self.seed!r}")
        if not (isinstance(self.window, int) and not isinstance(self.window, bool) and self.window >= 0):
            raise ValueError(f"window must be a non-negative integer, got {self.window!r}")
        check_budget(self.label_budget, self.query)
        if self.horizon is not None and not (isinstance(self.horizon, int) and not isinstance(self.horizon, bool)
                                             and 1 <= self.horizon <= SEED_MAX):
            raise ValueError(f"horizon must be a positive integer or None, got {self.horizon!r}"[:200])
        if self.label_budget < 1.0 and not AGENTS[self.agent].uses_feedback:
            raise ValueError(f"agent {self.agent!r} takes no labels: a label budget below 1 is for the agents "
                             "that learn from feedback")

    def validate(self) -> SessionConfig:
        """The domain resolved (ValueError naming it: neither built in nor importable); the
        fields were checked when the configuration was made."""
        resolve_preset(self.domain)
        return self

    @functools.cached_property
    def accuracy(self) -> AgentConfig:
        """``rho_tp`` and ``rho_tn`` as the agent settings they are, checked by their type when
        this configuration is made; the session's agent takes them from here as they are
        (:meth:`ktdfb.agents.config.AgentConfig.with_accuracy_of`), unchecked again."""
        return AgentConfig(rho_tp=self.rho_tp, rho_tn=self.rho_tn)

    @property
    def asks(self) -> bool:
        """Whether the trainer is asked about some steps only (a budget below 1)."""
        return self.label_budget < 1.0


    @classmethod
    def from_dict(cls, data) -> SessionConfig:
        """The configuration a store logged (untrusted): a JSON object of this class's
        fields, each checked (as any configuration is, when made); its domain is not resolved here
        (:func:`ktdfb.domains.presets.preset_named_by_data` decides whether it may be).  ValueError,
        one line, naming what is wrong."""
        if not isinstance(data, dict):
            raise ValueError("a session configuration must be a JSON object")
        names = set(cls.__dataclass_fields__)
        extra, missing = set(data) - names, {"domain", "agent"} - set(data)
        if extra or missing:
            raise ValueError(f"a session configuration has the fields {', '.join(sorted(names))}: "
                             f"unknown {sorted(extra)[:5]}, missing {sorted(missing)}"[:300])
        return cls(**data)      # each field checked as it is made


@dataclass
class StepRecord:
    """One step: action ``action`` in ``state`` (the thing a label judges) and what followed."""

    step: int
    state: np.ndarray
    action: int
    reward: float
    next_state: np.ndarray
    terminal: bool
    restart: bool
    """forced restart after the preset's episode limit or the environment's time limit
    (truncation: not terminal for the agent)"""
    next_action: int | None = None
    asked: bool | None = None
    """under a label budget: whether the agent asked about this step (None: no budget, every
    step may be labelled)"""
    label: bool | None = None
    label_wall: float | None = None
    """wall-clock time the label arrived (time.time())"""
    closed_wall: float | None = None
    """wall-clock time the agent absorbed the step"""
    extra: dict = field(default_factory=dict)


class Session:
    """Step an agent through a domain; labels arrive through :meth:`label`.

    Attributes: ``config``, ``agent``, ``env``, ``t`` (steps taken), ``finished``
    (episode ends: the preset's count), ``episode_ends`` and ``restarts`` (step numbers,
    1-based), ``current`` (the latest :class:`StepRecord`), ``on_close`` (optional
    callback receiving each step as the agent absorbs it).
    """

    def __init__(self, config: SessionConfig, *, render_mode: str | None = None, on_close=None,
                 preset=None, agent_overrides: dict | None = None, horizon: int | None = None):
        """``preset`` / ``agent_overrides``: a variant of the domain's preset and agent
        settings (studies of the paper's unstated settings); default: the preset as is.
        ``horizon``: the steps a label budget is spread over where not ``config.horizon``
        (a trial: its length)."""
        if not isinstance(config, SessionConfig):
            raise ValueError(f"config must be a SessionConfig, got {config!r}"[:200])
        self.config = config      # checked when it was made
        self.preset = resolve_preset(config.domain) if preset is None else preset
        # the first three of four words: a fourth stream (the asker's) leaves them as they were
        env_seed, agent_seed, self.trainer_seed, asker_seed = (
            int(x) for x in np.random.SeedSequence(config.seed).generate_state(4))
        self.env = gym.make(self.preset.env_id, render_mode=render_mode, **self.preset.env_kwargs)
        base = self.preset.agent.changed(**agent_overrides) if agent_overrides else self.preset.agent
        self.agent = make_agent(config.agent, self.preset.features(), config=base.with_accuracy_of(config.accuracy),
                                seed=agent_seed)
        self.on_close = on_close
        self.asker = (Asker(config.label_budget, config.query, seed=asker_seed,
                            horizon=config.horizon if horizon is None else horizon)
                      if config.asks else None)
        self.labels_given = 0
        """labels the agent has absorbed (a trainer's answer, or a person's label)"""
        self.asked_steps: list[int] = []
        """under a label budget: the steps the agent asked about"""
        self.t = 0
        self.episode_ends: list[int] = []
        self.restarts: list[int] = []
        self.current: StepRecord | None = None
        self._open: deque[StepRecord] = deque()
        self._episode_len = 0
        self._state, _ = self.env.reset(seed=env_seed)
        self._action = self.agent.act(self._state)

    @property
    def finished(self) -> int:
        return len(self.episode_ends)

    @property
    def open_steps(self) -> list[int]:
        """Steps that still accept a label."""
        return [r.step for r in self._open]

    def step(self, trainer=None, *, every_step: bool = False) -> StepRecord:
        """Take the next action; returns its record (open for labels for ``window`` steps).

        ``trainer``: optional callable (state, action) -> True / False / None asked at
        once about this step (the simulated trainer), under a label budget only about the
        steps the agent asks about; a person uses :meth:`label`.  ``every_step``: call
        ``trainer`` on every step, asked or not (a replay of a person's labels: a person may
        label any step).
        """
        s, a = self._state, self._action
        s2, r, term, truncated, _ = self.env.step(a)
        self.t += 1
        self._episode_len += 1
        limit = self.preset.episode_limit
        # the preset's episode limit, or the environment's own time limit (a Gymnasium
        # task's TimeLimit; the built-in domains have none within their runs)
        restart = (not term) and (bool(truncated) or (limit is not None and self._episode_len >= limit))
        rec = StepRecord(self.t, np.asarray(s, float).copy(), int(a), float(r), np.asarray(s2, float).copy(),
                         bool(term), bool(restart))
        if self.asker is not None:     # scored from what act(s) computed, before act(s2)
            rec.asked = self.asker.ask(self.agent, s, a)
            if rec.asked:
                self.asked_steps.append(self.t)
        if trainer is not None and (rec.asked is not False or every_step):   # answers only what it is asked
            verdict = trainer(s, a)
            if verdict is not None:
                rec.label, rec.label_wall = bool(verdict), time.time()
        if term:
            self.episode_ends.append(self.t)
        else:
            rec.next_action = int(self.agent.act(s2))
        if restart:
            self.restarts.append(self.t)
        if term or restart:
            self._state, _ = self.env.reset()
            self._episode_len = 0
            self._action = None
        else:
            self._state, self._action = s2, rec.next_action
        self._open.append(rec)
        self.current = rec
        self._close(self.config.window)
        if self._action is None:
            # the new episode's first action waits until the agent has absorbed what it can
            self._action = int(self.agent.act(self._state))
        return rec

    def label(self, step: int, good: bool, wall: float | None = None) -> StepRecord:
        """Attach a label to open step ``step``; raises :class:`LabelRefused` otherwise."""
        if isinstance(good, (bool, np.bool_)) is False:
            raise LabelRefused(f"label must be True (good) or False (bad), got {good!r}")
        if isinstance(step, bool) or not isinstance(step, (int, np.integer)):
            raise LabelRefused(f"step must be an integer, got {step!r}")
        for rec in self._open:
            if rec.step == step:
                if rec.label is not None:
                    raise LabelRefused(f"step {step} is already labelled")
                rec.label = bool(good)
                rec.label_wall = time.time() if wall is None else float(wall)
                return rec
        if 1 <= step <= self.t:
            raise LabelRefused(f"step {step} is closed (the agent has absorbed it; window = {self.config.window})")
        raise LabelRefused(f"step {step} does not exist (latest step {self.t})")

    def flush(self) -> None:
        """Close every open step (the end of a session)."""
        self._close(0)

    def _close(self, keep: int) -> None:
        while len(self._open) > keep:
            rec = self._open.popleft()
            self.agent.observe(rec.state, rec.action, rec.reward, rec.next_state, rec.next_action,
                               rec.terminal, rec.label)
            self.labels_given += rec.label is not None and self.agent.uses_feedback
            rec.closed_wall = time.time()
            if self.on_close is not None:
                self.on_close(rec)

    def posterior_arrays(self) -> dict:
        """The agent's posterior as arrays (what replay compares bit for bit)."""
        return {k: np.array(v) for k, v in self.agent._arrays().items()}

    def config_dict(self) -> dict:
        return asdict(self.config)


def replay_session(record: dict, *, domain: str | None = None, steps: int | None = None) -> Session:
    """Re-run a logged session (``Store.session(id)``): the same configuration, the same
    labels on the same steps, the same number of steps (or the first ``steps``: an
    unfinished session up to its last logged step); returns the session after them.

    The configuration is data: it is checked field by field, and the domain it names is
    looked up among the built-in ones, never imported; a session of a user's own domain
    replays only when the caller names that domain as ``domain``
    (:func:`ktdfb.domains.presets.preset_named_by_data`)."""
    cfg = SessionConfig.from_dict(record["config"])
    preset = preset_named_by_data(cfg.domain, domain=domain, source=f"session {record.get('id')!r}")
    labels = record["labels"]
    sess = Session(cfg, preset=preset)

    def logged(_state, _action):
        return labels.get(sess.t)      # step() has already counted the step it asks about

    for _ in range(int(record["steps"] if steps is None else steps)):
        sess.step(logged, every_step=True)
    sess.flush()
    return sess
