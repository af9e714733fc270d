"""Reference (trainer) policies: the paper's pendulum heuristic and KTD-trained policies.

The paper's trainers for mountain car and acrobot are "KTD run for sufficiently many
steps".  ``python -m ktdfb.domains.references train DOMAIN`` trains one reproducibly (seeded)
with the project's KTD agent and writes the greedy policy's weights; the shipped
files live in ``ktdfb/domains/data/`` and load with :func:`load_reference` through
``importlib.resources``.  ``python -m ktdfb.domains.references evaluate DOMAIN`` measures a
policy over 100 episodes.
"""

from __future__ import annotations

import argparse
import importlib.resources
import json
import math
import pathlib
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from threadpoolctl import threadpool_limits

from .._checks import positive_int
from ..agents import KTDAgent
from .envs import octopus_heuristic, pendulum_heuristic
from ..agents.features import ActionBlockedRBF
from .presets import PRESETS, resolve_preset

__all__ = ["REFERENCE_FEATURES", "reference_features", "LinearGreedyPolicy", "LinearStatePolicy", "load_reference", "train_reference",
           "evaluate_policy", "reference_policy", "search_acrobot_policy", "acrobot_policy_features"]

# Features of the KTD-trained references: finer grids than Table 1's (the reference
# only has to be good; the learning agents keep the Table 1 features).
REFERENCE_FEATURES: dict[str, dict[str, Any]] = {
    "mountain-car": dict(low=(-1.2, -0.07), high=(0.5, 0.07), n_centres=(10, 10), periodic=(False, False)),
    "acrobot": dict(low=(-np.pi, -np.pi, -4 * np.pi, -9 * np.pi), high=(np.pi, np.pi, 4 * np.pi, 9 * np.pi),
                    n_centres=(5, 5, 4, 4), periodic=(True, True, False, False)),
}
REFERENCE_GAMMA = {"mountain-car": 0.99, "acrobot": 0.99}
# The shipped files were made by (train_seconds and quality are stored in each file):
#   python -m ktdfb.domains.references train mountain-car --steps 100000 --seed 0 --out ...
#   python -m ktdfb.domains.references train acrobot --steps 30000 --seed 2 --forgetting 0.001 \
#       --select-every 500 --select-episodes 100 --out ...
# (acrobot without forgetting froze a cycling policy after ~12000 steps; gamma = 0.95
# gave 874 steps per episode; snapshots scored on 20 or 40 episodes picked policies that
# cycle from some starts: docs/environments.md.)
MAX_EPISODE_STEPS = 5000


@dataclass
class LinearGreedyPolicy:
    """argmax_a phi(s, a)' w for action-blocked RBF features."""

    features: ActionBlockedRBF
    w: np.ndarray

    def __call__(self, state) -> int:
        return int(np.argmax(self.features(state) @ self.w))


def reference_features(domain: str) -> ActionBlockedRBF:
    """The features of ``domain``'s shipped reference policy (:data:`REFERENCE_FEATURES`)."""
    spec = REFERENCE_FEATURES[domain]
    return ActionBlockedRBF(spec["low"], spec["high"], spec["n_centres"], PRESETS[domain].n_actions,
                            periodic=spec["periodic"])


def _make_env(domain: str, preset=None):
    p = resolve_preset(domain) if preset is None else preset
    return gym.make(p.env_id, **p.env_kwargs)


