"""Inverted pendulum on a cart (Lagoudakis & Parr 2003), as used in Sec. 5 of the paper."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ._draw import Canvas, RenderMixin, check_render_mode

__all__ = ["InvertedPendulumEnv", "pendulum_derivative", "pendulum_heuristic"]

G, M_PEND, M_CART, L = 9.8, 2.0, 8.0, 0.5
ALPHA = 1.0 / (M_PEND + M_CART)
FORCES = (-50.0, 0.0, 50.0)


def pendulum_derivative(theta, theta_dot, u):
    """(theta_dot, theta_ddot) of L&P's equation for a force u (N)."""
    num = (G * math.sin(theta) - ALPHA * M_PEND * L * theta_dot**2 * math.sin(2 * theta) / 2.0
           - ALPHA * math.cos(theta) * u)
    den = 4.0 * L / 3.0 - ALPHA * M_PEND * L * math.cos(theta) ** 2
    return theta_dot, num / den


def pendulum_heuristic(state) -> int:
    """The paper's trainer policy: 0 N while moving toward upright, else push against the fall.

    Returns an action index (0: -50 N, 1: 0 N, 2: +50 N).
    """
    theta, theta_dot = float(state[0]), float(state[1])
    if theta * theta_dot < 0:
        return 1
    return 2 if theta > 0 else 0


class InvertedPendulumEnv(RenderMixin, gym.Env):
    """Balance a pendulum hinged on a cart by pushing the cart.

    Observation
        ``[theta, theta_dot]`` (rad, rad/s), theta from vertical (0 = upright); unbounded.
    Action
        ``Discrete(3)``: force -50, 0, +50 N, plus uniform noise in [-noise, noise] N.
    Transition Dynamics
        theta_ddot = [g sin(theta) - a m l theta_dot^2 sin(2 theta)/2 - a cos(theta) u]
        / [4l/3 - a m l cos^2(theta)], g = 9.8, m = 2, M = 8, l = 0.5, a = 1/(m + M); the
        force is held for dt = 0.1 s, integrated by classic RK4 with 10 sub-steps
        (agrees with a tight adaptive integration to ~1e-8 per step).
    Reward
        -1 on failure, 0 otherwise.
    Starting State
        theta, theta_dot ~ U[-0.2, 0.2] each.
    Episode End
        Terminated when |theta| > pi/2 (failure).  No time limit.
    References
        Lagoudakis & Parr (2003), JMLR 4; Hong et al. (2016), Sec. 5.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(self, noise: float = 10.0, render_mode: str | None = None, substeps: int = 10):
        if not (math.isfinite(noise) and noise >= 0):
            raise ValueError(f"noise must be finite and >= 0, got {noise}")
        check_render_mode(render_mode)
        self.noise = float(noise)
        self.dt = 0.1
        self.substeps = int(substeps)
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(3)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)
        self.state = None
        self.last_force = 0.0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self.np_random.uniform(-0.2, 0.2, size=2)
        return self._shown((self.state.copy(), {}))

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action must be in Discrete(3), got {action!r}")
        u = FORCES[int(action)]
        if self.noise > 0:
            u += self.np_random.uniform(-self.noise, self.noise)
        self.last_force = u
        th, thd = float(self.state[0]), float(self.state[1])
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            k1 = pendulum_derivative(th, thd, u)
            k2 = pendulum_derivative(th + h / 2 * k1[0], thd + h / 2 * k1[1], u)
            k3 = pendulum_derivative(th + h / 2 * k2[0], thd + h / 2 * k2[1], u)
            k4 = pendulum_derivative(th + h * k3[0], thd + h * k3[1], u)
            th += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            thd += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        self.state = np.array([th, thd])
        terminated = abs(th) > math.pi / 2
        return self._shown((self.state.copy(), (-1.0 if terminated else 0.0), terminated, False, {}))

    def _frame(self):
        c = Canvas(300, 240, (-1.2, 1.2), (-0.5, 1.4))
        c.line(-1.2, 0.0, 1.2, 0.0, (120, 120, 120), 2)
        c.line(-0.3, 0.0, 0.3, 0.0, (60, 60, 160), 14)
        th = 0.0 if self.state is None else float(self.state[0])
        c.line(0.0, 0.0, math.sin(th) * 1.0, math.cos(th) * 1.0, (200, 60, 30), 6)
        c.disc(0.0, 0.0, 5, (0, 0, 0))
        if self.last_force:
            c.line(0.0, -0.25, 0.4 * self.last_force / 50.0, -0.25, (30, 150, 30), 4)
        return c.img
