"""A trained agent after learning: saved, loaded, evaluated greedily, watched as a GIF.

An agent is saved as a numpy ``.npz`` (:meth:`ktdfb.agents.KTDAgent.save`, with its
domain): by ``ktdfb run --save-agents DIR`` for each trial, and at the end of every live
session, beside the session in the store.  :func:`load_trained` reads either;
:func:`evaluate` runs it greedily (``argmax_a phi(s, a)' mu``, no exploration and no more
learning) over seeded episodes; :func:`watch` writes a GIF of it acting.
"""

from __future__ import annotations

import math
import pathlib
import re
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from .._checks import positive_int
from ..agents.saved import read_meta
from ..agents import load_agent, load_greedy
from ..domains.presets import preset_named_by_data, resolve_preset

__all__ = ["Evaluation", "agent_file_name", "load_trained", "evaluate", "watch", "save_trained"]


def agent_file_name(domain: str, agent: str, rho_tp: float, rho_tn: float, seed: int, steps: int, *,
                    variant: str = "", label_budget: float = 1.0, query: str = "") -> str:
    """The file ``run --save-agents`` writes for a trial (``:`` of a user's domain as
    ``_``): trials that differ in their variant or, under a budget, in the budget or the
    rule get different files (``_B0.1-active``, ``_v-`` and the variant's name in letters,
    digits and dots)."""
    safe = domain.replace(":", "_").replace("/", "_")
    extra = ""
    if variant:
        extra += "_v-" + re.sub(r"[^A-Za-z0-9.]+", "-", variant).strip("-")[:80]
    if label_budget < 1.0:
        extra += f"_B{label_budget!r}-{query}"
    return f"{safe}_{agent}_rho{rho_tp!r}-{rho_tn!r}_seed{seed}_{steps}{extra}.npz"


def save_trained(agent, domain: str, path) -> None:
    """Write ``agent`` with its domain (what :func:`load_trained` needs to rebuild it)."""
    agent.save(path, domain=domain)


def load_trained(source, *, store=None, seed: int | None = None, domain: str | None = None,
                 greedy_only: bool = False):
    """(agent, domain) of a saved agent: ``source`` is an ``.npz`` written by
    :func:`save_trained` (or ``agent.save(path, domain=...)``), or, with ``store`` (a
    :class:`ktdfb.experiments.store.Store`), the id of a finished live session in it.

    The file or store is data: the domain it names is looked up among the built-in ones
    and never imported (:func:`ktdfb.domains.presets.preset_named_by_data`); an agent of a user's
    own domain loads only when the caller names that domain as ``domain``.  The arrays are
    checked against the domain's features before they are read (:func:`ktdfb.agents.load_agent`).
    ``greedy_only``: a :class:`ktdfb.agents.GreedyPolicy` of the means alone (what
    :func:`evaluate` and :func:`watch` need), not the agent with its covariances."""
    named: str | None
    if store is not None:
        rec = store.session(str(source))
        if rec.get("agent") is None:
            raise ValueError(f"session {source!r} has no saved agent (it did not finish, or it was "
                             "logged before agents were saved)")
        from .session import SessionConfig

        data, named, what = rec["agent"], SessionConfig.from_dict(rec["config"]).domain, f"session {source!r}"
        data = bytes(data) if isinstance(data, memoryview) else data
    else:
        path = pathlib.Path(source)
        if not path.is_file():
            raise ValueError(f"no saved agent at {path}")
        data, what = path, str(path)
        named = read_meta(path).get("domain")
        if named is None:
            raise ValueError(f"{path} does not say its domain (save it with agent.save(path, domain=...))")
    preset = preset_named_by_data(named, domain=domain, source=what)
    if greedy_only:
        return load_greedy(data, preset.features()), named
    if store is not None and read_meta(data).get("means_only"):
        from .session import SESSION_AGENT_BYTES

        raise ValueError(f"session {source!r} kept its agent's means only (its posterior was over "
                         f"{SESSION_AGENT_BYTES // 2**20} MiB): rebuild the whole agent with ktdfb replay {source} "
                         f"--store {store.path} --save-agent PATH, then load PATH")
    return load_agent(data, preset.features(), seed=seed), named


