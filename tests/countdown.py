"""A task whose episodes end at known steps: the oracle for episode bookkeeping.

Episode k (k = 0, 1, ... counted by resets) lasts LENGTHS[k % len(LENGTHS)] steps, whatever
the actions, and then terminates; the preset's ``episode_limit`` cuts the long ones short
(a restart, not an end).  The expected ends and restarts of a run of T steps follow by
counting (:func:`expected`), sharing no code with ktdfb.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from ktdfb.domains.presets import DomainPreset

LENGTHS = (3, 5, 2, 9, 4, 1, 6, 12, 7)
LIMIT = 7
ENV_ID = "ktdfb_tests/Countdown-v0"


class CountdownEnv(gym.Env):
    """Observation: (steps into the episode, episode index mod 4); two actions, both alike."""

    def __init__(self, render_mode=None):
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(0.0, 20.0, (2,), dtype=np.float64)
        self.action_space = gym.spaces.Discrete(2)
        self.k = -1
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.k += 1
        self.t = 0
        return self._obs(), {}

    def _obs(self):
        return np.array([float(self.t), float(self.k % 4)])

    def step(self, action):
        self.t += 1
        done = self.t >= LENGTHS[self.k % len(LENGTHS)]
        return self._obs(), (0.0 if done else -1.0), done, False, {}


if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point=CountdownEnv)


def preset() -> DomainPreset:
    return DomainPreset(env_id=ENV_ID, env_kwargs={}, n_actions=2, rbf_low=(0.0, 0.0), rbf_high=(12.0, 3.0),
                        rbf_centres=(3, 2), periodic=(False, False), counts="successes",
                        trainer_policy=lambda s: 0, episode_limit=LIMIT)


def expected(steps: int) -> tuple[list[int], list[int]]:
    """(episode ends, restarts), 1-based steps, of a run of ``steps`` steps."""
    ends, restarts, t, k = [], [], 0, 0
    while True:
        length = LENGTHS[k % len(LENGTHS)]
        if length <= LIMIT:
            t += length
            if t > steps:
                return ends, restarts
            ends.append(t)
        else:
            t += LIMIT
            if t > steps:
                return ends, restarts
            restarts.append(t)
        k += 1
