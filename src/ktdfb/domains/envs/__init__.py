"""The paper's classic domains as Gymnasium environments (registered at ``import ktdfb``)."""

from __future__ import annotations

import gymnasium as gym

from .acrobot import AcrobotEnv
from .mountain_car import MountainCarEnv
from .octopus import OctopusArmEnv, octopus_heuristic
from .pendulum import InvertedPendulumEnv, pendulum_heuristic

__all__ = ["AcrobotEnv", "MountainCarEnv", "InvertedPendulumEnv", "OctopusArmEnv", "octopus_heuristic",
           "pendulum_heuristic", "register_envs"]

ENV_IDS = {
    "ktdfb/InvertedPendulum-v0": "ktdfb.domains.envs.pendulum:InvertedPendulumEnv",
    "ktdfb/MountainCar-v0": "ktdfb.domains.envs.mountain_car:MountainCarEnv",
    "ktdfb/Acrobot-v0": "ktdfb.domains.envs.acrobot:AcrobotEnv",
    "ktdfb/OctopusArm-v0": "ktdfb.domains.envs.octopus:OctopusArmEnv",
}


def register_envs() -> None:
    """Register the ids (idempotent); no time limits (the paper counts episodes in one run)."""
    for env_id, entry in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, max_episode_steps=None)
