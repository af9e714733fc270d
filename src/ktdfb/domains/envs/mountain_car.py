"""Mountain car (Sutton & Barto 1998, Example 8.2) with the 1998 start distribution."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ._draw import Canvas, RenderMixin, check_render_mode

__all__ = ["MountainCarEnv"]


class MountainCarEnv(RenderMixin, gym.Env):
    """Drive an under-powered car up a hill.

    Observation
        ``[x, v]``: position in [-1.2, 0.6], velocity in [-0.07, 0.07] (float64).
    Action
        ``Discrete(3)``: throttle -1, 0, +1.
    Transition Dynamics
        v <- clip(v + 0.001 (a - 1) - 0.0025 cos(3 x), -0.07, 0.07); x <- clip(x + v,
        -1.2, 0.6); at x = -1.2 with v < 0 the car stops (v <- 0).  Identical to
        Gymnasium's ``MountainCarEnv`` (tested to 1e-12).
    Reward
        -1 per step (as Gymnasium).
    Starting State
        ``start="1998"`` (default, the book's first edition, the one that fits the
        paper): x ~ U[-1.2, 0.5), v ~ U[-0.07, 0.07]; ``start="gymnasium"``:
        x ~ U[-0.6, -0.4], v = 0.
    Episode End
        Terminated when x >= 0.5 (the goal) with v >= 0 (as Gymnasium).  No time limit.
    References
        Sutton & Barto (1998), Example 8.2; Hong et al. (2016), Sec. 5.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 30}
    MIN_X, MAX_X, MAX_V, GOAL_X = -1.2, 0.6, 0.07, 0.5
    FORCE, GRAVITY = 0.001, 0.0025

    def __init__(self, start: str = "1998", render_mode: str | None = None):
        if start not in ("1998", "gymnasium"):
            raise ValueError(f"start must be '1998' or 'gymnasium', got {start!r}")
        check_render_mode(render_mode)
        self.start = start
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(3)
        self.observation_space = spaces.Box(np.array([self.MIN_X, -self.MAX_V]),
                                            np.array([self.MAX_X, self.MAX_V]), dtype=np.float64)
        self.state = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if self.start == "1998":
            self.state = np.array([self.np_random.uniform(self.MIN_X, self.GOAL_X),
                                   self.np_random.uniform(-self.MAX_V, self.MAX_V)])
        else:
            self.state = np.array([self.np_random.uniform(-0.6, -0.4), 0.0])
        return self._shown((self.state.copy(), {}))

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action must be in Discrete(3), got {action!r}")
        x, v = float(self.state[0]), float(self.state[1])
        v += (int(action) - 1) * self.FORCE + math.cos(3 * x) * (-self.GRAVITY)
        v = min(max(v, -self.MAX_V), self.MAX_V)
        x += v
        x = min(max(x, self.MIN_X), self.MAX_X)
        if x == self.MIN_X and v < 0:
            v = 0.0
        self.state = np.array([x, v])
        terminated = bool(x >= self.GOAL_X and v >= 0.0)  # Gymnasium's test, goal_velocity = 0
        return self._shown((self.state.copy(), -1.0, terminated, False, {}))

    def _frame(self):
        c = Canvas(360, 240, (self.MIN_X, self.MAX_X), (-1.1, 1.1))
        xs = np.linspace(self.MIN_X, self.MAX_X, 120)
        c.polyline(xs, np.sin(3 * xs), (90, 90, 90), 2)
        c.line(self.GOAL_X, math.sin(3 * self.GOAL_X), self.GOAL_X, math.sin(3 * self.GOAL_X) + 0.3,
               (220, 180, 0), 3)
        if self.state is not None:
            x = float(self.state[0])
            c.disc(x, math.sin(3 * x) + 0.05, 8, (40, 60, 200))
        return c.img