def train_reference(domain: str, steps: int, seed: int = 0, *, gamma: float | None = None,
                    forgetting: float = 0.0, progress: bool = True, select_every: int = 0,
                    select_episodes: int = 20, info: dict | None = None) -> LinearGreedyPolicy:
    """Train KTD (UCB, c = 2) for ``steps`` continuous steps; return its greedy policy.

    ``forgetting`` > 0 adds process noise Sigma_w = forgetting * Sigma (keeps the
    posterior from freezing a policy that cycles without reaching the goal).
    ``select_every`` > 0: every so many steps the greedy policy of the current
    posterior is scored on ``select_episodes`` episodes (seeds 5000.., apart from the
    evaluation's 1000..1099, capped at 500 steps) and the best snapshot is returned
    (the greedy policy of a learning KTD run improves and degrades by turns); ``info``
    receives the step it was taken at and its score.
    """
    if domain not in REFERENCE_FEATURES:
        raise ValueError(f"domain must be one of {sorted(REFERENCE_FEATURES)}, got {domain!r}")
    feats = reference_features(domain)
    gamma = REFERENCE_GAMMA[domain] if gamma is None else gamma
    noise: dict[str, Any] = dict(noise_kind="forgetting", noise_value=forgetting) if forgetting > 0 else {}
    agent = KTDAgent(feats, gamma=gamma, sigma_r=0.5, prior_var=1.0, seed=seed, **noise)
    env = _make_env(domain)
    s, _ = env.reset(seed=seed)
    a = agent.act(s)
    episodes = 0
    t0 = time.time()
    best: tuple[float, np.ndarray | None, int] = (math.inf, None, steps)
    limits = threadpool_limits(limits=1, user_api="blas")   # the same rounding on every machine
    for t in range(steps):
        s2, r, term, _, _ = env.step(a)
        a2 = agent.act(s2)
        agent.observe(s, a, r, s2, a2, term)
        s, a = s2, a2
        if term:
            episodes += 1
            s, _ = env.reset()
            a = agent.act(s)
        if select_every and (t + 1) % select_every == 0:
            score = evaluate_policy(LinearGreedyPolicy(feats, agent.mu), domain, select_episodes, seed=5000,
                                    cap=500)["mean_steps"]
            if score < best[0]:
                best = (score, agent.mu, t + 1)
        if progress and (t + 1) % max(steps // 20, 1) == 0:
            extra = f", best snapshot {best[0]:.1f} steps at {best[2]}" if select_every else ""
            print(f"  {domain}: step {t + 1}/{steps}, {episodes} episodes, {time.time() - t0:.0f}s{extra}",
                  file=sys.stderr, flush=True)
    limits.restore_original_limits()
    if info is not None:
        info.update({"selected_at": best[2], "selection_score": best[0]} if select_every else {})
    return LinearGreedyPolicy(feats, agent.mu if best[1] is None else best[1])


def evaluate_policy(policy, domain: str, episodes: int = 100, seed: int = 1000,
                    cap: int = MAX_EPISODE_STEPS, *, preset=None) -> dict:
    """Mean, s.e. and max of steps per episode (capped at ``cap``), episodes from seeds seed, seed + 1, ...

    ``domain``: as :func:`ktdfb.domains.presets.resolve_preset` takes it (a built-in name or a
    user's ``"package.module:name"``).  ``preset``: the environment of this domain preset
    instead of the shipped one (a variant).  The s.e. of a single episode is NaN (no
    spread to estimate)."""
    positive_int("episodes", episodes)
    positive_int("cap", cap)
    env = _make_env(domain, preset)
    lengths = []
    for e in range(episodes):
        s, _ = env.reset(seed=seed + e)
        for n in range(1, cap + 1):  # noqa: B007 (n, the episode's length, is read after the loop)
            s, _, term, _, _ = env.step(policy(s))
            if term:
                break
        lengths.append(n)
    x = np.array(lengths, float)
    se = float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else math.nan
    return {"episodes": episodes, "mean_steps": float(x.mean()), "se": se,
            "max_steps": int(x.max()), "capped": int((x >= cap).sum())}


def acrobot_policy_features(s) -> np.ndarray:
    """9 features of the acrobot state for the direct policy search: a bias, cos and sin
    of theta1, theta2 and theta1 + theta2, and the velocities over their bounds' scale."""
    t1, t2, d1, d2 = s
    return np.array([1.0, math.cos(t1), math.sin(t1), math.cos(t2), math.sin(t2), math.cos(t1 + t2),
                     math.sin(t1 + t2), d1 / 4.0, d2 / 9.0])


@dataclass
class LinearStatePolicy:
    """argmax_a W[a] . f(s) for a small state-feature map f (direct policy search)."""

    W: np.ndarray
    feature_map: Callable[[np.ndarray], np.ndarray] = acrobot_policy_features

    def __call__(self, state) -> int:
        return int(np.argmax(self.W @ self.feature_map(state)))


def search_acrobot_policy(iterations: int = 25, population: int = 40, elite: int = 8, episodes: int = 8,
                          seed: int = 0, progress: bool = True) -> tuple[LinearStatePolicy, list]:
    """Cross-entropy search for the best linear policy on :func:`acrobot_policy_features`
    (3 x 9 weights): the benchmark a KTD-trained reference is judged against.

    Each iteration samples ``population`` weight vectors from N(m, diag(sd^2)), scores each
    by its mean steps per episode over ``episodes`` episodes (capped at 500; fresh seeds
    per iteration, apart from the final evaluation's), refits (m, sd) to the ``elite``
    best, and scores the mean policy m on 20 further episodes; returns the best such m
    and the history [(iteration, best candidate, elite mean, m's score)].
    """
    for name, v in (("iterations", iterations), ("population", population), ("elite", elite),
                    ("episodes", episodes)):
        positive_int(name, v)
    if elite > population:
        raise ValueError(f"elite must be at most population = {population}, got {elite!r}")
    rng = np.random.default_rng(seed)
    nw = 3 * 9
    m, sd = np.zeros(nw), np.ones(nw)
    best, history = (math.inf, m), []
    for it in range(iterations):
        pop = m + sd * rng.normal(size=(population, nw))
        scores = np.array([evaluate_policy(LinearStatePolicy(w.reshape(3, 9)), "acrobot", episodes,
                                           seed=20_000 + 1000 * it, cap=500)["mean_steps"] for w in pop])
        top = pop[np.argsort(scores)[:elite]]
        m, sd = top.mean(axis=0), top.std(axis=0) + 0.02
        score = evaluate_policy(LinearStatePolicy(m.reshape(3, 9)), "acrobot", 20, seed=90_000, cap=500)["mean_steps"]
        if score < best[0]:
            best = (score, m.copy())
        history.append((it, float(scores.min()), float(np.sort(scores)[:elite].mean()), score))
        if progress:
            print(f"  iteration {it + 1}/{iterations}: best candidate {scores.min():.1f}, elite "
                  f"{np.sort(scores)[:elite].mean():.1f}, mean policy {score:.1f} steps", file=sys.stderr, flush=True)
    return LinearStatePolicy(best[1].reshape(3, 9)), history


def _data_file(domain: str):
    return importlib.resources.files("ktdfb.domains") / "data" / f"reference_{domain}.npz"


def load_reference(domain: str) -> LinearGreedyPolicy:
    """The shipped KTD-trained reference policy of ``domain``."""
    if domain not in REFERENCE_FEATURES:
        raise ValueError(f"no trained reference for {domain!r} (have {sorted(REFERENCE_FEATURES)})")
    with importlib.resources.as_file(_data_file(domain)) as path, np.load(path) as f:
        return LinearGreedyPolicy(reference_features(domain), np.array(f["w"]))


def reference_policy(domain: str):
    """The trainer's policy of a domain: the pendulum or octopus heuristic, a shipped KTD
    policy, or a user's domain's ``trainer_policy`` (ValueError where it has none)."""
    if domain not in PRESETS:
        policy = resolve_preset(domain).trainer_policy
        if policy is None:
            raise ValueError(f"domain {domain!r} has no trainer_policy: a simulated trainer needs one "
                             "(DomainPreset.trainer_policy)")
        return policy
    if domain == "pendulum":
        return pendulum_heuristic
    if domain == "octopus":
        return octopus_heuristic
    return load_reference(domain)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m ktdfb.domains.references", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train", help="train a KTD reference policy and write its weights")
    t.add_argument("domain", choices=sorted(REFERENCE_FEATURES))
    t.add_argument("--steps", type=int, default=200_000, help="continuous training steps")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--gamma", type=float, default=None, help="discount (default: per domain)")
    t.add_argument("--forgetting", type=float, default=0.0, help="process noise eta (Sigma_w = eta Sigma)")
    t.add_argument("--select-every", type=int, default=0,
                   help="score the greedy policy every N steps and keep the best snapshot (0: the final one)")
    t.add_argument("--select-episodes", type=int, default=20, help="episodes per snapshot score")
    t.add_argument("--out", type=pathlib.Path, required=True, help="the .npz file to write")
    sr = sub.add_parser("search", help="acrobot: cross-entropy search for the best linear policy (the benchmark)")
    sr.add_argument("--iterations", type=int, default=25)
    sr.add_argument("--episodes", type=int, default=8, help="episodes per candidate")
    sr.add_argument("--seed", type=int, default=0)
    sr.add_argument("--out", type=pathlib.Path, default=None, help="write the weights (.npy)")
    e = sub.add_parser("evaluate", help="mean steps per episode of a reference over 100 episodes")
    e.add_argument("domain", choices=sorted(PRESETS))
    e.add_argument("--weights", type=pathlib.Path, help="an .npz from 'train' (default: the shipped one)")
    e.add_argument("--episodes", type=int, default=100)
    args = p.parse_args(argv)
    if args.cmd == "train":
        if args.steps <= 0:
            p.error("--steps must be > 0")
        t0 = time.time()
        if args.select_every < 0:
            p.error("--select-every must be >= 0")
        sel: dict[str, Any] = {}
        pol = train_reference(args.domain, args.steps, args.seed, gamma=args.gamma, forgetting=args.forgetting,
                              select_every=args.select_every, select_episodes=args.select_episodes, info=sel)
        quality = evaluate_policy(pol, args.domain)
        gamma = REFERENCE_GAMMA[args.domain] if args.gamma is None else args.gamma
        meta = {"domain": args.domain, "steps": args.steps, "seed": args.seed, "gamma": gamma,
                "forgetting": args.forgetting, "select_every": args.select_every,
                "select_episodes": args.select_episodes, **sel,
                "features": {k: list(map(float, v)) if k in ("low", "high") else list(v)
                             for k, v in REFERENCE_FEATURES[args.domain].items()},
                "quality": quality, "train_seconds": round(time.time() - t0, 1)}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        np.savez(args.out, w=pol.w, meta=np.array(json.dumps(meta)))
        print(json.dumps(meta))
        return 0
    if args.cmd == "search":
        if args.iterations < 1 or args.episodes < 1:
            p.error("--iterations and --episodes must be >= 1")
        t0 = time.time()
        search, hist = search_acrobot_policy(args.iterations, episodes=args.episodes, seed=args.seed)
        if args.out:
            np.save(args.out, search.W)
        print(json.dumps({"search": "cross-entropy, 3 x 9 linear policy", "iterations": args.iterations,
                          "episodes_per_candidate": args.episodes, "seed": args.seed,
                          "quality": evaluate_policy(search, "acrobot"), "seconds": round(time.time() - t0)}))
        return 0
    policy: Callable[[np.ndarray], int]
    if args.domain in ("pendulum", "octopus"):
        policy = reference_policy(args.domain)
    elif args.weights:
        with np.load(args.weights) as f:
            policy = LinearGreedyPolicy(reference_features(args.domain), np.array(f["w"]))
    else:
        policy = load_reference(args.domain)
    print(json.dumps(evaluate_policy(policy, args.domain, args.episodes)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