@dataclass(frozen=True)
class Evaluation:
    """Greedy episodes of a trained agent."""

    domain: str
    episodes: int
    lengths: tuple
    """steps of each episode (at most ``max_steps``)"""
    finished: tuple
    """whether each episode finished (reached the goal, or failed, per the domain's counts)
    before ``max_steps``"""
    counts: str

    @property
    def mean_length(self) -> float:
        return float(np.mean(self.lengths))

    @property
    def se_length(self) -> float:
        n = len(self.lengths)
        return float(np.std(self.lengths, ddof=1) / math.sqrt(n)) if n > 1 else float("nan")

    def summary(self) -> str:
        what = "failed" if self.counts == "failures" else "reached the goal"
        better = "longer is better" if self.counts == "failures" else "shorter is better"
        spread = f" +- {self.se_length:.1f} steps (s.e.; {better})" if self.episodes > 1 else f" steps ({better})"
        return (f"{self.domain}: {self.episodes} greedy episode{'s' if self.episodes > 1 else ''}, "
                f"{sum(self.finished)} {what}; episode length {self.mean_length:.1f}{spread}")


def _greedy_episode(agent, env, seed, max_steps, on_frame=None):
    state, _ = env.reset(seed=seed)
    for t in range(1, max_steps + 1):
        state, _, terminated, truncated, _ = env.step(agent.greedy(state))
        if on_frame is not None:
            on_frame(env.render())
        if terminated:
            return t, True
        if truncated:
            return t, False
    return max_steps, False


def evaluate(agent, domain: str, *, episodes: int = 10, seed: int = 0, max_steps: int = 1000) -> Evaluation:
    """Run ``agent`` greedily for ``episodes`` episodes (environment seeds spawned from
    ``seed``), each cut at ``max_steps``; the agent is not changed."""
    _at_most("episodes", positive_int("episodes", episodes), MAX_EPISODES)
    _at_most("max_steps", positive_int("max_steps", max_steps), MAX_EPISODE_STEPS)
    preset = resolve_preset(domain)
    env = gym.make(preset.env_id, **preset.env_kwargs)
    seeds = np.random.SeedSequence(seed).generate_state(episodes)
    try:
        runs = [_greedy_episode(agent, env, int(s), max_steps) for s in seeds]
    finally:
        env.close()
    return Evaluation(domain, episodes, tuple(n for n, _ in runs), tuple(f for _, f in runs), preset.counts)


def watch(agent, domain: str, path, *, steps: int = 300, seed: int = 0, fps: int | None = None) -> int:
    """Write a GIF of ``steps`` greedy steps of ``agent`` (episodes restart as they end);
    returns the frame count, which is the GIF's (every frame is written, each as it is
    drawn: memory does not grow with ``steps``).  Needs Pillow (``pip install 'ktdfb[render]'``)."""
    _at_most("steps", positive_int("steps", steps), MAX_FRAMES)
    try:
        from PIL import GifImagePlugin, Image
    except ImportError:
        raise ImportError("writing a GIF needs Pillow: pip install 'ktdfb[render]'") from None
    preset = resolve_preset(domain)
    env = gym.make(preset.env_id, render_mode="rgb_array", **preset.env_kwargs)
    fps = fps or env.metadata.get("render_fps", 10)
    duration = int(round(1000 / fps))
    rng = np.random.SeedSequence(seed)
    count = 0
    with open(path, "wb") as f:
        def write(frame):
            nonlocal count
            im = Image.fromarray(np.asarray(frame, dtype=np.uint8)).convert("P", palette=Image.Palette.ADAPTIVE)
            if count == 0:   # the header (and the global palette) from the first frame; loop for ever
                header, _ = GifImagePlugin.getheader(im, info={"loop": 0, "duration": duration})
                f.writelines(header)
            # each frame with its own palette, as Pillow's own GIF writer gives each one
            f.writelines(GifImagePlugin.getdata(im, duration=duration, include_color_table=True))
            count += 1

        try:
            while count < steps:
                ep_seed = int(rng.spawn(1)[0].generate_state(1)[0])
                _greedy_episode(agent, env, ep_seed, steps - count, write)
        finally:
            env.close()
        f.write(b";")   # the GIF trailer
    return count


MAX_EPISODES = 100_000
"""the most episodes :func:`evaluate` runs (``ktdfb evaluate --episodes``)"""
MAX_EPISODE_STEPS = 1_000_000
"""the longest episode :func:`evaluate` runs (``--max-steps``)"""
MAX_FRAMES = 10_000
"""the most frames :func:`watch` writes (``ktdfb watch --steps``)"""


def _at_most(name, value, limit):
    if value > limit:
        raise ValueError(f"{name} must be at most {limit}, got {value}")
    return value
