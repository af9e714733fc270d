"""A trained agent after learning: saved, loaded, evaluated greedily, watched as a GIF.

An agent is saved as a numpy ``.npz`` (:meth:`ktdfb.agents.KTDAgent.save`, with its
domain): by ``ktdfb run --save-agents DIR`` for each trial, and at the end of every live
session, beside the session in the store.  :func:`load_trained` reads either;
:func:`evaluate` runs it greedily (``argmax_a phi(s, a)' mu``, no exploration and no more
learning) over seeded episodes; :func:`watch` writes a GIF of it acting.
"""

from __future__ import annotations

import io
import json
import math
import pathlib
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from ._checks import positive_int
from .agents import load_agent
from .presets import resolve_preset

__all__ = ["Evaluation", "agent_file_name", "load_trained", "evaluate", "watch", "save_trained"]


def agent_file_name(domain: str, agent: str, rho_tp: float, rho_tn: float, seed: int, steps: int) -> str:
    """The file ``run --save-agents`` writes for a trial (``:`` of a user's domain as ``_``)."""
    safe = domain.replace(":", "_").replace("/", "_")
    return f"{safe}_{agent}_rho{rho_tp!r}-{rho_tn!r}_seed{seed}_{steps}.npz"


def save_trained(agent, domain: str, path) -> None:
    """Write ``agent`` with its domain (what :func:`load_trained` needs to rebuild it)."""
    agent.save(path, domain=domain)


def load_trained(source, *, store=None, seed: int | None = None):
    """(agent, domain) of a saved agent: ``source`` is an ``.npz`` written by
    :func:`save_trained` (or ``agent.save(path, domain=...)``), or, with ``store`` (a
    :class:`ktdfb.experiments.store.Store`), the id of a finished live session in it."""
    if store is not None:
        rec = store.session(str(source))
        if rec.get("agent") is None:
            raise ValueError(f"session {source!r} has no saved agent (it did not finish, or it was "
                             "logged before agents were saved)")
        data, domain = rec["agent"], rec["config"]["domain"]
    else:
        path = pathlib.Path(source)
        if not path.is_file():
            raise ValueError(f"no saved agent at {path}")
        data = path.read_bytes()
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as f:
                domain = json.loads(str(f["meta"])).get("domain")
        except (OSError, ValueError, KeyError) as e:
            raise ValueError(f"{path} is not a saved agent ({e})") from None
        if domain is None:
            raise ValueError(f"{path} does not say its domain (save it with agent.save(path, domain=...))")
    preset = resolve_preset(domain)
    return load_agent(io.BytesIO(data), preset.features(), seed=seed), domain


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
        return (f"{self.domain}: {self.episodes} greedy episodes, {sum(self.finished)} {what}; episode length "
                f"{self.mean_length:.1f} +- {self.se_length:.1f} steps (s.e.; {better})")


def _greedy_episode(agent, env, seed, max_steps, frames=None):
    state, _ = env.reset(seed=seed)
    for t in range(1, max_steps + 1):
        state, _, terminated, truncated, _ = env.step(agent.greedy(state))
        if frames is not None:
            frames.append(env.render())
        if terminated:
            return t, True
        if truncated:
            return t, False
    return max_steps, False


def evaluate(agent, domain: str, *, episodes: int = 10, seed: int = 0, max_steps: int = 1000) -> Evaluation:
    """Run ``agent`` greedily for ``episodes`` episodes (environment seeds spawned from
    ``seed``), each cut at ``max_steps``; the agent is not changed."""
    positive_int("episodes", episodes)
    positive_int("max_steps", max_steps)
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
    returns the frame count.  Needs Pillow (``pip install 'ktdfb[render]'``)."""
    positive_int("steps", steps)
    try:
        from PIL import Image
    except ImportError:
        raise ImportError("writing a GIF needs Pillow: pip install 'ktdfb[render]'") from None
    preset = resolve_preset(domain)
    env = gym.make(preset.env_id, render_mode="rgb_array", **preset.env_kwargs)
    fps = fps or env.metadata.get("render_fps", 10)
    frames = []
    rng = np.random.SeedSequence(seed)
    try:
        while len(frames) < steps:
            ep_seed = int(rng.spawn(1)[0].generate_state(1)[0])
            _greedy_episode(agent, env, ep_seed, steps - len(frames), frames)
    finally:
        env.close()
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=int(round(1000 / fps)),
                   loop=0)
    return len(images)
